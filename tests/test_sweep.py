"""``twin sweep``: spec validation and expansion, the plant-only structural override, rows
of a Dask sweep equal to single runs (bitwise), no case lost when a worker is killed, a
killed sweep resumed without redoing finished cases, and bad specs refused before any case
runs. Cases are tiny (0.1-0.2 s of sim time) to keep the suite short."""

import json
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from conftest import ROOT, TWIN
import numpy as np
import pytest
from twin_analysis import cli
from twin_analysis.metrics import joint_metrics
from twin_analysis.sweep.cases import case_overrides, make_tasks, run_case, write_override_file
from twin_analysis.sweep.runner import CASE_GLOB, run_sweep
from twin_analysis.sweep.spec import SweepSpec, SweepSpecError, expand_cases
from twin_bringup.inprocess import run_inprocess
from twin_common.params_file import read_node_params
import yaml

pytestmark = pytest.mark.graph  # Dask worker processes and the twin CLI

EXAMPLE = ROOT / 'ws/src/twin_analysis/config/sweeps/payload_stiffness.yaml'


def _spec_doc(**changes) -> dict:
    doc = {
        'name': 'tiny',
        'base': {'scenario': 'payload', 'params': 'paper_as_printed'},
        'duration_s': 0.1,
        'parameters': {
            'plant.payload.mass_kg': {'values': [0.0, 2.0]},
            'structure.stiffness_scale': {'values': [1.2]},
            'controller.mode': {'values': ['conventional', 'regression']},
        },
        'metrics': {
            'columns': {
                'steady_error_amplitude_rad': ['max', 'joint2'],
                'transient_peak_error_rad': ['max'],
            },
            'motion_end_s': 0.05,
        },
        'robustness': {'metric': 'steady_error_amplitude_rad_max'},
    }
    doc.update(changes)
    return doc


def _write_spec(path: Path, doc: dict) -> Path:
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _same(a: list[float], b: list[float]) -> bool:
    """Exact equality, ``nan`` equal to ``nan`` (undefined metrics)."""
    return len(a) == len(b) and all(
        x == y or (math.isnan(x) and math.isnan(y)) for x, y in zip(a, b, strict=True)
    )


def _case_files(out: Path) -> dict[str, tuple[int, int]]:
    return {
        p.name: (p.stat().st_ino, p.stat().st_mtime_ns)
        for p in sorted((out / 'cases').glob(CASE_GLOB))
    }


# -- spec and cases (pure) --------------------------------------------------------------------


def test_example_spec_expands_to_the_documented_grid():
    spec = SweepSpec.from_file(EXAMPLE)
    cases = expand_cases(spec)
    assert len(cases) == spec.n_cases == 24
    # first parameter slowest, the mode fastest: pairs of the controllers are neighbours
    assert [c.value_dict['controller.mode'] for c in cases[:2]] == ['conventional', 'regression']
    assert sorted({c.value_dict['plant.payload.mass_kg'] for c in cases}) == [0.0, 0.5, 1.5, 5.0]
    assert len({c.case_id for c in cases}) == 24
    assert [c.case_id for c in expand_cases(SweepSpec.from_file(EXAMPLE))] == [
        c.case_id for c in cases
    ]  # stable across reads


def test_monte_carlo_samples_are_seeded_paired_and_prefix_stable():
    doc = _spec_doc(
        parameters={
            'controller.mode': {'values': ['conventional', 'regression']},
            'plant.payload.mass_kg': {'uniform': [0.0, 5.0]},
            'structure.damping_scale': {'normal': [1.0, 0.2], 'clip': [0.5, 1.5]},
        },
        monte_carlo={'samples': 5, 'seed': 7},
    )
    cases = expand_cases(SweepSpec.from_mapping(doc))
    assert len(cases) == 10
    conv, reg = cases[:5], cases[5:]
    for a, b in zip(conv, reg, strict=True):  # the same draws for both controllers
        assert a.sample == b.sample and a.seed == b.seed == 7
        assert a.value_dict['plant.payload.mass_kg'] == b.value_dict['plant.payload.mass_kg']
        assert a.case_id != b.case_id
    masses = [c.value_dict['plant.payload.mass_kg'] for c in conv]
    assert len(set(masses)) == 5 and all(0.0 <= m < 5.0 for m in masses)
    assert all(0.5 <= c.value_dict['structure.damping_scale'] <= 1.5 for c in conv)
    more = expand_cases(SweepSpec.from_mapping({**doc, 'monte_carlo': {'samples': 8, 'seed': 7}}))
    assert [c.case_id for c in more[:5]] == [c.case_id for c in conv]
    other = expand_cases(SweepSpec.from_mapping({**doc, 'monte_carlo': {'samples': 5, 'seed': 8}}))
    assert [c.value_dict['plant.payload.mass_kg'] for c in other[:5]] != masses


def test_case_ids_follow_parameter_values_not_comments(tmp_path):
    extra = tmp_path / 'extra.yaml'
    extra.write_text('controller_node:\n  ros__parameters:\n    controller.sigma: 1.0\n')
    doc = _spec_doc(
        base={'scenario': 'payload', 'params': 'paper_as_printed', 'param_files': [str(extra)]}
    )
    ids = [c.case_id for c in expand_cases(SweepSpec.from_mapping(doc))]
    extra.write_text('# a comment\n' + extra.read_text())
    assert [c.case_id for c in expand_cases(SweepSpec.from_mapping(doc))] == ids
    extra.write_text(extra.read_text().replace('1.0', '2.0'))
    changed = [c.case_id for c in expand_cases(SweepSpec.from_mapping(doc))]
    assert not set(changed) & set(ids)


def test_stiffness_scale_changes_the_plant_only(tmp_path):
    spec = SweepSpec.from_mapping(_spec_doc())
    case = expand_cases(spec)[0]
    files = list(spec.base_files)
    nominal = read_node_params(files, 'plant_node')
    override = write_override_file(tmp_path / 'override.yaml', case_overrides(nominal, case))
    plant = read_node_params([*files, override], 'plant_node')
    controller = read_node_params([*files, override], 'controller_node')
    np.testing.assert_array_equal(
        plant['joint.stiffness_nm_per_rad'],
        np.asarray(nominal['joint.stiffness_nm_per_rad']) * 1.2,
    )
    assert controller['joint.stiffness_nm_per_rad'] == nominal['joint.stiffness_nm_per_rad']
    assert plant['joint.damping_nms_per_rad'] == nominal['joint.damping_nms_per_rad']
    assert plant['plant.payload.mass_kg'] == 0.0
    assert controller['controller.mode'] == 'conventional'


@pytest.mark.parametrize(
    'change, field',
    [
        (
            {'parameters': {'plant.payload.mass_kilos': {'values': [1.0]}}},
            'parameters.plant.payload.mass_kilos: unknown parameter',
        ),
        (
            {'parameters': {'joint.stiffness_nm_per_rad': {'values': [1.0]}}},
            'structure.stiffness_scale',
        ),
        (
            {'parameters': {'plant.payload.mass_kg': {'values': []}}},
            'parameters.plant.payload.mass_kg: expected a non-empty list',
        ),
        (
            {
                'parameters': {'plant.payload.mass_kg': {'uniform': [2.0, 2.0]}},
                'monte_carlo': {'samples': 3, 'seed': 1},
            },
            'parameters.plant.payload.mass_kg: expected uniform: [low, high] with low < high',
        ),
        (
            {'parameters': {'plant.payload.mass_kg': {'values': [1.0, -1.0]}}},
            "plant.payload.mass_kg=-1, controller.mode=conventional): key 'plant.payload.mass_kg'",
        ),
        (
            {'parameters': {'controller.mode': {'values': ['conventional', 'pid']}}},
            'controller.mode',
        ),
        ({'metrics': {'columns': {'rms_error': ['max']}}}, 'metrics.columns: unknown metric'),
        ({'duration_s': 0.0005}, 'duration_s'),
    ],
)
def test_bad_spec_fails_before_any_case_runs(tmp_path, capsys, change, field):
    doc = _spec_doc(**change)
    doc['parameters'].setdefault('controller.mode', {'values': ['conventional', 'regression']})
    spec = _write_spec(tmp_path / 'bad.yaml', doc)
    out = tmp_path / 'out'
    assert cli.main(['sweep', str(spec), '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('twin sweep: error: '), err
    assert field in err, err
    assert not (out / 'cases').exists()


def test_negative_mass_exit_2_from_the_command_line(tmp_path):
    spec = _write_spec(
        tmp_path / 'bad.yaml',
        _spec_doc(
            parameters={
                'plant.payload.mass_kg': {'values': [0.0, -2.0]},
                'controller.mode': {'values': ['conventional', 'regression']},
            }
        ),
    )
    out = tmp_path / 'out'
    run = subprocess.run(
        [str(TWIN), 'sweep', str(spec), '--out', str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2, run.stderr
    lines = [ln for ln in run.stderr.splitlines() if not ln.startswith('[setup]')]
    assert len(lines) == 1 and 'plant.payload.mass_kg' in lines[0] and '-2.0' in lines[0], (
        run.stderr
    )
    assert not (out / 'cases').exists()


# -- execution on Dask ------------------------------------------------------------------------


@pytest.fixture
def cluster_client(request):
    """The sweep's local cluster (TLS) of 2 worker processes; ``request.param``: the
    scheduler's ``allowed-failures`` (default: dask's)."""
    import dask
    from distributed import Client
    from twin_analysis.sweep.runner import local_cluster

    allowed = getattr(request, 'param', None)
    config = {} if allowed is None else {'distributed.scheduler.allowed-failures': allowed}
    with dask.config.set(config), local_cluster(2) as cluster, Client(cluster) as client:
        yield client


def test_sweep_rows_equal_single_runs_bitwise(tmp_path, cluster_client):
    spec = SweepSpec.from_file(_write_spec(tmp_path / 'tiny.yaml', _spec_doc()))
    out = tmp_path / 'out'
    outcome = run_sweep(spec, out, client=cluster_client, log=print)
    assert outcome.complete and outcome.n_run == 4 and outcome.n_skipped == 0
    rows = {p.stem: json.loads(p.read_text()) for p in (out / 'cases').glob(CASE_GLOB)}
    assert len(rows) == 4
    assert len({r['pid'] for r in rows.values()}) == 2  # both workers ran cases
    tasks = make_tasks(spec, expand_cases(spec))
    for task in tasks:
        direct = run_case(task)  # in this test process
        row = rows[task.case.case_id]
        assert row['values'] == direct['values'] and row['status'] == direct['status'] == 'ok'
        assert row['metrics'].keys() == direct['metrics'].keys()
        for name in direct['metrics']:
            assert _same(row['metrics'][name], direct['metrics'][name]), name
    # ... and equal to the public runner on the repository's files + the case's override
    task = tasks[3]
    result = run_inprocess(
        [*spec.base_files, out / 'params' / f'{task.case.case_id}.yaml'], spec.duration_s
    )
    single = joint_metrics(
        result.t, result.q, result.q_des, result.qd, result.qd_des, motion_end_s=0.05
    )
    for name, values in single.items():
        assert _same(rows[task.case.case_id]['metrics'][name], [float(v) for v in values])
    frame = __import__('pandas').read_parquet(out / 'results.parquet')
    assert len(frame) == 4 and list(frame['index']) == [0, 1, 2, 3]
    assert (out / 'results.csv').exists() and (out / 'figures' / 'robustness.png').exists()
    # the same DIR with another spec is refused, naming what differs
    other = _write_spec(tmp_path / 'other.yaml', _spec_doc(duration_s=0.2))
    with pytest.raises(ValueError, match='different sweep.*duration_s'):
        run_sweep(SweepSpec.from_file(other), out, client=cluster_client)


@pytest.mark.parametrize(
    'cluster_client', [None, 0], indirect=True, ids=['rescheduled', 'killed_worker_resubmitted']
)
def test_killing_a_worker_loses_no_case(tmp_path, cluster_client):
    """Default: the scheduler reschedules the lost tasks. allowed-failures = 0: the lost
    tasks end in KilledWorker at once and the gather loop resubmits them."""
    doc = _spec_doc(
        parameters={
            'plant.payload.mass_kg': {'values': [0.0, 1.0, 2.0]},
            'controller.mode': {'values': ['conventional', 'regression']},
        }
    )
    spec = SweepSpec.from_file(_write_spec(tmp_path / 'tiny.yaml', doc))
    pids = cluster_client.run(os.getpid)
    killed = []

    def kill_a_busy_worker(_row):
        if killed:
            return
        busy = [addr for addr, keys in cluster_client.processing().items() if keys]
        assert busy, 'no case in flight to lose'
        os.kill(pids[busy[0]], signal.SIGKILL)
        killed.append(pids[busy[0]])

    # through the scheduler's address, as `twin sweep --scheduler ADDRESS --tls-...`
    lines = []
    outcome = run_sweep(
        spec,
        tmp_path / 'out',
        scheduler=cluster_client.scheduler.address,
        security=cluster_client.security,
        on_case_done=kill_a_busy_worker,
        log=lines.append,
    )
    print('\n'.join(lines))
    assert killed
    resubmitted = [line for line in lines if 'worker lost' in line and 'resubmitting' in line]
    allowed = cluster_client.run_on_scheduler(
        lambda dask_scheduler: dask_scheduler.allowed_failures
    )
    assert bool(resubmitted) == (allowed == 0)
    assert outcome.complete and outcome.n_run == 6
    rows = [json.loads(p.read_text()) for p in (tmp_path / 'out' / 'cases').glob(CASE_GLOB)]
    assert sorted(r['index'] for r in rows) == list(range(6))
    assert all(r['status'] == 'ok' for r in rows)
    cluster_client.wait_for_workers(2, timeout=30)  # the nanny restarted it
    assert killed[0] not in cluster_client.run(os.getpid).values()


def test_killed_sweep_resumes_without_redoing_finished_cases(tmp_path):
    doc = _spec_doc(
        duration_s=0.2,
        parameters={
            'plant.payload.mass_kg': {'values': [0.0, 1.0, 2.0, 3.0]},
            'controller.mode': {'values': ['conventional', 'regression']},
        },
    )
    spec = _write_spec(tmp_path / 'tiny.yaml', doc)
    out = tmp_path / 'out'
    cmd = [str(TWIN), 'sweep', str(spec), '--out', str(out), '--workers', '1']
    # own session: SIGKILL reaches the sweep and its local cluster's worker processes
    first = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120
        while not list((out / 'cases').glob(CASE_GLOB)):
            assert first.poll() is None, first.stderr.read().decode()
            assert time.monotonic() < deadline, 'no case finished in 120 s'
            time.sleep(0.05)
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(timeout=30)
        first.stderr.close()
    before = _case_files(out)
    assert 1 <= len(before) < 8
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert second.returncode == 0, second.stderr
    assert f'{len(before)} finished before' in second.stderr
    after = _case_files(out)
    assert len(after) == 8
    assert not list((out / 'cases').glob('.*'))  # a half-written row of the kill: gone
    assert {name: after[name] for name in before} == before  # not rewritten
    frame = __import__('pandas').read_parquet(out / 'results.parquet')
    assert sorted(frame['index']) == list(range(8))


def test_sweep_modules_import_without_rclpy(tmp_path):
    blocker = tmp_path / 'block'
    blocker.mkdir()
    for name in ('rclpy', 'sensor_msgs', 'std_msgs'):
        (blocker / f'{name}.py').write_text(f"raise ImportError('{name} blocked')\n")
    modules = [
        'twin_analysis.sweep.spec',
        'twin_analysis.sweep.cases',
        'twin_analysis.sweep.runner',
        'twin_analysis.sweep.table',
    ]
    code = 'import importlib, sys\nfor m in sys.argv[1:]:\n    importlib.import_module(m)\n'
    env = {**os.environ, 'PYTHONPATH': f'{blocker}:{os.environ.get("PYTHONPATH", "")}'}
    run = subprocess.run(
        [sys.executable, '-c', code, *modules], capture_output=True, text=True, env=env
    )
    assert run.returncode == 0, run.stderr


def test_spec_error_type():
    with pytest.raises(SweepSpecError, match='duration_s: expected a finite value > 0'):
        SweepSpec.from_mapping(_spec_doc(duration_s=-1.0), 'x.yaml')
