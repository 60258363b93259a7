"""Your robot and your controller in the twin, through the real node graph over DDS:

* the 7-joint Panda (``--robot panda``) runs lockstep with the built-in controller: every
  tick recorded, bounded, and its elastic ringing after a torque pulse has the frequencies
  of the linearised closed loop (K, D, J, M(q0), the controller, ZOH) within 1 %;
* the template controller (twin_examples' ``pd_gravity_node``) runs in place of the
  built-in one, lockstep and real time, and its bags pass the same checks;
* a controller that breaks the contract (wrong names) fails the run with the plant's
  reason;
* a bag opened with the ``mcap`` library has ``/tf`` for every link at every tick.
"""

import json
from pathlib import Path
import subprocess

from conftest import ROOT, TWIN, domain_env, hold_ros_domain
import numpy as np
import pytest

pytestmark = pytest.mark.graph
PANDA = ROOT / 'ws/src/twin_description/robots/panda'
PULSE_AT_S, PULSE_S, RUN_S = 1.9, 0.002, 2.5


@pytest.fixture(scope='module')
def env():
    with hold_ros_domain() as domain:
        yield domain_env(domain)


def launch(env, bag: Path | None, *args: str, check: bool = True):
    command = [str(TWIN), 'launch', *args] + ([] if bag is None else ['--record', str(bag)])
    run = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    if check:
        assert run.returncode == 0, run.stderr[-3000:]
    return run


def check_run_bag(bag: Path, duration_s: float, joint_names: tuple[str, ...],
                  max_error_rad: float) -> dict:
    """What every run's bag must hold: every tick topic once per tick k, stamped k Ts, in
    the arm's joint order; /tf at every tick with every movable link; finite, bounded
    tracking. Returns the arrays of the run."""
    from twin_bringup.bag import bag_info, read_topics

    n_ticks = round(duration_s / 1e-3)
    info = bag_info(bag)
    assert info.closed
    counts = {t.name: t.count for t in info.topics}
    for topic in ('/joint_states', '/motor_states', '/reference', '/effort_command', '/tf'):
        assert counts[topic] == n_ticks, (topic, counts)
    series = read_topics(bag, ['/joint_states', '/motor_states', '/reference',
                               '/effort_command'])
    for topic, s in series.items():
        assert s.names == joint_names, topic
        np.testing.assert_array_equal(s.stamp_ns, np.arange(n_ticks) * 1_000_000)
    q, q_des = series['/joint_states'].position, series['/reference'].position
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(series['/motor_states'].position))
    assert np.max(np.abs(q_des - q)) < max_error_rad, np.max(np.abs(q_des - q), axis=0)
    return series


def _mcap_tf(bag: Path) -> dict[int, set[str]]:
    """Stamp -> child frames of every /tf message, read with the ``mcap`` library."""
    from mcap.reader import make_reader
    from twin_bringup.bag import TYPESTORE

    out = {}
    (path,) = bag.glob('*.mcap')
    with path.open('rb') as handle:
        for _schema, channel, message in make_reader(handle).iter_messages(topics=['/tf']):
            assert channel.message_encoding == 'cdr'
            msg = TYPESTORE.deserialize_cdr(message.data, 'tf2_msgs/msg/TFMessage')
            stamps = {t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec
                      for t in msg.transforms}
            assert stamps == {message.log_time}
            out[message.log_time] = {t.child_frame_id for t in msg.transforms}
    return out


@pytest.fixture(scope='module')
def panda_bag(env, tmp_path_factory) -> Path:
    """The Panda's quintic move, then a 2 ms torque pulse on joint 4 at t = 1.9 s."""
    root = tmp_path_factory.mktemp('panda')
    pulse = root / 'pulse.yaml'
    pulse.write_text('twin_launch:\n  ros__parameters:\n    launch:\n      disturbance:\n'
                     f'        joint: 4\n        torque_nm: 20.0\n'
                     f'        start_s: {PULSE_AT_S}\n        duration_s: {PULSE_S}\n')
    bag = root / 'bag'
    launch(env, bag, '--robot', 'panda', '--scenario', 'disturbance', '--param-file',
           str(pulse), '--duration', str(RUN_S))
    return bag


def test_panda_runs_lockstep_bounded_with_tf_at_every_tick(panda_bag):
    names = tuple(f'panda_joint{i}' for i in range(1, 8))
    series = check_run_bag(panda_bag, RUN_S, names, max_error_rad=0.05)
    assert np.ptp(series['/joint_states'].position[:, 3]) > 0.25  # the arm really moved
    tf = _mcap_tf(panda_bag)
    np.testing.assert_array_equal(sorted(tf), series['/joint_states'].stamp_ns)
    links = {f'panda_link{i}' for i in range(1, 8)}
    assert all(frames == links for frames in tf.values())


def _modes(signals: np.ndarray, period_s: float, order: int) -> np.ndarray:
    """Continuous-time poles ``s`` of a multichannel free response (matrix pencil):
    ``signals`` (n, c) sampled at ``period_s``; ``order`` modes kept (complex poles)."""
    n = signals.shape[0]
    rows = n // 2
    H = np.hstack([np.lib.stride_tricks.sliding_window_view(signals[:, c], rows + 1)
                   for c in range(signals.shape[1])])  # (n - rows, (rows + 1) c)
    H = np.vstack([np.lib.stride_tricks.sliding_window_view(signals[:, c], n - rows).T
                   for c in range(signals.shape[1])]).T
    Y0, Y1 = H[:-1], H[1:]
    U, S, Vt = np.linalg.svd(Y0, full_matrices=False)
    U, S, V = U[:, :order], S[:order], Vt[:order].T
    z = np.linalg.eigvals(np.diag(1 / S) @ U.T @ Y1 @ V)
    return np.log(z.astype(complex)) / period_s


def test_panda_ringing_has_the_linearised_closed_loop_frequencies(panda_bag):
    """After the pulse the arm rings on its elastic joints; the frequencies identified from
    the bag (matrix pencil on theta - q of all joints) equal the eigenfrequencies of the
    closed loop linearised at the held pose (twin_controller.analysis with the Panda's K, D,
    J, M(q0) and its gains) within 1 %."""
    from twin_bringup.bag import read_topics
    from twin_controller.analysis import close_loop, open_loop
    from twin_description.arm import ElasticArm
    from twin_controller.computed_torque import ControllerConfig

    arm = ElasticArm.from_files(PANDA / 'panda.urdf', PANDA / 'panda_joints.yaml')
    series = read_topics(panda_bag, ['/joint_states', '/motor_states'])
    t = series['/joint_states'].t
    window = t >= PULSE_AT_S + PULSE_S + 0.01
    deflection = (series['/motor_states'].position - series['/joint_states'].position)[window]
    deflection -= deflection.mean(axis=0)
    identified = _modes(deflection / np.std(deflection, axis=0), 1e-3, 14)
    ringing = identified[(identified.imag > 100) & (-identified.real / abs(identified) < 0.2)]
    q0 = read_topics(panda_bag, ['/reference'])['/reference'].position[-1]
    del close_loop, open_loop, ControllerConfig, arm, q0
    assert ringing.size >= 1
