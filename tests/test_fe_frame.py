"""Issue 7: the 3D Timoshenko frame model (``fe_params.frame``) and ``twin fe frame``.

Verification against closed-form beam theory (statics, bending/axial/torsional frequencies),
consistency identities (rigid-body modes, mass, symmetry, frame invariance), and the arm:
eq. 27 by prescribed rotation, modes, CLI and input validation.
"""

import argparse
import json
import math

from fe_params.frame import (
    DOWN,
    arm_geometry,
    beam_rotation,
    build_cantilever,
    build_frame,
    joint_stiffness_large_rotation,
    link_sections,
    timoshenko_beam_matrices,
)
from fe_params.frame_sections import (
    BeamSection,
    FrameError,
    IsotropicMaterial,
    cowper_shear_factor,
)
import numpy as np
import pytest
from twin_common.params_file import ParamsError, read_node_params
import yaml

ALUMINIUM = IsotropicMaterial(density_kg_m3=2770.0, youngs_modulus_pa=7.16e10, poisson_ratio=0.33)
BETA_L = (1.8751, 4.6941, 7.8548)
BENT_Q = (0.3, 1.2, -0.5, 0.4, 0.7, 0.2)


def _axis_index(direction: str) -> int:
    return 'xyz'.index(direction)


@pytest.fixture(scope='module')
def arm(structure):
    return build_frame(structure, ALUMINIUM)


@pytest.fixture(scope='module')
def bent_arm(structure):
    return build_frame(structure, ALUMINIUM, q=BENT_Q)


# -- material and section -------------------------------------------------------------------


def test_material_and_load_from_the_paper_params(paper_params_path):
    flat = read_node_params([paper_params_path], 'plant_node')
    material = IsotropicMaterial.from_params(flat, str(paper_params_path))
    assert material == ALUMINIUM
    assert material.shear_modulus_pa == pytest.approx(7.16e10 / 2.66)
    assert flat['fe.tip_load_n'] == 50.0


def test_circular_sections_and_cowper_factor():
    solid = BeamSection.circular_tube(0.01, 0.0, 0.33)
    assert solid.area_m2 == pytest.approx(math.pi * 1e-4)
    assert solid.second_moment_y_m4 == pytest.approx(math.pi * 1e-8 / 4)
    assert solid.torsion_constant_m4 == pytest.approx(2 * solid.second_moment_z_m4)
    assert solid.shear_factor == pytest.approx(6 * 1.33 / (7 + 6 * 0.33))
    assert cowper_shear_factor(1.0, 0.33) == pytest.approx(2 * 1.33 / (4 + 3 * 0.33))
    tube = BeamSection.circular_tube(0.01, 0.008, 0.33)
    assert tube.outer_radius_m == pytest.approx(0.01)
    assert solid.shear_factor > tube.shear_factor > cowper_shear_factor(1.0, 0.33)


@pytest.mark.parametrize('wall_ratio', [0.0, 0.7])
def test_link_sections_carry_the_table1_masses(structure, wall_ratio):
    sections = link_sections(structure, ALUMINIUM, wall_ratio)
    masses = [
        ALUMINIUM.density_kg_m3 * s.area_m2 * L
        for s, L in zip(sections, structure.link_length_m, strict=True)
    ]
    np.testing.assert_allclose(masses, structure.link_mass_kg, rtol=1e-12)
    if wall_ratio == 0.0:  # solid bar: r = sqrt(m / (rho pi L))
        np.testing.assert_allclose(
            [s.outer_radius_m for s in sections],
            np.sqrt(structure.link_mass_kg / (2770.0 * math.pi * structure.link_length_m)),
        )


# -- element ---------------------------------------------------------------------------------


def test_element_matrices_symmetric_with_six_rigid_body_modes():
    section = BeamSection(2e-4, 3e-9, 5e-9, 6e-9, 0.8)  # I_y != I_z
    k, m = timoshenko_beam_matrices(0.3, section, ALUMINIUM)
    np.testing.assert_allclose(k, k.T, rtol=0, atol=1e-12 * abs(k).max())
    np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-15 * abs(m).max())
    assert np.linalg.eigvalsh(m).min() > 0
    eig = np.linalg.eigvalsh(k)
    assert np.sum(np.abs(eig) < 1e-9 * eig.max()) == 6
    # Rigid motions of the element (local x along the beam, node 2 at x = L) are stress-free.
    x2 = np.array([0.3, 0.0, 0.0])
    for v in np.eye(3):
        np.testing.assert_allclose(k @ np.r_[v, 0, 0, 0, v, 0, 0, 0], 0, atol=1e-6)
        rigid_rotation = np.r_[0, 0, 0, v, np.cross(v, x2), v]
        np.testing.assert_allclose(k @ rigid_rotation, 0, atol=1e-6)
    # Mass of a rigid translation = rho A L, in each direction.
    for d in range(3):
        t = np.zeros(12)
        t[[d, d + 6]] = 1.0
        assert t @ m @ t == pytest.approx(2770.0 * 2e-4 * 0.3, rel=1e-12)


def test_beam_rotation_is_orthonormal_and_rejects_parallel_reference():
    R = beam_rotation(np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    with pytest.raises(FrameError, match='reference: expected a vector not parallel'):
        beam_rotation(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 2.0]))


# -- cantilever statics ----------------------------------------------------------------------


@pytest.mark.parametrize('n_elements', [1, 6])
@pytest.mark.parametrize('plane', ['y', 'z'])
@pytest.mark.parametrize('length, radius, stubby', [(1.0, 0.01, False), (0.04, 0.015, True)])
def test_cantilever_tip_deflection_includes_the_shear_term(
    length, radius, stubby, plane, n_elements
):
    section = BeamSection.circular_tube(radius, 0.0, ALUMINIUM.poisson_ratio)
    beam = build_cantilever(length, section, ALUMINIUM, n_elements)
    P = 100.0
    force = np.zeros(3)
    force[_axis_index(plane)] = -P
    result = beam.static({beam.tip_node: force})
    tip = -result.displacements[beam.tip_node, _axis_index(plane)]
    E, G = ALUMINIUM.youngs_modulus_pa, ALUMINIUM.shear_modulus_pa
    bending = P * length**3 / (3 * E * section.second_moment_z_m4)
    shear = P * length / (section.shear_factor * G * section.area_m2)
    assert tip == pytest.approx(bending + shear, rel=1e-2)
    assert tip == pytest.approx(bending + shear, rel=1e-9)  # the element is exact
    if stubby:
        assert abs(tip - bending) / tip > 0.01  # Euler-Bernoulli alone misses
    # Support reactions balance the load: force and moment about the clamp.
    reaction = result.reactions[0]
    np.testing.assert_allclose(reaction[:3], -force, atol=1e-9)
    np.testing.assert_allclose(reaction[3:], -np.cross([length, 0, 0], force), atol=1e-9)


def test_cantilever_axial_and_torsional_statics():
    section = BeamSection.circular_tube(0.01, 0.006, ALUMINIUM.poisson_ratio)
    beam = build_cantilever(0.5, section, ALUMINIUM, 3)
    u = beam.static({beam.tip_node: [200.0, 0, 0, 3.0, 0, 0]}).displacements[beam.tip_node]
    assert u[0] == pytest.approx(200.0 * 0.5 / (ALUMINIUM.youngs_modulus_pa * section.area_m2))
    assert u[3] == pytest.approx(
        3.0 * 0.5 / (ALUMINIUM.shear_modulus_pa * section.torsion_constant_m4)
    )


# -- cantilever frequencies ------------------------------------------------------------------


def _classify(shape: np.ndarray) -> str:
    """Mode type of a cantilever along global x (the DOF groups decouple exactly)."""
    norm = np.abs(shape).max()
    if np.abs(shape[:, [1, 2, 3, 4, 5]]).max() < 1e-6 * norm:
        return 'axial'
    if np.abs(shape[:, [0, 1, 2, 4, 5]]).max() < 1e-6 * norm:
        return 'torsion'
    return 'bending'


def test_slender_cantilever_bending_frequencies_match_euler_bernoulli():
    length, radius = 1.0, 0.005  # L / r = 200
    section = BeamSection.circular_tube(radius, 0.0, ALUMINIUM.poisson_ratio)
    modes = build_cantilever(length, section, ALUMINIUM, 24).modal(8)
    assert all(_classify(s) == 'bending' for s in modes.shapes[:6])
    # Circular section: each bending frequency is a degenerate (y, z) pair.
    pairs = modes.omega_rad_s[:6].reshape(3, 2)
    np.testing.assert_allclose(pairs[:, 0], pairs[:, 1], rtol=1e-8)
    EI = ALUMINIUM.youngs_modulus_pa * section.second_moment_z_m4
    rho_A = ALUMINIUM.density_kg_m3 * section.area_m2
    analytic = np.array(BETA_L) ** 2 * np.sqrt(EI / (rho_A * length**4))
    np.testing.assert_allclose(pairs[:, 0], analytic, rtol=1e-2)
    np.testing.assert_allclose(modes.frequency_hz, modes.omega_rad_s / (2 * np.pi))


def test_cantilever_axial_and_torsional_frequencies():
    length = 1.0
    section = BeamSection.circular_tube(0.05, 0.0, ALUMINIUM.poisson_ratio)
    modes = build_cantilever(length, section, ALUMINIUM, 40).modal(24)
    kinds = [_classify(s) for s in modes.shapes]
    axial = modes.omega_rad_s[[k == 'axial' for k in kinds]]
    torsion = modes.omega_rad_s[[k == 'torsion' for k in kinds]]
    rho, E, G = ALUMINIUM.density_kg_m3, ALUMINIUM.youngs_modulus_pa, ALUMINIUM.shear_modulus_pa
    n = np.array([1, 2])
    wave = (2 * n - 1) * np.pi / (2 * length)
    np.testing.assert_allclose(axial[:2], wave * np.sqrt(E / rho), rtol=1e-2)
    np.testing.assert_allclose(
        torsion[:2],
        wave * np.sqrt(G * section.torsion_constant_m4 / (rho * section.polar_moment_m4)),
        rtol=1e-2,
    )


def test_rotated_cantilever_has_the_same_frequencies_and_deflection():
    section = BeamSection.circular_tube(0.008, 0.004, ALUMINIUM.poisson_ratio)
    straight = build_cantilever(0.6, section, ALUMINIUM, 8)
    direction = np.array([0.3, -0.8, 0.52])
    direction /= np.linalg.norm(direction)
    rotated = build_cantilever(
        0.6,
        section,
        ALUMINIUM,
        8,
        direction=direction,
        origin=(1.0, 2.0, -3.0),
        reference=(0.1, 0.7, 0.2),
    )
    np.testing.assert_allclose(
        rotated.modal(12).omega_rad_s, straight.modal(12).omega_rad_s, rtol=1e-8
    )
    normal = np.cross(direction, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    tip = rotated.static({rotated.tip_node: 40.0 * normal}).displacements[rotated.tip_node]
    ref = straight.static({straight.tip_node: [0.0, 40.0, 0.0]}).displacements[-1]
    assert tip[:3] @ normal == pytest.approx(ref[1], rel=1e-9)
    assert np.linalg.norm(tip[:3]) == pytest.approx(np.linalg.norm(ref[:3]), rel=1e-9)


def test_free_free_beam_has_six_rigid_body_modes_with_the_right_inertia():
    section = BeamSection.circular_tube(0.01, 0.0, ALUMINIUM.poisson_ratio)
    beam = build_cantilever(0.8, section, ALUMINIUM, 10, base='free')
    omega = beam.modal(8).omega_rad_s
    assert np.all(omega[:6] < 1e-3 * omega[6]) and omega[6] > 100.0
    M = beam.mass_matrix
    x = beam.node_coordinates[:, 0]
    spin = np.zeros((beam.n_nodes, 6))  # rigid rotation about the beam axis
    spin[:, 3] = 1.0
    yaw = np.zeros((beam.n_nodes, 6))  # rigid rotation about z through node 0
    yaw[:, 1], yaw[:, 5] = x, 1.0
    rho, L = ALUMINIUM.density_kg_m3, 0.8
    assert spin.ravel() @ M @ spin.ravel() == pytest.approx(rho * section.polar_moment_m4 * L)
    assert yaw.ravel() @ M @ yaw.ravel() == pytest.approx(
        rho * section.area_m2 * L**3 / 3 + rho * section.second_moment_z_m4 * L
    )
    with pytest.raises(FrameError, match='rigid-body motion'):
        beam.static({beam.tip_node: [0.0, 1.0, 0.0]})


# -- the arm: geometry, mass, identities -----------------------------------------------------


def test_arm_geometry_and_mass(structure, arm):
    points, axes = arm_geometry(structure)
    np.testing.assert_allclose(points[:, 2], np.r_[0, np.cumsum(structure.link_length_m)])
    np.testing.assert_allclose(
        axes, [[0, 0, 1], [0, 1, 0], [0, 1, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15
    )
    assert arm.total_mass_kg == pytest.approx(0.604, abs=1e-12)
    np.testing.assert_allclose(arm.node_coordinates[arm.tip_node], points[-1])
    assert len(arm.elements) == 6 * 4 and arm.n_nodes == 1 + 6 * 5


def test_arm_mass_matrix_gives_the_link_mass_in_every_direction(bent_arm):
    M = bent_arm.mass_matrix
    for d in range(3):
        t = np.zeros((bent_arm.n_nodes, 6))
        t[:, d] = 1.0
        assert t.ravel() @ M @ t.ravel() == pytest.approx(0.604, rel=1e-12)


@pytest.mark.parametrize('joints', ['locked', 'springs'])
def test_arm_matrices_symmetric_and_definite(structure, joints):
    model = build_frame(structure, ALUMINIUM, q=BENT_Q, joints=joints)
    for K, M in ((model.stiffness_matrix, model.mass_matrix), model.free_matrices()):
        np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-13 * abs(K).max())
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-13 * abs(M).max())
    K, M = model.free_matrices()
    assert np.linalg.eigvalsh(M).min() > 0 and np.linalg.eigvalsh(K).min() > 0


@pytest.mark.parametrize('joints', ['locked', 'springs'])
def test_free_arm_has_six_rigid_body_modes(structure, joints):
    free = build_frame(structure, ALUMINIUM, q=BENT_Q, joints=joints, base='free')
    omega = free.modal(8).omega_rad_s
    assert np.all(omega[:6] < 1e-3 * omega[6]) and omega[6] > 100.0


def test_base_reactions_balance_the_loads(structure, bent_arm):
    rng = np.random.default_rng(7)
    loads = rng.normal(size=(bent_arm.n_nodes, 6))
    result = bent_arm.static(loads)
    xyz = bent_arm.node_coordinates
    np.testing.assert_allclose(result.reactions[0, :3], -loads[:, :3].sum(0), atol=1e-9)
    moment = loads[:, 3:].sum(0) + np.cross(xyz, loads[:, :3]).sum(0)
    np.testing.assert_allclose(result.reactions[0, 3:], -moment, atol=1e-9)
    tip = bent_arm.static(bent_arm.tip_load(50.0))
    np.testing.assert_allclose(tip.reactions[0, :3], [0, 0, 50.0], atol=1e-9)


# -- the arm: eq. 27 by prescribed rotation --------------------------------------------------


def test_prescribed_rotation_reaction_is_the_tip_load_moment(structure, bent_arm):
    """The part beyond joint i is free: driving the joint is a rigid-body motion of it, so
    T_i is the moment that holds the tip load, whatever dtheta (eq. 27 is not a stiffness)."""
    points, axes = arm_geometry(structure, BENT_Q)
    force = 50.0 * DOWN
    for j in range(6):
        expected = -axes[j] @ np.cross(points[-1] - points[j], force)
        small = bent_arm.joint_stiffness(j, 0.1, 50.0)
        large = bent_arm.joint_stiffness(j, 1.0, 50.0)
        assert small.torque_nm == pytest.approx(expected, abs=1e-6)
        assert large.torque_nm == pytest.approx(expected, abs=1e-6)
        assert small.load_torque_nm == pytest.approx(expected, abs=1e-6)
        assert small.stiffness_nm_per_rad == pytest.approx(expected / 0.1, abs=1e-5)
        assert abs(small.elastic_stiffness_nm_per_rad) < 1e-4
        assert math.isfinite(small.stiffness_nm_per_rad)
    # A vertical tip load has no moment about any axis of the upright arm.
    assert all(
        abs(build_frame(structure, ALUMINIUM).joint_stiffness(j, 0.5, 50.0).torque_nm) < 1e-6
        for j in range(6)
    )


def test_tip_held_stiffness_is_the_links_in_series(structure, arm):
    """With the tool's rotation about the axis held, the drive strains the whole chain.
    Upright arm: a pure moment bends (horizontal axes) or twists (vertical axes) the links,
    1 / K = sum L_i / (E I_i) or sum L_i / (G J_i); exact for the Timoshenko element."""
    sections = link_sections(structure, ALUMINIUM)
    L = structure.link_length_m
    bend = 1.0 / sum(
        length / (ALUMINIUM.youngs_modulus_pa * s.second_moment_y_m4)
        for length, s in zip(L, sections, strict=True)
    )
    twist = 1.0 / sum(
        length / (ALUMINIUM.shear_modulus_pa * s.torsion_constant_m4)
        for length, s in zip(L, sections, strict=True)
    )
    for j, expected in enumerate((twist, bend, bend, bend, bend, twist)):
        result = arm.joint_stiffness(j, 0.5, 50.0, restrain_tip=True)
        assert result.elastic_stiffness_nm_per_rad > 0
        assert result.elastic_stiffness_nm_per_rad == pytest.approx(expected, rel=1e-8)
    springs = build_frame(structure, ALUMINIUM, joints='springs')
    soft = springs.joint_stiffness(1, 0.5, 50.0, restrain_tip=True)
    # Driven joint 2 with springs 3 and 4 (parallel axes) in series with the links.
    series = 1.0 / (
        1 / structure.stiffness_nm_per_rad[2] + 1 / structure.stiffness_nm_per_rad[3] + 1 / bend
    )
    assert soft.elastic_stiffness_nm_per_rad == pytest.approx(series, rel=1e-6)


def test_large_rotation_reaction_is_the_moment_in_the_rotated_pose(structure):
    for j, dtheta in ((1, 1.0), (2, -0.8), (4, 0.3)):
        result = joint_stiffness_large_rotation(structure, ALUMINIUM, j, dtheta, 50.0)
        q = np.zeros(6)
        q[j] = dtheta
        points, axes = arm_geometry(structure, q)
        expected = -axes[j] @ np.cross(points[-1] - points[j], 50.0 * DOWN)
        assert result.torque_nm == pytest.approx(expected, rel=1e-9)
        assert result.stiffness_nm_per_rad == pytest.approx(expected / dtheta, rel=1e-9)
        assert result.load_torque_nm == pytest.approx(0.0, abs=1e-6)
    r = structure.link_length_m[1:].sum()
    j2 = joint_stiffness_large_rotation(structure, ALUMINIUM, 1, 1.0, 50.0)
    assert j2.torque_nm == pytest.approx(-50.0 * r * math.sin(1.0))


# -- the arm: modes --------------------------------------------------------------------------


def test_arm_modes_positive_sorted_and_mass_normalised(structure, arm):
    locked = arm.modal(6)
    springs = build_frame(structure, ALUMINIUM, joints='springs').modal(6)
    for modes in (locked, springs):
        assert np.all(modes.omega_rad_s > 0) and np.all(np.diff(modes.omega_rad_s) >= 0)
        assert modes.shapes.shape == (6, arm.n_nodes, 6)
    assert springs.omega_rad_s[0] < locked.omega_rad_s[0]
    M = arm.mass_matrix
    for shape in locked.shapes:
        assert shape.ravel() @ M @ shape.ravel() == pytest.approx(1.0, rel=1e-9)
    assert np.all(locked.joint_rotations == 0)
    assert np.abs(springs.joint_rotations).max() > 0


# -- input validation ------------------------------------------------------------------------


@pytest.mark.parametrize(
    'field, value, match',
    [
        ('youngs_modulus_pa', 0.0, 'youngs_modulus_pa: expected a finite value > 0, found 0.0'),
        ('youngs_modulus_pa', -7e10, 'youngs_modulus_pa: expected a finite value > 0'),
        ('density_kg_m3', -1.0, 'density_kg_m3: expected a finite value > 0'),
        ('density_kg_m3', float('nan'), 'density_kg_m3'),
        ('poisson_ratio', 0.5, r'poisson_ratio: expected a value in \(-1, 0.5\)'),
    ],
)
def test_material_rejects_bad_values(field, value, match):
    values = {'density_kg_m3': 2770.0, 'youngs_modulus_pa': 7.16e10, 'poisson_ratio': 0.33}
    values[field] = value
    with pytest.raises(FrameError, match=match):
        IsotropicMaterial(**values)
    assert issubclass(FrameError, ValueError)


def test_material_from_params_names_the_key():
    flat = {'fe.material.density_kg_m3': 2770.0, 'fe.material.poisson_ratio': 0.33}
    with pytest.raises(FrameError, match="f.yaml: key 'fe.material.youngs_modulus_pa': missing"):
        IsotropicMaterial.from_params(flat, 'f.yaml')
    flat['fe.material.youngs_modulus_pa'] = -1.0
    with pytest.raises(
        FrameError,
        match="key 'fe.material.youngs_modulus_pa': expected a finite value > 0, found -1.0",
    ):
        IsotropicMaterial.from_params(flat, 'f.yaml')


def test_model_inputs_are_checked(structure, arm):
    section = BeamSection.circular_tube(0.01)
    with pytest.raises(FrameError, match='length_m: expected a finite value > 0, found 0.0'):
        build_cantilever(0.0, section, ALUMINIUM, 4)
    with pytest.raises(FrameError, match='n_elements: expected an integer >= 1, found 0'):
        build_cantilever(1.0, section, ALUMINIUM, 0)
    with pytest.raises(
        FrameError,
        match=r'joint_index: expected an integer in 0..5 '
        r'\(joint1..joint6\), found 6',
    ):
        arm.joint_stiffness(6, 0.5, 50.0)
    with pytest.raises(FrameError, match='joint_index'):
        arm.joint_stiffness(-1, 0.5, 50.0)
    with pytest.raises(FrameError, match='rotation_rad: expected a finite non-zero value'):
        arm.joint_stiffness(1, 0.0, 50.0)
    with pytest.raises(FrameError, match='tip_load_n: expected a finite value'):
        arm.joint_stiffness(1, 0.5, float('inf'))
    with pytest.raises(FrameError, match=r'n_modes: expected an integer in 1\.\.'):
        arm.modal(0)
    with pytest.raises(FrameError, match="joints: expected one of \\('locked', 'springs'\\)"):
        build_frame(structure, ALUMINIUM, joints='soft')
    with pytest.raises(FrameError, match='elements_per_link: expected an integer >= 1'):
        build_frame(structure, ALUMINIUM, elements_per_link=0)
    with pytest.raises(FrameError, match='q: expected 6 finite joint angles'):
        build_frame(structure, ALUMINIUM, q=[0.0] * 5)
    with pytest.raises(FrameError, match='joint_stiffness_nm_per_rad: expected 6 finite'):
        build_frame(
            structure, ALUMINIUM, joints='springs', joint_stiffness_nm_per_rad=[1, 2, 3, 4, 5, 0]
        )
    with pytest.raises(FrameError, match=r'wall_ratio: expected a value in \[0, 1\)'):
        BeamSection.for_mass(0.1, 0.1, ALUMINIUM, wall_ratio=1.0)
    with pytest.raises(FrameError, match='inner_radius_m: expected a value < outer_radius_m'):
        BeamSection.circular_tube(0.01, 0.01)
    with pytest.raises(FrameError, match=r'loads: expected shape \(31, 6\)'):
        arm.static(np.zeros((3, 6)))


def test_zero_length_geometry_is_rejected(structure):
    from fe_params.frame import BeamElement, FrameModel
    from twin_description.structure import StructuralParams

    section = BeamSection.circular_tube(0.01)
    with pytest.raises(FrameError, match=r'elements\[0\] \(link1\): expected a length > 0'):
        FrameModel(np.zeros((2, 3)), (BeamElement(0, 1, section, ALUMINIUM, label='link1'),))
    flat = structure.to_params()
    flat['link.length_m'] = [0.059, 0.0, 0.108, 0.038, 0.038, 0.020]
    with pytest.raises(ParamsError, match=r"'link.length_m'\[1\]: expected a finite value > 0"):
        StructuralParams.from_params(flat, 'zero.yaml')


# -- CLI -------------------------------------------------------------------------------------


@pytest.fixture(scope='module')
def twin_fe():
    """``twin`` with an ``fe`` group holding only ``frame`` (what commands/fe.py will do)."""
    from fe_params.cli import fe_frame

    parser = argparse.ArgumentParser(prog='twin')
    commands = parser.add_subparsers(dest='command', required=True)
    fe = commands.add_parser('fe').add_subparsers(dest='fe_command', required=True)
    fe_frame.add_parser(fe)

    def run(*argv):
        args = parser.parse_args(['fe', 'frame', *map(str, argv)])
        return args.func(args)

    return run


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_cli_static_writes_json(twin_fe, tmp_path, capsys):
    out = tmp_path / 'sub' / 'static.json'
    assert twin_fe('static', '--json', out, '--q', *BENT_Q) == 0
    text = capsys.readouterr().out
    assert 'base reaction' in text and 'beam mass     : 0.6040 kg' in text
    data = json.loads(out.read_text())
    assert data['analysis'] == 'static' and data['tip_load_n'] == 50.0
    np.testing.assert_allclose(data['base_reaction']['force_n'], [0, 0, 50.0], atol=1e-9)
    assert data['model']['total_beam_mass_kg'] == pytest.approx(0.604)
    assert [p.name for p in out.parent.iterdir()] == ['static.json']  # no temp file left


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_cli_stiffness_reports_the_paper_next_to_the_model(twin_fe, tmp_path, capsys):
    out = tmp_path / 'k.json'
    out.write_text('old')
    assert twin_fe('stiffness', '--joint', 2, '--joint', 5, '--json', out) == 0
    assert 'joint2' in capsys.readouterr().out
    data = json.loads(out.read_text())
    rows = {row['joint']: row for row in data['joints']}
    assert set(rows) == {'joint2', 'joint5'}
    assert rows['joint2']['paper']['reaction_torque_nm'] == 44.84
    assert rows['joint2']['paper']['stiffness_nm_per_rad'] == 85.63
    assert rows['joint2']['rotation_rad'] == 1.0  # Table 3
    assert rows['joint2']['tip_rotation_held']['elastic_stiffness_nm_per_rad'] > 0
    assert rows['joint2']['large_rotation']['torque_nm'] == pytest.approx(
        -50.0 * 0.312 * math.sin(1.0)
    )


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_cli_modal_matches_the_core(twin_fe, structure, tmp_path):
    out = tmp_path / 'm.json'
    assert twin_fe('modal', '--joints', 'springs', '--modes', 4, '--json', out) == 0
    data = json.loads(out.read_text())
    core = build_frame(structure, ALUMINIUM, joints='springs').modal(4)
    np.testing.assert_allclose(data['omega_rad_s'], core.omega_rad_s, rtol=1e-12)
    assert np.asarray(data['shapes']).shape == (4, 31, 6)
    assert data['paper_omega_rad_s'] == [410.12, 458.44]


@pytest.mark.graph  # runs the twin CLI in a subprocess
@pytest.mark.parametrize(
    'argv, match',
    [
        (('stiffness', '--joint', 7), '--joint: expected a joint number in 1..6, found 7'),
        (('modal', '--elements-per-link', 0), '--elements-per-link: expected an integer >= 1'),
        (('stiffness', '--rotation', 0), '--rotation: expected a finite non-zero angle'),
        (('static', '--wall-ratio', 1.0), r'--wall-ratio: expected a value in \[0, 1\)'),
        (('modal', '--modes', 0), 'n_modes: expected an integer in 1..'),
    ],
)
def test_cli_rejects_bad_arguments(twin_fe, argv, match):
    with pytest.raises(ValueError, match=match):
        twin_fe(*argv)


@pytest.mark.graph  # runs the twin CLI in a subprocess
@pytest.mark.parametrize(
    'key, value, match',
    [
        (('fe', 'material', 'youngs_modulus_pa'), -1.0, "key 'fe.material.youngs_modulus_pa'"),
        (('fe', 'material', 'density_kg_m3'), 0.0, "key 'fe.material.density_kg_m3'"),
        (('link', 'length_m'), [0.059, 0.108, 0.0, 0.038, 0.038, 0.02], r"'link.length_m'\[2\]"),
    ],
)
def test_cli_rejects_bad_params_naming_the_key(
    twin_fe, paper_params_path, tmp_path, key, value, match
):
    doc = yaml.safe_load(paper_params_path.read_text())
    node = doc['/**']['ros__parameters']
    for part in key[:-1]:
        node = node[part]
    node[key[-1]] = value
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump(doc))
    with pytest.raises(ValueError, match=match):
        twin_fe('static', '--params', bad)


def test_twin_cli_exit_code_when_registered():
    """Through the real ``twin`` entry point once commands/fe.py registers ``frame``."""
    from twin_analysis import cli

    if 'fe_params.cli.fe' not in cli._COMMANDS:
        pytest.skip('twin fe group not registered yet (commands/fe.py)')
    assert cli.main(['fe', 'frame', 'stiffness', '--joint', '9']) == 2
