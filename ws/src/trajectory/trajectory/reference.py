"""The joint reference ``q_d(t), q_d'(t), q_d''(t)`` of a run (paper Sec. 2.1, eqs. (1)-(6)).

:class:`ReferenceConfig` is the validated description of a path (waypoints, and either segment
durations or velocity/acceleration limits for time scaling); :class:`ReferenceGenerator` turns
it into one quintic per segment and joint and samples it at any times. All joints share the
segment times, so they start and arrive together.

Waypoint velocities and accelerations come from one of two rules:

* ``given``: ``reference.waypoint_velocities_rad_s`` and/or
  ``reference.waypoint_accelerations_rad_s2`` prescribe them at every waypoint (a missing one
  of the two is zero); each segment is the quintic through its end states.
* ``min_jerk_spline`` (neither given): the path starts and ends at rest (eqs. (4)-(6) at the
  two ends) and the interior values make jerk and snap continuous as well, the C4 quintic
  spline of least integrated squared jerk
  (:func:`trajectory.quintic.min_jerk_spline_derivatives`). Two waypoints give exactly the
  paper's point-to-point quintic.

Either way ``q_d``, ``q_d'`` and ``q_d''`` are continuous at every waypoint. Before the first
waypoint's time and after the last one the reference holds that waypoint at rest.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from twin_common.params_file import ParamsError
from twin_common.schema import Param, Schema

from trajectory.quintic import (
    LIMIT_RTOL,
    QuinticError,
    derivative_coefficients,
    horner,
    min_jerk_spline_derivatives,
    peak_magnitudes,
    quintic_coefficients,
    rest_to_rest_duration,
    shortest_duration,
)

DEFAULT_JOINT_NAMES = tuple(f'joint{i}' for i in range(1, 7))
KEY_JOINT_NAMES = 'joint_names'
KEY_WAYPOINTS = 'reference.waypoints_rad'
KEY_SEGMENT_TIMES = 'reference.segment_times_s'
KEY_MAX_VELOCITY = 'reference.max_velocity_rad_s'
KEY_MAX_ACCELERATION = 'reference.max_acceleration_rad_s2'
KEY_WAYPOINT_VELOCITIES = 'reference.waypoint_velocities_rad_s'
KEY_WAYPOINT_ACCELERATIONS = 'reference.waypoint_accelerations_rad_s2'
KEY_START_TIME = 'reference.start_time_s'
REFERENCE_SCHEMA = Schema(
    'reference',
    'reference.',
    (
        Param(KEY_WAYPOINTS, 'double_array', 'rad', 'waypoints, row-major n x J, n >= 2'),
        Param(
            KEY_SEGMENT_TIMES,
            'double_array',
            's',
            'n - 1 segment durations > 0; unset: time scaling by the limits',
            'positive',
        ),
        Param(
            KEY_MAX_VELOCITY,
            'double_array',
            'rad/s',
            'joint velocity limits, 1 or J values (time scaling)',
            'positive',
        ),
        Param(
            KEY_MAX_ACCELERATION,
            'double_array',
            'rad/s^2',
            'joint acceleration limits, 1 or J values (time scaling)',
            'positive',
        ),
        Param(
            KEY_WAYPOINT_VELOCITIES,
            'double_array',
            'rad/s',
            'velocities at the waypoints, n x J; unset: minimum-jerk spline',
        ),
        Param(
            KEY_WAYPOINT_ACCELERATIONS,
            'double_array',
            'rad/s^2',
            'accelerations at the waypoints, n x J',
        ),
        Param(
            KEY_START_TIME,
            'double',
            's',
            'sim time of the first waypoint; held before',
            'nonnegative',
        ),
    ),
)
# The joint order, from the structural set (section /**) when the node receives it.
JOINT_NAMES_SCHEMA = Schema(
    'reference joints',
    '',
    (
        Param(
            KEY_JOINT_NAMES,
            'string_array',
            '-',
            'joint order of the reference (structural set; default joint1..joint6)',
        ),
    ),
)
# Optional names: the config's rules say which combinations are needed.
_OPTIONAL = (
    KEY_SEGMENT_TIMES,
    KEY_MAX_VELOCITY,
    KEY_MAX_ACCELERATION,
    KEY_WAYPOINT_VELOCITIES,
    KEY_WAYPOINT_ACCELERATIONS,
    KEY_START_TIME,
)
# Search interval of the time scaling for segments with moving ends [s]: below a microsecond
# no control loop can follow, above ~3 h no run lasts.
MIN_SEARCH_DURATION_S = 1e-6
MAX_SEARCH_DURATION_S = 1e4


class ReferenceConfigError(ParamsError):
    """A reference parameter is missing, malformed or cannot be met; names the key."""


def seconds_from_stamp(sec, nanosec) -> float | np.ndarray:
    """Time of a ``builtin_interfaces/Time`` in seconds, correctly rounded.

    ``(sec * 10^9 + nanosec) / 10^9`` in one division, so that the node and the in-process
    runner (which counts ticks in integer nanoseconds) sample at bitwise identical times.
    """
    ns = np.asarray(sec, dtype=np.int64) * 1_000_000_000 + np.asarray(nanosec, dtype=np.int64)
    seconds = ns / 1e9
    return float(seconds) if np.ndim(seconds) == 0 else seconds


def _array(value: Any, key: str, origin: str, *, ndim: int) -> np.ndarray:
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ReferenceConfigError(
            f'{origin}: key {key!r}: expected numbers, found {value!r}'
        ) from None
    if array.ndim != ndim:
        raise ReferenceConfigError(
            f'{origin}: key {key!r}: expected a {ndim}-d array, found shape {array.shape}'
        )
    if not np.all(np.isfinite(array)):
        i = int(np.flatnonzero(~np.isfinite(array.reshape(-1)))[0])
        raise ReferenceConfigError(
            f'{origin}: key {key!r}[{i}]: expected a finite value, '
            f'found {float(array.reshape(-1)[i])!r}'
        )
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class ReferenceConfig:
    """A multi-waypoint joint path; angles [rad], times [s], joint order ``joint_names``.

    Attributes
    ----------
    waypoints_rad : numpy.ndarray
        Shape ``(n, J)``, ``n >= 2`` waypoints (``reference.waypoints_rad``, row-major).
    segment_times_s : numpy.ndarray or None
        Shape ``(n - 1,)``, durations > 0 (``reference.segment_times_s``). ``None``: time
        scaling by the limits. Given together with limits, the durations are kept and
        checked against the limits.
    max_velocity_rad_s, max_acceleration_rad_s2 : numpy.ndarray or None
        Shape ``(J,)``, limits > 0 of ``|q_d'|`` and ``|q_d''|``; ``None`` for no limit.
    waypoint_velocities_rad_s, waypoint_accelerations_rad_s2 : numpy.ndarray or None
        Shape ``(n, J)``, prescribed waypoint states (rule ``given``); both ``None``: rule
        ``min_jerk_spline``.
    start_time_s : float
        Sim time [s] >= 0 of the first waypoint; the reference holds it before.
    joint_names : tuple of str
        ``J`` distinct names.
    """

    waypoints_rad: np.ndarray
    segment_times_s: np.ndarray | None = None
    max_velocity_rad_s: np.ndarray | None = None
    max_acceleration_rad_s2: np.ndarray | None = None
    waypoint_velocities_rad_s: np.ndarray | None = None
    waypoint_accelerations_rad_s2: np.ndarray | None = None
    start_time_s: float = 0.0
    joint_names: tuple[str, ...] = DEFAULT_JOINT_NAMES
    origin: str = field(default='<config>', compare=False)

    def __post_init__(self):
        origin = self.origin
        names = tuple(str(n) for n in self.joint_names)
        if not names or len(set(names)) != len(names):
            raise ReferenceConfigError(
                f'{origin}: key {KEY_JOINT_NAMES!r}: expected distinct '
                f'names, found {list(names)!r}'
            )
        object.__setattr__(self, 'joint_names', names)
        n_joints = len(names)
        waypoints = _array(self.waypoints_rad, KEY_WAYPOINTS, origin, ndim=2)
        if waypoints.shape[1] != n_joints:
            raise ReferenceConfigError(
                f'{origin}: key {KEY_WAYPOINTS!r}: expected rows of '
                f'{n_joints} joint values, found shape {waypoints.shape}'
            )
        n = waypoints.shape[0]
        if n < 2:
            raise ReferenceConfigError(
                f'{origin}: key {KEY_WAYPOINTS!r}: expected at least 2 '
                f'waypoints ({2 * n_joints} values), found {n}'
            )
        object.__setattr__(self, 'waypoints_rad', waypoints)
        if self.segment_times_s is not None:
            times = _array(self.segment_times_s, KEY_SEGMENT_TIMES, origin, ndim=1)
            if times.size != n - 1:
                raise ReferenceConfigError(
                    f'{origin}: key {KEY_SEGMENT_TIMES!r}: expected '
                    f'{n - 1} durations for {n} waypoints, found '
                    f'{times.size}'
                )
            if np.any(times <= 0):
                i = int(np.flatnonzero(times <= 0)[0])
                raise ReferenceConfigError(
                    f'{origin}: key {KEY_SEGMENT_TIMES!r}[{i}]: expected '
                    f'a duration > 0 s, found {float(times[i])!r}'
                )
            object.__setattr__(self, 'segment_times_s', times)
        for attr, key in (
            ('max_velocity_rad_s', KEY_MAX_VELOCITY),
            ('max_acceleration_rad_s2', KEY_MAX_ACCELERATION),
        ):
            value = getattr(self, attr)
            if value is None:
                continue
            limit = _array(value, key, origin, ndim=1)
            if limit.size != n_joints:
                raise ReferenceConfigError(
                    f'{origin}: key {key!r}: expected {n_joints} values '
                    f'(one per joint), found {limit.size}'
                )
            if np.any(limit <= 0):
                i = int(np.flatnonzero(limit <= 0)[0])
                raise ReferenceConfigError(
                    f'{origin}: key {key!r}[{i}]: expected a limit > 0, found {float(limit[i])!r}'
                )
            object.__setattr__(self, attr, limit)
        for attr, key in (
            ('waypoint_velocities_rad_s', KEY_WAYPOINT_VELOCITIES),
            ('waypoint_accelerations_rad_s2', KEY_WAYPOINT_ACCELERATIONS),
        ):
            value = getattr(self, attr)
            if value is None:
                continue
            states = _array(value, key, origin, ndim=2)
            if states.shape != waypoints.shape:
                raise ReferenceConfigError(
                    f'{origin}: key {key!r}: expected shape '
                    f'{waypoints.shape} like {KEY_WAYPOINTS}, found '
                    f'{states.shape}'
                )
            object.__setattr__(self, attr, states)
        try:
            start = float(self.start_time_s)
        except (TypeError, ValueError):
            start = float('nan')
        if not (np.isfinite(start) and start >= 0):
            raise ReferenceConfigError(
                f'{origin}: key {KEY_START_TIME!r}: expected a finite '
                f'time >= 0 s, found {self.start_time_s!r}'
            )
        object.__setattr__(self, 'start_time_s', start)
        if self.segment_times_s is None and not self.time_scaled:
            raise ReferenceConfigError(
                f'{origin}: key {KEY_SEGMENT_TIMES!r}: missing (give it, '
                f'or {KEY_MAX_VELOCITY} and/or {KEY_MAX_ACCELERATION} '
                'for time scaling)'
            )

    @property
    def time_scaled(self) -> bool:
        """True if any limit is given (durations chosen or checked by the limits)."""
        return self.max_velocity_rad_s is not None or self.max_acceleration_rad_s2 is not None

    @property
    def interior_rule(self) -> str:
        """``'given'`` or ``'min_jerk_spline'`` (module docstring)."""
        given = (
            self.waypoint_velocities_rad_s is not None
            or self.waypoint_accelerations_rad_s2 is not None
        )
        return 'given' if given else 'min_jerk_spline'

    @classmethod
    def from_params(cls, params: Mapping[str, Any], origin: str = '<params>') -> 'ReferenceConfig':
        """Build from a flat parameter dictionary (names ``reference.*``, see
        ``config/reference.yaml``); ``joint_names`` comes from the arm (``robot.*``, see
        :func:`twin_description.arm.arm_from_params`) or the structural set if present.

        Flat lists are row-major: ``reference.waypoints_rad`` holds ``n x J`` values. A limit
        may be one value for all joints.

        Raises
        ------
        ReferenceConfigError
            A key is missing or malformed; the message names ``origin`` and the key.
        """
        REFERENCE_SCHEMA.select(params, origin, ReferenceConfigError, optional=_OPTIONAL)
        if params.get('robot.urdf_file'):
            from twin_description.arm import arm_from_params

            names = arm_from_params(params, origin).joint_names
        else:
            names = tuple(str(n) for n in params.get(KEY_JOINT_NAMES, DEFAULT_JOINT_NAMES))
        n_joints = max(len(names), 1)

        def rows(key: str) -> np.ndarray | None:
            if key not in params:
                return None
            flat = _array(params[key], key, origin, ndim=1)
            if flat.size % n_joints:
                raise ReferenceConfigError(
                    f'{origin}: key {key!r}: expected rows of {n_joints} '
                    f'joint values (a multiple of {n_joints}), found '
                    f'{flat.size} values'
                )
            return flat.reshape(-1, n_joints)

        def limit(key: str) -> np.ndarray | None:
            if key not in params:
                return None
            value = _array(np.atleast_1d(params[key]), key, origin, ndim=1)
            return np.full(n_joints, value[0]) if value.size == 1 else value

        waypoints = rows(KEY_WAYPOINTS)
        if waypoints is None:
            raise ReferenceConfigError(f'{origin}: key {KEY_WAYPOINTS!r}: missing')
        times = params.get(KEY_SEGMENT_TIMES)
        start = params.get(KEY_START_TIME, 0.0)
        try:
            start = float(start)
        except (TypeError, ValueError):
            raise ReferenceConfigError(
                f'{origin}: key {KEY_START_TIME!r}: expected a number, found {start!r}'
            ) from None
        return cls(
            waypoints_rad=waypoints,
            segment_times_s=None
            if times is None
            else _array(np.atleast_1d(times), KEY_SEGMENT_TIMES, origin, ndim=1),
            max_velocity_rad_s=limit(KEY_MAX_VELOCITY),
            max_acceleration_rad_s2=limit(KEY_MAX_ACCELERATION),
            waypoint_velocities_rad_s=rows(KEY_WAYPOINT_VELOCITIES),
            waypoint_accelerations_rad_s2=rows(KEY_WAYPOINT_ACCELERATIONS),
            start_time_s=start,
            joint_names=names,
            origin=origin,
        )


class ReferenceGenerator:
    """Per-joint quintic segments of a :class:`ReferenceConfig`, sampled at any sim times.

    Segment times are the configured ones, or, with time scaling, the shortest that keep
    ``|q_d'| <= max_velocity_rad_s`` and ``|q_d''| <= max_acceleration_rad_s2`` on every joint:

    * rule ``given``: each segment on its own; a segment that starts and ends at rest gets
      the closed form of :func:`trajectory.quintic.rest_to_rest_duration`
      (``15 |h| / (8 v_max)``, ``sqrt(10 |h| / (sqrt(3) a_max))``), any other the search of
      :func:`trajectory.quintic.shortest_duration` on the exact peaks;
    * rule ``min_jerk_spline``: the segments couple through the interior waypoint states, so
      the proportions are the per-segment rest-to-rest times ``T0_i`` and all are scaled by
      one factor. Scaling time by ``lam`` divides velocities by ``lam`` and accelerations by
      ``lam^2`` (the spline of the scaled times is the time-scaled spline), hence
      ``lam = max(max |q'| / v_max, sqrt(max |q''| / a_max))`` over the spline of ``T0``; the
      binding joint and segment then sit exactly on their limit.

    Raises
    ------
    ReferenceConfigError
        Limits that no duration can meet (a prescribed waypoint state beyond a limit, no
        displacement to scale), or explicit ``segment_times_s`` that violate given limits.
    """

    def __init__(self, config: ReferenceConfig):
        self.config = config
        waypoints = config.waypoints_rad
        n, n_joints = waypoints.shape
        self._v_max = (
            np.full(n_joints, np.inf)
            if config.max_velocity_rad_s is None
            else config.max_velocity_rad_s
        )
        self._a_max = (
            np.full(n_joints, np.inf)
            if config.max_acceleration_rad_s2 is None
            else config.max_acceleration_rad_s2
        )
        if config.interior_rule == 'given':
            zeros = np.zeros_like(waypoints)
            self.knot_velocities_rad_s = (
                zeros
                if config.waypoint_velocities_rad_s is None
                else config.waypoint_velocities_rad_s
            )
            self.knot_accelerations_rad_s2 = (
                zeros
                if config.waypoint_accelerations_rad_s2 is None
                else config.waypoint_accelerations_rad_s2
            )
            self._check_given_states()
            times = (
                config.segment_times_s
                if config.segment_times_s is not None
                else self._scale_given()
            )
        else:
            times = (
                config.segment_times_s
                if config.segment_times_s is not None
                else self._scale_spline()
            )
            self.knot_velocities_rad_s, self.knot_accelerations_rad_s2 = (
                min_jerk_spline_derivatives(waypoints, times)
            )
        self.segment_times_s = np.array(times, dtype=float)
        self.knot_times_s = config.start_time_s + np.concatenate(
            ([0.0], np.cumsum(self.segment_times_s))
        )
        self.coefficients = self._coefficients(
            self.segment_times_s, self.knot_velocities_rad_s, self.knot_accelerations_rad_s2
        )
        # (4, n - 1, J, 6): position, velocity, acceleration and jerk polynomials.
        self._derivative_coefficients = derivative_coefficients(self.coefficients, 3)
        peak_v, peak_a = peak_magnitudes(self.coefficients, self.segment_times_s[:, None])
        self.peak_velocity_rad_s = peak_v.max(axis=0)
        self.peak_acceleration_rad_s2 = peak_a.max(axis=0)
        if config.time_scaled:
            self._check_limits(peak_v, peak_a)
        for array in (
            self.segment_times_s,
            self.knot_times_s,
            self.coefficients,
            self.knot_velocities_rad_s,
            self.knot_accelerations_rad_s2,
            self.peak_velocity_rad_s,
            self.peak_acceleration_rad_s2,
        ):
            array.setflags(write=False)

    # -- construction -----------------------------------------------------------------------

    def _error(self, key: str, message: str) -> ReferenceConfigError:
        return ReferenceConfigError(f'{self.config.origin}: key {key!r}: {message}')

    def _coefficients(self, times, velocities, accelerations) -> np.ndarray:
        q = self.config.waypoints_rad
        return quintic_coefficients(
            q[:-1],
            velocities[:-1],
            accelerations[:-1],
            q[1:],
            velocities[1:],
            accelerations[1:],
            np.asarray(times)[:, None],
        )

    def _check_given_states(self) -> None:
        names = self.config.joint_names
        for key, states, limit, unit in (
            (KEY_WAYPOINT_VELOCITIES, self.knot_velocities_rad_s, self._v_max, 'rad/s'),
            (KEY_WAYPOINT_ACCELERATIONS, self.knot_accelerations_rad_s2, self._a_max, 'rad/s^2'),
        ):
            over = np.abs(states) > limit
            if over.any():
                k, j = (int(i) for i in np.argwhere(over)[0])
                raise self._error(
                    key,
                    f'waypoint {k}, {names[j]}: expected |value| <= '
                    f'{limit[j]:.6g} {unit} (the limit), found '
                    f'{states[k, j]:.6g}; no duration can meet it',
                )

    def _no_displacement(self, segment: int) -> ReferenceConfigError:
        return self._error(
            KEY_WAYPOINTS,
            f'waypoints {segment} and {segment + 1} are equal: '
            'time scaling needs a displacement (give '
            f'{KEY_SEGMENT_TIMES} for a dwell)',
        )

    def _scale_given(self) -> np.ndarray:
        q, qd, qdd = (
            self.config.waypoints_rad,
            self.knot_velocities_rad_s,
            self.knot_accelerations_rad_s2,
        )
        times = np.empty(q.shape[0] - 1)
        for i in range(times.size):
            h = q[i + 1] - q[i]
            ends = (qd[i], qdd[i], qd[i + 1], qdd[i + 1])
            if not any(np.any(e) for e in ends):
                times[i] = rest_to_rest_duration(h, self._v_max, self._a_max)
                if times[i] <= 0:
                    raise self._no_displacement(i)
                continue

            def feasible(T, i=i):
                c = quintic_coefficients(q[i], qd[i], qdd[i], q[i + 1], qd[i + 1], qdd[i + 1], T)
                peak_v, peak_a = peak_magnitudes(c, T)
                return bool(
                    np.all(peak_v <= self._v_max * (1 + LIMIT_RTOL))
                    and np.all(peak_a <= self._a_max * (1 + LIMIT_RTOL))
                )

            lower = max(
                np.max(np.abs(h) / self._v_max),
                np.max(np.abs(qd[i + 1] - qd[i]) / self._a_max),
                MIN_SEARCH_DURATION_S,
            )
            try:
                times[i] = shortest_duration(feasible, lower, MAX_SEARCH_DURATION_S)
            except QuinticError as exc:
                raise self._error(
                    KEY_WAYPOINT_VELOCITIES, f'segment {i}: {exc} with the given waypoint states'
                ) from None
        return times

    def _scale_spline(self) -> np.ndarray:
        q = self.config.waypoints_rad
        proportions = np.array(
            [
                rest_to_rest_duration(q[i + 1] - q[i], self._v_max, self._a_max)
                for i in range(q.shape[0] - 1)
            ]
        )
        if np.any(proportions <= 0):
            raise self._no_displacement(int(np.flatnonzero(proportions <= 0)[0]))
        qd, qdd = min_jerk_spline_derivatives(q, proportions)
        coefficients = self._coefficients(proportions, qd, qdd)
        peak_v, peak_a = peak_magnitudes(coefficients, proportions[:, None])
        scale = max(np.max(peak_v / self._v_max), np.sqrt(np.max(peak_a / self._a_max)))
        return proportions * scale

    def _check_limits(self, peak_v: np.ndarray, peak_a: np.ndarray) -> None:
        names = self.config.joint_names
        for peak, limit, key, what, unit in (
            (peak_v, self._v_max, KEY_MAX_VELOCITY, 'velocity', 'rad/s'),
            (peak_a, self._a_max, KEY_MAX_ACCELERATION, 'acceleration', 'rad/s^2'),
        ):
            ratio = peak / (limit * (1 + LIMIT_RTOL))
            if np.any(ratio > 1):
                i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
                where = KEY_SEGMENT_TIMES if self.config.segment_times_s is not None else key
                raise self._error(
                    where,
                    f'segment {i}, {names[j]}: peak {what} '
                    f'{peak[i, j]:.6g} {unit} exceeds {key} = '
                    f'{limit[j]:.6g}; expected durations that meet the '
                    'limits',
                )

    # -- sampling ---------------------------------------------------------------------------

    @property
    def start_time_s(self) -> float:
        return float(self.knot_times_s[0])

    @property
    def end_time_s(self) -> float:
        """Time [s] of the last waypoint; the reference is at rest from then on."""
        return float(self.knot_times_s[-1])

    @property
    def duration_s(self) -> float:
        return float(self.knot_times_s[-1] - self.knot_times_s[0])

    def derivatives(self, t, order: int = 3) -> np.ndarray:
        """``q_d`` and its derivatives up to ``order`` at sim times ``t`` (eqs. (1)-(3)).

        Parameters
        ----------
        t : float or array_like
            Sim times [s], any shape ``S``.
        order : int
            Highest derivative (3 includes the jerk).

        Returns
        -------
        numpy.ndarray
            Shape ``(order + 1,) + S + (J,)`` [rad/s^k]. Outside ``[start, end)`` the first
            or last waypoint with zero derivatives; at a knot the later segment (exact).

        Raises
        ------
        QuinticError
            A time is not finite.
        """
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)):
            raise QuinticError(f't: expected finite sim times [s], found {t.tolist()!r}')
        if not 0 <= order <= 3:
            raise QuinticError(f'order: expected 0..3, found {order!r}')
        knots = self.knot_times_s
        waypoints = self.config.waypoints_rad
        poly = self._derivative_coefficients[: order + 1]
        if t.ndim == 0:  # the node's per-tick call: skip the masking
            segment = int(np.searchsorted(knots, t, side='right')) - 1
            if 0 <= segment < knots.size - 1:
                return horner(poly[:, segment], t - knots[segment])
            out = np.zeros((order + 1, waypoints.shape[1]))
            out[0] = waypoints[0] if segment < 0 else waypoints[-1]
            return out
        flat = t.reshape(-1)
        segment = np.searchsorted(knots, flat, side='right') - 1
        out = np.zeros((order + 1, flat.size, waypoints.shape[1]))
        out[0, segment < 0] = waypoints[0]
        out[0, segment >= knots.size - 1] = waypoints[-1]
        inside = (segment >= 0) & (segment < knots.size - 1)
        if inside.any():
            seg = segment[inside]
            tau = (flat[inside] - knots[seg])[:, None]
            out[:, inside] = horner(poly[:, seg], tau)
        return out.reshape((order + 1, *t.shape, waypoints.shape[1]))

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_des, qd_des, qdd_des)`` at sim times ``t``: each of shape ``t.shape + (J,)``
        [rad], [rad/s], [rad/s^2] (see :meth:`derivatives`)."""
        q, qd, qdd = self.derivatives(t, order=2)
        return q, qd, qdd

    def jerk(self, t) -> np.ndarray:
        """``q_d'''`` [rad/s^3] at sim times ``t``, shape ``t.shape + (J,)``."""
        return self.derivatives(t, order=3)[3]


class ReferenceTable:
    """``(q_des, qd_des, qdd_des)`` at the control ticks ``t_k = (k * period_ns) / 10^9``,
    precomputed a block of ticks at a time with the vectorised :meth:`ReferenceGenerator.
    derivatives` (the same arithmetic as a per-tick call, so the values are bitwise equal).

    A lockstep consumer (the in-process runner, the controller) reads a row per tick
    instead of evaluating the polynomials: :meth:`sample_tick` is an index into a block.
    From the last waypoint's time on the reference is at rest, so one row serves every
    later tick.

    Parameters
    ----------
    generator : ReferenceGenerator
    period_ns : int
        Control period [ns].
    block_ticks : int
        Ticks computed per block.
    """

    def __init__(self, generator: 'ReferenceGenerator', period_ns: int, block_ticks: int = 4096):
        if (
            isinstance(period_ns, bool)
            or not isinstance(period_ns, (int, np.integer))
            or period_ns <= 0
        ):
            raise ReferenceConfigError(f'period_ns: expected an integer > 0, found {period_ns!r}')
        self.generator = generator
        self.period_ns = int(period_ns)
        self._block_ticks = int(block_ticks)
        # First tick at or after the end of the last segment: from there on, the hold row.
        end_ns = generator.end_time_s * 1e9
        self._hold_tick = max(0, int(np.ceil(end_ns / self.period_ns)) + 1)
        self._block = -1
        # Tick-major (block_ticks, 3, J): a tick's three rows are one contiguous block.
        self._rows = np.zeros((0, 3, generator.config.waypoints_rad.shape[1]))

    def times_s(self, first_tick: int, count: int) -> np.ndarray:
        """``t_k`` [s] of ticks ``first_tick .. first_tick + count - 1`` (as the stamps)."""
        ticks = np.arange(first_tick, first_tick + count, dtype=np.int64)
        return (ticks * self.period_ns) / 1e9

    def sample_tick(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_des, qd_des, qdd_des)`` of tick ``k >= 0`` (read-only views, shape (J,))."""
        rows = self._rows_of(k)
        return rows[0], rows[1], rows[2]

    def sample_tick_into(self, k: int, out: np.ndarray) -> np.ndarray:
        """:meth:`sample_tick` copied into the rows of ``out`` (3, J), in one copy."""
        out[:] = self._rows_of(k)
        return out

    def _rows_of(self, k: int) -> np.ndarray:
        """The (3, J) view ``(q_des, qd_des, qdd_des)`` of tick ``k``, computing its block."""
        k = min(int(k), self._hold_tick)
        block, row = divmod(k, self._block_ticks)
        if block != self._block:
            rows = self.generator.derivatives(
                self.times_s(block * self._block_ticks, self._block_ticks), order=2
            )
            rows = np.ascontiguousarray(rows.transpose(1, 0, 2))
            rows.setflags(write=False)
            self._rows, self._block = rows, block
        return self._rows[row]
