"""Goals at run time (trajectory.goals): quintic segments from the current reference state
through a JointTrajectory's points, with limit checks."""

import numpy as np
import pytest
from trajectory.goals import Goal, GoalRejectedError, JointLimits, plan_goal

NAMES = ('j1', 'j2', 'j3')
LIMITS = JointLimits(
    np.array([-1.0, -2.0, -0.5]), np.array([1.0, 2.0, 0.5]), np.full(3, 2.0), np.full(3, 20.0)
)
STATE = np.array([[0.1, -0.2, 0.0], [0.3, 0.0, -0.1], [0.0, 0.5, 0.0]])  # q, qd, qdd


def test_goal_takes_over_continuously_and_passes_its_points():
    goal = Goal(
        ('j3', 'j1', 'j2'), np.array([1.0, 2.5]), np.array([[0.2, 0.6, 0.4], [-0.3, -0.5, 1.0]])
    )
    plan = plan_goal(goal, NAMES, 3.0, STATE, LIMITS)
    q, qd, qdd = plan.sample(3.0)
    np.testing.assert_allclose(np.array([q, qd, qdd]), STATE, atol=1e-12)  # C2 at take-over
    np.testing.assert_allclose(plan.sample(4.0)[0], [0.6, 0.4, 0.2], atol=1e-12)
    q_end, qd_end, qdd_end = plan.sample(5.5)
    np.testing.assert_allclose(q_end, [-0.5, 1.0, -0.3], atol=1e-12)
    np.testing.assert_allclose(np.r_[qd_end, qdd_end], 0.0, atol=1e-9)  # at rest at the end
    assert plan.sample(9.0)[0] == pytest.approx([-0.5, 1.0, -0.3])  # and held there
    t = np.linspace(3.0, 5.5, 2501)
    q, qd, qdd = plan.sample(t)
    assert np.all(q >= LIMITS.lower_rad - 1e-12) and np.all(q <= LIMITS.upper_rad + 1e-12)
    assert np.all(np.abs(qd) <= 2.0) and np.all(np.abs(qdd) <= 20.0)


def test_given_point_velocities_are_met():
    goal = Goal(
        NAMES,
        np.array([1.0, 2.0]),
        np.array([[0.3, 0.0, 0.1], [0.4, 0.0, 0.1]]),
        velocities=np.array([[0.2, 0.0, 0.0], [0.0, 0.0, 0.0]]),
    )
    plan = plan_goal(goal, NAMES, 0.0, STATE, LIMITS)
    np.testing.assert_allclose(plan.sample(1.0)[1], [0.2, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    'goal, reason',
    [
        (
            Goal(NAMES, np.array([1.0]), np.array([[1.5, 0.0, 0.0]])),
            r'point 1: j1 = 1.5 rad is outside its limits \[-1, 1\] rad',
        ),
        (
            Goal(NAMES, np.array([0.05]), np.array([[0.9, 0.0, 0.0]])),
            'j1: peak velocity .* exceeds the limit 2',
        ),
        (
            Goal(
                NAMES,
                np.array([1.0, 4.0]),
                np.array([[0.95, 0.0, 0.0], [0.0, 0.0, 0.0]]),
                velocities=np.array([[1.9, 0.0, 0.0], [0.0, 0.0, 0.0]]),
            ),
            'j1: the path goes above its limit 1 rad',
        ),
        (
            Goal(
                NAMES,
                np.array([1.0]),
                np.array([[0.5, 0.0, 0.0]]),
                velocities=np.array([[0.1, 0.0, 0.0]]),
            ),
            'the last point: expected velocities 0',
        ),
        (
            Goal(('j1', 'j2'), np.array([1.0]), np.array([[0.0, 0.0]])),
            r"joint_names \['j1', 'j2'\]: expected each of",
        ),
        (
            Goal(NAMES, np.array([1.0, 1.0]), np.zeros((2, 3))),
            'time_from_start .*: expected increasing times > 0 s',
        ),
        (
            Goal(NAMES, np.array([1.0]), np.array([[np.nan, 0.0, 0.0]])),
            'positions: expected finite values',
        ),
    ],
)
def test_goals_beyond_limits_are_rejected_with_the_reason(goal, reason):
    with pytest.raises(GoalRejectedError, match=reason):
        plan_goal(goal, NAMES, 0.0, STATE, LIMITS)
