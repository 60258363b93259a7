"""One OS process for the lockstep graph's nodes (``twin launch --processes one``).

The plant, reference, controller and (when recording) recorder stay separate rclpy nodes,
with the same names, topics, parameters and bags as one process per node, but share one
context and one wait set, as a component container would: a message between them is a
hop inside the process (Fast DDS's intra-process path) instead of a round trip between
processes, and one thread takes every hot tick subscription
(:func:`twin_common.ros.node.run_nodes`). On SIGINT the nodes shut down in the order
plant, reference, controller, recorder, so the bag closes with every message in it.

Usage (the launcher builds it): ``composed_node [--record BAG [--storage S]] --ros-args
--params-file ...``.
"""

import argparse
from pathlib import Path
import sys

import rclpy
from twin_common.ros.node import run_nodes

NAME = 'composed_node'


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=NAME, description=__doc__.split('\n')[0])
    parser.add_argument('--record', default=None, help='bag directory (recorder_node)')
    parser.add_argument('--storage', default='mcap')
    parser.add_argument('--plant-record', type=Path, default=None)
    return parser.parse_args(argv)


def makers(args: list[str] | None) -> list:
    """The node factories in start-up (and shutdown) order: plant, reference, controller,
    recorder."""
    from trajectory.reference_node import ReferenceNode
    from twin_controller.controller_node import ControllerNode
    from twin_plant.plant_node import PlantNode

    options = _parse(rclpy.utilities.remove_ros_args(args if args is not None else sys.argv)[1:])
    out = [
        lambda: PlantNode(argv=args),
        lambda: ReferenceNode(argv=args),
        lambda: ControllerNode(argv=args),
    ]
    if options.record is not None:
        from twin_common.topics import GRAPH_TOPICS

        from twin_bringup.recorder_node import RecorderNode

        bag = Path(options.record)
        if bag.exists():
            raise SystemExit(f'{NAME}: error: bag {bag}: exists already, not overwriting')
        out.append(
            lambda: RecorderNode(
                bag, options.storage, dict(GRAPH_TOPICS), plant_record=options.plant_record
            )
        )
    return out


def main(args=None):
    run_nodes(NAME, makers(args), args)


if __name__ == '__main__':
    main()
