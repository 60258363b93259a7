"""``twin launch | record | replay | info | disturb``: the node graph and its bags."""

import json
import math
from pathlib import Path
import signal
import subprocess
import sys

from twin_bringup.bag import bag_info, format_info

from twin_analysis.robot_args import add_robot_arguments, robot_from_args

CONTROLLER_MODES = ('conventional', 'regression')
STORAGES = ('mcap', 'sqlite3')


def add_parser(subparsers) -> None:
    launch = subparsers.add_parser(
        'launch',
        help='run the node graph (plant, reference, controller, recorder), lockstep or in '
        'real time',
    )
    launch.add_argument(
        '--params',
        default=None,
        help='structural params file or set name '
        '(paper_as_printed | paper_self_consistent; default paper_as_printed)',
    )
    launch.add_argument(
        '--scenario',
        default='no_load',
        help='no_load | payload | disturbance, or a scenario .yaml file',
    )
    launch.add_argument(
        '--controller',
        choices=CONTROLLER_MODES,
        default=None,
        help="controller mode (default: the params files')",
    )
    launch.add_argument(
        '--duration',
        type=float,
        default=None,
        metavar='S',
        help="sim seconds (default: the scenario's launch.duration_s)",
    )
    launch.add_argument(
        '--record',
        type=Path,
        default=None,
        metavar='BAG',
        help='record every graph topic to this bag directory',
    )
    launch.add_argument('--storage', choices=STORAGES, default='mcap')
    launch.add_argument(
        '--realtime', action='store_true', help='free-running real-time plant instead of lockstep'
    )
    launch.add_argument(
        '--idle-poll',
        choices=('auto', 'on', 'off'),
        default='auto',
        help='real time: a lowest-priority busy loop on each CPU while the graph runs, so no '
        'vCPU halts and wakes late (auto: on a virtual machine)',
    )
    launch.add_argument(
        '--cpu-placement',
        choices=('auto', 'off'),
        default='auto',
        help='lockstep with one process per node: plant and controller share one CPU, the '
        'other nodes run on the others (auto; off: anywhere)',
    )
    launch.add_argument(
        '--processes',
        choices=('one', 'separate'),
        default=None,
        help='one: plant, reference, controller and recorder as separate nodes composed in '
        'one process, messages between them in-process (the default in lockstep: the '
        'faster); separate: one OS process per node (the default in real time)',
    )
    launch.add_argument(
        '--param-file',
        dest='extra',
        action='append',
        type=Path,
        default=[],
        help='an extra params file applied last (repeatable)',
    )
    add_robot_arguments(launch)
    launch.add_argument(
        '--controller-node',
        default=None,
        metavar='EXECUTABLE',
        help='run this node in place of the built-in controller (any node '
        'honouring docs/CONTRACTS.md, e.g. pd_gravity_node of twin_examples)',
    )
    launch.add_argument(
        '--foxglove',
        nargs='?',
        type=int,
        const=8765,
        default=None,
        metavar='PORT',
        help='serve the run to Foxglove on ws://127.0.0.1:PORT (default 8765)',
    )
    _domain_argument(
        launch,
        'run in this ROS domain (default: ROS_DOMAIN_ID if set, else a '
        'free one, held for the run); refused if another graph runs there',
    )
    launch.set_defaults(func=_launch)

    record = subparsers.add_parser('record', help='record topics of a running graph')
    record.add_argument('bag', type=Path)
    record.add_argument('--storage', choices=STORAGES, default='mcap')
    record.add_argument('topics', nargs='*', help='topics (default: every graph topic)')
    _domain_argument(record, JOIN_HELP)
    record.set_defaults(func=_record)

    replay = subparsers.add_parser('replay', help='republish a bag with its recorded timing')
    replay.add_argument('bag', type=Path)
    replay.add_argument('--rate', type=float, default=1.0)
    replay.add_argument('--loop', action='store_true')
    replay.add_argument(
        '--wait-subscribers',
        type=int,
        default=0,
        metavar='N',
        help='wait (up to 30 s) for N matched subscriptions, summed over the topics',
    )
    replay.set_defaults(func=_replay)

    info = subparsers.add_parser('info', help='topics, types, counts and duration of a bag')
    info.add_argument('bag', type=Path)
    info.add_argument('--json', action='store_true', help='machine-readable output')
    info.set_defaults(func=_info)

    disturb = subparsers.add_parser('disturb', help="call the plant's disturbance service")
    disturb.add_argument('--joint', type=int, default=None, help='joint 1..6')
    disturb.add_argument('--torque', type=float, default=None, metavar='NM')
    disturb.add_argument(
        '--at', type=float, default=None, metavar='T', help='sim time it starts [s] (default: now)'
    )
    disturb.add_argument(
        '--duration', type=float, default=None, metavar='D', help='[s] (default: until cleared)'
    )
    disturb.add_argument('--clear', action='store_true', help='remove the disturbance')
    disturb.add_argument('--timeout', type=float, default=10.0)
    _domain_argument(disturb, JOIN_HELP)
    disturb.set_defaults(func=_disturb)


JOIN_HELP = (
    "the running graph's ROS domain (default: ROS_DOMAIN_ID if set, else the only "
    'graph twin launch runs on this machine)'
)


def _domain_argument(parser, text: str) -> None:
    parser.add_argument('--domain', type=int, default=None, metavar='ID', help=text)


def join_graph(args, tool: str) -> int:
    """Point this process's ROS domain at the graph a tool joins; says which it took."""
    import os

    from twin_bringup.domains import graph_domain

    domain, how = graph_domain(args.domain)
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    print(f'[twin {tool}] ROS domain {domain} ({how})', file=sys.stderr, flush=True)
    return domain


def _foxglove_starter(args, bridges: list):
    """``--foxglove``: the bridge, started in the run's ROS domain once the launcher holds
    it (``LaunchOptions.on_domain``)."""
    if args.foxglove is None:
        return None

    def start(domain: int) -> None:
        bridges.append(_start_bridge(args.foxglove, domain))

    return start


def _launch(args) -> int:
    from twin_bringup.launcher import GraphLauncher, LaunchOptions
    from twin_bringup.scenarios import param_files

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ValueError(f'--duration: expected > 0, found {args.duration}')
    files = param_files(args.params, args.scenario, args.extra, robot_from_args(args))
    bridges: list = []
    launcher = GraphLauncher(
        LaunchOptions(
            files,
            args.controller,
            args.duration,
            args.record,
            args.storage,
            args.realtime,
            controller_node=args.controller_node,
            domain=args.domain,
            on_domain=_foxglove_starter(args, bridges),
            processes=args.processes,
            idle_poll={'auto': None, 'on': True, 'off': False}[args.idle_poll],
            cpu_placement=args.cpu_placement == 'auto',
        )
    )
    try:
        result = launcher.run()
    finally:
        for bridge in bridges:
            bridge.send_signal(signal.SIGINT)
            try:
                bridge.wait(10)
            except subprocess.TimeoutExpired:
                bridge.kill()
    if result.exit_code == 0:
        print(
            f'[twin launch] done: {result.ticks} ticks, {result.sim_s:.3f} s sim in '
            f'{result.wall_s:.2f} s wall (real-time factor {result.rtf:.2f})',
            file=sys.stderr,
        )
    else:
        print(f'[twin launch] failed: {result.message}', file=sys.stderr)
    if result.recorder is not None:
        print(f'[twin launch] recorder: {json.dumps(result.recorder)}', file=sys.stderr)
    return result.exit_code


def _start_bridge(port: int, domain: int):
    """``twin foxglove`` as a child process beside the graph, in its ROS domain (a bridge in
    the launcher's own process stalled the lockstep graph at tick 1: two rclpy contexts, one
    GIL); it dies with the launcher like the nodes."""
    import socket
    import time

    from twin_bringup.processes import die_with_parent
    from twin_common.dds import dds_env

    if not 1 <= port <= 65535:
        raise ValueError(f'--foxglove: expected a port 1..65535, found {port}')
    bridge = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'twin_analysis.cli',
            'foxglove',
            '--port',
            str(port),
            '--domain',
            str(domain),
        ],
        env=dds_env(None, domain),
        start_new_session=True,
        preexec_fn=die_with_parent(),
    )
    deadline = time.monotonic() + 60
    while bridge.poll() is None and time.monotonic() < deadline:
        with socket.socket() as probe:
            if probe.connect_ex(('127.0.0.1', port)) == 0:
                print(f'[twin launch] Foxglove: ws://127.0.0.1:{port}/', file=sys.stderr)
                return bridge
        time.sleep(0.2)
    bridge.kill()
    raise ValueError(f'--foxglove {port}: the bridge did not start (port in use?)')


def _record(args) -> int:
    from twin_bringup import recorder_node
    from twin_common.output_paths import writable_parent

    if args.bag.exists():
        raise ValueError(f'bag {args.bag}: exists already, not overwriting')
    writable_parent(args.bag, 'BAG')
    join_graph(args, 'record')
    argv = ['recorder_node', str(args.bag), '--storage', args.storage, *args.topics]
    recorder_node.main(argv)
    return 0


def _ros():
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    return rclpy, context, executor


def _replay(args) -> int:
    from twin_bringup import replay_node

    argv = ['replay_node', str(args.bag), '--rate', repr(args.rate)]
    argv += ['--loop'] if args.loop else []
    argv += ['--wait-subscribers', str(args.wait_subscribers)] if args.wait_subscribers else []
    replay_node.main(argv)  # exits with the replay's code
    return 0


def _info(args) -> int:
    info = bag_info(args.bag)
    if args.json:
        print(
            json.dumps(
                {
                    'path': info.path,
                    'storage': info.storage,
                    'closed': info.closed,
                    'duration_s': info.duration_s,
                    'start_ns': info.start_ns,
                    'end_ns': info.end_ns,
                    'message_count': info.message_count,
                    'topics': {t.name: {'type': t.msgtype, 'count': t.count} for t in info.topics},
                },
                indent=2,
            )
        )
    else:
        print(format_info(info))
    return 0


def _disturb(args) -> int:
    from twin_bringup.disturbance_client import call_disturbance, disturbance_request

    if not args.clear and (args.joint is None or args.torque is None):
        raise ValueError('--joint and --torque are required (or --clear)')
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ValueError(f'--timeout: expected a finite time > 0 [s], found {args.timeout}')
    for name, value in (('--torque', args.torque), ('--at', args.at)):
        if value is not None and not math.isfinite(value):
            raise ValueError(f'{name}: expected a finite number, found {value}')
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f'--duration: expected > 0 [s], found {args.duration}')
    join_graph(args, 'disturb')
    rclpy, context, executor = _ros()
    node = rclpy.create_node('twin_disturb', context=context)
    executor.add_node(node)
    try:
        request = disturbance_request(args.joint, args.torque, args.at, args.duration, args.clear)
        try:
            accepted, reason = call_disturbance(
                node, request, args.timeout, lambda t: executor.spin_once(timeout_sec=t)
            )
        except (TimeoutError, ConnectionError) as exc:
            print(f'twin disturb: error: {exc}', file=sys.stderr)
            return 1
        print(reason)
        return 0 if accepted else 1
    finally:
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
