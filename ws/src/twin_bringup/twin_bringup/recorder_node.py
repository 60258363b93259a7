"""Record topics to a rosbag2 bag: raw CDR subscriptions, written with ``rosbags``.

No re-serialisation: each message's CDR bytes go to the bag as received, logged at its
header stamp; a message without one (``/robot_description``) at its receive time: the last
``/clock`` recorded when ``/clock`` is among the topics (sim time), else the ROS clock.
Reliable QoS with a deep queue, so a lockstep graph loses nothing. MCAP files carry their
chunk, data section and summary CRCs (:class:`twin_bringup.bag_writer.BagWriter`;
``twin bag verify`` checks them). Crash safety: every ``flush_period_s`` the sqlite3
transaction is committed, or the open MCAP chunk is closed (with its CRC) and flushed, so a
bag whose recorder is SIGKILLed holds everything up to the last flush but no
``metadata.yaml``: ``twin info`` reads a sqlite3 file directly and says of an MCAP file
"unclosed, N messages recoverable"; ``twin bag recover`` rewrites either as a closed bag.
A stamped message that repeats the previous one of its topic byte for byte (the plant
publishes tick 0 again while its command has not arrived, and the controller answers it
again) is counted as ``repeated`` and not written: the bag holds each tick once.
Counts of received and written messages, the publishers each subscription has matched, the
``CLOCK_MONOTONIC`` time of the newest message written (``newest_monotonic_ns``: a launcher
times a run to its last recorded message, not to the status that reported it), and this
process's pid (so a launcher counts only its own recorder) are published on
``/recorder/status`` (std_msgs/String, JSON); the counts are reported at close. With
``--plant-record FILE`` (the launcher passes the plant's run record), the record as the plant
wrote it at its exit goes into the bag's ``metadata.yaml`` as ``custom_data``
``twin.plant_run`` (JSON: status, ticks, rejected, and in real time the late, stale and
safe-mode periods).

Recording ``/robot_description`` and ``/joint_states``, the recorder also writes ``/tf``
(one tf2_msgs/TFMessage per joint state, from forward kinematics of the recorded URDF,
stamped like it: :class:`twin_bringup.tf_messages.TfPublisher`) and ``/tf_static``, so
Foxglove's 3D panel places every link of a bag. Joint states that arrive before the
description are held and get their ``/tf`` once it is in.
"""

import importlib
import json
import os
from pathlib import Path
import struct
import sys
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosbags.rosbag2 import StoragePlugin
from std_msgs.msg import String
from twin_common.ros.node import run_node
from twin_common.ros.qos import topic_qos
from twin_common.topics import (
    GRAPH_TOPICS,
    RECORDER_STATUS_TOPIC,
    STAMPED_TOPICS,
    ros_type_to_module,
)

from twin_bringup.bag import TYPESTORE
from twin_bringup.bag_writer import BagWriter
from twin_bringup.tf_messages import TF_STATIC_TOPIC, TF_TOPIC, TF_TYPE, TfPublisher

_PLUGINS = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
# The shortest interval between two wakes of a recorder in its own process [s]: a DDS wait
# costs 30-110 us of CPU here, and the seven tick topics woke it three or more times a tick.
HOT_INTERVAL_S = 0.005


def header_stamp_ns(cdr: bytes) -> int:
    """The leading ``builtin_interfaces/Time`` of a CDR message (Header.stamp, Clock.clock).

    Bytes 0-3 are the CDR encapsulation (little endian expected), 4-7 ``int32 sec``, 8-11
    ``uint32 nanosec``. Using it as the bag time makes bags of a lockstep run independent
    of wall-clock timing (bit-identical runs), and replay follows sim time.
    """
    if cdr[1] != 1:  # 0x0001 = CDR_LE; big endian never occurs on this platform
        raise ValueError('recorder: expected little-endian CDR')
    sec, nanosec = struct.unpack_from('<iI', cdr, 4)
    return sec * 1_000_000_000 + nanosec


def message_class(msgtype: str):
    module, name = ros_type_to_module(msgtype)
    return getattr(importlib.import_module(module), name)


class RecorderNode(Node):
    """Subscribes raw to ``topics`` ({name: type}) and writes every message to ``bag``."""

    def __init__(
        self,
        bag: Path,
        storage: str,
        topics: dict[str, str],
        flush_period_s: float = 0.25,
        plant_record: Path | None = None,
    ):
        super().__init__('recorder_node')
        self._plant_record = plant_record
        if storage not in _PLUGINS:
            raise ValueError(f'storage: expected one of {sorted(_PLUGINS)}, found {storage!r}')
        self._bag = bag
        self._storage = storage
        self._received = dict.fromkeys(topics, 0)
        self._written = dict.fromkeys(topics, 0)
        self._repeated = dict.fromkeys(topics, 0)  # a stamped message again, byte for byte
        self._writer = BagWriter(bag, version=9, storage_plugin=_PLUGINS[storage])
        self._writer.open()
        try:
            self._subscribe(topics, flush_period_s)
        except BaseException:  # a bad topic, or a signal that shut rclpy down meanwhile
            self.close()  # the bag closed empty, never left unclosed
            raise

    def _subscribe(self, topics: dict[str, str], flush_period_s: float) -> None:
        """The bag's connections, a raw subscription per topic, the status and the flush."""
        self._connections = {}
        self.hot_subscriptions = []
        self.hot_interval_s = HOT_INTERVAL_S  # polled alone in its process (run_nodes)
        # Recording /clock: the time of an unstamped message is the last /clock recorded
        # (0 before the first), as a node on sim time would see it.
        self._sim_ns = 0 if '/clock' in topics else None
        self._newest_ns = [0]  # CLOCK_MONOTONIC of the newest message written
        self._tf: TfPublisher | None = None
        self._tf_pending: list[bytes] | None = None
        if '/robot_description' in topics and '/joint_states' in topics:
            self._tf_pending = []
            for topic in (TF_TOPIC, TF_STATIC_TOPIC):
                self._connections[topic] = self._writer.add_connection(
                    topic, TF_TYPE, typestore=TYPESTORE
                )
                self._written[topic] = 0
        for topic, msgtype in topics.items():
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=TYPESTORE
            )
            # Raw subscriptions, taken by the hot loop of run_node (rclpy's EventsExecutor
            # of 7.1.6 hung with them); the executor serves the flush timer.
            self.hot_subscriptions.append(
                self.create_subscription(
                    message_class(msgtype),
                    topic,
                    self._make_callback(topic),
                    topic_qos(topic),
                    raw=True,
                )
            )
        self._status = self.create_publisher(String, RECORDER_STATUS_TOPIC, 10)
        # Wall-clock (steady) timer: under use_sim_time (twin record's user may set it) a
        # ROS-time timer stops with /clock.
        self.create_timer(
            flush_period_s, self._flush, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.get_logger().info(f'recording {len(topics)} topics to {self._bag} ({self._storage})')

    def _make_callback(self, topic: str):
        connection = self._connections[topic]
        write = self._writer.write
        received, written, repeated = self._received, self._written, self._repeated
        stamped = topic in STAMPED_TOPICS
        newest, clock = self._newest_ns, time.monotonic_ns
        last = [None]  # the topic's previous message

        def callback(data: bytes) -> bool:
            """Write ``data``; False for a repeated tick, which is counted, not written."""
            if stamped:
                if data == last[0]:  # a tick published again (plant_node repeats tick 0)
                    repeated[topic] += 1
                    return False
                last[0] = data
                stamp = header_stamp_ns(data)
            else:
                stamp = self._now_ns()
            received[topic] += 1
            write(connection, stamp, data)
            written[topic] += 1
            newest[0] = clock()
            return True

        if topic == '/clock':

            def clock_callback(data: bytes) -> None:
                callback(data)
                self._sim_ns = header_stamp_ns(data)  # a Clock's time is where a stamp is

            return clock_callback

        if self._tf_pending is None or topic not in ('/joint_states', '/robot_description'):
            return callback

        def with_tf(data: bytes) -> None:
            if not callback(data):
                return  # a repeated joint state: its /tf is in already
            if topic == '/robot_description':
                self._on_description(data)
            elif self._tf is not None:
                self._write_tf(data)
            else:
                self._tf_pending.append(data)

        return with_tf

    def _now_ns(self) -> int:
        """The receive time of an unstamped message [ns]: sim time (the last /clock
        recorded) when /clock is recorded, else the node's ROS clock."""
        if self._sim_ns is not None:
            return self._sim_ns
        return self.get_clock().now().nanoseconds

    def _on_description(self, data: bytes) -> None:
        urdf = TYPESTORE.deserialize_cdr(data, 'std_msgs/msg/String').data
        try:
            self._tf = TfPublisher(urdf)
        except ValueError as exc:
            self.get_logger().error(f'/robot_description: no /tf ({exc})')
            return
        first = header_stamp_ns(self._tf_pending[0]) if self._tf_pending else 0
        self._writer.write(self._connections[TF_STATIC_TOPIC], first, self._tf.static(first))
        self._written[TF_STATIC_TOPIC] += 1
        for pending in self._tf_pending:
            self._write_tf(pending)
        self._tf_pending = []

    def _write_tf(self, joint_state: bytes) -> None:
        stamp, tf = self._tf.from_joint_state(joint_state)
        self._writer.write(self._connections[TF_TOPIC], stamp, tf)
        self._written[TF_TOPIC] += 1

    def _flush(self) -> None:
        storage = self._writer.storage
        if self._storage == 'sqlite3':
            storage.conn.commit()
        else:
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        # matched: the publishers each subscription has matched (a launcher starts the
        # run once they are every publisher the graph shows, so no first message is lost)
        matched = {s.topic_name: s.get_publisher_count() for s in self.hot_subscriptions}
        self._status.publish(
            String(
                data=json.dumps(
                    {
                        'pid': os.getpid(),
                        'received': self._received,
                        'written': self._written,
                        'repeated': self._repeated,
                        'matched': matched,
                        'newest_monotonic_ns': self._newest_ns[0],
                    }
                )
            )
        )

    def close(self) -> dict:
        """Close the bag (metadata.yaml written) and return the counts."""
        for topic in self._received:
            self._writer.set_custom_data(f'twin.received{topic}', str(self._received[topic]))
        if self._plant_record is not None and self._plant_record.is_file():
            record = json.loads(self._plant_record.read_text())
            self._writer.set_custom_data('twin.plant_run', json.dumps(record, sort_keys=True))
        self._writer.close()
        return {
            'received': dict(self._received),
            'written': dict(self._written),
            'repeated': dict(self._repeated),
        }

    def on_shutdown(self) -> None:
        """Close the bag and print the counts as one JSON line (the launcher reads it)."""
        counts = self.close()
        received, written = counts['received'], counts['written']
        lost = {t: received[t] - written[t] for t in received}
        if self._tf_pending:
            self.get_logger().warning(
                f'{len(self._tf_pending)} joint states without /tf (no /robot_description arrived)'
            )
        print(json.dumps({'bag': str(self._bag), **counts, 'lost': lost}), flush=True)


def _parse(argv: list[str]) -> tuple[Path, str, dict[str, str], Path | None]:
    import argparse

    parser = argparse.ArgumentParser(prog='recorder_node', description=__doc__.split('\n')[0])
    parser.add_argument('bag', type=Path)
    parser.add_argument('--storage', choices=sorted(_PLUGINS), default='mcap')
    parser.add_argument(
        '--plant-record',
        type=Path,
        default=None,
        help="the plant's run record file, copied into metadata.yaml at close",
    )
    parser.add_argument(
        'topics',
        nargs='*',
        help='topics (default: every graph topic); '
        'a topic outside the graph needs NAME:pkg/msg/Type',
    )
    args = parser.parse_intermixed_args(argv)
    topics: dict[str, str] = {}
    for spec in args.topics or list(GRAPH_TOPICS):
        name, _, msgtype = spec.partition(':')
        msgtype = msgtype or GRAPH_TOPICS.get(name, '')
        if not msgtype:
            parser.error(
                f'topic {name!r}: not a graph topic; give its type as {name}:pkg/msg/Type'
            )
        try:
            message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            parser.error(f'topic {name!r}: unknown message type {msgtype!r}')
        topics[name] = msgtype
    if args.bag.exists():
        parser.error(f'bag {args.bag}: exists already, not overwriting')
    return args.bag, args.storage, topics, args.plant_record


def main(args=None):
    argv = rclpy.utilities.remove_ros_args(args if args is not None else sys.argv)[1:]
    bag, storage, topics, plant_record = _parse(argv)
    run_node(
        'recorder_node',
        lambda: RecorderNode(bag, storage, topics, plant_record=plant_record),
        args,
    )
