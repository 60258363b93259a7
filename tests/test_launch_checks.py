"""The launcher's verdicts and the domain registry, without DDS (docs/RELIABILITY.md)."""

import os

import pytest
from twin_bringup.domains import DomainError, graph_domain, hold_domain, pinned_domain
from twin_bringup.launcher import degraded_message, unrecorded_commands_message
from twin_bringup.processes import lockstep_placement
from twin_common.realtime import bare_loop_lateness, cpu_steal_s, on_virtual_machine


def test_a_realtime_run_mostly_in_the_safe_mode_is_degraded():
    # Issue 17 item 3: 1989 of 2000 periods in the safe mode and exit 0.
    record = {
        'status': 'complete',
        'mode': 'realtime',
        'ticks': 2000,
        'safe_periods': 1989,
        'rejected_commands': 0,
    }
    assert 'real-time run degraded: 1989 safe-mode' in degraded_message(record, 2000)
    late = dict(record, safe_periods=0, late_periods=150)
    assert '0 safe-mode, 150 late and 0 stale periods' in degraded_message(late, 2000)
    assert degraded_message(dict(record, safe_periods=20), 2000) == ''  # 1 %: within bound
    assert degraded_message(dict(record, safe_periods=10, late_periods=11), 2000) != ''


def test_a_realtime_run_on_earlier_ticks_commands_is_degraded():
    # 38 % of the periods on the previous tick's command (a slow host, ci20), no safe or
    # late period: one more period of delay in the loop, not a run that kept pace.
    record = {'mode': 'realtime', 'ticks': 2000, 'safe_periods': 0, 'late_periods': 0}
    message = degraded_message(dict(record, stale_periods=760), 2000)
    assert '0 safe-mode, 0 late and 760 stale periods of 2000' in message
    assert "stale: periods ran on an earlier tick's command" in message
    assert 'controller did not keep up' not in message and 'late:' not in message
    assert degraded_message(dict(record, stale_periods=20), 2000) == ''  # 1 %: within bound


def test_a_realtime_bag_without_commands_the_plant_applied_fails_the_run():
    # ci28: the launcher stopped the controller while 205 commands it had sent (and the
    # plant had applied) were still to be repaired to the recorder; the bag lacked them.
    record = {'mode': 'realtime', 'ticks': 2000, 'stale_periods': 42, 'safe_periods': 0}
    counts = {'received': {'/effort_command': 1792, '/clock': 2000}}
    message = unrecorded_commands_message(record, counts)
    assert 'holds 1792 /effort_command' in message and '165 commands were lost' in message
    enough = {'received': {'/effort_command': 2000 - 1 - 42}}
    assert unrecorded_commands_message(record, enough) == ''
    assert unrecorded_commands_message(dict(record, safe_periods=165), counts) == ''
    assert unrecorded_commands_message(record, None) == ''  # not recorded
    assert unrecorded_commands_message(record, {'received': {'/clock': 2000}}) == ''
    lockstep = dict(record, mode='lockstep')
    assert unrecorded_commands_message(lockstep, counts) == ''  # the launcher waits for all


def test_a_degraded_realtime_run_names_its_causes_and_the_hosts_steal():
    record = {'mode': 'realtime', 'ticks': 5000, 'safe_periods': 0, 'late_periods': 81}
    record['max_lateness_s'] = 0.0317
    message = degraded_message(record, 5000, steal_s=0.46)
    assert 'up to 31.7 ms after their deadline' in message
    assert 'hypervisor took 0.46 s of CPU' in message
    assert 'controller' not in message  # no safe period: the controller kept up
    assert 'hypervisor' not in degraded_message(record, 5000, steal_s=0.0)
    assert 'controller did not keep up' in degraded_message(dict(record, safe_periods=60), 5000)


def test_cpu_steal_is_read_from_the_cpu_line_of_proc_stat(tmp_path):
    stat = tmp_path / 'stat'
    stat.write_text('cpu  2636402 712 380591 1569197 20904 0 13860 65109 0 0\ncpu0 1 2 3\n')
    assert cpu_steal_s(stat) == pytest.approx(65109 / os.sysconf('SC_CLK_TCK'))
    stat.write_text('intr 1 2 3\n')
    assert cpu_steal_s(stat) is None
    assert cpu_steal_s(tmp_path / 'missing') is None


def test_the_bare_loop_counts_late_wake_ups_and_slips_after_a_whole_period():
    """A fake clock whose sleeps overshoot: 0.7 ms at period 3 (late, tolerance 0.5 ms),
    0.2 ms at 5 (on time), 2.5 ms at 7 (late, more than a period: the schedule moves on by
    2.5 ms, so period 8 is on time again instead of 1.5 ms late)."""
    period, tolerance = 1_000_000, 500_000
    overshoot = {3: 700_000, 5: 200_000, 7: 2_500_000}
    now = [0]
    sleeps = []

    def sleep(seconds):
        now[0] += round(seconds * 1e9) + overshoot.get(len(sleeps), 0)
        sleeps.append(seconds)

    late = bare_loop_lateness(10, period, tolerance, clock=lambda: now[0], sleep=sleep)
    assert late == [(3, 700_000), (7, 2_500_000)]
    assert len(sleeps) == 10  # every period slept to its deadline: none ran behind
    assert now[0] == period * 10 + 2_500_000  # the last deadline, moved on by the slip


def test_a_virtual_machine_is_told_by_the_hypervisor_cpu_flag(tmp_path):
    info = tmp_path / 'cpuinfo'
    info.write_text('processor\t: 0\nflags\t\t: fpu vme hypervisor lahf_lm\n')
    assert on_virtual_machine(info)
    info.write_text('processor\t: 0\nflags\t\t: fpu vme lahf_lm\nbugs\t\t: hypervisor_x\n')
    assert not on_virtual_machine(info)
    assert not on_virtual_machine(tmp_path / 'missing')


def test_a_lockstep_run_with_rejected_commands_is_degraded():
    record = {
        'status': 'complete',
        'mode': 'lockstep',
        'ticks': 2000,
        'safe_periods': 0,
        'rejected_commands': 0,
    }
    assert degraded_message(record, 2000) == ''
    assert 'rejected 3 commands' in degraded_message(dict(record, rejected_commands=3), 2000)


@pytest.fixture
def registry(tmp_path, monkeypatch):
    monkeypatch.setenv('TWIN_DOMAIN_DIR', str(tmp_path))
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    return tmp_path


def test_unpinned_graphs_take_distinct_free_domains_and_tools_find_them(registry):
    with pytest.raises(DomainError, match='no twin graph is running'):
        graph_domain()
    with hold_domain(None, 'twin launch a') as first:
        assert graph_domain() == (first, graph_domain()[1])
        with hold_domain(None, 'twin launch b') as second:
            assert second != first
            with pytest.raises(DomainError, match='2 twin graphs are running'):
                graph_domain()
            assert graph_domain(second)[0] == second  # told which
        assert graph_domain()[0] == first
    assert not list((registry / 'graphs').glob('*.json'))


def test_a_pinned_domain_with_a_graph_is_refused(registry):
    with hold_domain(7, 'twin launch first'):
        with pytest.raises(DomainError, match='ROS domain 7: another twin graph runs there'):
            with hold_domain(7, 'twin launch second'):
                pass
        with hold_domain(None, 'twin launch free') as free:
            assert free != 7


def test_a_stale_entry_does_not_hold_its_domain(registry):
    (registry / 'graphs').mkdir(parents=True)
    (registry / 'graphs' / '7-999999.json').write_text(
        '{"domain": 7, "pid": 999999, "start_ticks": 1, "started": "00:00:00", '
        '"command": "twin launch", "pinned": true}'
    )
    with hold_domain(7, 'twin launch') as domain:
        assert domain == 7


@pytest.mark.parametrize('value', ['x', '-1', '233'])
def test_a_bad_pinned_domain_is_one_line(monkeypatch, value):
    monkeypatch.setenv('ROS_DOMAIN_ID', value)
    with pytest.raises(DomainError, match='ROS_DOMAIN_ID: expected a ROS domain id 0..232'):
        pinned_domain()


def test_lockstep_placement_gives_the_chain_a_cpu_no_other_graph_took():
    assert lockstep_placement([3, 1, 2]) == ({1}, {2, 3})
    assert lockstep_placement({0, 1}) == ({0}, {1})
    # a second and a third graph beside it: the next CPU, then round again
    assert lockstep_placement({0, 1}, others=1) == ({1}, {0})
    assert lockstep_placement([0, 1, 2], others=4) == ({1}, {0, 2})
    assert lockstep_placement([5]) is None  # one CPU: nothing to place
