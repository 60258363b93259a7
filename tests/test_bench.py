"""``twin bench --quick --json``: every key present, values positive and finite or an
explained null (no timing assertions: the machine is shared)."""

import json
import math
import subprocess

from conftest import TWIN
import pytest

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

KEYS = ('plant_rtf', 'mujoco_rtf', 'inprocess_rtf', 'graph_rtf', 'graph_rtf_recording',
        'rclpy_roundtrip_us', 'fe_modal_s', 'fe_modal_free_s')
NOTE_OF = {'plant_rtf': 'plant', 'mujoco_rtf': 'mujoco', 'inprocess_rtf': 'inprocess',
           'graph_rtf': 'graph', 'graph_rtf_recording': 'graph_recording',
           'rclpy_roundtrip_us': 'rclpy_roundtrip', 'fe_modal_s': 'fe_modal',
           'fe_modal_free_s': 'fe_modal'}


def _positive_finite(value) -> bool:
    if isinstance(value, dict):
        return bool(value) and all(_positive_finite(v) for v in value.values())
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def test_quick_bench_writes_every_key(ros_env, tmp_path):
    out = tmp_path / 'bench.json'
    run = subprocess.run([str(TWIN), 'bench', '--quick', '--json', str(out)], env=ros_env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    result = json.loads(out.read_text())
    for key in KEYS:
        assert key in result, key
        value = result[key]
        if value is None:
            assert result['notes'].get(NOTE_OF[key]), f'{key} is null without a reason'
        else:
            assert _positive_finite(value), (key, value)
    for key in ('plant_rtf', 'mujoco_rtf', 'inprocess_rtf', 'graph_rtf', 'graph_rtf_recording',
                'rclpy_roundtrip_us'):
        assert result[key] is not None, (key, result['notes'])
    assert set(result['rclpy_roundtrip_us']) == {'median', 'p90'}
    # The MJCF is the same arm: both models agree on a short motion.
    mujoco = result['details']['mujoco']
    assert mujoco['max_abs_dq_vs_plant_rad'] < 1e-3 * max(mujoco['motion_rad'], 1e-3)
    assert 'plant alone' in run.stdout and 'rclpy round trip' in run.stdout
    assert result['machine']['nproc'] >= 1
