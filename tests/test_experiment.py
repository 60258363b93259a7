"""``twin experiment paper`` and ``twin analyze`` end to end through the real node graph.

A shortened experiment (no load, both controller modes, the printed parameter set, 2.5 s)
runs as a user runs it; its metrics are checked against values computed here from the raw
bags with rosbags and plain numpy (not through twin_analysis.metrics or .analysis).
"""

import json
from pathlib import Path
import struct
import subprocess

from conftest import TWIN, domain_env, hold_ros_domain
import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

DURATION_S = 2.5
MOTION_END_S = 1.5  # ws/src/trajectory/config/reference.yaml: one 1.5 s quintic
TIMEOUT_S = 400
RUNS = ('paper_as_printed-no_load-conventional', 'paper_as_printed-no_load-regression')
EXPERIMENT = (
    'experiment',
    'paper',
    '--scenarios',
    'no_load',
    '--sets',
    'paper_as_printed',
    '--duration',
    str(DURATION_S),
)


@pytest.fixture(scope='module')
def env():
    with hold_ros_domain() as domain:
        yield domain_env(domain)


@pytest.fixture(scope='module')
def experiment(env, tmp_path_factory):
    out = tmp_path_factory.mktemp('experiment') / 'out'
    run = subprocess.run(
        [str(TWIN), *EXPERIMENT, '--out', str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return out, run


def _raw_bag(bag: Path) -> dict[str, np.ndarray]:
    """t, q, q_des from /joint_states and /reference on common stamps, read directly."""
    store = get_typestore(Stores.ROS2_JAZZY)
    rows = {'/joint_states': {}, '/reference': {}}
    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic in rows]
        for connection, _ts, data in reader.messages(connections=connections):
            msg = store.deserialize_cdr(data, connection.msgtype)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            if connection.topic == '/joint_states':
                rows['/joint_states'][stamp] = np.asarray(msg.position, dtype=float)
            else:
                rows['/reference'][stamp] = np.asarray(msg.points[0].positions, dtype=float)
    stamps = sorted(set(rows['/joint_states']) & set(rows['/reference']))
    return {
        't': np.asarray(stamps) / 1e9,
        'q': np.array([rows['/joint_states'][s] for s in stamps]),
        'q_des': np.array([rows['/reference'][s] for s in stamps]),
    }


def _settling_time(t, q, q_f, q_0, band=0.02) -> np.ndarray:
    out = []
    for j in range(6):
        outside = np.abs(q[:, j] - q_f[j]) > band * abs(q_f[j] - q_0[j])
        last = np.nonzero(outside)[0]
        out.append(t[0] if last.size == 0 else t[last[-1] + 1])
    return np.asarray(out) - t[0]


def test_outputs_exist(experiment):
    out, run = experiment
    assert (out / 'report.md').stat().st_size > 2000
    for name in RUNS:
        assert (out / 'bags' / name / 'bag' / 'metadata.yaml').exists()
        record = json.loads((out / 'bags' / name / 'run.json').read_text())
        assert record['status'] == 'complete' and record['ticks'] == DURATION_S * 1000
    # every line of a run carries its index and name: the launcher's (progress lines only
    # on runs longer than a second of wall time), and the run's last line
    first, second = (f'[{i}/2 {name}] ' for i, name in enumerate(RUNS, 1))
    assert f'{first}ROS domain ' in run.stderr and '[twin launch]' not in run.stderr
    assert f'{first}complete: {DURATION_S:.3f} s sim in ' in run.stderr
    assert f'{second}complete: {DURATION_S:.3f} s sim in ' in run.stderr
    pngs = sorted((out / 'figures').glob('*.png'))
    assert len(pngs) == 3
    for png in pngs:
        head = png.read_bytes()[:24]
        assert head[:8] == b'\x89PNG\r\n\x1a\n', png
        width, height = struct.unpack('>II', head[16:24])
        assert 800 <= width <= 1400 and 400 <= height <= 900, (png, width, height)
        assert 10_000 < png.stat().st_size < 200_000, png
        assert f'figures/{png.name}' in (out / 'report.md').read_text()


def test_metrics_match_the_raw_bags(experiment):
    out, _run = experiment
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['results']['paper_as_printed']['no_load'] == {
        'conventional': RUNS[0],
        'regression': RUNS[1],
    }
    for name in RUNS:
        raw = _raw_bag(out / 'bags' / name / 'bag')
        t, q, q_des = raw['t'], raw['q'], raw['q_des']
        assert t.size == DURATION_S * 1000
        summary = metrics['runs'][name]
        got = summary['metrics']
        assert summary['motion_end_s'] == pytest.approx(MOTION_END_S, abs=1e-9)
        assert summary['disturbance_start_s'] is None
        e = np.abs(q_des - q)
        transient = e[t < MOTION_END_S + 0.5].max(axis=0)
        np.testing.assert_allclose(
            [got['transient_peak_error_rad'][f'joint{j + 1}'] for j in range(6)],
            transient,
            rtol=1e-12,
        )
        settling = _settling_time(t, q, q_des[-1], q[0])
        np.testing.assert_allclose(
            [got['settling_time_s'][f'joint{j + 1}'] for j in range(6)], settling, atol=1e-9
        )
        steady = t >= MOTION_END_S + 0.5  # the default window of a 2.5 s run: [2.0, 2.5]
        np.testing.assert_allclose(
            [got['steady_pp_rad'][f'joint{j + 1}'] for j in range(6)],
            np.ptp(q[steady], axis=0),
            rtol=1e-12,
        )


def test_no_load_settles_without_overshoot(experiment):
    out, _run = experiment
    metrics = json.loads((out / 'metrics.json').read_text())
    for name in RUNS:
        raw = _raw_bag(out / 'bags' / name / 'bag')
        step = raw['q_des'][-1] - raw['q'][0]
        beyond = np.max(np.sign(step) * (raw['q'] - raw['q_des'][-1]), axis=0) / np.abs(step)
        assert np.all(beyond < 1e-4), beyond  # < 0.01 % of the step
        settling = np.asarray(list(metrics['runs'][name]['metrics']['settling_time_s'].values()))
        assert np.all(settling <= 2.0) and np.all(settling > 1.0), settling
    assert (
        '| settle to the target (2 % band), all joints [s] | within 1.5 – 2 |'
        in (out / 'report.md').read_text()
    )


def _own_lines(stderr: str) -> list[str]:
    """stderr without scripts/setup's build lines (it rebuilds when sources changed)."""
    return [
        line
        for line in stderr.splitlines()
        if line.startswith('twin ') or line.startswith('Traceback')
    ]


def test_refuses_to_overwrite_runs(experiment, env):
    out, _run = experiment
    run = subprocess.run(
        [str(TWIN), *EXPERIMENT, '--out', str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    lines = _own_lines(run.stderr)
    assert len(lines) == 1 and 'use --force' in lines[0] and RUNS[0] in lines[0], run.stderr


def test_analyze_a_hand_recorded_bag(env, tmp_path):
    bag = tmp_path / 'by_hand'
    launch = subprocess.run(
        [str(TWIN), 'launch', '--duration', '1.0', '--record', str(bag)],
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert launch.returncode == 0, launch.stderr[-3000:]
    out = tmp_path / 'analysis'
    run = subprocess.run(
        [str(TWIN), 'analyze', str(bag), '--out', str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    metrics = json.loads((out / 'metrics.json').read_text())
    summary = metrics['runs']['by_hand']
    assert summary['status'] == 'complete' and summary['ticks'] == 1000
    # the controller mode comes from the launcher's logs next to the bag: the default
    assert summary['controller'] in ('regression', 'unknown')
    raw = _raw_bag(bag)
    peak = np.abs(raw['q_des'] - raw['q']).max(axis=0)  # a 1 s run is all transient
    np.testing.assert_allclose(
        list(summary['metrics']['transient_peak_error_rad'].values()), peak, rtol=1e-12
    )
    assert len(list((out / 'figures').glob('*.png'))) == 3
    assert (out / 'report.md').exists()


def test_analyze_bad_bag_path(env, tmp_path):
    run = subprocess.run(
        [str(TWIN), 'analyze', str(tmp_path / 'missing'), '--out', str(tmp_path / 'x')],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    lines = _own_lines(run.stderr)
    assert len(lines) == 1 and 'no such bag' in lines[0], run.stderr


# -- the pure parts, no graph ------------------------------------------------------------


def test_motion_end_and_disturbance_start_from_arrays():
    from twin_analysis.analysis import disturbance_start, motion_end

    t = np.arange(0, 3000) * 1e-3
    qd_des = np.zeros((t.size, 6))
    qd_des[:1500, 2] = np.sin(np.pi * t[:1500] / 1.5)  # moving until t = 1.499 s
    assert motion_end(t, qd_des) == pytest.approx(1.5)
    assert motion_end(t, np.zeros_like(qd_des)) == 0.0
    disturbance = np.zeros((t.size, 6))
    assert disturbance_start(t, disturbance) is None
    disturbance[2000:, 1] = 10.0
    assert disturbance_start(t, disturbance) == pytest.approx(2.0)


def test_run_metadata_from_run_json_and_logs(tmp_path):
    from twin_analysis.analysis import run_metadata

    bag = tmp_path / 'bag'
    bag.mkdir()
    logs = tmp_path / 'bag.logs'
    logs.mkdir()
    (logs / 'launch_overrides.yaml').write_text(
        'controller_node:\n  ros__parameters:\n    controller.mode: conventional\n'
    )
    (logs / 'plant_run.json').write_text(
        json.dumps(
            {
                'status': 'diverged',
                'divergence': {
                    'time_s': 3.012,
                    'joint': 'joint6',
                    'quantity': '|q|',
                    'value': 1e3,
                    'message': 'plant diverged at t=3.012000 s: |q| of joint6 = 1e3',
                },
            }
        )
    )
    meta = run_metadata(bag)
    assert meta['controller'] == 'conventional' and meta['status'] == 'diverged'
    assert meta['diverged_at_s'] == pytest.approx(3.012)
    (tmp_path / 'run.json').write_text(
        json.dumps({'bag': 'bag', 'scenario': 'payload', 'parameter_set': 'paper_as_printed'})
    )
    meta = run_metadata(bag)
    assert (meta['scenario'], meta['parameter_set'], meta['status']) == (
        'payload',
        'paper_as_printed',
        'diverged',
    )
    # a run.json naming another bag is not this bag's
    (tmp_path / 'run.json').write_text(json.dumps({'bag': 'other', 'scenario': 'x'}))
    assert run_metadata(bag)['scenario'] == 'unknown'


def test_plan_runs_and_overwrite_checks(tmp_path):
    from twin_analysis.experiment import ExperimentError, check_outputs, plan_runs, run_dir

    runs = plan_runs(['no_load', 'payload'], ['paper_as_printed'])
    assert [r.name for r in runs] == [
        'paper_as_printed-no_load-conventional',
        'paper_as_printed-no_load-regression',
        'paper_as_printed-payload-conventional',
        'paper_as_printed-payload-regression',
    ]
    with pytest.raises(
        ExperimentError,
        match=r'--scenarios: expected names from .* found '
        r"\['nope'\]",
    ):
        plan_runs(['nope'])
    with pytest.raises(ExperimentError, match='--controllers: expected at least one'):
        plan_runs(controllers=[])
    existing = run_dir(tmp_path, runs[0])
    existing.mkdir(parents=True)
    (existing / 'run.json').write_text('{}')
    with pytest.raises(ExperimentError, match='use --force'):
        check_outputs(tmp_path, runs, force=False)
    check_outputs(tmp_path, runs, force=True)
    assert not existing.exists()


def test_report_verdict_rules():
    from twin_analysis.report import _range_verdict, _reduction_verdict

    inside = np.array([0.05, 0.06, 0.07])
    assert _range_verdict(inside, (0.04, 0.08)) == 'holds'
    assert _range_verdict(np.array([0.05, 0.2]), (0.04, 0.08)).startswith('partly (1/2')
    assert _range_verdict(np.array([0.2, 0.3]), (0.04, 0.08)) == 'does not hold (all above)'
    # "some joints exceed 0.10 rad": one is enough
    assert _range_verdict(np.array([0.01, 0.2]), (0.10, np.inf)).startswith('holds (1/2')
    assert _range_verdict(np.array([0.01, 0.02]), (0.10, np.inf)) == 'does not hold (all below)'
    assert _reduction_verdict(np.array([55.0, 70.0]), (50.0, 65.0)) == 'holds'
    assert _reduction_verdict(np.array([90.0, 95.0]), (50.0, 65.0)).startswith('holds (beyond')
    assert _reduction_verdict(np.array([10.0, 70.0]), (50.0, 65.0)).startswith('partly')
    assert _reduction_verdict(np.array([-10.0, -70.0]), (50.0, 65.0)).startswith('does not hold')
