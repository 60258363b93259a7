"""reference_node over real DDS: one reference per clock tick, stamped and valued exactly as the
core computes it; bad parameters stop it at start-up with exit code 2 and one line."""

from pathlib import Path
import subprocess
import time

from conftest import PAPER_PARAMS, ROOT
import numpy as np
import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import harness_node, spin_until, start_node, stop_node
from rosgraph_msgs.msg import Clock
from trajectory.reference import ReferenceConfig, ReferenceGenerator, seconds_from_stamp
from trajectory_msgs.msg import JointTrajectory
from twin_common.params_file import read_node_params

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

NODE = ROOT / 'ws/install/trajectory/lib/trajectory/reference_node'
REFERENCE_YAML = ROOT / 'ws/src/trajectory/config/reference.yaml'
QOS = QoSProfile(
    depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE
)
TICK_NS = 3_000_000  # 3 ms apart: ticks 0..999 span the motion and the hold after it
N_LOCKSTEP = 300  # one tick at a time, each answered before the next
N_BURST = 700  # then the rest at once (the queues are 1000 deep)
DISCOVERY_TIMEOUT_S = 30.0


def _start(
    param_files: list[Path], env: dict, tmp_path: Path, executable: Path = NODE
) -> subprocess.Popen:
    return start_node(executable, param_files, env, tmp_path)


_stop = stop_node


def _tick(k: int) -> Clock:
    sec, nanosec = divmod(k * TICK_NS, 1_000_000_000)
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = sec, nanosec
    return msg


def test_every_clock_tick_gets_exactly_its_reference(ros_env, tmp_path):
    files = [PAPER_PARAMS, REFERENCE_YAML]
    generator = ReferenceGenerator(
        ReferenceConfig.from_params(read_node_params(files, 'reference_node'))
    )
    received: list[JointTrajectory] = []
    with harness_node('test_clock_source') as (node, executor):
        clock = node.create_publisher(Clock, '/clock', QOS)
        sub = node.create_subscription(JointTrajectory, '/reference', received.append, QOS)
        process = _start(files, ros_env, tmp_path)
        try:
            matched = spin_until(
                executor,
                lambda: clock.get_subscription_count() >= 1 and sub.get_publisher_count() >= 1,
                DISCOVERY_TIMEOUT_S,
                process,
            )
            assert matched, f'no match; node stderr: {(tmp_path / "stderr").read_text()}'
            assert not received, 'published before the first tick'
            # Tick 0 again every second until answered, as the plant does: this side's
            # match says nothing of the node's side, which may match after tick 0 went out.
            for _ in range(10):
                clock.publish(_tick(0))
                if spin_until(executor, lambda: len(received) == 1, 1.0):
                    break
            for k in range(N_LOCKSTEP):
                if k:
                    clock.publish(_tick(k))
                assert spin_until(executor, lambda k=k: len(received) == k + 1, 10.0), (
                    f'tick {k}: {len(received)} references'
                )
            for k in range(N_LOCKSTEP, N_LOCKSTEP + N_BURST):
                clock.publish(_tick(k))
            total = N_LOCKSTEP + N_BURST
            assert spin_until(executor, lambda: len(received) >= total, 30.0), len(received)
            spin_until(executor, lambda: False, 0.3)  # anything extra would arrive now
        finally:
            code = _stop(process)
    stderr = (tmp_path / 'stderr').read_text()
    assert code == 0 and 'Traceback' not in stderr, stderr
    assert len(received) == total
    stamps = np.array([(m.header.stamp.sec, m.header.stamp.nanosec) for m in received])
    sent = np.array([(_tick(k).clock.sec, _tick(k).clock.nanosec) for k in range(total)])
    np.testing.assert_array_equal(stamps, sent)
    for msg in received:
        assert msg.joint_names == [f'joint{i}' for i in range(1, 7)]
        assert len(msg.points) == 1
        point = msg.points[0]
        # The point is at the stamp (standard meaning: header.stamp + time_from_start).
        assert (point.time_from_start.sec, point.time_from_start.nanosec) == (0, 0)
    t = seconds_from_stamp(stamps[:, 0], stamps[:, 1])
    assert t[-1] > generator.end_time_s  # the hold after the motion is covered
    for name, expected in zip(
        ('positions', 'velocities', 'accelerations'), generator.sample(t), strict=True
    ):
        got = np.array([getattr(m.points[0], name) for m in received])
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12, err_msg=name)


def test_the_plan_waits_for_a_clock_this_node_hears(ros_env, tmp_path):
    # The controller answers no tick without the plan: held until this node's /clock
    # subscription has matched, no tick goes out that the node cannot get.
    from twin_common.ros.qos import topic_qos

    plans: list[JointTrajectory] = []
    with harness_node('test_plan_listener') as (node, executor):
        node.create_subscription(
            JointTrajectory,
            '/reference_trajectory',
            plans.append,
            topic_qos('/reference_trajectory'),
        )
        process = _start([PAPER_PARAMS, REFERENCE_YAML], ros_env, tmp_path)
        try:
            seen = spin_until(
                executor,
                lambda: node.count_publishers('/reference_trajectory') >= 1,
                DISCOVERY_TIMEOUT_S,
                process,
            )
            assert seen, (tmp_path / 'stderr').read_text()
            spin_until(executor, lambda: bool(plans), 2.0)
            assert plans == []  # no /clock publisher yet
            clock = node.create_publisher(Clock, '/clock', QOS)
            assert spin_until(executor, lambda: bool(plans), DISCOVERY_TIMEOUT_S, process)
            assert clock.get_subscription_count() >= 1
        finally:
            code = _stop(process)
    assert code == 0 and len(plans) == 1 and len(plans[0].points) >= 2


def test_a_goals_answer_waits_for_the_status_reader_of_its_client(ros_env, tmp_path):
    # A client's status reader can be matched by the reference node after its goal arrived
    # (DDS matches each side on its own): the answer waits for it (ANSWER_WAIT_S).
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectoryPoint

    goal_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    answers: list[str] = []
    with harness_node('test_goal_client') as (node, executor):
        goals = node.create_publisher(
            JointTrajectory, '/reference_node/joint_trajectory', goal_qos
        )
        process = _start([PAPER_PARAMS, REFERENCE_YAML], ros_env, tmp_path)
        try:
            matched = spin_until(
                executor, lambda: goals.get_subscription_count() >= 1, DISCOVERY_TIMEOUT_S, process
            )
            assert matched, (tmp_path / 'stderr').read_text()
            point = JointTrajectoryPoint(positions=[0.1] * 6)
            point.time_from_start.sec = 2
            goals.publish(
                JointTrajectory(joint_names=[f'joint{i}' for i in range(1, 7)], points=[point])
            )
            log = tmp_path / 'stderr'
            assert spin_until(executor, lambda: 'goal accepted' in log.read_text(), 10.0, process)
            # the status reader only now: 0.2 s after the node answered the goal
            spin_until(executor, lambda: False, 0.2)
            node.create_subscription(
                String, '/reference_node/goal_status', lambda m: answers.append(m.data), goal_qos
            )
            spin_until(executor, lambda: bool(answers), 5.0, process)
        finally:
            code = _stop(process)
    assert code == 0
    assert len(answers) == 1 and '"accepted": true' in answers[0], answers


BAD_FILES = {
    'one waypoint': (
        'waypoints_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]',
        "'reference.waypoints_rad': expected at least 2 waypoints",
    ),
    'nan': (
        'waypoints_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, .nan, 0.0, 0.0, 0.0, 0.0]',
        "'reference.waypoints_rad'[7]: expected a finite value, found nan",
    ),
    'times beat limits': (
        'max_velocity_rad_s: [0.5]',
        "'reference.segment_times_s': segment 0, joint1: peak velocity",
    ),
    'unparsable': ('waypoints_rad: [0.0, 1]', "Couldn't parse params file: '--params-file "),
    'misspelt key': (
        'waypoint_rad: [0.0]',
        "key 'reference.waypoint_rad': not a parameter of "
        'reference_node (did you mean '
        "'reference.waypoints_rad'?)",
    ),
}


@pytest.mark.parametrize('case', BAD_FILES)
def test_bad_parameters_exit_2_with_one_line_and_publish_nothing(case, ros_env, tmp_path):
    line, expected = BAD_FILES[case]
    bad = tmp_path / 'bad.yaml'
    bad.write_text(f'reference_node:\n  ros__parameters:\n    reference:\n      {line}\n')
    received: list[JointTrajectory] = []
    with harness_node('test_bad_params') as (node, executor):
        clock = node.create_publisher(Clock, '/clock', QOS)
        node.create_subscription(JointTrajectory, '/reference', received.append, QOS)
        process = _start([PAPER_PARAMS, REFERENCE_YAML, bad], ros_env, tmp_path)
        deadline = time.monotonic() + 30.0
        k = 0
        while process.poll() is None and time.monotonic() < deadline:
            clock.publish(_tick(k))  # a started node would answer these
            k += 1
            executor.spin_once(timeout_sec=0.01)
        spin_until(executor, lambda: False, 0.3)
        code = _stop(process)
    stderr = (tmp_path / 'stderr').read_text()
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    # A file that rcl itself rejects also gets rcl's own log line before ours.
    assert len(lines) == (2 if case == 'unparsable' else 1), stderr
    assert lines[-1].startswith('reference_node: error: ') and expected in lines[-1], lines[-1]
    assert not received


PLANT_NODE = ROOT / 'ws/install/twin_plant/lib/twin_plant/plant_node'
PLANT_YAML = ROOT / 'ws/src/twin_plant/config/plant.yaml'
PLANT_TICKS = 300


@pytest.mark.skipif(
    not (PLANT_NODE.exists() and PLANT_YAML.exists()), reason='twin_plant plant_node not installed'
)
def test_reference_answers_the_plants_clock(ros_env, tmp_path):
    """The real plant as the clock; the test stands in for the controller (zero torque)."""
    from sensor_msgs.msg import JointState

    run = tmp_path / 'run.yaml'
    run.write_text(
        'plant_node:\n  ros__parameters:\n    plant:\n'
        f'      end_time_s: {PLANT_TICKS * 0.001}\n'
        '      control_period_s: 0.001\n      wait_for_clock_subscribers: 2\n'
    )
    files = [PAPER_PARAMS, PLANT_YAML, REFERENCE_YAML, run]
    generator = ReferenceGenerator(
        ReferenceConfig.from_params(read_node_params(files, 'reference_node'))
    )
    clocks, references, states = [], [], {}
    (tmp_path / 'reference').mkdir()
    (tmp_path / 'plant').mkdir()
    with harness_node('test_controller') as (node, executor):
        command = node.create_publisher(JointState, '/effort_command', QOS)

        def answer():
            # Lockstep stand-in controller: command for t_k once state and reference are in.
            if references and references[-1].header.stamp == states.get('last'):
                msg = JointState(name=[f'joint{i}' for i in range(1, 7)], effort=[0.0] * 6)
                msg.header.stamp = references[-1].header.stamp
                command.publish(msg)
                states['last'] = None

        def on_reference(msg):
            references.append(msg)
            answer()

        def on_state(msg):
            states['last'] = msg.header.stamp
            answer()

        node.create_subscription(Clock, '/clock', clocks.append, QOS)
        sub = node.create_subscription(JointTrajectory, '/reference', on_reference, QOS)
        node.create_subscription(JointState, '/joint_states', on_state, QOS)
        reference = _start(files, ros_env, tmp_path / 'reference')
        plant = None
        try:
            assert spin_until(
                executor, lambda: sub.get_publisher_count() >= 1, DISCOVERY_TIMEOUT_S, reference
            )
            plant = _start(
                [PAPER_PARAMS, PLANT_YAML, run], ros_env, tmp_path / 'plant', PLANT_NODE
            )
            done = spin_until(executor, lambda: len(references) >= PLANT_TICKS, 60.0, plant)
            assert done, (
                f'{len(clocks)} ticks, {len(references)} references; plant: '
                f'{(tmp_path / "plant/stderr").read_text()}'
            )
            spin_until(executor, lambda: False, 0.3)
        finally:
            if plant is not None:
                _stop(plant)
            _stop(reference)
    assert len(clocks) == len(references) == PLANT_TICKS
    ticks = [(m.clock.sec, m.clock.nanosec) for m in clocks]
    stamps = np.array([(m.header.stamp.sec, m.header.stamp.nanosec) for m in references])
    assert [tuple(s) for s in stamps] == ticks
    assert ticks == [(0, k * 1_000_000) for k in range(PLANT_TICKS)]
    t = seconds_from_stamp(stamps[:, 0], stamps[:, 1])
    for name, expected in zip(
        ('positions', 'velocities', 'accelerations'), generator.sample(t), strict=True
    ):
        got = np.array([getattr(m.points[0], name) for m in references])
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12, err_msg=name)
