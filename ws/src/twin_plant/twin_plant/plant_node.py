"""``plant_node``: the flexible-joint plant on the ROS graph; in lockstep, the graph's clock.

Topics (``docs/CONTRACTS.md``; QoS reliable, volatile, depth 1000, so nothing is dropped):

* publishes ``/clock``, ``/joint_states`` (q, qd, effort = joint torque
  ``K(theta-q) + D(thd-qd)``), ``/motor_states`` (theta, thd, effort = motor torque applied
  over the period that ended at ``t_k``; at tick 0 the start-up torque ``G(q0)``) and
  ``/disturbance`` (effort = ``tau_ext`` applied over ``[t_k, t_k + Ts)``), all stamped
  ``t_k = k Ts`` from integer nanoseconds;
* subscribes ``/effort_command`` (effort, joint names in any order or none);
* services ``/set_disturbance`` (rcl_interfaces/srv/SetParameters) and ``/start``
  (std_srvs/Trigger, used when ``plant.wait_for_start`` is true).

Start-up: tick 0 is published only once ``/joint_states`` has ``plant.wait_for_subscribers``
matched subscriptions, ``/clock`` ``plant.wait_for_clock_subscribers``, ``/effort_command``
``plant.wait_for_publishers`` matched publishers, every subscription the graph shows on a
tick topic is matched (for at most 2 s: one with an incompatible QoS never matches), and
(``plant.wait_for_start``) ``/start`` was called. Matched counts come from the DDS
endpoints (``get_subscription_count``), so the first tick is not lost.

Lockstep: publish tick k; wait for a valid ``/effort_command`` stamped exactly ``t_k``
(others are rejected); integrate ``[t_k, t_k + Ts]``; publish tick k+1. For
``plant.end_time_s = N Ts`` ticks 0..N-1 are published; the command of tick N-1 is
integrated, then the plant idles (services still answer) until SIGINT.

Real time: a wall-clock timer every Ts integrates with the latest valid command; if its
stamp is older than ``plant.staleness_s`` (sim time of the tick minus the stamp), the
period runs in the safe mode (``plant.safe_mode``). Before the first command the start-up
torque ``G(q0)`` counts as a command stamped 0. A period that takes longer than Ts to
compute delays the timer: the plant then runs slower than real time (no catch-up steps).

Rejected commands (NaN/Inf, wrong length, unknown or repeated names, wrong stamp) are
counted; the first of a burst is logged with its reason, the end of a burst with the
count, and the shutdown line gives the totals:
``plant_node: stopped at tick k (t=... s): R commands rejected, S safe-mode periods``.

Exit codes: 0 on SIGINT, 2 for a bad parameter (one line naming the key), 3 when the plant
diverges (error log with time and joint).
"""

import math
import sys
import time

from builtin_interfaces.msg import Time
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from twin_common.params_file import ParamsError
from twin_common.ros.spin import spin_hot
from twin_description.ros_params import declare_structure

from twin_plant.command import CommandError, CommandParser
from twin_plant.disturbance import DisturbanceRequestError, parse_disturbance_request
from twin_plant.plant import (
    NODE_NAME,
    PLANT_PARAMETERS,
    FlexibleJointPlant,
    PlantConfig,
    PlantDivergenceError,
)

QOS_DEPTH = 10000
EXIT_PARAMS, EXIT_DIVERGED = 2, 3
_READY_POLL_S = 0.01
_GRAPH_GRACE_S = 2.0  # how long tick 0 waits for subscriptions seen on the graph to match
_TYPES = {'double': Parameter.Type.DOUBLE, 'int': Parameter.Type.INTEGER,
          'bool': Parameter.Type.BOOL, 'string': Parameter.Type.STRING,
          'double_array': Parameter.Type.DOUBLE_ARRAY}


def _stamp(t_ns: int) -> Time:
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def _declare_plant_parameters(node: Node) -> dict:
    """Declare every ``plant.*`` parameter (typed, described, ranged; no default: the values
    come from ``config/plant.yaml``) and return those that are set."""
    values = {}
    for name, (kind, _size, rule, text) in PLANT_PARAMETERS.items():
        descriptor = ParameterDescriptor(description=text)
        if rule in ('positive', 'nonnegative') and kind == 'double':
            descriptor.floating_point_range = [FloatingPointRange(from_value=0.0,
                                                                  to_value=math.inf)]
        elif rule in ('positive', 'nonnegative') and kind == 'int':
            descriptor.integer_range = [IntegerRange(from_value=0, to_value=2**62, step=1)]
        try:
            node.declare_parameter(name, _TYPES[kind], descriptor)
        except Exception as exc:  # rclpy raises several types for a mistyped value
            raise ParamsError(f'parameter {name!r}: {exc}') from None
        try:
            value = node.get_parameter(name).value
        except ParameterUninitializedException:
            continue  # not in any params file: PlantConfig names it as missing
        if value is not None:
            values[name] = list(value) if kind == 'double_array' else value
    return values


def _params_files(argv: list[str]) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == '--params-file']


class PlantNode(Node):
    """Wires :class:`~twin_plant.plant.FlexibleJointPlant` to topics and services."""

    def __init__(self, argv: list[str] | None = None):
        super().__init__(NODE_NAME)
        files = _params_files(list(sys.argv if argv is None else argv))
        origin = f'plant_node parameters (from {", ".join(files) or "no params file"})'
        structure = declare_structure(self)
        values = _declare_plant_parameters(self)
        self.config = PlantConfig.from_params({**structure.to_params(), **values}, origin)
        self.plant = FlexibleJointPlant(self.config)
        self.done = Future()  # result: an exit code, when the node must stop
        self._parser = CommandParser(self.plant.joint_names)
        self._n_ticks = self.config.n_ticks
        self._period_ns = self.config.period_ns
        self._staleness_ns = round(self.config.staleness_s * 1e9)
        self._published = 0  # ticks published; the next one is t_(published)
        self._started = False
        self._finished = False
        self._start_requested = not self.config.wait_for_start
        self._minimums_met_at = None
        self._rejected = 0
        self._burst = 0
        self._safe_periods = 0
        self._safe_burst = False
        self._command = self.plant.equilibrium_torque.copy()
        self._command_stamp_ns = 0
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self._clock_pub = self.create_publisher(Clock, '/clock', qos)
        self._joint_pub = self.create_publisher(JointState, '/joint_states', qos)
        self._motor_pub = self.create_publisher(JointState, '/motor_states', qos)
        self._disturbance_pub = self.create_publisher(JointState, '/disturbance', qos)
        self.command_subscription = self.create_subscription(JointState, '/effort_command',
                                                     self._on_command, qos)
        self.create_service(SetParameters, '/set_disturbance', self._on_set_disturbance)
        self.create_service(Trigger, '/start', self._on_start)
        names = list(self.plant.joint_names)
        self._clock_msg = Clock()
        self._joint_msg, self._motor_msg, self._disturbance_msg = (
            JointState(name=names), JointState(name=names), JointState(name=names))
        self._ready_timer = self.create_timer(_READY_POLL_S, self._on_ready_poll)
        self._tick_timer = None
        c = self.config
        self.get_logger().info(
            f'{c.mode}, Ts = {c.control_period_s * 1e3:g} ms, {c.substeps} RK4 sub-steps '
            f'(h = {c.substep_s * 1e6:.4g} us), '
            f'{f"{self._n_ticks} ticks" if self._n_ticks else "no end time"}, safe mode '
            f'{c.safe_mode}, payload {c.payload.mass_kg:g} kg, parameter set '
            f'{c.structure.parameter_set!r}')

    # -- start-up ---------------------------------------------------------------------
    def _ready(self) -> bool:
        c = self.config
        if self._joint_pub.get_subscription_count() < c.wait_for_subscribers \
                or self._clock_pub.get_subscription_count() < c.wait_for_clock_subscribers \
                or self.command_subscription.get_publisher_count() < c.wait_for_publishers:
            self._minimums_met_at = None
            return False
        unmatched = [pub.topic_name for pub in (self._clock_pub, self._joint_pub,
                                                self._motor_pub, self._disturbance_pub)
                     if pub.get_subscription_count() < self.count_subscribers(pub.topic_name)]
        if not unmatched:
            return True
        now = time.monotonic()
        if self._minimums_met_at is None:
            self._minimums_met_at = now
        if now - self._minimums_met_at < _GRAPH_GRACE_S:
            return False
        # A subscription that never matches has an incompatible QoS; do not wait forever.
        self.get_logger().warning(f'starting although subscriptions of {", ".join(unmatched)} '
                                  f'are still unmatched after {_GRAPH_GRACE_S:g} s '
                                  '(incompatible QoS?)')
        return True

    def _on_ready_poll(self) -> None:
        if not (self._start_requested and self._ready()):
            return
        self._ready_timer.cancel()
        self._started = True
        self.get_logger().info('subscribers matched: publishing tick 0')
        self._publish_tick()
        if self.config.mode == 'realtime':
            self._tick_timer = self.create_timer(self.config.control_period_s,
                                                 self._on_realtime_tick)

    def _on_start(self, _request, response):
        self._start_requested = True
        response.success = True
        response.message = (f'running, tick {self._published - 1}' if self._started else
                            'starting: tick 0 once the subscribers are matched')
        return response

    # -- ticks ------------------------------------------------------------------------
    def _publish_tick(self) -> None:
        plant = self.plant
        stamp = _stamp(plant.time_ns)
        self._clock_msg.clock = stamp
        self._clock_pub.publish(self._clock_msg)
        msg = self._joint_msg
        msg.header.stamp = stamp
        msg.position, msg.velocity, msg.effort = (plant.q.tolist(), plant.qd.tolist(),
                                                  plant.joint_torque.tolist())
        self._joint_pub.publish(msg)
        msg = self._motor_msg
        msg.header.stamp = stamp
        msg.position, msg.velocity, msg.effort = (plant.theta.tolist(), plant.thetad.tolist(),
                                                  plant.tau_motor.tolist())
        self._motor_pub.publish(msg)
        msg = self._disturbance_msg
        msg.header.stamp = stamp
        msg.effort = plant.disturbance_torque().tolist()
        self._disturbance_pub.publish(msg)
        self._published += 1

    def _advance(self, tau) -> None:
        """One control period (``tau`` None: safe mode), then the next tick or the end."""
        try:
            if tau is None:
                self.plant.step_safe()
            else:
                self.plant.step(tau)
        except PlantDivergenceError as exc:
            self.get_logger().error(str(exc))
            self._finished = True
            if self._tick_timer is not None:
                self._tick_timer.cancel()
            self.done.set_result(EXIT_DIVERGED)
            return
        if self._n_ticks and self._published >= self._n_ticks:
            self._finished = True
            if self._tick_timer is not None:
                self._tick_timer.cancel()
            self.get_logger().info(f'run complete: {self._n_ticks} ticks, '
                                   f'{self._rejected} commands rejected')
            return
        self._publish_tick()

    def _reject(self, reason: str) -> None:
        self._rejected += 1
        self._burst += 1
        if self._burst == 1:
            keep = ('still waiting for a valid one' if self.config.mode == 'lockstep' else
                    'keeping the last valid one')
            self.get_logger().warning(f'rejected /effort_command: {reason} ({keep}; further '
                                      'rejections are counted)')

    def _on_command(self, msg: JointState) -> None:
        if self._finished:
            return
        try:
            tau = self._parser.parse(msg.name, msg.effort)
        except CommandError as exc:
            self._reject(str(exc))
            return
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        awaited_ns = (self._published - 1) * self._period_ns
        if not self._started:
            self._reject('command before tick 0')
            return
        if stamp_ns != awaited_ns if self.config.mode == 'lockstep' else stamp_ns > awaited_ns:
            self._reject(f'stamp {stamp_ns * 1e-9:.6f} s, expected '
                         f'{"" if self.config.mode == "lockstep" else "<= "}'
                         f'{awaited_ns * 1e-9:.6f} s')
            return
        if self._burst:
            self.get_logger().info(f'valid /effort_command again after {self._burst} rejected '
                                   f'({self._rejected} in total)')
            self._burst = 0
        if self.config.mode == 'lockstep':
            self._advance(tau)
        else:
            self._command, self._command_stamp_ns = tau, stamp_ns

    def _on_realtime_tick(self) -> None:
        if self._finished:
            return
        age_ns = self.plant.time_ns - self._command_stamp_ns
        if age_ns > self._staleness_ns:
            self._safe_periods += 1
            if not self._safe_burst:
                self._safe_burst = True
                self.get_logger().warning(
                    f'no command newer than {self.config.staleness_s:g} s at '
                    f't={self.plant.time_s:.3f} s: safe mode {self.config.safe_mode}')
            self._advance(None)
            return
        if self._safe_burst:
            self._safe_burst = False
            self.get_logger().info(f'fresh command at t={self.plant.time_s:.3f} s: leaving '
                                   'the safe mode')
        self._advance(self._command)

    # -- disturbance ------------------------------------------------------------------
    def _on_set_disturbance(self, request, response):
        now_s = self._published * self._period_ns * 1e-9
        values = {}
        try:
            for p in request.parameters:
                if p.name in values:
                    raise DisturbanceRequestError(f'parameter {p.name!r} given twice')
                values[p.name] = parameter_value_to_python(p.value)
            r = parse_disturbance_request(values, now_s, len(self.plant.joint_names))
            if r.clear:
                self.plant.clear_disturbance(at_s=r.start_s, joint_index0=r.joint_index)
            else:
                self.plant.set_disturbance(r.joint_index, r.torque_nm, r.start_s, r.duration_s)
            result = SetParametersResult(successful=True,
                                         reason=r.describe(self.plant.joint_names))
            self.get_logger().info(f'/set_disturbance {result.reason}')
        except DisturbanceRequestError as exc:
            result = SetParametersResult(successful=False, reason=f'rejected: {exc}')
            self.get_logger().warning(f'/set_disturbance {result.reason}')
        response.results = [result]
        return response

    def summary(self) -> str:
        tick = max(self._published - 1, 0)
        return (f'plant_node: stopped at tick {tick} (t={tick * self._period_ns * 1e-9:.3f} '
                f's): {self._rejected} commands rejected, {self._safe_periods} safe-mode '
                'periods')


def _executor(context=None):
    """The SingleThreadedExecutor. rclpy 7.1.6's ``rclpy.experimental.EventsExecutor`` was
    tried: its timers run, but service requests are never dispatched and SIGINT leaves it
    spinning (``rcl_trigger_guard_condition() failed``), so it is not usable here."""
    return SingleThreadedExecutor(context=context)


def _fail(exc: Exception) -> int:
    """Bad start-up input: one line on stderr; the exit code for bad parameters."""
    print(f"plant_node: error: {' '.join(str(exc).split())}", file=sys.stderr)
    return EXIT_PARAMS


def main(args=None):
    try:
        rclpy.init(args=args)
    except _rclpy.RCLError as exc:  # e.g. a params file that rcl cannot parse
        sys.exit(_fail(exc))
    node = None
    code = 0
    try:
        node = PlantNode(argv=args)
        executor = _executor()
        executor.add_node(node)
        if node.config.mode == 'lockstep':  # /effort_command without executor overhead
            spin_hot(executor, [node.command_subscription], done=node.done)
        else:  # the tick timer needs the executor every period
            executor.spin_until_future_complete(node.done)
        code = node.done.result() or 0
    except ParamsError as exc:
        code = _fail(exc)
    except ParameterUninitializedException as exc:  # a structural parameter not in any file
        code = _fail(f'{exc} (expected in a --params-file)')
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            print(node.summary(), file=sys.stderr, flush=True)
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)
