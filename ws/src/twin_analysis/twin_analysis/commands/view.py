"""``twin view``: live 3D view and plots of the arm in the browser (viser, loopback only)."""

import math
from pathlib import Path
import sys

from twin_analysis.robot_args import add_robot_arguments, robot_from_args


def add_parser(subparsers) -> None:
    view = subparsers.add_parser(
        'view',
        help='3D view and plots of the arm in the browser, '
        'live from a running graph or from a bag',
    )
    view.add_argument(
        '--bag',
        type=Path,
        default=None,
        help='play back this bag (default: live, from the running graph)',
    )
    view.add_argument('--port', type=int, default=8080, help='HTTP port on 127.0.0.1')
    view.add_argument(
        '--host', default='127.0.0.1', help='loopback address to bind (only loopback is accepted)'
    )
    view.add_argument(
        '--params',
        default=None,
        help='structural params file drawn until '
        "the graph's /robot_description arrives (live) or if the bag has none",
    )
    view.add_argument(
        '--start-time',
        type=float,
        default=None,
        metavar='S',
        help='bag: sim time shown first [s] (default: the first frame)',
    )
    view.add_argument('--paused', action='store_true', help='bag: start paused')
    view.add_argument(
        '--rate', type=float, default=1.0, help='bag: playback speed (0.1, 0.25, 0.5, 1, 2)'
    )
    view.add_argument(
        '--window', type=float, default=3.0, metavar='S', help='plot time window [s] (0.5..20)'
    )
    view.add_argument(
        '--write-tf',
        type=Path,
        default=None,
        metavar='OUT',
        help='with --bag: write a copy of the bag with /tf and /tf_static '
        "(for Foxglove's 3D panel) to OUT and exit",
    )
    view.add_argument(
        '--tf-rate',
        type=float,
        default=100.0,
        metavar='HZ',
        help='--write-tf: /tf messages per sim second (default 100)',
    )
    add_robot_arguments(view)
    view.add_argument(
        '--domain',
        type=int,
        default=None,
        metavar='ID',
        help="live: the running graph's ROS domain (default: ROS_DOMAIN_ID if "
        'set, else the only graph twin launch runs on this machine)',
    )
    view.set_defaults(func=_view)


def _view(args) -> int:

    from twin_analysis.loopback import check_loopback
    from twin_analysis.view.server import BagFrames, ViewApp, ViewError, ViewOptions

    check_loopback(args.host)  # before anything is opened
    if args.start_time is not None and not math.isfinite(args.start_time):
        raise ViewError(f'--start-time: expected a finite time, found {args.start_time}')
    if not 0.5 <= args.window <= 20.0:
        raise ViewError(f'--window: expected 0.5..20 s, found {args.window}')
    if args.write_tf is not None:
        return _write_tf(args)
    options = ViewOptions(
        args.host, args.port, args.start_time, args.paused, args.rate, args.window
    )
    urdf = None
    if args.bag is not None:
        from twin_analysis.view.bag_source import frames_from_bag, robot_description_from_bag

        source = BagFrames(frames_from_bag(args.bag), str(args.bag))
        urdf = robot_description_from_bag(args.bag) if args.params is None else None
        title = f'twin view: bag {args.bag}'
    else:
        from twin_analysis.commands.graph import join_graph
        from twin_analysis.view.live_source import LiveSource

        join_graph(args, 'view')
        source = LiveSource()
        title = 'twin view: live'
    urdf = urdf or _fallback_urdf(args)
    app = None
    try:
        app = ViewApp(source, urdf, options, title)
        port = app.server.get_port()  # viser moves on when the asked-for port is taken
        moved = f'; port {args.port} was taken' if port != args.port else ''
        print(
            f'[twin view] serving http://{args.host}:{port}/ ({title}{moved})',
            file=sys.stderr,
            flush=True,
        )
        app.run()
    except KeyboardInterrupt:
        return 0
    finally:
        if app is not None:
            app.stop()
        if source.live:
            source.stop()
    return 0


def _fallback_urdf(args) -> str:
    """The arm drawn when no graph or bag gives one: --robot/--joints, else --params."""
    from twin_description.robot_description import urdf_from_structure

    from twin_analysis.commands.description import load_structure

    robot = robot_from_args(args)
    return robot[1].urdf if robot is not None else urdf_from_structure(load_structure(args.params))


def _write_tf(args) -> int:

    from twin_analysis.view.bag_source import robot_description_from_bag
    from twin_analysis.view.server import ViewError
    from twin_analysis.view.tf_export import write_tf_bag

    if args.bag is None:
        raise ViewError('--write-tf: needs --bag')
    urdf = (
        robot_description_from_bag(args.bag) if args.params is None else None
    ) or _fallback_urdf(args)
    count = write_tf_bag(args.bag, args.write_tf, urdf, args.tf_rate)
    print(
        f'[twin view] wrote {args.write_tf}: the bag plus {count} /tf messages and /tf_static',
        file=sys.stderr,
    )
    return 0
