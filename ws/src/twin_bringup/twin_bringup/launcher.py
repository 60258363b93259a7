"""``twin launch``: the lockstep node graph, optionally recorded.

Two layouts with the same nodes, names, topics, parameters and bags (bit for bit, tested):
``--processes one`` (the default in lockstep): plant, reference, controller and recorder
composed in one process (:mod:`twin_bringup.composed`; messages between them take the
in-process path, :mod:`twin_common.ros.intra`), the description node on its own;
``--processes separate`` (the default in real time): one OS process per node. A
controller of the user's (``--controller-node``) always runs in a process of its own.

Order of start-up (separate processes), so the first tick is never lost: reference,
controller and recorder first; once the launcher sees their subscriptions and publishers on
the graph, the plant (the clock); then the scenario's disturbance is sent through
``/set_disturbance`` and, in lockstep, the plant is released with ``/start``
(std_srvs/Trigger). The run ends when the plant's last tick was answered (and, when
recording, the recorder holds every tick); then the nodes get SIGINT in order (plant,
reference, controller, recorder last, so the bag closes with everything in it).
SIGINT/SIGTERM/SIGHUP of the launcher take the same path; if the launcher dies without it
(SIGKILL), the kernel stops every node. A
node that dies makes the launch fail with that node's last log lines.

``controller_node`` may be any executable that honours the contract (docs/CONTRACTS.md,
"Bring your own controller"): it runs under the node name ``controller_node`` with the
same params files. The launcher checks the contract on the first commands (joint names
and stamps, as the plant checks them) and fails the run with the reason; at the end, a
plant run record with rejected commands fails the run too.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import signal
import sys
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from twin_common.cdr import decode_clock
from twin_common.dds import dds_env
from twin_common.output_paths import writable_parent
from twin_common.params_file import read_node_params, write_params_file
from twin_common.realtime import (
    DEFAULT_PRIORITY,
    PRIORITY_ENV,
    cpu_steal_s,
    fifo_permitted,
    fifo_while,
    on_virtual_machine,
)
from twin_common.ros.spin import take_newest
from twin_common.topics import RECORDER_STATUS_TOPIC, TICK_TOPICS
from twin_description.arm import arm_from_params

from twin_bringup.disturbance_client import call_disturbance, disturbance_request
from twin_bringup.domains import hold_domain, pinned_domain, running_graphs
from twin_bringup.inprocess import build_cores
from twin_bringup.processes import (
    CHAIN_NODES,
    LaunchError,
    NodeProcess,
    executable,
    lockstep_placement,
    resolve_executable,
    start_idle_pollers,
    stop_idle_pollers,
    wait_all,
)

STALL_TIMEOUT_S = 30.0
# The first two ticks load (or, with a cold numba cache, compile) the controller's and the
# plant's kernels, seconds each on a loaded machine (11 s measured, docs/RELIABILITY.md):
# they get longer before the graph counts as stalled.
FIRST_TICKS = 2
FIRST_TICKS_TIMEOUT_S = 120.0
# A real-time run with more than this fraction of its periods in the safe mode or late
# failed: the plant did not keep pace or the controller did not control it (issue 17 found
# 1989 of 2000 safe-mode periods reported as success).
DEGRADED_FRACTION = 0.01
# Real time: SCHED_FIFO priorities. The control path (plant, controller) at DEFAULT_PRIORITY;
# the recorder, the reference node and the launcher just below: they read tick topics through
# Fast DDS's shared-memory ports, and one starved by other load while holding a port would
# stall the control path. The reference node is off that path (the controller samples the
# plan itself): at the same priority it took a CPU from the plant or the controller at every
# tick, since SCHED_FIFO does not preempt its equal (docs/performance.md, seventh pass).
REALTIME_NODES = {
    'plant_node': DEFAULT_PRIORITY,
    'controller_node': DEFAULT_PRIORITY,
    'reference_node': DEFAULT_PRIORITY - 10,
    'composed_node': DEFAULT_PRIORITY,
    'recorder_node': DEFAULT_PRIORITY - 10,
}
REALTIME_ANSWER_TOPICS = ('/effort_command', '/controller/adaptation')
# Real time: the controller's answers are all recorded once their counts have not changed
# for a flush period of the recorder [s] and, when the controller publishes both, are equal
# (one of each per tick it answered). A sample the recorder missed holds back every later
# one of its topic until the writer's next heartbeat (Fast DDS: every 3 s) lets the
# recorder ask for it again: then one count stops below the other, for up to
# ANSWERS_REPAIR_S [s].
ANSWERS_SETTLED_S = 0.3
ANSWERS_REPAIR_S = 4.0
# Signals that stop the graph in order (SIGHUP: the terminal was closed).
HANDLED_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@dataclass
class LaunchOptions:
    files: list[Path]
    controller_mode: str | None = None
    duration_s: float | None = None
    record: Path | None = None
    storage: str = 'mcap'
    realtime: bool = False
    # None: the faster layout of the mode (docs/performance.md): 'one' in lockstep (the
    # in-process path, twin_common.ros.intra), 'separate' in real time (where composed
    # runs had more late periods, measured on this machine).
    processes: str | None = None
    log_dir: Path | None = None
    quiet: bool = False
    extra_args: dict[str, object] = field(default_factory=dict)
    controller_node: str | None = None  # any executable in place of the built-in controller
    domain: int | None = None  # pinned ROS domain (None: ROS_DOMAIN_ID if set, else free)
    on_domain: Callable[[int], None] | None = None  # called with the domain once held
    max_degraded_fraction: float = DEGRADED_FRACTION
    # Real time: a SCHED_IDLE busy loop on each CPU while the graph runs, so no vCPU halts
    # (twin_common.realtime); None: on a virtual machine only.
    idle_poll: bool | None = None
    # Lockstep with one process per node: plant and controller on one CPU, the other nodes
    # on the others (twin_bringup.processes.lockstep_placement); False: anywhere.
    cpu_placement: bool = True


EXIT_PARAMS = 2  # a node refused its parameters (as the nodes' own exit code)
EXIT_DIVERGED = 3  # the plant diverged (as plant_node's own exit code)
EXIT_DEGRADED = 4  # real time: too many safe-mode or late periods; lockstep: rejected commands


@dataclass
class LaunchResult:
    exit_code: int
    ticks: int
    sim_s: float
    wall_s: float
    recorder: dict | None
    message: str = ''
    plant: dict | None = None  # the plant's run record (twin_plant.lockstep), if written
    steal_s: float | None = None  # CPU time the hypervisor took during the run (/proc/stat)

    @property
    def rtf(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.nan


UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'  # rmw's name of an endpoint whose node is not known yet


def _endpoint_nodes(endpoints) -> set[str]:
    return {e.node_name for e in endpoints}


class _InterruptedError(Exception):
    pass


class _ParamsRefusedError(LaunchError):
    """A node exited with :data:`EXIT_PARAMS`: a bad or unknown parameter (one line)."""


def _ros_args(files: list[Path], overrides: dict[str, str]) -> list[str]:
    args = ['--ros-args']
    for path in files:
        args += ['--params-file', str(path)]
    for name, value in overrides.items():
        args += ['-p', f'{name}:={value}']
    return args


class GraphLauncher:
    """Runs one graph; :meth:`run` returns a :class:`LaunchResult`."""

    def __init__(self, options: LaunchOptions):
        self.options = options
        if options.record is not None:
            if options.record.exists():  # a bag, or anything else: never overwritten
                raise ValueError(f'--record {options.record}: exists already, not overwriting')
            writable_parent(options.record, '--record')
        # Every config as the nodes build them, before any process starts: a bad value, an
        # unknown key under a schema's prefix or two control periods fail here, in one line.
        cores = build_cores(options.files, options.controller_mode)
        self.plan = cores.plan
        self.duration_s = options.duration_s or self.plan.duration_s
        self.period_s = cores.plant.config.control_period_s
        self.late_tolerance_s = cores.plant.config.late_tolerance_s
        self.n_ticks = int(round(self.duration_s / self.period_s))
        self._period_ns = cores.plant.config.period_ns
        if self.n_ticks < 1:
            raise ValueError(
                f'--duration {self.duration_s}: expected at least one control '
                f'period ({self.period_s} s)'
            )
        stamp = time.strftime('%Y%m%d-%H%M%S')
        self.log_dir = options.log_dir or (
            options.record.parent / f'{options.record.name}.logs'
            if options.record
            else Path(os.environ.get('TMPDIR', '/tmp')) / f'twin-launch-{stamp}-{os.getpid()}'
        )
        self.plant_record_path = self.log_dir / 'plant_run.json'
        plant = read_node_params(options.files, 'plant_node')
        self.joint_names = tuple(
            arm_from_params(plant, ', '.join(str(f) for f in options.files)).joint_names
        )
        self._controller_exe = (
            resolve_executable(options.controller_node) if options.controller_node else None
        )
        self._contract_problem: str | None = None
        self._checked_commands = 0
        self._newest_clock_ns = -1
        self.nodes: list[NodeProcess] = []
        self.domain: int | None = None
        self._interrupted = 0
        self._ticks_seen = 0
        self._clock_node = self._clock_subscription = None  # unrecorded real time: _ticks
        self._recorder_status: dict | None = None
        self._answers_changed_at = 0.0  # when the newest status changed an answer count
        self._idle_pollers: list = []
        self._published_topics: set[str] = set(TICK_TOPICS)

    @property
    def composed(self) -> bool:
        """Whether the nodes run composed in one process: the layout ``one`` with the
        shipped controller (a user's controller executable keeps its own process)."""
        return self.processes == 'one' and self._controller_exe is None

    @property
    def processes(self) -> str:
        """The layout: ``options.processes``, or the default of the mode."""
        if self.options.processes is not None:
            return self.options.processes
        return 'separate' if self.options.realtime else 'one'

    # -- processes -------------------------------------------------------------------
    def _node(
        self,
        package: str,
        name: str,
        overrides: Path,
        pre_args: list[str] = (),
        path: Path | None = None,
        before: list[Path] = (),
    ) -> NodeProcess:
        command = [
            str(path or executable(package, name)),
            *pre_args,
            *_ros_args([*self.options.files, *before, overrides], {}),
        ]
        if path is not None:  # a user's controller: it runs under the contract's node name
            command += ['-r', f'__node:={name}']
        return NodeProcess(name, command, self.log_dir / f'{name}.log')

    def _write_overrides(self) -> Path:
        """The launcher's own settings, as the last params file of every node.

        A params file rather than ``-p``: ``-p name:=value`` is a wildcard override and
        loses against the node-specific sections of the package defaults.
        """
        # Sim time for a controller of the user's (docs/CONTRACTS.md: it may read the ROS
        # clock). The built-in nodes never read it (tick stamps are their time; the recorder
        # logs an unstamped message at the last /clock it recorded), so they run without
        # it, composed or not: each use_sim_time node has a typed /clock subscription that
        # its executor takes and deserialises every tick (in a process of its own through
        # DDS, ~50-100 us a tick each; twin_common.ros.intra).
        controller = {'use_sim_time': True} if self._controller_exe is not None else {}
        if self.options.controller_mode:
            controller['controller.mode'] = self.options.controller_mode
        path = self.log_dir / 'launch_overrides.yaml'
        self.log_dir.mkdir(parents=True, exist_ok=True)
        write_params_file(
            path,
            {
                'controller_node': controller,
                'reference_node': {},
                'recorder_node': {},
                'description_node': {},
            },
            header='Written by twin launch: its settings for this run.',
        )
        return path

    def _plant_node(self, node) -> NodeProcess:
        """The plant, told how many subscriptions to see matched before tick 0: all that the
        launcher sees on the graph now (every other node is up), but its own."""

        def others(topic):
            return sum(
                1
                for e in node.get_subscriptions_info_by_topic(topic)
                if e.node_name != node.get_name()
            )

        plant = {
            'plant.mode': 'realtime' if self.options.realtime else 'lockstep',
            'plant.end_time_s': self.n_ticks * self.period_s,
            'plant.wait_for_subscribers': others('/joint_states'),
            'plant.wait_for_clock_subscribers': others('/clock'),
            'plant.wait_for_start': True,
            'plant.run_record_file': str(self.plant_record_path),
            **self.options.extra_args,
        }
        path = self.log_dir / 'plant_overrides.yaml'
        write_params_file(
            path,
            {'plant_node': plant},
            header='Written by twin launch: the plant settings of this run.',
        )
        return self._node('twin_plant', 'plant_node', path)

    def _composed_node(self, node) -> NodeProcess:
        """``--processes one``: plant, reference, controller and recorder in one process
        (:mod:`twin_bringup.composed`). The plant waits for the subscriptions the launcher
        sees now plus those of its neighbours in the process (one DDS participant: they
        match as soon as they exist)."""
        recording = self.options.record is not None

        def others(topic):
            return sum(1 for e in node.get_subscriptions_info_by_topic(topic))

        # /joint_states: controller (+ recorder); /clock: reference (+ recorder).
        plant = {
            'plant.mode': 'realtime' if self.options.realtime else 'lockstep',
            'plant.end_time_s': self.n_ticks * self.period_s,
            'plant.wait_for_subscribers': others('/joint_states') + 1 + recording,
            'plant.wait_for_clock_subscribers': others('/clock') + 1 + recording,
            'plant.wait_for_start': True,
            'plant.run_record_file': str(self.plant_record_path),
            **self.options.extra_args,
        }
        path = self.log_dir / 'plant_overrides.yaml'
        write_params_file(
            path,
            {'plant_node': plant},
            header='Written by twin launch: the plant settings of this run.',
        )
        record = (
            []
            if not recording
            else [
                '--record',
                str(self.options.record),
                '--storage',
                self.options.storage,
                '--plant-record',
                str(self.plant_record_path),
            ]
        )
        return self._node(
            'twin_bringup',
            'composed_node',
            path,
            record,
            before=[self.log_dir / 'launch_overrides.yaml'],
        )

    def _placement(self) -> tuple[frozenset[int], frozenset[int]] | None:
        """The CPUs of the chain and of the other nodes, when they are placed (lockstep, one
        process per node, two CPUs or more; :func:`~twin_bringup.processes.lockstep_placement`)."""
        if self.options.realtime or self.composed or not self.options.cpu_placement:
            return None
        others = sum(graph.pid != os.getpid() for graph in running_graphs())
        placement = lockstep_placement(os.sched_getaffinity(0), others)
        if placement is not None:
            chain, rest = (', '.join(map(str, sorted(cpus))) for cpus in placement)
            self._say(
                f'[twin launch] lockstep: plant and controller on CPU {chain}, the other '
                f'nodes on CPU {rest} (--cpu-placement off to not)'
            )
        return placement

    def _build_nodes(self) -> list[NodeProcess]:
        overrides = self._write_overrides()
        if self.composed:
            return [self._node('twin_description', 'description_node', overrides)]
        first = [
            self._node('twin_description', 'description_node', overrides),
            self._node('trajectory', 'reference_node', overrides),
            self._node('twin_controller', 'controller_node', overrides, path=self._controller_exe),
        ]
        if self.options.record is not None:
            first.append(
                self._node(
                    'twin_bringup',
                    'recorder_node',
                    overrides,
                    [
                        str(self.options.record),
                        '--storage',
                        self.options.storage,
                        '--plant-record',
                        str(self.plant_record_path),
                    ],
                )
            )
        return first

    def _fail(self, message: str) -> LaunchError:
        lines = [message]
        for node in self.nodes:
            if node.failed:
                lines.append(
                    f'--- {node.name} exited with code {node.returncode}; last lines '
                    f'of {node.log_path}:'
                )
                lines.append(node.tail().rstrip())
        return LaunchError('\n'.join(lines))

    def _check_alive(self) -> None:
        for node in self.nodes:
            if node.returncode == EXIT_PARAMS:
                prefix = f'{node.name}: error:'
                line = next(
                    (ln for ln in reversed(node.tail(40).splitlines()) if ln.startswith(prefix)),
                    None,
                )
                if line is not None:  # the node refused its parameters: its one line
                    raise _ParamsRefusedError(line)
            if node.returncode is not None:
                raise self._fail(f'node {node.name} exited unexpectedly (code {node.returncode})')

    # -- graph ----------------------------------------------------------------------
    def _on_signal(self, signum, _frame) -> None:
        self._interrupted = signum

    def _say(self, text: str) -> None:
        if not self.options.quiet:
            print(text, file=sys.stderr, flush=True)

    def run(self) -> LaunchResult:
        """Run the graph in a ROS domain of its own (:mod:`twin_bringup.domains`).

        Raises
        ------
        DomainError
            The pinned domain is held by another running graph.
        """
        pinned = pinned_domain(self.options.domain)
        with hold_domain(pinned, f'twin launch {self.plan.scenario}') as domain:
            self.domain = domain
            if self.options.on_domain is not None:
                self.options.on_domain(domain)
            self._say(
                f'[twin launch] ROS domain {domain} ('
                + (
                    'pinned'
                    if pinned is not None
                    else 'a free one, held for this run; pin one with --domain'
                )
                + '; twin disturb, view and record find it)'
            )
            return self._run_in_domain()

    def _run_in_domain(self) -> LaunchResult:
        if not self.options.realtime:
            return self._run_watched()
        # Real time: the launcher's own subscriptions share Fast DDS's shared-memory ports
        # with the graph; starved by other load while holding one, it would stall the
        # SCHED_FIFO nodes (priority inversion). It runs just below them.
        with fifo_while(DEFAULT_PRIORITY - 10):
            return self._run_watched()

    def _run_watched(self) -> LaunchResult:
        previous = {s: signal.signal(s, self._on_signal) for s in HANDLED_SIGNALS}
        env = dds_env(os.environ, self.domain)
        context = Context()
        rclpy.init(context=context, domain_id=self.domain)
        node = rclpy.create_node('twin_launch', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        start_wall = time.monotonic()
        result = None
        try:
            result = self._run(node, executor, env, start_wall)
        except _InterruptedError:
            result = LaunchResult(
                128 + self._interrupted,
                self._ticks(),
                self._ticks() * self.period_s,
                time.monotonic() - start_wall,
                None,
                'interrupted',
            )
        except LaunchError as exc:
            code = EXIT_PARAMS if isinstance(exc, _ParamsRefusedError) else 1
            result = LaunchResult(
                code,
                self._ticks(),
                self._ticks() * self.period_s,
                time.monotonic() - start_wall,
                None,
                str(exc),
            )
        finally:
            recorder = self._shutdown()
            if result is not None:
                result.recorder = recorder
                result.plant = self._plant_record()
                if (result.plant or {}).get('status') == 'diverged':
                    result.exit_code = EXIT_DIVERGED
                    result.message = result.plant['divergence']['message']
                elif result.exit_code == 0:
                    self._check_clean_exits(result)
                    if result.exit_code == 0:
                        self._check_plant_record(result)
            executor.shutdown()
            if self._clock_node is not None:
                self._clock_subscription = None
                self._clock_node.destroy_node()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
            for signum, handler in previous.items():
                signal.signal(signum, handler)
        return result

    def _check_clean_exits(self, result: LaunchResult) -> None:
        """A node that died while it stopped (a signal such as SIGSEGV, an error code) fails
        the run: its run record or its bag may be incomplete."""
        died = [n for n in self.nodes if n.failed]
        if died:
            result.exit_code = 1
            result.message = '; '.join(
                f'{n.name} died while stopping ({exit_description(n.returncode)}; log '
                f'{n.log_path})'
                for n in died
            ) + (
                f'; the bag may be unclosed: twin bag recover {self.options.record}'
                if self.options.record is not None and any(n.name == 'recorder_node' for n in died)
                else ''
            )

    def _check_plant_record(self, result: LaunchResult) -> None:
        """A run counts as done only when its own plant says so: every tick, and (real
        time) safe-mode and late periods, (lockstep) rejected commands within bounds."""
        record = result.plant
        if record is None:
            result.exit_code = 1
            result.message = f'the plant wrote no run record ({self.plant_record_path})'
            return
        if record.get('ticks', 0) < self.n_ticks:
            result.exit_code = 1
            result.message = (
                f'the plant published {record.get("ticks", 0)} of '
                f'{self.n_ticks} ticks (status {record.get("status")})'
            )
            return
        unrecorded = unrecorded_commands_message(record, result.recorder)
        if unrecorded:
            result.exit_code = 1
            result.message = unrecorded
            return
        degraded = degraded_message(
            record, self.n_ticks, self.options.max_degraded_fraction, result.steal_s
        )
        if degraded:
            result.exit_code = EXIT_DEGRADED
            result.message = degraded

    def _plant_record(self) -> dict | None:
        """The plant's run record (written at its exit), or None if it wrote none."""
        try:
            return json.loads(self.plant_record_path.read_text())
        except (OSError, json.JSONDecodeError):
            return None

    def _ticks(self) -> int:
        if self._recorder_status is not None:
            # Real time: the plant's ticks (the controller may skip a state, never the plant).
            topic = '/clock' if self.options.realtime else '/effort_command'
            return int(self._recorder_status['received'].get(topic, 0))
        if self._clock_subscription is not None:
            newest = take_newest(self._clock_subscription)
            if newest is not None:
                self._ticks_seen = max(
                    self._ticks_seen, decode_clock(newest) // self._period_ns + 1
                )
        return self._ticks_seen

    def _spin(self, executor, timeout: float) -> None:
        if self._interrupted:
            raise _InterruptedError
        executor.spin_once(timeout_sec=timeout)

    def _wait_for(self, executor, what: str, ready, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while not ready():
            self._check_alive()
            if time.monotonic() > deadline:
                raise self._fail(f'timed out after {timeout_s:g} s waiting for {what}')
            self._spin(executor, 0.05)

    def _run(self, node, executor, env, start_wall) -> LaunchResult:
        options = self.options
        # A record of an earlier run in the same log directory would pass for this run's
        # if this plant died before writing one.
        self.plant_record_path.unlink(missing_ok=True)
        first = self._build_nodes()
        recording = options.record is not None
        self._say(
            f'[twin launch] {self.plan.scenario}: {self.n_ticks} ticks of '
            f'{self.period_s * 1e3:g} ms, '
            f'{"real time" if options.realtime else "lockstep"}'
            + (f', recording {options.record} ({options.storage})' if recording else '')
            + f'; logs in {self.log_dir}'
        )
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        if recording:

            def on_status(msg):
                status = json.loads(msg.data)
                recorder = next(
                    (p for p in self.nodes if p.name in ('recorder_node', 'composed_node')), None
                )
                # Only this launch's recorder: another graph's in the domain is not progress.
                if (
                    recorder is not None
                    and recorder.process is not None
                    and status.get('pid') == recorder.process.pid
                ):
                    before = (self._recorder_status or {}).get('received', {})
                    if any(
                        status['received'].get(t, 0) != before.get(t, 0)
                        for t in REALTIME_ANSWER_TOPICS
                    ):
                        self._answers_changed_at = time.monotonic()
                    self._recorder_status = status

            node.create_subscription(String, RECORDER_STATUS_TOPIC, on_status, 10)
        elif options.realtime:
            # Ticks from the newest /clock stamp, taken at each turn of the run loop (50 ms)
            # from a keep-last-1 subscription of a node that no executor waits on (reliable:
            # the last tick ends the run). Through the executor every /clock woke this
            # process: 56 % of a CPU at SCHED_FIFO beside the real-time nodes
            # (docs/performance.md, seventh pass).
            self._clock_node = rclpy.create_node('twin_launch_clock', context=node.context)
            self._clock_subscription = self._clock_node.create_subscription(
                Clock,
                '/clock',
                lambda _msg: None,
                QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
                raw=True,
            )
        else:
            # Lockstep: a tick counts once the controller answered it. Counting /clock
            # ended the run on the last tick's clock, before its command: the plant got
            # SIGINT while still publishing that tick and its record said N-1 of N ticks.
            # From the stamp too (the tick it answers), as /clock in real time.
            def on_answer(msg):
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                self._ticks_seen = max(self._ticks_seen, stamp // self._period_ns + 1)

            node.create_subscription(JointState, '/effort_command', on_answer, qos)
        self._watch_contract(node, qos)
        if options.realtime:
            self._say(
                '[twin launch] real time: SCHED_FIFO '
                + ', '.join(f'{name} {prio}' for name, prio in REALTIME_NODES.items())
                if fifo_permitted()
                else '[twin launch] warning: SCHED_FIFO is not permitted here (not root, no '
                'CAP_SYS_NICE): the real-time nodes run at normal priority and periods may '
                'start late under load'
            )
            if options.idle_poll or (options.idle_poll is None and on_virtual_machine()):
                cpus = sorted(os.sched_getaffinity(0))
                self._idle_pollers = start_idle_pollers(cpus)
                self._say(
                    f'[twin launch] real time: idle polling on CPUs {", ".join(map(str, cpus))} '
                    '(a SCHED_IDLE busy loop each: a halted vCPU of this virtual machine '
                    'wakes 1-20 ms late; --idle-poll off to not)'
                )

        placement = self._placement()

        def start(proc):
            self.nodes.append(proc)
            priority = REALTIME_NODES.get(proc.name) if options.realtime else None
            cpus = None
            if placement is not None:
                chain, rest = placement
                cpus = chain if proc.name in CHAIN_NODES else rest
            proc.start(env if priority is None else {**env, PRIORITY_ENV: str(priority)}, cpus)

        for proc in first:
            start(proc)
        composed = self.composed
        if composed:
            self._refuse_second_clock(node, executor)
            start(self._composed_node(node))
        recorder = {'recorder_node'} if recording else set()
        self._wait_for(
            executor,
            'reference, controller and recorder endpoints',
            lambda: (
                _endpoint_nodes(node.get_subscriptions_info_by_topic('/clock'))
                >= {'reference_node'} | recorder
                and _endpoint_nodes(node.get_subscriptions_info_by_topic('/joint_states'))
                >= {'controller_node'} | recorder
                and _endpoint_nodes(node.get_subscriptions_info_by_topic('/effort_command'))
                >= recorder
                and _endpoint_nodes(node.get_publishers_info_by_topic('/reference'))
                >= {'reference_node'}
                and _endpoint_nodes(node.get_publishers_info_by_topic('/effort_command'))
                >= {'controller_node'}
                and (not recording or node.count_publishers(RECORDER_STATUS_TOPIC) >= 1)
            ),
        )
        if composed:
            # again, now that discovery has had the composed process's start-up to find a
            # clock of another graph (the first check can come before it)
            self._refuse_second_clock(node, executor, own=1)
        else:
            self._refuse_second_clock(node, executor)
            start(self._plant_node(node))
        if self.plan.disturbance is not None:
            d = self.plan.disturbance
            try:
                accepted, reason = call_disturbance(
                    node,
                    disturbance_request(d.joint, d.torque_nm, d.start_s, d.duration_s),
                    60.0,
                    lambda t: self._spin(executor, t),
                )
            except (TimeoutError, ConnectionError) as exc:
                raise self._fail(f'the scenario disturbance was not set: {exc}') from None
            self._say(f'[twin launch] /set_disturbance: {reason}')
            if not accepted:
                raise self._fail(f'the plant rejected the scenario disturbance: {reason}')
        steal_before = cpu_steal_s()
        start_wall = self._start_plant(node, executor)
        self._published_topics = {t for t in TICK_TOPICS if node.count_publishers(t) > 0}
        last_progress, last_ticks, last_change = start_wall, -1, start_wall
        while True:
            self._check_alive()
            self._spin(executor, 0.05)
            if self._contract_problem is not None:
                raise self._fail(f'the controller breaks the contract: {self._contract_problem}')
            if self._checked_commands >= self.CONTRACT_TICKS and self._contract_subscriptions:
                for sub in self._contract_subscriptions:  # checked: no more 1 kHz callbacks
                    node.destroy_subscription(sub)
                self._contract_subscriptions = []
            ticks = self._ticks()
            now = time.monotonic()
            limit = STALL_TIMEOUT_S if ticks >= FIRST_TICKS else FIRST_TICKS_TIMEOUT_S
            if ticks != last_ticks:
                last_ticks, last_change = ticks, now
            elif now - last_change > limit:
                raise self._fail(
                    f'the graph stalled at tick {ticks} of {self.n_ticks} '
                    f'(no progress for {limit:g} s){self._stall_detail()}'
                    + (
                        '; the first ticks load the numba kernels: if they compiled, '
                        'run scripts/setup (it caches them)'
                        if ticks < FIRST_TICKS
                        else ''
                    )
                )
            if now - last_progress >= 1.0:
                last_progress = now
                if node.count_publishers('/clock') > 1:
                    raise self._fail(
                        f'ROS domain {self.domain}: a second /clock publisher '
                        'joined during the run (another graph?): its ticks '
                        "would count as this run's"
                    )
                sim = ticks * self.period_s
                self._say(
                    f'[twin launch] sim t = {sim:7.3f} s / {self.duration_s:g} s, '
                    f'real-time factor {sim / max(now - start_wall, 1e-9):.2f}'
                )
            if ticks >= self.n_ticks and self._all_recorded():
                break
        wall = self._run_wall_s(start_wall)
        steal_after = cpu_steal_s()
        steal = None if steal_before is None or steal_after is None else steal_after - steal_before
        return LaunchResult(0, ticks, ticks * self.period_s, wall, None, steal_s=steal)

    def _run_wall_s(self, start_wall: float) -> float:
        """Wall time from the plant's start to the run's end: recording, the recorder's
        last message (its status says when, on the same CLOCK_MONOTONIC; the status itself
        comes up to one flush period later); else now."""
        newest_ns = (self._recorder_status or {}).get('newest_monotonic_ns', 0)
        if newest_ns and newest_ns / 1e9 > start_wall:
            return newest_ns / 1e9 - start_wall
        return time.monotonic() - start_wall

    def _stall_detail(self) -> str:
        """Which tick topic stopped first, from the recorder's counts (when recording)."""
        if self._recorder_status is None:
            return ''
        received = self._recorder_status['received']
        counts = ', '.join(f'{t} {received.get(t, 0)}' for t in TICK_TOPICS if t in received)
        return f'; the recorder holds {counts}'

    CONTRACT_TICKS = 20  # the first commands checked by the launcher itself

    def _watch_contract(self, node, qos) -> None:
        """Check the first :data:`CONTRACT_TICKS` commands as the plant does: the arm's joint
        names (any order, each once) and a stamp of a published tick. In lockstep a broken
        command is never integrated, so the run would only stall; this says why."""
        names = sorted(self.joint_names)

        pending: list[int] = []  # command stamps newer than every tick seen so far
        period_ns = round(self.period_s * 1e9)

        def check_stamps():
            # /joint_states goes out before /clock, so a command may arrive here before
            # the /clock of its tick: a stamp is judged once a later tick was seen. The
            # plant stamps tick k with k * period; this subscription may have matched after
            # the first ticks (discovery under load), so the grid is the judge, not the set
            # of /clock messages seen.
            newest = self._newest_clock_ns
            for stamp in [s for s in pending if s <= newest]:
                pending.remove(stamp)
                if stamp % period_ns and self._contract_problem is None:
                    self._contract_problem = (
                        f'/effort_command stamped {stamp / 1e9:.9f} s, not '
                        'the stamp of a tick the plant published'
                    )

        def on_clock(msg):
            stamp = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
            self._newest_clock_ns = max(self._newest_clock_ns, stamp)
            check_stamps()

        def on_command(msg):
            if self._checked_commands >= self.CONTRACT_TICKS or self._contract_problem:
                return
            self._checked_commands += 1
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if sorted(msg.name) != names:
                self._contract_problem = (
                    f'/effort_command names {list(msg.name)}, expected '
                    f'each of {list(self.joint_names)} once'
                )
            elif len(msg.effort) != len(names):
                self._contract_problem = (
                    f'/effort_command has {len(msg.effort)} efforts for {len(names)} joints'
                )
            elif not self.options.realtime:
                pending.append(stamp)
                check_stamps()

        self._contract_subscriptions = [
            node.create_subscription(Clock, '/clock', on_clock, qos),
            node.create_subscription(JointState, '/effort_command', on_command, qos),
        ]

    def _refuse_second_clock(self, node, executor, own: int = 0) -> None:
        """Fail when ``/clock`` has publishers besides this launch's ``own`` (0 before its
        plant runs, 1 once the composed process is up), naming their nodes."""
        clocks = node.get_publishers_info_by_topic('/clock')
        if len(clocks) <= own:
            return
        deadline = time.monotonic() + 2.0  # a node's name arrives after its endpoints
        while UNKNOWN_NODE in _endpoint_nodes(clocks) and time.monotonic() < deadline:
            self._spin(executor, 0.05)
            clocks = node.get_publishers_info_by_topic('/clock')
        names = sorted(e.node_name for e in clocks)
        if own and 'plant_node' in names:
            names.remove('plant_node')  # this launch's
        raise self._fail(
            f'ROS domain {self.domain}: /clock is published already (by '
            f'{", ".join(sorted(set(names)))}): another graph '
            'or replay runs in this domain; not starting a second plant'
        )

    def _start_plant(self, node, executor) -> float:
        """Call ``/start``; repeat it while neither a reply nor ticks came back (a service
        reply can be lost while DDS is still matching the client's response reader).
        Returns the monotonic time of the call that started it (the run's start: its wall
        time includes the request's way to the plant)."""
        start = node.create_client(Trigger, '/start')
        self._wait_for(executor, 'the plant (/start)', start.service_is_ready)
        if self.options.record is not None:
            self._wait_for(
                executor,
                'the recorder to match every publisher of its topics',
                lambda: self._recorder_matched(node),
            )
        deadline = time.monotonic() + 60.0
        while True:
            called = time.monotonic()
            future = start.call_async(Trigger.Request())
            retry = time.monotonic() + 5.0
            while not future.done() and self._ticks() == 0 and time.monotonic() < retry:
                self._check_alive()
                self._spin(executor, 0.05)
            if future.done() and not future.result().success:
                raise self._fail(f'the plant refused to start: {future.result().message}')
            if future.done() or self._ticks() > 0:
                return called
            if time.monotonic() > deadline:
                raise self._fail('timed out after 60 s waiting for the plant to start')

    def _recorder_matched(self, node) -> bool:
        """Whether the recorder's subscriptions matched every publisher the graph shows on
        them (discovery between two other processes is not done when both endpoints show: a
        run started before it loses the first messages of that topic)."""
        status = self._recorder_status
        if status is None or 'matched' not in status:
            return False
        return all(
            status['matched'].get(topic, 0) >= node.count_publishers(topic)
            for topic in status['received']
        )

    def _all_recorded(self) -> bool:
        if self._recorder_status is None:
            return True
        received = self._recorder_status['received']
        # Real time: the controller answers the newest state only, so its topics may hold
        # fewer messages than ticks (the plant counts those periods as stale): they are all
        # in once their counts have settled (ANSWERS_SETTLED_S). A loaded machine delivers
        # the last commands after the last tick; stopping the controller then would leave
        # commands the plant applied out of the bag (unrecorded_commands_message).
        answers = REALTIME_ANSWER_TOPICS if self.options.realtime else ()
        if answers:
            settled = time.monotonic() - self._answers_changed_at
            published = {received.get(t, 0) for t in answers if t in self._published_topics}
            if settled < ANSWERS_SETTLED_S or (len(published) > 1 and settled < ANSWERS_REPAIR_S):
                return False
        return all(
            received.get(t, self.n_ticks) >= self.n_ticks
            for t in TICK_TOPICS
            if t in self._published_topics and t not in answers
        )

    def _shutdown(self) -> dict | None:
        """Stop the nodes in order; the recorder last (in one process: its own shutdown
        order, :mod:`twin_bringup.composed`). Returns the recorder's counts."""
        recorder_counts = None
        for proc in self.nodes:
            if proc.name != 'recorder_node':
                proc.signal(signal.SIGINT)
        wait_all([p for p in self.nodes if p.name != 'recorder_node'], 10.0)
        for proc in self.nodes:
            proc.stop()
            if proc.name in ('recorder_node', 'composed_node') and self.options.record:
                for line in reversed(proc.tail(5).splitlines()):
                    if line.startswith('{'):
                        recorder_counts = json.loads(line)
                        break
        stop_idle_pollers(self._idle_pollers)
        return recorder_counts


def exit_description(code: int | None) -> str:
    """``exit code 1``, ``SIGSEGV`` (a negative Popen return code)."""
    if code is None:
        return 'still running'
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f'signal {-code}'
    return f'exit code {code}'


def unrecorded_commands_message(record: dict, recorder_counts: dict | None) -> str:
    """Why the bag of a real-time run lacks commands the plant applied ('' if it does not).

    Of the ``ticks - 1`` periods, every one that was neither stale nor safe ran on the
    command of its own tick, each a command of its own; so a bag that records
    ``/effort_command`` holds at least ``ticks - 1 - stale - safe`` of them.
    """
    received = (recorder_counts or {}).get('received', {})
    if record.get('mode') != 'realtime' or '/effort_command' not in received:
        return ''
    applied = (
        int(record.get('ticks', 0))
        - 1
        - int(record.get('stale_periods', 0))
        - int(record.get('safe_periods', 0))
    )
    recorded = int(received['/effort_command'])
    if recorded >= applied:
        return ''
    return (
        f'the bag holds {recorded} /effort_command messages, but the plant ran '
        f'{applied} periods on the command of their own tick: {applied - recorded} '
        'commands were lost between the controller and the recorder'
    )


def degraded_message(
    record: dict,
    n_ticks: int,
    max_fraction: float = DEGRADED_FRACTION,
    steal_s: float | None = None,
) -> str:
    """Why a completed run did not control its plant ('' if it did), from the plant's run
    record. Real time: safe-mode plus late periods, or safe-mode plus stale periods, over
    ``max_fraction`` of the ticks (the second: fewer than 99 % of the periods ran on the
    command of their own tick). Safe: the controller's commands were too old; stale: a
    period ran on an earlier tick's command, the controller answering after its period,
    one more period of delay in the loop; late: the plant's own periods started late, with
    the largest lateness, and ``steal_s``, the CPU time the hypervisor took during the run,
    when there was any. Lockstep: any rejected command (every tick's command is exactly the
    awaited one)."""
    if record.get('mode') == 'realtime':
        safe, late = int(record.get('safe_periods', 0)), int(record.get('late_periods', 0))
        stale = int(record.get('stale_periods', 0))
        bound = max_fraction * n_ticks
        if safe + late > bound or safe + stale > bound:
            causes = []
            if safe:
                causes.append('safe mode: the controller did not keep up')
            if stale and safe + stale > bound:
                causes.append("stale: periods ran on an earlier tick's command")
            if late:
                causes.append(
                    'late: the plant started periods up to '
                    f'{record.get("max_lateness_s", 0) * 1e3:.1f} ms after their deadline'
                    + (
                        f', while the hypervisor took {steal_s:.2f} s of CPU from this '
                        'machine (/proc/stat steal)'
                        if steal_s
                        else ''
                    )
                )
            return (
                f'real-time run degraded: {safe} safe-mode, {late} late and {stale} stale '
                f'periods of {n_ticks} (more than {max_fraction:.0%} safe or late, or safe or '
                'stale); ' + '; '.join(causes)
            )
        return ''
    rejected = int(record.get('rejected_commands', 0))
    if rejected:
        first = record.get('first_rejection', '')
        return (
            f'the plant rejected {rejected} commands in lockstep (a second controller '
            'in the ROS domain, or a broken one)' + (f': {first}' if first else '')
        )
    return ''
