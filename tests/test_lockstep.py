"""The plant's tick protocol (twin_plant.lockstep), without DDS: the bookkeeping that the
plant node and the in-process runner share."""

import pytest
from twin_plant.lockstep import LATE_LISTED, Divergence, TickProtocol

MS = 1_000_000


def _lockstep(n_ticks=3):
    protocol = TickProtocol(MS, n_ticks, 'lockstep', 10 * MS)
    protocol.start()
    return protocol


def test_lockstep_takes_only_the_command_of_the_published_tick():
    p = _lockstep()
    assert p.tick_published() == 0 and p.awaited_ns == 0
    assert p.command_problem(0) is None
    assert p.command_problem(MS) == 'stamp 0.001000 s, expected 0.000000 s'
    assert p.tick_published() == 1
    assert p.command_problem(0) == 'stamp 0.000000 s, expected 0.001000 s'
    assert p.command_problem(MS) is None


def test_command_before_tick_0_is_refused():
    p = TickProtocol(MS, 0, 'lockstep', MS)
    assert p.command_problem(0) == 'command before tick 0'


def test_rejections_are_counted_and_a_burst_is_reported_once():
    p = _lockstep()
    p.tick_published()
    assert [p.reject(), p.reject(), p.reject()] == [True, False, False]
    assert p.accept() == 3 and p.accept() == 0
    assert p.reject() is True and p.rejected == 4


def test_run_completes_after_n_ticks_and_records_it():
    p = _lockstep(n_ticks=2)
    for _ in range(2):
        assert not p.finished
        p.tick_published()
        p.accept()
        p.run_complete()
    assert p.finished
    record = p.record()
    assert record == {
        'status': 'complete',
        'mode': 'lockstep',
        'ticks': 2,
        'last_tick_s': 0.001,
        'rejected_commands': 0,
        'safe_periods': 0,
    }


def test_unbounded_run_never_completes():
    p = _lockstep(n_ticks=0)
    for _ in range(100):
        p.tick_published()
        assert not p.run_complete()
    assert p.record()['status'] == 'stopped'


def test_realtime_takes_the_newest_command_up_to_the_tick_and_counts_safe_periods():
    p = TickProtocol(MS, 0, 'realtime', 2 * MS)
    p.start()
    for _ in range(5):
        p.tick_published()
    assert p.command_problem(3 * MS) is None  # older than the tick: held, not refused
    assert 'expected <= 0.004000 s' in p.command_problem(5 * MS)
    assert p.period_is_safe(4 * MS, 2 * MS) == (False, None)  # 2 ms old: within bound
    assert p.period_is_safe(5 * MS, 2 * MS) == (True, 'enter')
    assert p.period_is_safe(6 * MS, 2 * MS) == (True, None)
    assert p.period_is_safe(7 * MS, 6 * MS) == (False, 'leave')
    assert p.safe_periods == 2


def test_late_periods_are_counted_and_the_first_ones_listed_with_their_tick():
    p = TickProtocol(MS, 0, 'realtime', 2 * MS)
    p.start()
    tolerance = MS // 2
    for k in range(2 * LATE_LISTED + 20):
        p.tick_published()
        lateness = tolerance + 1 if k % 2 else tolerance  # on the tolerance: not late
        assert p.period_started(lateness, tolerance) == bool(k % 2)
    record = p.record()
    assert record['late_periods'] == LATE_LISTED + 10
    assert len(record['late']) == LATE_LISTED  # all counted, the first ones listed
    assert record['late'][:2] == [[2, (tolerance + 1) / 1e9], [4, (tolerance + 1) / 1e9]]
    assert record['max_lateness_s'] == (tolerance + 1) / 1e9


def test_divergence_is_data_in_the_record():
    p = _lockstep()
    p.tick_published()
    p.diverged(Divergence(0.001, 'joint6', '|q|', 1e3, 'plant diverged at t=0.001000 s'))
    record = p.record()
    assert p.finished and record['status'] == 'diverged'
    assert record['divergence']['joint'] == 'joint6' and record['divergence']['time_s'] == 0.001


def test_mode_is_checked():
    with pytest.raises(ValueError, match='expected lockstep or realtime'):
        TickProtocol(MS, 1, 'fast', MS)
