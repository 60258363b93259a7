"""Foxglove: TF from forward kinematics (pure), the layout, and the live bridge: a WebSocket
client sees the advertised channels and receives the bag's messages, value for value."""

import json
import struct
import subprocess
import time

from conftest import ROOT, TWIN, domain_env, hold_ros_domain
import numpy as np
import pytest

RUN_S = 0.3


# --- pure cores ----------------------------------------------------------------------------
@pytest.fixture(scope='module')
def paper_urdf():
    from twin_description.robot_description import Payload, urdf_from_structure
    from twin_description.structure import StructuralParams

    structure = StructuralParams.from_files(
        ROOT / 'ws/src/twin_description/config/paper_as_printed.yaml'
    )
    return urdf_from_structure(structure, Payload(0.5, (0.01, 0.0, 0.02)))


def test_tf_tree_chains_to_pinocchio_forward_kinematics(paper_urdf):
    """Chaining /tf_static and /tf from the root puts every link where Pinocchio does."""
    import pinocchio as pin
    from twin_description.tf_tree import TfTree

    tree = TfTree(paper_urdf)
    model = pin.buildModelFromXML(paper_urdf)
    data = model.createData()
    assert tree.joint_names == tuple(model.names[1:])
    assert tree.root_link == 'base_link'
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-3, 3, model.nq)
        pin.framesForwardKinematics(model, data, q)
        poses = tree.link_poses(q)
        assert set(poses) == {'base_link', *(f'link{i}' for i in range(1, 7)), 'tool0', 'payload'}
        for link, X in poses.items():
            np.testing.assert_allclose(X, data.oMf[model.getFrameId(link)].homogeneous, atol=1e-12)


def test_tf_tree_prismatic_and_rotated_origins():
    """A prismatic joint moves its child along the rotated axis; rpy origins compose."""
    import pinocchio as pin
    from twin_description.tf_tree import TfTree, TfTreeError

    urdf = """<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
      <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
        <origin xyz="0.1 0.2 0.3" rpy="0.3 -0.4 1.2"/><axis xyz="0 1 1"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
      <joint name="j2" type="prismatic"><parent link="b"/><child link="c"/>
        <origin xyz="0 0 0.5" rpy="1.0 0.2 0"/><axis xyz="1 0 0"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint></robot>"""
    tree = TfTree(urdf)
    model = pin.buildModelFromXML(urdf)
    data = model.createData()
    q = np.array([0.7, -0.25])
    pin.framesForwardKinematics(model, data, q)
    np.testing.assert_allclose(
        tree.link_poses(q)['c'], data.oMf[model.getFrameId('c')].homogeneous, atol=1e-12
    )
    with pytest.raises(TfTreeError, match='joint j1 axis: expected a nonzero'):
        TfTree(urdf.replace('0 1 1', '0 0 0'))
    with pytest.raises(TfTreeError, match='joint j2: type'):
        TfTree(urdf.replace('prismatic', 'ball'))


def test_tf_message_bytes_equal_rosbags_serialiser(paper_urdf):
    from twin_bringup.bag import TYPESTORE
    from twin_bringup.tf_messages import TF_TYPE, TfPublisher, tf_message_cdr

    publisher = TfPublisher(paper_urdf)
    q = np.linspace(-1, 1, 6)
    stamp = 1_234_567_891
    cdr = publisher.message(stamp, q)
    assert cdr == tf_message_cdr(stamp, publisher.tree.transforms(q))
    msg = TYPESTORE.deserialize_cdr(cdr, TF_TYPE)
    assert [t.child_frame_id for t in msg.transforms] == [f'link{i}' for i in range(1, 7)]
    assert {(t.header.stamp.sec, t.header.stamp.nanosec) for t in msg.transforms} == {
        (1, 234_567_891)
    }


def test_shipped_layout_is_the_generated_one():
    """config/foxglove/twin_paper_arm.json = the generator's output: a 3D panel with the
    URDF from /robot_description, and plots of e, tau, theta - q with one series per joint."""
    from twin_analysis.foxglove_layout import PLOTS, SIGNALS_TOPIC, layout_dict

    shipped = json.loads(
        (ROOT / 'ws/src/twin_analysis/config/foxglove/twin_paper_arm.json').read_text()
    )
    names = [f'joint{i}' for i in range(1, 7)]
    assert shipped == layout_dict(names, 'base_link')
    three_d, plots = shipped['content']['items']
    urdf = three_d['content']['config']['layers']['urdf']
    assert (urdf['layerId'], urdf['sourceType'], urdf['topic']) == (
        'foxglove.Urdf',
        'topic',
        '/robot_description',
    )
    panels = plots['content']['items']
    assert len(panels) == len(PLOTS)
    for panel, (key, _title) in zip(panels, PLOTS, strict=True):
        paths = panel['content']['config']['paths']
        assert [p['value'] for p in paths] == [f'{SIGNALS_TOPIC}.{key}[{i}]' for i in range(6)]
        assert [p['label'] for p in paths] == names
    assert (
        'export const output = "/twin/signals"'
        in shipped['userScripts']['twin_signals']['sourceCode']
    )


@pytest.mark.graph
def test_foxglove_refuses_a_non_loopback_host():
    run = subprocess.run(
        [str(TWIN), 'foxglove', '--host', '0.0.0.0'], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 2
    assert "host: expected a loopback address (127.0.0.1), found '0.0.0.0'" in run.stderr


# --- the live bridge ---------------------------------------------------------------------
@pytest.fixture(scope='module')
def env():
    with hold_ros_domain() as domain:
        yield domain_env(domain)


@pytest.fixture(scope='module')
def bag(env, tmp_path_factory):
    path = tmp_path_factory.mktemp('foxglove') / 'bag'
    run = subprocess.run(
        [
            str(TWIN),
            'launch',
            '--duration',
            str(RUN_S),
            '--scenario',
            'disturbance',
            '--record',
            str(path),
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return path


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _receive(port: int, process, timeout_s: float, enough) -> tuple[dict, dict]:
    """Connect, subscribe to every advertised channel, collect messages until ``enough``."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    deadline = time.monotonic() + timeout_s
    while True:  # the server may not listen yet
        try:
            ws = connect(
                f'ws://127.0.0.1:{port}', subprotocols=['foxglove.sdk.v1', 'foxglove.websocket.v1']
            )
            break
        except OSError:
            assert process.poll() is None, process.stderr.read()[-2000:]
            assert time.monotonic() < deadline, 'bridge not listening'
            time.sleep(0.2)
    channels, received = {}, {}
    with ws:
        while not enough(channels, received):
            assert time.monotonic() < deadline, {
                channels[s]['topic']: len(m) for s, m in received.items()
            }
            try:
                frame = ws.recv(timeout=1.0)
            except TimeoutError:
                continue
            except ConnectionClosed:  # the bridge ended: say why, with its process's errors
                process.wait(60)
                counts = {channels[s]['topic']: len(m) for s, m in received.items()}
                raise AssertionError(
                    f'bridge closed at {counts}: {process.stderr.read()[-3000:]}'
                ) from None
            if isinstance(frame, str):
                op = json.loads(frame)
                if op['op'] == 'advertise':
                    subscriptions = []
                    for channel in op['channels']:
                        channels[channel['id']] = channel
                        subscriptions.append({'id': channel['id'], 'channelId': channel['id']})
                    ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subscriptions}))
            elif frame[0] == 1:  # message data: sub id, log time, payload
                sub, log_time = struct.unpack_from('<IQ', frame, 1)
                received.setdefault(sub, []).append((log_time, bytes(frame[13:])))
    return (
        {c['topic']: c for c in channels.values()},
        {channels[s]['topic']: m for s, m in received.items()},
    )


@pytest.mark.graph
def test_bag_opened_with_mcap_has_tf_for_every_link_at_every_tick(bag):
    """The recorder writes /tf from forward kinematics at every /joint_states tick (read
    here with the ``mcap`` library, decoded with rosbags), and /tf_static once."""
    from mcap.reader import make_reader
    from twin_bringup.bag import TYPESTORE, read_topics

    joint_stamps = read_topics(bag, ['/joint_states'])['/joint_states'].stamp_ns
    assert len(joint_stamps) == round(RUN_S / 1e-3)
    (path,) = bag.glob('*.mcap')
    frames, static = {}, []
    with path.open('rb') as handle:
        for schema, channel, message in make_reader(handle).iter_messages(
            topics=['/tf', '/tf_static']
        ):
            assert (schema.name, schema.encoding, channel.message_encoding) == (
                'tf2_msgs/msg/TFMessage',
                'ros2msg',
                'cdr',
            )
            msg = TYPESTORE.deserialize_cdr(message.data, 'tf2_msgs/msg/TFMessage')
            children = [t.child_frame_id for t in msg.transforms]
            if channel.topic == '/tf_static':
                static.append(children)
                continue
            assert {
                t.header.stamp.sec * 1_000_000_000 + t.header.stamp.nanosec for t in msg.transforms
            } == {message.log_time}
            frames[message.log_time] = children
    assert static == [['tool0']]
    np.testing.assert_array_equal(sorted(frames), joint_stamps)  # one /tf per tick
    assert all(c == [f'link{i}' for i in range(1, 7)] for c in frames.values())


@pytest.mark.graph
def test_bridge_serves_the_graph_with_tf_and_the_bags_values(env, bag):
    """``twin foxglove`` next to ``twin replay``: a WebSocket client sees the channels with
    their ROS 2 schemas, and the decoded joint states, TF and URDF equal the bag's."""
    from twin_bringup.bag import TYPESTORE, read_messages
    from twin_description.tf_tree import TfTree

    port = _free_port()
    bridge = subprocess.Popen(
        [str(TWIN), 'foxglove', '--port', str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    replay = None
    try:
        replay = subprocess.Popen(
            [str(TWIN), 'replay', str(bag), '--loop'],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

        def enough(_channels, received):
            topics = {_channels[s]['topic']: len(m) for s, m in received.items()}
            return (
                topics.get('/joint_states', 0) >= 50
                and topics.get('/tf', 0) >= 50
                and topics.get('/robot_description', 0) >= 1
            )

        channels, received = _receive(port, bridge, 120, enough)
    finally:
        for process in (replay, bridge):
            if process is not None:
                process.terminate()
                process.wait(30)
    for topic, msgtype in (
        ('/joint_states', 'sensor_msgs/msg/JointState'),
        ('/tf', 'tf2_msgs/msg/TFMessage'),
        ('/robot_description', 'std_msgs/msg/String'),
        ('/reference', 'trajectory_msgs/msg/JointTrajectory'),
        ('/effort_command', 'sensor_msgs/msg/JointState'),
        ('/disturbance', 'sensor_msgs/msg/JointState'),
        ('/controller/adaptation', 'sensor_msgs/msg/JointState'),
    ):
        channel = channels[topic]
        assert (channel['encoding'], channel['schemaName'], channel['schemaEncoding']) == (
            'cdr',
            msgtype,
            'ros2msg',
        ), channel
    recorded = {ts: msg for _t, ts, msg in read_messages(bag, ['/joint_states'])}
    urdf = next(m for _t, _ts, m in read_messages(bag, ['/robot_description'])).data
    description = TYPESTORE.deserialize_cdr(
        received['/robot_description'][0][1], 'std_msgs/msg/String'
    )
    assert description.data == urdf
    for log_time, cdr in received['/joint_states']:
        msg = TYPESTORE.deserialize_cdr(cdr, 'sensor_msgs/msg/JointState')
        expected = recorded[log_time]
        assert list(msg.name) == list(expected.name)
        for field in ('position', 'velocity', 'effort'):
            np.testing.assert_array_equal(getattr(msg, field), getattr(expected, field))
    tree = TfTree(urdf)
    for log_time, cdr in received['/tf']:
        msg = TYPESTORE.deserialize_cdr(cdr, 'tf2_msgs/msg/TFMessage')
        q = tree.positions_from(recorded[log_time].name, recorded[log_time].position)
        assert [t.child_frame_id for t in msg.transforms] == [f'link{i}' for i in range(1, 7)]
        for tf, want in zip(msg.transforms, tree.transforms(q), strict=True):
            r, t = tf.transform.rotation, tf.transform.translation
            np.testing.assert_allclose(
                [t.x, t.y, t.z, r.x, r.y, r.z, r.w],
                [*want.translation, *want.rotation],
                atol=1e-15,
            )


@pytest.mark.graph
def test_launch_foxglove_serves_the_running_graph(env):
    """``twin launch --foxglove PORT``: the bridge runs beside the graph, which completes."""
    port = _free_port()
    launcher = subprocess.Popen(
        [str(TWIN), 'launch', '--duration', '6.0', '--foxglove', str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:

        def enough(channels, received):
            counts = {channels[s]['topic']: len(m) for s, m in received.items()}
            return counts.get('/tf', 0) >= 100 and counts.get('/joint_states', 0) >= 100

        channels, received = _receive(port, launcher, 240, enough)
        _out, err = launcher.communicate(timeout=300)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 0, err[-2000:]
    assert {'/joint_states', '/tf', '/robot_description'} <= set(channels)
    assert f'Foxglove: ws://127.0.0.1:{port}/' in err
