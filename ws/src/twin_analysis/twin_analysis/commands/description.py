"""``twin urdf`` and ``twin params``: the robot description and the parameter set."""

from pathlib import Path
import sys

import numpy as np
from twin_description.robot_description import build_model, urdf_from_structure
from twin_description.structure import StructuralParams, parameter_set_file


def add_parser(subparsers) -> None:
    urdf = subparsers.add_parser('urdf', help='write the URDF generated from a params file')
    urdf.add_argument(
        '--params', default=None, help='structural params file (default: paper_as_printed)'
    )
    urdf.add_argument('--out', type=Path, default=None, help='output file (default: stdout)')
    urdf.set_defaults(func=_urdf)
    show = subparsers.add_parser('params', help='validate a params file and summarise the arm')
    show.add_argument(
        '--params', default=None, help='structural params file (default: paper_as_printed)'
    )
    show.add_argument(
        '--schema',
        action='store_true',
        help='print the parameter tables of every core (docs/PARAMETERS.md)',
    )
    show.set_defaults(func=_show)


def load_structure(path: str | Path | None) -> StructuralParams:
    """The structural set of a params file, or the shipped "paper, as printed" set."""
    return StructuralParams.from_files(parameter_set_file(path))


def _urdf(args) -> int:
    text = urdf_from_structure(load_structure(args.params))
    if args.out is None:
        sys.stdout.write(text)
    else:
        from twin_common.output_paths import writable_parent

        writable_parent(args.out, '--out').write_text(text)
        print(f'wrote {args.out}')
    return 0


def parameter_tables() -> str:
    """docs/PARAMETERS.md: the tables of every schema, written from the schemas themselves."""
    from trajectory.reference import JOINT_NAMES_SCHEMA, REFERENCE_SCHEMA
    from twin_controller.computed_torque import CONTROLLER_SCHEMA
    from twin_description.arm import ROBOT_SCHEMA
    from twin_description.structure import FE_INPUT_SCHEMA, STRUCTURE_SCHEMA
    from twin_plant.plant import PLANT_SCHEMA

    parts = [
        '# Parameters of the twin',
        '',
        'Written by `twin params --schema` from the schemas of the cores '
        '(`twin_common.schema`); do not edit by hand. Defaults: the package params '
        'files (`config/*.yaml`). A name a node does not declare is an error (exit 2).',
        '',
    ]
    for schema in (
        STRUCTURE_SCHEMA,
        FE_INPUT_SCHEMA,
        ROBOT_SCHEMA,
        PLANT_SCHEMA,
        CONTROLLER_SCHEMA,
        REFERENCE_SCHEMA,
        JOINT_NAMES_SCHEMA,
    ):
        parts.append(schema.markdown())
    return '\n'.join(parts)


def _show(args) -> int:
    import pinocchio as pin

    if args.schema:
        sys.stdout.write(parameter_tables())
        return 0
    structure = load_structure(args.params)
    model = build_model(structure)
    data = model.createData()
    gravity = pin.computeGeneralizedGravity(model, data, np.zeros(model.nq))
    print(f'parameter set : {structure.parameter_set} ({structure.origin})')
    print(f'source        : {structure.source}')
    print(f'dof           : {model.nv}, link mass {structure.total_link_mass_kg:.3f} kg')
    print(f'joint axes    : {" ".join(structure.joint_axes)}')
    print(f'K [N m/rad]   : {np.array2string(structure.stiffness_nm_per_rad, precision=4)}')
    print(f'D [N m s/rad] : {np.array2string(structure.damping_nms_per_rad, precision=4)}')
    print(f'J [kg m^2]    : {np.array2string(structure.rotor_inertia_kgm2, precision=4)}')
    print(f'G(q=0) [N m]  : {np.array2string(gravity, precision=4)}')
    return 0
