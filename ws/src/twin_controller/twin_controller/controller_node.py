"""Controller node: the command of tick ``k`` from the state of ``k`` and the reference plan.

Subscribes ``/joint_states`` (sensor_msgs/JointState: q, qd) and ``/reference_trajectory``
(trajectory_msgs/JointTrajectory: the reference plan as quintic knots, transient local,
:mod:`trajectory.plans`); publishes ``/effort_command`` (JointState, effort = tau_cmd) and
``/controller/adaptation`` (JointState: position ``||theta_hat_i||``, velocity 1.0 where
``|e_i| > delta`` else 0.0, effort ``tau_reg_i``), both stamped with the tick's stamp
(docs/CONTRACTS.md). With a non-zero ``controller.motor_damping`` (the flexible-joint term,
beyond the paper) it also subscribes ``/motor_states`` (velocity = thd) and tick ``k`` needs
that message too.

The reference of tick ``k`` (q_des, qd_des, qdd_des) is sampled here from the plan that
holds at ``t_k`` (a goal's plan takes over at its ``header.stamp``), bit for bit what the
reference node publishes on ``/reference`` for the record: the tick waits for no other
node. States are buffered by ``header.stamp`` until the plan is in; tick ``k`` is computed
by :meth:`twin_controller.computed_torque.ComputedTorqueController.command` as soon as its
state (and motor state) is present. Of several states waiting, only the newest is answered
(real time: never a queue of old ticks; in lockstep there is only one).

Bad input (rule: never use it, never crash, never go silent in lockstep):

* a message with a stamp not after the last handled tick (stale) is dropped, nothing is
  published for it; but a joint state of the last handled tick itself (the plant repeats
  tick 0 while its command has not arrived: ``twin_plant.plant_node``) gets the same
  command again;
* a state of tick ``k`` with NaN/inf, a wrong length or unknown joint names is not used:
  the node publishes its *last safe command* (the last computed ``tau_cmd``; zero before
  the first) re-stamped ``t_k``, so the plant's lockstep goes on; the integral and the
  estimates do not change (the core never sees tick ``k``);
* a plan message that is malformed is not used (the previous plan stays), logged; a plan
  that arrives after its takeover tick was computed is used from the next tick, logged.

A burst of bad messages is logged once (its first reason), and its end once with a count.
"""

import math
import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory.plans import ReferencePlans
from trajectory.ros_plans import from_msg
from trajectory_msgs.msg import JointTrajectory
from twin_common.cdr import JointStateDecoder, JointStateEncoder
from twin_common.ros.node import run_node
from twin_common.ros.params import declare_schema, params_origin, reject_unknown_overrides
from twin_common.ros.qos import topic_qos
from twin_description.ros_params import declare_arm
from twin_description.structure import PARAMETER_SET_SCHEMAS

from twin_controller.computed_torque import (
    CONTROLLER_SCHEMA,
    ComputedTorqueController,
    ControllerConfig,
    ControllerInputError,
)

NODE_NAME = 'controller_node'


class _Burst:
    """Log the first bad message of a burst and, once, how many there were."""

    def __init__(self, logger):
        self._logger = logger
        self.count = 0

    def bad(self, reason: str) -> None:
        if self.count == 0:
            self._logger.warning(
                f'{reason}; not used (further bad messages of this burst are not logged)'
            )
        self.count += 1

    def good(self, t: float) -> None:
        if self.count:
            self._logger.info(
                f'valid input again at t = {t:.6f} s after {self.count} bad message(s)'
            )
            self.count = 0


class ControllerNode(Node):
    """Wires ``/joint_states`` + ``/reference`` to the computed-torque core, tick by tick."""

    def __init__(self, argv: list[str] | None = None):
        super().__init__(NODE_NAME)
        origin = params_origin(NODE_NAME, sys.argv if argv is None else argv)
        structure = declare_arm(self)
        values = declare_schema(self, CONTROLLER_SCHEMA)
        reject_unknown_overrides(self, *PARAMETER_SET_SCHEMAS, argv=argv)
        config = ControllerConfig.from_params(values, structure, origin=origin)
        self._core = ComputedTorqueController(config, structure)
        _warm_up(config, structure)
        self._names = list(structure.joint_names)
        self._index = {name: i for i, name in enumerate(self._names)}
        self._states: dict[int, tuple | str] = {}
        self._period_ns = round(config.control_period_s * 1e9)
        self._plans = ReferencePlans(self._period_ns)
        self._motors: dict[int, tuple | str] | None = {} if config.uses_motor_state else None
        self._last_ns = -1
        self._last_command: bytes | None = None  # the CDR of the last command sent
        self._safe_tau = np.zeros(len(self._names))
        self._safe_tau_reg = np.zeros(len(self._names))
        self._burst = _Burst(self.get_logger())
        # The two outputs of a tick are published as CDR bytes (twin_common.cdr).
        n = len(self._names)
        self._command_cdr = JointStateEncoder(self._names, (0, 0, n))
        self._adaptation_cdr = JointStateEncoder(self._names, (n, n, n))
        self._state_decoder = JointStateDecoder(self._names, (n, n, n))  # joint and motor
        self._not_adapting = [0.0] * n
        self._command_pub = self.create_publisher(
            JointState, '/effort_command', topic_qos('/effort_command')
        )
        self._adaptation_pub = self.create_publisher(
            JointState, '/controller/adaptation', topic_qos('/controller/adaptation')
        )
        # /motor_states first: the plant starts once every subscription it sees is matched,
        # and the launcher waits for this node's /joint_states subscription.
        motor = (
            ()
            if self._motors is None
            else (
                self.create_subscription(
                    JointState,
                    '/motor_states',
                    self._on_motor,
                    topic_qos('/motor_states'),
                    raw=True,
                ),
            )
        )
        states = motor + (
            self.create_subscription(
                JointState,
                '/joint_states',
                self._on_state,
                topic_qos('/joint_states'),
                raw=True,
            ),
        )
        self.newest_only = states
        self.hot_subscriptions = (
            *states,
            self.create_subscription(
                JointTrajectory,
                '/reference_trajectory',
                self._on_plan,
                topic_qos('/reference_trajectory'),
            ),
        )
        poles = config.error_dynamics_poles
        self.get_logger().info(
            f'mode {config.mode}, Ts = {config.control_period_s} s, parameter set '
            f'{structure.parameter_set!r}; nominal error poles (joint 1) '
            f'{np.round(np.sort_complex(poles[0]), 3).tolist()} 1/s'
        )

    # -- message -> arrays ----------------------------------------------------------------
    def _order(self, names) -> list[int] | str:
        names = list(names)
        if names == self._names:
            return list(range(len(names)))
        if sorted(names) != sorted(self._names):
            return f'joint names {names} are not {self._names}'
        return [names.index(n) for n in self._names]

    def _vectors(self, what: str, names, *fields) -> tuple | str:
        order = self._order(names)
        if isinstance(order, str):
            return f'{what}: {order}'
        out = []
        for label, values in fields:
            if len(values) != len(self._names):
                return f'{what}: {label}: expected {len(self._names)} values, found {len(values)}'
            if not all(map(math.isfinite, values)):  # a loop: numpy's all() costs more here
                return f'{what}: {label}: non-finite value {list(values)}'
            out.append(np.array(values, dtype=float)[order])
        return tuple(out)

    def _decoded(self, what: str, data: bytes) -> tuple | None:
        try:
            return self._state_decoder.decode(data)
        except ValueError as exc:  # not a JointState of any publisher of this contract
            self._burst.bad(f'{what}: {exc}')
            return None

    def _on_state(self, data: bytes) -> None:
        decoded = self._decoded('joint state', data)
        if decoded is None:
            return
        if decoded[0] == self._last_ns and self._last_command is not None:
            # The tick again (the plant repeats tick 0 while its command has not arrived):
            # the same answer again.
            self._command_pub.publish(self._last_command)
            return
        if self._stale(decoded[0], 'joint state'):
            return
        stamp, names, position, velocity, _ = decoded
        self._states[stamp] = self._vectors(
            'joint state', names, ('position', position), ('velocity', velocity)
        )
        self._try_tick(stamp)

    def _on_motor(self, data: bytes) -> None:
        decoded = self._decoded('motor state', data)
        if decoded is None or decoded[0] == self._last_ns:  # a repeated tick: answered
            return
        if self._stale(decoded[0], 'motor state'):
            return
        stamp, names, _, velocity, _ = decoded
        self._motors[stamp] = self._vectors('motor state', names, ('velocity', velocity))
        self._try_tick(stamp)

    def _on_plan(self, msg: JointTrajectory) -> None:
        try:
            knots = from_msg(msg, self._names)
            self._plans.add_knots(knots)
        except ValueError as exc:
            self.get_logger().error(
                f'/reference_trajectory not used ({" ".join(str(exc).split())}); '
                + ('keeping the previous plan' if len(self._plans) else 'no plan yet')
            )
            return
        takeover = knots.takeover_ns
        if takeover <= self._last_ns:
            self.get_logger().warning(
                f'reference plan for t >= {takeover / 1e9:.6f} s arrived after tick '
                f'{self._last_ns / 1e9:.6f} s: used from the next tick'
            )
        else:
            self.get_logger().info(
                f'reference plan: {len(knots.times_ns)} knots, takes over at '
                f'{takeover / 1e9:.6f} s'
            )
        for stamp in sorted(self._states):  # states that waited for the first plan
            self._try_tick(stamp)

    def _stale(self, stamp: int, what: str) -> bool:
        if stamp > self._last_ns:
            return False
        self._burst.bad(
            f'{what} stamped {stamp / 1e9:.6f} s is stale (last tick {self._last_ns / 1e9:.6f} s)'
        )
        return True

    # -- one tick -------------------------------------------------------------------------
    def _try_tick(self, stamp: int) -> None:
        if (
            stamp not in self._states
            or not self._plans
            or (self._motors is not None and stamp not in self._motors)
        ):
            return
        state, reference = self._states.pop(stamp), self._plans.sample_stamp(stamp)
        motor = None if self._motors is None else self._motors.pop(stamp)
        t = stamp / 1e9
        adapting = None
        reason = next((r for r in (state, motor) if isinstance(r, str)), None)
        if reason is None:
            try:
                tau = self._core.command(
                    t, *state, *reference, thetad=None if motor is None else motor[0]
                )
            except ControllerInputError as exc:
                reason = str(exc)
            else:
                self._safe_tau, self._safe_tau_reg = tau, self._core.tau_reg.copy()
                adapting = self._core.adapting.astype(float).tolist()
                self._burst.good(t)
        if reason is not None:
            self._burst.bad(f'tick t = {t:.6f} s: {reason}; holding the last safe command')
        self._last_ns = stamp
        for buffer in (self._states, self._motors or {}):
            for old in [s for s in buffer if s <= stamp]:
                del buffer[old]
        self._last_command = self._command_cdr.encode(stamp, self._safe_tau.tolist())
        self._command_pub.publish(self._last_command)
        self._adaptation_pub.publish(
            self._adaptation_cdr.encode(
                stamp,
                self._core.theta_norms().tolist(),
                self._not_adapting if adapting is None else adapting,
                self._safe_tau_reg.tolist(),
            )
        )


def _warm_up(config: ControllerConfig, structure) -> None:
    """One tick of a scratch core as the node runs it, so every compiled kernel is loaded
    before tick 0: the reference as the read-only rows ``ReferencePlans.sample_tick`` hands
    over (numba compiles read-only arrays apart) and the norms of ``/controller/adaptation``.
    The first call of a kernel costs 5-30 ms; tick 0 loaded both, and the controller missed
    the first real-time periods."""
    n = len(structure.joint_names)
    zeros = np.zeros(n)
    reference = np.zeros(n)
    reference.flags.writeable = False
    core = ComputedTorqueController(config, structure)
    core.command(0.0, zeros, zeros, reference, reference, reference, thetad=zeros)
    core.theta_norms()


def main(args=None):
    run_node(NODE_NAME, lambda: ControllerNode(argv=args), args)


if __name__ == '__main__':
    main()
