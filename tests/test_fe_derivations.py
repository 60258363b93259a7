"""Derivations of joint parameters (paper eqs. 27-30) and the paper consistency report."""

from conftest import PAPER_PARAMS, ROOT
from fe_params import derivations as dv
from fe_params.consistency import check_paper, render_report, self_consistent_params
import numpy as np
import pytest
from twin_common.params_file import read_node_params
from twin_description.structure import StructuralParams

OMEGA = (410.12, 458.44)
SELF_CONSISTENT = ROOT / 'ws/src/twin_description/config/paper_self_consistent.yaml'
REPORT = ROOT / 'docs/paper_consistency.md'


@pytest.fixture(scope='module')
def printed_flat():
    return read_node_params([PAPER_PARAMS], 'fe')


@pytest.fixture(scope='module')
def checks(printed_flat):
    return check_paper(printed_flat, str(PAPER_PARAMS))


# --- Rayleigh (29)-(30) ----------------------------------------------------------------


def test_rayleigh_closed_form_on_the_papers_modes():
    r = dv.rayleigh_coefficients(OMEGA, 0.01)
    beta = 2 * 0.01 / (OMEGA[0] + OMEGA[1])
    assert r.beta_s == pytest.approx(beta, rel=1e-14)
    assert r.alpha_per_s == pytest.approx(beta * OMEGA[0] * OMEGA[1], rel=1e-14)
    assert r.alpha_per_s == pytest.approx(4.33, abs=0.005)
    assert r.beta_s == pytest.approx(2.30e-5, rel=2e-3)
    assert r.method.startswith('closed form')
    np.testing.assert_allclose(
        dv.modal_damping_ratio(OMEGA, r.alpha_per_s, r.beta_s), [0.01, 0.01], rtol=1e-13
    )
    np.testing.assert_allclose(r.fitted_damping_ratio, [0.01, 0.01], rtol=1e-13)


def test_rayleigh_unequal_ratios_are_returned_exactly():
    r = dv.rayleigh_coefficients([100.0, 900.0], [0.02, 0.05])
    np.testing.assert_allclose(
        dv.modal_damping_ratio([100.0, 900.0], r.alpha_per_s, r.beta_s), [0.02, 0.05], rtol=1e-13
    )


def test_rayleigh_least_squares_recovers_exact_coefficients_and_matches_closed_form():
    omega = np.array([300.0, 410.0, 620.0, 1000.0])
    xi = dv.modal_damping_ratio(omega, 3.0, 4e-5)
    r = dv.rayleigh_coefficients(omega, xi)
    assert r.method == 'least squares (4 modes)'
    assert r.alpha_per_s == pytest.approx(3.0, rel=1e-10)
    assert r.beta_s == pytest.approx(4e-5, rel=1e-10)
    # Least squares on target ratios that no (α, β) meets: residual is the minimum.
    r3 = dv.rayleigh_coefficients([410.12, 458.44, 900.0], 0.01)
    resid = r3.fitted_damping_ratio - 0.01
    for da, db in ((1e-3, 0), (0, 1e-9), (-1e-3, 0), (0, -1e-9)):
        other = (
            dv.modal_damping_ratio([410.12, 458.44, 900.0], r3.alpha_per_s + da, r3.beta_s + db)
            - 0.01
        )
        assert np.sum(resid**2) <= np.sum(other**2)


@pytest.mark.parametrize(
    'omega, xi, match',
    [
        ([410.0], 0.01, 'at least 2 modes'),
        ([410.0, 410.0], 0.01, 'distinct'),
        ([-410.0, 458.0], 0.01, r'omega_rad_s\[0\]: expected a finite value > 0'),
        ([410.0, 458.0], [0.01, -0.01], r'damping_ratio\[1\]: expected a finite value >= 0'),
        ([410.0, 458.0], [0.01, 0.01, 0.01], 'expected 2 values, found 3'),
    ],
)
def test_rayleigh_rejects_bad_input(omega, xi, match):
    with pytest.raises(dv.DerivationError, match=match):
        dv.rayleigh_coefficients(omega, xi)


def test_joint_damping_and_modal_ratio():
    k = np.array([131.179, 85.63])
    j = np.array([3.58532e-4, 2.97787e-4])
    np.testing.assert_allclose(dv.joint_damping(4.0, 2e-5, j, k), 4.0 * j + 2e-5 * k)
    assert dv.modal_damping_ratio([200.0], 0.0, 0.02)[0] == pytest.approx(2.0)
    with pytest.raises(dv.DerivationError, match='inertia_kgm2'):
        dv.joint_damping(4.0, 2e-5, [0.0, 1.0], k)


def test_distinct_modes_skips_repeated_frequencies():
    np.testing.assert_allclose(
        dv.distinct_modes([1283.2, 1283.2 * (1 + 1e-12), 5782.0]), [1283.2, 5782.0]
    )
    with pytest.raises(dv.DerivationError, match='expected 2 distinct values, found 1'):
        dv.distinct_modes([5.0, 5.0])


# --- (27) stiffness, (28) inertia -------------------------------------------------------


def test_stiffness_from_reaction_torque():
    np.testing.assert_allclose(dv.joint_stiffness([68.684, 44.84], [0.5, 1.0]), [137.368, 44.84])
    with pytest.raises(
        dv.DerivationError,
        match=r'rotation_rad\[1\]: expected a finite '
        r'non-zero value, found 0.0',
    ):
        dv.joint_stiffness([1.0, 2.0], [0.5, 0.0])
    with pytest.raises(dv.DerivationError, match='expected 2 values, found 3'):
        dv.joint_stiffness([1.0, 2.0], [0.5, 0.1, 0.2])


@pytest.mark.parametrize('q', [np.zeros(6), np.array([0.3, -0.7, 1.1, 0.4, -0.9, 2.0])])
def test_equation_28_equals_the_mass_matrix_diagonal(structure, q):
    """J_i = Σ_{k≥i}(I_k + m_k d_k²) with a rigid rotation about joint i and the distal
    joints locked is M_ii(q) of the rigid-body dynamics (Pinocchio's CRBA)."""
    import pinocchio as pin
    from twin_description.robot_description import build_model

    terms = dv.equivalent_joint_inertia(structure, q)
    model = build_model(structure)
    mass = pin.crba(model, model.createData(), q)
    np.testing.assert_allclose(terms.inertia_kgm2, np.diag(mass), rtol=1e-12)
    np.testing.assert_allclose(
        terms.inertia_kgm2, (terms.own_kgm2 + terms.transfer_kgm2).sum(axis=1)
    )
    # Only distal links contribute, and each J_i is at least link i's smallest inertia.
    assert np.all(np.tril(terms.own_kgm2, -1) == 0)
    assert np.all(terms.inertia_kgm2 >= structure.link_principal_inertia_kgm2.min(axis=1))


def test_equation_28_at_q0_uses_the_joint_axis_component(structure):
    terms = dv.equivalent_joint_inertia(structure)
    # J6: tool roll about z, link 6's COM on the z axis up to its y offset.
    d6 = np.hypot(structure.link_com_x_m[5], structure.link_com_y_m[5])
    assert terms.inertia_kgm2[5] == pytest.approx(
        structure.link_inertia_zz_kgm2[5] + structure.link_mass_kg[5] * d6**2
    )
    np.testing.assert_allclose(terms.axis_world[1], [0, 1, 0])


# --- consistency report -----------------------------------------------------------------


def test_report_flags_the_known_inconsistencies(checks):
    flags = {f.key: f.flagged for f in checks.findings}
    for key in (
        'table3_vs_K',
        'rayleigh_alpha',
        'rayleigh_beta',
        'damping_ratio_implied',
        'J6_below_link6',
        'inertia_eq28',
        'load_scale',
    ):
        assert flags[key], key
    # The printed D is β_printed K: that part is consistent.
    assert not flags['damping_vs_betaK']
    np.testing.assert_allclose(
        checks.k_table3, [137.368, 44.84, -56.0325, 74.8367, 90.0667, -36.756], rtol=1e-4
    )
    assert checks.rayleigh.alpha_per_s == pytest.approx(4.3294, rel=1e-4)
    assert checks.rayleigh.beta_s == pytest.approx(2.3027e-5, rel=1e-4)
    np.testing.assert_allclose(checks.xi_implied_by_d_at_omega1, 4.1, rtol=0.01)
    assert abs(checks.gravity_q0_nm[1]) == pytest.approx(0.0109, rel=0.01)
    # K_1..5 = T_i / (π/6): what the printed K were computed with.
    np.testing.assert_allclose(checks.rotation_implied_rad[:5], np.pi / 6, rtol=1e-3)


def test_report_text_marks_mismatches(checks, printed_flat):
    text = render_report(
        checks, self_consistent_params(printed_flat), params_name='paper_as_printed.yaml'
    )
    assert text.count('**MISMATCH**') >= 7
    for needle in ('4.329', '2.303e-05', '7.03e-06', '0.0109', 'paper_self_consistent'):
        assert needle in text


def test_committed_report_is_current(checks, printed_flat):
    """docs/paper_consistency.md up to its solid-model section is what the code renders
    now (the solid section depends on a mesh and is regenerated with it)."""
    text = render_report(
        checks,
        self_consistent_params(printed_flat),
        params_name='ws/src/twin_description/config/paper_as_printed.yaml',
    )
    committed = REPORT.read_text()
    head = committed.split('\n## 5.')[0]
    assert text.split('\n## Parameter sets')[0].strip() == head.strip()
    assert text.split('\n## Parameter sets')[1] in committed


# --- parameter sets ---------------------------------------------------------------------


def test_self_consistent_set(printed_flat):
    flat = self_consistent_params(printed_flat)
    sc = StructuralParams.from_params(flat)
    printed = StructuralParams.from_params(printed_flat)
    assert sc.parameter_set == 'paper_self_consistent'
    assert 'eq. 30' in sc.source and 'D = alpha J + beta K' in sc.source
    np.testing.assert_array_equal(sc.stiffness_nm_per_rad, printed.stiffness_nm_per_rad)
    np.testing.assert_array_equal(sc.rotor_inertia_kgm2, printed.rotor_inertia_kgm2)
    r = dv.rayleigh_coefficients(OMEGA, 0.01)
    assert sc.rayleigh_alpha_per_s == pytest.approx(r.alpha_per_s, rel=1e-14)
    assert sc.rayleigh_beta_s == pytest.approx(r.beta_s, rel=1e-14)
    np.testing.assert_allclose(
        sc.damping_nms_per_rad,
        r.alpha_per_s * sc.rotor_inertia_kgm2 + r.beta_s * sc.stiffness_nm_per_rad,
        rtol=1e-5,
    )
    np.testing.assert_allclose(
        dv.modal_damping_ratio(OMEGA, sc.rayleigh_alpha_per_s, sc.rayleigh_beta_s),
        0.01,
        rtol=1e-12,
    )


def test_shipped_self_consistent_file_is_current(printed_flat):
    shipped = StructuralParams.from_files(SELF_CONSISTENT)
    fresh = StructuralParams.from_params(self_consistent_params(printed_flat))
    assert shipped.parameter_set == 'paper_self_consistent'
    assert shipped.source == fresh.source
    for name in (
        'stiffness_nm_per_rad',
        'damping_nms_per_rad',
        'rotor_inertia_kgm2',
        'link_mass_kg',
        'modal_omega_rad_s',
    ):
        np.testing.assert_allclose(getattr(shipped, name), getattr(fresh, name), rtol=1e-12)
    assert shipped.rayleigh_alpha_per_s == fresh.rayleigh_alpha_per_s
    assert shipped.rayleigh_beta_s == fresh.rayleigh_beta_s
    # The FE inputs (Tables 2-3) come along for the FE commands.
    flat = read_node_params([SELF_CONSISTENT], 'fe')
    assert flat['fe.tip_load_n'] == 50.0
    # (paper_as_printed.yaml writes 7.16e10, which YAML 1.1 reads as a string.)
    assert float(flat['fe.material.youngs_modulus_pa']) == 7.16e10
