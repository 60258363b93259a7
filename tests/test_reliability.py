"""Nothing silent (docs/RELIABILITY.md): DDS on loopback only, no orphaned node.

Every launch here is ``scripts/twin launch`` as a user runs it, on a ROS domain this module
holds alone.
"""

import json
import os
from pathlib import Path
import re
import signal
import socket
import subprocess
import sys
import time

from conftest import TWIN, domain_env, hold_ros_domain
import pytest
from twin_bringup.bag import bag_info

pytestmark = pytest.mark.graph

NODES = ('plant_node', 'controller_node', 'reference_node', 'description_node', 'recorder_node')
# A participant that uses only the host's external interface (what issue 17 item 9 found
# joining the graph): UDPv4 allowed on that address, unicast discovery to it.
EXTERNAL_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
<transport_descriptors><transport_descriptor><transport_id>ext</transport_id><type>UDPv4</type>
<interfaceWhiteList><address>{ip}</address></interfaceWhiteList></transport_descriptor>
</transport_descriptors>
<participant profile_name="ext" is_default_profile="true"><rtps>
<builtin><initialPeersList><locator><udpv4><address>{ip}</address></udpv4></locator>
</initialPeersList></builtin>
<userTransports><transport_id>ext</transport_id></userTransports>
<useBuiltinTransports>false</useBuiltinTransports></rtps></participant></profiles></dds>
"""
PROBE = """
import json, time, rclpy
from std_srvs.srv import Trigger
rclpy.init()
node = rclpy.create_node('probe')
client = node.create_client(Trigger, '/start')
deadline = time.monotonic() + 5.0
while time.monotonic() < deadline and 'plant_node' not in node.get_node_names():
    rclpy.spin_once(node, timeout_sec=0.1)
print(json.dumps({'nodes': sorted(node.get_node_names()),
                  'service': client.wait_for_service(timeout_sec=1.0)}))
"""


def _external_ipv4() -> str | None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(('192.0.2.1', 9))  # no packet is sent: only picks a source address
            address = probe.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith('127.') else address


def _start(env, bag: Path, duration: float = 30.0) -> subprocess.Popen:
    return subprocess.Popen(
        # one process per node: these tests signal and count the node processes
        [str(TWIN), 'launch', '--duration', str(duration), '--record', str(bag)]
        + ['--processes', 'separate'],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _twin(env, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(TWIN), *args], env=env, capture_output=True, text=True, timeout=timeout
    )


def _wait_for_ticks(
    process: subprocess.Popen, timeout_s: float = 120, t_min: float = 1e-3
) -> None:
    deadline = time.monotonic() + timeout_s
    seen = []
    for line in process.stderr:
        seen.append(line)
        match = re.search(r'sim t =\s+([\d.]+)', line)
        if match and float(match.group(1)) >= t_min:
            return
        assert time.monotonic() < deadline, ''.join(seen)
    raise AssertionError('launcher ended early:\n' + ''.join(seen))


def _children(pid: int) -> list[int]:
    out = subprocess.run(['pgrep', '-P', str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid: int) -> bool:
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    return 'zombie' not in status.lower()


def _left_after(pids: list[int], timeout_s: float) -> list[int]:
    """The processes of ``pids`` still alive after up to ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return [pid for pid in pids if _alive(pid)]


def _udp_sockets(pids: list[int]) -> list[str]:
    out = subprocess.run(['ss', '-H', '-lunp'], capture_output=True, text=True).stdout
    tags = tuple(f'pid={pid},' for pid in pids)
    return [line.split()[3] for line in out.splitlines() if any(t in line for t in tags)]


@pytest.fixture(scope='module')
def env():
    with hold_ros_domain() as domain:
        yield domain_env(domain)


@pytest.fixture(scope='module')
def running_graph(env, tmp_path_factory):
    """One 30 s recorded launch, its launcher and node pids; stopped (or killed) after."""
    bag = tmp_path_factory.mktemp('reliability') / 'running'
    launcher = _start(env, bag)
    _wait_for_ticks(launcher)
    nodes = _children(launcher.pid)
    yield launcher, nodes, bag
    launcher.kill()
    launcher.communicate(timeout=60)


def test_every_dds_socket_of_the_graph_is_bound_to_loopback(running_graph):
    launcher, nodes, _bag = running_graph
    assert len(nodes) == len(NODES)
    sockets = _udp_sockets([launcher.pid, *nodes])
    assert len(sockets) >= 2 * (len(nodes) + 1)  # discovery + user traffic, per participant
    assert [s for s in sockets if not s.startswith('127.0.0.1:')] == []


def test_a_participant_on_the_external_interface_cannot_join(running_graph, env, tmp_path):
    address = _external_ipv4()
    if address is None:
        pytest.skip('this host has no external IPv4 interface')
    profile = tmp_path / 'external.xml'
    profile.write_text(EXTERNAL_PROFILE.format(ip=address))
    external = dict(
        env, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET'
    )
    runs = [
        subprocess.Popen(
            [sys.executable, '-c', PROBE],
            env=e,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for e in (external, env)
    ]
    (outside, _e1), (inside, _e2) = (run.communicate(timeout=60) for run in runs)
    outside, inside = json.loads(outside), json.loads(inside)
    assert 'plant_node' in inside['nodes'] and inside['service']  # the probe itself works
    assert not set(NODES) & set(outside['nodes']) and not outside['service'], outside


def test_sigkill_of_the_launcher_leaves_no_node(running_graph):
    launcher, nodes, bag = running_graph
    assert all(_alive(pid) for pid in nodes)
    launcher.kill()
    launcher.wait(10)
    assert _left_after(nodes, 3.0) == []
    assert bag_info(bag).closed  # SIGTERM from the kernel: the recorder closed its bag


def test_a_recorder_signalled_again_and_again_still_closes_its_bag(env, tmp_path):
    # A SIGKILLed launcher's nodes get its death signal once per launcher thread that was
    # their parent in turn; one that met the default action after rclpy's handlers were
    # gone killed the recorder mid-close (no metadata.yaml; twin_common.ros.node).
    from twin_bringup.processes import executable

    bag = tmp_path / 'bag'
    recorder = subprocess.Popen(
        [str(executable('twin_bringup', 'recorder_node')), str(bag)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert 'recording' in recorder.stdout.readline()
        sent, deadline = 0, time.monotonic() + 20
        while recorder.poll() is None and time.monotonic() < deadline:
            recorder.send_signal(signal.SIGTERM)
            sent += 1
            time.sleep(0.0005)
        out = recorder.stdout.read()
    finally:
        recorder.kill()
    assert recorder.wait() == 0 and sent > 100, (recorder.returncode, sent, out[-2000:])
    assert bag_info(bag).closed and json.loads(out.splitlines()[-1])['bag'] == str(bag)


def _cmdline(pid: int) -> str:
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().replace(b'\0', b' ').decode()
    except OSError:
        return ''


def _node_name(pid: int) -> str:
    return next((n for n in NODES if n in _cmdline(pid)), _cmdline(pid))


def _thread_cpus(pid: int) -> list[set[int]]:
    """The CPUs each thread of ``pid`` may run on."""
    cpus = []
    for task in Path(f'/proc/{pid}/task').iterdir():
        try:
            cpus.append(os.sched_getaffinity(int(task.name)))
        except OSError:  # the thread ended
            pass
    return cpus


def test_a_sigkilled_plant_fails_the_launch_and_no_earlier_record_passes_for_its(env, tmp_path):
    # The plant's run record of an earlier run in the same log directory (a diverged one)
    # was read as this run's when the plant died without writing one: exit 3, "diverged".
    bag = tmp_path / 'bag'
    logs = Path(f'{bag}.logs')
    logs.mkdir()
    earlier = {'status': 'diverged', 'divergence': {'message': 'plant diverged at t=0.7 s'}}
    (logs / 'plant_run.json').write_text(json.dumps(earlier))
    launcher = _start(env, bag)
    try:
        _wait_for_ticks(launcher)
        plant = [p for p in _children(launcher.pid) if 'plant_node' in _cmdline(p)]
        assert len(plant) == 1
        os.kill(plant[0], signal.SIGKILL)
        _out, err = launcher.communicate(timeout=120)
    finally:
        launcher.kill()
    assert launcher.returncode == 1, err[-3000:]
    assert 'plant_node' in err and 'diverged' not in err, err[-3000:]
    assert not (logs / 'plant_run.json').exists()


def test_idle_pollers_fill_only_idle_time_and_die_with_the_launcher(env):
    # Real time on a virtual machine: one SCHED_IDLE busy loop pinned to each CPU
    # (twin_common.realtime); a SIGKILLed launcher must not leave them spinning.
    launcher = subprocess.Popen(
        [str(TWIN), 'launch', '--realtime', '--duration', '30', '--idle-poll', 'on'],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for_ticks(launcher)
        pollers = [p for p in _children(launcher.pid) if 'twin idle poll' in _cmdline(p)]
        cpus = sorted(os.sched_getaffinity(0))
        assert len(pollers) == len(cpus)
        assert all(os.sched_getscheduler(p) == os.SCHED_IDLE for p in pollers)
        assert sorted(c for p in pollers for c in os.sched_getaffinity(p)) == cpus
    finally:
        launcher.kill()
        launcher.wait(10)
    assert _left_after(pollers, 3.0) == []


def test_sighup_stops_the_graph_in_order(env, tmp_path):
    bag = tmp_path / 'hangup'
    launcher = _start(env, bag)
    try:
        _wait_for_ticks(launcher)
        nodes = _children(launcher.pid)
        placed = {_node_name(pid): _thread_cpus(pid) for pid in nodes}
        launcher.send_signal(signal.SIGHUP)
        launcher.communicate(timeout=60)
    finally:
        launcher.kill()
    assert launcher.returncode == 128 + signal.SIGHUP
    assert len(nodes) == len(NODES) and not [pid for pid in nodes if _alive(pid)]
    # Lockstep, one process per node: plant and controller, every thread of them, on one
    # CPU; the other nodes on the others (twin_bringup.processes.lockstep_placement).
    cpus = os.sched_getaffinity(0)
    assert len(cpus) >= 2, 'CPU placement needs two CPUs (the CI machine has them)'
    assert sorted(placed) == sorted(NODES)
    chain = placed['plant_node'][0]
    assert len(chain) == 1
    for name, threads in placed.items():
        wanted = chain if name in ('plant_node', 'controller_node') else cpus - chain
        assert threads and all(cpus_of == wanted for cpus_of in threads), (name, threads)
    assert bag_info(bag).closed
    assert os.path.exists(bag / 'metadata.yaml')


FULL_S = 4.0  # the run recorded to the end: longer than the killed one gets (0.6 s wall)


def test_a_sigkilled_mcap_recording_is_recovered_up_to_the_kill(env, tmp_path):
    """Issue 17 item 6: the default (MCAP) bag of a SIGKILLed recorder is rebuilt from its
    closed chunks; its messages are those of the same run recorded to the end."""
    full = tmp_path / 'full'
    run = _twin(env, 'launch', '--duration', str(FULL_S), '--record', str(full))
    assert run.returncode == 0, run.stderr[-3000:]
    killed = tmp_path / 'killed'
    launcher = _start(env, killed)
    try:
        _wait_for_ticks(launcher, t_min=0.05)
        recorder = next(
            pid
            for pid in _children(launcher.pid)
            if 'recorder_node' in Path(f'/proc/{pid}/cmdline').read_text()
        )
        time.sleep(0.6)  # a few more flushes (every 0.25 s) into the run
        os.kill(recorder, signal.SIGKILL)
        _out, err = launcher.communicate(timeout=120)
    finally:
        launcher.kill()
    assert launcher.returncode != 0 and 'recorder_node' in err
    assert not (killed / 'metadata.yaml').exists()
    info = _twin(env, 'info', str(killed))
    assert info.returncode == 0, info.stderr
    recoverable = int(re.search(r'unclosed, (\d+) messages recoverable', info.stdout).group(1))
    fix = _twin(env, 'bag', 'recover', str(killed))
    assert fix.returncode == 0, fix.stderr
    verify = _twin(env, 'bag', 'verify', str(killed))
    assert verify.returncode == 0, verify.stdout
    from twin_bringup.bag import raw_messages

    got = list(raw_messages(killed))
    want = list(raw_messages(full))
    assert len(got) == recoverable
    for topic in {t for t, *_ in want}:
        mine = [(ts, d) for t, _m, ts, d in got if t == topic]
        theirs = [(ts, d) for t, _m, ts, d in want if t == topic]
        assert mine == theirs[: len(mine)], topic
    ticks = [ts for t, _m, ts, _d in got if t == '/joint_states']
    assert 50 <= len(ticks) < FULL_S * 1000 and ticks == [k * 1_000_000 for k in range(len(ticks))]


@pytest.mark.parametrize(
    'section, key, hint',
    [
        ('controller_node', 'controler.kp', 'controller.kp'),
        ('controller_node', 'controller.kpp', 'controller.kp'),
        ('plant_node', 'plant.controll_period_s', 'plant.control_period_s'),
    ],
)
def test_a_misspelt_key_fails_the_launch_in_one_line(env, tmp_path, section, key, hint):
    """Issue 17 item 4: a misspelt parameter was ignored (a bit-identical run)."""
    extra = tmp_path / 'typo.yaml'
    extra.write_text(f'{section}:\n  ros__parameters:\n    {key}: 0.001\n')
    run = _twin(env, 'launch', '--duration', '0.01', '--param-file', str(extra))
    assert run.returncode == 2, run.stderr
    lines = [ln for ln in run.stderr.splitlines() if 'error' in ln]
    assert len(lines) == 1 and repr(key) in lines[0] and hint in lines[0], run.stderr


def test_plant_and_controller_periods_must_agree(env, tmp_path):
    extra = tmp_path / 'period.yaml'
    extra.write_text('plant_node:\n  ros__parameters:\n    plant.control_period_s: 0.0005\n')
    run = _twin(env, 'launch', '--duration', '0.01', '--param-file', str(extra))
    assert run.returncode == 2
    lines = [ln for ln in run.stderr.splitlines() if not ln.startswith('[setup]')]
    assert len(lines) == 1 and 'controller.control_period_s' in lines[0], run.stderr


CRASH_AT_EXIT = """#!{python}
# The shipped controller, which then dies by SIGSEGV as its process exits (as the plant
# did in rclpy's signal thread before twin_common.ros.node ended that thread first).
import atexit, os, signal
from twin_controller.controller_node import main
atexit.register(lambda: os.kill(os.getpid(), signal.SIGSEGV))
main()
"""


def test_a_node_dying_while_it_stops_fails_the_launch(env, tmp_path):
    """A node killed by a signal during the graph's shutdown used to go unnoticed (the plant
    then left no run record, a recorder an unclosed bag): the launch names node and signal."""
    controller = tmp_path / 'crashing_controller'
    controller.write_text(CRASH_AT_EXIT.format(python=sys.executable))
    controller.chmod(0o755)
    run = _twin(env, 'launch', '--duration', '0.05', '--controller-node', str(controller))
    assert run.returncode == 1, run.stderr
    assert 'controller_node died while stopping (SIGSEGV' in run.stderr, run.stderr
