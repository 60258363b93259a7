"""The reference of a run as data: its quintic knots, published once instead of every tick.

A :class:`~trajectory.reference.ReferenceGenerator` is fully given by its knots: the knot
times ``t_i`` and the states ``(q_d, q_d', q_d'')`` at them (the quintic of segment ``i`` is
the one through its two end states, :func:`trajectory.quintic.quintic_coefficients`). That
is what ``/reference_trajectory`` carries (trajectory_msgs/JointTrajectory, reliable,
transient local: docs/CONTRACTS.md), with ``header.stamp`` the takeover time ``t_s``: from
``t_s`` on, this plan is the reference (the run's first plan takes over at 0; a goal's plan
a little after the tick it arrived at, :data:`GOAL_LEAD_S`).

:func:`knots` and :func:`generator_from_knots` are the two directions; every consumer (the
reference node's per-tick ``/reference``, the controller, the in-process runner) samples
``generator_from_knots(knots(g))``, never ``g`` itself, so they agree bit for bit although
knot times travel as integer nanoseconds. :class:`ReferencePlans` is the sequence of plans
of a run: tick ``k`` samples the newest plan with ``t_s <= t_k``.
"""

from dataclasses import dataclass

import numpy as np

from trajectory.reference import ReferenceConfig, ReferenceGenerator, ReferenceTable

#: A goal takes over this long after the tick it arrived at [s], so that every consumer of
#: ``/reference_trajectory`` holds the new plan before its first tick.
GOAL_LEAD_S = 0.02


@dataclass(frozen=True)
class Knots:
    """A plan as knots: ``times_ns`` (K,) absolute sim times [ns], increasing;
    ``positions``, ``velocities``, ``accelerations`` (K, J) [rad, rad/s, rad/s^2];
    ``takeover_ns`` the sim time from which the plan is the reference."""

    takeover_ns: int
    times_ns: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    joint_names: tuple[str, ...]


def knots(generator: ReferenceGenerator, takeover_ns: int = 0) -> Knots:
    """The knots of ``generator`` (knot times rounded to nanoseconds)."""
    return Knots(
        int(takeover_ns),
        np.round(np.asarray(generator.knot_times_s) * 1e9).astype(np.int64),
        np.array(generator.config.waypoints_rad, dtype=float),
        np.array(generator.knot_velocities_rad_s, dtype=float),
        np.array(generator.knot_accelerations_rad_s2, dtype=float),
        tuple(generator.config.joint_names),
    )


def generator_from_knots(k: Knots, origin: str = '/reference_trajectory') -> ReferenceGenerator:
    """The plan of ``k``: rule ``given`` through the knot states, segment times from the knot
    times.

    Raises
    ------
    trajectory.reference.ReferenceConfigError
        Fewer than two knots, times not increasing, shapes that do not match the names.
    """
    times = np.asarray(k.times_ns, dtype=np.int64)
    return ReferenceGenerator(
        ReferenceConfig(
            waypoints_rad=k.positions,
            segment_times_s=np.diff(times) / 1e9,
            waypoint_velocities_rad_s=k.velocities,
            waypoint_accelerations_rad_s2=k.accelerations,
            start_time_s=int(times[0]) / 1e9 if times.size else 0.0,
            joint_names=k.joint_names,
            origin=origin,
        )
    )


def canonical(generator: ReferenceGenerator) -> ReferenceGenerator:
    """``generator`` as every consumer of its knots rebuilds it."""
    return generator_from_knots(knots(generator), generator.config.origin)


class ReferencePlans:
    """The plans of a run: sim time ``t`` takes the newest plan whose takeover time is at
    most ``t`` (the first plan before any). :meth:`sample_tick` reads rows of a
    :class:`~trajectory.reference.ReferenceTable` (``period_ns`` given), bitwise equal to
    :meth:`sample_at` of the tick's stamp."""

    def __init__(self, period_ns: int | None = None):
        self.period_ns = None if period_ns is None else int(period_ns)
        self._plans: list[tuple[int, ReferenceGenerator, ReferenceTable | None]] = []

    def __len__(self) -> int:
        return len(self._plans)

    def with_period(self, period_ns: int) -> 'ReferencePlans':
        """The same plans, sampled per tick of ``period_ns`` from tables."""
        out = ReferencePlans(period_ns)
        for takeover_ns, generator, _ in self._plans:
            out.add(takeover_ns, generator)
        return out

    def sample_stamp(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`sample_tick` when ``t_ns`` is a tick of ``period_ns``, else
        :meth:`sample_at` (bitwise equal either way)."""
        if self.period_ns is not None:
            k, offset = divmod(int(t_ns), self.period_ns)
            if offset == 0:
                return self.sample_tick(k)
        return self.sample_at(t_ns)

    def add(self, takeover_ns: int, generator: ReferenceGenerator) -> None:
        """A plan that takes over at ``takeover_ns`` (replacing any that take over later)."""
        table = None if self.period_ns is None else ReferenceTable(generator, self.period_ns)
        self._plans = [p for p in self._plans if p[0] < takeover_ns]
        self._plans.append((int(takeover_ns), generator, table))

    def add_knots(self, k: Knots) -> ReferenceGenerator:
        """:meth:`add` of the plan of ``k``; returns it."""
        generator = generator_from_knots(k)
        self.add(k.takeover_ns, generator)
        return generator

    def plan_at(self, t_ns: int) -> ReferenceGenerator:
        """The plan that is the reference at sim time ``t_ns``."""
        return self._entry(t_ns)[1]

    def _entry(self, t_ns: int) -> tuple[int, ReferenceGenerator, ReferenceTable | None]:
        if not self._plans:
            raise LookupError('no reference plan yet')
        for entry in reversed(self._plans):
            if entry[0] <= t_ns:
                return entry
        return self._plans[0]

    def sample_at(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_des, qd_des, qdd_des)`` at sim time ``t_ns`` [ns]."""
        return self.plan_at(t_ns).sample(int(t_ns) / 1e9)

    def sample_tick(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_des, qd_des, qdd_des)`` of tick ``k`` (read-only views; needs ``period_ns``)."""
        return self._entry(k * self.period_ns)[2].sample_tick(k)


class TickGaps:
    """The ticks a consumer of ``/clock`` has to answer when a tick arrives: that one, and
    any before it that never arrived (``t_k = k T``; ``T`` from the first two ticks seen).

    DDS's reliable, volatile delivery loses the first samples when a subscription matches
    the publisher after the publisher's side matched it (the plant checks its side only):
    then the first tick seen is not ``t_0 = 0``. That tick is held until the second gives
    ``T``; a gap later (``t - t_last > T``) is filled at once. Pure.
    """

    def __init__(self):
        self._last: int | None = None  # the last tick answered
        self._held: int | None = None  # the first tick seen, when it was not t_0
        self.period_ns: int | None = None

    def arrived(self, t_ns: int) -> list[int]:
        """The stamps to answer now [ns], in order, for the tick ``t_ns`` [ns] (empty for
        a tick answered already, or a first tick after t_0 while ``T`` is not known)."""
        last, held = self._last, self._held
        if last is None and held is None:
            if t_ns == 0:
                self._last = 0
                return [0]
            self._held = t_ns
            return []
        if last is None:  # second tick: T known, the held one and those before it due
            if t_ns <= held:
                return []
            self.period_ns = period = t_ns - held
            self._last, self._held = t_ns, None
            return [*range(held % period, held, period), held, t_ns]
        if t_ns <= last:
            return []
        if self.period_ns is None:
            self.period_ns = t_ns - last
        self._last = t_ns
        return [*range(last + self.period_ns, t_ns, self.period_ns), t_ns]
