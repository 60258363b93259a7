"""Scenarios are params files: resolve a scenario name to the ordered list of files.

Order (docs/CONTRACTS.md): structural set, plant.yaml, reference.yaml, controller.yaml,
scenario. The ``twin_launch`` section of the merged files says what the launcher does
during a run (duration, disturbance). Pure: no rclpy.
"""

from dataclasses import dataclass
import hashlib
import math
from pathlib import Path
import tempfile

from twin_common.params_file import ParamsError, read_node_params, write_params_file
from twin_common.share import share_file, share_path
from twin_description.arm import ElasticArm, RobotFiles
from twin_description.structure import parameter_set_file

DEFAULTS = (
    ('twin_plant', 'plant.yaml'),
    ('trajectory', 'reference.yaml'),
    ('twin_controller', 'controller.yaml'),
)
PARAMETER_SETS = ('paper_as_printed', 'paper_self_consistent')
# The controller mode a shipped parameter set runs in: files applied after controller.yaml.
# The self-consistent set's lightly damped joints need the flexible-joint term (beyond the
# paper; twin_controller/README.md, "Lightly damped joints").
SET_CONTROLLER_FILES = {
    'paper_self_consistent': (('twin_controller', 'controller_flexible_joint.yaml'),),
}
# The plant integrator a shipped set runs with: files applied after plant.yaml. The
# self-consistent set's joints oscillate (Rayleigh damping with xi = 0.01, up to 1450 rad/s),
# which the default Rosenbrock-W resolves only with 73 sub-steps: it runs with the accurate
# RK4 (32 sub-steps; docs/performance.md, integrator study).
SET_PLANT_FILES = {
    'paper_self_consistent': (('twin_plant', 'accurate_plant.yaml'),),
}


def scenario_dir() -> Path:
    """The installed scenarios (``share/twin_bringup/config/scenarios``)."""
    return share_path('twin_bringup', 'config', 'scenarios')


def scenario_names() -> list[str]:
    return sorted(p.stem for p in scenario_dir().glob('*.yaml'))


def scenario_file(name: str) -> Path:
    """A shipped scenario by name, or a path to a user's scenario file."""
    path = Path(name)
    if path.suffix in ('.yaml', '.yml'):
        if not path.exists():
            raise ParamsError(f'--scenario {name}: no such file')
        return path
    candidate = scenario_dir() / f'{name}.yaml'
    if not candidate.exists():
        raise ParamsError(
            f'--scenario {name!r}: expected one of {scenario_names()} or a .yaml file'
        )
    return candidate


structure_file = parameter_set_file  # ``--params`` of every command


def robot_set_file(robot: RobotFiles, arm: ElasticArm) -> Path:
    """The params file that makes every node run ``arm`` (``/**``: ``robot.urdf_file``,
    ``robot.joints_file``; the plant's friction from the joints file). Written once per
    content to the temporary directory (its name is the content's hash)."""
    sections = {
        '/**': {
            'robot.urdf_file': str(Path(robot.urdf).resolve()),
            'robot.joints_file': str(Path(robot.joints).resolve()),
        },
        'plant_node': {
            'plant.friction.viscous_nms_per_rad': arm.friction_viscous_nms_per_rad.tolist(),
            'plant.friction.coulomb_nm': arm.friction_coulomb_nm.tolist(),
        },
    }
    digest = hashlib.sha256(repr(sections).encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f'twin-robot-{arm.robot}-{digest}.yaml'
    if not path.exists():
        tmp = path.with_suffix(f'.{digest}.tmp')
        write_params_file(
            tmp,
            sections,
            header=f'Written by twin: the arm {arm.robot} '
            f'({robot.urdf}, {robot.joints}) for every node.',
        )
        tmp.replace(path)
    return path


def param_files(
    params: str | Path | None = None,
    scenario: str | None = 'no_load',
    extra: list[Path] | tuple = (),
    robot: tuple[RobotFiles, ElasticArm] | None = None,
) -> list[Path]:
    """The ordered params files of a run: structure, package defaults, the set's plant
    integrator (:data:`SET_PLANT_FILES`) and controller mode (:data:`SET_CONTROLLER_FILES`),
    scenario, extra. With ``robot`` (any arm): no
    structural set; after the defaults :func:`robot_set_file` and the arm's own params
    file (its per-joint plant, reference and controller settings)."""
    if robot is not None and params is not None:
        raise ParamsError('--params and --robot: give one arm, not both')
    files = [] if robot is not None else [structure_file(params)]
    files += [share_file(pkg, 'config', name) for pkg, name in DEFAULTS]
    files += [
        share_file(pkg, 'config', name) for pkg, name in SET_PLANT_FILES.get(str(params), ())
    ]
    files += [
        share_file(pkg, 'config', name) for pkg, name in SET_CONTROLLER_FILES.get(str(params), ())
    ]
    if robot is not None:
        files.append(robot_set_file(*robot))
        if robot[0].params is not None:
            files.append(Path(robot[0].params))
    if scenario is not None:
        files.append(scenario_file(scenario))
    files += [Path(p) for p in extra]
    return files


def _integer(flat: dict, key: str) -> int:
    """``flat[key]`` as an integer, never coerced (2.7 or true is not joint 2 or 1)."""
    value = flat[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParamsError(
            f'key {key}: expected an integer, found {type(value).__name__} {value!r}'
        )
    return value


def _real(flat: dict, key: str, default: float) -> float:
    value = flat.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(f'key {key}: expected a number, found {type(value).__name__} {value!r}')
    return float(value)


@dataclass(frozen=True)
class Disturbance:
    """A torque on one joint: ``joint`` 1..N, [N m], from ``start_s`` for ``duration_s`` (the
    plant checks ``joint`` against its arm)."""

    joint: int
    torque_nm: float
    start_s: float
    duration_s: float = math.inf

    def __post_init__(self):
        if not 1 <= self.joint:
            raise ParamsError(f'launch.disturbance.joint: expected >= 1, found {self.joint}')
        if not math.isfinite(self.torque_nm):
            raise ParamsError(
                f'launch.disturbance.torque_nm: expected a finite value, found {self.torque_nm}'
            )
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ParamsError(f'launch.disturbance.start_s: expected >= 0, found {self.start_s}')
        if not self.duration_s > 0:
            raise ParamsError(
                f'launch.disturbance.duration_s: expected > 0, found {self.duration_s}'
            )


@dataclass(frozen=True)
class LaunchPlan:
    """What the launcher does during a run (the merged ``twin_launch`` section)."""

    scenario: str
    duration_s: float
    disturbance: Disturbance | None

    @classmethod
    def from_files(cls, files: list[Path]) -> 'LaunchPlan':
        flat = read_node_params(files, 'twin_launch')
        origin = ', '.join(str(f) for f in files)
        duration = float(flat.get('launch.duration_s', 5.0))
        if not (math.isfinite(duration) and duration > 0):
            raise ParamsError(f'{origin}: key launch.duration_s: expected > 0, found {duration}')
        disturbance = None
        if 'launch.disturbance.joint' in flat:
            try:
                disturbance = Disturbance(
                    _integer(flat, 'launch.disturbance.joint'),
                    _real(flat, 'launch.disturbance.torque_nm', 0.0),
                    _real(flat, 'launch.disturbance.start_s', 0.0),
                    _real(flat, 'launch.disturbance.duration_s', math.inf),
                )
            except ParamsError as exc:
                raise ParamsError(f'{origin}: {exc}') from None
        return cls(str(flat.get('launch.scenario', 'custom')), duration, disturbance)
