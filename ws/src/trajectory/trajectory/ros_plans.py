"""``/reference_trajectory`` messages <-> :class:`trajectory.plans.Knots`.

trajectory_msgs/JointTrajectory: ``header.stamp`` = the takeover time; one point per knot
with ``positions``, ``velocities``, ``accelerations`` and ``time_from_start`` = knot time
minus the takeover time (integer nanoseconds), the standard reading of a JointTrajectory
(point ``i`` is at ``header.stamp + time_from_start``).
"""

from collections.abc import Sequence

from builtin_interfaces.msg import Duration, Time
import numpy as np
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from trajectory.plans import Knots

_NS = 1_000_000_000


def to_msg(k: Knots) -> JointTrajectory:
    """The message of the plan ``k``."""
    sec, nanosec = divmod(int(k.takeover_ns), _NS)
    msg = JointTrajectory(joint_names=list(k.joint_names))
    msg.header.stamp = Time(sec=sec, nanosec=nanosec)
    points = []
    for i, t_ns in enumerate(np.asarray(k.times_ns, dtype=np.int64)):
        dsec, dnano = divmod(int(t_ns) - int(k.takeover_ns), _NS)
        points.append(
            JointTrajectoryPoint(
                positions=k.positions[i].tolist(),
                velocities=k.velocities[i].tolist(),
                accelerations=k.accelerations[i].tolist(),
                time_from_start=Duration(sec=dsec, nanosec=dnano),
            )
        )
    msg.points = points
    return msg


def from_msg(msg: JointTrajectory, joint_names: Sequence[str]) -> Knots:
    """The plan of ``msg`` in the consumer's joint order.

    Raises
    ------
    ValueError
        Other joint names, fewer than two points, a point without positions, velocities
        and accelerations for every joint, a non-finite value or times not increasing
        (the message says which).
    """
    names, wanted = list(msg.joint_names), list(joint_names)
    if sorted(names) != sorted(wanted):
        raise ValueError(f'joint names {names}, expected {wanted}')
    order = [names.index(n) for n in wanted]
    if len(msg.points) < 2:
        raise ValueError(f'expected at least 2 points (knots), found {len(msg.points)}')
    takeover = msg.header.stamp.sec * _NS + msg.header.stamp.nanosec
    times, rows = [], {'positions': [], 'velocities': [], 'accelerations': []}
    for i, point in enumerate(msg.points):
        for field, out in rows.items():
            values = getattr(point, field)
            if len(values) != len(wanted):
                raise ValueError(
                    f'point {i}: {field}: expected {len(wanted)} values, found {len(values)}'
                )
            row = np.asarray(values, dtype=float)[order]
            if not np.all(np.isfinite(row)):
                raise ValueError(f'point {i}: {field}: non-finite value {row.tolist()}')
            out.append(row)
        times.append(takeover + point.time_from_start.sec * _NS + point.time_from_start.nanosec)
    times = np.array(times, dtype=np.int64)
    if np.any(np.diff(times) <= 0):
        raise ValueError(f'time_from_start: expected increasing times, found {times.tolist()} ns')
    return Knots(
        int(takeover),
        times,
        np.array(rows['positions']),
        np.array(rows['velocities']),
        np.array(rows['accelerations']),
        tuple(wanted),
    )
