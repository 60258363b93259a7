"""Frames and robot description from a bag the graph recorded. Pure (rosbags, no rclpy)."""

from pathlib import Path

import numpy as np
from twin_bringup.bag import BagError, read_messages, read_topics

from twin_analysis.view.frames import Frames

_TOPICS = ('/joint_states', '/motor_states', '/reference')
_OPTIONAL = '/disturbance'


def _aligned(series, stamp_ns: np.ndarray, field: str, n_joints: int) -> np.ndarray:
    """``series.<field>`` at the stamps ``stamp_ns`` (NaN rows where the tick is missing)."""
    values = getattr(series, field)[:, :n_joints]
    out = np.full((len(stamp_ns), n_joints), np.nan)
    idx = np.searchsorted(series.stamp_ns, stamp_ns)
    ok = idx < len(series.stamp_ns)
    ok[ok] = series.stamp_ns[idx[ok]] == stamp_ns[ok]
    out[ok, : values.shape[1]] = values[idx[ok]]
    return out


def frames_from_bag(path: str | Path) -> Frames:
    """The view's frames of a bag, one per ``/joint_states`` tick.

    Raises
    ------
    BagError
        The bag is missing, unreadable, or has no ``/joint_states``, ``/motor_states`` or
        ``/reference`` messages.
    """
    series = read_topics(path, list(_TOPICS))
    try:
        series.update(read_topics(path, [_OPTIONAL]))
    except BagError:
        pass  # a bag without the disturbance topic: no external torque
    joint = series['/joint_states']
    stamps, n = joint.stamp_ns, joint.position.shape[1]
    tau_ext = (
        _aligned(series[_OPTIONAL], stamps, 'effort', n)
        if _OPTIONAL in series
        else np.zeros((len(stamps), n))
    )
    return Frames(
        joint.t,
        _aligned(joint, stamps, 'position', n),
        _aligned(series['/motor_states'], stamps, 'position', n),
        _aligned(series['/reference'], stamps, 'position', n),
        _aligned(joint, stamps, 'effort', n),
        np.nan_to_num(tau_ext),
    )


def robot_description_from_bag(path: str | Path) -> str | None:
    """The URDF the graph latched on ``/robot_description``, or None if the bag has none."""
    for _topic, _ts, msg in read_messages(path, ['/robot_description']):
        return msg.data
    return None
