"""In-process runner: plant, reference and controller cores composed in one loop, no DDS.

The loop is the lockstep node graph of docs/CONTRACTS.md with the topics replaced by
function calls, driven by the plant node's own tick protocol
(:class:`twin_plant.lockstep.TickProtocol`). For ticks ``k = 0 .. N-1``:

1. the plant's state at ``t_k`` (``/joint_states``, ``/motor_states``);
2. ``reference(t_k)``, from the plan's knots as the controller node samples them
   (:class:`~trajectory.plans.ReferencePlans`; ``/reference``);
3. ``tau_k = ComputedTorqueController.command(t_k, q, qd, q_des, qd_des, qdd_des,
   thetad=thd)`` (``/effort_command``, ``/controller/adaptation``; ``thd`` from
   ``/motor_states``, used by the flexible-joint term only);
4. ``plant.step(tau_k)``: ``[t_k, t_k + Ts]`` with ``tau_k`` and the disturbance of that
   period held (``/disturbance``).

Every core reads its parameters exactly as its node does:
``read_node_params(files, 'plant_node' | 'reference_node' | 'controller_node')``, and the
tick time is the stamp's ``t_k = (k * Ts_ns) / 10^9`` [s] that the nodes decode, so the
node graph in lockstep must give the same numbers as this runner, bit for bit (the
messages carry float64; a graph-vs-runner test checks it). The ``twin_launch`` section's
``launch.disturbance.*`` (joint 1..6, torque_nm, start_s, duration_s) is scheduled on the
plant before tick 0, as the launcher does through ``/set_disturbance``.

Pure: no rclpy.
"""

from collections.abc import Iterable
from dataclasses import dataclass
import math
from pathlib import Path
import time

import numpy as np
from trajectory.plans import canonical
from trajectory.reference import ReferenceConfig, ReferenceGenerator, ReferenceTable
from twin_common.params_file import ParamsError, read_node_params
from twin_common.stamps import seconds
from twin_controller.computed_torque import ComputedTorqueController, ControllerConfig
from twin_description.arm import arm_from_params
from twin_plant.lockstep import TickProtocol
from twin_plant.plant import FlexibleJointPlant, PlantConfig

from twin_bringup.scenarios import Disturbance, LaunchPlan


@dataclass(frozen=True, eq=False)
class InprocessResult:
    """Arrays per tick ``k = 0 .. N-1`` (shape ``(N,)`` for ``t``, else ``(N, 6)``).

    Attributes
    ----------
    t : sim time ``t_k`` [s].
    q, qd : link state at ``t_k`` (``/joint_states`` position, velocity) [rad, rad/s].
    joint_torque : ``K (theta - q) + D (thd - qd)`` at ``t_k`` (``/joint_states`` effort).
    theta, thetad : motor state at ``t_k`` (``/motor_states``) [rad, rad/s].
    q_des, qd_des, qdd_des : reference of ``t_k`` (``/reference``).
    tau_cmd : command of tick ``k`` (``/effort_command``) [N m], held over the period.
    disturbance : external joint torque held over ``[t_k, t_k + Ts)`` (``/disturbance``).
    theta_norm, adapting, tau_reg : ``/controller/adaptation`` position, velocity, effort:
        ``||theta_hat_i||`` after the tick's update, ``|e_i| > delta`` as 1.0/0.0, and
        ``tau_reg_i`` [N m].
    mode, parameter_set, files : what ran.
    loop_wall_s, loop_cpu_s : wall and process CPU time of the tick loop alone [s] (what
        ``twin bench`` divides by; building the cores is not included).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    joint_torque: np.ndarray
    theta: np.ndarray
    thetad: np.ndarray
    q_des: np.ndarray
    qd_des: np.ndarray
    qdd_des: np.ndarray
    tau_cmd: np.ndarray
    disturbance: np.ndarray
    theta_norm: np.ndarray
    adapting: np.ndarray
    tau_reg: np.ndarray
    mode: str
    parameter_set: str
    files: tuple[str, ...]
    loop_wall_s: float = float('nan')
    loop_cpu_s: float = float('nan')

    @property
    def e(self) -> np.ndarray:
        """Position error ``q_des - q`` [rad], shape (N, 6)."""
        return self.q_des - self.q

    @property
    def ed(self) -> np.ndarray:
        """Velocity error ``qd_des - qd`` [rad/s], shape (N, 6)."""
        return self.qd_des - self.qd


#: The per-tick fields of :class:`InprocessResult` after ``t``, in the order of its rows.
_ROWS = (
    'q',
    'qd',
    'joint_torque',
    'theta',
    'thetad',
    'q_des',
    'qd_des',
    'qdd_des',
    'tau_cmd',
    'disturbance',
    'theta_norm',
    'adapting',
    'tau_reg',
)


@dataclass(frozen=True)
class InprocessCores:
    """The three cores of a run, built from the params files as the nodes build them."""

    plant: FlexibleJointPlant
    reference: ReferenceGenerator
    controller: ComputedTorqueController
    plan: LaunchPlan


def build_cores(
    param_files: Iterable[str | Path], controller_mode: str | None = None
) -> InprocessCores:
    """Build plant, reference generator and controller from the params files.

    Parameters
    ----------
    param_files : iterable of path
        In the order of docs/CONTRACTS.md: structure, plant.yaml, reference.yaml,
        controller.yaml, scenario.
    controller_mode : {'conventional', 'regression'}, optional
        Overrides ``controller.mode`` (as the launcher's ``--controller``).

    Raises
    ------
    ParamsError
        A file or key is missing or invalid (the cores' own subclasses), or the plant's and
        the controller's control periods differ.
    """
    files = [Path(p) for p in param_files]
    origin = ', '.join(str(p) for p in files)
    plant_config = PlantConfig.from_params(read_node_params(files, 'plant_node'), origin)
    reference_config = ReferenceConfig.from_params(
        read_node_params(files, 'reference_node'), origin
    )
    flat = read_node_params(files, 'controller_node')
    if controller_mode is not None:
        flat['controller.mode'] = controller_mode
    structure = arm_from_params(flat, origin)
    controller_config = ControllerConfig.from_params(flat, structure, origin)
    if plant_config.period_ns != round(controller_config.control_period_s * 1e9):
        raise ParamsError(
            f"{origin}: key controller.control_period_s: expected the plant's "
            f'period {plant_config.control_period_s!r} s, found '
            f'{controller_config.control_period_s!r} s'
        )
    plan = LaunchPlan.from_files(files)
    if (
        plan.disturbance is not None
        and not abs(plan.disturbance.torque_nm) <= plant_config.max_disturbance_nm
    ):
        raise ParamsError(
            f'{origin}: key launch.disturbance.torque_nm: expected |torque| <= '
            f'{plant_config.max_disturbance_nm:g} N m (plant.max_disturbance_nm), '
            f'found {plan.disturbance.torque_nm!r}'
        )
    return InprocessCores(
        FlexibleJointPlant(plant_config),
        ReferenceGenerator(reference_config),
        ComputedTorqueController(controller_config, structure),
        plan,
    )


def run_inprocess(
    param_files: Iterable[str | Path],
    duration_s: float | None = None,
    controller_mode: str | None = None,
    disturbance: Disturbance | bool | None = None,
) -> InprocessResult:
    """Run the closed loop for ``duration_s`` in one process, tick by tick as the graph.

    Parameters
    ----------
    param_files : iterable of path
        Params files in the order of docs/CONTRACTS.md.
    duration_s : float, optional
        Run length, a whole number of control periods; default ``launch.duration_s``.
    controller_mode : {'conventional', 'regression'}, optional
        Overrides ``controller.mode``.
    disturbance : Disturbance or bool, optional
        ``None`` (default) or ``True``: the files' ``launch.disturbance.*``, if any;
        a :class:`~twin_bringup.scenarios.Disturbance`: that one instead; ``False``: none.

    Returns
    -------
    InprocessResult

    Raises
    ------
    ParamsError
        Invalid parameters or a duration that is not a whole number of periods.
    twin_plant.plant.PlantDivergenceError
        The plant diverged.
    """
    files = [Path(p) for p in param_files]
    cores = build_cores(files, controller_mode)
    plant, reference, controller = cores.plant, cores.reference, cores.controller
    period_ns = plant.config.period_ns
    duration = cores.plan.duration_s if duration_s is None else float(duration_s)
    n_float = duration * 1e9 / period_ns
    if not (math.isfinite(n_float) and n_float >= 1 and abs(n_float - round(n_float)) < 1e-6):
        raise ParamsError(
            f'duration_s: expected a positive whole number of control periods '
            f'({period_ns / 1e9:g} s), found {duration_s!r}'
        )
    n = round(n_float)
    if disturbance is None or disturbance is True:
        disturbance = cores.plan.disturbance
    if isinstance(disturbance, Disturbance):
        plant.set_disturbance(
            disturbance.joint - 1,
            disturbance.torque_nm,
            disturbance.start_s,
            disturbance.duration_s,
        )
    # One record row per tick, (13, J): the fields of InprocessResult in order. The cores
    # write a tick into `tick_row` through views made once (rows 0-4 the plant's
    # measurements, written by the step before, 5-7 the reference, 10-12 the controller's
    # adaptation outputs), and one copy moves it to the record; the fields are copied out
    # after the loop.
    record = np.zeros((n, len(_ROWS), len(plant.joint_names)))
    t = np.zeros(n)
    tick_row = np.zeros(record.shape[1:])
    measured, desired, adaptation_row = tick_row[:5], tick_row[5:8], tick_row[10:]
    tau, disturbance_row = tick_row[8], tick_row[9]
    q, qd, _, _, thetad = measured
    q_des, qd_des, qdd_des = desired
    # The controller's view of the reference: the plan's knots, as /reference_trajectory,
    # sampled from the table of rows ReferencePlans keeps for it (the run's only plan).
    table = ReferenceTable(canonical(reference), period_ns)
    sample, command = table.sample_tick_into, controller.command
    disturbance_torque, adaptation = plant.disturbance_torque, controller.adaptation_outputs
    step = plant.step
    plant.measurements(measured)  # tick 0's; each step writes the next tick's
    # The plant node's tick protocol, driven by function calls instead of messages.
    protocol = TickProtocol(period_ns, n, 'lockstep', period_ns)
    protocol.start()
    start, start_cpu = time.perf_counter(), time.process_time()
    while not protocol.finished:
        k = protocol.tick_published()  # state of t_k "published"
        t_ns = plant.time_ns
        t[k] = t_k = seconds(t_ns)
        sample(k, desired)
        command(t_k, q, qd, q_des, qd_des, qdd_des, out=tau, thetad=thetad)
        disturbance_torque(out=disturbance_row)
        adaptation(adaptation_row)
        record[k] = tick_row
        problem = protocol.command_problem(t_ns)  # the command is stamped t_k
        if problem is not None:  # pragma: no cover - the loop above stamps every command t_k
            raise RuntimeError(f'in-process tick {k}: {problem}')
        protocol.accept()
        step(tau, measured)  # the next tick's measurements into `measured`
        protocol.run_complete()
    loop_wall, loop_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    arrays = {name: np.ascontiguousarray(record[:, i]) for i, name in enumerate(_ROWS)}
    for array in (t, *arrays.values()):
        array.setflags(write=False)
    return InprocessResult(
        t=t,
        **arrays,
        mode=controller.config.mode,
        parameter_set=plant.config.structure.parameter_set,
        files=tuple(str(f) for f in files),
        loop_wall_s=loop_wall,
        loop_cpu_s=loop_cpu,
    )
