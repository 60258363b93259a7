"""The node graph over real DDS: determinism, no loss, disturbance client, replay, faults.

Every launch here is ``scripts/twin launch`` as a user runs it: separate OS processes of
the installed nodes, on a ROS domain this module holds alone.
"""

import os
from pathlib import Path
import re
import signal
import subprocess
import time

from conftest import TWIN, domain_env, hold_ros_domain
import numpy as np
import pytest
from twin_bringup.bag import bag_info, read_messages, read_topics
from twin_bringup.inprocess import run_inprocess
from twin_bringup.scenarios import param_files
from twin_common.topics import TICK_TOPICS

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

RUN_S = 2.0
LAUNCH_TIMEOUT_S = 300
NO_LOAD_REGRESSION = ('--scenario', 'no_load', '--controller', 'regression')


@pytest.fixture(scope='module')
def env():
    with hold_ros_domain() as domain:
        yield domain_env(domain)


def launch(env, bag: Path, *args: str, duration: float = RUN_S, check: bool = True):
    run = subprocess.run(
        [str(TWIN), 'launch', '--duration', str(duration), '--record', str(bag), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=LAUNCH_TIMEOUT_S,
    )
    if check:
        assert run.returncode == 0, run.stderr[-3000:]
    return run


def start_launch(env, bag: Path, *args: str, duration: float) -> subprocess.Popen:
    return subprocess.Popen(
        [str(TWIN), 'launch', '--duration', str(duration), '--record', str(bag), *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for_sim_time(process: subprocess.Popen, t_min: float, timeout_s: float = 120) -> str:
    """Read the launcher's progress lines until sim time passes ``t_min``."""
    seen = []
    deadline = time.monotonic() + timeout_s
    for line in process.stderr:
        seen.append(line)
        match = re.search(r'sim t =\s+([\d.]+) s', line)
        if match and float(match.group(1)) >= t_min:
            return ''.join(seen)
        assert time.monotonic() < deadline, ''.join(seen)
    raise AssertionError('launcher ended early:\n' + ''.join(seen))


def node_pid(launcher: subprocess.Popen, name: str) -> int:
    out = subprocess.run(
        ['pgrep', '-P', str(launcher.pid), '-f', name], capture_output=True, text=True
    ).stdout.split()
    assert out, f'no {name} child of the launcher'
    return int(out[0])


@pytest.fixture(scope='module')
def twin_bags(env, tmp_path_factory):
    """The same launch twice (no load, regression controller, recorded): the nodes composed
    in one process (the default) and one process per node."""
    root = tmp_path_factory.mktemp('graph')
    bags = [root / 'run_one', root / 'run_separate']
    for bag, processes in zip(bags, ('one', 'separate'), strict=True):
        launch(env, bag, *NO_LOAD_REGRESSION, '--processes', processes)
    return bags


def _raw(bag: Path, topic: str) -> list[tuple[int, bytes]]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [(ts, bytes(data)) for _c, ts, data in reader.messages(connections=connections)]


def test_one_process_and_separate_processes_give_bit_identical_bags(twin_bags):
    a, b = (_raw(bag, '/joint_states') for bag in twin_bags)
    assert len(a) == len(b) == round(RUN_S / 1e-3)
    assert a == b
    # ...and the rest of the graph's tick topics too.
    for topic in ('/motor_states', '/reference', '/effort_command', '/controller/adaptation'):
        assert _raw(twin_bags[0], topic) == _raw(twin_bags[1], topic), topic


def test_lockstep_graph_equals_inprocess_runner(twin_bags):
    files = param_files(None, 'no_load')
    ref = run_inprocess(files, RUN_S, 'regression')
    series = read_topics(
        twin_bags[0],
        [
            '/joint_states',
            '/motor_states',
            '/reference',
            '/effort_command',
            '/controller/adaptation',
        ],
    )
    js, ms, rf = series['/joint_states'], series['/motor_states'], series['/reference']
    np.testing.assert_allclose(js.t, ref.t, rtol=0, atol=1e-12)
    pairs = [
        (js.position, ref.q),
        (js.velocity, ref.qd),
        (js.effort, ref.joint_torque),
        (ms.position, ref.theta),
        (ms.velocity, ref.thetad),
        (rf.position, ref.q_des),
        (rf.velocity, ref.qd_des),
        (rf.effort, ref.qdd_des),
        (series['/effort_command'].effort, ref.tau_cmd),
        (series['/controller/adaptation'].position, ref.theta_norm),
    ]
    for graph, inprocess in pairs:
        np.testing.assert_allclose(graph, inprocess, rtol=0, atol=1e-12)
    assert np.ptp(ref.q[:, 1]) > 0.1  # the arm really moved


def test_ten_second_run_records_every_tick(env, tmp_path):
    bag = tmp_path / 'ten_s'
    run = launch(env, bag, duration=10.0)
    info = bag_info(bag)
    assert info.closed
    counts = {t.name: t.count for t in info.topics}
    for topic in TICK_TOPICS:
        assert counts[topic] == 10_000, (topic, counts)
    stamps = [ts for ts, _ in _raw(bag, '/joint_states')]
    assert stamps == [k * 1_000_000 for k in range(10_000)]
    assert '"lost": {"/clock": 0' in run.stderr


DISTURBED_RUN_S = 6.0


def test_disturb_shifts_joint2_and_rejects_bad_requests(env, tmp_path):
    bag = tmp_path / 'disturbed'
    # The clients start first and wait for the plant's service; the plant serves
    # /set_disturbance before /start. Nothing orders a client against the graph, and a client
    # that misses the graph's first discovery burst finds it only at a later announcement
    # (seen in CI: a 2 s run was over by then), so the run lasts 6 s. A request that arrives
    # after t = 1.0 s takes effect at its arrival tick, which the answer reports (the exact
    # future start is tested on the plant node).
    clients = [
        subprocess.Popen(
            [str(TWIN), 'disturb', *args, '--timeout', '120'],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for args in (
            ['--joint', '7', '--torque', '1'],
            ['--joint', '2', '--torque', '2', '--at', '1.0'],
        )
    ]
    separate = ('--processes', 'separate')
    launcher = start_launch(env, bag, *NO_LOAD_REGRESSION, *separate, duration=DISTURBED_RUN_S)
    try:
        (rej_out, rej_err), (acc_out, acc_err) = (c.communicate(timeout=180) for c in clients)
        _out, err = launcher.communicate(timeout=LAUNCH_TIMEOUT_S)
    finally:
        launcher.kill()
        for client in clients:
            client.kill()
    rejected, accepted = clients
    assert launcher.returncode == 0, err[-3000:]
    assert rejected.returncode != 0 and 'joint' in rej_out + rej_err, rej_out + rej_err
    assert accepted.returncode == 0, acc_out + acc_err
    effect = float(re.search(r't=([\d.]+) s', acc_out).group(1))
    assert 1.0 <= effect < DISTURBED_RUN_S - 0.2, acc_out
    disturbed = read_topics(bag, ['/joint_states', '/disturbance'])
    # the undisturbed run: the in-process runner, equal to the graph's bag (tested above)
    clean = run_inprocess(param_files(None, 'no_load'), DISTURBED_RUN_S, 'regression', False)
    t = disturbed['/joint_states'].t
    np.testing.assert_allclose(t, clean.t, rtol=0, atol=1e-12)
    before, after = t < effect, t >= effect + 0.2
    torque = disturbed['/disturbance'].effort
    assert np.all(torque[t < effect] == 0) and np.all(torque[t >= effect, 1] == 2.0)
    assert np.all(torque[:, [0, 2, 3, 4, 5]] == 0)
    q_dist, q_clean = disturbed['/joint_states'].position, clean.q
    np.testing.assert_allclose(q_dist[before], q_clean[before], rtol=0, atol=1e-12)
    shift = np.abs(q_dist[after, 1] - q_clean[after, 1]).max()
    assert shift > 1e-3, shift
    # The torque pushes joint 2 in its own direction first.
    first = np.argmax(t > effect + 0.01)
    assert q_dist[first, 1] - q_clean[first, 1] > 0


def test_replay_reproduces_messages_in_order(env, twin_bags):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    bag = twin_bags[0]
    context = Context()
    rclpy.init(context=context, domain_id=int(env['ROS_DOMAIN_ID']))
    node = rclpy.create_node('replay_check', context=context)
    received = {'/joint_states': [], '/reference': []}
    qos = QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE)
    for topic, msgtype in (('/joint_states', JointState), ('/reference', JointTrajectory)):
        node.create_subscription(
            msgtype, topic, lambda d, t=topic: received[t].append(d), qos, raw=True
        )
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    replay = subprocess.Popen(
        [str(TWIN), 'replay', str(bag), '--rate', '4', '--wait-subscribers', '2'],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    recorded = {topic: [data for _ts, data in _raw(bag, topic)] for topic in received}
    try:
        deadline = time.monotonic() + 120
        while replay.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        # The replay exits once every message is acknowledged: in this reader's queue, not
        # yet taken. spin_once takes one message a call: drain until all are in, or idle.
        idle_since = time.monotonic()
        while time.monotonic() - idle_since < 2.0:
            before = sum(map(len, received.values()))
            executor.spin_once(timeout_sec=0.05)
            if sum(map(len, received.values())) > before:
                idle_since = time.monotonic()
    finally:
        replay.kill()
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
    assert replay.returncode == 0, replay.stderr.read()
    for topic, got in received.items():
        assert [bytes(x) for x in got] == recorded[topic], topic
    stamps = [
        msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        for _t, _ts, msg in read_messages(bag, ['/joint_states'])
    ]
    assert stamps == sorted(stamps) and stamps[1] - stamps[0] == 1_000_000


def test_killed_controller_fails_the_launch_with_the_bag_closed(env, tmp_path):
    bag = tmp_path / 'killed_controller'
    launcher = start_launch(env, bag, '--processes', 'separate', duration=30.0)
    try:
        wait_for_sim_time(launcher, 0.1)
        os.kill(node_pid(launcher, 'controller_node'), signal.SIGKILL)
        _out, err = launcher.communicate(timeout=120)
    finally:
        launcher.kill()
    assert launcher.returncode != 0
    assert 'controller_node' in err and 'exited' in err
    info = bag_info(bag)
    assert info.closed  # metadata.yaml written: the recorder was shut down cleanly
    counts = {t.name: t.count for t in info.topics}
    assert 100 <= counts['/joint_states'] < 30_000


def test_sigint_stops_every_node_and_closes_the_bag(env, tmp_path):
    bag = tmp_path / 'interrupted'
    launcher = start_launch(env, bag, '--processes', 'separate', duration=30.0)
    try:
        wait_for_sim_time(launcher, 0.1)
        children = subprocess.run(
            ['pgrep', '-P', str(launcher.pid)], capture_output=True, text=True
        ).stdout.split()
        launcher.send_signal(signal.SIGINT)
        launcher.communicate(timeout=120)
    finally:
        launcher.kill()
    assert launcher.returncode == 128 + signal.SIGINT
    assert len(children) >= 5
    assert not [
        pid
        for pid in children
        if Path(f'/proc/{pid}').exists()
        and 'zombie' not in Path(f'/proc/{pid}/status').read_text().lower()
    ]
    assert bag_info(bag).closed


def test_sigkill_of_the_recorder_leaves_a_readable_bag(env, tmp_path):
    bag = tmp_path / 'killed_recorder'
    launcher = start_launch(
        env, bag, '--storage', 'sqlite3', '--processes', 'separate', duration=30.0
    )
    try:
        wait_for_sim_time(launcher, 0.5)
        os.kill(node_pid(launcher, 'recorder_node'), signal.SIGKILL)
        _out, err = launcher.communicate(timeout=120)
    finally:
        launcher.kill()
    assert launcher.returncode != 0 and 'recorder_node' in err
    assert not (bag / 'metadata.yaml').exists()
    info = subprocess.run(
        [str(TWIN), 'info', str(bag), '--json'],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert info.returncode == 0, info.stderr
    import json

    summary = json.loads(info.stdout)
    assert not summary['closed']
    count = summary['topics']['/joint_states']['count']
    assert count >= 300  # at least the ticks before the first flush after t = 0.5 s
    stamps = [ts for _t, ts, _m in read_messages(bag, ['/joint_states'])]
    assert stamps == [k * 1_000_000 for k in range(count)]  # a prefix, nothing missing
