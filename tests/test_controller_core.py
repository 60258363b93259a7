"""The computed-torque core (paper eqs. 16-24): config validation, physics identities, the order
of torque and update, anti-windup, bad input, and closed loops on a rigid plant that equals the
controller's model (error -> 0, at the rate of the designed error dynamics)."""

from dataclasses import replace

from conftest import PAPER_PARAMS, ROOT
import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import expm
from trajectory.reference import ReferenceConfig, ReferenceGenerator
from twin_common.params_file import read_node_params
from twin_controller.adaptation import regressor
from twin_controller.computed_torque import (
    ComputedTorqueController,
    ControllerConfig,
    ControllerConfigError,
    ControllerInputError,
    StaleInputError,
)

CONTROLLER_YAML = ROOT / 'ws/src/twin_controller/config/controller.yaml'
# The law's mechanics are tested with the moderate lambda = 20 gains (the named alternative):
# on the random states below their commands stay inside the torque limit, while the shipped
# design's stiffness (Kp = 161120 1/s^2) saturates them.
TRIPLE_POLE_20 = ROOT / 'ws/src/twin_controller/config/controller_triple_pole_20.yaml'
TS = 1e-3


@pytest.fixture(scope='module')
def flat():
    return read_node_params([PAPER_PARAMS, CONTROLLER_YAML, TRIPLE_POLE_20], 'controller_node')


@pytest.fixture(scope='module')
def config(flat, structure):
    return ControllerConfig.from_params(flat, structure, origin=str(TRIPLE_POLE_20))


@pytest.fixture(scope='module')
def shipped_config(structure):
    flat = read_node_params([PAPER_PARAMS, CONTROLLER_YAML], 'controller_node')
    return ControllerConfig.from_params(flat, structure, origin=str(CONTROLLER_YAML))


def _state(seed: int = 0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1, 1, 6)
    return (
        q,
        rng.normal(size=6),
        q + rng.normal(scale=0.02, size=6),
        rng.normal(size=6),
        rng.normal(size=6),
    )


def test_shipped_config_is_the_documented_design(shipped_config, structure):
    config = shipped_config
    assert config.mode == 'regression'
    assert config.control_period_s == TS
    # the designed pole pattern (s + 2)(s^2 + 2 0.7 400 s + 400^2) on every joint
    expected = np.sort_complex(np.roots(np.polymul([1.0, 2.0], [1.0, 560.0, 400.0**2])))
    for poles in config.error_dynamics_poles:
        np.testing.assert_allclose(np.sort_complex(poles), expected, rtol=1e-9)
    np.testing.assert_array_equal(config.motor_damping_nms_per_rad, 0.0)  # the paper's law
    assert not config.uses_motor_state
    assert config.modal_omega_rad_s == tuple(structure.modal_omega_rad_s[:2])
    assert config.modal_damping_ratio == structure.modal_damping_ratio[0]
    w1, w2 = config.modal_omega_rad_s
    z = config.modal_damping_ratio
    g = config.gamma
    # the three copies of e and of ed adapt alike (normalised Gamma, controller.yaml)
    np.testing.assert_allclose([g[3] * w1**4, g[4] * w2**4], g[2], rtol=1e-12)
    np.testing.assert_allclose(
        [g[5] * (2 * z * w1) ** 2, g[6] * (2 * z * w2) ** 2], g[1], rtol=1e-12
    )
    # Gamma_i scale = nominal inertia relative to joint 2
    model = ComputedTorqueController(config, structure).model
    nominal = np.diag(pin.crba(model, model.createData(), np.zeros(6)))
    np.testing.assert_allclose(config.gamma_joint_scale, nominal / nominal[1], rtol=1e-3)
    assert config.with_mode('conventional').effective_alpha_reg == 0.0


BAD = {
    'missing': ('controller.kp', None, "'controller.kp': missing"),
    'length': ('controller.kv', [60.0] * 5, "'controller.kv': expected 6 values, found 5"),
    'negative': (
        'controller.ki',
        [8000.0] * 5 + [-1.0],
        r"'controller.ki'\[5\]: expected a "
        'finite value >= 0',
    ),
    'zero kp': ('controller.kp', [0.0] * 6, r"'controller.kp'\[0\]: expected a finite value > 0"),
    'nan': ('controller.sigma', float('nan'), "'controller.sigma'"),
    'mode': ('controller.mode', 'adaptive', "'controller.mode': expected one of"),
    'gamma': ('controller.gamma', [1.0, 2.0], "'controller.gamma': expected 7 values, found 2"),
    'leak': ('controller.sigma', 2000.0, r'Ts\*sigma <= 1'),
    'type': ('controller.dead_zone_rad', 'small', "'controller.dead_zone_rad': expected a number"),
    'bool': ('controller.rotor_inertia_in_model', 1.0, 'expected a bool'),
}


@pytest.mark.parametrize('case', BAD)
def test_bad_parameters_name_the_key(case, flat, structure):
    key, value, match = BAD[case]
    params = dict(flat)
    if value is None:
        del params[key]
    else:
        params[key] = value
    with pytest.raises(ControllerConfigError, match=match) as info:
        ControllerConfig.from_params(params, structure, origin='file.yaml')
    assert isinstance(info.value, ValueError) and 'file.yaml' in str(info.value)


def test_zero_error_command_is_inverse_dynamics(config, structure):
    """With q = q_des, qd = qd_des, e_int = 0: tau = M qdd_d + C qd_d + G = RNEA(q, qd, qdd_d)
    (eqs. 19, 24), on the controller's model M + J."""
    controller = ComputedTorqueController(config, structure)
    q, qd, _, _, qdd = _state(1)
    tau = controller.command(0.0, q, qd, q, qd, qdd)
    expected = pin.rnea(controller.model, controller.model.createData(), q, qd, qdd)
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-14)
    d = controller.diagnostics
    np.testing.assert_array_equal(d.e, 0.0)
    np.testing.assert_array_equal(d.tau_reg, 0.0)
    assert not d.saturated.any() and not d.adapting.any()


def test_baseline_terms_are_eqs_17_to_19(config, structure):
    controller = ComputedTorqueController(config.with_mode('conventional'), structure)
    model, data = controller.model, controller.model.createData()
    e_int = np.zeros(6)
    for k in range(3):
        q, qd, q_des, qd_des, qdd_des = _state(10 + k)
        tau = controller.command(k * TS, q, qd, q_des, qd_des, qdd_des)
        e, ed = q_des - q, qd_des - qd
        e_int += e * TS  # eq. (17), e(k) included at tick k
        a_eq = qdd_des + config.kv * ed + config.kp * e + config.ki * e_int  # eq. (18)
        M = pin.crba(model, data, q)
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        G = pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(tau, M @ a_eq + C @ qd_des + G, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(controller.diagnostics.e_int, e_int, rtol=1e-15)
    # the rotor inertia is on the diagonal of the model (armature), not in the links
    np.testing.assert_array_equal(model.armature, structure.rotor_inertia_kgm2)
    links = ComputedTorqueController(replace(config, rotor_inertia_in_model=False), structure)
    np.testing.assert_array_equal(links.model.armature, 0.0)


def test_torque_uses_theta_hat_before_the_update(config, structure):
    """tau_reg(k) = phi(k)^T theta_hat(k), then theta_hat(k+1) from phi(k), e(k) (eqs. 21, 23)."""
    controller = ComputedTorqueController(config, structure)
    base = ComputedTorqueController(config.with_mode('conventional'), structure)
    gamma = config.gamma_matrix
    w1, w2 = config.modal_omega_rad_s
    theta = np.zeros((6, 7))
    for k in range(4):
        q, qd, q_des, qd_des, qdd_des = _state(20 + k)
        tau = controller.command(k * TS, q, qd, q_des, qd_des, qdd_des)
        tau_conv = base.command(k * TS, q, qd, q_des, qd_des, qdd_des)
        e, ed = q_des - q, qd_des - qd
        phi = regressor(qdd_des, e, ed, w1, w2, config.modal_damping_ratio)
        tau_reg = (phi * theta).sum(axis=1)
        np.testing.assert_allclose(controller.diagnostics.tau_reg, tau_reg, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(
            tau, tau_conv + config.alpha_reg * tau_reg, rtol=1e-12, atol=1e-12
        )
        active = np.abs(e) > config.dead_zone_rad
        theta = (1 - TS * config.sigma) * theta + TS * gamma * phi * (e * active)[:, None]
        np.testing.assert_allclose(controller.theta_hat, theta, rtol=1e-12, atol=1e-300)
        np.testing.assert_array_equal(controller.diagnostics.adapting, active)
        np.testing.assert_allclose(
            controller.diagnostics.theta_norm, np.linalg.norm(theta, axis=1), rtol=1e-12
        )
    assert np.any(theta != 0)
    # conventional: no adaptation, alpha_reg ignored
    np.testing.assert_array_equal(base.theta_hat, 0.0)
    assert not base.diagnostics.adapting.any()


def test_saturation_and_anti_windup(config, structure):
    limited = replace(
        config,
        mode='conventional',
        torque_limit_nm=np.full(6, 1e-3),
        integral_limit_rad_s=np.full(6, 0.05),
    )
    controller = ComputedTorqueController(limited, structure)
    q = np.zeros(6)
    q_des = np.array([0.5, -0.5, 0.5, -0.5, 0.5, -0.5])
    controller.command(0.0, q, np.zeros(6), q_des, np.zeros(6), np.zeros(6))
    first = controller.diagnostics
    assert first.saturated.all()
    np.testing.assert_array_equal(np.abs(first.tau_cmd), 1e-3)
    np.testing.assert_allclose(first.e_int, q_des * TS)  # first tick integrates
    for k in range(1, 50):
        controller.command(k * TS, q, np.zeros(6), q_des, np.zeros(6), np.zeros(6))
    d = controller.diagnostics
    assert d.saturated.all()
    # a joint saturated in the direction its e integrates (dtau_i / de_int_i = Ki M_ii > 0)
    # stops integrating; one whose torque the coupling in M pushed the other way goes on
    pushing = np.sign(d.tau_unsat) == np.sign(q_des)
    assert pushing.sum() >= 3
    np.testing.assert_array_equal(d.integrating, ~pushing)
    np.testing.assert_allclose(d.e_int[pushing], q_des[pushing] * TS)
    assert np.all(np.abs(d.e_int[~pushing]) > 10 * np.abs(q_des[~pushing]) * TS)
    # without saturation the clamp bounds it
    clamp = ComputedTorqueController(replace(limited, torque_limit_nm=np.full(6, 1e6)), structure)
    for k in range(500):
        clamp.command(k * TS, q, np.zeros(6), q_des, np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(np.abs(clamp.diagnostics.e_int), 0.05)
    assert not clamp.diagnostics.saturated.any()


@pytest.mark.parametrize(
    'bad, match',
    [
        ({'q': np.r_[np.zeros(5), np.nan]}, r'q\[5\]: expected a finite value, found nan'),
        ({'qd_des': np.zeros(5)}, r'qd_des: expected shape \(6,\), found \(5,\)'),
        ({'qdd_des': np.full(6, np.inf)}, r'qdd_des\[0\]: expected a finite value'),
        ({'t': float('nan')}, 't: expected a finite time'),
    ],
)
def test_bad_input_raises_and_changes_nothing(bad, match, config, structure):
    controller = ComputedTorqueController(config, structure)
    q, qd, q_des, qd_des, qdd_des = _state(30)
    controller.command(0.0, q, qd, q_des, qd_des, qdd_des)
    before = (controller.theta_hat, controller.diagnostics.e_int, controller.last_tick_s)
    args = {'t': TS, 'q': q, 'qd': qd, 'q_des': q_des, 'qd_des': qd_des, 'qdd_des': qdd_des}
    args.update(bad)
    with pytest.raises(ControllerInputError, match=match):
        controller.command(**args)
    np.testing.assert_array_equal(controller.theta_hat, before[0])
    np.testing.assert_array_equal(controller.diagnostics.e_int, before[1])
    assert controller.last_tick_s == before[2]


def test_stale_tick_is_rejected(config, structure):
    controller = ComputedTorqueController(config, structure)
    q, qd, q_des, qd_des, qdd_des = _state(40)
    controller.command(2 * TS, q, qd, q_des, qd_des, qdd_des)
    for t in (2 * TS, TS):
        with pytest.raises(StaleInputError, match='expected a time after the last computed'):
            controller.command(t, q, qd, q_des, qd_des, qdd_des)
    controller.reset()
    controller.command(0.0, q, qd, q_des, qd_des, qdd_des)  # a new run starts over


def _rigid_closed_loop(
    controller, reference, q0, n_ticks, disturbance=None, substeps=4, period_s=TS
):
    """Rigid plant = the controller's own model (ABA), RK4 sub-steps, zero-order hold.

    Returns the errors, ``||theta_hat_i||`` and the drive ``||Gamma_i phi_i e_i||`` of eq. (23)
    per tick."""
    model, cfg = controller.model, controller.config
    data = model.createData()
    h = period_s / substeps
    q, v = np.array(q0, dtype=float), np.zeros(6)
    errors, norms, drive = (np.zeros((n_ticks, 6)) for _ in range(3))
    for k in range(n_ticks):
        t = k * period_s
        q_des, qd_des, qdd_des = reference(t)
        tau = controller.command(t, q, v, q_des, qd_des, qdd_des)
        d = controller.diagnostics
        errors[k], norms[k] = d.e, d.theta_norm
        phi = regressor(qdd_des, d.e, d.ed, *cfg.modal_omega_rad_s, cfg.modal_damping_ratio)
        drive[k] = np.linalg.norm(cfg.gamma_matrix * phi * (d.e * d.adapting)[:, None], axis=1)
        if disturbance is not None:
            tau = tau + disturbance(t)
        for _ in range(substeps):
            k1v, k1a = v, pin.aba(model, data, q, v, tau)
            k2v = v + h / 2 * k1a
            k2a = pin.aba(model, data, q + h / 2 * k1v, k2v, tau)
            k3v = v + h / 2 * k2a
            k3a = pin.aba(model, data, q + h / 2 * k2v, k3v, tau)
            k4v = v + h * k3a
            k4a = pin.aba(model, data, q + h * k3v, k4v, tau)
            q = q + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            v = v + h / 6 * (k1a + 2 * k2a + 2 * k3a + k4a)
    return errors, norms, drive


def _sine_reference(t):
    a, w = np.array([0.4, 0.3, -0.3, 0.2, 0.3, 0.5]), 2.0
    return a * np.sin(w * t), a * w * np.cos(w * t), -a * w * w * np.sin(w * t)


def test_perfect_model_tracks_with_vanishing_error(config, structure):
    """The shipped quintic reference (trajectory core), an initial error of 0.05 rad on every
    joint: tracking error O(Ts) while the reference moves (the torque is held over a period
    in which qdd_d changes), then -> 0 once it rests."""
    files = [PAPER_PARAMS, ROOT / 'ws/src/trajectory/config/reference.yaml']
    generator = ReferenceGenerator(
        ReferenceConfig.from_params(read_node_params(files, 'reference_node'))
    )
    controller = ComputedTorqueController(config.with_mode('conventional'), structure)
    q0 = generator.sample(0.0)[0] + 0.05
    n = 3000
    errors, _, _ = _rigid_closed_loop(controller, generator.sample, q0, n)
    peak = np.abs(errors).max(axis=1)
    assert peak[0] == pytest.approx(0.05)
    t = np.arange(n) * TS
    moving = (t > 0.8) & (t < generator.end_time_s)
    assert 1e-7 < peak[moving].max() < 1e-3 * peak[0]
    assert peak[t > generator.end_time_s + 1.0].max() < 1e-9


def test_sampled_tracking_residual_is_first_order_in_ts(config, structure):
    """On a sine reference the residual comes from the zero-order hold: halving Ts halves it."""
    residual = []
    for ts in (1e-3, 5e-4):
        cfg = replace(config, mode='conventional', control_period_s=ts)
        controller = ComputedTorqueController(cfg, structure)
        errors, _, _ = _rigid_closed_loop(
            controller, _sine_reference, _sine_reference(0)[0], int(round(2.0 / ts)), period_s=ts
        )
        residual.append(np.abs(errors[len(errors) // 2 :]).max())
    assert residual[0] < 1e-4
    assert residual[1] / residual[0] == pytest.approx(0.5, abs=0.05)


def test_small_error_decays_like_the_designed_triple_pole(config, structure):
    """e(t) of the sampled loop follows e''' + Kv e'' + Kp e' + Ki e = 0 within O(Ts lambda)."""
    controller = ComputedTorqueController(config.with_mode('conventional'), structure)
    q_ref = np.array([0.2, 0.4, -0.3, 0.2, 0.1, -0.2])
    e0 = 1e-3

    def hold(_t):
        return q_ref, np.zeros(6), np.zeros(6)

    errors, _, _ = _rigid_closed_loop(controller, hold, q_ref - e0, 600)
    kp, kv, ki = config.kp[0], config.kv[0], config.ki[0]
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki, -kp, -kv]])  # z = int e, e, e'
    t = np.arange(600) * TS
    expected = np.array([(expm(A * tk) @ [0.0, e0, 0.0])[1] for tk in t])
    np.testing.assert_allclose(
        errors, np.repeat(expected[:, None], 6, axis=1), rtol=0, atol=0.03 * e0
    )
    assert np.abs(errors[-1]).max() < 0.01 * e0
    # (the integral starts at 0, so an initial error undershoots before it settles:
    # e = e0 (1 + lt - l^2 t^2) exp(-lt), minimum -5 exp(-3) e0 at lt = 3; reference tracking
    # from rest does not, see the no-load run in test_inprocess_controller.py)
    assert errors.min() == pytest.approx(-5 * np.exp(-3) * e0, rel=0.03)


@pytest.mark.parametrize('sigma', [1.0, 0.0], ids=['sigma', 'no-sigma'])
def test_estimates_stay_bounded_under_a_bounded_disturbance(sigma, config, structure):
    """UUB (paper Sec. 2.3): a persistent bounded disturbance keeps |e| above the dead zone; with
    sigma > 0 the estimates stay below max ||Gamma_i phi_i e_i|| / sigma, with sigma = 0 they
    keep growing (drift)."""
    cfg = replace(config, sigma=sigma)
    controller = ComputedTorqueController(cfg, structure)
    amplitude = np.array([0.0, 0.05, 0.02, 0.0, 0.0, 0.0])

    def disturbance(t):
        return amplitude * np.sin(2 * np.pi * 1.3 * t)

    def hold(_t):
        return np.array([0.0, 0.5, -0.4, 0.3, 0.0, 0.0]), np.zeros(6), np.zeros(6)

    n = 20000
    errors, norms, drive = _rigid_closed_loop(
        controller, hold, hold(0)[0], n, disturbance, substeps=1
    )
    assert np.isfinite(norms).all()
    active = np.abs(errors[:, 1]) > cfg.dead_zone_rad
    assert active.mean() > 0.3  # the disturbance keeps adapting on
    quarter = n // 4
    late, early = norms[3 * quarter :, 1].max(), norms[quarter : 2 * quarter, 1].max()
    print(
        f'sigma={sigma}: max |theta_2| 2nd quarter {early:.4g}, 4th quarter {late:.4g}, '
        f'max drive |Gamma_2 phi_2 e_2| {drive[:, 1].max():.4g}'
    )
    if sigma > 0:
        # theta(k+1) = (1 - Ts sigma) theta(k) + Ts u(k), |u(j)| <= U(k) for j <= k
        #   =>  |theta(k+1)| <= U(k) / sigma  (norms[k] is theta(k+1), drive[k] is |u(k)|)
        running = np.maximum.accumulate(drive, axis=0)
        assert np.all(norms <= running / sigma * (1 + 1e-9))
        assert late <= 1.02 * early  # not growing: ultimately bounded
    else:
        assert late > 1.2 * early  # drift without the leakage


def test_motor_damping_term_is_collocated_and_needs_the_motor_velocity(config, structure):
    """The flexible-joint term (beyond the paper): tau gains -B_c (thd - qd) before the clip,
    and the command refuses to run without thd."""
    b_c = np.array([0.3, 0.2, 0.1, 0.05, 0.02, 0.005])
    damped = replace(config, motor_damping_nms_per_rad=b_c)
    assert damped.uses_motor_state and not config.uses_motor_state
    q, qd, q_des, qd_des, qdd_des = _state(3)
    q_des = q + 1e-4  # small errors: no saturation
    thetad = qd + np.array([0.5, -0.4, 0.3, -0.2, 0.1, -0.05])
    plain = ComputedTorqueController(config, structure).command(0.0, q, qd, q_des, qd_des, qdd_des)
    law = ComputedTorqueController(damped, structure)
    tau = law.command(0.0, q, qd, q_des, qd_des, qdd_des, thetad=thetad)
    assert np.all(np.abs(plain) < config.torque_limit_nm)
    np.testing.assert_allclose(tau, plain - b_c * (thetad - qd), rtol=1e-12, atol=1e-12)
    with pytest.raises(ControllerInputError, match='thetad: expected the motor velocity'):
        ComputedTorqueController(damped, structure).command(0.0, q, qd, q_des, qd_des, qdd_des)
    with pytest.raises(ControllerInputError, match=r'thetad\[1\]'):
        bad = thetad.copy()
        bad[1] = np.nan
        ComputedTorqueController(damped, structure).command(
            0.0, q, qd, q_des, qd_des, qdd_des, thetad=bad
        )
