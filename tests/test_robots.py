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
import sys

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


def check_run_bag(
    bag: Path, duration_s: float, joint_names: tuple[str, ...], max_error_rad: float
) -> dict:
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
    series = read_topics(bag, ['/joint_states', '/motor_states', '/reference', '/effort_command'])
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
            stamps = {
                t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec for t in msg.transforms
            }
            assert stamps == {message.log_time}
            out[message.log_time] = {t.child_frame_id for t in msg.transforms}
    return out


@pytest.fixture(scope='module')
def panda_bag(env, tmp_path_factory) -> Path:
    """The Panda's quintic move, then a 2 ms torque pulse on joint 4 at t = 1.9 s."""
    root = tmp_path_factory.mktemp('panda')
    pulse = root / 'pulse.yaml'
    pulse.write_text(
        'twin_launch:\n  ros__parameters:\n    launch:\n      disturbance:\n'
        f'        joint: 4\n        torque_nm: 20.0\n'
        f'        start_s: {PULSE_AT_S}\n        duration_s: {PULSE_S}\n'
    )
    bag = root / 'bag'
    launch(
        env,
        bag,
        '--robot',
        'panda',
        '--scenario',
        'disturbance',
        '--param-file',
        str(pulse),
        '--duration',
        str(RUN_S),
    )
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
    """Continuous-time poles ``s = ln(z) / Ts`` of a multichannel free response by the
    matrix pencil method: ``signals`` (n, c), ``order`` singular values kept."""
    window = signals.shape[0] // 2
    hankels = [
        np.lib.stride_tricks.sliding_window_view(signals[:, c], window + 1)
        for c in range(signals.shape[1])
    ]
    Y0 = np.hstack([h[:, :-1] for h in hankels]).T
    Y1 = np.hstack([h[:, 1:] for h in hankels]).T
    U, S, Vt = np.linalg.svd(Y0, full_matrices=False)
    U, S, V = U[:, :order], S[:order], Vt[:order].T
    z = np.linalg.eigvals(np.diag(1 / S) @ U.T @ Y1 @ V)
    return np.log(z.astype(complex)) / period_s


def test_panda_ringing_has_the_linearised_closed_loop_frequencies(panda_bag):
    """After the pulse the arm rings on its elastic joints. The frequencies identified from
    the bag (matrix pencil on theta - q of the seven joints) equal, within 1 %, the
    eigenfrequencies of the closed loop linearised at the held pose: K, D, J of the joints
    file, M(q0) of the URDF, the controller's gains and motor damping, zero-order hold
    (twin_controller.analysis)."""
    from twin_bringup.bag import read_topics
    from twin_bringup.scenarios import param_files
    from twin_common.params_file import read_node_params
    from twin_controller.analysis import LoopGains, linearise
    from twin_controller.computed_torque import ControllerConfig
    from twin_description.arm import ElasticArm, robot_files

    files = robot_files('panda')
    arm = ElasticArm.from_files(files.urdf, files.joints)
    config = ControllerConfig.from_params(
        read_node_params(param_files(None, 'no_load', (), (files, arm)), 'controller_node'), arm
    )
    series = read_topics(panda_bag, ['/joint_states', '/motor_states', '/reference'])
    q0 = series['/reference'].position[-1]
    loop = linearise(
        arm,
        q0,
        LoopGains.from_config(config),
        1e-3,
        friction_viscous_nms_per_rad=arm.friction_viscous_nms_per_rad,
    )
    s = np.log(np.linalg.eigvals(loop.A).astype(complex)) / 1e-3
    predicted = np.sort(np.abs(s[(s.imag > 0) & (np.abs(s) > 100)]))
    assert predicted.size == 7, predicted  # one elastic mode per joint
    t = series['/joint_states'].t
    window = t >= PULSE_AT_S + PULSE_S + 0.003
    deflection = (series['/motor_states'].position - series['/joint_states'].position)[window]
    deflection -= deflection.mean(axis=0)
    identified = _modes(deflection / deflection.std(axis=0), 1e-3, 28)
    identified = np.abs(identified[identified.imag > 0])
    nearest = np.array([identified[np.argmin(np.abs(identified - w))] for w in predicted])
    np.testing.assert_allclose(nearest, predicted, rtol=0.01)
    # The rotor-on-spring frequencies sqrt(K/J) of the joints file set the scale (the link
    # inertia and the controller move them up): 265 rad/s (joints 1-4), 592 rad/s (5-7).
    assert predicted.min() > np.sqrt(7000 / 0.1) * 0.9


# --- your controller ---------------------------------------------------------------------
PAPER_NAMES = tuple(f'joint{i}' for i in range(1, 7))
TEMPLATE_S = 1.0


@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_template_controller_runs_in_place_of_the_built_in_one(env, tmp_path, mode):
    """twin_examples' pd_gravity_node as --controller-node, lockstep and real time: the run
    completes, no command is rejected, and its bag passes the built-in's checks."""
    bag = tmp_path / 'bag'
    run = launch(
        env,
        bag,
        '--controller-node',
        'pd_gravity_node',
        '--duration',
        str(TEMPLATE_S),
        *(['--realtime'] if mode == 'realtime' else []),
        check=mode == 'lockstep',
    )
    record = json.loads((tmp_path / 'bag.logs' / 'plant_run.json').read_text())
    assert record['status'] == 'complete' and record['rejected_commands'] == 0, record
    if mode == 'realtime' and run.returncode != 0:
        # A loaded machine: more than 1 % safe-mode or late periods, or stale ones, is a
        # failed run and says so (issue 17: a degraded run never reports success), exit 4.
        assert run.returncode == 4 and 'real-time run degraded' in run.stderr, run.stderr[-2000:]
        bound = 0.01 * record['ticks']
        bad = record['safe_periods'] + record['late_periods']
        assert bad > bound or record['stale_periods'] > bound, record
    log = (tmp_path / 'bag.logs' / 'controller_node.log').read_text()
    assert 'PD + gravity on 6 joints' in log, log  # the template, not the built-in controller
    if mode == 'lockstep':
        check_run_bag(bag, TEMPLATE_S, PAPER_NAMES, max_error_rad=0.2)
        assert record['safe_periods'] == 0
    else:  # real time: every tick published, the bag holds what the recorder received
        from twin_bringup.bag import bag_info

        counts = {t.name: t.count for t in bag_info(bag).topics}
        assert counts['/joint_states'] == round(TEMPLATE_S / 1e-3), (counts, run.stderr[-500:])
        assert counts['/tf'] == counts['/joint_states']


def test_a_controller_that_breaks_the_contract_fails_the_run_with_the_reason(env, tmp_path):
    """A node that answers each tick with other joint names: the launch fails fast, saying
    which names it sent and which the arm has."""
    bad = tmp_path / 'bad_controller'
    bad.write_text(f"""#!{sys.executable}
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

rclpy.init()
node = Node('bad')
pub = node.create_publisher(JointState, '/effort_command', 10)
def on_state(msg):
    pub.publish(JointState(header=msg.header, name=['a', 'b'], effort=[0.0, 0.0]))
node.create_subscription(JointState, '/joint_states', on_state, 10)
node.create_subscription(JointTrajectory, '/reference', lambda m: None, 10)
try:
    rclpy.spin(node)
except Exception:
    pass
""")
    bad.chmod(0o755)
    run = launch(env, None, '--controller-node', str(bad), '--duration', '0.5', check=False)
    assert run.returncode == 1, run.stderr[-2000:]
    assert (
        "the controller breaks the contract: /effort_command names ['a', 'b'], expected "
        "each of ['joint1'" in run.stderr
    ), run.stderr[-2000:]


def test_bad_robot_files_name_the_joint(env, tmp_path):
    joints = tmp_path / 'joints.yaml'
    joints.write_text(
        (PANDA / 'panda_joints.yaml').read_text().replace('panda_joint7:', 'panda_joint9:')
    )
    run = launch(
        env, None, '--robot', str(PANDA / 'panda.urdf'), '--joints', str(joints), check=False
    )
    assert run.returncode == 2
    assert "joint 'panda_joint9': not in the URDF" in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


# --- goals at run time -------------------------------------------------------------------
READY = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])


def test_a_goal_moves_the_reference_through_its_point_and_one_beyond_limits_is_rejected(
    env, tmp_path
):
    """``twin goal`` on a running Panda graph: the reference node plans a quintic from its
    current state to the goal (accepted, with its start time); the bag's /reference passes
    the goal at start + T, continuously and within the limits. A goal beyond a joint limit
    is rejected with the reason and leaves the path alone."""
    from twin_bringup.bag import read_topics
    from twin_description.arm import ElasticArm

    bag = tmp_path / 'bag'
    launcher = subprocess.Popen(
        # 8 s: the composed graph runs near real time, and the goal client needs a few
        # seconds to find the reference's service on a loaded machine.
        [str(TWIN), 'launch', '--robot', 'panda', '--duration', '8.0', '--record', str(bag)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        target = READY + np.array([-0.2, 0.1, 0.2, 0.3, -0.2, 0.2, -0.3])
        goal = [str(TWIN), 'goal', *map(str, target), '--time', '0.8', '--timeout', '120']
        accepted = subprocess.run(goal, env=env, capture_output=True, text=True, timeout=180)
        beyond = target.copy()
        beyond[3] = 0.5  # panda_joint4's upper limit is -0.0698 rad
        rejected = subprocess.run(
            [*goal[:2], *map(str, beyond), '--time', '0.8'],
            env=env,
            capture_output=True,
            text=True,
            timeout=180,
        )
        _out, err = launcher.communicate(timeout=600)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 0, err[-3000:]
    assert accepted.returncode == 0, accepted.stdout + accepted.stderr
    answer = json.loads(accepted.stdout)
    assert answer['accepted'] and answer['end_s'] == pytest.approx(answer['start_s'] + 0.8)
    assert rejected.returncode == 1
    assert (
        'panda_joint4 = 0.5 rad is outside its limits [-3.0718, -0.0698] rad'
        in json.loads(rejected.stdout)['reason']
    )
    reference = read_topics(bag, ['/reference'])['/reference']
    t, q_des = reference.t, reference.position
    assert answer['end_s'] < t[-1], (answer, t[-1])  # the goal was reached within the run
    np.testing.assert_allclose(
        q_des[t >= answer['end_s']],
        np.tile(target, (int(np.sum(t >= answer['end_s'])), 1)),
        atol=1e-12,
    )  # reached and held, not undone
    arm = ElasticArm.from_files(PANDA / 'panda.urdf', PANDA / 'panda_joints.yaml')
    assert np.all(q_des >= arm.position_lower_rad) and np.all(q_des <= arm.position_upper_rad)
    assert np.max(np.abs(np.diff(q_des, axis=0))) < 2.175e-3  # continuous, below v_max Ts
