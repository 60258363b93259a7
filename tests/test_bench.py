"""``twin bench --quick --json``: every key present, values positive and finite or an
explained null (no timing assertions: the machine is shared)."""

import json
import math
import subprocess

from conftest import TWIN
import pytest

pytestmark = pytest.mark.graph  # starts ROS nodes over DDS

KEYS = (
    'plant_rtf',
    'plant_rtf_accurate',
    'mujoco_rtf',
    'plant_cost_vs_mujoco',
    'inprocess_rtf',
    'inprocess_rtf_accurate',
    'graph_rtf',
    'graph_rtf_recording',
    'graph_rtf_recording_separate',
    'graph_rtf_recording_separate_anywhere',
    'rclpy_roundtrip_us',
    'dds_wait_us',
    'fe_modal_s',
    'fe_modal_free_s',
)
NOTE_OF = {
    'plant_rtf': 'plant',
    'plant_rtf_accurate': 'plant_accurate',
    'mujoco_rtf': 'mujoco',
    'plant_cost_vs_mujoco': 'mujoco',
    'inprocess_rtf': 'inprocess',
    'inprocess_rtf_accurate': 'inprocess_accurate',
    'graph_rtf': 'graph',
    'graph_rtf_recording': 'graph_recording',
    'graph_rtf_recording_separate': 'graph_recording_separate',
    'graph_rtf_recording_separate_anywhere': 'graph_recording_separate_anywhere',
    'rclpy_roundtrip_us': 'rclpy_roundtrip',
    'dds_wait_us': 'dds_wait',
    'fe_modal_s': 'fe_modal',
    'fe_modal_free_s': 'fe_modal',
}


def _positive_finite(value) -> bool:
    if isinstance(value, dict):
        return bool(value) and all(_positive_finite(v) for v in value.values())
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def test_quick_bench_writes_every_key(ros_env, tmp_path):
    out = tmp_path / 'bench.json'
    run = subprocess.run(
        [str(TWIN), 'bench', '--quick', '--json', str(out)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    result = json.loads(out.read_text())
    # A measurement below its resolution is an error with exit 1, never a figure.
    assert run.returncode == (1 if result['errors'] else 0), run.stderr[-3000:]
    assert not result['errors'], result['errors']
    for key in KEYS:
        assert key in result, key
        value = result[key]
        if value is None:
            assert result['notes'].get(NOTE_OF[key]), f'{key} is null without a reason'
        else:
            assert _positive_finite(value), (key, value)
    for key in (
        'plant_rtf',
        'mujoco_rtf',
        'inprocess_rtf',
        'graph_rtf',
        'graph_rtf_recording',
        'rclpy_roundtrip_us',
        'dds_wait_us',
    ):
        assert result[key] is not None, (key, result['notes'])
    assert set(result['rclpy_roundtrip_us']) == {'median', 'p90'}
    # Medians with their spread over warm runs.
    for layer in ('plant', 'plant_accurate', 'mujoco', 'inprocess'):
        spread = result['details'][layer]['spread']
        assert spread['runs'] >= 3 and spread['min'] <= spread['median'] <= spread['max']
    for layer in (
        'graph',
        'graph_recording',
        'graph_recording_separate',
        'graph_recording_separate_anywhere',
    ):
        graph = result['details'][layer]
        if graph is not None:  # a null figure has its note (checked above)
            assert graph['spread']['runs'] >= 1 and len(graph['load_average_1min']) == 2
            assert graph['cpu_placement'] is (not layer.endswith('_anywhere')), layer
    # The study ran (reduced with --quick) and names the default the budget picks.
    study = result['integrator_study']
    assert study['default'] == 'rosenbrock_w/1', study
    # The MJCF is the same arm: both models agree on a short motion.
    mujoco = result['details']['mujoco']
    assert mujoco['max_abs_dq_vs_plant_rad'] < 1e-3 * max(mujoco['motion_rad'], 1e-3)
    # Real time: fractions of the periods, and the bare loop's floor beside every run.
    for key in (
        'realtime_late_fraction',
        'realtime_safe_fraction',
        'realtime_stale_fraction',
        'realtime_late_floor_fraction',
    ):
        value = result[key]
        assert (value is None and result['notes'].get('realtime')) or 0 <= value <= 1, key
    realtime = result['details']['realtime']
    if realtime is not None:
        assert len(realtime['floor_late_fractions']) == len(realtime['late_fractions']) >= 1
        assert 'late periods of a bare loop' in run.stdout
    assert 'plant alone' in run.stdout and 'rclpy round trip' in run.stdout
    assert 'rclpy wait set' in run.stdout
    assert result['machine']['nproc'] >= 1
    assert all(v > 0 for v in result['machine']['python_loop_s'].values())
    assert 'M-step Python loop took' in run.stdout + run.stderr


def test_measurement_below_resolution_is_an_error():
    import pytest
    from twin_analysis.bench import MIN_TIMED_S, BenchResolutionError, resolved

    assert resolved('layer', MIN_TIMED_S) == MIN_TIMED_S
    for seconds in (0.0, 1e-9, MIN_TIMED_S / 2, float('nan')):
        with pytest.raises(
            BenchResolutionError, match='layer: timed span .* below the resolution'
        ):
            resolved('layer', seconds)
