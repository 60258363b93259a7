"""Real time with the built-in controller (issue 15): the plant keeps the wall clock, and the
bag shows which command drove each period.

``/motor_states`` of tick ``k+1`` carries the motor torque applied over ``[t_k, t_k+1]``;
when it equals the ``/effort_command`` stamped ``t_k``, the controller's answer to tick
``k`` arrived within its period (at most one period old when applied). The test asserts
that the plant's run record counts exactly the periods the bag shows as not fresh, that the
run's verdict follows from it (a run that exits 0 had at least 99 % of its periods on their
own tick's command, as the bag shows; else it exits 4 and says why), that the record travels
in the bag's metadata.yaml, and a tolerant floor that a plant ignoring its period's command
would miss on any machine. How often a run keeps pace on this machine is the benchmark's
(``twin bench``: ``realtime_stale_fraction``, ``realtime_late_fraction``); a timed floor here
failed on a slow host (ci20: 0.62 of the periods fresh, against 0.8-0.99 when quiet).
"""

import json
import os
from pathlib import Path
import subprocess

from conftest import TWIN, domain_env, hold_ros_domain
import numpy as np
import pytest
from twin_bringup.bag import read_topics
from twin_bringup.launcher import DEGRADED_FRACTION, degraded_message
from twin_common.realtime import on_virtual_machine
import yaml

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

RUN_S = 2.0
MIN_FRESH = 0.25  # a regression guard, not a speed target: 0.53-0.99 measured here


@pytest.fixture(scope='module')
def env():
    with hold_ros_domain() as domain:
        yield domain_env(domain)


def _stamps_ns(t: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


def test_realtime_periods_are_driven_by_the_command_of_their_own_tick(env, tmp_path):
    bag = tmp_path / 'bag'
    run = subprocess.run(
        [str(TWIN), 'launch', '--realtime', '--duration', str(RUN_S), '--record', str(bag)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    record = json.loads((Path(f'{bag}.logs') / 'plant_run.json').read_text())
    # 0, or 4 with the counts when more than 1 % of the periods were late or safe, or safe
    # or stale; never a divergence or a silent success.
    assert record['status'] == 'complete', (record, run.stderr[-3000:])
    degraded = bool(degraded_message(record, record['ticks']))
    assert run.returncode == (4 if degraded else 0), run.stderr[-3000:]
    if degraded:
        assert 'real-time run degraded' in run.stderr
    if os.geteuid() == 0:
        assert record['scheduling'].startswith('SCHED_FIFO'), record
    # the vCPUs kept awake on a virtual machine (--idle-poll auto), and nothing left spinning
    assert ('idle polling on CPUs' in run.stderr) == on_virtual_machine(), run.stderr[-3000:]
    left = subprocess.run(['pgrep', '-f', 'twin idle poll'], capture_output=True, text=True)
    assert left.stdout == ''

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert json.loads(meta['custom_data']['twin.plant_run']) == record  # travels with the bag

    series = read_topics(bag, ['/motor_states', '/effort_command'])
    motor, command = series['/motor_states'], series['/effort_command']
    n = round(RUN_S / 1e-3)
    assert len(motor.t) == n and record['ticks'] == n
    by_stamp = dict(zip(_stamps_ns(command.t).tolist(), command.effort, strict=True))
    applied = motor.effort[1:]  # over [t_k, t_k+1], k = 0 .. n-2
    fresh = np.array(
        [
            stamp in by_stamp and np.array_equal(by_stamp[stamp], torque)
            for stamp, torque in zip(_stamps_ns(motor.t[:-1]).tolist(), applied, strict=True)
        ]
    )
    assert fresh.mean() >= MIN_FRESH, (fresh.mean(), record)
    if not degraded:  # success means the loop kept pace, in the bag too
        assert (~fresh).sum() <= DEGRADED_FRACTION * n, (fresh.mean(), record)
    # The record counts what the bag shows: every period without its own tick's command
    # ran on an older one (stale) or braked (safe); the last period has no tick after it.
    unseen = record['stale_periods'] + record['safe_periods'] - int((~fresh).sum())
    assert unseen in (0, 1), (record, int((~fresh).sum()))
