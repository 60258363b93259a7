"""plant_node over real DDS: the installed executable in a subprocess, stock rclpy clients here."""

import math
import os
from pathlib import Path
import re
import signal
import subprocess
import threading
import time

from conftest import PAPER_PARAMS, ROOT
from kernel_loads import run_fresh
import numpy as np
import pytest
from twin_common.params_file import write_params_file

PLANT_YAML = ROOT / 'ws/src/twin_plant/config/plant.yaml'
PLANT_EXE = ROOT / 'ws/install/twin_plant/lib/twin_plant/plant_node'
NAMES = [f'joint{i}' for i in range(1, 7)]

rclpy = pytest.importorskip('rclpy')
from rcl_interfaces.msg import (  # noqa: E402
    Parameter,
    ParameterType,
    ParameterValue,
    SetParametersResult,
)
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _rcl_safe_structure(tmp_path: Path) -> Path:
    """The shipped structural set with the joint axes quoted: rcl's YAML parser reads a bare
    ``y`` as a bool (YAML 1.1), so ``[z, y, y, y, x, z]`` fails ``--params-file`` (an
    fe_params issue, reported; this copy is identical once it is fixed)."""
    text = re.sub(
        r'joint_axes: \[([^\]]*)\]',
        lambda m: (
            'joint_axes: ['
            + ', '.join("'" + a.strip().strip('\'"') + "'" for a in m.group(1).split(','))
            + ']'
        ),
        PAPER_PARAMS.read_text(),
    )
    path = tmp_path / 'structure.yaml'
    path.write_text(text)
    return path


class Plant:
    """The plant_node process with an override params file; its log in ``log_path``."""

    def __init__(self, tmp_path: Path, env: dict, overrides: dict):
        self.override = tmp_path / 'override.yaml'
        if isinstance(overrides, str):  # raw text, e.g. a file rcl cannot parse
            self.override.write_text(overrides + '\n')
        else:
            write_params_file(self.override, {'plant_node': overrides})
        self.files = [_rcl_safe_structure(tmp_path), PLANT_YAML, self.override]
        self.log_path = tmp_path / 'plant.log'
        args = [str(PLANT_EXE), '--ros-args']
        for path in self.files:
            args += ['--params-file', str(path)]
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(args, env=env, stdout=self._log, stderr=subprocess.STDOUT)

    def wait_for_log(self, text: str, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while text not in self.log_path.read_text():
            assert self.proc.poll() is None, self.log_path.read_text()
            assert time.monotonic() < deadline, f'no {text!r} in {self.log_path}'
            time.sleep(0.02)

    def wait(self, timeout: float = 20.0) -> tuple[int, str]:
        try:
            code = self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self._log.close()
        return code, self.log_path.read_text()

    def stop(self) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        return self.wait()


@pytest.fixture
def ros(ros_domain):
    """A fresh rclpy context on the test's domain: (node, executor)."""
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node('plant_test', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def _spin_until(executor, done, timeout: float, plant: Plant | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        if plant is not None and plant.proc.poll() is not None:
            pytest.fail(
                f'plant_node exited with {plant.proc.returncode}: {plant.log_path.read_text()}'
            )
        assert time.monotonic() < deadline, 'timed out'
        executor.spin_once(timeout_sec=0.02)


def _param(name, value) -> Parameter:
    if isinstance(value, bool):
        v = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, int):
        v = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    elif isinstance(value, float):
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    else:
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    return Parameter(name=name, value=v)


def _call_disturbance(node, executor, plant, **values) -> tuple[bool, str]:
    client = node.create_client(SetParameters, '/set_disturbance')
    try:
        _spin_until(executor, client.service_is_ready, 20.0, plant)
        future = client.call_async(
            SetParameters.Request(parameters=[_param(k, v) for k, v in values.items()])
        )
        _spin_until(executor, future.done, 10.0, plant)
        (result,) = future.result().results
        return result.successful, result.reason
    finally:
        node.destroy_client(client)


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_disturbance_service_accepts_and_rejects(tmp_path, ros_env, ros):
    node, executor = ros
    plant = Plant(tmp_path, ros_env, {})  # lockstep, no controller: waits before tick 0
    cases = [
        (
            {'joint': 2, 'torque_nm': 10.0, 'start_s': 2.0},
            (True, 'accepted: 10 N m on joint2 from t=2.000 s for inf s'),
        ),
        (
            {'joint': 6, 'torque_nm': -0.5, 'duration_s': 0.25},
            (True, 'accepted: -0.5 N m on joint6 from t=0.000 s for 0.25 s'),
        ),
        (
            {'clear': True},
            (True, 'accepted: cleared the disturbance on all joints from t=0.000 s'),
        ),
        ({'joint': 0, 'torque_nm': 1.0}, (False, 'rejected: joint 0 not in 1..6')),
        ({'joint': 7, 'torque_nm': 1.0}, (False, 'rejected: joint 7 not in 1..6')),
        (
            {'joint': 2, 'torque_nm': math.nan},
            (False, 'rejected: torque_nm: expected a finite value, found nan'),
        ),
        (
            {'joint': 2, 'torque_nm': 1.0, 'duration_s': -1.0},
            (False, 'rejected: duration_s: expected a value > 0 (or inf), found -1.0'),
        ),
        (
            {'joint': 2, 'torque_nm': 1.0, 'duration_s': 0.0},
            (False, 'rejected: duration_s: expected a value > 0 (or inf), found 0.0'),
        ),
        (
            {'joint': 2, 'torque_nm': 1.0, 'when': 1.0},
            (
                False,
                "rejected: unknown parameter 'when', expected one of joint, torque_nm, "
                'start_s, duration_s, clear, request_id',
            ),
        ),
        (
            {'joint': '2', 'torque_nm': 1.0},
            (False, "rejected: joint: expected an integer, found str '2'"),
        ),
        (
            {'joint': 3, 'torque_nm': 1.5, 'request_id': 'r1'},
            (True, 'accepted: 1.5 N m on joint3 from t=0.000 s for inf s'),
        ),
        (  # a resent request: the first answer, not a second disturbance
            {'joint': 3, 'torque_nm': 1.5, 'request_id': 'r1'},
            (True, 'accepted: 1.5 N m on joint3 from t=0.000 s for inf s'),
        ),
        (
            {'joint': 3, 'torque_nm': 2.5, 'request_id': 'r1'},
            (False, "rejected: request_id 'r1' was sent before with other values"),
        ),
    ]
    try:
        for values, expected in cases:
            assert _call_disturbance(node, executor, plant, **values) == expected, values
    finally:
        code, log = plant.stop()
    assert code == 0, log
    assert log.count('/set_disturbance rejected') == 8
    assert log.count('/set_disturbance accepted: 1.5 N m on joint3') == 1


def _request_server(domain: int, answer_after_s: float | None):
    """A ``/set_disturbance`` server in a context of its own that spins only after
    ``answer_after_s`` (never when ``None``); returns ``(node, request_ids, stop)``."""
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    server = rclpy.create_node('slow_plant', context=context)
    ids = []

    def answer(request, response):
        ids.append(
            next(p.value.string_value for p in request.parameters if p.name == 'request_id')
        )
        response.results = [SetParametersResult(successful=True, reason='accepted: late')]
        return response

    server.create_service(SetParameters, '/set_disturbance', answer)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(server)
    stopped = threading.Event()

    def serve():
        if answer_after_s is None or stopped.wait(answer_after_s):
            return
        while not stopped.is_set():
            executor.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=serve)
    thread.start()

    def stop():
        stopped.set()
        thread.join()
        executor.shutdown()
        server.destroy_node()
        rclpy.try_shutdown(context=context)

    return server, ids, stop


def test_the_disturbance_client_resends_one_request_and_notices_a_plant_that_left(ros_domain, ros):
    from twin_bringup.disturbance_client import call_disturbance, disturbance_request

    node, executor = ros
    spin = lambda t: executor.spin_once(timeout_sec=t)  # noqa: E731
    _server, ids, stop = _request_server(ros_domain, answer_after_s=1.5)
    try:
        answer = call_disturbance(node, disturbance_request(2, 1.0), 30.0, spin)
    finally:
        stop()
    assert answer == (True, 'accepted: late')
    assert len(ids) >= 3 and len(set(ids)) == 1, ids  # resent, always as the same request
    _server, ids, stop = _request_server(ros_domain, answer_after_s=None)
    threading.Timer(1.0, stop).start()
    started = time.monotonic()
    with pytest.raises(ConnectionError, match='the plant left before it answered'):
        call_disturbance(node, disturbance_request(2, 1.0), 30.0, spin)
    assert time.monotonic() - started < 10.0
    assert ids == []


def test_lockstep_ticks_and_final_state(tmp_path, ros_env, ros):
    """A tiny controller answers N ticks with a constant command (names reversed); at tick 5
    it first sends four bad commands (NaN, wrong length, unknown name, wrong stamp): the
    plant rejects them and keeps waiting. Exactly N messages per tick topic, stamped k Ts,
    and the final state equals the pure core's run to 1e-12."""
    from twin_plant.plant import FlexibleJointPlant, PlantConfig

    node, executor = ros
    n_ticks, period_ns = 40, 1_000_000
    plant = Plant(
        tmp_path, ros_env, {'plant.end_time_s': n_ticks * 1e-3, 'plant.wait_for_start': True}
    )
    config = PlantConfig.from_files(plant.files)
    assert config.n_ticks == n_ticks and config.period_ns == period_ns
    tau = np.array(FlexibleJointPlant(config).equilibrium_torque) + 0.002 * np.arange(1, 7)
    received = {
        topic: [] for topic in ('/clock', '/joint_states', '/motor_states', '/disturbance')
    }
    # The disturbance first: the plant starts ticking once the controller below exists.
    accepted, reason = _call_disturbance(
        node, executor, plant, joint=2, torque_nm=0.05, start_s=0.010, duration_s=0.010
    )
    assert (accepted, reason) == (True, 'accepted: 0.05 N m on joint2 from t=0.010 s for 0.01 s')
    publisher = node.create_publisher(JointState, '/effort_command', QOS)

    def command(stamp, names, effort):
        msg = JointState(name=names, effort=[float(e) for e in effort])
        msg.header.stamp = stamp
        publisher.publish(msg)

    def on_state(msg):
        received['/joint_states'].append(msg)
        if _stamp_ns(msg.header.stamp) == 5 * period_ns:
            command(msg.header.stamp, NAMES, [math.nan] + list(tau[1:]))
            command(msg.header.stamp, NAMES[:5], tau[:5])
            command(msg.header.stamp, NAMES[:5] + ['joint9'], tau)
            wrong = type(msg.header.stamp)(sec=0, nanosec=4 * period_ns)
            command(wrong, NAMES, tau)
        command(msg.header.stamp, NAMES[::-1], tau[::-1])

    subscriptions = [node.create_subscription(JointState, '/joint_states', on_state, QOS)]
    for topic, mtype in (
        ('/clock', Clock),
        ('/motor_states', JointState),
        ('/disturbance', JointState),
    ):
        subscriptions.append(node.create_subscription(mtype, topic, received[topic].append, QOS))
    try:
        # Like the launcher: release the plant (/start) once every topic is matched here.
        _spin_until(
            executor,
            lambda: (
                publisher.get_subscription_count() >= 1
                and all(s.get_publisher_count() >= 1 for s in subscriptions)
            ),
            20.0,
            plant,
        )
        start = node.create_client(Trigger, '/start')
        _spin_until(executor, start.service_is_ready, 20.0, plant)
        future = start.call_async(Trigger.Request())
        _spin_until(executor, future.done, 10.0, plant)
        assert future.result().success
        _spin_until(executor, lambda: len(received['/disturbance']) >= n_ticks, 30.0, plant)
        plant.wait_for_log(f'run complete: {n_ticks} ticks')
        end = time.monotonic() + 0.3  # nothing after tick N-1
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        code, log = plant.stop()
    assert code == 0, log
    expected_stamps = [k * period_ns for k in range(n_ticks)]
    assert [_stamp_ns(m.clock) for m in received['/clock']] == expected_stamps
    for topic in ('/joint_states', '/motor_states', '/disturbance'):
        assert [_stamp_ns(m.header.stamp) for m in received[topic]] == expected_stamps, topic
    assert [m.effort[1] for m in received['/disturbance']] == [0.0] * 10 + [0.05] * 10 + [0.0] * 20
    core = FlexibleJointPlant(config)
    core.set_disturbance(1, 0.05, 0.010, 0.010)
    for _ in range(n_ticks - 1):
        core.step(tau)
    last, motor = received['/joint_states'][-1], received['/motor_states'][-1]
    assert list(last.name) == NAMES
    np.testing.assert_allclose(last.position, core.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(last.velocity, core.qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(last.effort, core.joint_torque, rtol=0, atol=1e-12)
    np.testing.assert_allclose(motor.position, core.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(motor.velocity, core.thetad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(motor.effort, tau, rtol=0, atol=0)
    assert np.abs(np.array(last.position) - config.initial_q_rad).max() > 1e-6  # it moved
    assert log.count('rejected /effort_command') == 1  # once per burst
    assert 'valid /effort_command again after 4 rejected (4 in total)' in log
    assert f'run complete: {n_ticks} ticks, 4 commands rejected' in log
    assert f'stopped at tick {n_ticks - 1}' in log and '4 commands rejected' in log


def test_tick_0_is_repeated_until_its_command_arrives_and_the_repeat_answer_drops(
    tmp_path, ros_env, ros
):
    """A subscription whose own side matched after tick 0 went out never gets it: the plant
    publishes tick 0 again (identical) every 2 s while no command of it has arrived. A
    controller that answers the repeat with the same command (as the built-in one does)
    is not rejected for it, and the run goes on from tick 1."""
    from twin_plant.plant import FlexibleJointPlant, PlantConfig

    node, executor = ros
    n_ticks = 5
    plant = Plant(tmp_path, ros_env, {'plant.end_time_s': n_ticks * 1e-3})
    tau = list(FlexibleJointPlant(PlantConfig.from_files(plant.files)).equilibrium_torque)
    publisher = node.create_publisher(JointState, '/effort_command', QOS)
    states: list[JointState] = []

    def on_state(msg):
        states.append(msg)
        if len(states) >= 2:  # tick 0 ignored once (lost), then every state answered
            command = JointState(name=NAMES, effort=[float(e) for e in tau])
            command.header.stamp = msg.header.stamp
            publisher.publish(command)
            if _stamp_ns(msg.header.stamp) == 0:
                publisher.publish(command)  # a second answer to tick 0: a repeat, dropped

    node.create_subscription(JointState, '/joint_states', on_state, QOS)
    try:
        _spin_until(executor, lambda: len(states) >= n_ticks + 1, 30.0, plant)
        plant.wait_for_log(f'run complete: {n_ticks} ticks')
    finally:
        code, log = plant.stop()
    assert code == 0, log
    stamps = [_stamp_ns(m.header.stamp) for m in states]
    assert stamps == [0, 0] + [k * 1_000_000 for k in range(1, n_ticks)], stamps
    assert states[0].position == states[1].position and states[0].effort == states[1].effort
    assert log.count('no command for tick 0 after 2 s: publishing it again') == 1, log
    assert f'run complete: {n_ticks} ticks, 0 commands rejected' in log, log


def test_realtime_stale_command_brakes_and_divergence_exits_3(tmp_path, ros_env, ros):
    """Real time with no controller: the start-up command goes stale after staleness_s, the
    plant brakes (logged once), states stay finite; with a tight velocity bound the falling
    arm is reported as divergence, exit code 3."""
    node, executor = ros
    n_ticks = 100
    plant = Plant(
        tmp_path,
        ros_env,
        {
            'plant.mode': 'realtime',
            'plant.wait_for_publishers': 0,
            'plant.end_time_s': n_ticks * 1e-3,
        },
    )
    states = []
    node.create_subscription(JointState, '/joint_states', states.append, QOS)
    try:
        _spin_until(executor, lambda: len(states) >= n_ticks, 30.0, plant)
        plant.wait_for_log(f'run complete: {n_ticks} ticks')
    finally:
        code, log = plant.stop()
    assert code == 0, log
    assert len(states) == n_ticks
    assert all(np.all(np.isfinite(m.position)) and np.all(np.isfinite(m.velocity)) for m in states)
    assert log.count('no command newer than 0.01 s at t=0.011 s: safe mode brake') == 1
    # Start-up command stamped 0, staleness 10 ms: periods k = 11..99 brake.
    assert '89 safe-mode periods' in log

    diverging = Plant(
        tmp_path,
        ros_env,
        {
            'plant.mode': 'realtime',
            'plant.wait_for_publishers': 0,
            'plant.wait_for_subscribers': 0,
            'plant.divergence.max_velocity_rad_s': 0.05,
        },
    )
    code, log = diverging.wait(30.0)
    assert code == 3, log
    assert 'plant diverged at t=' in log and ' of joint' in log


WARMED_KERNELS = """
import numpy as np
from twin_common.params_file import read_node_params
from twin_plant import plant_kernels, rosenbrock
from twin_plant.command import CommandParser
from twin_plant.plant import FlexibleJointPlant, PlantConfig
from twin_plant.plant_node import warm_up

config = PlantConfig.from_params(read_node_params(sys.argv[1:], 'plant_node'), 'test')
warm_up(config)
before = loaded(plant_kernels, rosenbrock)
plant = FlexibleJointPlant(config)
rows = np.zeros((5, len(plant.joint_names)))
tau = CommandParser(plant.joint_names).parse([], list(plant.equilibrium_torque))  # the node's
plant.measurements(rows)  # a tick published from the state (tick 0, a repeat)
plant.step(tau, rows)  # a period, the next tick's measurements
plant.step_safe(rows)  # a period in the safe mode
print({k: (before[k], n) for k, n in loaded(plant_kernels, rosenbrock).items() if n != before[k]})
"""


def test_the_real_time_warm_up_loads_every_kernel_a_period_calls():
    # The first call of a kernel loads it from numba's cache: 7-14 ms, which made the
    # second real-time period of every run late (docs/performance.md, sixth pass).
    assert run_fresh(WARMED_KERNELS, str(PAPER_PARAMS), str(PLANT_YAML)) == '{}'


@pytest.mark.parametrize(
    'overrides, message',
    [
        (
            {'plant.integrator': 'rk4', 'plant.substeps': 8},
            'plant.substeps: expected |lambda| h <= 2.0',
        ),
        ({'plant.mode': 3}, "parameter 'plant.mode'"),
        ({'plant.safe_mode': 'coast'}, "key 'plant.safe_mode': expected one of brake|hold"),
        ('plant_node: {ros__parameters: {plant: [1, true]}}', "Couldn't parse params file"),
        (
            {'plant.controll_period_s': 0.002},
            "key 'plant.controll_period_s': not a parameter of "
            "plant_node (did you mean 'plant.control_period_s'?)",
        ),
        (
            {'plant.control_period_s': 0.0},
            "'plant.control_period_s'[0]: expected a finite value > 0",
        ),
    ],
)
def test_bad_parameters_exit_2_with_one_line(tmp_path, ros_env, overrides, message):
    plant = Plant(tmp_path, ros_env, overrides)
    code, log = plant.wait(30.0)
    lines = [line for line in log.splitlines() if line.strip()]
    assert code == 2, log
    assert 'Traceback' not in log
    errors = [line for line in lines if line.startswith('plant_node: error:')]
    assert len(errors) == 1 and message in errors[0], log
    assert str(plant.override) in errors[0] or 'plant.mode' in errors[0]


def test_executable_is_installed():
    assert PLANT_EXE.exists() and os.access(PLANT_EXE, os.X_OK)
