"""Foundation: the parameter set, the generated URDF and the Pinocchio model."""

import subprocess

from conftest import TWIN
import numpy as np
import pinocchio as pin
import pytest
from twin_common.params_file import ParamsError, read_node_params, write_params_file
from twin_description.robot_description import Payload, build_model, urdf_from_structure
from twin_description.structure import StructuralParams


@pytest.fixture(scope='module')
def model(structure):
    return build_model(structure)


def test_urdf_loads_with_six_dof_and_paper_mass(structure, model):
    assert model.nq == model.nv == 6
    assert [model.names[i] for i in range(1, 7)] == list(structure.joint_names)
    assert sum(inertia.mass for inertia in model.inertias) == pytest.approx(0.604, abs=1e-12)
    assert model.existFrame('tool0')
    # Kinematic assumption: upright arm, tool height = sum of Table 1 lengths.
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(6))
    tool = data.oMf[model.getFrameId('tool0')].translation
    np.testing.assert_allclose(tool, [0, 0, structure.link_length_m.sum()], atol=1e-12)


def test_mass_matrix_symmetric_positive_definite(model):
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(-np.pi, np.pi, 6)
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(M, M.T, atol=0)
        assert np.linalg.eigvalsh(M).min() > 0
        # RNEA with zero velocity and unit accelerations reproduces M's columns plus G.
        gravity = pin.computeGeneralizedGravity(model, data, q)
        for j in range(6):
            tau = pin.rnea(model, data, q, np.zeros(6), np.eye(6)[j])
            np.testing.assert_allclose(tau - gravity, M[:, j], atol=1e-12)


def test_gravity_is_gradient_of_potential_energy(model):
    data = model.createData()
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 6)
        grad = np.empty(6)
        for j in range(6):
            dq = np.eye(6)[j] * h
            grad[j] = (
                pin.computePotentialEnergy(model, data, q + dq)
                - pin.computePotentialEnergy(model, data, q - dq)
            ) / (2 * h)
        np.testing.assert_allclose(
            pin.computeGeneralizedGravity(model, data, q), grad, rtol=1e-6, atol=1e-10
        )


def test_payload_adds_its_mass_at_the_tool(structure):
    model = build_model(structure, Payload(mass_kg=5.0))
    assert sum(inertia.mass for inertia in model.inertias) == pytest.approx(5.604)


def test_params_file_round_trips(structure, tmp_path):
    out = tmp_path / 'roundtrip.yaml'
    write_params_file(out, {'/**': structure.to_params()}, header='round trip')
    again = StructuralParams.from_files(out)
    assert again == structure
    assert read_node_params([out], 'plant_node') == structure.to_params()


def test_node_section_overrides_wildcard(tmp_path, paper_params_path):
    override = tmp_path / 'override.yaml'
    override.write_text('plant_node:\n  ros__parameters:\n    gravity_m_s2: 1.5\n')
    assert read_node_params([paper_params_path, override], 'plant_node')['gravity_m_s2'] == 1.5
    assert read_node_params([paper_params_path, override], 'other')['gravity_m_s2'] == 9.81


def _with(paper_params_path, tmp_path, old: str, new: str):
    text = paper_params_path.read_text()
    assert old in text
    bad = tmp_path / 'bad.yaml'
    bad.write_text(text.replace(old, new, 1))
    return bad


@pytest.mark.parametrize(
    ('old', 'new', 'match'),
    [
        (
            'mass_kg: [0.117',
            'mass_kg: [-0.117',
            r"'link.mass_kg'\[0\]: expected a finite value > 0",
        ),
        (
            'inertia_yy_kgm2: [9.108e-5',
            'inertia_yy_kgm2: [0.0',
            r"'link.inertia_yy_kgm2'\[0\]: expected a finite value > 0",
        ),
        ('length_m: [0.059, ', 'length_m: [', r"'link.length_m': expected 6 values, found 5"),
        ('    gravity_m_s2: 9.81\n', '', r"'gravity_m_s2': missing"),
    ],
)
def test_bad_values_name_file_and_key(paper_params_path, tmp_path, old, new, match):
    bad = _with(paper_params_path, tmp_path, old, new)
    with pytest.raises(ParamsError, match=match) as info:
        StructuralParams.from_files(bad)
    assert str(bad) in str(info.value)


def test_urdf_of_a_bad_set_is_never_generated(paper_params_path, tmp_path):
    bad = _with(paper_params_path, tmp_path, 'mass_kg: [0.117', 'mass_kg: [nan')
    with pytest.raises(ParamsError):
        urdf_from_structure(StructuralParams.from_files(bad))


@pytest.mark.graph  # runs the twin CLI in a subprocess
@pytest.mark.parametrize('content', [None, 'joint: [unclosed\n', '- just\n- a list\n'])
def test_cli_reports_missing_or_malformed_file_in_one_line(tmp_path, content):
    path = tmp_path / 'params.yaml'
    if content is not None:
        path.write_text(content)
    out = tmp_path / 'arm.urdf'
    run = subprocess.run(
        [str(TWIN), 'urdf', '--params', str(path), '--out', str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 2
    lines = [line for line in run.stderr.splitlines() if not line.startswith('[setup]')]
    assert len(lines) == 1, run.stderr
    assert str(path) in lines[0] and 'Traceback' not in run.stderr
    assert not out.exists()


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_cli_names_the_bad_key(paper_params_path, tmp_path):
    bad = _with(
        paper_params_path, tmp_path, 'inertia_zz_kgm2: [3.826e-5', 'inertia_zz_kgm2: [-3.826e-5'
    )
    run = subprocess.run(
        [str(TWIN), 'params', '--params', str(bad)], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 2
    assert "'link.inertia_zz_kgm2'[0]" in run.stderr and str(bad) in run.stderr
    assert 'Traceback' not in run.stderr


def _shipped_params_files() -> list:
    from conftest import ROOT

    return sorted(
        p
        for p in (ROOT / 'ws/src').glob('*/config/**/*.yaml')
        if 'ros__parameters' in p.read_text() and 'sweeps' not in p.parts
    )


@pytest.mark.parametrize('path', _shipped_params_files(), ids=lambda p: p.name)
def test_every_shipped_params_file_parses_in_rcl(path):
    """rcl's own YAML parser (not PyYAML) must accept it: it reads a bare ``y`` as a bool."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(path)])
    rclpy.try_shutdown(context=context)


def test_written_params_files_quote_rcl_booleans(structure, tmp_path):
    import rclpy
    from rclpy.context import Context

    out = tmp_path / 'written.yaml'
    write_params_file(out, {'/**': structure.to_params()})
    context = Context()
    rclpy.init(context=context, args=['--ros-args', '--params-file', str(out)])
    rclpy.try_shutdown(context=context)
    assert StructuralParams.from_files(out).joint_axes == structure.joint_axes
