"""The viser page: the arm in 3D, the reference ghost, the exaggerated deflection, the
disturbance marker, and uPlot charts of q vs. q_des, error, torques and deflection.

Served on ``host`` (loopback by default; :func:`serve` refuses any other address). One
loop in the calling thread redraws at ``REDRAW_HZ`` from a *source*: a bag's
:class:`~twin_analysis.view.frames.Frames` (play, pause, scrub) or a live source's ring
buffer (:mod:`.live_source`), whose ``urdf`` may replace the drawn arm when the graph's
``/robot_description`` arrives.
"""

from dataclasses import dataclass
import time

import numpy as np
import viser

from twin_analysis.loopback import check_loopback
from twin_analysis.view.frames import Frames
from twin_analysis.view.scene import (
    ArmKinematics,
    deflected_pose,
    rotation_to_wxyz,
    rotation_z_to,
)

REDRAW_HZ = 30.0
PLOT_HZ = 8.0
PLOT_POINTS = 400
PLOTS_WIDTH_PX = 420
# Arms: what they show, colour (RGB), opacity (None = opaque).
ARM_STYLE = {
    'actual': ((31, 94, 214), None),  # q: the link angles
    'reference': ((40, 170, 70), 0.3),  # q_des: ghost
    'deflected': ((245, 140, 20), 0.55),  # q + s (theta - q)
}
DISTURBANCE_RGB = (220, 20, 20)
ARROW_M_PER_NM = 0.012
JOINT_COLORS = (
    '#1f77b4',
    '#ff7f0e',
    '#2ca02c',
    '#d62728',
    '#9467bd',
    '#8c564b',
    '#e377c2',
    '#7f7f7f',
    '#bcbd22',
    '#17becf',
)
SCALE_CHOICES = ('auto', '1', '10', '100', '1000')
AUTO_SCALE_TARGET_RAD = 0.35
AUTO_SCALE_MAX = 1000.0


class ViewError(ValueError):
    """A view option out of range (non-loopback host, bad time, bad port)."""


def auto_deflection_scale(deflection: np.ndarray) -> float:
    """Magnification ``s`` (1-2-5 steps, 1..1000) that makes ``max |s (theta - q)|`` about
    ``AUTO_SCALE_TARGET_RAD``: visible for gravity-sized and for 10 N m deflections."""
    peak = float(np.nanmax(np.abs(deflection))) if np.size(deflection) else 0.0
    if not peak > 0:
        return AUTO_SCALE_MAX
    raw = min(max(AUTO_SCALE_TARGET_RAD / peak, 1.0), AUTO_SCALE_MAX)
    decade = 10.0 ** np.floor(np.log10(raw))
    step = max(m for m in (1.0, 2.0, 5.0) if m * decade <= raw * (1 + 1e-9))
    return step * decade


def _arrow_points(length_m: float) -> np.ndarray:
    return np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, length_m]]], dtype=np.float32)


class ArmDrawing:
    """Scene nodes of the three arms, the joint markers and the disturbance arrows."""

    def __init__(self, server: viser.ViserServer, kinematics: ArmKinematics):
        self.kinematics = kinematics
        self._server = server
        self._frames: dict[str, dict[str, viser.FrameHandle]] = {}
        self._handles = []
        for arm, (rgb, opacity) in ARM_STYLE.items():
            frames = {}
            for i, visual in enumerate(kinematics.visuals):
                if visual.link not in frames:
                    frames[visual.link] = self._add(
                        server.scene.add_frame(f'/{arm}/{visual.link}', show_axes=False)
                    )
                self._add_visual(f'/{arm}/{visual.link}/v{i}', visual, rgb, opacity)
            self._frames[arm] = frames
        n = kinematics.nq
        self._joint_markers = [
            self._add(
                server.scene.add_icosphere(
                    f'/actual_joints/j{j}', radius=0.014, color=(60, 60, 70)
                )
            )
            for j in range(n)
        ]
        self._arrows, self._labels = [], []
        for j in range(n):
            frame = self._add(
                server.scene.add_frame(f'/disturbance/j{j}', show_axes=False, visible=False)
            )
            self._arrows.append(
                (
                    frame,
                    self._add(
                        server.scene.add_arrows(
                            f'/disturbance/j{j}/arrow',
                            _arrow_points(0.1),
                            DISTURBANCE_RGB,
                            shaft_radius=0.005,
                            head_radius=0.012,
                            head_length=0.025,
                        )
                    ),
                )
            )
            self._add(
                server.scene.add_icosphere(
                    f'/disturbance/j{j}/joint', radius=0.02, color=DISTURBANCE_RGB, opacity=0.8
                )
            )
            self._labels.append(
                self._add(
                    server.scene.add_label(
                        f'/disturbance/j{j}/label', '', position=(0.0, 0.0, 0.0), visible=True
                    )
                )
            )

    def _add(self, handle):
        self._handles.append(handle)
        return handle

    def _add_visual(self, name, visual, rgb, opacity) -> None:
        X = visual.X_link_visual
        pose = dict(wxyz=rotation_to_wxyz(X[:3, :3]), position=X[:3, 3])
        scene = self._server.scene
        if visual.shape == 'cylinder':
            radius, length = visual.size
            self._add(
                scene.add_cylinder(
                    name, radius=radius, height=length, color=rgb, opacity=opacity, **pose
                )
            )
        elif visual.shape == 'box':
            self._add(
                scene.add_box(name, dimensions=visual.size, color=rgb, opacity=opacity, **pose)
            )
        else:
            self._add(
                scene.add_icosphere(
                    name, radius=visual.size[0], color=rgb, opacity=opacity, **pose
                )
            )

    def remove(self) -> None:
        for handle in reversed(self._handles):
            handle.remove()
        self._handles.clear()

    def _pose_arm(self, arm: str, q: np.ndarray) -> None:
        for link, X in self.kinematics.link_poses(q).items():
            frame = self._frames[arm][link]
            frame.position = X[:3, 3]
            frame.wxyz = rotation_to_wxyz(X[:3, :3])

    def show(
        self, q, q_des, theta, tau_ext, scale: float, show_reference: bool, show_deflected: bool
    ) -> None:
        self._pose_arm('actual', q)
        positions, axes = self.kinematics.joint_frames(q)
        for marker, p in zip(self._joint_markers, positions, strict=True):
            marker.position = p
        for j, ((frame, _arrow), label) in enumerate(zip(self._arrows, self._labels, strict=True)):
            tau = float(tau_ext[j]) if j < len(tau_ext) and np.isfinite(tau_ext[j]) else 0.0
            frame.visible = tau != 0.0
            if tau != 0.0:
                length = float(np.clip(abs(tau) * ARROW_M_PER_NM, 0.04, 0.25))
                frame.position = positions[j]
                frame.wxyz = rotation_to_wxyz(rotation_z_to(np.sign(tau) * axes[j]))
                _frame, arrow = self._arrows[j]
                points = _arrow_points(length)
                if not np.array_equal(points, arrow.points):
                    arrow.points = points
                label.position = (0.0, 0.0, length * 1.1)
                label.text = f'disturbance {tau:+.1f} N m on {self.kinematics.joint_names[j]}'
        for arm, visible in (('reference', show_reference), ('deflected', show_deflected)):
            for frame in self._frames[arm].values():
                frame.visible = visible
        if show_reference and np.all(np.isfinite(q_des)):
            self._pose_arm('reference', q_des)
        if show_deflected and np.all(np.isfinite(theta)):
            self._pose_arm('deflected', deflected_pose(q, theta, scale))


def _series(label: str, color: str, dash: bool = False, scale: str = 'y') -> dict:
    out = {'label': label, 'stroke': color, 'width': 1.5, 'scale': scale}
    if dash:
        out['dash'] = [6, 4]
    return out


def _plot_data(t: np.ndarray, *columns: np.ndarray) -> tuple[np.ndarray, ...]:
    if not len(t):
        return (np.zeros(1),) + tuple(np.full(1, np.nan) for _ in columns)
    return (t,) + tuple(np.asarray(c, dtype=float) for c in columns)


class Plots:
    """Four uPlot charts over a time window ending at the displayed time."""

    def __init__(self, gui, joint_names: tuple[str, ...]):
        self._names = joint_names
        x = {'label': 't [s]'}
        common = dict(
            aspect=2.2, scales={'x': {'time': False}}, legend={'show': True, 'live': False}
        )
        empty = _plot_data(np.zeros(0), np.zeros(0), np.zeros(0))
        self.position = gui.add_uplot(
            empty,
            (x, _series('q', JOINT_COLORS[0]), _series('q_d', '#222222', dash=True)),
            title='joint1: q, q_d [rad]',
            **common,
        )
        all_joints = (x,) + tuple(
            _series(n.replace('joint', 'j'), JOINT_COLORS[i % len(JOINT_COLORS)])
            for i, n in enumerate(joint_names)
        )
        n_joints = len(joint_names)
        self.error = gui.add_uplot(
            _plot_data(np.zeros(0), *([np.zeros(0)] * n_joints)),
            all_joints,
            title='error q_d - q [mrad]',
            **common,
        )
        self.torque = gui.add_uplot(
            empty,
            (x, _series('tau_joint', JOINT_COLORS[0]), _series('tau_ext', '#dc1414', dash=True)),
            title='joint1: torque [N m]',
            **common,
        )
        self.deflection = gui.add_uplot(
            _plot_data(np.zeros(0), *([np.zeros(0)] * n_joints)),
            all_joints,
            title='deflection theta - q [mrad]',
            **common,
        )

    def update(self, window: Frames, joint: int) -> None:
        name, color = self._names[joint], JOINT_COLORS[joint % len(JOINT_COLORS)]
        t = window.t
        self.position.title = f'{name}: q, q_d [rad]'
        self.position.data = _plot_data(t, window.q[:, joint], window.q_des[:, joint])
        self.position.series = (
            {'label': 't [s]'},
            _series('q', color),
            _series('q_d', '#222222', dash=True),
        )
        self.error.data = _plot_data(t, *(1e3 * window.error.T))
        self.torque.title = f'{name}: torque [N m]'
        self.torque.data = _plot_data(t, window.tau_joint[:, joint], window.tau_ext[:, joint])
        self.torque.series = (
            {'label': 't [s]'},
            _series('tau_joint', color),
            _series('tau_ext', '#dc1414', dash=True),
        )
        self.deflection.data = _plot_data(t, *(1e3 * window.deflection.T))


@dataclass
class ViewOptions:
    host: str = '127.0.0.1'
    port: int = 8080
    start_time_s: float | None = None
    paused: bool = False
    rate: float = 1.0
    window_s: float = 3.0


class ViewApp:
    """The page and its redraw loop; ``source`` is a bag's frames or a live source."""

    def __init__(self, source, urdf: str, options: ViewOptions, title: str):
        check_loopback(options.host)
        if not (1 <= options.port <= 65535):
            raise ViewError(f'port: expected 1..65535, found {options.port}')
        self.source, self.options = source, options
        self.server = viser.ViserServer(host=options.host, port=options.port, verbose=False)
        self.server.gui.configure_theme(
            control_width='large', show_share_button=False, dark_mode=False
        )
        self.server.scene.set_up_direction('+z')
        self.server.scene.add_grid(
            '/ground', width=0.8, height=0.8, cell_size=0.05, section_size=0.2, plane='xy'
        )
        camera = self.server.initial_camera
        camera.position, camera.look_at = (0.52, -0.12, 0.30), (0.0, 0.0, 0.15)
        self._urdf = urdf
        self.drawing = ArmDrawing(self.server, ArmKinematics(urdf))
        self._build_gui(title)
        self.server.gui.main_panel.dock_right()
        panel = self.server.gui.add_panel()
        with panel.add_tab('Plots'):
            self.plots = Plots(self.server.gui, self.drawing.kinematics.joint_names)
        panel.dock_left()
        panel.set_width(PLOTS_WIDTH_PX)
        self._last_plot = 0.0
        self._shown = None
        self._plotted = None

    # --- GUI ---------------------------------------------------------------------------
    def _build_gui(self, title: str) -> None:
        gui = self.server.gui
        self.status = gui.add_markdown(f'**{title}**')
        live = self.source.live
        frames = None if live else self.source.snapshot()
        with gui.add_folder('Playback' if not live else 'Live'):
            if live:
                self.pause = gui.add_checkbox('Pause display', False)
                self.time_slider = None
            else:
                t0, t1 = float(frames.t[0]), float(frames.t[-1])
                start = t0 if self.options.start_time_s is None else self.options.start_time_s
                if not (t0 <= start <= t1):
                    raise ViewError(
                        f'start time: expected {t0:.3f}..{t1:.3f} s, found {start:.3f}'
                    )
                self.time_slider = gui.add_slider('t [s]', t0, t1, 0.001, start)
                self.play = gui.add_button('Pause' if not self.options.paused else 'Play')
                self.speed = gui.add_dropdown(
                    'Speed',
                    ('0.1', '0.25', '0.5', '1', '2'),
                    initial_value=_speed_label(self.options.rate),
                )
                self.loop = gui.add_checkbox('Loop', True)
                self._playing = not self.options.paused
                self._t = start

                @self.play.on_click
                def _(_event) -> None:
                    self._playing = not self._playing
                    self.play.label = 'Pause' if self._playing else 'Play'

                @self.time_slider.on_update
                def _(_event) -> None:
                    if abs(self.time_slider.value - self._t) > 1e-9:
                        self._t = float(self.time_slider.value)

        with gui.add_folder('Display'):
            self.show_reference = gui.add_checkbox('Reference ghost (green)', True)
            self.show_deflected = gui.add_checkbox('Deflection arm (orange)', True)
            self.scale = gui.add_dropdown(
                'Deflection scale s', SCALE_CHOICES, initial_value='auto'
            )
            self.window = gui.add_slider('Plot window [s]', 0.5, 20.0, 0.5, self.options.window_s)
            self.joint = gui.add_dropdown(
                'Plot joint',
                self.drawing.kinematics.joint_names,
                initial_value=self.drawing.kinematics.joint_names[
                    min(1, self.drawing.kinematics.nq - 1)
                ],
            )
        self.legend = gui.add_markdown('')

    # --- loop ----------------------------------------------------------------------------
    def _current(self, frames: Frames, dt_s: float) -> float:
        if self.source.live:
            return float(frames.t[-1])
        if self._playing:
            self._t += dt_s * float(self.speed.value)
            if self._t > frames.t[-1]:
                self._t = float(frames.t[0]) if self.loop.value else float(frames.t[-1])
                if not self.loop.value:
                    self._playing = False
                    self.play.label = 'Play'
            self.time_slider.value = round(self._t, 3)
        return self._t

    def _maybe_rebuild(self) -> None:
        urdf = getattr(self.source, 'urdf', None)
        if urdf and urdf != self._urdf:
            kinematics = ArmKinematics(urdf)
            self.drawing.remove()
            self.drawing = ArmDrawing(self.server, kinematics)
            self._urdf = urdf

    def step(self, dt_s: float) -> None:
        """One redraw: pick the frame to show, pose the arms, refresh text and plots."""
        if self.source.live:
            self._maybe_rebuild()
            if self.pause.value:
                return
        frames = self.source.snapshot()
        if not len(frames):
            self.status.content = (
                f'**{self.source.describe()}**  \nwaiting for '
                '/joint_states, /motor_states, /reference ...'
            )
            return
        t = self._current(frames, dt_s)
        i = frames.index_at(t)
        q, theta, q_des = frames.q[i], frames.theta[i], frames.q_des[i]
        tau_ext = frames.tau_ext[i]
        deflection = frames.deflection[i]
        s = (
            auto_deflection_scale(deflection)
            if self.scale.value == 'auto'
            else float(self.scale.value)
        )
        key = (
            len(frames),
            float(frames.t[i]),
            s,
            self.show_reference.value,
            self.show_deflected.value,
            id(self.drawing),
        )
        if key == self._shown:
            return  # nothing new: leave the page alone (software WebGL redraws are costly)
        self._shown = key
        with self.server.atomic():
            self.drawing.show(
                q, q_des, theta, tau_ext, s, self.show_reference.value, self.show_deflected.value
            )
        names = self.drawing.kinematics.joint_names
        active = [
            f'{tau:+.1f} N m on {names[j]}'
            for j, tau in enumerate(tau_ext)
            if np.isfinite(tau) and tau != 0.0
        ]
        self.status.content = (
            f'**{self.source.describe()}**  \n'
            f't = {frames.t[i]:.3f} s of {frames.t[0]:.3f}..{frames.t[-1]:.3f} s  \n'
            + (
                '<span style="color:#dc1414">**disturbance: ' + ', '.join(active) + '**</span>'
                if active
                else 'no disturbance'
            )
        )
        defl = ' '.join(f'{1e3 * d:+.3f}' for d in deflection)
        self.legend.content = (
            'Blue: link angles q. Green ghost: reference q_d. Orange: '
            f'**q + s (theta - q), s = {s:g}** (elastic deflection magnified {s:g}x). '
            'Red arrow: external torque about the joint axis '
            f'({ARROW_M_PER_NM * 1e3:g} mm per N m).  \n'
            f'theta - q [mrad]: {defl}'
        )

    def _update_plots(self) -> None:
        frames = self.source.snapshot()
        key = (self._shown, float(self.window.value), self.joint.value)
        now = time.monotonic()
        if not len(frames) or key == self._plotted or now - self._last_plot < 1.0 / PLOT_HZ:
            return
        self._plotted, self._last_plot = key, now
        i = frames.index_at(self._shown[1])
        window = frames.window(float(frames.t[i]), float(self.window.value), PLOT_POINTS)
        self.plots.update(window, self.drawing.kinematics.joint_names.index(self.joint.value))

    def run(self, should_stop=lambda: False) -> None:
        last = time.monotonic()
        period = 1.0 / REDRAW_HZ
        while not should_stop():
            now = time.monotonic()
            self.step(now - last)
            if self._shown is not None:
                self._update_plots()
            last = now
            time.sleep(max(0.0, period - (time.monotonic() - now)))

    def stop(self) -> None:
        self.server.stop()


def _speed_label(rate: float) -> str:
    for label in ('0.1', '0.25', '0.5', '1', '2'):
        if abs(float(label) - rate) < 1e-9:
            return label
    raise ViewError(f'rate: expected one of 0.1, 0.25, 0.5, 1, 2, found {rate}')


class BagFrames:
    """A bag as a view source: all frames at once."""

    live = False

    def __init__(self, frames: Frames, name: str):
        if not len(frames):
            raise ViewError(f'{name}: no frames')
        self._frames, self._name = frames, name

    def snapshot(self) -> Frames:
        return self._frames

    def describe(self) -> str:
        return f'bag {self._name}'
