"""controller_node over real DDS: the command of tick k from the state stamped k and the
reference plan (/reference_trajectory, sampled by the node at t_k), equal to the core's output;
bad input is not used (the last safe command is held, stamped k; a stale message gets no
answer; a malformed plan keeps the previous one), each burst logged once; a goal's plan takes
over at its stamp; bad parameters exit 2 with one line."""

from pathlib import Path
import subprocess

from builtin_interfaces.msg import Time
from conftest import PAPER_PARAMS, ROOT
from kernel_loads import run_fresh
import numpy as np
import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_harness import harness_node, spin_until, start_node, stop_node
from sensor_msgs.msg import JointState
from trajectory.plans import Knots, ReferencePlans
from trajectory.ros_plans import to_msg
from trajectory_msgs.msg import JointTrajectory
from twin_common.params_file import read_node_params
from twin_common.ros.qos import topic_qos
from twin_controller.computed_torque import ComputedTorqueController, ControllerConfig

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

NODE = ROOT / 'ws/install/twin_controller/lib/twin_controller/controller_node'
CONTROLLER_YAML = ROOT / 'ws/src/twin_controller/config/controller.yaml'
NAMES = [f'joint{i}' for i in range(1, 7)]
QOS = QoSProfile(
    depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE
)
TICK_NS = 1_000_000
DISCOVERY_TIMEOUT_S = 30.0


def _start(param_files: list[Path], env: dict, tmp_path: Path) -> subprocess.Popen:
    return start_node(NODE, param_files, env, tmp_path)


_stop = stop_node


def _stamp(k: int) -> Time:
    sec, nanosec = divmod(k * TICK_NS, 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def _state_msg(k: int, q, qd, names=NAMES) -> JointState:
    msg = JointState(
        name=list(names),
        position=list(map(float, q)),
        velocity=list(map(float, qd)),
        effort=[0.0] * len(q),
    )
    msg.header.stamp = _stamp(k)
    return msg


def _knots(seed: int, takeover_ns: int, times_ms) -> Knots:
    """A plan through random knot states (times in ms)."""
    rng = np.random.default_rng(seed)
    n = len(times_ms)
    return Knots(
        takeover_ns,
        np.array(times_ms, dtype=np.int64) * TICK_NS,
        0.3 * rng.normal(size=(n, 6)),
        rng.normal(size=(n, 6)),
        rng.normal(size=(n, 6)),
        tuple(NAMES),
    )


def _tick_values(k: int, plans: ReferencePlans):
    rng = np.random.default_rng(100 + k)
    q_des, qd_des, qdd_des = (np.array(x) for x in plans.sample_tick(k))
    q = q_des + rng.normal(scale=0.01, size=6)  # |e| mostly above the dead zone
    return q, rng.normal(scale=0.1, size=6), q_des, qd_des, qdd_des


def test_commands_equal_the_core_and_bad_input_is_not_used(ros_env, tmp_path, structure):
    files = [PAPER_PARAMS, CONTROLLER_YAML]
    config = ControllerConfig.from_params(read_node_params(files, 'controller_node'), structure)
    assert config.mode == 'regression'
    core = ComputedTorqueController(config, structure)
    commands: dict[int, JointState] = {}
    adaptation: dict[int, JointState] = {}
    arrivals: list[int] = []

    def on_command(msg):
        key = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        arrivals.append(key)
        commands[key] = msg

    def on_adaptation(msg):
        adaptation[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = msg

    # tick -> what is wrong with it (None: valid); 'goal': a second plan takes over at k = 9,
    # published at tick 7 (after a malformed one, which changes nothing)
    plan = {
        0: None,
        1: None,
        2: None,
        3: None,
        4: None,
        5: 'nan state',
        6: None,
        7: 'bad plan',
        8: 'renamed state',
        9: 'goal',
        10: None,
        11: None,
    }
    plans = ReferencePlans(TICK_NS)
    first, goal = _knots(1, 0, [0, 4, 15]), _knots(2, 9 * TICK_NS, [9, 20])
    plans.add_knots(first)
    expected_tau: dict[int, np.ndarray] = {}
    expected_norm: dict[int, np.ndarray] = {}
    safe = np.zeros(6)
    with harness_node('test_controller_peer') as (node, executor):
        state_pub = node.create_publisher(JointState, '/joint_states', QOS)
        plan_pub = node.create_publisher(
            JointTrajectory, '/reference_trajectory', topic_qos('/reference_trajectory')
        )
        plan_pub.publish(to_msg(first))  # transient local: the node gets it when it joins
        command_sub = node.create_subscription(JointState, '/effort_command', on_command, QOS)
        adaptation_sub = node.create_subscription(
            JointState, '/controller/adaptation', on_adaptation, QOS
        )
        process = _start(files, ros_env, tmp_path)
        try:
            matched = spin_until(
                executor,
                lambda: (
                    state_pub.get_subscription_count() >= 1
                    and plan_pub.get_subscription_count() >= 1
                    and command_sub.get_publisher_count() >= 1
                    and adaptation_sub.get_publisher_count() >= 1
                ),
                DISCOVERY_TIMEOUT_S,
                process,
            )
            assert matched, f'no match; node stderr: {(tmp_path / "stderr").read_text()}'
            for k, fault in plan.items():
                if fault == 'bad plan':
                    bad = to_msg(goal)
                    bad.points[1].velocities = bad.points[1].velocities[:5]
                    plan_pub.publish(bad)
                    # depth 1 (transient local): the next plan would replace it unread
                    assert spin_until(
                        executor,
                        lambda: (
                            '/reference_trajectory not used'
                            in (tmp_path / 'stderr').read_text()
                            + (tmp_path / 'stdout').read_text()
                        ),
                        10.0,
                        process,
                    ), 'the malformed plan was not reported'
                    plan_pub.publish(to_msg(goal))
                    plans.add_knots(goal)
                    spin_until(executor, lambda: False, 0.3)  # both plan messages are in
                q, qd, q_des, qd_des, qdd_des = _tick_values(k, plans)
                state = _state_msg(k, q, qd)
                if fault == 'nan state':
                    state.position[2] = float('nan')
                elif fault == 'renamed state':
                    state.name = ['j1'] + NAMES[1:]
                state_pub.publish(state)
                key = k * TICK_NS
                assert spin_until(executor, lambda key=key: key in commands, 10.0, process), (
                    f'tick {k}: no command; stderr {(tmp_path / "stderr").read_text()}'
                )
                if fault in (None, 'goal', 'bad plan'):
                    safe = core.command(key / 1e9, q, qd, q_des, qd_des, qdd_des)
                expected_tau[k], expected_norm[k] = safe.copy(), core.theta_norms()
                if k == 9:
                    # stale: tick 4 again gets no answer at all (taken on its own: of
                    # several waiting states only the newest is answered)
                    state_pub.publish(_state_msg(4, q, qd))
                    spin_until(executor, lambda: False, 0.3)
            spin_until(executor, lambda: False, 0.5)  # anything extra would arrive now
            assert spin_until(executor, lambda: len(adaptation) == len(plan), 5.0)
        finally:
            code = _stop(process)
    log = (tmp_path / 'stderr').read_text() + (tmp_path / 'stdout').read_text()
    assert code == 0 and 'Traceback' not in log, log
    assert arrivals == [k * TICK_NS for k in plan], 'one command per tick, in order'
    for k, fault in plan.items():
        msg = commands[k * TICK_NS]
        assert msg.name == NAMES
        np.testing.assert_allclose(
            msg.effort, expected_tau[k], rtol=0, atol=1e-12, err_msg=f'tick {k} ({fault})'
        )
        info = adaptation[k * TICK_NS]
        assert info.name == NAMES
        np.testing.assert_allclose(info.position, expected_norm[k], rtol=0, atol=1e-12)
        if fault in ('nan state', 'renamed state'):
            # held: same torque as the last valid tick, no adaptation during the bad tick
            np.testing.assert_array_equal(msg.effort, commands[(k - 1) * TICK_NS].effort)
            assert not any(info.velocity)
    adapting = np.array([adaptation[k * TICK_NS].velocity for k in plan])
    assert set(np.unique(adapting)) <= {0.0, 1.0} and adapting.any()
    assert np.any(np.array(commands[11 * TICK_NS].effort) != commands[10 * TICK_NS].effort)
    # one warning per burst (tick 5; tick 8; the stale state), never one per message
    assert log.count('holding the last safe command') == 2, log
    assert log.count('is stale') == 1, log
    assert 'joint state: position: non-finite value' in log
    assert log.count('/reference_trajectory not used (point 1: velocities: expected 6') == 1
    assert 'reference plan: 2 knots, takes over at 0.009000 s' in log


BAD_FILES = {
    'short kp': (
        'kp: [1200.0, 1200.0, 1200.0, 1200.0, 1200.0]',
        "'controller.kp': expected 6 values, found 5",
    ),
    'negative sigma': ('sigma: -1.0', "'controller.sigma'[0]: expected a finite value >= 0"),
    'mode': ('mode: adaptive', "'controller.mode': expected one of"),
    'unparsable': ('kp: [1200.0, 1]', "Couldn't parse params file: '--params-file "),
    'misspelt key': (
        'kpp: [1.0]',
        "key 'controller.kpp': not a parameter of controller_node (did you mean 'controller.kp'?)",
    ),
}


WARMED_KERNELS = """
import numpy as np
from trajectory.plans import ReferencePlans
from trajectory.reference import ReferenceConfig, ReferenceGenerator
from twin_common.params_file import read_node_params
from twin_controller import law_kernel
from twin_controller.computed_torque import ComputedTorqueController, ControllerConfig
from twin_controller.controller_node import _warm_up
from twin_description.structure import StructuralParams

paper, controller, reference = sys.argv[1:]
structure = StructuralParams.from_files(paper)
values = read_node_params([paper, controller], 'controller_node')
config = ControllerConfig.from_params(values, structure)
_warm_up(config, structure)
before = loaded(law_kernel)
core = ComputedTorqueController(config, structure)
plans = ReferencePlans(1_000_000)
plans.add(0, ReferenceGenerator(ReferenceConfig.from_params(
    read_node_params([paper, reference], 'reference_node'))))
for k in range(3):  # the node's ticks: a decoded state, the plan's read-only rows
    q_des, qd_des, qdd_des = plans.sample_tick(k)
    q, zeros = np.array(q_des), np.zeros(len(q_des))
    core.command(k * 1e-3, q, zeros, q_des, qd_des, qdd_des, thetad=zeros)
    core.theta_norms()  # /controller/adaptation
print({k: (before[k], n) for k, n in loaded(law_kernel).items() if n != before[k]})
"""


def test_the_warm_up_loads_every_kernel_a_tick_calls():
    # A kernel's first call loads it from numba's cache (5-30 ms): tick 0 loaded the law
    # for read-only reference rows and the row norms of its adaptation message, so the
    # controller missed the first real-time periods.
    reference = ROOT / 'ws/src/trajectory/config/reference.yaml'
    assert (
        run_fresh(WARMED_KERNELS, str(PAPER_PARAMS), str(CONTROLLER_YAML), str(reference)) == '{}'
    )


@pytest.mark.parametrize('case', BAD_FILES)
def test_bad_parameters_exit_2_with_one_line(case, ros_env, tmp_path):
    line, expected = BAD_FILES[case]
    bad = tmp_path / 'bad.yaml'
    bad.write_text(f'controller_node:\n  ros__parameters:\n    controller:\n      {line}\n')
    process = _start([PAPER_PARAMS, CONTROLLER_YAML, bad], ros_env, tmp_path)
    try:
        code = process.wait(timeout=30)
    finally:
        _stop(process)
    assert code == 2
    lines = [
        x
        for x in (tmp_path / 'stderr').read_text().splitlines()
        if x.startswith('controller_node:')
    ]
    assert len(lines) == 1 and expected in lines[0], lines
    if case != 'unparsable':
        assert str(bad) in lines[0]  # names the file


def test_misspelt_namespace_fails_naming_the_closest_parameter(ros_env, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('controller_node:\n  ros__parameters:\n    controler:\n      kp: [1.0]\n')
    process = _start([PAPER_PARAMS, CONTROLLER_YAML, bad], ros_env, tmp_path)
    try:
        code = process.wait(timeout=30)
    finally:
        _stop(process)
    lines = [
        x
        for x in (tmp_path / 'stderr').read_text().splitlines()
        if x.startswith('controller_node:')
    ]
    assert code == 2 and len(lines) == 1, lines
    assert (
        f"{bad}: key 'controler.kp': not a parameter of controller_node (did you mean "
        "'controller.kp'?)" in lines[0]
    )


def test_flexible_joint_mode_waits_for_the_motor_state(ros_env, tmp_path, structure):
    """With controller.motor_damping non-zero (the flexible-joint term, beyond the paper) tick k
    needs /motor_states stamped k as well; the command equals the core's with that thd."""
    flexible = ROOT / 'ws/src/twin_controller/config/controller_flexible_joint.yaml'
    files = [PAPER_PARAMS, CONTROLLER_YAML, flexible]
    config = ControllerConfig.from_params(read_node_params(files, 'controller_node'), structure)
    assert config.uses_motor_state
    core = ComputedTorqueController(config, structure)
    commands: dict[int, JointState] = {}

    def on_command(msg):
        commands[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = msg

    with harness_node('test_controller_flexible_peer') as (node, executor):
        state_pub = node.create_publisher(JointState, '/joint_states', QOS)
        motor_pub = node.create_publisher(JointState, '/motor_states', QOS)
        plan_pub = node.create_publisher(
            JointTrajectory, '/reference_trajectory', topic_qos('/reference_trajectory')
        )
        plans = ReferencePlans(TICK_NS)
        plan_pub.publish(to_msg(_knots(1, 0, [0, 4])))
        plans.add_knots(_knots(1, 0, [0, 4]))
        command_sub = node.create_subscription(JointState, '/effort_command', on_command, QOS)
        process = _start(files, ros_env, tmp_path)
        try:
            assert spin_until(
                executor,
                lambda: (
                    state_pub.get_subscription_count() >= 1
                    and motor_pub.get_subscription_count() >= 1
                    and plan_pub.get_subscription_count() >= 1
                    and command_sub.get_publisher_count() >= 1
                ),
                DISCOVERY_TIMEOUT_S,
                process,
            ), (tmp_path / 'stderr').read_text()
            for k in range(3):
                q, qd, q_des, qd_des, qdd_des = _tick_values(k, plans)
                q = q_des + 1e-4  # small errors: no saturation, the term is visible
                thetad = qd + 0.2 * np.arange(1, 7)
                state_pub.publish(_state_msg(k, q, qd))
                key = k * TICK_NS
                assert not spin_until(executor, lambda key=key: key in commands, 0.3), (
                    'a command before the motor state of the tick was in'
                )
                motor_pub.publish(_state_msg(k, q + 0.01, thetad))
                assert spin_until(executor, lambda key=key: key in commands, 10.0, process)
                expected = core.command(key / 1e9, q, qd, q_des, qd_des, qdd_des, thetad=thetad)
                np.testing.assert_allclose(commands[key].effort, expected, rtol=1e-12, atol=1e-12)
        finally:
            code = _stop(process)
    assert code == 0, (tmp_path / 'stderr').read_text()
