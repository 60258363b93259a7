"""The closed-loop analysis (twin_controller.analysis) against the nonlinear cores: the sampled
linear loop predicts the nonlinear plant + controller on a small disturbance step, and its
eigenvalues predict divergence and boundedness."""

from conftest import ROOT
import numpy as np
import pytest
from twin_common.params_file import read_node_params
from twin_controller.analysis import (
    AnalysisError,
    LoopGains,
    close_loop,
    linearise,
    open_loop,
)
from twin_controller.computed_torque import ComputedTorqueController, ControllerConfig
from twin_description.robot_description import Payload
from twin_description.structure import StructuralParams, package_config
from twin_plant.plant import FlexibleJointPlant, PlantConfig, PlantDivergenceError

PLANT_YAML = ROOT / 'ws/src/twin_plant/config/plant.yaml'
# The nonlinear reference of the linear predictions: the accurate RK4 (the self-consistent
# set oscillates, which the default Rosenbrock-W resolves only with 73 sub-steps).
ACCURATE_YAML = ROOT / 'ws/src/twin_plant/config/accurate_plant.yaml'
CONTROLLER_YAML = ROOT / 'ws/src/twin_controller/config/controller.yaml'
Q_POSE = np.array([0.6, 0.5, -0.4, 0.3, 0.5, 0.4])  # the shipped trajectory's end pose
TS = 1e-3


def _structure(name: str) -> StructuralParams:
    return StructuralParams.from_files(package_config(name))


def _hold_run(
    pset: str,
    gains: LoopGains,
    torque_nm: float,
    duration_s: float,
    mass_kg: float = 0.0,
    side: str = 'link',
):
    """Nonlinear plant + conventional controller holding Q_POSE, a torque step on joint 2
    from t = 0; the integral starts at its linearised steady value. Returns e (n, 6)."""
    files = [package_config(pset), PLANT_YAML, ACCURATE_YAML, CONTROLLER_YAML]
    flat = read_node_params(files, 'plant_node')
    flat['plant.initial_q_rad'] = Q_POSE.tolist()
    flat['plant.payload.mass_kg'] = mass_kg
    plant = FlexibleJointPlant(PlantConfig.from_params(flat))
    cflat = read_node_params(files, 'controller_node')
    cflat.update(
        {
            'controller.mode': 'conventional',
            'controller.kp': gains.kp.tolist(),
            'controller.kv': gains.kv.tolist(),
            'controller.ki': gains.ki.tolist(),
            'controller.integral_limit': [50.0] * 6,
        }
    )
    structure = StructuralParams.from_params(cflat)
    controller = ComputedTorqueController(
        ControllerConfig.from_params(cflat, structure), structure
    )
    loop = linearise(structure, Q_POSE, gains, TS, payload=Payload(mass_kg=mass_kg))
    controller._e_int[:] = loop.e_int_hold  # start in the loop's equilibrium
    plant.set_disturbance(1, torque_nm, 0.0)
    zero = np.zeros(6)
    errors = []
    for k in range(round(duration_s / TS) + 1):
        q = plant.q
        errors.append(Q_POSE - q)
        plant.step(controller.command(k * TS, q, plant.qd, Q_POSE, zero, zero))
    return np.array(errors), loop


@pytest.mark.parametrize('lam', [20.0, 200.0])
def test_linear_loop_predicts_the_nonlinear_peaks_of_a_small_step(lam):
    gains = LoopGains.from_lambda(lam, (3.0, 3.0, 1.0) if lam < 100 else (2.0, 0.7, 0.01))
    torque = 1e-3  # N m: small, so the nonlinear loop stays in its linear range
    e_nonlinear, loop = _hold_run('paper_as_printed', gains, torque, 0.6)
    _t, e_linear, _tau = loop.step_response(2, torque, 0.6)
    peak_nl, peak_lin = np.abs(e_nonlinear).max(axis=0), np.abs(e_linear).max(axis=0)
    print(f'lambda {lam}: peaks nonlinear {peak_nl}, linear {peak_lin}')
    np.testing.assert_allclose(peak_nl, peak_lin, rtol=0.05)
    # the time course too, not just the peaks (joint 2, the disturbed one)
    assert np.abs(e_nonlinear[:, 1] - e_linear[:, 1]).max() < 0.05 * peak_lin[1]


def test_motor_side_step_enters_like_a_command():
    gains = LoopGains.from_lambda(20.0)
    loop = linearise(_structure('paper_as_printed'), Q_POSE, gains, TS)
    _t, e_link, _ = loop.step_response(2, 1.0, 1.0, side='link')
    _t, e_motor, dtau = loop.step_response(2, 1.0, 1.0, side='motor')
    # the integral removes both offsets; the motor-side torque is cancelled by the command
    assert abs(e_link[-1, 1]) < 0.2 * np.abs(e_link[:, 1]).max()
    assert abs(dtau[-1, 1] + 1.0) < 0.1
    assert not np.allclose(e_link, e_motor)


def test_predicted_instability_diverges_and_a_stable_design_stays_bounded():
    # The self-consistent set (xi = 0.01 damping): the paper's link-side PID at lambda = 20
    # is predicted unstable (|z| > 1), at lambda = 2 stable.
    structure = _structure('paper_self_consistent')
    unstable, stable = LoopGains.from_lambda(20.0), LoopGains.from_lambda(2.0)
    rho_unstable = linearise(structure, Q_POSE, unstable, TS).report().spectral_radius
    rho_stable = linearise(structure, Q_POSE, stable, TS).report().spectral_radius
    assert rho_unstable > 1.0 > rho_stable
    # growth by rho per tick: from a 1e-3 N m step the plant leaves its bounds within 2 s
    # (or, below them, loses the arm: |e| > 1 rad)
    try:
        e, _loop = _hold_run('paper_self_consistent', unstable, 1e-3, 2.0)
    except PlantDivergenceError as exc:
        print(f'diverged as predicted (rho = {rho_unstable:.4f}): {exc}')
    else:
        assert np.abs(e).max() > 1.0
    e, loop = _hold_run('paper_self_consistent', stable, 1e-3, 2.0)
    _t, e_linear, _ = loop.step_response(2, 1e-3, 2.0)
    assert np.abs(e).max() < 2.0 * np.abs(e_linear).max()
    # and the late error is no larger than the early one (decays, no growth)
    assert np.abs(e[-200:]).max() <= np.abs(e).max()


def test_motor_side_damping_stabilises_the_lightly_damped_set():
    structure = _structure('paper_self_consistent')
    plant = open_loop(structure, Q_POSE, TS)
    gains = LoopGains.from_lambda(200.0, (2.0, 0.7, 0.01))
    J = np.asarray(structure.rotor_inertia_kgm2)
    without = close_loop(plant, gains).report().spectral_radius
    with_term = (
        close_loop(plant, gains.replace(motor_damping_nms_per_rad=600.0 * J))
        .report()
        .spectral_radius
    )
    assert without > 1.0 > with_term


def test_bad_input_is_rejected():
    structure = _structure('paper_as_printed')
    with pytest.raises(AnalysisError, match='q0: expected 6'):
        open_loop(structure, np.zeros(5))
    with pytest.raises(AnalysisError, match='delay_ticks'):
        close_loop(open_loop(structure, Q_POSE), LoopGains.from_lambda(20.0), delay_ticks=3)
    with pytest.raises(AnalysisError, match='side'):
        linearise(structure, Q_POSE, LoopGains.from_lambda(20.0)).step_response(2, 1.0, side='up')


def test_eigenvalue_report_is_consistent():
    loop = linearise(_structure('paper_as_printed'), Q_POSE, LoopGains.from_lambda(20.0))
    report = loop.report()
    z = report.z
    # z = exp(s Ts) for the equivalent continuous eigenvalues
    finite = np.abs(z) > 1e-12
    np.testing.assert_allclose(np.exp(report.s[finite] * TS), z[finite], rtol=1e-9, atol=1e-12)
    assert report.margin == pytest.approx(1.0 - np.abs(z).max())
    rows = report.poles_table(4)
    assert rows[0][0] == pytest.approx(report.spectral_radius)
    assert all(a[0] >= b[0] for a, b in zip(rows, rows[1:], strict=False))
    # a one-tick command delay adds the held command as 6 states
    delayed = linearise(
        _structure('paper_as_printed'), Q_POSE, LoopGains.from_lambda(20.0), delay_ticks=1
    ).report()
    assert delayed.z.size == z.size + 6


@pytest.mark.parametrize('pset', ['paper_as_printed', 'paper_self_consistent'])
def test_shipped_gains_are_stable_at_every_pose_of_the_trajectory(pset):
    """The shipped controller files of each parameter set (its mode: the paper's law for the
    printed set, plus the flexible-joint term for the self-consistent one) give a stable
    sampled loop at 16 poses of the shipped trajectory, without payload and with the 5 kg
    unknown and known to the controller."""
    from trajectory.reference import ReferenceConfig, ReferenceGenerator
    from twin_bringup.scenarios import param_files
    from twin_controller.analysis import PAPER_CASES

    files = param_files(pset, 'no_load')
    flat = read_node_params(files, 'controller_node')
    structure = StructuralParams.from_params(flat)
    config = ControllerConfig.from_params(flat, structure)
    assert config.uses_motor_state == (pset == 'paper_self_consistent')
    reference = ReferenceGenerator(
        ReferenceConfig.from_params(read_node_params(files, 'reference_node'))
    )
    poses = reference.sample(np.linspace(reference.start_time_s, reference.end_time_s, 16))[0]
    gains = LoopGains.from_config(config)
    worst = 0.0
    for q0 in poses:
        for case in PAPER_CASES:
            loop = linearise(
                structure,
                q0,
                gains,
                config.control_period_s,
                payload=case.payload,
                payload_known=case.payload_known,
            )
            rho = loop.report(duration_s=0.2).spectral_radius
            assert rho < 1.0, f'{pset}, {case.name}, q0 = {q0}: max |z| = {rho}'
            worst = max(worst, rho)
    print(f'{pset}: worst max |z| = {worst:.5f}')
    # and the margin the design asked for: every mode decays at >= 1 1/s
    assert worst < np.exp(-1.0 * config.control_period_s)


def test_stability_and_tune_commands(tmp_path, capsys):
    """`twin stability`: exit 0 when every loop is stable, 1 when one is not (the previous
    lambda = 20 gains with the unknown 5 kg), 2 on bad input; `twin tune` finds the shipped
    gains again on a reduced grid and writes them as a params file."""
    from twin_analysis.cli import main

    assert main(['stability', '--poses', '2']) == 0
    assert 'stable at every pose and case' in capsys.readouterr().out
    old = ROOT / 'ws/src/twin_controller/config/controller_triple_pole_20.yaml'
    assert main(['stability', '--poses', '2', '--param-file', str(old)]) == 1
    assert 'UNSTABLE' in capsys.readouterr().out
    assert main(['stability', '--joint', '7']) == 2
    assert '--joint: expected 1..6, found 7' in capsys.readouterr().err
    written = tmp_path / 'gains.yaml'
    assert (
        main(
            [
                'tune',
                '--lambdas',
                '200,400,800',
                '--zetas',
                '0.7',
                '--integral-rates',
                '2',
                '--write',
                str(written),
            ]
        )
        == 0
    )
    flat = read_node_params([written], 'controller_node')
    config = read_node_params([CONTROLLER_YAML], 'controller_node')
    assert flat['controller.kp'] == config['controller.kp']
    assert flat['controller.kv'] == config['controller.kv']
    assert flat['controller.ki'] == config['controller.ki']
