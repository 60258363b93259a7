"""The Foxglove layout of the twin: the arm in 3D beside plots of ``e``, ``tau`` and
``theta - q`` per joint, built with ``foxglove.layouts``. Pure.

The 3D panel draws the URDF from ``/robot_description`` at the ``/tf`` frames (the
bridge serves both live; the recorder writes both into every bag). A user script in the
layout, ``twin signals``, computes per joint ``e = q_d - q`` (``/reference`` minus
``/joint_states``), ``tau`` (``/effort_command``) and ``theta - q`` (``/motor_states``
minus ``/joint_states``) and publishes them on ``/twin/signals`` inside Foxglove, which
the plots read. It emits at each ``/joint_states`` message with the newest message of
the other topics (at most one tick apart).
"""

import json

import foxglove.layouts as fl

SIGNALS_TOPIC = '/twin/signals'
# (field of /twin/signals, panel title)
PLOTS = (
    ('error', 'tracking error e = q_d - q [rad]'),
    ('tau', 'motor torque command tau [N m]'),
    ('deflection', 'joint deflection theta - q [rad]'),
)

_SCRIPT = """// twin signals: e = q_d - q, tau, theta - q per joint (docs/foxglove.md).
import { Input } from "./types";

type Output = { error: number[]; tau: number[]; deflection: number[] };

export const inputs = ["/joint_states", "/motor_states", "/reference", "/effort_command"];
export const output = "OUTPUT_TOPIC";

let theta: number[] = [];
let qDes: number[] = [];
let tau: number[] = [];

export default function script(
  event: Input<"/joint_states"> | Input<"/motor_states"> | Input<"/reference">
    | Input<"/effort_command">,
): Output | undefined {
  const m = event.message as any;
  if (event.topic === "/motor_states") { theta = Array.from(m.position); return undefined; }
  if (event.topic === "/effort_command") { tau = Array.from(m.effort); return undefined; }
  if (event.topic === "/reference") {
    qDes = m.points.length > 0 ? Array.from(m.points[0].positions) : [];
    return undefined;
  }
  const q: number[] = Array.from(m.position);
  return {
    error: q.map((v, i) => (i < qDes.length ? qDes[i] - v : NaN)),
    tau: q.map((_v, i) => (i < tau.length ? tau[i] : NaN)),
    deflection: q.map((v, i) => (i < theta.length ? theta[i] - v : NaN)),
  };
}
""".replace('OUTPUT_TOPIC', SIGNALS_TOPIC)


def twin_layout(joint_names: list[str], root_frame: str) -> fl.Layout:
    """The layout for an arm with ``joint_names``, the 3D view following ``root_frame``."""
    three_d = fl.ThreeDeePanel(
        title='arm (URDF at /tf)',
        config=fl.ThreeDeeConfig(
            follow_tf=root_frame,
            layers={
                'grid': fl.BaseRendererGridLayerSettings(),
                'urdf': fl.BaseRendererUrdfLayerSettings(
                    label='robot_description', source_type='topic', topic='/robot_description'
                ),
            },
        ),
    )
    plots = [
        fl.SplitItem(
            content=fl.PlotPanel(
                title=title,
                config=fl.PlotConfig(
                    paths=[
                        fl.PlotSeries(value=f'{SIGNALS_TOPIC}.{key}[{i}]', label=name)
                        for i, name in enumerate(joint_names)
                    ]
                ),
            )
        )
        for key, title in PLOTS
    ]
    return fl.Layout(
        content=fl.SplitContainer(
            direction='row',
            items=[
                fl.SplitItem(proportion=1, content=three_d),
                fl.SplitItem(
                    proportion=1, content=fl.SplitContainer(direction='column', items=plots)
                ),
            ],
        ),
        user_scripts={'twin_signals': fl.UserScript(name='twin signals', source_code=_SCRIPT)},
    )


def layout_dict(joint_names: list[str], root_frame: str) -> dict:
    """:func:`twin_layout` as the JSON object Foxglove imports (*Layouts > Import*)."""
    return json.loads(twin_layout(joint_names, root_frame).to_json())
