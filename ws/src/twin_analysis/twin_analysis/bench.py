"""Performance of the twin, measured side by side in one run (``twin bench``).

Each function times one layer and returns a dict; :func:`run_bench` collects them into the
table that ``twin bench`` prints and writes as JSON:

* ``plant_rtf`` / ``plant_rtf_accurate``: the flexible plant alone, shipped default
  integrator (Rosenbrock-W, 1 sub-step) / ``config/accurate_plant.yaml`` (RK4, 32
  sub-steps), simulated seconds per wall second;
* ``mujoco_rtf``: MuJoCo stepping the equivalent model (:func:`mjcf_from_plant`) with RK4 at
  the accurate plant's step (RK4 needs at least 29 sub-steps for the printed damping), one
  Python call per control period; ``plant_cost_vs_mujoco`` = default plant cost per period
  / MuJoCo's;
* ``inprocess_rtf`` / ``inprocess_rtf_accurate``: the closed loop of plant, reference and
  controller cores (:func:`twin_bringup.inprocess.run_inprocess`, no DDS), the tick loop
  alone (building the cores is not timed);
* ``graph_rtf`` / ``graph_rtf_recording``: the lockstep node graph at 1 kHz
  (:class:`twin_bringup.launcher.GraphLauncher`, ``--processes one``: the nodes composed in
  one process), without and with the bag recorder; ``graph_rtf_recording_separate``:
  recording, ``--processes separate`` (one OS process per node, plant and controller on
  one CPU: ``--cpu-placement auto``); ``graph_rtf_recording_separate_anywhere`` the same
  with ``--cpu-placement off`` (what the placement gives on this machine); each the median
  of ``graph_repeats`` launches with the spread and the load average;
* ``realtime_late_fraction``, ``realtime_safe_fraction``, ``realtime_stale_fraction``:
  ``twin launch --realtime`` at 1 kHz (one process per node, SCHED_FIFO when permitted;
  :func:`bench_realtime`, the median of ``graph_repeats`` runs with the host's CPU steal
  during each), from the plant's run record: periods that started more than
  ``plant.late_tolerance_s`` after their wall-clock deadline, that ran in the safe mode,
  and whose command was older than the period start (more than one period old when
  applied), each over the periods of the run; ``realtime_late_floor_fraction``: the late
  periods of a bare loop that only sleeps to each deadline, at the plant's priority, just
  before each run (the median): what the machine itself gives any real-time loop;
* ``rclpy_roundtrip_us``: median and p90 of a ping-pong of a ``sensor_msgs/JointState`` (6
  joints) between two processes (:func:`bench_roundtrip`), the floor of one lockstep hop;
* ``dds_wait_us``: what the hot loop's middleware calls cost (:func:`bench_dds_wait`): an
  rclpy wait set with a zero timeout, the CPU time of a wait that times out after 1 ms,
  and a take from an empty subscription, each the median over ``waits`` calls;
* ``fe_modal_s``: the FE modal analysis of the parametric arm, mesh to frequencies, by
  element count (clamped base, 6 modes; ``fe_params.solid.bench_modal``), or ``None`` with
  the reason; ``fe_modal_free_s`` the same free-free with 10 modes (rigid-body modes
  deflated); ``details['fe_modal']`` has the backend, stage times (mesh, assemble, factor,
  iterate) and peak memory of each case;
* ``integrator_study``: error against cost of the integrators and the default the accuracy
  budget picks (:mod:`twin_analysis.integrator_study`; ``--quick``: a reduced study).

Every timed figure is the median of several warm runs (a first, untimed run loads the
compiled kernels) with its spread (``details.*.spread``: min, max, runs). A run shorter than
:data:`MIN_TIMED_S` cannot be resolved against scheduling jitter: it is not turned into a
number but reported in ``errors`` (and ``twin bench`` exits 1), never printed as an
impossible figure. Real-time factors are wall-clock based and noisy on a shared machine;
the CPU-time figures (``rtf_cpu``) less so; ``machine.python_loop_s`` (a fixed Python loop
at the start and the end, :func:`python_loop_s`) tells a slow phase of the host from a slow
change. Nothing here asserts a timing.

Pure except :func:`bench_graph`, :func:`bench_roundtrip` and :func:`bench_dds_wait`, which
import rclpy lazily.
"""

from collections.abc import Callable, Sequence
import math
import os
from pathlib import Path
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from twin_common.atomic_files import write_json_atomic
from twin_description.mjcf import mjcf_from_plant, set_link_inertias

ECHO_PING, ECHO_PONG = '/twin_bench/ping', '/twin_bench/pong'


# -- machine -----------------------------------------------------------------------------
#: Steps of :func:`python_loop_s`, the host's speed as the interpreter sees it.
YARDSTICK_STEPS = 2_000_000


def python_loop_s(steps: int = YARDSTICK_STEPS) -> float:
    """Wall time of a fixed pure-Python loop (``steps`` additions) [s]: a yardstick of the
    host's speed at the moment. On a shared virtual machine it swings more than twofold
    from minute to minute (the 2 M-step loop took 0.16-0.40 s here), and every figure of a
    run swings with it; ``machine.python_loop_s`` has it at the start and the end of a run."""
    start = time.perf_counter()
    total = 0
    for i in range(steps):
        total += i
    return time.perf_counter() - start


def machine() -> dict:
    """``nproc``, CPU model (``/proc/cpuinfo``), load average, Python and platform."""
    model = platform.processor() or 'unknown'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    return {
        'nproc': os.cpu_count(),
        'cpu_model': model,
        'load_average': [round(x, 2) for x in os.getloadavg()],
        'python': platform.python_version(),
        'platform': platform.platform(),
    }


#: Shortest timed span that counts as resolved [s]: perf_counter resolves nanoseconds, but
#: a shared 2-core machine's scheduling jitter is milliseconds.
MIN_TIMED_S = 0.05


class BenchResolutionError(RuntimeError):
    """A timed span is below :data:`MIN_TIMED_S`: the figure would be noise (or impossible)."""


def resolved(layer: str, seconds: float) -> float:
    """``seconds`` if it is at least :data:`MIN_TIMED_S`, else :class:`BenchResolutionError`."""
    if not (math.isfinite(seconds) and seconds >= MIN_TIMED_S):
        raise BenchResolutionError(
            f'{layer}: timed span {seconds:.3g} s is below the resolution {MIN_TIMED_S} s; '
            'run it longer (no figure reported)'
        )
    return seconds


def spread(values: Sequence[float]) -> dict:
    """``median``, ``min``, ``max`` and ``runs`` of repeated measurements."""
    values = [float(v) for v in values]
    return {
        'median': statistics.median(values),
        'min': min(values),
        'max': max(values),
        'runs': len(values),
    }


def _plant(param_files=None, substeps=None):
    from twin_plant.bench import default_param_files
    from twin_plant.plant import FlexibleJointPlant, PlantConfig

    config = PlantConfig.from_files(param_files or default_param_files())
    if substeps is not None:
        config = config.replace(substeps=substeps)
    return FlexibleJointPlant(config)


def _open_loop_torques(plant, n: int) -> np.ndarray:
    """The input of :func:`twin_plant.bench.bench_plant`: G(q0) + 1e-3 sin(2 pi t)."""
    t = np.arange(n) * plant.config.control_period_s
    return plant.equilibrium_torque + 1e-3 * np.sin(2 * np.pi * t)[:, None]


def bench_mujoco(
    seconds: float = 1.0, param_files=None, repeats: int = 3, check_s: float = 0.2
) -> dict:
    """MuJoCo on :func:`mjcf_from_plant`, same input as the plant benchmark (median of
    ``repeats``), RK4 at the accurate plant's step; one ``mj_step(nstep = substeps)`` call
    per control period.

    Also runs both for ``check_s`` from the same start (equilibrium at ``q0``) with a
    torque step ``G(q0) + 0.01 N m`` and reports the largest link-angle difference
    ``max_abs_dq_vs_plant_rad`` (a check that the two models are the same arm).
    """
    import mujoco
    from twin_plant.bench import accurate_param_file, default_param_files

    # MuJoCo's RK4 needs the accurate plant's step (29+ sub-steps for the printed D).
    plant = _plant(param_files or [*default_param_files(), accurate_param_file()])
    cfg = plant.config
    xml = mjcf_from_plant(plant)
    m = mujoco.MjModel.from_xml_string(xml)
    set_link_inertias(m, plant)
    d = mujoco.MjData(m)
    th_adr = [m.jnt_qposadr[m.joint(f'theta_{i}').id] for i in range(1, 7)]
    q_adr = [m.jnt_qposadr[m.joint(f'q_{i}').id] for i in range(1, 7)]

    def reset():
        mujoco.mj_resetData(m, d)
        d.qpos[q_adr] = plant.q
        d.qpos[th_adr] = plant.theta

    n = max(1, round(seconds / cfg.control_period_s))
    torques = _open_loop_torques(plant, n)
    walls, cpus = [], []
    step, substeps = mujoco.mj_step, cfg.substeps
    for _ in range(max(1, repeats)):
        reset()
        start, start_cpu = time.perf_counter(), time.process_time()
        for tau in torques:
            d.ctrl[:] = tau
            step(m, d, substeps)
        walls.append(resolved('mujoco', time.perf_counter() - start))
        cpus.append(time.process_time() - start_cpu)
    best, best_cpu = statistics.median(walls), statistics.median(cpus)
    # Same arm? A torque step from equilibrium, both models, check_s of motion.
    n_check = max(1, round(check_s / cfg.control_period_s))
    tau = plant.equilibrium_torque + 0.01
    plant.reset()
    reset()
    worst = 0.0
    for _ in range(n_check):
        plant.step(tau)
        d.ctrl[:] = tau
        step(m, d, substeps)
        worst = max(worst, float(np.max(np.abs(d.qpos[q_adr] - plant.q))))
    sim = n * cfg.control_period_s
    return {
        'rtf': sim / best,
        'rtf_cpu': sim / best_cpu,
        'spread': spread([sim / w for w in walls]),
        'us_per_period': best / n * 1e6,
        'timestep_s': float(m.opt.timestep),
        'integrator': 'RK4',
        'substeps': substeps,
        'sim_s': sim,
        'check_s': n_check * cfg.control_period_s,
        'max_abs_dq_vs_plant_rad': worst,
        'motion_rad': float(np.max(np.abs(plant.q - cfg.initial_q_rad))),
    }


# -- plant alone --------------------------------------------------------------------------
def bench_plant_layer(
    seconds: float, param_files=None, repeats: int = 3, layer: str = 'plant'
) -> dict:
    """:func:`twin_plant.bench.bench_plant` once untimed (loads the compiled kernels), then
    ``repeats`` timed runs of ``seconds``: the median figures and their spread."""
    from twin_plant.bench import bench_plant

    bench_plant(min(seconds, 0.01), param_files, repeats=1)
    runs = [bench_plant(seconds, param_files, repeats=1) for _ in range(max(1, repeats))]
    for run in runs:
        resolved(layer, run['wall_s_per_sim_s'] * run['sim_s'])
    median = sorted(runs, key=lambda r: r['rtf'])[len(runs) // 2]
    return {
        **median,
        'rtf': statistics.median(r['rtf'] for r in runs),
        'rtf_cpu': statistics.median(r['rtf_cpu'] for r in runs),
        'us_per_period': statistics.median(r['us_per_period'] for r in runs),
        'spread': spread([r['rtf'] for r in runs]),
    }


# -- closed loop in one process ----------------------------------------------------------
def bench_inprocess(
    seconds: float = 1.0, param_files=None, repeats: int = 3, layer: str = 'inprocess'
) -> dict:
    """:func:`~twin_bringup.inprocess.run_inprocess` for ``seconds``: one short untimed run
    (loads the compiled kernels), then ``repeats`` runs timed on their tick loop alone
    (``loop_wall_s``, ``loop_cpu_s``); median ``rtf`` (wall) and ``rtf_cpu`` (this
    process's CPU time, less sensitive to other load) with the spread."""
    from twin_bringup.inprocess import run_inprocess
    from twin_bringup.scenarios import param_files as scenario_files

    files = param_files or scenario_files(None, 'no_load')
    run_inprocess(files, 0.01, disturbance=False)
    walls, cpus = [], []
    for _ in range(max(1, repeats)):
        result = run_inprocess(files, seconds, disturbance=False)
        walls.append(resolved(layer, result.loop_wall_s))
        cpus.append(result.loop_cpu_s)
    n = len(result.t)
    sim = n * float(result.t[1] - result.t[0]) if n > 1 else seconds
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    return {
        'rtf': sim / wall,
        'rtf_cpu': sim / cpu,
        'us_per_tick': wall / n * 1e6,
        'cpu_us_per_tick': cpu / n * 1e6,
        'spread': spread([sim / w for w in walls]),
        'sim_s': sim,
        'scenario': 'no_load',
        'mode': result.mode,
    }


# -- node graph --------------------------------------------------------------------------
def bench_graph(
    seconds: float = 5.0,
    record: bool = False,
    param_files=None,
    processes: str = 'one',
    repeats: int = 1,
    cpu_placement: bool = True,
) -> dict:
    """The lockstep graph (``twin launch --processes one|separate``, ``--cpu-placement
    auto|off``) for ``seconds`` of sim time, ``repeats`` launches: the median of the
    launcher's real-time factors (first tick to the last tick answered, and recorded when
    recording) with their spread and the 1-minute load average before and after."""
    from twin_bringup.launcher import GraphLauncher, LaunchOptions
    from twin_bringup.scenarios import param_files as scenario_files

    files = param_files or scenario_files(None, 'no_load')
    load = [os.getloadavg()[0]]
    runs = []
    for _ in range(max(1, repeats)):
        with tempfile.TemporaryDirectory(prefix='twin-bench-') as tmp:
            bag = Path(tmp) / 'bag' if record else None
            launcher = GraphLauncher(
                LaunchOptions(
                    list(files),
                    duration_s=seconds,
                    record=bag,
                    log_dir=Path(tmp) / 'logs',
                    quiet=True,
                    processes=processes,
                    cpu_placement=cpu_placement,
                )
            )
            result = launcher.run()
            if result.exit_code != 0:
                raise RuntimeError(
                    f'twin bench: the graph failed (code {result.exit_code}): '
                    f'{result.message[-2000:]}'
                )
        runs.append(result)
    load.append(os.getloadavg()[0])
    median = sorted(runs, key=lambda r: r.rtf)[len(runs) // 2]
    return {
        'rtf': statistics.median(r.rtf for r in runs),
        'ticks': median.ticks,
        'sim_s': median.sim_s,
        'wall_s': median.wall_s,
        'recording': record,
        'processes': processes,
        'cpu_placement': cpu_placement,
        'us_per_tick': median.wall_s / max(median.ticks, 1) * 1e6,
        'spread': spread([r.rtf for r in runs]),
        'load_average_1min': load,
    }


def bench_realtime(seconds: float = 5.0, param_files=None, repeats: int = 1) -> dict:
    """``twin launch --realtime`` for ``seconds``, ``repeats`` launches (the real-time
    default layout: one process per node, SCHED_FIFO when permitted): the plant's run
    record as fractions of its periods, the median run's, with every run's late fraction
    and the CPU time the hypervisor took during each (``steal_s``, /proc/stat: while a vCPU
    is stolen no guest thread runs, whatever its priority). A degraded run (exit 4) is a
    measurement too; any other failure raises."""
    from twin_bringup.launcher import EXIT_DEGRADED, GraphLauncher, LaunchOptions
    from twin_bringup.scenarios import param_files as scenario_files

    files = param_files or scenario_files(None, 'no_load')
    runs = []
    for _ in range(max(1, repeats)):
        with tempfile.TemporaryDirectory(prefix='twin-bench-rt-') as tmp:
            launcher = GraphLauncher(
                LaunchOptions(
                    list(files), duration_s=seconds, realtime=True, log_dir=Path(tmp), quiet=True
                )
            )
            floor = _floor_run(launcher.n_ticks, launcher.period_s, launcher.late_tolerance_s)
            result = launcher.run()
        record = result.plant or {}
        if result.exit_code not in (0, EXIT_DEGRADED) or not record.get('ticks'):
            raise RuntimeError(
                f'twin bench: the real-time graph failed (code {result.exit_code}): '
                f'{result.message[-2000:]}'
            )
        ticks = int(record['ticks'])
        runs.append(
            {
                'late_fraction': record['late_periods'] / ticks,
                'safe_fraction': record['safe_periods'] / ticks,
                'stale_fraction': record['stale_periods'] / ticks,
                'max_lateness_ms': record['max_lateness_s'] * 1e3,
                'late_ticks': [(int(k), float(late_s) * 1e3) for k, late_s in record['late']],
                'scheduling': record['scheduling'],
                'ticks': ticks,
                'exit_code': result.exit_code,
                'rtf': result.rtf,
                'steal_s': result.steal_s,
                'floor_late_fraction': len(floor) / launcher.n_ticks,
            }
        )
    median = sorted(runs, key=lambda r: r['late_fraction'] + r['safe_fraction'])[len(runs) // 2]
    floors = [r['floor_late_fraction'] for r in runs]
    return {
        **median,
        'floor_late_fraction': statistics.median(floors),
        'floor_late_fractions': floors,
        'late_fractions': [r['late_fraction'] for r in runs],
        'safe_fractions': [r['safe_fraction'] for r in runs],
        'stale_fractions': [r['stale_fraction'] for r in runs],
        'steal_s_per_run': [r['steal_s'] for r in runs],
        'late_ticks_per_run': [r['late_ticks'] for r in runs],
    }


def _floor_run(periods: int, period_s: float, tolerance_s: float) -> list[tuple[int, int]]:
    """The late periods of a bare loop (:func:`twin_common.realtime.bare_loop_lateness`) of
    the twin's period and tolerance, at the plant's SCHED_FIFO priority when permitted and
    beside the launcher's idle pollers on a virtual machine, as a real-time launch runs: the
    lateness this machine gives any loop, measured just before the twin's run."""
    from twin_bringup.processes import start_idle_pollers, stop_idle_pollers
    from twin_common.realtime import (
        DEFAULT_PRIORITY,
        bare_loop_lateness,
        fifo_while,
        on_virtual_machine,
    )

    pollers = start_idle_pollers(sorted(os.sched_getaffinity(0))) if on_virtual_machine() else []
    try:
        with fifo_while(DEFAULT_PRIORITY):
            return bare_loop_lateness(periods, round(period_s * 1e9), round(tolerance_s * 1e9))
    finally:
        stop_idle_pollers(pollers)


def _late_ticks(run: dict, shown: int = 8) -> str:
    """``tick 1 (12.1 ms), tick 833 (9.0 ms), ...``: where the late periods of a run were."""
    ticks = run['late_ticks']
    if not ticks:
        return 'no tick'
    text = ', '.join(f'tick {k} ({ms:.1f} ms)' for k, ms in ticks[:shown])
    return text + (f' and {len(ticks) - shown} more' if len(ticks) > shown else '')


# -- rclpy round trip --------------------------------------------------------------------
def _echo_main(count_limit_s: float = 120.0) -> int:
    """The echo side of :func:`bench_roundtrip`: republish every ping as a pong."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node('twin_bench_echo')
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pong = node.create_publisher(JointState, ECHO_PONG, qos)
    node.create_subscription(JointState, ECHO_PING, pong.publish, qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + count_limit_s
    try:
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def bench_roundtrip(count: int = 2000, warmup: int = 100, timeout_s: float = 60.0) -> dict:
    """Ping-pong of a ``sensor_msgs/JointState`` (6 positions, velocities, efforts) with an
    echo in another process (``python -m twin_analysis.bench --echo``), both spinning a
    ``SingleThreadedExecutor`` as the nodes do; reliable QoS, in a ROS domain held for it
    (a free one, or the pinned ``ROS_DOMAIN_ID``: :mod:`twin_bringup.domains`).

    Returns
    -------
    dict
        ``median_us``, ``p90_us``, ``min_us``, ``count``.
    """
    from twin_bringup.domains import hold_domain, pinned_domain

    with hold_domain(pinned_domain(), 'twin bench round trip') as domain:
        return _roundtrip(domain, count, warmup, timeout_s)


def _roundtrip(domain: int, count: int, warmup: int, timeout_s: float) -> dict:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from twin_bringup.processes import die_with_parent
    from twin_common.dds import dds_env

    echo = subprocess.Popen(
        [sys.executable, '-m', 'twin_analysis.bench', '--echo'],
        env=dds_env(None, domain),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        preexec_fn=die_with_parent(),
    )
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('twin_bench_ping', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    got = []
    node.create_subscription(
        JointState, ECHO_PONG, lambda _m: got.append(time.perf_counter()), qos
    )
    ping = node.create_publisher(JointState, ECHO_PING, qos)
    msg = JointState(
        name=[f'joint{i}' for i in range(1, 7)],
        position=[0.1] * 6,
        velocity=[0.2] * 6,
        effort=[0.3] * 6,
    )
    samples = []
    try:
        deadline = time.monotonic() + timeout_s
        while (
            ping.get_subscription_count() < 1
            or node.count_publishers(ECHO_PONG) < 1
            or not node.get_subscriptions_info_by_topic(ECHO_PONG)
        ):
            if echo.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    'twin bench: the echo process did not come up: '
                    + echo.stderr.read().decode()[-1000:]
                )
            executor.spin_once(timeout_sec=0.05)
        time.sleep(0.2)  # let the pong subscription match on the echo's side too
        for i in range(warmup + count):
            got.clear()
            sent = time.perf_counter()
            ping.publish(msg)
            while not got:
                if time.monotonic() > deadline:
                    raise RuntimeError(f'twin bench: no pong after {i} round trips')
                executor.spin_once(timeout_sec=0.5)
            if i >= warmup:
                samples.append((got[0] - sent) * 1e6)
    finally:
        echo.terminate()
        try:
            echo.wait(timeout=10)
        except subprocess.TimeoutExpired:
            echo.kill()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    samples.sort()
    return {
        'median_us': statistics.median(samples),
        'p90_us': samples[min(len(samples) - 1, int(0.9 * len(samples)))],
        'min_us': samples[0],
        'count': len(samples),
    }


def bench_dds_wait(count: int = 1000) -> dict:
    """The middleware calls of :func:`twin_common.ros.spin.spin_hot`, timed on a node of
    their own with two raw ``sensor_msgs/JointState`` subscriptions (tick QoS) on which
    nothing is published, in a held ROS domain: a wait set rebuilt and waited on with a zero
    timeout (wall time), a wait that times out after 1 ms (the thread's CPU time: what a
    blocking wait costs besides the waiting), and a take from an empty subscription.

    Returns
    -------
    dict
        ``wait_zero_us``, ``wait_1ms_cpu_us``, ``take_empty_us`` (medians over batches of
        ``count`` calls; the 1 ms wait ``count // 10`` times), ``count``.
    """
    from twin_bringup.domains import hold_domain, pinned_domain

    with hold_domain(pinned_domain(), 'twin bench dds wait') as domain:
        return _dds_wait(domain, max(count, 50))


def _dds_wait(domain: int, count: int) -> dict:
    import rclpy
    from rclpy.context import Context
    from sensor_msgs.msg import JointState
    from twin_common.ros.qos import topic_qos
    from twin_common.ros.spin import wait_on, wait_set_for

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('twin_bench_wait', context=context)
    try:
        subs = [
            node.create_subscription(
                JointState,
                f'/twin_bench_wait_{i}',
                lambda _m: None,
                topic_qos('/joint_states'),
                raw=True,
            )
            for i in range(2)
        ]
        wait_set = wait_set_for(context, subs)

        def wait(timeout_ns: int) -> Callable[[], None]:
            return lambda: wait_on(wait_set, subs, timeout_ns)

        def take() -> None:
            for sub in subs:
                with sub.handle:
                    sub.handle.take_message(sub.msg_type, sub.raw)

        def timed(call, n: int, clock=time.perf_counter_ns) -> float:
            start = clock()
            for _ in range(n):
                call()
            return (clock() - start) / n / 1e3

        wait(0)()
        zero = [timed(wait(0), count) for _ in range(3)]
        blocking = [
            timed(wait(1_000_000), max(count // 10, 5), time.thread_time_ns) for _ in range(3)
        ]
        empty = [timed(take, count) / len(subs) for _ in range(3)]
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return {
        'wait_zero_us': statistics.median(zero),
        'wait_1ms_cpu_us': statistics.median(blocking),
        'take_empty_us': statistics.median(empty),
        'count': count,
    }


# -- FE ----------------------------------------------------------------------------------
def bench_fe(
    n_elements_targets: Sequence[int],
    free_targets: Sequence[int] = (),
    solver: str = 'auto',
    say: Callable[[str], None] | None = None,
) -> tuple[dict | None, str]:
    """The parametric arm's modal solve, mesh to frequencies (``fe_params.solid.bench_modal``):
    clamped at the base with 6 modes at ``n_elements_targets``, free-free (rigid-body modes
    deflated) with 10 modes at ``free_targets``; ``(None, reason)`` when FE is missing."""
    try:
        from fe_params.solid import bench_modal
    except ImportError as exc:
        return None, f'fe_params.solid not available ({exc})'
    clamped = bench_modal(list(n_elements_targets), 6, solver=solver, log=say)
    free = bench_modal(list(free_targets), 10, solver=solver, free=True, log=say)
    return {'clamped': clamped, 'free': free}, ''


# -- the table ---------------------------------------------------------------------------
# Simulated seconds per timed run: long enough to resolve (MIN_TIMED_S) on a host twice as
# fast as the fastest seen (plant 110x, in-process loop 50x real time: 2 s of the in-process
# loop took 0.041 s on 2026-12-21, below the resolution).
FULL = {
    'plant_s': 30.0,
    'accurate_s': 1.0,
    'mujoco_s': 1.0,
    'inprocess_s': 10.0,
    'graph_s': 5.0,
    'graph_repeats': 3,
    'realtime_s': 5.0,
    'roundtrips': 2000,
    'waits': 2000,
    'fe_targets': (12_000, 50_000, 100_000),
    'fe_free_targets': (100_000,),
    'repeats': 5,
}
QUICK = {
    'plant_s': 20.0,
    'accurate_s': 0.3,
    'mujoco_s': 0.3,
    'inprocess_s': 8.0,
    'graph_s': 0.5,
    'graph_repeats': 1,
    'realtime_s': 0.5,
    'roundtrips': 100,
    'waits': 200,
    'fe_targets': (2000,),
    'fe_free_targets': (2000,),
    'repeats': 3,
}
#: ``--quick``: one method on one short closed-loop run (a smoke run of the study).
QUICK_STUDY = {
    'methods': (('rosenbrock_w', 1),),
    'free_s': 0.05,
    'closed_s': 0.2,
    'runs': (('no_load', 'regression'),),
}


def _attempt(name: str, notes: dict, errors: list, func: Callable[[], dict], say) -> dict | None:
    say(f'[twin bench] {name} ...')
    try:
        return func()
    except BenchResolutionError as exc:  # loud: reported as an error, never as a figure
        errors.append(str(exc))
        notes[name] = f'ERROR: {exc}'
        say(f'[twin bench] ERROR {exc}')
        return None
    except Exception as exc:  # a failed layer is reported in the table, not fatal
        notes[name] = f'{type(exc).__name__}: {" ".join(str(exc).split())[:3000]}'
        say(f'[twin bench] {name}: failed: {notes[name]}')
        return None


def _accurate_files() -> list[Path]:
    from twin_bringup.scenarios import param_files as scenario_files
    from twin_plant.bench import accurate_param_file

    return scenario_files(None, 'no_load', [accurate_param_file()])


def run_bench(
    quick: bool = False,
    say: Callable[[str], None] = lambda _s: None,
    params: dict | None = None,
    fe_solver: str = 'auto',
) -> dict:
    """Every layer in one run; keys as the module docstring, plus ``details`` (every
    layer's figures with their spread), ``notes`` (reasons for ``None`` values), ``errors``
    (measurements below their resolution) and ``machine``. ``params`` overrides
    :data:`FULL` / :data:`QUICK`."""
    from twin_plant.bench import accurate_param_file, default_param_files

    from twin_analysis.integrator_study import run_study

    p = params or (QUICK if quick else FULL)
    loop_at_start = python_loop_s()
    notes: dict[str, str] = {}
    errors: list[str] = []
    repeats = p['repeats']

    def attempt(name, func):
        return _attempt(name, notes, errors, func, say)

    plant = attempt('plant', lambda: bench_plant_layer(p['plant_s'], repeats=repeats))
    plant_accurate = attempt(
        'plant_accurate',
        lambda: bench_plant_layer(
            p['accurate_s'],
            [*default_param_files(), accurate_param_file()],
            repeats=repeats,
            layer='plant_accurate',
        ),
    )
    mujoco = attempt(
        'mujoco',
        lambda: bench_mujoco(p['mujoco_s'], repeats=repeats, check_s=0.02 if quick else 0.2),
    )
    inprocess = attempt('inprocess', lambda: bench_inprocess(p['inprocess_s'], repeats=repeats))
    inprocess_accurate = attempt(
        'inprocess_accurate',
        lambda: bench_inprocess(
            p['accurate_s'],
            _accurate_files(),
            repeats=1 if quick else 2,
            layer='inprocess_accurate',
        ),
    )
    graph_repeats = p.get('graph_repeats', 1)
    graph = attempt(
        'graph', lambda: bench_graph(p['graph_s'], record=False, repeats=graph_repeats)
    )
    graph_rec = attempt(
        'graph_recording',
        lambda: bench_graph(p['graph_s'], record=True, repeats=graph_repeats),
    )
    graph_rec_separate = attempt(
        'graph_recording_separate',
        lambda: bench_graph(
            p['graph_s'], record=True, processes='separate', repeats=graph_repeats
        ),
    )
    graph_rec_anywhere = attempt(
        'graph_recording_separate_anywhere',
        lambda: bench_graph(
            p['graph_s'],
            record=True,
            processes='separate',
            repeats=graph_repeats,
            cpu_placement=False,
        ),
    )
    realtime = attempt('realtime', lambda: bench_realtime(p['realtime_s'], repeats=graph_repeats))
    roundtrip = attempt(
        'rclpy_roundtrip', lambda: bench_roundtrip(p['roundtrips'], warmup=20 if quick else 100)
    )
    dds_wait = attempt('dds_wait', lambda: bench_dds_wait(p['waits']))
    study = attempt(
        'integrator_study', lambda: run_study(say=say, **(QUICK_STUDY if quick else {}))
    )
    fe, fe_notes = run_fe(p['fe_targets'], p['fe_free_targets'], fe_solver, say)
    notes.update(fe_notes)

    def get(d, key):
        return None if d is None else d[key]

    return {
        'plant_rtf': get(plant, 'rtf'),
        'plant_rtf_accurate': get(plant_accurate, 'rtf'),
        'mujoco_rtf': get(mujoco, 'rtf'),
        'plant_us_per_period': get(plant, 'us_per_period'),
        'mujoco_us_per_period': get(mujoco, 'us_per_period'),
        'plant_cost_vs_mujoco': None
        if plant is None or mujoco is None
        else plant['us_per_period'] / mujoco['us_per_period'],
        'inprocess_rtf': get(inprocess, 'rtf'),
        'inprocess_rtf_accurate': get(inprocess_accurate, 'rtf'),
        'graph_rtf': get(graph, 'rtf'),
        'graph_rtf_recording': get(graph_rec, 'rtf'),
        'graph_rtf_recording_separate': get(graph_rec_separate, 'rtf'),
        'graph_rtf_recording_separate_anywhere': get(graph_rec_anywhere, 'rtf'),
        'realtime_late_fraction': get(realtime, 'late_fraction'),
        'realtime_safe_fraction': get(realtime, 'safe_fraction'),
        'realtime_stale_fraction': get(realtime, 'stale_fraction'),
        'realtime_late_floor_fraction': get(realtime, 'floor_late_fraction'),
        'rclpy_roundtrip_us': None
        if roundtrip is None
        else {'median': roundtrip['median_us'], 'p90': roundtrip['p90_us']},
        'dds_wait_us': None
        if dds_wait is None
        else {k: dds_wait[k] for k in ('wait_zero_us', 'wait_1ms_cpu_us', 'take_empty_us')},
        'fe_modal_s': _fe_seconds(fe, 'clamped'),
        'fe_modal_free_s': _fe_seconds(fe, 'free'),
        'integrator_study': study,
        'quick': quick,
        'details': {
            'plant': plant,
            'plant_accurate': plant_accurate,
            'mujoco': mujoco,
            'inprocess': inprocess,
            'inprocess_accurate': inprocess_accurate,
            'graph': graph,
            'graph_recording': graph_rec,
            'graph_recording_separate': graph_rec_separate,
            'graph_recording_separate_anywhere': graph_rec_anywhere,
            'realtime': realtime,
            'rclpy_roundtrip': roundtrip,
            'dds_wait': dds_wait,
            'fe_modal': fe,
        },
        'notes': notes,
        'errors': errors,
        'machine': {
            **machine(),
            'python_loop_s': {'start': loop_at_start, 'end': python_loop_s()},
        },
    }


def run_fe(
    targets: Sequence[int],
    free_targets: Sequence[int] = (),
    solver: str = 'auto',
    say: Callable[[str], None] = lambda _s: None,
) -> tuple[dict | None, dict]:
    """``bench_fe`` with a failure turned into a note: ``(fe or None, notes)``."""
    say('[twin bench] fe_modal ...')
    try:
        fe, reason = bench_fe(targets, free_targets, solver, say)
    except Exception as exc:  # a failed layer is reported in the table, not fatal
        fe, reason = None, f'{type(exc).__name__}: {" ".join(str(exc).split())[:3000]}'
    return fe, ({} if fe is not None else {'fe_modal': reason})


def _fe_seconds(fe: dict | None, boundary: str) -> dict | None:
    """``{n_elements: mesh-to-frequencies seconds}`` of one boundary condition."""
    if fe is None or not fe[boundary]:
        return None
    return {str(row['n_elements']): float(row['total_s']) for row in fe[boundary]}


def fe_rows(fe: dict | None, notes: dict) -> list[tuple[str, str, str]]:
    """Table rows of the FE benchmark: one per case, with backend and stage times."""
    if fe is None:
        return [('FE modal, mesh to frequencies [s]', 'null', notes.get('fe_modal', ''))]
    rows = []
    for boundary in ('clamped', 'free'):
        for row in fe[boundary]:
            st = row['stages_s']
            rows.append(
                (
                    f'FE modal {row["n_elements"]} tets, {boundary}, {row["n_modes"]} modes [s]',
                    f'{row["total_s"]:.1f}',
                    f'{row["solver"]}, {row["n_dofs"]} DOFs; mesh {st["mesh"]:.1f}, '
                    f'assemble {st["assemble"]:.1f}, factor {st["factor"]:.1f} (analysis '
                    f'{row.get("analysis_s", 0.0):.1f} beside the assembly), iterate '
                    f'{st["iterate"]:.1f} s; CPU {row["cpu_s"]:.0f} s; peak RSS '
                    f'{row["peak_rss_gb"]:.1f} GB; load '
                    f'{row.get("load_average_start", row["load_average"])[0]:.1f} → '
                    f'{row["load_average"][0]:.1f}',
                )
            )
    return rows


def format_fe_table(fe: dict | None, notes: dict, machine_info: dict) -> str:
    """The table of ``twin bench --fe-only``."""
    return _table(fe_rows(fe, notes), machine_info)


def _table(rows: list[tuple[str, str, str]], m: dict, errors: Sequence[str] = ()) -> str:
    width = max(len(r[0]) for r in rows)
    lines = [f'{"quantity":<{width}}  {"value":>8}  notes', f'{"-" * width}  {"-" * 8}  -----']
    lines += [f'{a:<{width}}  {b:>8}  {c}' for a, b, c in rows]
    loop = m.get('python_loop_s')
    lines.append(
        f'(real-time factors = sim s / wall s, medians; {m["nproc"]} CPUs, '
        f'{m["cpu_model"]}, load average {m["load_average"]}'
        + (
            f'; host speed: a {YARDSTICK_STEPS // 1_000_000} M-step Python loop took '
            f'{loop["start"]:.2f} s at the start, {loop["end"]:.2f} s at the end'
            if loop
            else ''
        )
        + ')'
    )
    lines += [f'ERROR: {error}' for error in errors]
    return '\n'.join(lines)


def _range(layer: dict | None) -> str:
    if not layer or 'spread' not in layer:
        return ''
    sp = layer['spread']
    return f' [{sp["min"]:.2f}-{sp["max"]:.2f} over {sp["runs"]} runs]'


def format_table(result: dict) -> str:
    """The table ``twin bench`` prints (medians; the range over the runs in brackets)."""
    d, notes = result['details'], result['notes']

    def num(x, fmt='{:.2f}'):
        return 'null' if x is None else fmt.format(x)

    rows = []
    for key, name, label in (
        ('plant', 'plant_rtf', 'plant alone (default integrator)'),
        ('plant_accurate', 'plant_rtf_accurate', 'plant alone (accurate RK4)'),
    ):
        pl = d[key]
        rows.append(
            (
                label,
                num(result[name]),
                notes.get(key)
                or f'{pl["integrator"]}, {pl["substeps"]} sub-steps of '
                f'{pl["substep_s"] * 1e6:.4g} us, {pl["us_per_period"]:.0f} us/period, '
                f'CPU RTF {pl["rtf_cpu"]:.2f}{_range(pl)}',
            )
        )
    mj = d['mujoco']
    rows.append(
        (
            'MuJoCo, equivalent MJCF (RK4)',
            num(result['mujoco_rtf']),
            notes.get('mujoco')
            or f'{mj["substeps"]} sub-steps, '
            f'{mj["us_per_period"]:.0f} us/period, CPU RTF {mj["rtf_cpu"]:.2f}; '
            f'max |q_mj - q_plant| = {mj["max_abs_dq_vs_plant_rad"]:.2g} rad over '
            f'{mj["check_s"]:g} s (motion {mj["motion_rad"]:.2g} rad){_range(mj)}',
        )
    )
    rows.append(
        (
            '  default plant cost / MuJoCo cost',
            num(result['plant_cost_vs_mujoco']),
            'per control period',
        )
    )
    for key, name, label in (
        ('inprocess', 'inprocess_rtf', 'in-process closed loop (no DDS)'),
        ('inprocess_accurate', 'inprocess_rtf_accurate', 'in-process closed loop, accurate RK4'),
    ):
        ip = d[key]
        rows.append(
            (
                label,
                num(result[name]),
                notes.get(key)
                or f'{ip["us_per_tick"]:.0f} us/tick, CPU RTF {ip["rtf_cpu"]:.2f}, '
                f'{ip["scenario"]}, {ip["mode"]}{_range(ip)}',
            )
        )
    for key, name, label in (
        ('graph', 'graph_rtf', 'lockstep graph, 1 kHz, one process'),
        (
            'graph_recording',
            'graph_rtf_recording',
            'lockstep graph, 1 kHz, recording, one process',
        ),
        (
            'graph_recording_separate',
            'graph_rtf_recording_separate',
            'lockstep graph, recording, separate processes',
        ),
        (
            'graph_recording_separate_anywhere',
            'graph_rtf_recording_separate_anywhere',
            '  the same, no CPU placement',
        ),
    ):
        g = d[key]
        rows.append(
            (
                label,
                num(result[name]),
                notes.get(key)
                or f'{g["ticks"]} ticks in {g["wall_s"]:.2f} s, {g["us_per_tick"]:.0f} us/tick, '
                f'load {g["load_average_1min"][0]:.1f}-{g["load_average_1min"][1]:.1f}'
                f'{_range(g)}',
            )
        )
    rt_run = d.get('realtime')
    for key, label, kind in (
        ('realtime_late_fraction', 'real time 1 kHz: late periods', 'late'),
        ('realtime_safe_fraction', 'real time 1 kHz: safe-mode periods', 'safe'),
        ('realtime_stale_fraction', 'real time 1 kHz: commands > 1 period old', 'stale'),
    ):
        rows.append(
            (
                label,
                num(result.get(key), '{:.4f}'),
                notes.get('realtime')
                or f'fraction of {rt_run["ticks"]} periods, median of '
                f'{len(rt_run["late_fractions"])} runs ({kind} in each: '
                + ', '.join(f'{f:.4f}' for f in rt_run[f'{kind}_fractions'])
                + f'); largest lateness {rt_run["max_lateness_ms"]:.2f} ms, '
                f'{rt_run["scheduling"]}, exit {rt_run["exit_code"]}; host steal '
                + ', '.join('n/a' if x is None else f'{x:.2f}' for x in rt_run['steal_s_per_run'])
                + ' s'
                + (f'; the median run late at {_late_ticks(rt_run)}' if kind == 'late' else ''),
            )
        )
    rows.append(
        (
            'real time 1 kHz: late periods of a bare loop',
            num(result.get('realtime_late_floor_fraction'), '{:.4f}'),
            notes.get('realtime')
            or "this machine's floor: a loop that only sleeps to each deadline, at the "
            'same priority, before each run ('
            + ', '.join(f'{f:.4f}' for f in rt_run['floor_late_fractions'])
            + ')',
        )
    )
    rt = result['rclpy_roundtrip_us']
    rows.append(
        (
            'rclpy round trip, 2 processes [us]',
            'null' if rt is None else f'{rt["median"]:.0f}',
            notes.get('rclpy_roundtrip')
            or f'median; p90 {rt["p90"]:.0f} us, {d["rclpy_roundtrip"]["count"]} pings',
        )
    )
    waits = result['dds_wait_us']
    rows.append(
        (
            'rclpy wait set, zero timeout [us]',
            'null' if waits is None else f'{waits["wait_zero_us"]:.1f}',
            notes.get('dds_wait')
            or f'a 1 ms wait: {waits["wait_1ms_cpu_us"]:.1f} us of CPU; a take from an empty '
            f'subscription {waits["take_empty_us"]:.1f} us (median of 3 x '
            f'{d["dds_wait"]["count"]} calls)',
        )
    )
    study = result['integrator_study']
    rows.append(
        (
            'integrator study: default by budget',
            'null' if study is None else str(study['default']),
            notes.get('integrator_study')
            or f'{len(study["methods"])} methods, {len(study["runs"])} closed-loop runs of '
            f'{study["closed_s"]:g} s; strict budget: {study["default_strict"]}',
        )
    )
    rows += fe_rows(d['fe_modal'], notes)
    return _table(rows, result['machine'], result.get('errors', ()))


def write_json(result: dict, path: Path) -> None:
    write_json_atomic(path, result, indent=2, default=float)


if __name__ == '__main__':
    if sys.argv[1:] == ['--echo']:
        raise SystemExit(_echo_main())
    raise SystemExit('usage: python -m twin_analysis.bench --echo (the echo of twin bench)')
