"""``twin view``: the pure cores (frames, scene, bag source), the live subscriber over DDS,
and the page itself: ``twin view --bag`` served on loopback, rendered by headless Chromium
(software WebGL through SwiftShader), screenshots checked for the arm, its motion between
two playback times and the disturbance marker.
"""

import base64
from io import BytesIO
import json
from pathlib import Path
import re
import socket
import subprocess
import sys
import time
import urllib.request

from conftest import TWIN, domain_env, hold_ros_domain
import numpy as np
import pytest
from twin_analysis.view.frames import FrameAssembler, FrameRing, Frames, FramesError
from twin_analysis.view.scene import (
    ArmKinematics,
    SceneError,
    deflected_pose,
    parse_visuals,
    rotation_to_wxyz,
    rotation_z_to,
)

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

CHROMIUM = Path('/usr/bin/chromium')
# Headless on a closed network: no background networking (else connections get refused),
# software WebGL through SwiftShader (no GPU here).
CHROMIUM_FLAGS = (
    '--headless',
    '--no-sandbox',
    '--disable-gpu',
    '--disable-quic',
    '--no-first-run',
    '--disable-background-networking',
    '--disable-component-update',
    '--disable-sync',
    '--use-angle=swiftshader',
    '--enable-unsafe-swiftshader',
)
WINDOW = (1200, 800)
# The 3D canvas between the plots panel (left, 420 px) and the control panel (right).
SCENE_BOX = (440, 150, 800, 750)  # x0, y0, x1, y1 (above the axes gizmo)
RUN_S = 1.5
DISTURBANCE_AT_S = 1.0
T_EARLY, T_LATE = 0.2, 1.45


# --- pure cores ----------------------------------------------------------------------------
def _frames(n: int = 5) -> Frames:
    t = np.arange(n) * 1e-3
    q = np.outer(t, np.ones(6))
    return Frames(t, q, q + 1e-3, q + 2e-3, np.ones((n, 6)), np.zeros((n, 6)))


def test_frames_validate_shapes_and_order():
    f = _frames()
    np.testing.assert_allclose(f.deflection, 1e-3)
    np.testing.assert_allclose(f.error, 2e-3)
    with pytest.raises(FramesError, match=r'theta: expected shape \(5, 6\), found \(5, 5\)'):
        Frames(f.t, f.q, f.theta[:, :5], f.q_des, f.tau_joint, f.tau_ext)
    with pytest.raises(FramesError, match='non-decreasing'):
        Frames(f.t[::-1], f.q, f.theta, f.q_des, f.tau_joint, f.tau_ext)


def test_frames_index_and_window():
    f = _frames(1000)
    assert f.index_at(-1.0) == 0
    assert f.index_at(0.5) == 500
    assert f.index_at(0.5004) == 500
    assert f.index_at(9.0) == 999
    w = f.window(0.5, 0.1, max_points=20)
    assert len(w) <= 20 and w.t[0] > 0.4 - 1e-12 and w.t[-1] <= 0.5
    assert len(f.window(0.5, 0.1, max_points=1000)) == 100


def test_assembler_pairs_topics_by_stamp_and_drops_stale():
    a = FrameAssembler()
    js = np.array([np.full(6, 0.1), np.full(6, 2.0)])
    assert a.add('joint_states', 1_000_000_000, js) is None
    assert a.add('motor_states', 1_000_000_000, np.full(6, 0.2)) is None
    assert a.add('disturbance', 1_000_000_000, np.full(6, 5.0)) is None
    t, q, theta, q_des, tau, tau_ext = a.add('reference', 1_000_000_000, np.full(6, 0.3))
    assert t == pytest.approx(1.0)
    np.testing.assert_allclose(
        [q[0], theta[0], q_des[0], tau[0], tau_ext[0]], [0.1, 0.2, 0.3, 2.0, 5.0]
    )
    assert a.add('joint_states', 1_000_000_000, js) is None  # that tick is done
    a.add('joint_states', 1_001_000_000, js)
    a.add('motor_states', 1_001_000_000, np.zeros(6))
    row = a.add('reference', 1_001_000_000, np.zeros(6))
    np.testing.assert_array_equal(row[5], 0.0)  # no /disturbance: zero external torque
    # A new run (or a looped replay) starts again at t = 0: accepted, not dropped as stale.
    a.add('joint_states', 0, js)
    a.add('motor_states', 0, np.zeros(6))
    assert a.add('reference', 0, np.zeros(6))[0] == 0.0


def test_ring_keeps_the_newest_in_order_and_restarts_when_time_goes_back():
    ring = FrameRing(3)
    for k in range(5):
        ring.append(k * 0.1, *(np.full(6, k) for _ in range(5)))
    snap = ring.snapshot()
    np.testing.assert_allclose(snap.t, [0.2, 0.3, 0.4])
    np.testing.assert_allclose(snap.q[:, 0], [2, 3, 4])
    ring.append(0.0, *(np.zeros(6) for _ in range(5)))
    assert len(ring.snapshot()) == 1 and ring.total == 6


def test_scene_kinematics_of_the_generated_urdf(structure):
    from twin_description.robot_description import urdf_from_structure

    arm = ArmKinematics(urdf_from_structure(structure))
    assert arm.joint_names == structure.joint_names
    assert [v.link for v in arm.visuals] == [f'link{i}' for i in range(1, 7)]
    positions, axes = arm.joint_frames(np.zeros(6))
    np.testing.assert_allclose(positions[:, 2], np.r_[0, np.cumsum(structure.link_length_m)[:5]])
    np.testing.assert_allclose(axes[1], [0, 1, 0])
    # Joint 1 is the base yaw: 90 degrees turn joint 2's pitch axis from +y to -x.
    _positions, axes = arm.joint_frames(np.r_[np.pi / 2, np.zeros(5)])
    np.testing.assert_allclose(axes[1], [-1, 0, 0], atol=1e-12)
    # Pitching joint 2 by 90 degrees lays links 2..6 along +x in the base frame.
    poses = arm.link_poses(np.r_[0.0, np.pi / 2, np.zeros(4)])
    X = poses['link6']
    np.testing.assert_allclose(
        X[:3, 3], [sum(structure.link_length_m[1:5]), 0, structure.link_length_m[0]], atol=1e-12
    )
    with pytest.raises(SceneError, match='q: expected 6 values'):
        arm.link_poses(np.zeros(5))


def test_scene_rejects_bad_geometry_and_parses_primitives():
    urdf = (
        '<robot name="r"><link name="a"><visual><origin xyz="0 0 1"/><geometry>'
        '<box size="1 2 3"/></geometry></visual></link></robot>'
    )
    (visual,) = parse_visuals(urdf)
    assert visual.shape == 'box' and visual.size == (1, 2, 3)
    np.testing.assert_allclose(visual.X_link_visual[:3, 3], [0, 0, 1])
    with pytest.raises(SceneError, match='box size: expected 3 finite values'):
        parse_visuals(urdf.replace('1 2 3', '1 2'))
    with pytest.raises(SceneError, match='expected positive values'):
        parse_visuals(urdf.replace('1 2 3', '1 0 3'))


@pytest.mark.parametrize('axis', [[0, 0, 1], [0, 0, -1], [1, 0, 0], [0.3, -0.5, 0.8]])
def test_rotations(axis):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    R = rotation_z_to(axis)
    np.testing.assert_allclose(R @ [0, 0, 1], axis, atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    w, x, y, z = rotation_to_wxyz(R)
    R_back = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    np.testing.assert_allclose(R_back, R, atol=1e-12)


def test_deflection_scale_and_pose():
    from twin_analysis.loopback import LoopbackError, check_loopback
    from twin_analysis.view.server import auto_deflection_scale

    np.testing.assert_allclose(deflected_pose(np.ones(6), np.full(6, 1.01), 100.0), 2.0)
    assert auto_deflection_scale(np.full(6, 3e-4)) == 1000.0  # gravity-sized: x1000 (max)
    assert auto_deflection_scale(np.r_[0.12, np.zeros(5)]) == 2.0  # 10 N m on K = 85 N m/rad
    assert auto_deflection_scale(np.zeros(6)) == 1000.0
    check_loopback('127.0.0.1')
    check_loopback('::1')
    for host in ('0.0.0.0', '', '192.168.1.2'):
        with pytest.raises(LoopbackError, match='expected a loopback address'):
            check_loopback(host)


def test_view_refuses_a_non_loopback_host():
    run = subprocess.run(
        [str(TWIN), 'view', '--host', '0.0.0.0', '--port', '8999'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    assert "host: expected a loopback address (127.0.0.1), found '0.0.0.0'" in run.stderr


def test_cores_import_without_rclpy():
    code = (
        'import sys; sys.modules["rclpy"] = None\n'
        'import twin_analysis.view.frames, twin_analysis.view.scene, '
        'twin_analysis.view.bag_source\n'
        'loaded = [m for m, mod in sys.modules.items() if mod is not None\n'
        '          and m.startswith(("rclpy", "sensor_msgs", "std_msgs", "viser"))]\n'
        'assert not loaded, loaded'
    )
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


# --- bag, live source, page --------------------------------------------------------------
@pytest.fixture(scope='module')
def env():
    with hold_ros_domain() as domain:
        yield domain_env(domain)


@pytest.fixture(scope='module')
def bag(env, tmp_path_factory) -> Path:
    """A short disturbance run: the quintic move, and 10 N m on joint 2 from t = 1 s."""
    root = tmp_path_factory.mktemp('view')
    early = root / 'early_disturbance.yaml'
    early.write_text(
        f'twin_launch:\n  ros__parameters:\n    launch.disturbance.start_s: {DISTURBANCE_AT_S}\n'
    )
    path = root / 'bag'
    run = subprocess.run(
        [
            str(TWIN),
            'launch',
            '--duration',
            str(RUN_S),
            '--scenario',
            'disturbance',
            '--param-file',
            str(early),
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


def test_bag_frames(bag):
    from twin_analysis.view.bag_source import frames_from_bag, robot_description_from_bag

    frames = frames_from_bag(bag)
    assert len(frames) == round(RUN_S / 1e-3)
    assert np.all(np.isfinite(frames.q)) and np.all(np.isfinite(frames.q_des))
    joint2 = frames.tau_ext[:, 1]
    assert np.all(joint2[frames.t < DISTURBANCE_AT_S - 1e-9] == 0)
    np.testing.assert_allclose(joint2[frames.t > DISTURBANCE_AT_S + 1e-3], 10.0)
    assert robot_description_from_bag(bag).lstrip().startswith('<?xml')


def test_live_source_receives_a_replayed_bag(env, bag, monkeypatch):
    """The live subscriber (in this process) assembles ticks that ``twin replay`` publishes."""
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
        monkeypatch.setenv(key, env[key])
    from twin_analysis.view.live_source import LiveSource

    source = LiveSource()
    try:
        # Looped, as discovery may take longer than one pass; no --wait-subscribers (the view
        # does not subscribe to every recorded topic; best-effort ticks sent before
        # discovery completes are simply not seen).
        replay = subprocess.Popen(
            [str(TWIN), 'replay', str(bag), '--loop'],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            deadline = time.monotonic() + 90
            # Until one pass arrived mostly complete (a pass that restarts at t = 0 starts a
            # new window, so the count is taken from the snapshot, not the ring's total).
            frames = source.snapshot()
            while len(frames) <= 0.2 * round(RUN_S / 1e-3):
                assert replay.poll() is None, replay.stderr.read()[-2000:]
                assert time.monotonic() < deadline, f'{source.ring.total} ticks received'
                time.sleep(0.2)
                frames = source.snapshot()
        finally:
            replay.terminate()
            replay.wait(30)
        # Most ticks of a pass arrive, each one assembled complete.
        assert len(frames) > 0.2 * round(RUN_S / 1e-3), len(frames)
        assert np.all(np.diff(frames.t) > 0)
        assert np.all(np.isfinite(frames.q)) and np.all(np.isfinite(frames.q_des))
        assert source.urdf is not None and '<robot' in source.urdf
    finally:
        source.stop()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) listening on ``port``."""
    found = []
    for table in ('/proc/net/tcp', '/proc/net/tcp6'):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(':')
            if state == '0A' and int(hex_port, 16) == port:
                found.append(address)
    return found


def _non_loopback_addresses() -> list[str]:
    out = subprocess.run(['hostname', '-I'], capture_output=True, text=True).stdout.split()
    return [a for a in out if ':' not in a and not a.startswith('127.')]


class _Chromium:
    """Headless Chromium driven over the DevTools protocol (one page)."""

    def __init__(self, profile: Path):
        from websockets.sync.client import connect

        self.process = subprocess.Popen(
            [
                str(CHROMIUM),
                *CHROMIUM_FLAGS,
                f'--user-data-dir={profile}',
                f'--window-size={WINDOW[0]},{WINDOW[1]}',
                '--remote-debugging-port=0',
                'about:blank',
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        port = None
        for line in self.process.stderr:
            match = re.search(r'DevTools listening on ws://127\.0\.0\.1:(\d+)/', line)
            if match:
                port = int(match.group(1))
                break
        assert port, 'chromium did not start its DevTools endpoint'
        targets = json.load(urllib.request.urlopen(f'http://127.0.0.1:{port}/json/list'))
        page = next(t for t in targets if t['type'] == 'page')
        self._ws = connect(page['webSocketDebuggerUrl'], max_size=None, open_timeout=30)
        self._id = 0
        self.call(
            'Emulation.setDeviceMetricsOverride',
            width=WINDOW[0],
            height=WINDOW[1],
            deviceScaleFactor=1,
            mobile=False,
        )

    def call(self, method: str, **params):
        self._id += 1
        self._ws.send(json.dumps({'id': self._id, 'method': method, 'params': params}))
        while True:
            reply = json.loads(self._ws.recv(timeout=120))
            if reply.get('id') == self._id:
                assert 'error' not in reply, reply
                return reply['result']

    def evaluate(self, expression: str):
        return self.call('Runtime.evaluate', expression=expression, returnByValue=True)[
            'result'
        ].get('value')

    def close_notifications(self) -> int:
        """Dismiss viser's notices ("Software WebGL rendering detected" covers the scene)."""
        return self.evaluate(
            '(() => { const b = [...document.querySelectorAll('
            "'.mantine-Notification-root button')]; b.forEach(x => x.click());"
            ' return b.length; })()'
        )

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = base64.b64decode(self.call('Page.captureScreenshot', format='png')['data'])
        return np.asarray(Image.open(BytesIO(data)).convert('RGB')).astype(int)

    def close(self) -> None:
        self._ws.close()
        self.process.terminate()
        try:
            self.process.wait(10)
        except subprocess.TimeoutExpired:
            self.process.kill()


def _masks(image: np.ndarray) -> dict[str, np.ndarray]:
    """Pixels of the arm's blue, the disturbance red, the deflection orange; scene region."""
    x0, y0, x1, y1 = SCENE_BOX
    r, g, b = (image[y0:y1, x0:x1, c] for c in range(3))
    return {
        'blue': (b > 150) & (b > r + 60) & (b > g + 30),
        'red': (r > 150) & (r > g + 60) & (np.abs(g - b) < 40),
        'orange': (r > 180) & (g > b + 30) & (r > g + 20),
    }


def _render(browser: _Chromium, url: str, timeout_s: float = 90) -> np.ndarray:
    """Load ``url`` and return a screenshot once the arm is drawn and the image settled."""
    browser.call('Page.navigate', url=url)
    deadline = time.monotonic() + timeout_s
    previous = None
    while time.monotonic() < deadline:
        time.sleep(1.0)
        browser.close_notifications()
        image = browser.screenshot()
        if (
            _masks(image)['blue'].sum() > 500
            and previous is not None
            and np.abs(image - previous).max() == 0
        ):
            return image
        previous = image
    raise AssertionError(
        f'{url}: the arm was not drawn within {timeout_s} s '
        f'({_masks(previous)["blue"].sum()} blue pixels)'
    )


def _start_view(bag: Path, port: int, t_s: float, env) -> subprocess.Popen:
    return subprocess.Popen(
        [
            str(TWIN),
            'view',
            '--bag',
            str(bag),
            '--port',
            str(port),
            '--start-time',
            str(t_s),
            '--paused',
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_listening(process: subprocess.Popen, port: int, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while not _listening(port):
        assert process.poll() is None, process.stderr.read()[-3000:]
        assert time.monotonic() < deadline, f'twin view: port {port} not listening'
        time.sleep(0.2)


@pytest.mark.skipif(
    not CHROMIUM.exists(), reason='needs /usr/bin/chromium (scripts/setup as root)'
)
def test_view_page_draws_the_arm_moving_on_loopback_only(bag, env, tmp_path):
    ports = (_free_port(), _free_port())
    views = [
        _start_view(bag, port, t, env) for port, t in zip(ports, (T_EARLY, T_LATE), strict=True)
    ]
    browser = None
    try:
        for view, port in zip(views, ports, strict=True):
            _wait_listening(view, port)
            # Loopback only: 127.0.0.1:P listens, no wildcard (0.0.0.0 or ::) socket.
            assert _listening(port) == ['0100007F'], _listening(port)
            for address in _non_loopback_addresses():
                with pytest.raises(OSError):
                    socket.create_connection((address, port), timeout=2).close()
            page = urllib.request.urlopen(f'http://127.0.0.1:{port}/', timeout=10).read()
            assert b'<html' in page.lower()

        browser = _Chromium(tmp_path / 'chromium-profile')
        early = _render(browser, f'http://127.0.0.1:{ports[0]}/')
        late = _render(browser, f'http://127.0.0.1:{ports[1]}/')
    finally:
        if browser is not None:
            browser.close()
        for view in views:
            view.terminate()
        for view in views:
            try:
                view.wait(10)
            except subprocess.TimeoutExpired:
                view.kill()
    from PIL import Image

    for name, image in (('early', early), ('late', late)):
        Image.fromarray(image.astype(np.uint8)).save(tmp_path / f'{name}.png')
    m_early, m_late = _masks(early), _masks(late)
    # The arm is drawn: enough of its blue in the scene, not just a few antialiased pixels.
    assert m_early['blue'].sum() > 2000 and m_late['blue'].sum() > 2000, tmp_path
    # It moved between t = 0.2 s and t = 1.45 s: the blue silhouettes differ widely.
    moved = (m_early['blue'] ^ m_late['blue']).sum()
    assert moved > 1500, (moved, tmp_path)
    x0, y0, x1, y1 = SCENE_BOX
    assert np.abs(early[y0:y1, x0:x1] - late[y0:y1, x0:x1]).mean() > 1.0, tmp_path
    # The disturbance (from t = 1 s) is marked in red only in the late frame.
    assert m_early['red'].sum() < 50 < 300 < m_late['red'].sum(), (
        m_early['red'].sum(),
        m_late['red'].sum(),
        tmp_path,
    )


def test_write_tf_chains_to_the_view_kinematics(bag, tmp_path):
    """``twin view --write-tf``: the copy has every recorded message plus /tf whose chained
    transforms put each link where the view's forward kinematics does (Foxglove needs TF)."""
    from twin_analysis.view.bag_source import frames_from_bag, robot_description_from_bag
    from twin_bringup.bag import bag_info, read_messages

    out = tmp_path / 'with_tf'
    run = subprocess.run(
        [str(TWIN), 'view', '--bag', str(bag), '--write-tf', str(out), '--tf-rate', '50'],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    counts = {t.name: t.count for t in bag_info(out).topics}
    original = {
        t.name: t.count for t in bag_info(bag).topics if t.name not in ('/tf', '/tf_static')
    }  # the recorder's, at every tick
    assert {k: v for k, v in counts.items() if k in original} == original
    assert counts['/tf'] == round(RUN_S * 50) and counts['/tf_static'] == 1
    arm = ArmKinematics(robot_description_from_bag(bag))
    frames = frames_from_bag(bag)
    stamp, msg = next((ts, m) for _t, ts, m in read_messages(out, ['/tf']) if ts >= 1_000_000_000)
    X_world = {'base_link': np.eye(4)}
    for tf in msg.transforms:  # parent before child along the chain
        r, t = tf.transform.rotation, tf.transform.translation
        X = np.eye(4)
        w, x, y, z = r.w, r.x, r.y, r.z
        X[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        X[:3, 3] = [t.x, t.y, t.z]
        X_world[tf.child_frame_id] = X_world[tf.header.frame_id] @ X
    expected = arm.link_poses(frames.q[frames.index_at(stamp / 1e9)])
    for link, X in expected.items():
        np.testing.assert_allclose(X_world[link], X, atol=1e-9)
