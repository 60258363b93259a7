"""Template controller node: PD + gravity (:mod:`twin_examples.pd_gravity`) on the twin's
contract (docs/CONTRACTS.md, "Bring your own controller").

* ``/robot_description`` (std_msgs/String, transient local): the URDF; joint names, the
  model and the torque limits come from it, so the node fits any arm the twin runs.
* ``/joint_states`` (q, qd) and ``/reference`` (one point: q_d, qd_d, qdd_d) of tick ``k``,
  both stamped ``t_k``; paired by stamp, in any arrival order.
* publishes ``/effort_command`` (sensor_msgs/JointState: ``name`` = the joint names,
  ``effort`` = tau) stamped ``t_k``: exactly one per tick, once both halves of the tick
  are in. That is the lockstep rule: the plant integrates tick ``k`` only when this
  command arrives.
* a tick whose state or reference is unusable (names, sizes, NaN) gets the last command
  again, re-stamped ``t_k`` (the lockstep goes on; the reason is logged once per burst).

Parameters: ``pd.natural_frequency_rad_s``, ``pd.damping_ratio`` (its own) and
``gravity_m_s2`` (from the twin's parameter files, which every node receives).
"""

from builtin_interfaces.msg import Time
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory
from twin_common.ros.node import run_node

from twin_examples.pd_gravity import PdGravityConfig, PdGravityController, PdGravityError

_TICK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10000, reliability=ReliabilityPolicy.RELIABLE
)
_LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
PARAMETERS = {
    'pd.natural_frequency_rad_s': (20.0, 'closed-loop natural frequency omega [rad/s]'),
    'pd.damping_ratio': (1.0, 'damping ratio zeta [-]'),
    'gravity_m_s2': (9.81, 'gravity along -z of the root link [m/s^2]'),
}


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class PdGravityNode(Node):
    """Wires the graph's tick topics to :class:`PdGravityController`."""

    def __init__(self):
        super().__init__('pd_gravity_node')
        values = {
            name: self.declare_parameter(
                name, default, ParameterDescriptor(description=text)
            ).value
            for name, (default, text) in PARAMETERS.items()
        }
        self._config = PdGravityConfig(
            values['pd.natural_frequency_rad_s'],
            values['pd.damping_ratio'],
            values['gravity_m_s2'],
        )
        self._core: PdGravityController | None = None
        self._states: dict[int, object] = {}
        self._references: dict[int, object] = {}
        self._last_ns = -1
        self._last_tau: np.ndarray | None = None
        self._last_command: JointState | None = None
        self._bad = 0
        self._publisher = self.create_publisher(JointState, '/effort_command', _TICK_QOS)
        self.create_subscription(String, '/robot_description', self._on_description, _LATCHED_QOS)
        self.hot_subscriptions = (
            self.create_subscription(JointState, '/joint_states', self._on_state, _TICK_QOS),
            self.create_subscription(JointTrajectory, '/reference', self._on_reference, _TICK_QOS),
        )

    def _on_description(self, msg: String) -> None:
        try:
            self._core = PdGravityController(msg.data, self._config)
        except ValueError as exc:  # ArmError, PdGravityError: not an arm we can control
            self.get_logger().error(f'/robot_description: {exc}')
            return
        self._last_tau = None
        self.get_logger().info(
            f'PD + gravity on {len(self._core.joint_names)} joints '
            f'{list(self._core.joint_names)}, omega = '
            f'{self._config.natural_frequency_rad_s} rad/s, zeta = '
            f'{self._config.damping_ratio}'
        )
        for stamp in sorted(set(self._states) & set(self._references)):
            self._tick(stamp)

    def _on_state(self, msg: JointState) -> None:
        stamp = _stamp_ns(msg)
        if stamp == self._last_ns and self._last_command is not None:
            # The plant repeats tick 0 while its command has not arrived: answer again.
            self._publisher.publish(self._last_command)
        elif stamp > self._last_ns:
            self._states[stamp] = msg
            self._tick(stamp)

    def _on_reference(self, msg: JointTrajectory) -> None:
        stamp = _stamp_ns(msg)
        if stamp > self._last_ns:
            self._references[stamp] = msg
            self._tick(stamp)

    def _ordered(self, names, values) -> np.ndarray:
        """``values`` in the model's joint order (KeyError / ValueError if they do not fit)."""
        index = {name: i for i, name in enumerate(names)}
        if len(index) != len(values):
            raise ValueError(f'{len(names)} names for {len(values)} values')
        return np.array([values[index[name]] for name in self._core.joint_names], dtype=float)

    def _tick(self, stamp: int) -> None:
        if self._core is None or stamp not in self._states or stamp not in self._references:
            return
        state, reference = self._states.pop(stamp), self._references.pop(stamp)
        try:
            if len(reference.points) != 1:
                raise ValueError(f'reference: expected 1 point, found {len(reference.points)}')
            point = reference.points[0]
            tau = self._core.command(
                self._ordered(state.name, state.position),
                self._ordered(state.name, state.velocity),
                self._ordered(reference.joint_names, point.positions),
                self._ordered(reference.joint_names, point.velocities),
            )
            self._bad = 0
        except (KeyError, ValueError, PdGravityError) as exc:
            if self._bad == 0:
                self.get_logger().warning(
                    f'tick t = {stamp / 1e9:.6f} s: unusable input '
                    f'({exc!r}); repeating the last command'
                )
            self._bad += 1
            tau = (
                self._last_tau
                if self._last_tau is not None
                else np.zeros(len(self._core.joint_names))
            )
        self._last_tau = tau
        self._last_ns = stamp
        for buffer in (self._states, self._references):
            for old in [s for s in buffer if s <= stamp]:
                del buffer[old]
        command = JointState(name=list(self._core.joint_names), effort=tau.tolist())
        command.header.stamp = Time(sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        self._last_command = command
        self._publisher.publish(command)


def main(args=None):
    # The twin's one node main: rclpy init, bad parameters -> one line and exit 2, the hot
    # tick subscriptions spun without the executor's overhead, clean SIGINT/SIGTERM.
    run_node('pd_gravity_node', PdGravityNode, args)


if __name__ == '__main__':
    main()
