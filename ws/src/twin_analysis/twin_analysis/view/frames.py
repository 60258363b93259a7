"""What the view draws, as time series: q, theta, q_des, joint and external torque. Pure.

One row per control tick ``t_k``: link angles ``q`` (``/joint_states`` position), motor
angles ``theta`` (``/motor_states`` position), reference ``q_des`` (``/reference``), the
measured joint torque ``tau_joint = K(theta - q) + D(theta_dot - q_dot)``
(``/joint_states`` effort) and the external torque ``tau_ext`` (``/disturbance`` effort).
"""

from dataclasses import dataclass
import threading

import numpy as np

SERIES = ('q', 'theta', 'q_des', 'tau_joint', 'tau_ext')


class FramesError(ValueError):
    """Frame arrays of the wrong shape, or not sorted in time."""


@dataclass(frozen=True)
class Frames:
    """Time series of the arm, ``t`` [s] of shape (n,), every other field (n, J) [rad, N m]
    for the arm's J joints."""

    t: np.ndarray
    q: np.ndarray
    theta: np.ndarray
    q_des: np.ndarray
    tau_joint: np.ndarray
    tau_ext: np.ndarray

    def __post_init__(self):
        n = len(self.t)
        if np.ndim(self.t) != 1:
            raise FramesError(f't: expected shape (n,), found {np.shape(self.t)}')
        q_shape = np.shape(self.q)
        if len(q_shape) != 2 or q_shape[1] < 1:
            raise FramesError(f'q: expected shape ({n}, J) with J >= 1 joints, found {q_shape}')
        for name in SERIES:
            shape = np.shape(getattr(self, name))
            if shape != (n, q_shape[1]):
                raise FramesError(f'{name}: expected shape ({n}, {q_shape[1]}), found {shape}')
        if n > 1 and np.any(np.diff(self.t) < 0):
            raise FramesError('t: expected non-decreasing stamps')

    def __len__(self) -> int:
        return len(self.t)

    @property
    def n_joints(self) -> int:
        return self.q.shape[1]

    @property
    def deflection(self) -> np.ndarray:
        """Elastic joint deflection ``theta - q`` [rad], (n, J)."""
        return self.theta - self.q

    @property
    def error(self) -> np.ndarray:
        """Tracking error ``e = q_des - q`` [rad], (n, J) (paper Sec. 2.3)."""
        return self.q_des - self.q

    def index_at(self, t_s: float) -> int:
        """Index of the last frame with ``t <= t_s`` (the first frame before it)."""
        if not len(self):
            raise FramesError('no frames')
        return int(np.clip(np.searchsorted(self.t, t_s, side='right') - 1, 0, len(self) - 1))

    def window(self, t_end_s: float, width_s: float, max_points: int = 500) -> 'Frames':
        """Frames with ``t_end_s - width_s < t <= t_end_s``, decimated to ``max_points``
        (plain stride: the plots are for looking, the bag keeps every tick)."""
        lo = np.searchsorted(self.t, t_end_s - width_s, side='right')
        hi = np.searchsorted(self.t, t_end_s, side='right')
        stride = max(1, int(np.ceil((hi - lo) / max_points)))
        sl = slice(lo, hi, stride)
        return Frames(self.t[sl], *(getattr(self, name)[sl] for name in SERIES))


def empty_frames(n_joints: int) -> Frames:
    return Frames(np.zeros(0), *(np.zeros((0, n_joints)) for _ in SERIES))


class FrameAssembler:
    """Pairs the per-topic messages of one tick by stamp into one frame row.

    A row is complete when ``/joint_states``, ``/motor_states`` and ``/reference`` of the
    same stamp have arrived; ``/disturbance`` is optional (zero when absent). Rows older
    than the newest complete one are dropped (the view wants the present, not every tick),
    unless time went back by more than ``restart_s``: a new run (or a looped replay) began.
    """

    REQUIRED = ('joint_states', 'motor_states', 'reference')

    def __init__(self, max_pending: int = 64, restart_s: float = 0.5):
        self._pending: dict[int, dict[str, np.ndarray]] = {}
        self._last_ns = -1
        self._max_pending = max_pending
        self._restart_ns = int(restart_s * 1e9)

    def add(self, topic: str, stamp_ns: int, values: np.ndarray) -> tuple | None:
        """Add one message's array (``topic`` without the slash); returns
        ``(t_s, q, theta, q_des, tau_joint, tau_ext)`` once the tick is complete."""
        if stamp_ns < self._last_ns - self._restart_ns:
            self._pending, self._last_ns = {}, -1
        if stamp_ns <= self._last_ns:
            return None
        row = self._pending.setdefault(stamp_ns, {})
        row[topic] = np.asarray(values, dtype=float)
        if not all(k in row for k in self.REQUIRED):
            if len(self._pending) > self._max_pending:
                del self._pending[min(self._pending)]
            return None
        self._last_ns = stamp_ns
        self._pending = {k: v for k, v in self._pending.items() if k > stamp_ns}
        position, effort = row['joint_states']
        return (
            stamp_ns / 1e9,
            position,
            row['motor_states'],
            row['reference'],
            effort,
            row.get('disturbance', np.zeros(len(position))),
        )


class FrameRing:
    """Thread-safe ring buffer of frames (a live source writes, the view reads)."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise FramesError(f'capacity: expected >= 1, found {capacity}')
        self._lock = threading.Lock()
        self._t = np.zeros(capacity)
        self._data: dict[str, np.ndarray] = {}  # allocated by the first frame (its J)
        self._next = 0
        self._count = 0
        self.total = 0

    def append(self, t_s: float, *rows) -> None:
        """Append one frame: ``t_s`` and the five rows in :data:`SERIES` order."""
        with self._lock:
            n_joints = len(rows[0])
            if self._count and (
                t_s < self._t[(self._next - 1) % len(self._t)]
                or n_joints != self._data['q'].shape[1]
            ):
                self._next, self._count = 0, 0  # time went back: a new run started
            if not self._count:
                self._data = {name: np.zeros((len(self._t), n_joints)) for name in SERIES}
            i = self._next
            self._t[i] = t_s
            for name, row in zip(SERIES, rows, strict=True):
                self._data[name][i] = row
            self._next = (i + 1) % len(self._t)
            self._count = min(self._count + 1, len(self._t))
            self.total += 1

    def snapshot(self) -> Frames:
        """A copy of the buffered frames in time order."""
        with self._lock:
            n, cap = self._count, len(self._t)
            if not n:
                return empty_frames(1)
            order = np.arange(self._next - n, self._next) % cap
            return Frames(
                self._t[order].copy(), *(self._data[name][order].copy() for name in SERIES)
            )
