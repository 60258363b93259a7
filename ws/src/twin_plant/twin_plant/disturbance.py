"""External joint torques (the disturbance ``tau_ext``): the schedule and its requests.

A disturbance is a constant torque on one joint over a time window. The plant applies
``tau_ext`` with a zero-order hold per control period: the value over ``[t_k, t_k + T_s)``
is the schedule at ``t_k``, a segment being active at ``t_k`` when
``start <= t_k < start + duration``. Times are compared in integer nanoseconds (the
resolution of a ROS stamp), so ``start_s = 2.0`` is active from tick ``k = 2000`` at
``T_s = 1 ms`` exactly, whatever the rounding of ``2000 * 0.001``.

:func:`parse_disturbance_request` validates the ``/set_disturbance`` request
(``docs/CONTRACTS.md``: parameters ``joint`` 1..6, ``torque_nm``, ``start_s``,
``duration_s``, ``clear``, and the caller's ``request_id``) given as plain Python values,
so the node only converts the ``rcl_interfaces`` message. :class:`RequestMemo` answers a
repeated ``request_id`` as it was answered the first time: a client that lost a reply (DDS
can drop it while it is still matching the client's reader) resends the request without
applying it twice.
"""

from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
import math

import numpy as np

REQUEST_NAMES = ('joint', 'torque_nm', 'start_s', 'duration_s', 'clear', 'request_id')


class DisturbanceRequestError(ValueError):
    """A ``/set_disturbance`` request or a schedule entry is invalid."""


def seconds_to_ns(t_s: float) -> int:
    """Round a time [s] to integer nanoseconds (``+inf`` stays ``math.inf``)."""
    return math.inf if t_s == math.inf else round(t_s * 1e9)


@dataclass(frozen=True)
class DisturbanceSegment:
    """``torque_nm`` on joint ``joint_index`` (0-based) over ``[start_ns, end_ns)``."""

    joint_index: int
    torque_nm: float
    start_ns: int
    end_ns: int | float  # math.inf for "until cleared"


class DisturbanceSchedule:
    """Piecewise-constant external joint torques, summed over the active segments.

    Setting a joint replaces its disturbance from the new start on (earlier segments on
    that joint are cut at the new start), so what the plant already applied and
    published is never rewritten.
    """

    def __init__(self, n_joints: int):
        self._n = n_joints
        self._segments: list[DisturbanceSegment] = []

    @property
    def segments(self) -> tuple[DisturbanceSegment, ...]:
        return tuple(self._segments)

    def set(
        self, joint_index: int, torque_nm: float, start_s: float, duration_s: float = math.inf
    ) -> DisturbanceSegment:
        """Schedule ``torque_nm`` [N m] on joint ``joint_index`` (0-based) from ``start_s``
        [s] for ``duration_s`` [s] (``inf``: until cleared).

        Raises
        ------
        DisturbanceRequestError
            Joint out of range, non-finite torque or start, duration not > 0.
        """
        if (
            isinstance(joint_index, bool)
            or not isinstance(joint_index, (int, np.integer))
            or not 0 <= joint_index < self._n
        ):
            raise DisturbanceRequestError(
                f'joint index: expected 0..{self._n - 1}, found {joint_index!r}'
            )
        if not math.isfinite(torque_nm):
            raise DisturbanceRequestError(
                f'torque_nm: expected a finite value, found {torque_nm!r}'
            )
        if not math.isfinite(start_s):
            raise DisturbanceRequestError(f'start_s: expected a finite value, found {start_s!r}')
        if math.isnan(duration_s) or duration_s <= 0:
            raise DisturbanceRequestError(
                f'duration_s: expected a value > 0 (or inf), found {duration_s!r}'
            )
        start_ns = seconds_to_ns(start_s)
        end_ns = math.inf if duration_s == math.inf else start_ns + seconds_to_ns(duration_s)
        self._truncate(start_ns, joint_index)
        segment = DisturbanceSegment(int(joint_index), float(torque_nm), start_ns, end_ns)
        self._segments.append(segment)
        return segment

    def clear(self, at_s: float | None = None, joint_index: int | None = None) -> None:
        """End the disturbances (of one joint, or all) at ``at_s``; ``None``: drop them."""
        if at_s is None:
            self._segments = [
                s
                for s in self._segments
                if joint_index is not None and s.joint_index != joint_index
            ]
        else:
            self._truncate(seconds_to_ns(at_s), joint_index)

    def _truncate(self, at_ns: int, joint_index: int | None) -> None:
        kept = []
        for s in self._segments:
            if joint_index is None or s.joint_index == joint_index:
                if s.start_ns >= at_ns:
                    continue
                if s.end_ns > at_ns:
                    s = DisturbanceSegment(s.joint_index, s.torque_nm, s.start_ns, at_ns)
            kept.append(s)
        self._segments = kept

    def torque_at_ns(self, t_ns: int, out: np.ndarray | None = None) -> np.ndarray:
        """``tau_ext`` [N m] held over the control period that starts at ``t_ns``."""
        out = np.zeros(self._n) if out is None else out
        out.fill(0.0)
        for s in self._segments:
            if s.start_ns <= t_ns < s.end_ns:
                out[s.joint_index] += s.torque_nm
        return out


@dataclass(frozen=True)
class DisturbanceRequest:
    """A validated ``/set_disturbance`` request; ``joint_index`` is 0-based."""

    clear: bool
    joint_index: int | None
    torque_nm: float
    start_s: float
    duration_s: float

    def describe(self, joint_names: Sequence[str]) -> str:
        """The ``reason`` text of an accepted request (``docs/CONTRACTS.md``)."""
        where = 'all joints' if self.joint_index is None else joint_names[self.joint_index]
        if self.clear:
            return f'accepted: cleared the disturbance on {where} from t={self.start_s:.3f} s'
        return (
            f'accepted: {self.torque_nm:g} N m on {where} from t={self.start_s:.3f} s '
            f'for {self.duration_s:g} s'
        )


def _number(values: Mapping[str, object], name: str) -> float:
    value = values[name]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DisturbanceRequestError(
            f'{name}: expected a double, found {type(value).__name__} {value!r}'
        )
    return float(value)


def check_disturbance_torque(torque_nm: float, max_torque_nm: float) -> None:
    """Refuse a torque beyond the plant's bound ``plant.max_disturbance_nm``."""
    if not abs(torque_nm) <= max_torque_nm:
        raise DisturbanceRequestError(
            f'torque_nm: expected |torque| <= {max_torque_nm:g} N m '
            f'(plant.max_disturbance_nm), found {torque_nm!r}'
        )


def parse_disturbance_request(
    values: Mapping[str, object], now_s: float, n_joints: int = 6, max_torque_nm: float = math.inf
) -> DisturbanceRequest:
    """Validate the parameters of a ``/set_disturbance`` request.

    Parameters
    ----------
    values : mapping
        ``{name: value}`` with Python values (``bool``, ``int``, ``float``, ...) of the
        request's parameters: ``joint`` (int, 1-based), ``torque_nm`` (double; an integer
        is accepted), ``start_s`` (double, sim time, default ``now_s``), ``duration_s``
        (double > 0 or ``inf``, default ``inf``), ``clear`` (bool, default false),
        ``request_id`` (a non-empty string, see :class:`RequestMemo`; not part of the
        disturbance). With ``clear`` true, ``joint`` (optional: all joints) and ``start_s``
        may be given.
    now_s : float
        Earliest sim time at which a change can still take effect [s]; an earlier
        ``start_s`` is moved to it (the reply says when it takes effect).

    Returns
    -------
    DisturbanceRequest

    Raises
    ------
    DisturbanceRequestError
        Unknown name, wrong type, joint not in ``1..n_joints``, non-finite torque or start,
        duration not > 0, or a missing ``joint`` / ``torque_nm``.
    """
    unknown = sorted(set(values) - set(REQUEST_NAMES))
    if unknown:
        raise DisturbanceRequestError(
            f'unknown parameter {unknown[0]!r}, expected one of {", ".join(REQUEST_NAMES)}'
        )
    request_id = values.get('request_id', 'unset')
    if not (isinstance(request_id, str) and request_id):
        raise DisturbanceRequestError(
            f'request_id: expected a non-empty string, found {type(request_id).__name__} '
            f'{request_id!r}'
        )
    clear = values.get('clear', False)
    if not isinstance(clear, bool):
        raise DisturbanceRequestError(
            f'clear: expected a bool, found {type(clear).__name__} {clear!r}'
        )
    joint_index = None
    if 'joint' in values:
        joint = values['joint']
        if isinstance(joint, bool) or not isinstance(joint, int):
            raise DisturbanceRequestError(
                f'joint: expected an integer, found {type(joint).__name__} {joint!r}'
            )
        if not 1 <= joint <= n_joints:
            raise DisturbanceRequestError(f'joint {joint} not in 1..{n_joints}')
        joint_index = joint - 1
    start_s = _number(values, 'start_s') if 'start_s' in values else now_s
    if not math.isfinite(start_s):
        raise DisturbanceRequestError(f'start_s: expected a finite value, found {start_s!r}')
    start_s = max(start_s, now_s)
    if clear:
        extra = sorted({'torque_nm', 'duration_s'} & set(values))
        if extra:
            raise DisturbanceRequestError(f'{extra[0]}: not allowed with clear')
        return DisturbanceRequest(True, joint_index, 0.0, start_s, math.inf)
    if joint_index is None:
        raise DisturbanceRequestError(f'joint: missing (expected an integer 1..{n_joints})')
    if 'torque_nm' not in values:
        raise DisturbanceRequestError('torque_nm: missing (expected a finite double)')
    torque = _number(values, 'torque_nm')
    if not math.isfinite(torque):
        raise DisturbanceRequestError(f'torque_nm: expected a finite value, found {torque!r}')
    check_disturbance_torque(torque, max_torque_nm)
    duration = _number(values, 'duration_s') if 'duration_s' in values else math.inf
    if math.isnan(duration) or duration <= 0:
        raise DisturbanceRequestError(
            f'duration_s: expected a value > 0 (or inf), found {duration!r}'
        )
    return DisturbanceRequest(False, joint_index, torque, start_s, duration)


class RequestMemo:
    """The answers to the last ``size`` requests that carried a ``request_id``.

    ``answer(values, compute)`` returns ``compute()`` for a new id (or none) and the stored
    answer for a repeated one, so a resent request takes effect once, at the time of its
    first arrival. An id repeated with other parameters is a caller's error: ``rejected``
    builds that answer from its reason.
    """

    def __init__(self, rejected: Callable[[str], object], size: int = 256) -> None:
        self._rejected = rejected
        self._size = size
        self._answers: OrderedDict[str, tuple[tuple, object]] = OrderedDict()

    def answer(self, values: Mapping[str, object], compute: Callable[[], object]) -> object:
        request_id = values.get('request_id')
        if not isinstance(request_id, str) or not request_id:
            return compute()
        key = tuple(sorted((k, repr(v)) for k, v in values.items() if k != 'request_id'))
        if request_id in self._answers:
            first_key, first_answer = self._answers[request_id]
            if first_key == key:
                return first_answer
            return self._rejected(f'request_id {request_id!r} was sent before with other values')
        answer = compute()
        self._answers[request_id] = (key, answer)
        while len(self._answers) > self._size:
            self._answers.popitem(last=False)
        return answer
