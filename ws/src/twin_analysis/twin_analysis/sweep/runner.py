"""Run a sweep on Dask: local cluster or a scheduler address, retries, resume, progress.

Output directory ``DIR``::

    DIR/sweep.json            the normalised spec + its base (files and their sha256)
    DIR/cases/<case_id>.json  one row per finished case, written atomically (temp + rename)
    DIR/params/<case_id>.yaml the case's override params file (reproduce a case with
                              ``twin launch --param-file``)
    DIR/results.parquet, results.csv, pairs.parquet, pairs.csv, summary.md, figures/*.png

**Resume.** A restarted sweep with the same spec and ``DIR`` runs only the cases without a
valid ``cases/<case_id>.json``; finished files are not touched. ``DIR/sweep.json`` of a
different spec (or of changed base files) is refused (:class:`SweepOutDirError`), and one
``DIR`` serves one sweep process at a time (a ``flock`` on ``DIR/.lock``).

**Worker loss.** Tasks are submitted with ``pure=False, retries=2`` (an exception in the
task is retried). A worker that dies mid-task makes the scheduler reschedule the task on
another worker (up to ``distributed.scheduler.allowed-failures`` deaths, then
``KilledWorker``); the gather loop resubmits a case on ``KilledWorker`` up to
``resubmits`` times, and a case that still fails is reported and left for the next run.
The nannies of a local cluster restart killed worker processes.

Rows are written by the client, so workers need the installed packages but no shared file
system: a study grows past one machine by passing ``--scheduler tls://host:8786``.

**Who may submit work.** A Dask client can run any code on the workers, so no cluster here
accepts an unauthenticated one. The local cluster listens on 127.0.0.1 only, over TLS with
a key pair made for this sweep (``distributed.Security.temporary()``: mutual TLS, the
certificate exists only in this process and its workers), and serves no HTTP routes (no
dashboard, no HTTP API) unless ``dashboard`` is asked for. A remote scheduler must be a
``tls://`` address, with the client's credentials given as :class:`TlsFiles` or in the
Dask config (``distributed.comm.tls.ca-file``, ``distributed.comm.tls.client.cert``/``key``).
"""

from collections.abc import Callable, Iterator, Mapping
import contextlib
from dataclasses import dataclass, field
import fcntl
import hashlib
import json
import logging
import os
from pathlib import Path
import sys
import tempfile
import time
from typing import Any

from twin_common.atomic_files import atomic_write, write_json_atomic

from twin_analysis.sweep.cases import (
    STATUS_DIVERGED,
    CaseTask,
    make_tasks,
    run_case,
    write_override_file,
)
from twin_analysis.sweep.spec import SweepSpec, expand_cases

MANIFEST = 'sweep.json'
CASE_GLOB = '[!.]*.json'  # finished rows; '.<id>.*.tmp.json' is one being written
CASE_TEMP_GLOB = '.*.tmp.json'
CASES_DIR = 'cases'
PARAMS_DIR = 'params'
FIGURES_DIR = 'figures'


DASHBOARD_ADDRESS = '127.0.0.1:8787'


class SweepOutDirError(ValueError):
    """The output directory belongs to another sweep or is in use."""


class SweepClusterError(ValueError):
    """A scheduler address or its credentials that the sweep refuses."""


@dataclass(frozen=True)
class TlsFiles:
    """A client's TLS credentials for a remote scheduler (PEM files)."""

    ca_file: Path
    cert: Path
    key: Path | None = None


def scheduler_security(scheduler: str, tls: TlsFiles | None = None):
    """The ``distributed.Security`` of a client of the remote ``scheduler``.

    Raises
    ------
    SweepClusterError
        ``scheduler`` is not a ``tls://`` address, a credentials file is missing, or there
        are no credentials (neither ``tls`` nor the Dask config's ``distributed.comm.tls``).
    """
    from distributed import Security

    if not scheduler.startswith('tls://'):
        raise SweepClusterError(
            f'--scheduler {scheduler}: expected a tls:// address (a '
            "cluster that accepts any client runs anyone's code)"
        )
    if tls is not None:
        for name, path in (
            ('--tls-ca-file', tls.ca_file),
            ('--tls-cert', tls.cert),
            ('--tls-key', tls.key),
        ):
            if path is not None and not Path(path).is_file():
                raise SweepClusterError(f'{name} {path}: no such file')
        return Security(
            tls_ca_file=str(tls.ca_file),
            tls_client_cert=str(tls.cert),
            tls_client_key=str(tls.key) if tls.key else None,
            require_encryption=True,
        )
    security = Security(require_encryption=True)
    if not (security.tls_ca_file and security.tls_client_cert):
        raise SweepClusterError(
            f'--scheduler {scheduler}: needs TLS credentials: '
            '--tls-ca-file and --tls-cert (and --tls-key), or '
            'distributed.comm.tls.ca-file and distributed.comm.tls.client.'
            'cert in the Dask config'
        )
    return security


@dataclass(frozen=True)
class SweepOutcome:
    """What a :func:`run_sweep` call did.

    ``n_cases`` of the spec, ``n_skipped`` finished before (resume), ``n_run`` finished now,
    ``failed``: ``((case_id, message), ...)`` not finished (retry by running again),
    ``n_diverged`` among all finished; ``exec_wall_s``: from the first submission to the last
    result (cluster start excluded); ``wall_s``: the whole call.
    """

    out_dir: Path
    n_cases: int
    n_skipped: int
    n_run: int
    n_diverged: int
    failed: tuple[tuple[str, str], ...]
    exec_wall_s: float
    wall_s: float
    cluster: str
    outputs: tuple[Path, ...] = field(default=())

    @property
    def complete(self) -> bool:
        return not self.failed


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def manifest(spec: SweepSpec) -> dict[str, Any]:
    """``DIR/sweep.json``: the normalised spec, its base and a fingerprint of both."""
    body = {'spec': spec.to_dict(), 'base': spec.base_dict()}
    text = json.dumps(body, sort_keys=True, separators=(',', ':'))
    return {**body, 'fingerprint': hashlib.sha256(text.encode()).hexdigest()}


_BASE_FIELDS = {
    'files': 'the base files',
    'parameters_sha256': 'the parameters of the base files (an edited params file)',
}


def _differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    fields = []
    for part in ('spec', 'base'):
        a, b = old.get(part, {}), new.get(part, {})
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                fields.append(_BASE_FIELDS.get(key, key) if part == 'base' else key)
    return fields or ['fingerprint']


def prepare_out_dir(spec: SweepSpec, out_dir: str | Path) -> Path:
    """Create ``DIR`` for ``spec`` or check that it holds the same sweep.

    Raises
    ------
    SweepOutDirError
        ``DIR/sweep.json`` is another spec, or ``DIR`` has case files but no manifest.
    """
    out = Path(out_dir)
    wanted = manifest(spec)
    path = out / MANIFEST
    if path.exists():
        try:
            found = json.loads(path.read_text())
        except (OSError, ValueError):
            raise SweepOutDirError(
                f'--out {out}: {MANIFEST} is unreadable; use another --out directory'
            ) from None
        if found.get('fingerprint') != wanted['fingerprint']:
            raise SweepOutDirError(
                f'--out {out}: holds a different sweep ({found.get("spec", {}).get("name")!r}; '
                f'differs in: {", ".join(_differences(found, wanted))}); refusing to mix '
                f'results: use another --out directory or remove this one'
            )
    elif (out / CASES_DIR).is_dir() and any((out / CASES_DIR).glob(CASE_GLOB)):
        raise SweepOutDirError(
            f'--out {out}: has {CASES_DIR}/ but no {MANIFEST}; use another --out directory'
        )
    (out / CASES_DIR).mkdir(parents=True, exist_ok=True)
    (out / PARAMS_DIR).mkdir(exist_ok=True)
    if not path.exists():
        write_json_atomic(path, wanted)
    return out


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    with open(out / '.lock', 'w') as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepOutDirError(f'--out {out}: in use by another twin sweep') from None
        yield


def case_path(out: Path, case_id: str) -> Path:
    return out / CASES_DIR / f'{case_id}.json'


def finished_rows(out: Path, case_ids: list[str]) -> dict[str, dict[str, Any]]:
    """Rows of the finished cases among ``case_ids`` (a bad or foreign file = not finished)."""
    rows = {}
    for cid in case_ids:
        path = case_path(out, cid)
        if not path.exists():
            continue
        try:
            row = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(row, dict) and row.get('case_id') == cid and 'metrics' in row:
            rows[cid] = row
    return rows


@contextlib.contextmanager
def local_cluster(workers: int, dashboard: bool = False) -> Iterator[Any]:
    """A ``LocalCluster`` only this process can use: 127.0.0.1, mutual TLS with a key pair
    of its own (``cluster.security`` holds it), no HTTP routes unless ``dashboard``."""
    import dask
    from distributed import LocalCluster, Security

    config = (
        {}
        if dashboard
        else {'distributed.scheduler.http.routes': [], 'distributed.worker.http.routes': []}
    )
    with (
        dask.config.set(config),
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host='127.0.0.1',
            protocol='tls://',
            security=Security.temporary(),
            dashboard_address=DASHBOARD_ADDRESS if dashboard else None,
            silence_logs=logging.ERROR,
        ) as cluster,
    ):
        yield cluster


@contextlib.contextmanager
def _cluster(
    workers: int | None, scheduler: str | None, client, security, dashboard: bool
) -> Iterator[tuple[Any, str]]:
    if client is not None:
        yield client, f'client {client.scheduler.address}'
        return
    from distributed import Client

    if scheduler is not None:
        security = security or scheduler_security(scheduler)
        with Client(scheduler, security=security, timeout='30s') as c:
            n = len(c.scheduler_info()['workers'])
            yield c, f'scheduler {scheduler} ({n} workers)'
        return
    n = workers or os.cpu_count() or 1
    with local_cluster(n, dashboard) as cluster, Client(cluster) as c:
        board = f', dashboard http://{DASHBOARD_ADDRESS}/status' if dashboard else ''
        yield c, f'local cluster ({n} worker processes x 1 thread, TLS{board})'


def _warm_up() -> int:
    import twin_analysis.sweep.cases  # noqa: F401  (Pinocchio, the cores, the metrics)

    return os.getpid()


def _execute(
    client,
    tasks: list[CaseTask],
    out: Path,
    n_total: int,
    n_before: int,
    log: Callable[[str], None],
    on_case_done,
    retries: int,
    resubmits: int,
) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    from distributed import as_completed
    from distributed.scheduler import KilledWorker

    start = time.perf_counter()
    futures = {}
    for task in tasks:
        future = client.submit(run_case, task, pure=False, retries=retries)
        futures[future] = (task, 0)
    done_rows, failed = [], []
    finished = n_before
    queue = as_completed(list(futures))
    for future in queue:
        task, attempt = futures.pop(future)
        case = task.case
        try:
            row = future.result()
        except KilledWorker as exc:
            if attempt < resubmits:
                log(
                    f'[twin sweep] case {case.case_id}: worker lost ({exc}); resubmitting '
                    f'({attempt + 1}/{resubmits})'
                )
                again = client.submit(run_case, task, pure=False, retries=retries)
                futures[again] = (task, attempt + 1)
                queue.add(again)
            else:
                failed.append((case.case_id, f'worker lost: {exc}'))
                log(f'[twin sweep] case {case.case_id}: FAILED, worker lost: {exc}')
            continue
        except Exception as exc:  # the task's own error after its retries, or a lost link
            failed.append((case.case_id, f'{type(exc).__name__}: {exc}'))
            log(f'[twin sweep] case {case.case_id}: FAILED, {type(exc).__name__}: {exc}')
            continue
        finally:
            future.release()
        write_json_atomic(case_path(out, case.case_id), row)
        finished += 1
        done_rows.append(row)
        log(
            f'[twin sweep] {finished}/{n_total} {case.case_id} {row["status"]:<8} '
            f'{row["wall_s"]:6.1f} s  (t+{time.perf_counter() - start:.0f} s) {case.label()}'
        )
        if on_case_done is not None:
            on_case_done(row)
    return done_rows, failed


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    security=None,
    dashboard: bool = False,
    client=None,
    log: Callable[[str], None] = _stderr,
    on_case_done: Callable[[dict], None] | None = None,
    retries: int = 2,
    resubmits: int = 2,
    outputs: bool = True,
) -> SweepOutcome:
    """Run every unfinished case of ``spec`` and write the results into ``out_dir``.

    Parameters
    ----------
    spec : SweepSpec
    out_dir : path
        ``DIR`` (layout in the module docstring).
    workers : int, optional
        Worker processes of the local cluster (default: all cores), one thread each.
    scheduler : str, optional
        Address (``tls://``) of a running Dask scheduler instead of a local cluster.
    security : distributed.Security, optional
        The client's credentials for ``scheduler`` (default: :func:`scheduler_security`).
    dashboard : bool
        Serve the local cluster's dashboard on 127.0.0.1:8787.
    client : distributed.Client, optional
        Use this client (tests); neither closed nor restarted.
    log : callable
        One line per event (default: stderr).
    on_case_done : callable, optional
        Called with each new row after its file is written.
    retries, resubmits : int
        Dask task retries, and resubmissions after ``KilledWorker``.
    outputs : bool
        Write the tables, summary and figures at the end.

    Raises
    ------
    SweepSpecError, SweepCaseError
        A case a core rejects: raised before ``DIR`` is created or anything runs.
    SweepOutDirError
        ``DIR`` holds another sweep or is in use.
    SweepClusterError
        ``scheduler`` is not ``tls://`` or has no credentials.
    """
    t0 = time.perf_counter()
    if scheduler is not None and client is None and security is None:
        security = scheduler_security(scheduler)  # before anything is written
    cases = expand_cases(spec)
    tasks = make_tasks(spec, cases)  # validates every case with the cores' checks
    out = prepare_out_dir(spec, out_dir)
    with _locked(out):
        ids = [c.case_id for c in cases]
        for partial in (out / CASES_DIR).glob(CASE_TEMP_GLOB):  # a killed run's half row
            partial.unlink()
        before = finished_rows(out, ids)
        pending = [t for t in tasks if t.case.case_id not in before]
        for task in pending:
            write_override_file(
                out / PARAMS_DIR / f'{task.case.case_id}.yaml', task.overrides, task.header
            )
        cluster = 'none (all cases finished before)'
        exec_wall, failed = 0.0, []
        if pending:
            with _cluster(workers, scheduler, client, security, dashboard) as (c, cluster):
                log(
                    f'[twin sweep] {spec.name}: {len(cases)} cases, {len(before)} finished '
                    f'before, {len(pending)} to run on {cluster}; rows in {out / CASES_DIR}'
                )
                c.run(_warm_up)  # imports the cores on every worker, outside the timing
                t_exec = time.perf_counter()
                _rows, failed = _execute(
                    c, pending, out, len(cases), len(before), log, on_case_done, retries, resubmits
                )
                exec_wall = time.perf_counter() - t_exec
        else:
            log(f'[twin sweep] {spec.name}: all {len(cases)} cases finished before')
        rows = finished_rows(out, ids)
        written: tuple[Path, ...] = ()
        if outputs and rows:
            written = write_outputs(spec, out, list(rows.values()))
    n_diverged = sum(1 for r in rows.values() if r['status'] == STATUS_DIVERGED)
    return SweepOutcome(
        out,
        len(cases),
        len(before),
        len(rows) - len(before),
        n_diverged,
        tuple(failed),
        exec_wall,
        time.perf_counter() - t0,
        cluster,
        written,
    )


def write_outputs(spec: SweepSpec, out: Path, rows: list[dict[str, Any]]) -> tuple[Path, ...]:
    """Tables (Parquet + CSV), ``summary.md`` and the figures of the finished rows."""
    from twin_analysis.sweep.plots import plot_metric_vs_parameter, plot_robustness
    from twin_analysis.sweep.table import pair_controllers, rows_to_frame, summary_markdown

    frame = rows_to_frame(spec, rows)
    pairs = pair_controllers(spec, frame)
    paths = []
    for name, table in (('results', frame), ('pairs', pairs)):
        if table.empty:
            continue
        for suffix, writer in (
            ('.parquet', lambda p, t=table: t.to_parquet(p, index=False)),
            ('.csv', lambda p, t=table: t.to_csv(p, index=False)),
        ):
            path = out / f'{name}{suffix}'
            atomic_write(path, writer)
            paths.append(path)
    summary = out / 'summary.md'
    atomic_write(summary, lambda p: p.write_text(summary_markdown(spec, frame, pairs)))
    paths.append(summary)
    figures = out / FIGURES_DIR
    figures.mkdir(exist_ok=True)
    for column in spec.metric_columns:
        paths += plot_metric_vs_parameter(spec, frame, column, figures / f'{column}.png')
    if spec.robustness_metric is not None and not pairs.empty:
        paths += plot_robustness(spec, pairs, figures / 'robustness.png')
    return tuple(paths)


def bench_sweep(
    spec: SweepSpec,
    worker_counts: tuple[int, ...] = (1, 2),
    *,
    out_root: str | Path | None = None,
    log: Callable[[str], None] = _stderr,
) -> dict[int, float]:
    """Cases per minute of ``spec`` on a local cluster with each number of workers.

    Each count runs the whole spec into a fresh directory; the rate is
    ``n_cases / exec_wall_s * 60`` (cluster start excluded, outputs not written).

    Returns
    -------
    dict
        ``{workers: cases_per_minute}``.
    """
    rates = {}
    with tempfile.TemporaryDirectory(prefix='twin-sweep-bench-', dir=out_root) as tmp:
        for n in worker_counts:
            outcome = run_sweep(
                spec, Path(tmp) / f'w{n}', workers=n, log=lambda _line: None, outputs=False
            )
            if not outcome.complete:
                raise RuntimeError(
                    f'bench_sweep: {len(outcome.failed)} cases failed with '
                    f'{n} workers: {outcome.failed[0][1]}'
                )
            rates[n] = outcome.n_run / outcome.exec_wall_s * 60.0
            log(
                f'[twin sweep bench] {n} worker(s): {outcome.n_run} cases in '
                f'{outcome.exec_wall_s:.1f} s = {rates[n]:.1f} cases/min'
            )
    return rates
