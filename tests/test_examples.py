"""The template controller (twin_examples): its pure core on the paper's arm and the Panda."""

from conftest import ROOT
import numpy as np
import pinocchio as pin
import pytest
from twin_description.arm import ElasticArm
from twin_examples.pd_gravity import PdGravityConfig, PdGravityController, PdGravityError

PANDA = ROOT / 'ws/src/twin_description/robots/panda'


@pytest.fixture(params=['paper', 'panda'])
def arm(request, structure) -> ElasticArm:
    if request.param == 'paper':
        return ElasticArm.from_structure(structure)
    return ElasticArm.from_files(PANDA / 'panda.urdf', PANDA / 'panda_joints.yaml')


def test_at_rest_on_the_reference_the_command_is_gravity(arm):
    """e = 0, ed = 0: tau = G(q), Pinocchio's RNEA at rest (the arm is held)."""
    core = PdGravityController(arm.urdf, PdGravityConfig(gravity_m_s2=arm.gravity_m_s2))
    assert core.joint_names == arm.joint_names
    q = np.clip(
        np.linspace(-0.5, 0.5, arm.n_joints), arm.position_lower_rad, arm.position_upper_rad
    )
    model = arm.build_model()
    expected = pin.rnea(model, model.createData(), q, np.zeros(model.nv), np.zeros(model.nv))
    zero = np.zeros(arm.n_joints)
    np.testing.assert_allclose(core.command(q, zero, q, zero), expected, atol=1e-12)


def test_pd_gains_scale_with_the_joint_inertia(arm):
    """tau - G = M_ii (omega^2 e + 2 zeta omega ed), joint by joint, within the limits."""
    config = PdGravityConfig(
        natural_frequency_rad_s=5.0, damping_ratio=0.7, gravity_m_s2=arm.gravity_m_s2
    )
    core = PdGravityController(arm.urdf, config)
    q = np.zeros(arm.n_joints)
    q = np.clip(q, arm.position_lower_rad + 0.1, arm.position_upper_rad - 0.1)
    e, ed = np.full(arm.n_joints, 1e-3), np.full(arm.n_joints, -2e-3)
    tau = core.command(q, np.zeros(arm.n_joints), q + e, ed)
    model = arm.build_model()
    inertia = np.diag(pin.crba(model, model.createData(), q))
    np.testing.assert_allclose(
        tau - core.gravity(q), inertia * (25.0 * e + 7.0 * ed), rtol=1e-12, atol=1e-15
    )


def test_limits_and_bad_input(arm):
    core = PdGravityController(arm.urdf, PdGravityConfig(natural_frequency_rad_s=100.0))
    q = np.zeros(arm.n_joints)
    tau = core.command(q, q, q + 1e7, q)
    np.testing.assert_array_equal(np.abs(tau), arm.effort_limit_nm)
    with pytest.raises(PdGravityError, match=f'q_des: expected {arm.n_joints} finite values'):
        core.command(q, q, np.r_[q[:-1], np.nan], q)
    with pytest.raises(
        PdGravityError, match='natural_frequency_rad_s: expected a finite value > 0'
    ):
        PdGravityConfig(natural_frequency_rad_s=0.0)
