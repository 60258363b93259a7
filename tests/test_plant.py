"""Pure core of the flexible-joint plant: configuration, integration, physics identities."""

import dataclasses
import math

from conftest import PAPER_PARAMS, ROOT
import numpy as np
import pinocchio as pin
import pytest
from twin_common.params_file import read_node_params
from twin_description.robot_description import TOOL_FRAME, build_model
from twin_description.structure import StructuralParams
from twin_plant.command import CommandError, CommandParser
from twin_plant.disturbance import (
    DisturbanceRequestError,
    DisturbanceSchedule,
    RequestMemo,
    parse_disturbance_request,
)
from twin_plant.integration import (
    RK4_PHASE_LIMIT,
    RK4_STABILITY_RADIUS,
    SubstepError,
    check_substep,
    expm,
    min_exponential_substeps,
    min_rosenbrock_substeps,
    min_substeps,
)
from twin_plant.plant import (
    PLANT_SCHEMA,
    FlexibleJointPlant,
    PlantConfig,
    PlantConfigError,
    PlantDivergenceError,
)

PLANT_YAML = ROOT / 'ws/src/twin_plant/config/plant.yaml'
ACCURATE_YAML = ROOT / 'ws/src/twin_plant/config/accurate_plant.yaml'
POSE = np.array([0.3, 0.5, -0.4, 0.2, 0.1, -0.2])


@pytest.fixture(scope='module')
def shipped() -> dict:
    return read_node_params([PAPER_PARAMS, PLANT_YAML], 'plant_node')


@pytest.fixture(scope='module')
def flat() -> dict:
    """The accurate classical RK4 (config/accurate_plant.yaml): the physics identities below
    hold at its tolerances; the other integrators have their own tests and tolerances."""
    return read_node_params([PAPER_PARAMS, PLANT_YAML, ACCURATE_YAML], 'plant_node')


@pytest.fixture(scope='module')
def default_config(shipped) -> PlantConfig:
    return PlantConfig.from_params(shipped, 'shipped files')


@pytest.fixture(scope='module')
def rk4_config(flat) -> PlantConfig:
    return PlantConfig.from_params(flat, 'accurate_plant.yaml')


def _config(flat: dict, overrides: dict | None = None) -> PlantConfig:
    return PlantConfig.from_params({**flat, **(overrides or {})}, 'test')


def _rk4_amplification(z):
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


# -- configuration -----------------------------------------------------------------------
def test_shipped_config(default_config, rk4_config):
    c = default_config
    assert set(PLANT_SCHEMA.names) == set(read_node_params([PLANT_YAML], 'plant_node'))
    assert c.period_ns == 1_000_000 and c.substeps == 1 and c.integrator == 'rosenbrock_w'
    assert c.substep_s == pytest.approx(1e-3, rel=1e-15)
    assert c.n_ticks == 0 and c.mode == 'lockstep' and c.safe_mode == 'brake'
    c = rk4_config
    assert c.integrator == 'rk4' and c.substeps == 32
    assert c.substep_s == pytest.approx(31.25e-6, rel=1e-15)
    # The paper's printed D makes the fastest eigenvalue real, ~ -D (1/J + 1/M_66).
    fastest = c.spectrum[np.argmax(np.abs(c.spectrum))]
    assert abs(fastest.imag) < 1e-6 * abs(fastest) and -7e4 < fastest.real < -4e4
    assert np.abs(c.spectrum).max() * c.substep_s <= RK4_STABILITY_RADIUS


def test_config_round_trips_through_its_schema(default_config):
    """The config's schema attributes give back the flat dictionary it was built from."""
    flat = PLANT_SCHEMA.to_params(default_config)
    payload = default_config.payload
    flat.update(
        {
            'plant.payload.mass_kg': payload.mass_kg,
            'plant.payload.com_m': list(payload.com_m),
            'plant.payload.inertia_diag_kgm2': list(payload.inertia_diag_kgm2),
        }
    )
    again = PlantConfig.from_params({**default_config.structure.to_params(), **flat})
    for f in dataclasses.fields(PlantConfig):
        if f.name != 'origin':
            np.testing.assert_array_equal(
                getattr(again, f.name), getattr(default_config, f.name), err_msg=f.name
            )


@pytest.mark.parametrize(
    'overrides, match',
    [
        ({'plant.substeps': 16}, r'plant.substeps.*use at least 29'),
        ({'plant.substeps': 0}, r'plant.substeps.*integer >= 1'),
        ({'plant.substeps': 32.0}, r'plant.substeps.*integer'),
        ({'plant.control_period_s': -1e-3}, r'control_period_s.*> 0'),
        ({'plant.end_time_s': 0.0105}, r'end_time_s.*whole number of control periods'),
        ({'plant.staleness_s': 1e-4}, r'staleness_s.*>= the control period'),
        ({'plant.mode': 'fast'}, r'plant.mode.*lockstep\|realtime.*fast'),
        ({'plant.safe_mode': 'coast'}, r'plant.safe_mode.*brake\|hold'),
        ({'plant.initial_q_rad': [0.0] * 5}, r'initial_q_rad.*expected 6 values, found 5'),
        ({'plant.friction.coulomb_nm': [0.0] * 5 + [-1.0]}, r'coulomb_nm.\[5\].*>= 0'),
        ({'plant.payload.mass_kg': math.nan}, r'payload.mass_kg.*>= 0'),
        (
            {'plant.divergence.max_position_rad': 0.1, 'plant.initial_q_rad': [0.2] * 6},
            r'initial_q_rad.*below',
        ),
        ({'plant.substep': 32}, r"'plant.substep'.*unknown"),
        ({'plant.wait_for_start': 1}, r'wait_for_start.*bool'),
        ({'plant.disturbance_side': 'rotor'}, r'plant.disturbance_side.*link\|motor.*rotor'),
        ({'plant.tip_force_n': [0.0, 50.0]}, r'tip_force_n.*expected 3 values, found 2'),
    ],
)
def test_config_rejects(flat, overrides, match):
    with pytest.raises(PlantConfigError, match=match):
        _config(flat, overrides)


def test_config_missing_key(flat):
    params = dict(flat)
    del params['plant.staleness_s']
    with pytest.raises(PlantConfigError, match=r"'plant.staleness_s': missing"):
        PlantConfig.from_params(params)


def test_config_replace_revalidates(rk4_config):
    assert rk4_config.replace(substeps=64).substep_s == pytest.approx(1e-3 / 64)
    with pytest.raises(PlantConfigError, match='use at least'):
        rk4_config.replace(substeps=8)


# -- sub-step helper ---------------------------------------------------------------------
def test_rk4_stability_region_contains_checked_half_disk():
    radius = np.linspace(0, 2.5, 120)
    angle = np.linspace(math.pi / 2, 3 * math.pi / 2, 241)
    z = radius[:, None] * np.exp(1j * angle[None, :])
    assert np.abs(_rk4_amplification(z)).max() <= 1 + 1e-12
    assert RK4_STABILITY_RADIUS <= 2.5
    # ... and the region ends just beyond: real axis at -2.785, imaginary axis at 2.83.
    assert abs(_rk4_amplification(-2.80)) > 1 and abs(_rk4_amplification(2.84j)) > 1
    # On the negative real axis the factor stays positive (monotone decay, no ringing).
    assert _rk4_amplification(np.linspace(-RK4_STABILITY_RADIUS, 0, 200)).min() > 0


def test_check_substep_limits():
    oscillation = np.array([-1.0 + 1000j, -1.0 - 1000j])
    n = min_substeps(1e-3, oscillation)
    assert n == math.ceil(1000 * 1e-3 / RK4_PHASE_LIMIT)
    assert check_substep(1e-3, n, oscillation) == pytest.approx(1e-3 / n)
    with pytest.raises(SubstepError, match='RK4 accuracy'):
        check_substep(1e-3, n - 1, oscillation)
    overdamped = np.array([-5e4 + 0j, -10 + 0j])
    n = min_substeps(1e-3, overdamped)
    assert n == 25
    with pytest.raises(SubstepError, match='RK4 stability'):
        check_substep(1e-3, n - 1, overdamped)


# -- equilibrium, basic API --------------------------------------------------------------
def test_starts_at_rest_in_equilibrium(flat):
    config = _config(flat, {'plant.initial_q_rad': POSE.tolist(), 'plant.payload.mass_kg': 0.3})
    plant = FlexibleJointPlant(config)
    gravity = plant.gravity_torque(POSE)
    np.testing.assert_allclose(
        plant.theta - plant.q,
        gravity / config.structure.stiffness_nm_per_rad,
        rtol=1e-13,
        atol=1e-17,
    )
    np.testing.assert_allclose(plant.tau_motor, gravity, rtol=1e-14)
    for _ in range(50):
        plant.step(plant.equilibrium_torque)
    assert plant.tick == 50 and plant.time_s == 50 * 1e-3 and plant.time_ns == 50_000_000
    np.testing.assert_allclose(plant.q, POSE, atol=1e-11)
    assert np.abs(plant.qd).max() < 1e-9 and np.abs(plant.thetad).max() < 1e-9
    np.testing.assert_allclose(plant.joint_torque, gravity, atol=1e-9)


def test_step_rejects_bad_torque(default_config):
    plant = FlexibleJointPlant(default_config)
    before = plant.state
    with pytest.raises(CommandError, match=r'expected shape \(6,\), found \(5,\)'):
        plant.step(np.zeros(5))
    with pytest.raises(CommandError, match='finite'):
        plant.step(np.array([0, 0, math.nan, 0, 0, 0]))
    np.testing.assert_array_equal(plant.state, before)
    assert plant.tick == 0


def test_divergence_raises_with_time_and_joint(flat):
    config = _config(flat, {'plant.divergence.max_velocity_rad_s': 0.05})
    plant = FlexibleJointPlant(config)
    with pytest.raises(PlantDivergenceError, match=r't=0\.\d+ s: (qd|thetad) of joint\d') as err:
        for _ in range(2000):
            plant.step(np.zeros(6))  # no gravity compensation: the arm falls
    assert err.value.joint in config.structure.joint_names and err.value.time_s > 0
    with pytest.raises(PlantDivergenceError, match='qd of joint3 = nan'):
        plant.reset(qd=[0, 0, math.nan, 0, 0, 0])


def test_the_numpy_divergence_check_of_a_reset_equals_the_compiled_one(default_config):
    # reset() checks with the kernel's Python function (no numba load for a config check)
    plant = FlexibleJointPlant(default_config)
    rng = np.random.default_rng(3)
    y = plant._state_row
    bounds = np.repeat([plant._max_position, plant._max_velocity], 2 * plant._n)
    verdicts = set()
    for trial in range(400):
        y[:] = rng.uniform(-1.02, 1.02, y.size) * bounds
        if trial % 7 == 0:
            y[rng.integers(y.size)] = rng.choice([math.nan, math.inf, -math.inf])
        if trial % 11 == 0:
            y[rng.integers(y.size)] = bounds[0]  # on the bound: within
        outcomes = []
        for compiled in (True, False):
            try:
                plant._check(5, compiled=compiled)
                outcomes.append(None)
            except PlantDivergenceError as exc:
                outcomes.append(str(exc))
        assert outcomes[0] == outcomes[1], (trial, outcomes)
        verdicts.add(outcomes[0] is None)
    assert verdicts == {True, False}  # both verdicts were met


# -- rigid limit -------------------------------------------------------------------------
def _rigid_run(structure, q0, torques, period_s, substeps):
    """RK4 of (M(q) + J) qdd + C qd + G = tau_m: Pinocchio ABA with armature J."""
    model = build_model(structure)
    model.armature = np.array(structure.rotor_inertia_kgm2)
    data = model.createData()
    h = period_s / substeps
    q, v = np.array(q0, dtype=float), np.zeros(6)
    out = []
    for tau in torques:

        def f(q, v, tau=tau):
            return v, pin.aba(model, data, q, v, tau).copy()

        for _ in range(substeps):
            k1 = f(q, v)
            k2 = f(q + h / 2 * k1[0], v + h / 2 * k1[1])
            k3 = f(q + h / 2 * k2[0], v + h / 2 * k2[1])
            k4 = f(q + h * k3[0], v + h * k3[1])
            q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        out.append(q.copy())
    return np.array(out)


def test_rigid_limit(flat, structure):
    """As K grows (fixed damping ratio), the link motion tends to the rigid arm with the
    rotor inertia as armature, error ~ 1/K."""
    q0 = POSE
    base = dict(flat, **{'plant.initial_q_rad': q0.tolist()})
    plant = FlexibleJointPlant(_config(base))
    inertia = plant.mass_matrix(q0) + np.diag(structure.rotor_inertia_kgm2)
    period, n_ticks, omega = 1e-3, 300, 2 * math.pi / 0.3
    t = np.arange(n_ticks) * period
    # Open-loop feed-forward of qdd = 0.1 w^2 sin(w t) (0.6 rad per joint if the arm were
    # linear); gravity and M(q) make some joints move (fall) up to ~3 rad.
    torques = (
        plant.equilibrium_torque
        + 0.1 * omega**2 * np.sin(omega * t)[:, None] * np.ones(6) @ inertia
    )
    rigid = _rigid_run(structure, q0, torques, period, 8)
    zeta = 0.2
    errors = []
    for scale in (10, 100, 1000):
        K = structure.stiffness_nm_per_rad * scale
        mu = 1 / structure.rotor_inertia_kgm2 + 1 / np.diag(plant.mass_matrix(q0))
        params = {
            **base,
            'joint.stiffness_nm_per_rad': K.tolist(),
            'joint.damping_nms_per_rad': (2 * zeta * np.sqrt(K / mu)).tolist(),
        }
        probe = _config(params, {'plant.substeps': 1000})
        config = _config(params, {'plant.substeps': min_substeps(period, probe.spectrum)})
        flexible = FlexibleJointPlant(config)
        q = []
        for tau in torques:
            flexible.step(tau)
            q.append(flexible.q)
        errors.append(np.abs(np.array(q) - rigid).max())
    motion = np.abs(rigid - q0).max()
    assert 0.3 < motion < 5
    assert errors[0] > errors[1] > errors[2]
    assert errors[0] / errors[1] > 5 and errors[1] / errors[2] > 5  # ~ 1/K
    assert errors[2] < 1e-3 * motion


# -- single elastic joint ----------------------------------------------------------------
def _zero_crossing_frequency(t, x):
    """Angular frequency from the linearly interpolated zero crossings of ``x(t)``."""
    sign = np.signbit(x)
    i = np.flatnonzero(sign[1:] != sign[:-1])
    crossings = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    assert len(crossings) >= 12
    half_period = (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    return math.pi / half_period


@pytest.fixture(scope='module')
def single_joint_config(flat):
    """Joint 1 (vertical axis: no gravity stiffness) elastic; joints 2-6 held by springs and
    rotors 1e4 times the paper's, D = 0; a pose where M(q) couples joint 1 to the others."""
    s = StructuralParams.from_params(flat)
    K, J = np.array(s.stiffness_nm_per_rad), np.array(s.rotor_inertia_kgm2)
    K[1:] *= 1e4
    J[1:] *= 1e4
    params = {
        **flat,
        'joint.stiffness_nm_per_rad': K.tolist(),
        'joint.rotor_inertia_kgm2': J.tolist(),
        'joint.damping_nms_per_rad': [0.0] * 6,
        'plant.initial_q_rad': [0.0, 0.5, -0.3, 0.2, 0.1, 0.0],
        'plant.control_period_s': 1e-4,
        'plant.safe_mode': 'hold',
        'plant.brake_damping_nms_per_rad': [0.0] * 6,
    }
    probe = _config(params, {'plant.substeps': 1000})
    return _config(params, {'plant.substeps': min_substeps(1e-4, probe.spectrum)})


@pytest.mark.parametrize('motor', ['free', 'held'])
def test_single_joint_natural_frequency(single_joint_config, motor):
    config = single_joint_config
    plant = FlexibleJointPlant(config)
    q0 = config.initial_q_rad
    M = plant.mass_matrix(q0)
    assert abs(M[0, 1]) > 0.1 * M[0, 0]  # the coupling is there; the held joints remove it
    K1, J1, J_link = (
        config.structure.stiffness_nm_per_rad[0],
        config.structure.rotor_inertia_kgm2[0],
        M[0, 0],
    )
    theta = plant.theta
    if motor == 'free':
        theta[0] += 0.01
        plant.reset(theta=theta)
        expected = math.sqrt(K1 * (1 / J1 + 1 / J_link))
    else:
        q = np.array(q0)
        q[0] += 0.01
        plant.reset(q=q, theta=theta)
        expected = math.sqrt(K1 / J_link)
    t, deflection = [0.0], [plant.theta[0] - plant.q[0]]
    for _ in range(3000):
        if motor == 'free':
            plant.step(plant.equilibrium_torque)
        else:
            plant.step_safe()  # holding brake: every motor shaft locked
        t.append(plant.time_s)
        deflection.append(plant.theta[0] - plant.q[0])
    measured = _zero_crossing_frequency(np.array(t), np.array(deflection))
    assert measured == pytest.approx(expected, rel=5e-3)
    assert abs(measured / expected - 1) < 1e-4  # in fact much closer than required


# -- energy ------------------------------------------------------------------------------
def _undamped(flat, overrides=None):
    return _config(flat, {'joint.damping_nms_per_rad': [0.0] * 6, **(overrides or {})})


def _free_run_energy_error(flat, substeps, duration_s=0.1):
    """|E(T) - E(0) - W| / E_spring(0) of a free motion from a deflected start, D = 0,
    constant tau_m = G(q0): its work is exactly tau_m . (theta(T) - theta(0))."""
    plant = FlexibleJointPlant(
        _undamped(flat, {'plant.initial_q_rad': POSE.tolist(), 'plant.substeps': substeps})
    )
    plant.reset(theta=plant.theta + 0.02)
    e0, spring0, theta0 = plant.energy(), plant.energy_terms()['spring'], plant.theta
    tau = plant.equilibrium_torque
    for _ in range(round(duration_s / 1e-3)):
        plant.step(tau)
    work = float(np.dot(tau, plant.theta - theta0))
    return abs(plant.energy() - e0 - work) / spring0, plant.state


def test_energy_error_converges_at_rk4_order(flat):
    """Halving the sub-step divides the energy error by >= 2^4 (measured: ~2^5, as the
    energy error of RK4 on an oscillation is its amplitude term, O(h^6) per step) and the
    state error by ~2^4 (the order of RK4)."""
    runs = {n: _free_run_energy_error(flat, n) for n in (4, 8, 16, 32, 256)}
    energy = [runs[n][0] for n in (4, 8, 16, 32)]
    energy_order = np.log2(np.array(energy[:-1]) / np.array(energy[1:]))
    assert energy[-1] > 1e-13  # still above round-off, so the ratios mean something
    assert np.all(energy_order > 3.5), energy_order
    reference = runs[256][1]
    state = [np.abs(runs[n][1] - reference).max() for n in (8, 16, 32)]
    state_order = np.log2(np.array(state[:-1]) / np.array(state[1:]))
    assert np.all((state_order > 3.5) & (state_order < 4.5)), state_order


def _quintic(t, q0, delta, duration):
    s = np.clip(t / duration, 0.0, 1.0)
    return q0 + delta * (10 * s**3 - 15 * s**4 + 6 * s**5), delta * (
        30 * s**2 - 60 * s**3 + 30 * s**4
    ) / duration * (t < duration)


def test_energy_balance_over_5_s_at_default_substep(flat, rk4_config):
    """No-load quintic motion (0.8 rad per joint in 1.5 s, then hold, 5 s) under a motor
    PD with gravity feed-forward, D = 0: E(t) - E(0) = sum of tau_m . (theta_k+1 - theta_k)
    (exact for a zero-order hold) to 1e-4 of the energy that flowed in and out."""
    config = _undamped(flat)
    assert config.substeps == rk4_config.substeps
    plant = FlexibleJointPlant(config)
    q0 = config.initial_q_rad
    K = config.structure.stiffness_nm_per_rad
    inertia = np.diag(plant.mass_matrix(q0)) + config.structure.rotor_inertia_kgm2
    # Collocated motor PD sampled at 1 kHz: kd Ts / J = 0.3 keeps the sampled rotor
    # velocity loop stable; kp = I (25 rad/s)^2 dominates the gravity stiffness.
    kd = 0.3 * config.structure.rotor_inertia_kgm2 / config.control_period_s
    kp = inertia * 25.0**2
    e0 = plant.energy()
    work, throughput, worst = 0.0, 0.0, 0.0
    for k in range(5000):
        q_des, qd_des = _quintic(k * 1e-3, q0, 0.8, 1.5)
        gravity = plant.gravity_torque(q_des)
        theta_des = q_des + gravity / K
        tau = gravity + kp * (theta_des - plant.theta) + kd * (qd_des - plant.thetad)
        theta_before = plant.theta
        plant.step(tau)
        w = float(np.dot(tau, plant.theta - theta_before))
        work += w
        throughput += abs(w)
        worst = max(worst, abs(plant.energy() - e0 - work))
    np.testing.assert_allclose(plant.q, q0 + 0.8, atol=0.02)  # it did move
    assert throughput > 0.05
    assert worst / throughput < 1e-4


@pytest.mark.parametrize('how', ['zero torque', 'brake', 'hold'])
def test_damped_energy_never_increases(flat, how):
    config = _config(
        flat,
        {
            'plant.initial_q_rad': POSE.tolist(),
            'plant.friction.viscous_nms_per_rad': [1e-3] * 6,
            'plant.friction.coulomb_nm': [2e-3] * 6,
            'plant.safe_mode': 'brake' if how != 'hold' else 'hold',
            'plant.brake_damping_nms_per_rad': [0.05] * 6,
        },
    )
    plant = FlexibleJointPlant(config)
    plant.reset(theta=plant.theta + 0.01, thetad=np.full(6, 0.5))
    energies = [plant.energy()]
    for _ in range(500):
        if how == 'zero torque':
            plant.step(np.zeros(6))
        else:
            plant.step_safe()
        energies.append(plant.energy())
    increase = np.diff(energies)
    assert increase.max() <= 1e-12 * abs(energies[0])
    assert energies[-1] < energies[0] - 1e-3  # it did dissipate (and the arm fell)


def test_disturbance_work_enters_energy_balance(flat):
    """tau_ext is a link-side generalised force: its work tau_ext . (q_k+1 - q_k) closes
    the balance (D = 0), and it is applied on exactly the ticks of its window."""
    plant = FlexibleJointPlant(_undamped(flat, {'plant.initial_q_rad': POSE.tolist()}))
    plant.set_disturbance(1, 0.05, start_s=0.010, duration_s=0.020)
    e0, work, applied = plant.energy(), 0.0, []
    tau = plant.equilibrium_torque
    for _ in range(60):
        ext = plant.disturbance_torque()
        applied.append(ext[1])
        q, theta = plant.q, plant.theta
        plant.step(tau)
        work += float(np.dot(tau, plant.theta - theta) + np.dot(ext, plant.q - q))
    assert applied == [0.0] * 10 + [0.05] * 20 + [0.0] * 30
    assert abs(plant.energy() - e0 - work) < 1e-9 * abs(work)
    assert abs(work) > 1e-5


def test_coulomb_path_matches_linear_path(flat):
    """The Coulomb branch of the hot loop with c -> 0 gives the plain loop's result."""
    runs = []
    for c in (0.0, 1e-300):
        plant = FlexibleJointPlant(
            _config(
                flat, {'plant.initial_q_rad': POSE.tolist(), 'plant.friction.coulomb_nm': [c] * 6}
            )
        )
        plant.reset(theta=plant.theta + 0.01)
        for _ in range(20):
            plant.step(np.full(6, 0.01))
        runs.append(plant.state)
    np.testing.assert_array_equal(runs[0], runs[1])


# -- payload -----------------------------------------------------------------------------
def test_payload_changes_gravity_by_com_jacobian(flat, structure):
    """G_payload(q) - G(q) = J_com(q)' m g z, with J_com the translational Jacobian of the
    payload's COM (from the tool frame's Jacobian on the model without payload)."""
    mass, com = 0.7, np.array([0.01, -0.02, 0.03])
    loaded = FlexibleJointPlant(
        _config(
            flat,
            {
                'plant.payload.mass_kg': mass,
                'plant.payload.com_m': com.tolist(),
                'plant.payload.inertia_diag_kgm2': [1e-4, 2e-4, 3e-4],
            },
        )
    )
    bare = build_model(structure)
    data = bare.createData()
    tool = bare.getFrameId(TOOL_FRAME)
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = rng.uniform(-math.pi, math.pi, 6)
        jac = pin.computeFrameJacobian(bare, data, q, tool, pin.LOCAL_WORLD_ALIGNED)
        pin.updateFramePlacements(bare, data)
        r = data.oMf[tool].rotation @ com
        jac_com = jac[:3] - pin.skew(r) @ jac[3:]
        expected = jac_com.T @ np.array([0.0, 0.0, mass * structure.gravity_m_s2])
        bare_gravity = pin.computeGeneralizedGravity(bare, data, q)
        delta = loaded.gravity_torque(q) - bare_gravity
        np.testing.assert_allclose(delta, expected, rtol=0, atol=1e-10)
        assert np.abs(delta).max() > 1e-3


# -- disturbance schedule and requests ---------------------------------------------------
def test_disturbance_schedule_windows():
    schedule = DisturbanceSchedule(6)
    schedule.set(1, 10.0, start_s=2.0)
    period = 1_000_000
    assert schedule.torque_at_ns(1999 * period)[1] == 0.0
    assert schedule.torque_at_ns(2000 * period)[1] == 10.0  # 2000 * 0.001 exactly
    schedule.set(1, -3.0, start_s=3.0, duration_s=0.5)  # replaces joint 2 from t = 3 s
    assert schedule.torque_at_ns(2999 * period)[1] == 10.0
    assert schedule.torque_at_ns(3000 * period)[1] == -3.0
    assert schedule.torque_at_ns(3500 * period)[1] == 0.0
    schedule.set(4, 1.0, start_s=0.0)
    schedule.clear(at_s=1.0, joint_index=4)
    assert schedule.torque_at_ns(999 * period)[4] == 1.0
    assert schedule.torque_at_ns(1000 * period)[4] == 0.0
    schedule.clear()
    assert schedule.segments == ()
    with pytest.raises(DisturbanceRequestError, match='duration_s'):
        schedule.set(0, 1.0, 0.0, duration_s=0.0)


@pytest.mark.parametrize(
    'values, expected',
    [
        (
            {'joint': 2, 'torque_nm': 10.0, 'start_s': 2.0},
            'accepted: 10 N m on joint2 from t=2.000 s for inf s',
        ),
        (
            {'joint': 6, 'torque_nm': -1, 'duration_s': 0.5},
            'accepted: -1 N m on joint6 from t=0.250 s for 0.5 s',
        ),
        (
            {'joint': 1, 'torque_nm': 1.0, 'start_s': 0.1},  # in the past: takes effect now
            'accepted: 1 N m on joint1 from t=0.250 s for inf s',
        ),
        ({'clear': True}, 'accepted: cleared the disturbance on all joints from t=0.250 s'),
    ],
)
def test_parse_disturbance_request_accepts(values, expected):
    request = parse_disturbance_request(values, now_s=0.25)
    assert request.describe([f'joint{i}' for i in range(1, 7)]) == expected


@pytest.mark.parametrize(
    'values, match',
    [
        ({'joint': 0, 'torque_nm': 1.0}, r'joint 0 not in 1\.\.6'),
        ({'joint': 7, 'torque_nm': 1.0}, r'joint 7 not in 1\.\.6'),
        ({'joint': 2, 'torque_nm': math.nan}, 'torque_nm: expected a finite value'),
        ({'joint': 2, 'torque_nm': math.inf}, 'torque_nm: expected a finite value'),
        ({'joint': 2, 'torque_nm': 1.0, 'duration_s': -1.0}, r'duration_s: expected a value > 0'),
        ({'joint': 2, 'torque_nm': 1.0, 'duration_s': 0.0}, r'duration_s: expected a value > 0'),
        ({'joint': 2, 'torque_nm': 1.0, 'duration_s': math.nan}, r'duration_s'),
        ({'joint': 2.0, 'torque_nm': 1.0}, 'joint: expected an integer, found float'),
        ({'joint': True, 'torque_nm': 1.0}, 'joint: expected an integer, found bool'),
        ({'joint': 2, 'torque_nm': '1'}, 'torque_nm: expected a double, found str'),
        ({'joint': 2, 'torque_nm': 1.0, 'clear': 1}, 'clear: expected a bool'),
        ({'joint': 2, 'torque': 1.0}, "unknown parameter 'torque'"),
        ({'torque_nm': 1.0}, 'joint: missing'),
        ({'joint': 2}, 'torque_nm: missing'),
        ({'clear': True, 'torque_nm': 1.0}, 'torque_nm: not allowed with clear'),
        ({'joint': 2, 'torque_nm': 1.0, 'request_id': ''}, 'request_id: expected a non-empty'),
        ({'joint': 2, 'torque_nm': 1.0, 'request_id': 3}, 'request_id: .* found int 3'),
    ],
)
def test_parse_disturbance_request_rejects(values, match):
    with pytest.raises(DisturbanceRequestError, match=match):
        parse_disturbance_request(values, now_s=0.25)


def test_a_repeated_request_id_gets_its_first_answer_and_is_applied_once():
    applied = []

    def apply(values, now_s):
        applied.append(now_s)
        return parse_disturbance_request(values, now_s).start_s

    memo = RequestMemo(rejected=lambda reason: reason, size=2)
    first = {'joint': 2, 'torque_nm': 1.0, 'start_s': 1.0, 'request_id': 'a'}
    # the reply to the first was lost; the repeat comes after t = 1.0 s
    assert memo.answer(first, lambda: apply(first, 0.5)) == 1.0
    assert memo.answer(dict(first), lambda: apply(first, 1.3)) == 1.0
    assert applied == [0.5]
    changed = dict(first, torque_nm=2.0)
    assert memo.answer(changed, lambda: apply(changed, 1.3)) == (
        "request_id 'a' was sent before with other values"
    )
    no_id = {'joint': 2, 'torque_nm': 1.0}
    assert memo.answer(no_id, lambda: apply(no_id, 1.4)) == 1.4
    assert memo.answer(no_id, lambda: apply(no_id, 1.5)) == 1.5  # no id: applied again
    # the memo keeps the last `size` ids: 'a' is forgotten after two newer ones
    for request_id in 'bc':
        other = dict(first, request_id=request_id)
        memo.answer(other, lambda o=other: apply(o, 2.0))
    assert memo.answer(first, lambda: apply(first, 3.0)) == 3.0
    assert applied == [0.5, 1.4, 1.5, 2.0, 2.0, 3.0]


# -- commands ----------------------------------------------------------------------------
def test_command_parser():
    names = [f'joint{i}' for i in range(1, 7)]
    parser = CommandParser(names)
    np.testing.assert_array_equal(parser.parse([], [1, 2, 3, 4, 5, 6]), [1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(
        parser.parse(names[::-1], [6, 5, 4, 3, 2, 1]), [1, 2, 3, 4, 5, 6]
    )
    for bad_names, efforts, match in [
        ([], [1.0] * 5, 'effort: expected 6 values, found 5'),
        (names, [1.0] * 5 + [math.nan], 'effort: expected finite .*nan.* for joint6'),
        (names[:5] + ['joint7'], [1.0] * 6, "unknown joint 'joint7'"),
        (names[:5] + ['joint1'], [1.0] * 6, 'distinct'),
        (names[:5], [1.0] * 6, 'expected 6 joint names or none, found 5'),
    ]:
        with pytest.raises(CommandError, match=match):
            parser.parse(bad_names, efforts)


# -- exponential RK4 (plant.integrator: exponential_rk4) ---------------------------------
FAST_YAML = ROOT / 'ws/src/twin_plant/config/fast_plant.yaml'


def test_expm_matches_scipy():
    import scipy.linalg

    rng = np.random.default_rng(3)
    for scale in (1e-3, 1.0, 30.0):
        a = rng.standard_normal((25, 25)) * scale
        expected = scipy.linalg.expm(a)
        np.testing.assert_allclose(expm(a), expected, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_fast_plant_file_is_valid_and_exponential(flat):
    config = PlantConfig.from_params({**flat, **read_node_params([FAST_YAML], 'plant_node')})
    assert config.integrator == 'exponential_rk4' and config.substeps == 2
    # The printed D leaves no oscillation: the stiff real modes do not limit h.
    assert min_exponential_substeps(1e-3, config.spectrum) == 1


def test_exponential_rejects_coulomb_and_too_few_substeps(flat):
    with pytest.raises(PlantConfigError, match='exponential_rk4.*coulomb'):
        _config(
            flat, {'plant.integrator': 'exponential_rk4', 'plant.friction.coulomb_nm': [1e-3] * 6}
        )
    with pytest.raises(PlantConfigError, match='exponential RK4 accuracy.*use at least 3'):
        _undamped(flat, {'plant.integrator': 'exponential_rk4', 'plant.substeps': 2})
    with pytest.raises(
        PlantConfigError, match='plant.integrator.*rk4\\|exponential_rk4\\|rosenbrock_w'
    ):
        _config(flat, {'plant.integrator': 'euler'})


def _deflected_run(flat, overrides, n_ticks=300):
    plant = FlexibleJointPlant(_config(flat, {'plant.initial_q_rad': POSE.tolist(), **overrides}))
    plant.reset(theta=plant.theta + 0.02)
    for _ in range(n_ticks):
        plant.step(plant.equilibrium_torque)
    return plant.state


@pytest.mark.parametrize('damped', [True, False])
def test_exponential_rk4_converges_to_rk4_reference(flat, damped):
    """Free motion from a deflected start (0.3 s; with D = 0 the arm falls ~1.4 rad):
    against 512 RK4 sub-steps, the link angles of the exponential RK4 are within 1e-5 rad
    at the shipped fast setting, and with D = 0 the error falls at order 4."""
    base = {} if damped else {'joint.damping_nms_per_rad': [0.0] * 6}
    reference = _deflected_run(flat, {**base, 'plant.substeps': 512})
    fast = {**base, 'plant.integrator': 'exponential_rk4'}
    counts = (2, 4) if damped else (4, 8)
    errors = [
        np.abs(_deflected_run(flat, {**fast, 'plant.substeps': n}) - reference) for n in counts
    ]
    assert errors[0][:12].max() < 1e-5  # positions (q, theta) [rad]
    assert errors[1].max() < errors[0].max()
    if not damped:
        assert np.log2(errors[0].max() / errors[1].max()) > 3.5


def test_energy_balance_over_5_s_exponential(flat):
    """As test_energy_balance_over_5_s_at_default_substep, with the exponential RK4 at its
    smallest accepted sub-step count for D = 0: the same 1e-4 of the throughput."""
    probe = _undamped(flat)
    n = min_exponential_substeps(1e-3, probe.spectrum)
    config = _undamped(flat, {'plant.integrator': 'exponential_rk4', 'plant.substeps': n})
    plant = FlexibleJointPlant(config)
    q0 = config.initial_q_rad
    K = config.structure.stiffness_nm_per_rad
    inertia = np.diag(plant.mass_matrix(q0)) + config.structure.rotor_inertia_kgm2
    kd = 0.3 * config.structure.rotor_inertia_kgm2 / config.control_period_s
    kp = inertia * 25.0**2
    e0 = plant.energy()
    work, throughput, worst = 0.0, 0.0, 0.0
    for k in range(5000):
        q_des, qd_des = _quintic(k * 1e-3, q0, 0.8, 1.5)
        gravity = plant.gravity_torque(q_des)
        tau = gravity + kp * (q_des + gravity / K - plant.theta) + kd * (qd_des - plant.thetad)
        theta_before = plant.theta
        plant.step(tau)
        w = float(np.dot(tau, plant.theta - theta_before))
        work += w
        throughput += abs(w)
        worst = max(worst, abs(plant.energy() - e0 - work))
    np.testing.assert_allclose(plant.q, q0 + 0.8, atol=0.02)
    assert worst / throughput < 1e-4


@pytest.mark.parametrize('how', ['brake', 'hold'])
def test_exponential_safe_modes_dissipate(flat, how):
    config = _config(
        flat,
        {
            'plant.initial_q_rad': POSE.tolist(),
            'plant.integrator': 'exponential_rk4',
            'plant.substeps': 2,
            'plant.friction.viscous_nms_per_rad': [1e-3] * 6,
            'plant.safe_mode': how,
            'plant.brake_damping_nms_per_rad': [0.05] * 6,
        },
    )
    plant = FlexibleJointPlant(config)
    plant.reset(theta=plant.theta + 0.01, thetad=np.full(6, 0.5))
    energies = [plant.energy()]
    for _ in range(500):
        plant.step_safe()
        energies.append(plant.energy())
    assert np.diff(energies).max() <= 1e-9 * abs(energies[0])
    assert energies[-1] < energies[0] - 1e-3


# -- load variants: motor-side disturbance, tip force --------------------------------------
def test_motor_side_disturbance_acts_like_motor_torque(flat):
    """A torque d on the motor side equals commanding tau_m + d (eq. of the motor side)."""
    motor = FlexibleJointPlant(
        _config(flat, {'plant.initial_q_rad': POSE.tolist(), 'plant.disturbance_side': 'motor'})
    )
    command = FlexibleJointPlant(_config(flat, {'plant.initial_q_rad': POSE.tolist()}))
    link = FlexibleJointPlant(_config(flat, {'plant.initial_q_rad': POSE.tolist()}))
    d = np.array([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    motor.set_disturbance(1, 0.5, 0.0)
    link.set_disturbance(1, 0.5, 0.0)
    tau = motor.equilibrium_torque
    for _ in range(50):
        motor.step(tau)
        command.step(tau + d)
        link.step(tau)
    np.testing.assert_allclose(motor.state, command.state, rtol=0, atol=1e-13)
    assert np.abs(motor.state - link.state).max() > 1e-4  # the side matters
    np.testing.assert_array_equal(motor.disturbance_torque(), d)


def test_tip_force_is_the_gravity_of_a_point_mass_at_the_tool(flat):
    """J_tool^T F with F = (0, 0, -m g) equals the gravity torque of a point mass m at tool0,
    and the plant starts at rest in equilibrium under it."""
    m, g = 5.0, 9.81
    force = _config(
        flat, {'plant.initial_q_rad': POSE.tolist(), 'plant.tip_force_n': [0.0, 0.0, -m * g]}
    )
    mass = _config(flat, {'plant.initial_q_rad': POSE.tolist(), 'plant.payload.mass_kg': m})
    bare = FlexibleJointPlant(_config(flat, {'plant.initial_q_rad': POSE.tolist()}))
    with_force, with_mass = FlexibleJointPlant(force), FlexibleJointPlant(mass)
    expected = with_mass.gravity_torque(POSE) - bare.gravity_torque(POSE)
    np.testing.assert_allclose(-with_force.tip_force_torque(POSE), expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(
        with_force.equilibrium_torque, with_mass.equilibrium_torque, rtol=1e-9, atol=1e-12
    )
    q0 = with_force.q
    for _ in range(20):
        with_force.step(with_force.equilibrium_torque)
    assert np.abs(with_force.q - q0).max() < 1e-9


# -- Rosenbrock-W (plant.integrator: rosenbrock_w, the default) --------------------------
@pytest.mark.parametrize('damped', [True, False])
def test_rosenbrock_w_converges_to_rk4_reference(flat, damped):
    """Deflected free motion (0.3 s), against 512 RK4 sub-steps: 2 sub-steps within
    1e-4 rad, 8 within 1e-5 rad (the integrator study's free-motion bounds,
    docs/performance.md); with D = 0, at the sub-steps the check asks for, the error falls
    at ROS2's order 2."""
    base = {} if damped else {'joint.damping_nms_per_rad': [0.0] * 6}
    reference = _deflected_run(flat, {**base, 'plant.substeps': 512})
    rosenbrock = {**base, 'plant.integrator': 'rosenbrock_w'}
    # D = 0: the joints oscillate (up to ~1700 rad/s); the check asks for omega h <= 0.02.
    n = min_rosenbrock_substeps(1e-3, _undamped(flat).spectrum)
    counts = (2, 8) if damped else (n, 2 * n)
    errors = [
        np.abs(_deflected_run(flat, {**rosenbrock, 'plant.substeps': n}) - reference)
        for n in counts
    ]
    if damped:
        assert errors[0][:12].max() < 1e-4 and errors[1][:12].max() < 1e-5
    else:
        assert np.log2(errors[0].max() / errors[1].max()) > 1.8
        assert errors[1][:12].max() < 1e-3  # of a ~1.4 rad fall


def test_rosenbrock_w_substep_limit(flat):
    with pytest.raises(PlantConfigError, match='Rosenbrock-W accuracy.*use at least'):
        _undamped(flat, {'plant.integrator': 'rosenbrock_w', 'plant.substeps': 2})
    with pytest.raises(PlantConfigError, match='rosenbrock_w.*coulomb'):
        _config(
            flat, {'plant.integrator': 'rosenbrock_w', 'plant.friction.coulomb_nm': [1e-3] * 6}
        )


@pytest.mark.parametrize('how', ['brake', 'hold'])
def test_rosenbrock_w_safe_modes_dissipate(flat, how):
    config = _config(
        flat,
        {
            'plant.initial_q_rad': POSE.tolist(),
            'plant.integrator': 'rosenbrock_w',
            'plant.substeps': 2,
            'plant.friction.viscous_nms_per_rad': [1e-3] * 6,
            'plant.safe_mode': how,
            'plant.brake_damping_nms_per_rad': [0.05] * 6,
        },
    )
    plant = FlexibleJointPlant(config)
    plant.reset(theta=plant.theta + 0.01, thetad=np.full(6, 0.5))
    energies = [plant.energy()]
    for _ in range(500):
        plant.step_safe()
        energies.append(plant.energy())
    assert np.diff(energies).max() <= 1e-9 * abs(energies[0])
    assert energies[-1] < energies[0] - 1e-3
