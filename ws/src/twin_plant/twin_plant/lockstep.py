"""The plant's side of the tick protocol (docs/CONTRACTS.md), pure: no rclpy, no messages.

:class:`TickProtocol` holds the bookkeeping that the plant node and the in-process runner
share, so both run ticks in the same order and count the same things:

* tick ``k`` is published at ``t_k = k Ts`` (integer nanoseconds); ``published`` counts
  them, and the command awaited next is the one stamped ``t_(published-1)``;
* lockstep: only a command stamped exactly that ``t_k`` advances the plant; real time: the
  newest command stamped at most ``t_k`` is held, and a period whose command is older than
  the staleness bound runs in the safe mode;
* real time also counts the periods whose command is older than the period start (stale,
  but within the bound) and the periods the plant itself started late (its wall-clock
  deadline missed by more than the tolerance), with the largest lateness and the first
  :data:`LATE_LISTED` late periods as ``(tick, lateness)`` (start-up faults and stalls of
  the machine look different there);
* every rejected command and every safe period is counted; the start and end of a burst
  are reported as return values (the node logs them once);
* the run ends after ``n_ticks`` published ticks (0 = never), or on divergence.

:meth:`TickProtocol.record` is the run record (status as data: the plant node writes it as
JSON, the launcher and the experiment read it; nothing parses log text).
"""

from dataclasses import dataclass

from twin_common.stamps import seconds

LOCKSTEP, REALTIME = 'lockstep', 'realtime'
LATE_LISTED = 100  # late periods listed in the run record (all are counted)


@dataclass
class Divergence:
    """Where the plant diverged (from :class:`twin_plant.plant.PlantDivergenceError`)."""

    time_s: float
    joint: str
    quantity: str
    value: float
    message: str


class TickProtocol:
    """Tick bookkeeping of one run.

    Parameters
    ----------
    period_ns : int
        Control period ``Ts`` [ns].
    n_ticks : int
        Ticks of the run, 0 = unbounded.
    mode : {'lockstep', 'realtime'}
    staleness_ns : int
        Real time: a command older than this (sim time of the period minus its stamp)
        puts the period in the safe mode.
    """

    def __init__(self, period_ns: int, n_ticks: int, mode: str, staleness_ns: int):
        if mode not in (LOCKSTEP, REALTIME):
            raise ValueError(f'mode: expected lockstep or realtime, found {mode!r}')
        self.period_ns, self.n_ticks, self.mode = int(period_ns), int(n_ticks), mode
        self.staleness_ns = int(staleness_ns)
        self.published = 0
        self.started = False
        self.finished = False
        self.rejected = 0
        self.first_rejection = ''
        self.safe_periods = 0
        self.stale_periods = 0
        self.late_periods = 0
        self.max_lateness_ns = 0
        self.late_ticks: list[tuple[int, int]] = []  # (tick, lateness [ns])
        self.clock_slip_ns = 0  # real time: how far sim time fell behind the wall clock
        self.scheduling = ''
        self.divergence: Divergence | None = None
        self._reject_burst = 0
        self._safe_burst = False

    # -- ticks ----------------------------------------------------------------------------
    @property
    def awaited_ns(self) -> int:
        """Stamp of the command the plant waits for: the last published tick's ``t_k``."""
        return (self.published - 1) * self.period_ns

    def start(self) -> None:
        """Tick 0 is about to be published."""
        self.started = True

    def tick_published(self) -> int:
        """Count a published tick; returns its index ``k``."""
        self.published += 1
        return self.published - 1

    def run_complete(self) -> bool:
        """After a period was integrated: whether the run is over (no further tick)."""
        if self.n_ticks and self.published >= self.n_ticks:
            self.finished = True
        return self.finished

    def diverged(self, divergence: Divergence) -> None:
        self.divergence = divergence
        self.finished = True

    # -- commands -------------------------------------------------------------------------
    def command_problem(self, stamp_ns: int) -> str | None:
        """Why a (well-formed) command stamped ``stamp_ns`` cannot be used now, or None."""
        if not self.started:
            return 'command before tick 0'
        awaited = self.awaited_ns
        if self.mode == LOCKSTEP and stamp_ns != awaited:
            return f'stamp {seconds(stamp_ns):.6f} s, expected {seconds(awaited):.6f} s'
        if self.mode == REALTIME and stamp_ns > awaited:
            return f'stamp {seconds(stamp_ns):.6f} s, expected <= {seconds(awaited):.6f} s'
        return None

    def reject(self, reason: str = '') -> bool:
        """Count a rejected command (the first ``reason`` goes to the run record); True if
        it starts a burst (log its reason once)."""
        if not self.rejected:
            self.first_rejection = reason
        self.rejected += 1
        self._reject_burst += 1
        return self._reject_burst == 1

    def accept(self) -> int:
        """A command was accepted; returns the length of the rejection burst it ends (0 if
        none)."""
        ended, self._reject_burst = self._reject_burst, 0
        return ended

    # -- real time ------------------------------------------------------------------------
    def period_is_safe(self, now_ns: int, command_stamp_ns: int) -> tuple[bool, str | None]:
        """Whether the period starting at ``now_ns`` runs in the safe mode, and the change
        to report (``'enter'``, ``'leave'`` or None)."""
        age = now_ns - command_stamp_ns
        safe = age > self.staleness_ns
        change = None
        if age > 0 and not safe:
            self.stale_periods += 1
        if safe:
            self.safe_periods += 1
            if not self._safe_burst:
                change = 'enter'
        elif self._safe_burst:
            change = 'leave'
        self._safe_burst = safe
        return safe, change

    def period_started(self, lateness_ns: int, tolerance_ns: int) -> bool:
        """Count a real-time period that started ``lateness_ns`` after its wall-clock
        deadline; True (and counted late) if that is more than ``tolerance_ns``."""
        self.max_lateness_ns = max(self.max_lateness_ns, int(lateness_ns))
        late = lateness_ns > tolerance_ns
        self.late_periods += late
        if late and len(self.late_ticks) < LATE_LISTED:
            self.late_ticks.append((self.published, int(lateness_ns)))
        return late

    # -- record ---------------------------------------------------------------------------
    def record(self) -> dict:
        """The run record: ticks, counters and the outcome, as data."""
        last = max(self.published - 1, 0)
        status = (
            'diverged'
            if self.divergence is not None
            else 'complete'
            if self.n_ticks and self.published >= self.n_ticks and self.finished
            else 'stopped'
        )
        record = {
            'status': status,
            'mode': self.mode,
            'ticks': self.published,
            'last_tick_s': seconds(last * self.period_ns),
            'rejected_commands': self.rejected,
            'safe_periods': self.safe_periods,
        }
        if self.mode == REALTIME:
            record.update(
                stale_periods=self.stale_periods,
                late_periods=self.late_periods,
                max_lateness_s=seconds(self.max_lateness_ns),
                late=[[tick, seconds(ns)] for tick, ns in self.late_ticks],
                clock_slip_s=seconds(self.clock_slip_ns),
                scheduling=self.scheduling,
            )
        if self.rejected:
            record['first_rejection'] = self.first_rejection
        if self.divergence is not None:
            d = self.divergence
            record['divergence'] = {
                'time_s': d.time_s,
                'joint': d.joint,
                'quantity': d.quantity,
                'value': d.value,
                'message': d.message,
            }
        return record

    def summary(self) -> str:
        """The plant node's last line."""
        last = max(self.published - 1, 0)
        line = (
            f'plant_node: stopped at tick {last} (t={seconds(last * self.period_ns):.3f} '
            f's): {self.rejected} commands rejected, {self.safe_periods} safe-mode periods'
        )
        if self.mode == REALTIME:
            line += (
                f', {self.late_periods} late and {self.stale_periods} stale periods '
                f'(largest lateness {seconds(self.max_lateness_ns) * 1e3:.3f} ms, '
                f'{self.scheduling or "normal scheduling"})'
            )
        return line
