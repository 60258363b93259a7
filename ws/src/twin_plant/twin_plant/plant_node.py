"""``plant_node``: the flexible-joint plant on the ROS graph; in lockstep, the graph's clock.

Topics (``docs/CONTRACTS.md``; QoS from ``twin_common.topics``, reliable and deep, so nothing is
dropped):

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
endpoints (``get_subscription_count``). They are this side's: DDS matches each side of a
subscription separately, and a subscription whose own side matches after tick 0 went out
never gets it (reliable, volatile). So while no command of tick 0 has arrived, tick 0 is
published again every ``_TICK0_REPEAT_S`` (one warning): the consumers answer a tick once
(the reference node's ``TickGaps``, the controller re-sends its command of a tick it already
answered), and a repeated command of the tick the plant has just integrated is dropped, not
counted as rejected.

Lockstep: publish tick k; wait for a valid ``/effort_command`` stamped exactly ``t_k``
(others are rejected); integrate ``[t_k, t_k + Ts]``; publish tick k+1. For
``plant.end_time_s = N Ts`` ticks 0..N-1 are published; the command of tick N-1 is
integrated, then the plant idles (services still answer) until SIGINT.

Real time: sim time follows the wall clock from ``w0``: the moment the command of tick 0
arrives (with ``plant.wait_for_publishers`` > 0; else the moment tick 0 is published), so
the first answer of every node (loading compiled kernels, the first message of each type)
is not counted against the run. Period ``[t_(k-1), t_k]`` is integrated at the deadline
``w0 + k Ts`` with the latest valid command (stamped at most ``t_(k-1)``) and tick ``k``
is published. The deadline and
the command subscription share one wait set (:func:`twin_common.ros.spin.spin_hot`; no
rclpy timer), so a command that arrives within the period is the one used, exactly as in
lockstep. A command older than ``plant.staleness_s`` (sim time of the period start minus
its stamp) puts the period in the safe mode (``plant.safe_mode``); before the first command
the start-up torque ``G(q0)`` counts as a command stamped 0. A period that starts more
than ``plant.late_tolerance_s`` after its deadline is late; a plant more than a whole
period behind does not integrate the missed periods back to back (the controller would get
no turn between them: a delay of several periods in the loop): its clock slips, the
deadlines move by the overrun, and the total slip is counted (``clock_slip_s``). Late,
stale (older than the period start, within the bound) and safe-mode periods are counted,
with the largest lateness and the scheduling policy (SCHED_FIFO when the launcher asked for
it and it was permitted: :mod:`twin_common.realtime`), in the last log line and the run
record.

Rejected commands (NaN/Inf, wrong length, unknown or repeated names, wrong stamp) are
counted; the first of a burst is logged with its reason, the end of a burst with the
count, and the shutdown line gives the totals:
``plant_node: stopped at tick k (t=... s): R commands rejected, S safe-mode periods``.

Exit codes: 0 on SIGINT, 2 for a bad parameter (one line naming the key) or when another
``/clock`` publisher (another plant, a replay) is in the ROS domain at tick 0 (one line; no
tick is published), 3 when the plant diverges (error log with time and joint). With
``plant.run_record_file`` set, the run record of :class:`twin_plant.lockstep.TickProtocol`
(status, ticks, counters, divergence) is written there as JSON at exit: the launcher reads
it, nothing parses the log.
"""

from pathlib import Path
import sys
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from twin_common.atomic_files import write_json_atomic
from twin_common.cdr import JointStateDecoder, JointStateEncoder, clock_cdr
from twin_common.realtime import describe as describe_scheduling
from twin_common.ros.node import EXIT_PARAMS, fail_line, run_node
from twin_common.ros.params import declare_schema, params_origin, reject_unknown_overrides
from twin_common.ros.qos import topic_qos
from twin_description.ros_params import declare_arm
from twin_description.structure import PARAMETER_SET_SCHEMAS

from twin_plant.command import CommandError, CommandParser
from twin_plant.disturbance import (
    DisturbanceRequestError,
    RequestMemo,
    parse_disturbance_request,
)
from twin_plant.lockstep import Divergence, TickProtocol
from twin_plant.plant import (
    NODE_NAME,
    PLANT_SCHEMA,
    FlexibleJointPlant,
    PlantConfig,
    PlantDivergenceError,
)

EXIT_DIVERGED = 3
_READY_POLL_S = 0.01
_GRAPH_GRACE_S = 2.0  # how long tick 0 waits for subscriptions seen on the graph to match
_TICK0_REPEAT_S = 2.0  # tick 0 again while its command has not arrived (module docstring)


class PlantNode(Node):
    """Wires :class:`~twin_plant.plant.FlexibleJointPlant` to topics and services."""

    def __init__(self, argv: list[str] | None = None):
        super().__init__(NODE_NAME)
        origin = params_origin(NODE_NAME, sys.argv if argv is None else argv)
        structure = declare_arm(self)
        values = declare_schema(self, PLANT_SCHEMA)
        reject_unknown_overrides(self, *PARAMETER_SET_SCHEMAS, argv=argv)
        self.config = PlantConfig.from_params({**structure.to_params(), **values}, origin)
        self.plant = FlexibleJointPlant(self.config)
        c = self.config
        self.protocol = TickProtocol(c.period_ns, c.n_ticks, c.mode, round(c.staleness_s * 1e9))
        self.done = Future()  # result: an exit code, when the node must stop
        self._parser = CommandParser(self.plant.joint_names)
        self._start_requested = not c.wait_for_start
        self._minimums_met_at = None
        self._command = self.plant.equilibrium_torque.copy()
        self._command_stamp_ns = 0
        self._tick0_command = None  # (stamp, tau) of the first command accepted
        self._tick0_repeats = 0
        self._clock_pub = self.create_publisher(Clock, '/clock', topic_qos('/clock'))
        self._joint_pub = self.create_publisher(
            JointState, '/joint_states', topic_qos('/joint_states')
        )
        self._motor_pub = self.create_publisher(
            JointState, '/motor_states', topic_qos('/motor_states')
        )
        self._disturbance_pub = self.create_publisher(
            JointState, '/disturbance', topic_qos('/disturbance')
        )
        self.command_subscription = self.create_subscription(
            JointState,
            '/effort_command',
            self._on_command,
            topic_qos('/effort_command'),
            raw=True,  # parsed by twin_common.cdr.JointStateDecoder
        )
        # The hot loop (run_node) takes the commands; in real time it also keeps the deadline.
        self.hot_subscriptions = [self.command_subscription]
        self.deadline = self if c.mode == 'realtime' else None
        self._start_wall_ns = None  # w0; None until the real-time clock starts
        self._late_tolerance_ns = round(c.late_tolerance_s * 1e9)
        if c.mode == 'realtime':
            warm_up(self.config)
            self.protocol.scheduling = describe_scheduling()
            if not self.protocol.scheduling.startswith('SCHED_FIFO'):
                self.get_logger().warning(
                    f'real time under {self.protocol.scheduling} (no SCHED_FIFO): periods '
                    'may start late when the machine is loaded'
                )
        self._disturbance_answers = RequestMemo(self._disturbance_rejected)
        self.create_service(SetParameters, '/set_disturbance', self._on_set_disturbance)
        self.create_service(Trigger, '/start', self._on_start)
        # The tick messages are published as CDR bytes (twin_common.cdr: no message objects).
        n = len(self.plant.joint_names)
        self._state_cdr = JointStateEncoder(self.plant.joint_names, (n, n, n))
        self._disturbance_cdr = JointStateEncoder(self.plant.joint_names, (0, 0, n))
        self._command_decoder = JointStateDecoder(self.plant.joint_names, (0, 0, n))
        self._rows = np.zeros((5, n))  # q, qd, joint torque, theta, thd
        self._tau_ext = np.zeros(n)
        self._ready_timer = self.create_timer(_READY_POLL_S, self._on_ready_poll)
        self.get_logger().info(
            f'{c.mode}, Ts = {c.control_period_s * 1e3:g} ms, {c.substeps} {c.integrator} '
            f'sub-steps (h = {c.substep_s * 1e6:.4g} us), '
            f'{f"{c.n_ticks} ticks" if c.n_ticks else "no end time"}, safe mode '
            f'{c.safe_mode}, payload {c.payload.mass_kg:g} kg, parameter set '
            f'{c.structure.parameter_set!r}'
        )

    # -- start-up ---------------------------------------------------------------------
    def _ready(self) -> bool:
        c = self.config
        if (
            self._joint_pub.get_subscription_count() < c.wait_for_subscribers
            or self._clock_pub.get_subscription_count() < c.wait_for_clock_subscribers
            or self.command_subscription.get_publisher_count() < c.wait_for_publishers
        ):
            self._minimums_met_at = None
            return False
        unmatched = [
            pub.topic_name
            for pub in (self._clock_pub, self._joint_pub, self._motor_pub, self._disturbance_pub)
            if pub.get_subscription_count() < self.count_subscribers(pub.topic_name)
        ]
        if not unmatched:
            return True
        now = time.monotonic()
        if self._minimums_met_at is None:
            self._minimums_met_at = now
        if now - self._minimums_met_at < _GRAPH_GRACE_S:
            return False
        # A subscription that never matches has an incompatible QoS; do not wait forever.
        self.get_logger().warning(
            f'starting although subscriptions of {", ".join(unmatched)} '
            f'are still unmatched after {_GRAPH_GRACE_S:g} s '
            '(incompatible QoS?)'
        )
        return True

    def _foreign_clock(self) -> str | None:
        """Why this plant must not start: another ``/clock`` publisher in its domain (another
        plant or a replay: two clocks would drive each other's graph), or None."""
        publishers = self.get_publishers_info_by_topic('/clock')
        if len(publishers) <= 1:  # this plant's own
            return None
        return (
            f'ROS domain {self.context.get_domain_id()}: /clock has {len(publishers) - 1} '
            'other publisher(s) (another plant or a replay runs in this domain); '
            'refusing to start'
        )

    def _on_ready_poll(self) -> None:
        if not (self._start_requested and self._ready()):
            return
        self._ready_timer.cancel()
        refusal = self._foreign_clock()
        if refusal is not None:
            print(fail_line(NODE_NAME, refusal), file=sys.stderr, flush=True)
            self._stop(EXIT_PARAMS)
            return
        self.protocol.start()
        self.get_logger().info('subscribers matched: publishing tick 0')
        self._publish_tick()
        self._repeat_timer = self.create_timer(_TICK0_REPEAT_S, self._repeat_tick0)
        if self.config.wait_for_publishers == 0:
            self._start_wall_ns = time.monotonic_ns()

    def _repeat_tick0(self) -> None:
        """Tick 0 again while its command has not arrived (module docstring)."""
        protocol = self.protocol
        if self._tick0_command is not None or protocol.finished or protocol.published > 1:
            self.destroy_timer(self._repeat_timer)
            return
        if not self._tick0_repeats:
            self.get_logger().warning(
                f'no command for tick 0 after {_TICK0_REPEAT_S:g} s: publishing it again '
                'until one arrives (a subscription that matched late may have lost it; '
                'the recorder keeps each tick once)'
            )
        self._tick0_repeats += 1
        self._send_tick(False)

    def _on_start(self, _request, response):
        self._start_requested = True
        response.success = True
        response.message = (
            f'running, tick {self.protocol.published - 1}'
            if self.protocol.started
            else 'starting: tick 0 once the subscribers are matched'
        )
        return response

    # -- ticks ------------------------------------------------------------------------
    def _publish_tick(self, measured: bool = False) -> None:
        """Publish the tick at ``plant.time_ns``; ``measured``: ``self._rows`` holds its
        measurements already (written by the step)."""
        self._send_tick(measured)
        self.protocol.tick_published()

    def _send_tick(self, measured: bool) -> None:
        """The tick's four messages (:meth:`_publish_tick`, and tick 0 repeated)."""
        # The controller's inputs first (/joint_states, /motor_states): its answer is on the
        # critical path; /clock and /disturbance are for the reference node and the record.
        plant = self.plant
        t_ns = plant.time_ns
        rows = self._rows if measured else plant.measurements(self._rows)
        q, qd, joint_torque, theta, thetad = rows.tolist()
        self._joint_pub.publish(self._state_cdr.encode(t_ns, q, qd, joint_torque))
        self._motor_pub.publish(
            self._state_cdr.encode(t_ns, theta, thetad, plant.tau_motor.tolist())
        )
        self._clock_pub.publish(clock_cdr(t_ns))
        tau_ext = plant.disturbance_torque(out=self._tau_ext)
        self._disturbance_pub.publish(self._disturbance_cdr.encode(t_ns, tau_ext.tolist()))

    def _advance(self, tau) -> None:
        """One control period (``tau`` None: safe mode), then the next tick or the end."""
        protocol = self.protocol
        try:
            if tau is None:
                self.plant.step_safe(self._rows)
            else:
                self.plant.step(tau, self._rows)
        except PlantDivergenceError as exc:
            self.get_logger().error(str(exc))
            protocol.diverged(Divergence(exc.time_s, exc.joint, exc.quantity, exc.value, str(exc)))
            self._stop(EXIT_DIVERGED)
            return
        if protocol.run_complete():
            self.get_logger().info(
                f'run complete: {protocol.n_ticks} ticks, {protocol.rejected} commands rejected'
            )
            self._stop(None)
            return
        self._publish_tick(measured=True)

    def _stop(self, code: int | None) -> None:
        """No further tick; ``code``: end the node with it (None: idle until SIGINT)."""
        if code is not None:
            self.done.set_result(code)

    def _on_command(self, data: bytes) -> None:
        protocol = self.protocol
        if protocol.finished:
            return
        try:
            stamp, names, _, _, effort = self._command_decoder.decode(data)
            tau = self._parser.parse(names, effort)
            problem = protocol.command_problem(stamp)
        except (CommandError, ValueError) as exc:
            problem = str(exc)
        else:
            first = self._tick0_command
            if problem is not None and first is not None and stamp == first[0]:
                if np.array_equal(tau, first[1]):
                    return  # the answer to a repeated tick 0, again: nothing new
        if problem is not None:
            if protocol.reject(problem):
                keep = (
                    'still waiting for a valid one'
                    if protocol.mode == 'lockstep'
                    else 'keeping the last valid one'
                )
                self.get_logger().warning(
                    f'rejected /effort_command: {problem} ({keep}; further rejections are counted)'
                )
            return
        ended = protocol.accept()
        if self._tick0_command is None:  # the answers to tick 0's repeats drop (above)
            self._tick0_command = (stamp, tau.copy())
        if ended:
            self.get_logger().info(
                f'valid /effort_command again after {ended} rejected '
                f'({protocol.rejected} in total)'
            )
        if protocol.mode == 'lockstep':
            self._advance(tau)
            return
        self._command, self._command_stamp_ns = tau, stamp
        if self._start_wall_ns is None:  # tick 0 answered: the wall clock starts now
            self._start_wall_ns = time.monotonic_ns()
            self.get_logger().info('first command in: real time from now on')

    # -- real time: the deadline of the hot loop ---------------------------------------
    def next_deadline_ns(self) -> int | None:
        """Wall-clock (``time.monotonic_ns``) deadline of the next period, None before
        tick 0 and after the run."""
        protocol = self.protocol
        if self._start_wall_ns is None or protocol.finished:
            return None
        return self._start_wall_ns + protocol.published * protocol.period_ns

    def on_deadline(self, now_ns: int) -> None:
        """Integrate the period that ends now and publish its tick."""
        due = self.next_deadline_ns()
        if due is None:
            return
        protocol = self.protocol
        protocol.period_started(now_ns - due, self._late_tolerance_ns)
        if now_ns - due > protocol.period_ns:  # fell behind: slip, do not run periods blind
            protocol.clock_slip_ns += now_ns - due
            self._start_wall_ns += now_ns - due
        safe, change = self.protocol.period_is_safe(self.plant.time_ns, self._command_stamp_ns)
        if change == 'enter':
            self.get_logger().warning(
                f'no command newer than {self.config.staleness_s:g} s at '
                f't={self.plant.time_s:.3f} s: safe mode {self.config.safe_mode}'
            )
        elif change == 'leave':
            self.get_logger().info(
                f'fresh command at t={self.plant.time_s:.3f} s: leaving the safe mode'
            )
        self._advance(None if safe else self._command)

    # -- disturbance ------------------------------------------------------------------
    def _on_set_disturbance(self, request, response):
        values = {}
        try:
            for p in request.parameters:
                if p.name in values:
                    raise DisturbanceRequestError(f'parameter {p.name!r} given twice')
                values[p.name] = parameter_value_to_python(p.value)
        except DisturbanceRequestError as exc:
            response.results = [self._disturbance_rejected(str(exc))]
            return response
        response.results = [
            self._disturbance_answers.answer(values, lambda: self._disturb(values))
        ]
        return response

    def _disturb(self, values: dict) -> SetParametersResult:
        now_s = self.protocol.published * self.protocol.period_ns * 1e-9
        try:
            r = parse_disturbance_request(
                values, now_s, len(self.plant.joint_names), self.config.max_disturbance_nm
            )
            if r.clear:
                self.plant.clear_disturbance(at_s=r.start_s, joint_index0=r.joint_index)
            else:
                self.plant.set_disturbance(r.joint_index, r.torque_nm, r.start_s, r.duration_s)
        except DisturbanceRequestError as exc:
            return self._disturbance_rejected(str(exc))
        result = SetParametersResult(successful=True, reason=r.describe(self.plant.joint_names))
        self.get_logger().info(f'/set_disturbance {result.reason}')
        return result

    def _disturbance_rejected(self, reason: str) -> SetParametersResult:
        result = SetParametersResult(successful=False, reason=f'rejected: {reason}')
        self.get_logger().warning(f'/set_disturbance {result.reason}')
        return result

    def on_shutdown(self) -> None:
        """The last line, and the run record when ``plant.run_record_file`` is set."""
        print(self.protocol.summary(), file=sys.stderr, flush=True)
        if self.config.run_record_file:
            write_json_atomic(Path(self.config.run_record_file), self.protocol.record(), indent=2)


def warm_up(config: PlantConfig) -> None:
    """Run periods of a scratch plant as the node runs them (measurements written by the
    step: the node's call), so every compiled kernel is loaded before the real-time clock
    starts (the first call of each costs ~0.03-0.1 s: a real-time run whose first period
    loaded ``stage2_measurements`` started 27 ms late, and one whose tick 0 was the first
    call of ``plant_kernels.measurements``)."""
    scratch = FlexibleJointPlant(config)
    rows = np.zeros((5, len(scratch.joint_names)))
    scratch.measurements(rows)  # a tick published from the state (tick 0, a repeat)
    # a command as the node parses it: writable (numba compiles read-only arrays apart, and
    # the first period of every run loaded that kernel, 7-11 ms)
    tau = CommandParser(scratch.joint_names).parse([], scratch.equilibrium_torque.tolist())
    try:
        scratch.step(tau, rows)
        scratch.step_safe(rows)
        scratch.step(tau)
    except PlantDivergenceError:  # a tight test bound: the kernels are loaded all the same
        pass


def main(args=None):
    run_node(NODE_NAME, lambda: PlantNode(argv=args), args)


if __name__ == '__main__':
    main()
