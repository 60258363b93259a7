"""The run's joint reference: published once as a plan, and per tick for the record.

The path comes from the ``reference.*`` parameters (``config/reference.yaml``) through
:class:`trajectory.reference.ReferenceConfig`. docs/CONTRACTS.md:

* ``/reference_trajectory`` (trajectory_msgs/JointTrajectory, reliable, transient local):
  the plan as its quintic knots (:mod:`trajectory.plans`), published at start-up once this
  node's ``/clock`` subscription has matched a publisher, and on every accepted goal; the
  built-in controller samples it itself, so its tick needs no hop through this node. The
  controller answers no tick without a plan, so no tick goes out before this node gets
  ticks: DDS matches the two sides of a subscription separately, and a ``/clock`` whose
  publisher's side alone had matched lost a whole short run (``/reference`` 0 in the bag);
* ``/reference``: every ``/clock`` tick ``t_k`` is answered with one message (one point
  with q_d, q_d', q_d'' stamped ``t_k``, ``time_from_start = 0``) sampled from the same
  knots, so it is bit for bit what the controller used: the bag's record of the reference,
  and the input of a controller of your own that reads it per tick. Ticks whose ``/clock``
  never arrived are answered too, with the next one (:class:`trajectory.plans.TickGaps`:
  a subscription that matched the plant's publisher after the plant's side had matched it
  misses the first ticks).

Goals at run time: a trajectory_msgs/JointTrajectory on ``~/joint_trajectory`` (as
ros2_controllers' joint trajectory controller takes it; ``time_from_start`` counted from
the takeover time ``t_s`` = the last published tick + :data:`trajectory.plans.GOAL_LEAD_S`,
so every consumer holds the new plan before it applies) replaces the path from ``t_s`` on,
planned by :func:`trajectory.goals.plan_goal` from the current plan's state at ``t_s``
through its points within the arm's limits (the URDF's, or the joints file's). Each goal
gets one answer on ``~/goal_status`` (std_msgs/String, JSON: ``accepted``, ``reason``,
``start_s`` = ``t_s``, ``end_s``); a rejected goal leaves the path as it was and logs the
reason. The answer is volatile: a reader the status publisher has not matched yet would miss
it, and a client that sent the goal has matched its goal publisher, not necessarily its
status reader. So an answer waits, up to :data:`ANSWER_WAIT_S` of wall time, until the
status publisher has matched as many readers as the goal subscription has publishers
(``twin goal`` has one of each), and then goes out.
"""

import json
import math
import sys
import time

import numpy as np
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory
from twin_common.cdr import TrajectoryPointEncoder, decode_clock
from twin_common.ros.node import run_node
from twin_common.ros.params import declare_schema, params_origin, reject_unknown_overrides
from twin_common.ros.qos import topic_qos
from twin_description.arm import ROBOT_SCHEMA, arm_from_params
from twin_description.structure import PARAMETER_SET_SCHEMAS

from trajectory.goals import Goal, GoalRejectedError, JointLimits, plan_goal
from trajectory.plans import GOAL_LEAD_S, ReferencePlans, TickGaps, canonical, knots
from trajectory.reference import (
    JOINT_NAMES_SCHEMA,
    REFERENCE_SCHEMA,
    ReferenceConfig,
    ReferenceGenerator,
)
from trajectory.ros_plans import to_msg

NODE_NAME = 'reference_node'
_PLAN_POLL_S = 0.01  # how often the start-up plan and a goal's answer wait for a match
ANSWER_WAIT_S = 2.0  # the longest a goal's answer waits for its client's status reader


class ReferenceNode(Node):
    """Builds the reference from its parameters and answers each clock tick with it."""

    def __init__(self, argv: list[str] | None = None):
        super().__init__(NODE_NAME)
        origin = params_origin(NODE_NAME, sys.argv if argv is None else argv)
        values = declare_schema(self, REFERENCE_SCHEMA)
        values.update(declare_schema(self, JOINT_NAMES_SCHEMA))
        robot = declare_schema(self, ROBOT_SCHEMA)
        # The structural set reaches every node through /**: its names are not typos here.
        reject_unknown_overrides(self, *PARAMETER_SET_SCHEMAS, argv=argv)
        arm = arm_from_params(robot, origin) if robot.get('robot.urdf_file') else None
        config = ReferenceConfig.from_params({**values, **robot}, origin=origin)
        n = len(config.joint_names)
        v_max = (
            config.max_velocity_rad_s
            if config.max_velocity_rad_s is not None
            else np.full(n, np.inf)
        )
        a_max = (
            config.max_acceleration_rad_s2
            if config.max_acceleration_rad_s2 is not None
            else np.full(n, np.inf)
        )
        if arm is not None:
            self._limits = JointLimits(
                arm.position_lower_rad,
                arm.position_upper_rad,
                np.minimum(arm.velocity_limit_rad_s, v_max),
                a_max,
            )
        else:  # the paper arm's generated URDF: +-2 pi
            self._limits = JointLimits(
                np.full(n, -2 * math.pi), np.full(n, 2 * math.pi), v_max, a_max
            )
        self._now_ns = 0  # the last tick answered
        self._ticks = TickGaps()
        # Every sample comes from the knots, as the controller's.
        self._plans = ReferencePlans()
        self._plans.add(0, canonical(ReferenceGenerator(config)))
        self._joint_names = list(config.joint_names)
        self._publisher = self.create_publisher(
            JointTrajectory, '/reference', topic_qos('/reference')
        )
        self._plan_publisher = self.create_publisher(
            JointTrajectory, '/reference_trajectory', topic_qos('/reference_trajectory')
        )
        # /reference as CDR bytes, /clock taken raw (twin_common.cdr)
        n = len(self._joint_names)
        self._reference_cdr = TrajectoryPointEncoder(self._joint_names, (n, n, n, 0))
        self._clock_subscription = self.create_subscription(
            Clock, '/clock', self._on_clock, topic_qos('/clock'), raw=True
        )
        self.hot_subscriptions = [self._clock_subscription]
        self._plan_timer = self.create_timer(_PLAN_POLL_S, self._publish_first_plan)
        goal_qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self._goal_subscription = self.create_subscription(
            JointTrajectory, '~/joint_trajectory', self._on_goal, goal_qos
        )
        self._status = self.create_publisher(String, '~/goal_status', goal_qos)
        self._answers: list[tuple[float, str]] = []  # (send by [monotonic s], JSON)
        self._answer_timer = None
        gen = self._plans.plan_at(0)
        self.get_logger().info(
            f'{config.waypoints_rad.shape[0]} waypoints, rule {config.interior_rule}, '
            f't = {gen.start_time_s:.3f} .. {gen.end_time_s:.3f} s, segment times '
            f'{[round(float(x), 6) for x in gen.segment_times_s]} s'
        )

    def _publish_first_plan(self) -> None:
        """The plan at start-up, once a ``/clock`` publisher is matched (module docstring)."""
        if self._clock_subscription.get_publisher_count() < 1:
            return
        self.destroy_timer(self._plan_timer)
        self._plan_publisher.publish(to_msg(knots(self._plans.plan_at(0), 0)))

    def _on_goal(self, msg: JointTrajectory) -> None:
        takeover_ns = self._now_ns + round(GOAL_LEAD_S * 1e9)
        now = takeover_ns / 1e9
        answer = {'accepted': False, 'reason': '', 'start_s': now}
        try:
            points = msg.points
            goal = Goal(
                list(msg.joint_names),
                np.array(
                    [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in points]
                ),
                np.array([list(p.positions) for p in points], dtype=float).reshape(
                    len(points), -1
                ),
                velocities=(
                    np.array([list(p.velocities) for p in points], dtype=float)
                    if points and all(len(p.velocities) for p in points)
                    else None
                ),
                accelerations=(
                    np.array([list(p.accelerations) for p in points], dtype=float)
                    if points and all(len(p.accelerations) for p in points)
                    else None
                ),
            )
            state = np.array(self._plans.sample_at(takeover_ns))
            plan = canonical(plan_goal(goal, self._joint_names, now, state, self._limits))
        except (GoalRejectedError, ValueError) as exc:
            answer['reason'] = f'rejected: {exc}'
            self.get_logger().warning(f'goal at t = {now:.3f} s {answer["reason"]}')
        else:
            self._plans.add(takeover_ns, plan)
            self._plan_publisher.publish(to_msg(knots(plan, takeover_ns)))
            answer.update(
                accepted=True,
                end_s=plan.end_time_s,
                reason=f'accepted: {len(msg.points)} points, t = {now:.3f} .. '
                f'{plan.end_time_s:.3f} s',
            )
            self.get_logger().info(f'goal {answer["reason"]}')
        self._answers.append((time.monotonic() + ANSWER_WAIT_S, json.dumps(answer)))
        self._send_answers()

    def _send_answers(self) -> None:
        """Publish the waiting answers once every goal publisher can have its status reader
        matched, or when they have waited :data:`ANSWER_WAIT_S` (module docstring)."""
        readers = self._status.get_subscription_count()
        matched = readers >= self._goal_subscription.get_publisher_count()
        now = time.monotonic()
        while self._answers and (matched or self._answers[0][0] <= now):
            self._status.publish(String(data=self._answers.pop(0)[1]))
        if self._answers and self._answer_timer is None:
            self._answer_timer = self.create_timer(_PLAN_POLL_S, self._send_answers)
        elif not self._answers and self._answer_timer is not None:
            self.destroy_timer(self._answer_timer)
            self._answer_timer = None

    def _on_clock(self, data: bytes) -> None:
        t_ns = decode_clock(data)
        for stamp in self._ticks.arrived(t_ns):
            self._now_ns = stamp
            if self._plans.period_ns is None and self._ticks.period_ns is not None:
                # the tick period known (second tick): sample rows of tables from now on
                self._plans = self._plans.with_period(self._ticks.period_ns)
            q_des, qd_des, qdd_des = self._plans.sample_stamp(stamp)
            # one point, time_from_start 0: the point is at the stamp
            point = (q_des.tolist(), qd_des.tolist(), qdd_des.tolist())
            self._publisher.publish(self._reference_cdr.encode(stamp, *point))


def main(args=None):
    run_node(NODE_NAME, lambda: ReferenceNode(argv=args), args)


if __name__ == '__main__':
    main()
