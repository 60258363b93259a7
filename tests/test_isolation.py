"""Run isolation (docs/RELIABILITY.md): a graph per ROS domain, taken free or pinned.

Issue 17 item 1: two launches in one domain both reported success while one plant never
passed tick 0. Now an unpinned launch takes a free domain; a pinned one is refused where a
graph runs; a foreign /clock stops a launch before its plant starts.
"""

from pathlib import Path
import re
import subprocess
import sys

from conftest import TWIN, domain_env, hold_ros_domain
import pytest
from rosbags.rosbag2 import Reader
from twin_common.topics import TICK_TOPICS

pytestmark = pytest.mark.graph

RUN_S = 0.3
TIMEOUT_S = 300
CLOCK_PUBLISHER = """
import time, rclpy
from rosgraph_msgs.msg import Clock
rclpy.init()
node = rclpy.create_node('foreign_clock')
pub = node.create_publisher(Clock, '/clock', 10)
print('ready', flush=True)
while True:
    pub.publish(Clock())
    time.sleep(0.05)
"""


def _launch(env, *args: str) -> subprocess.Popen:
    return subprocess.Popen(
        [str(TWIN), 'launch', *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _launch_to_end(env, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(TWIN), 'launch', *args], env=env, capture_output=True, text=True, timeout=TIMEOUT_S
    )


def _error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if 'error' in ln or 'failed' in ln]


def _messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    with Reader(bag) as reader:
        out: dict[str, list] = {}
        for connection, timestamp, data in reader.messages():
            out.setdefault(connection.topic, []).append((timestamp, bytes(data)))
    return out


@pytest.fixture
def unpinned_env():
    env = domain_env(0)
    del env['ROS_DOMAIN_ID']
    return env


def test_a_second_launch_in_a_pinned_domain_refuses(tmp_path):
    with hold_ros_domain() as domain:
        env = domain_env(domain)
        first = _launch(env, '--duration', '30')
        try:
            for line in first.stderr:
                if 'sim t =' in line:
                    break
            second = _launch_to_end(env, '--duration', '1')
        finally:
            first.kill()
            first.communicate(timeout=60)
    assert second.returncode == 2, second.stderr
    lines = _error_lines(second.stderr)
    assert len(lines) == 1 and f'ROS domain {domain}: another twin graph runs there' in lines[0]
    assert 'sim t =' not in second.stderr  # refused before any node started


def test_a_foreign_clock_in_the_domain_stops_the_launch_before_its_plant(tmp_path):
    with hold_ros_domain() as domain:
        env = domain_env(domain)
        clock = subprocess.Popen(
            [sys.executable, '-c', CLOCK_PUBLISHER], env=env, stdout=subprocess.PIPE, text=True
        )
        try:
            assert clock.stdout.readline().strip() == 'ready'
            run = _launch_to_end(env, '--duration', '1')
        finally:
            clock.kill()
            clock.wait(30)
    assert run.returncode == 1, run.stderr
    assert f'ROS domain {domain}: /clock is published already (by foreign_clock)' in run.stderr
    assert 'sim t =' not in run.stderr


def test_two_unpinned_launches_at_once_give_the_bags_of_solo_runs(tmp_path, unpinned_env):
    args = ('--duration', str(RUN_S), '--controller', 'regression')
    pair = [_launch(unpinned_env, *args, '--record', str(tmp_path / name)) for name in ('a', 'b')]
    outputs = [p.communicate(timeout=TIMEOUT_S) for p in pair]
    for process, (_out, err) in zip(pair, outputs, strict=True):
        assert process.returncode == 0, err[-3000:]
    domains = [
        int(re.search(r'ROS domain (\d+) \(a free one', err).group(1)) for _out, err in outputs
    ]
    assert domains[0] != domains[1]
    solo = _launch_to_end(unpinned_env, *args, '--record', str(tmp_path / 'solo'))
    assert solo.returncode == 0, solo.stderr[-3000:]
    reference = _messages(tmp_path / 'solo')
    n_ticks = round(RUN_S / 1e-3)
    for topic in TICK_TOPICS:
        assert len(reference[topic]) == n_ticks, topic
    for name in ('a', 'b'):
        got = _messages(tmp_path / name)
        for topic in TICK_TOPICS:
            assert got[topic] == reference[topic], (name, topic)
