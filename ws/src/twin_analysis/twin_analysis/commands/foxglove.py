"""``twin foxglove``: the live graph on a Foxglove WebSocket server (loopback only), or the
twin's Foxglove layout written to a file."""

from pathlib import Path
import sys

from twin_analysis.robot_args import add_robot_arguments, robot_from_args


def add_parser(subparsers) -> None:
    fox = subparsers.add_parser(
        'foxglove',
        help='serve the running graph to Foxglove '
        '(WebSocket on 127.0.0.1, with /tf from forward kinematics)',
    )
    fox.add_argument('--port', type=int, default=8765, help='WebSocket port on 127.0.0.1')
    fox.add_argument(
        '--host', default='127.0.0.1', help='loopback address to bind (only loopback is accepted)'
    )
    fox.add_argument(
        '--write-layout',
        type=Path,
        default=None,
        metavar='FILE',
        help='write the Foxglove layout (3D + plots of e, tau, theta - q per '
        'joint) for the arm of --params and exit',
    )
    fox.add_argument(
        '--params', default=None, help='--write-layout: structural params file or set name'
    )
    add_robot_arguments(fox)
    fox.add_argument(
        '--domain',
        type=int,
        default=None,
        metavar='ID',
        help="the running graph's ROS domain (default: ROS_DOMAIN_ID if set, else "
        'the only graph twin launch runs on this machine)',
    )
    fox.set_defaults(func=_foxglove)


def _write_layout(args) -> int:
    from twin_common.atomic_files import write_json_atomic
    from twin_description.robot_description import urdf_from_structure
    from twin_description.tf_tree import TfTree

    from twin_analysis.commands.description import load_structure
    from twin_analysis.foxglove_layout import layout_dict

    robot = robot_from_args(args)
    tree = TfTree(
        robot[1].urdf if robot is not None else urdf_from_structure(load_structure(args.params))
    )
    write_json_atomic(
        args.write_layout, layout_dict(list(tree.joint_names), tree.root_link), indent=2
    )
    print(f'[twin foxglove] wrote {args.write_layout}', file=sys.stderr)
    return 0


def _foxglove(args) -> int:
    from twin_analysis.loopback import check_loopback

    check_loopback(args.host)
    if not 0 <= args.port <= 65535:
        raise ValueError(f'--port: expected 0..65535, found {args.port}')
    if args.write_layout is not None:
        return _write_layout(args)
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from twin_common.ros.spin import spin_hot

    from twin_analysis.commands.graph import join_graph
    from twin_analysis.foxglove_bridge import FoxgloveBridge
    from twin_analysis.foxglove_node import FoxgloveBridgeNode

    join_graph(args, 'foxglove')
    bridge = FoxgloveBridge(args.host, args.port)
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    node = None
    try:
        node = FoxgloveBridgeNode(bridge, context=context)
        executor.add_node(node)
        print(
            f'[twin foxglove] serving ws://{args.host}:{bridge.port}/ (Foxglove: Open '
            'connection > Foxglove WebSocket)',
            file=sys.stderr,
            flush=True,
        )
        spin_hot(executor, node.hot_subscriptions)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)
        bridge.stop()
        print(f'[twin foxglove] forwarded {bridge.forwarded}', file=sys.stderr, flush=True)
    return 0
