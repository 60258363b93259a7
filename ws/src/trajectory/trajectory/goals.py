"""Goals at run time: a ``trajectory_msgs/JointTrajectory`` (as ros2_controllers' joint
trajectory controller takes it) turned into quintic segments from the reference's current
state. Pure (no rclpy, no message types: the node hands over arrays).

A goal holds ``m`` points ``p_1..p_m`` at times ``t_1 < .. < t_m`` after its arrival
``t_0`` (``time_from_start``), optionally with velocities and accelerations. The plan is a
:class:`trajectory.reference.ReferenceGenerator` through

    (t_0, q_d(t_0), qd_d(t_0), qdd_d(t_0)) -> (t_0 + t_1, p_1) -> ... -> (t_0 + t_m, p_m)

so position, velocity and acceleration stay continuous where the goal takes over. Point
states come from the goal if it gives velocities (accelerations default to 0); otherwise
the interior ones make the clamped minimum-jerk quintic spline
(:func:`trajectory.quintic.min_jerk_spline_derivatives`). The last point is reached at rest
(the reference holds it), so a goal that gives it a velocity is rejected. Checks, each a
:class:`GoalRejectedError` with the reason: joint names (any order, all of them), sizes,
finiteness, increasing times, every point and the sampled path within the position limits,
and the path's exact peak velocity and acceleration within the limits.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from trajectory.quintic import min_jerk_spline_derivatives
from trajectory.reference import ReferenceConfig, ReferenceConfigError, ReferenceGenerator

# Position limits are checked on the path sampled at this step [s] (and at every knot).
POSITION_CHECK_STEP_S = 1e-3


class GoalRejectedError(ValueError):
    """A goal that cannot be followed; the message is the reason."""


@dataclass(frozen=True)
class JointLimits:
    """Per joint (N,): position bounds [rad], velocity and acceleration limits [rad/s, rad/s^2]
    (``inf`` for none)."""

    lower_rad: np.ndarray
    upper_rad: np.ndarray
    max_velocity_rad_s: np.ndarray
    max_acceleration_rad_s2: np.ndarray


@dataclass(frozen=True)
class Goal:
    """A received trajectory: ``joint_names`` (its order), ``times_s`` (m,) from its arrival,
    ``positions`` (m, N), and ``velocities`` / ``accelerations`` (m, N) or None."""

    joint_names: Sequence[str]
    times_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None = None
    accelerations: np.ndarray | None = None


def _reorder(goal: Goal, names: Sequence[str]) -> tuple[np.ndarray, ...]:
    given = list(goal.joint_names)
    if sorted(given) != sorted(names) or len(set(given)) != len(given):
        raise GoalRejectedError(f'joint_names {given}: expected each of {list(names)} once')
    order = [given.index(n) for n in names]
    m = len(goal.times_s)
    if m < 1:
        raise GoalRejectedError('points: expected at least one point')
    out = []
    for label, values in (
        ('positions', goal.positions),
        ('velocities', goal.velocities),
        ('accelerations', goal.accelerations),
    ):
        if values is None:
            out.append(None)
            continue
        array = np.asarray(values, dtype=float)
        if array.shape != (m, len(names)):
            raise GoalRejectedError(
                f'points: {label}: expected {len(names)} values per point, '
                f'found shape {array.shape}'
            )
        if not np.all(np.isfinite(array)):
            raise GoalRejectedError(f'points: {label}: expected finite values')
        out.append(array[:, order])
    return tuple(out)


def plan_goal(
    goal: Goal, joint_names: Sequence[str], now_s: float, state: np.ndarray, limits: JointLimits
) -> ReferenceGenerator:
    """The reference that follows ``goal`` from the current reference ``state``.

    Parameters
    ----------
    goal : Goal
    joint_names : sequence of str
        The reference's joint order (N names).
    now_s : float
        Sim time the goal takes over [s].
    state : (3, N) array
        ``q_d, qd_d, qdd_d`` of the current reference at ``now_s``.
    limits : JointLimits

    Returns
    -------
    ReferenceGenerator
        Holding the current state before ``now_s`` and the last point after the goal.

    Raises
    ------
    GoalRejectedError
        Any check of the module docstring fails; the message says which point and joint.
    """
    positions, velocities, accelerations = _reorder(goal, joint_names)
    times = np.asarray(goal.times_s, dtype=float)
    if not np.all(np.isfinite(times)) or times[0] <= 0 or np.any(np.diff(times) <= 0):
        raise GoalRejectedError(
            f'time_from_start {times.tolist()}: expected increasing times > 0 s'
        )
    for k, point in enumerate(positions):
        for j, name in enumerate(joint_names):
            if not limits.lower_rad[j] <= point[j] <= limits.upper_rad[j]:
                raise GoalRejectedError(
                    f'point {k + 1}: {name} = {point[j]:.6g} rad is outside its '
                    f'limits [{limits.lower_rad[j]:.6g}, '
                    f'{limits.upper_rad[j]:.6g}] rad'
                )
    waypoints = np.vstack([state[0], positions])
    durations = np.diff(np.r_[0.0, times])
    if velocities is None:
        knot_v, knot_a = min_jerk_spline_derivatives(waypoints, durations, state[1], state[2])
    else:
        last = [velocities[-1], None if accelerations is None else accelerations[-1]]
        if np.any(last[0] != 0) or (last[1] is not None and np.any(last[1] != 0)):
            raise GoalRejectedError(
                'the last point: expected velocities 0 and accelerations 0 '
                '(the reference holds it at rest)'
            )
        zeros = np.zeros_like(positions)
        knot_v = np.vstack([state[1], velocities])
        knot_a = np.vstack([state[2], zeros if accelerations is None else accelerations])
    v_max, a_max = limits.max_velocity_rad_s, limits.max_acceleration_rad_s2
    try:  # limits checked below, with this module's messages
        plan = ReferenceGenerator(
            ReferenceConfig(
                waypoints_rad=waypoints,
                segment_times_s=durations,
                waypoint_velocities_rad_s=knot_v,
                waypoint_accelerations_rad_s2=knot_a,
                start_time_s=now_s,
                joint_names=tuple(joint_names),
                origin='goal',
            )
        )
    except ReferenceConfigError as exc:
        raise GoalRejectedError(str(exc)) from None
    for label, peak, limit in (
        ('velocity', plan.peak_velocity_rad_s, v_max),
        ('acceleration', plan.peak_acceleration_rad_s2, a_max),
    ):
        over = np.flatnonzero(peak > limit * (1 + 1e-9))
        if over.size:
            j = int(over[0])
            raise GoalRejectedError(
                f'{joint_names[j]}: peak {label} {peak[j]:.6g} exceeds the limit {limit[j]:.6g}'
            )
    t = np.r_[np.arange(now_s, plan.end_time_s, POSITION_CHECK_STEP_S), plan.end_time_s]
    q = plan.sample(t)[0]
    for bound, side in ((limits.lower_rad, 'below'), (limits.upper_rad, 'above')):
        bad = q < bound - 1e-12 if side == 'below' else q > bound + 1e-12
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise GoalRejectedError(
                f'{joint_names[j]}: the path goes {side} its limit '
                f'{bound[j]:.6g} rad at t = {t[i]:.3f} s ({q[i, j]:.6g} rad)'
            )
    return plan
