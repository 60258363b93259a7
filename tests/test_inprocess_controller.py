"""Closed loop of the real cores through the in-process runner (plant + reference + controller,
the lockstep graph without DDS): no-load settling without overshoot, an unknown payload in both
modes, and the estimates under the 10 N m disturbance."""

from conftest import ROOT
import numpy as np
import pytest
from twin_bringup.inprocess import build_cores, run_inprocess
from twin_bringup.scenarios import Disturbance, param_files
from twin_common.params_file import ParamsError

HOLD_FROM_S = 3.0  # 1.5 s after the 1.5 s motion ends: the "steady state" of a 5 s run
TRIPLE_POLE_20 = ROOT / 'ws/src/twin_controller/config/controller_triple_pole_20.yaml'


def _settling_time(t, q, q_final, step, band=0.02):
    """First time after which |q - q_final| <= band |step| for good, per joint."""
    outside = np.abs(q - q_final) > band * np.abs(step)
    last = np.array(
        [
            np.flatnonzero(outside[:, j])[-1] if outside[:, j].any() else -1
            for j in range(q.shape[1])
        ]
    )
    return t[np.minimum(last + 1, len(t) - 1)]


def test_no_load_settles_within_2_s_without_overshoot():
    files = param_files(scenario='no_load')
    result = run_inprocess(files, 3.0)
    assert result.mode == 'regression' and result.parameter_set == 'paper_as_printed'
    q_final, q0 = result.q_des[-1], result.q[0]
    step = q_final - q0
    assert np.all(np.abs(step) > 0.2)
    settling = _settling_time(result.t, result.q, q_final, step)
    overshoot = np.max(np.sign(step) * (result.q - q_final), axis=0) / np.abs(step)
    print(
        f'settling (2 % of the step) {settling} s, overshoot {overshoot} of the step, '
        f'max |e| {np.abs(result.e).max(axis=0)} rad'
    )
    # paper Sec. 4: all joints at their targets within 1.5-2 s, no noticeable overshoot; the
    # reference itself enters the 2 % band at 1.298 s and rests from 1.5 s
    assert np.all(settling <= 2.0)
    reference_settling = _settling_time(result.t, result.q_des, q_final, step)
    np.testing.assert_allclose(settling, reference_settling, atol=0.005)
    assert np.all(overshoot < 1e-4)
    assert np.abs(result.e).max() < 1e-3 * np.abs(step).min()
    # the integral pole of the design sits at -2 1/s: 3.5 s after the motion ~1e-8 rad remain
    assert np.abs(result.q[-1] - q_final).max() < 1e-7
    # no load: the error stays inside the dead zone, so regression = conventional exactly
    assert not result.adapting.any()
    np.testing.assert_array_equal(result.theta_norm, 0.0)
    np.testing.assert_array_equal(result.tau_reg, 0.0)


def _linear_error_poles(cores, q):
    """Eigenvalues of the conventional loop linearised at rest at q (rigid joints):

    ``e'' = -M_t^-1 [M_c (Kv e' + Kp e + Ki int e) + (dG_t/dq - dG_c/dq) e]`` with the plant's
    ``M_t`` (+ J) and ``G_t`` (payload included) and the model's ``M_c`` (+ J) and ``G_c``."""
    import pinocchio as pin

    plant, controller = cores.plant, cores.controller
    model, cfg = controller.model, controller.config
    data = model.createData()
    m_model = pin.crba(model, data, q)
    m_true = plant.mass_matrix(q) + np.diag(plant.config.structure.rotor_inertia_kgm2)
    h, eye = 1e-6, np.eye(6)
    gradient = np.column_stack(
        [
            (
                plant.gravity_torque(q + h * eye[i])
                - plant.gravity_torque(q - h * eye[i])
                - pin.computeGeneralizedGravity(model, data, q + h * eye[i])
                + pin.computeGeneralizedGravity(model, data, q - h * eye[i])
            )
            / (2 * h)
            for i in range(6)
        ]
    )
    n = 6
    A = np.zeros((3 * n, 3 * n))
    A[:n, n : 2 * n] = np.eye(n)
    A[n : 2 * n, 2 * n :] = np.eye(n)
    A[2 * n :, :n] = -np.linalg.solve(m_true, m_model * cfg.ki)
    A[2 * n :, n : 2 * n] = -np.linalg.solve(m_true, m_model * cfg.kp + gradient)
    A[2 * n :, 2 * n :] = -np.linalg.solve(m_true, m_model * cfg.kv)
    return np.linalg.eigvals(A)


def test_unknown_payload_regression_vs_conventional_with_the_previous_gains(tmp_path):
    """The previous gains (lambda = 20 triple pole, ``controller_triple_pole_20.yaml``), the
    same in both modes, 0.5 kg at the tool (about the arm's own mass) that the model does not
    know.

    Physics: the computed-torque PID's torque-level stiffness is ``M_c Kp``: ~20 N m/rad at
    joint 2 but only ~0.6 N m/rad at the light wrist joints 4, 5. The unmodelled payload on the
    upright arm is an inverted pendulum whose gravity gradient (a negative stiffness, ~m g l =
    0.5 kg 9.81 m/s^2 0.1 m) the model's G does not compensate; with the inertia also up to
    ~10x larger than modelled, the linearised conventional loop at the final pose is unstable
    (a pair of poles with Re > 0, checked below; the elastic joints change it by < 1e-3 1/s)
    and oscillates with growing amplitude until the nonlinearities bound it. The regression
    term adds torque-level stiffness independent of the model's inertia (eq. 20's e terms,
    adapted by eq. 23) and restores stability: a bounded residual oscillation (UUB).
    """
    payload = tmp_path / 'payload_0.5kg.yaml'
    payload.write_text('plant_node:\n  ros__parameters:\n    plant.payload.mass_kg: 0.5\n')
    files = param_files(scenario='payload', extra=[TRIPLE_POLE_20, payload])
    cores = build_cores(files)
    assert cores.plant.config.payload.mass_kg == 0.5
    q_final = cores.reference.sample(HOLD_FROM_S)[0]
    assert _linear_error_poles(cores, q_final).real.max() > 0.1
    no_load = build_cores(param_files(scenario='no_load', extra=[TRIPLE_POLE_20]))
    assert _linear_error_poles(no_load, q_final).real.max() < -15.0

    steady = {}
    for mode in ('conventional', 'regression'):
        result = run_inprocess(files, 5.0, controller_mode=mode)
        assert result.mode == mode
        hold = result.t >= HOLD_FROM_S
        steady[mode] = np.abs(result.e[hold]).max(axis=0)
        print(
            f'{mode}: max |e| over t >= {HOLD_FROM_S} s per joint {steady[mode]} rad, '
            f'peak-to-peak {np.ptp(result.e[hold], axis=0)} rad'
        )
        if mode == 'conventional':
            np.testing.assert_array_equal(result.theta_norm, 0.0)
        else:
            assert result.adapting.any() and np.isfinite(result.theta_norm).all()
    conventional, regression = steady['conventional'].max(), steady['regression'].max()
    assert conventional > 0.3  # the conventional loop is far off (unstable)
    assert regression < 0.15 * conventional
    assert np.all(steady['regression'] < steady['conventional'])


def test_designed_gains_hold_the_unknown_5_kg_payload():
    """The shipped (designed) gains: the paper's 5 kg, unknown to the controller, is held in
    both modes (the rigid linearisation above is stable; the old gains lose the arm)."""
    files = param_files(scenario='payload')
    cores = build_cores(files)
    assert cores.plant.config.payload.mass_kg == 5.0
    q_final = cores.reference.sample(HOLD_FROM_S)[0]
    assert _linear_error_poles(cores, q_final).real.max() < -1.0
    result = run_inprocess(files, 3.5)
    hold = result.t >= HOLD_FROM_S
    print(
        f'5 kg, regression: max |e| {np.abs(result.e).max(axis=0)} rad, over t >= 3 s '
        f'{np.abs(result.e[hold]).max(axis=0)} rad'
    )
    assert np.abs(result.e).max() < 0.05
    assert np.abs(result.e[hold]).max() < 1e-3


def test_estimates_bounded_under_the_10_nm_disturbance():
    """Scenario 'disturbance': 10 N m on joint 2 from t = 2 s (twin_launch section, applied by
    the runner before tick 0). The estimates follow eq. (23), so ||theta_hat_i(k+1)|| <=
    max_{j<=k} ||Gamma_i phi_i(j) e_i(j)|| / sigma; they settle instead of drifting."""
    files = param_files(scenario='disturbance')
    result = run_inprocess(files, 5.0)
    cores = build_cores(files)
    cfg = cores.controller.config
    # the scheduled disturbance, held per period, on joint 2 only
    expected = np.zeros_like(result.disturbance)
    expected[result.t >= 2.0, 1] = 10.0
    np.testing.assert_array_equal(result.disturbance, expected)
    from twin_controller.adaptation import regressor

    w1, w2 = cfg.modal_omega_rad_s
    drive = np.array(
        [
            np.linalg.norm(
                cfg.gamma_matrix
                * regressor(
                    result.qdd_des[k], result.e[k], result.ed[k], w1, w2, cfg.modal_damping_ratio
                )
                * (result.e[k] * result.adapting[k])[:, None],
                axis=1,
            )
            for k in range(len(result.t))
        ]
    )
    running = np.maximum.accumulate(drive, axis=0)
    assert np.all(result.theta_norm <= running / cfg.sigma * (1 + 1e-9))
    assert np.isfinite(result.q).all() and result.adapting[:, 1].any()
    late = result.t >= 4.0
    middle = (result.t >= 3.0) & (result.t < 4.0)
    # the joint-2 estimate peaks after the step and then does not grow (UUB)
    assert result.theta_norm[late, 1].max() <= result.theta_norm[middle, 1].max() * 1.02
    peak = np.abs(result.e[result.t >= 2.0]).max(axis=0)
    print(
        f'disturbance, regression: peak |e| after t = 2 s {peak} rad, max |theta_hat| '
        f'{result.theta_norm.max(axis=0)}'
    )
    assert peak[1] < 0.5


def test_runner_rejects_a_duration_off_the_tick_grid_and_a_period_mismatch(tmp_path):
    files = param_files(scenario='no_load')
    with pytest.raises(ParamsError, match='duration_s: expected a positive whole number'):
        run_inprocess(files, 0.0105)
    other = tmp_path / 'period.yaml'
    other.write_text(
        'controller_node:\n  ros__parameters:\n    controller.control_period_s: 0.002\n'
    )
    with pytest.raises(ParamsError, match="expected the plant's period"):
        build_cores([*files, other])
    # an explicit disturbance replaces the files' one; False removes it
    short = run_inprocess(
        param_files(scenario='disturbance'),
        0.01,
        disturbance=Disturbance(joint=3, torque_nm=-1.0, start_s=0.005),
    )
    assert short.disturbance[-1, 2] == -1.0 and short.disturbance[:5].max() == 0.0
    none = run_inprocess(param_files(scenario='disturbance'), 0.01, disturbance=False)
    assert not none.disturbance.any()
    assert str(ROOT) in none.files[0]
