"""``twin sweep SPEC --out DIR``: parameter studies and Monte Carlo over in-process runs.

Every case of the spec runs :func:`twin_bringup.inprocess.run_inprocess` on a Dask worker
(a local cluster, or ``--scheduler ADDRESS``) and yields one row of metrics; a killed sweep
restarted with the same spec and ``DIR`` skips the finished cases (docs/sweep.md). Exit 0
when every case finished (a diverged run is a result), 1 when some failed (run again to
retry them), 2 for a bad spec or ``DIR`` (one line, before any case runs).
"""

from pathlib import Path
import sys


def add_parser(subparsers) -> None:
    sweep = subparsers.add_parser(
        'sweep',
        help='parameter study / Monte Carlo over in-process runs, local or on a '
        'Dask cluster (docs/sweep.md)',
    )
    sweep.add_argument(
        'spec',
        type=Path,
        help='sweep spec .yaml (e.g. ws/src/twin_analysis/config/sweeps/payload_stiffness.yaml)',
    )
    sweep.add_argument(
        '--out',
        type=Path,
        required=True,
        metavar='DIR',
        help='output directory (resumable: the same spec skips finished cases)',
    )
    sweep.add_argument(
        '--workers',
        type=int,
        default=None,
        metavar='N',
        help='worker processes of the local cluster (default: all cores)',
    )
    sweep.add_argument(
        '--scheduler',
        default=None,
        metavar='ADDRESS',
        help='use a running Dask scheduler (tls://host:8786) instead; needs '
        'TLS credentials (--tls-*, or distributed.comm.tls in the Dask config)',
    )
    sweep.add_argument('--tls-ca-file', type=Path, default=None, metavar='PEM')
    sweep.add_argument('--tls-cert', type=Path, default=None, metavar='PEM')
    sweep.add_argument('--tls-key', type=Path, default=None, metavar='PEM')
    sweep.add_argument(
        '--dashboard',
        action='store_true',
        help="serve the local cluster's Dask dashboard (on 127.0.0.1)",
    )
    sweep.add_argument(
        '--dry-run', action='store_true', help='validate the spec and list its cases; run nothing'
    )
    sweep.add_argument(
        '--bench',
        type=int,
        nargs='+',
        default=None,
        metavar='N',
        help='measure cases/min of the spec with N local workers each '
        '(temporary directories under DIR); writes no results',
    )
    sweep.set_defaults(func=_sweep)


def _sweep(args) -> int:
    from twin_analysis.sweep.cases import make_tasks
    from twin_analysis.sweep.runner import TlsFiles, bench_sweep, run_sweep, scheduler_security
    from twin_analysis.sweep.spec import SweepSpec, expand_cases

    if args.workers is not None and args.workers < 1:
        raise ValueError(f'--workers: expected an integer >= 1, found {args.workers}')
    if args.workers is not None and args.scheduler is not None:
        raise ValueError('--workers: not with --scheduler (the cluster has its own workers)')
    tls = [args.tls_ca_file, args.tls_cert, args.tls_key]
    security = None
    if any(tls) and args.scheduler is None:
        raise ValueError(
            '--tls-*: only with --scheduler (the local cluster makes its own credentials)'
        )
    if args.scheduler is not None:
        if any(tls) and not (args.tls_ca_file and args.tls_cert):
            raise ValueError('--tls-ca-file and --tls-cert: both needed')
        files = TlsFiles(args.tls_ca_file, args.tls_cert, args.tls_key) if any(tls) else None
        security = scheduler_security(args.scheduler, files)
    if args.dashboard and args.scheduler is not None:
        raise ValueError('--dashboard: only for the local cluster')
    spec = SweepSpec.from_file(args.spec)
    if not args.dry_run:
        from twin_common.output_paths import writable_parent

        writable_parent(args.out, '--out')
    if args.dry_run:
        cases = expand_cases(spec)
        make_tasks(spec, cases)
        print(
            f'{spec.name}: {len(cases)} cases ({spec.duration_s:g} s each), base '
            f'{", ".join(p.name for p in spec.base_files)}'
        )
        for case in cases:
            print(f'{case.index:>5} {case.case_id}  {case.label()}')
        return 0
    if args.bench is not None:
        if any(n < 1 for n in args.bench):
            raise ValueError(f'--bench: expected worker counts >= 1, found {args.bench}')
        args.out.mkdir(parents=True, exist_ok=True)
        rates = bench_sweep(spec, tuple(args.bench), out_root=args.out)
        for n, rate in rates.items():
            print(f'{n} worker(s): {rate:.1f} cases/min')
        return 0
    outcome = run_sweep(
        spec,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        security=security,
        dashboard=args.dashboard,
    )
    print(
        f'[twin sweep] {spec.name}: {outcome.n_run} cases run, {outcome.n_skipped} '
        f'finished before, {outcome.n_diverged} diverged, {len(outcome.failed)} failed; '
        f'{outcome.wall_s:.1f} s wall ({outcome.exec_wall_s:.1f} s running cases)',
        file=sys.stderr,
    )
    for path in outcome.outputs:
        print(f'wrote {path}')
    if outcome.failed:
        print(
            f'[twin sweep] {len(outcome.failed)} cases failed (first: '
            f'{outcome.failed[0][0]}: {outcome.failed[0][1]}); run the same command again '
            'to retry them',
            file=sys.stderr,
        )
        return 1
    return 0
