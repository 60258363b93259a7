"""Compiled hot paths equal their readable references: the plant's Rosenbrock-W kernels,
the controller law kernel (1e-12) and the reference table (bitwise)."""

from conftest import PAPER_PARAMS, ROOT
import numpy as np
import pinocchio as pin
import pytest
from trajectory.reference import ReferenceConfig, ReferenceGenerator, ReferenceTable
from twin_common.params_file import read_node_params
from twin_controller.computed_torque import (
    ComputedTorqueController,
    ControllerConfig,
    ControllerInputError,
)
from twin_plant.plant import FlexibleJointPlant, PlantConfig
from twin_plant.rosenbrock import rosenbrock_w_reference

PLANT_YAML = ROOT / 'ws/src/twin_plant/config/plant.yaml'
CONTROLLER_YAML = ROOT / 'ws/src/twin_controller/config/controller.yaml'
REFERENCE_YAML = ROOT / 'ws/src/trajectory/config/reference.yaml'
POSE = [0.3, 0.5, -0.4, 0.2, 0.1, -0.2]


@pytest.mark.parametrize('safe', [False, True])
def test_rosenbrock_kernels_equal_reference(safe):
    """50 periods of a deflected, moving arm (torque input, or the brake safe mode): the
    plant's compiled ROS2 path equals the numpy definition step by step to 1e-12."""
    flat = read_node_params([PAPER_PARAMS, PLANT_YAML], 'plant_node')
    flat.update(
        {
            'plant.integrator': 'rosenbrock_w',
            'plant.substeps': 3,
            'plant.initial_q_rad': POSE,
            'plant.friction.viscous_nms_per_rad': [1e-3] * 6,
        }
    )
    plant = FlexibleJointPlant(PlantConfig.from_params(flat, 'test'))
    plant.reset(theta=plant.theta + 0.02, thetad=np.full(6, 0.3))
    model, data = plant.model, plant.model.createData()
    h = plant.config.substep_s
    worst = 0.0
    for k in range(50):
        y = plant._Y[0].copy()
        tau = plant.equilibrium_torque + 0.01 * np.sin(k / 7)
        if safe:
            plant.step_safe()
            A = plant._A_brake
        else:
            plant.step(tau)
            A = plant._A_torque
        minv = pin.computeMinverse(model, data, y[:6])
        minv = np.triu(minv) + np.triu(minv, 1).T
        expected = rosenbrock_w_reference(
            y, A, minv, h, 3, lambda q, v, t: pin.aba(model, data, q, v, t)
        )
        assert np.all(np.isfinite(expected))
        worst = max(worst, float(np.max(np.abs(plant.state - expected))))
        plant._Y[0, :24] = expected  # compare one period at a time
    assert worst < 1e-12
    assert np.abs(plant.q - POSE).max() > 1e-3  # it moved


def test_minverse_from_the_world_aba_equals_minverse_of_q():
    """The plant's ROS2 period reads ``M_k^-1`` from its first ABA (WORLD convention):
    Pinocchio's ``computeMinverse(model, data)`` after ``aba(..., WORLD)`` is bitwise
    ``computeMinverse(model, data, q)``, and the WORLD ABA equals the LOCAL one."""
    flat = read_node_params([PAPER_PARAMS, PLANT_YAML], 'plant_node')
    model = FlexibleJointPlant(PlantConfig.from_params(flat, 'test')).model
    rng = np.random.default_rng(5)
    for _ in range(20):
        q, v, tau = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6) * 10
        expected = pin.computeMinverse(model, model.createData(), q).copy()
        data = model.createData()
        qdd = pin.aba(model, data, q, v, tau, pin.Convention.WORLD).copy()
        np.testing.assert_array_equal(np.triu(pin.computeMinverse(model, data)), np.triu(expected))
        local = pin.aba(model, model.createData(), q, v, tau)
        np.testing.assert_allclose(qdd, local, rtol=0, atol=1e-12 * max(1.0, np.abs(local).max()))


@pytest.mark.parametrize('side', ['link', 'motor'])
def test_plant_glue_kernels_equal_numpy(side):
    """The held inputs, the joint torque and the measurement rows of the compiled glue
    (twin_plant.plant_kernels) equal the plant's numpy formulas bit for bit; a non-finite
    torque is refused without writing anything."""
    from twin_plant import plant_kernels

    flat = read_node_params([PAPER_PARAMS, PLANT_YAML], 'plant_node')
    flat.update({'plant.initial_q_rad': POSE, 'plant.disturbance_side': side})
    plant = FlexibleJointPlant(PlantConfig.from_params(flat, 'test'))
    plant.reset(theta=plant.theta + 0.02, thetad=np.full(6, 0.3), qd=np.full(6, -0.1))
    rng = np.random.default_rng(3)
    tau, external = rng.normal(size=6), rng.normal(size=6)
    A = plant._A_torque.copy()
    held = np.zeros(6)
    assert plant_kernels.hold_inputs(A, tau, external, plant._inv_J, side == 'motor', held)
    thd, one, tau_rows = slice(18, 24), 24, slice(25, 31)
    expected = plant._A_torque.copy()
    expected[thd, one] = tau * plant._inv_J
    if side == 'motor':
        expected[thd, one] += external * plant._inv_J
        expected[tau_rows, one] = 0.0
    else:
        expected[tau_rows, one] = external
    np.testing.assert_array_equal(A, expected)
    np.testing.assert_array_equal(held, tau)
    # The same hold plus the first ROS2 slope in one call.
    from twin_plant.rosenbrock import slope

    A2, held2, y, s = plant._A_torque.copy(), np.zeros(6), plant._Y[0].copy(), np.zeros(31)
    assert plant_kernels.hold_inputs_slope(
        A2, tau, external, plant._inv_J, side == 'motor', held2, y, s
    )
    np.testing.assert_array_equal(A2, expected)
    np.testing.assert_array_equal(held2, tau)
    expected_slope = np.zeros(31)
    slope(expected, y, expected_slope)
    np.testing.assert_array_equal(s, expected_slope)
    bad = tau.copy()
    bad[2] = np.inf
    before = A.copy()
    assert not plant_kernels.hold_inputs(A, bad, external, plant._inv_J, False, held)
    np.testing.assert_array_equal(A, before)
    K, D = plant._K, plant._D
    q, theta, qd, thd = plant.q, plant.theta, plant.qd, plant.thetad
    torque = K * (theta - q) + D * (thd - qd)
    np.testing.assert_array_equal(plant.joint_torque, torque)
    rows = plant.measurements(np.zeros((5, 6)))
    np.testing.assert_array_equal(rows, [q, qd, torque, theta, thd])


@pytest.mark.parametrize(
    ('integrator', 'substeps'),
    [('rosenbrock_w', 1), ('rosenbrock_w', 3), ('rk4', 32), ('exponential_rk4', 2)],
)
def test_step_writes_the_next_ticks_measurements(integrator, substeps):
    """``step(tau, measured)`` / ``step_safe(measured)`` write what :meth:`measurements`
    gives for the new state, bit for bit (the ROS2 path from its last kernel)."""
    flat = read_node_params([PAPER_PARAMS, PLANT_YAML], 'plant_node')
    flat.update(
        {'plant.integrator': integrator, 'plant.substeps': substeps, 'plant.initial_q_rad': POSE}
    )
    plant = FlexibleJointPlant(PlantConfig.from_params(flat, 'test'))
    plant.reset(theta=plant.theta + 0.02, thetad=np.full(6, 0.3))
    measured, expected = np.full((5, 6), np.nan), np.zeros((5, 6))
    for k in range(6):
        if k % 3 == 2:
            plant.step_safe(measured)
        else:
            plant.step(plant.equilibrium_torque + 0.01 * k, measured)
        np.testing.assert_array_equal(measured, plant.measurements(expected))


def test_rosenbrock_structure_check():
    """The block elimination of the ROS2 kernels needs diagonal coupling blocks: the plant's
    matrices have them, a coupled spring does not pass."""
    from twin_plant.rosenbrock import check_structure

    flat = read_node_params([PAPER_PARAMS, PLANT_YAML], 'plant_node')
    plant = FlexibleJointPlant(PlantConfig.from_params(flat, 'test'))
    for A in (plant._A_torque, plant._A_brake, plant._A_hold):
        check_structure(A)
    A = plant._A_torque.copy()
    A[26, 0] = 1.0  # joint 2's link torque from joint 1's angle
    with pytest.raises(ValueError, match='expected diagonal blocks in row block 4'):
        check_structure(A)
    for row, name in ((13, 'qd'), (24, 'constant')):
        A = plant._A_torque.copy()
        A[row, 3] = 1.0
        with pytest.raises(ValueError, match=f'expected zero {name} rows'):
            check_structure(A)


def test_rosenbrock_slope_is_the_dense_product_bit_for_bit():
    """The slope kernel sums only the entries the structure allows, in the dense column
    order: bitwise the dense ``A y`` (summed in column order) for the plant's three
    matrices with held inputs, over random states."""
    from twin_plant import plant_kernels
    from twin_plant.rosenbrock import slope

    flat = read_node_params([PAPER_PARAMS, PLANT_YAML], 'plant_node')
    flat['plant.friction.viscous_nms_per_rad'] = [1e-3] * 6
    plant = FlexibleJointPlant(PlantConfig.from_params(flat, 'test'))
    rng = np.random.default_rng(11)
    held = np.zeros(6)
    for A in (plant._A_torque.copy(), plant._A_brake.copy(), plant._A_hold.copy()):
        for _ in range(20):
            tau, external = rng.normal(size=6) * 10, rng.normal(size=6)
            plant_kernels.hold_inputs(A, tau, external, plant._inv_J, False, held)
            y = np.zeros(31)
            y[:24], y[24] = rng.normal(size=24) * 10.0 ** rng.uniform(-3, 2), 1.0
            expected = np.zeros(31)
            for i in range(31):
                acc = 0.0
                for j in range(25):
                    acc += A[i, j] * y[j]
                expected[i] = acc
            got = np.full(31, np.nan)
            slope(A, y, got)
            np.testing.assert_array_equal(got, expected)


def _controller(mode: str, compiled: bool, torque_limit: float) -> ComputedTorqueController:
    from twin_description.structure import StructuralParams

    flat = read_node_params([PAPER_PARAMS, CONTROLLER_YAML], 'controller_node')
    flat['controller.mode'] = mode
    flat['controller.torque_limit_nm'] = [torque_limit] * 6
    structure = StructuralParams.from_params(flat, 'test')
    return ComputedTorqueController(
        ControllerConfig.from_params(flat, structure, 'test'), structure, compiled=compiled
    )


@pytest.mark.parametrize('mode', ['regression', 'conventional'])
def test_controller_kernel_equals_reference(mode):
    """Random states around a moving reference, with a torque limit that saturates part of
    the time (anti-windup and the dead zone both switch): every output of the compiled law
    equals the numpy reference to 1e-12 (relative to its scale)."""
    compiled, reference = (_controller(mode, c, torque_limit=1.2) for c in (True, False))
    rng = np.random.default_rng(7)
    saturated = adapting = 0
    for k in range(300):
        q, qd = rng.normal(size=6) * 0.3, rng.normal(size=6)
        q_des, qd_des, qdd_des = (
            q + rng.normal(size=6) * 10.0 ** rng.uniform(-6, -1),
            rng.normal(size=6),
            rng.normal(size=6) * 5,
        )
        a = compiled.command(k * 1e-3, q, qd, q_des, qd_des, qdd_des)
        b = reference.command(k * 1e-3, q, qd, q_des, qd_des, qdd_des)
        da, db = compiled.diagnostics, reference.diagnostics
        for name in (
            'e',
            'ed',
            'e_int',
            'a_eq',
            'tau_base',
            'tau_reg',
            'tau_gravity',
            'tau_unsat',
            'tau_cmd',
            'theta_hat',
        ):
            x, y = getattr(da, name), getattr(db, name)
            np.testing.assert_allclose(
                x, y, rtol=0, atol=1e-12 * max(1.0, np.abs(y).max()), err_msg=name
            )
        for name in ('saturated', 'integrating', 'adapting'):
            np.testing.assert_array_equal(getattr(da, name), getattr(db, name), err_msg=name)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        rows = compiled.adaptation_outputs(np.zeros((3, 6)))
        np.testing.assert_allclose(
            rows[0], np.linalg.norm(da.theta_hat, axis=1), rtol=1e-12, atol=1e-300
        )
        np.testing.assert_array_equal(rows[0], compiled.theta_norms())
        np.testing.assert_array_equal(rows[1:], [da.adapting.astype(float), da.tau_reg])
        np.testing.assert_allclose(
            reference.adaptation_outputs(np.zeros((3, 6))), rows, rtol=0, atol=1e-12
        )
        saturated += int(da.saturated.any())
        adapting += int(da.adapting.any())
    assert 0 < saturated < 300
    if mode == 'regression':
        assert 0 < adapting and np.abs(compiled.theta_hat).max() > 0
    compiled.reset()
    np.testing.assert_array_equal(compiled.adaptation_outputs(np.ones((3, 6))), 0.0)


def test_controller_kernel_rejects_non_finite_without_change():
    controller = _controller('regression', True, torque_limit=1.0)
    good = np.zeros(6)
    controller.command(0.0, good, good, good, good, good)
    before = controller.diagnostics
    bad = good.copy()
    bad[3] = np.nan
    with pytest.raises(ControllerInputError, match=r'qd_des\[3\]: expected a finite value'):
        controller.command(1e-3, good, good, good, bad, good)
    assert controller.last_tick_s == 0.0
    np.testing.assert_array_equal(controller.diagnostics.e_int, before.e_int)


def test_reference_table_is_bitwise_the_per_tick_sample():
    flat = read_node_params([REFERENCE_YAML], 'reference_node')
    generator = ReferenceGenerator(ReferenceConfig.from_params(flat, 'test'))
    table = ReferenceTable(generator, 1_000_000, block_ticks=512)
    end_tick = int(generator.end_time_s * 1000)
    rows = np.zeros((3, 6))
    for k in [*range(0, end_tick + 3, 3), end_tick + 10_000]:
        expected = generator.sample((k * 1_000_000) / 1e9)
        for got, want in zip(table.sample_tick(k), expected, strict=True):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(table.sample_tick_into(k, rows), expected)


def test_plans_sampled_by_stamp_are_bitwise_the_generators_wherever_the_stamp_falls():
    """ReferencePlans.with_period / sample_stamp (the reference node once it knows the tick
    period): table rows on ticks, the generator between them, bitwise sample_at."""
    from trajectory.plans import ReferencePlans

    flat = read_node_params([REFERENCE_YAML], 'reference_node')
    generator = ReferenceGenerator(ReferenceConfig.from_params(flat, 'test'))
    plans = ReferencePlans()
    plans.add(0, generator)
    tabled = plans.with_period(1_000_000)
    assert plans.period_ns is None and tabled.period_ns == 1_000_000
    for t_ns in (0, 1_000_000, 1_234_567, 750_000_000, 5_000_000_000):
        for got, want in zip(tabled.sample_stamp(t_ns), plans.sample_at(t_ns), strict=True):
            np.testing.assert_array_equal(got, want)
