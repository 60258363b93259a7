"""``twin fe frame static | stiffness | modal``: the 3D Timoshenko frame model of the arm.

Registered under ``twin fe`` by :mod:`fe_params.cli.fe` (``add_parser`` below takes
the ``fe`` group's subparsers). The physics is :mod:`fe_params.frame`; this module reads the
params file, calls one core function per analysis, prints a table and optionally writes
JSON (atomically: a temporary file in the target directory, then a rename).
"""

import argparse
import math
from pathlib import Path

import numpy as np
from twin_common.atomic_files import write_json_atomic

# Only what argparse needs at registration time; the cores are imported when a command runs.
JOINT_MODES = ('locked', 'springs')
BASE_MODES = ('fixed', 'free')


def add_parser(fe_subparsers) -> None:
    """Add ``frame`` with its ``static``, ``stiffness`` and ``modal`` analyses."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        '--params',
        default=None,
        metavar='FILE',
        help='structural params file or shipped set name (default '
        'paper_as_printed); fe.material.* and fe.tip_load_n are read from it',
    )
    common.add_argument(
        '--joints',
        choices=JOINT_MODES,
        default='locked',
        help='rigid joints, or torsion springs K from the params (default locked)',
    )
    common.add_argument(
        '--elements-per-link',
        type=int,
        default=4,
        metavar='N',
        help='beam elements per link (default 4)',
    )
    common.add_argument(
        '--q',
        type=float,
        nargs=6,
        default=None,
        metavar='RAD',
        help='configuration, 6 joint angles [rad] (default 0: upright arm)',
    )
    common.add_argument(
        '--wall-ratio',
        type=float,
        default=0.0,
        metavar='C',
        help='inner/outer radius of the mass-equivalent link tubes, [0, 1) '
        '(default 0: solid bars)',
    )
    common.add_argument(
        '--json', type=Path, default=None, metavar='OUT', help='also write the results as JSON'
    )
    load = argparse.ArgumentParser(add_help=False)
    load.add_argument(
        '--tip-load',
        type=float,
        default=None,
        metavar='N',
        help='downward load at the tool [N] (default: fe.tip_load_n, 50)',
    )

    frame = fe_subparsers.add_parser(
        'frame', help='3D Timoshenko frame model of the arm (statics, eq. 27 stiffness, modes)'
    )
    analyses = frame.add_subparsers(dest='frame_analysis', required=True, metavar='ANALYSIS')
    static = analyses.add_parser(
        'static',
        parents=[common, load],
        help='tip load: displacements, base reactions, joint torques',
    )
    static.set_defaults(func=_static)
    stiffness = analyses.add_parser(
        'stiffness',
        parents=[common, load],
        help='equivalent joint stiffness by prescribed rotation (eq. 27) vs. Table 3 and K',
    )
    stiffness.add_argument(
        '--joint',
        type=int,
        action='append',
        default=None,
        metavar='I',
        help='joint 1..6 (repeatable; default all six)',
    )
    stiffness.add_argument(
        '--rotation',
        type=float,
        default=None,
        metavar='RAD',
        help='prescribed rotation for every joint [rad] (default: Table 3, fe.rotation_angle_rad)',
    )
    stiffness.set_defaults(func=_stiffness)
    modal = analyses.add_parser(
        'modal', parents=[common], help='lowest natural frequencies and mode shapes'
    )
    modal.add_argument(
        '--modes', type=int, default=6, metavar='N', help='number of modes (default 6)'
    )
    modal.add_argument(
        '--base',
        choices=BASE_MODES,
        default='fixed',
        help='clamped base, or a free arm (six rigid-body modes first)',
    )
    modal.set_defaults(func=_modal)


# -- inputs -------------------------------------------------------------------------------


def _params_path(arg: str | None) -> Path:
    from twin_description.structure import parameter_set_file

    return parameter_set_file(arg)


def _inputs(args, *, base: str = 'fixed'):
    """(structure, material, flat params, frame options) of the command line."""
    from twin_common.params_file import read_node_params
    from twin_description.structure import StructuralParams

    from fe_params.frame_sections import FrameError, IsotropicMaterial

    path = _params_path(args.params)
    structure = StructuralParams.from_files(path)
    flat = read_node_params([path], 'plant_node')
    material = IsotropicMaterial.from_params(flat, str(path))
    if args.elements_per_link < 1:
        raise FrameError(
            f'--elements-per-link: expected an integer >= 1, found {args.elements_per_link}'
        )
    if not (math.isfinite(args.wall_ratio) and 0.0 <= args.wall_ratio < 1.0):
        raise FrameError(f'--wall-ratio: expected a value in [0, 1), found {args.wall_ratio}')
    q = np.zeros(6) if args.q is None else np.asarray(args.q, dtype=float)
    if not np.all(np.isfinite(q)):
        raise FrameError(f'--q: expected 6 finite angles [rad], found {q.tolist()}')
    options = {
        'joints': args.joints,
        'elements_per_link': args.elements_per_link,
        'wall_ratio': args.wall_ratio,
        'base': base,
    }
    return path, structure, material, flat, q, options


def _tip_load(args, flat, path) -> float:
    from fe_params.frame_sections import FrameError

    if args.tip_load is not None:
        value, name = args.tip_load, '--tip-load'
    elif 'fe.tip_load_n' in flat:
        value, name = flat['fe.tip_load_n'], f'{path}: key fe.tip_load_n'
    else:
        raise FrameError(f"{path}: key 'fe.tip_load_n': missing (or pass --tip-load)")
    try:
        load = float(value)
    except (TypeError, ValueError):
        raise FrameError(f'{name}: expected a number [N], found {value!r}') from None
    if not math.isfinite(load):
        raise FrameError(f'{name}: expected a finite value [N], found {value!r}')
    return load


def _model_summary(path, structure, material, model, q, options) -> dict:
    from fe_params.frame import ASSUMPTIONS

    sections = []
    for i in range(6):
        element = next(e for e in model.elements if e.label == f'link{i + 1}')
        s = element.section
        r_o = s.outer_radius_m
        r_i = math.sqrt(max(r_o**2 - s.area_m2 / math.pi, 0.0))
        sections.append(
            {
                'link': f'link{i + 1}',
                'length_m': float(structure.link_length_m[i]),
                'mass_kg': float(structure.link_mass_kg[i]),
                'outer_radius_m': r_o,
                'inner_radius_m': r_i,
                'area_m2': s.area_m2,
                'second_moment_m4': s.second_moment_y_m4,
                'torsion_constant_m4': s.torsion_constant_m4,
                'shear_factor': s.shear_factor,
            }
        )
    return {
        'parameter_set': structure.parameter_set,
        'params_file': str(path),
        'q_rad': [float(v) for v in q],
        **options,
        'material': {
            'density_kg_m3': material.density_kg_m3,
            'youngs_modulus_pa': material.youngs_modulus_pa,
            'poisson_ratio': material.poisson_ratio,
            'shear_modulus_pa': material.shear_modulus_pa,
        },
        'link_sections': sections,
        'total_beam_mass_kg': model.total_mass_kg,
        'n_nodes': model.n_nodes,
        'n_elements': len(model.elements),
        'assumptions': ' '.join(ASSUMPTIONS.split()),
    }


def _print_header(summary: dict) -> None:
    print(f'parameter set : {summary["parameter_set"]} ({summary["params_file"]})')
    print(
        f'frame model   : {summary["n_elements"]} Timoshenko elements, {summary["n_nodes"]} '
        f'nodes, joints {summary["joints"]}, base {summary["base"]}, q = '
        f'{np.array2string(np.array(summary["q_rad"]), precision=3)} rad'
    )
    print(
        f'beam mass     : {summary["total_beam_mass_kg"]:.4f} kg (mass-equivalent '
        f'circular sections, wall ratio {summary["wall_ratio"]:g})'
    )
    radii = ' '.join(f'{s["outer_radius_m"] * 1e3:.2f}' for s in summary['link_sections'])
    print(f'link r_o [mm] : {radii}')


def _write_json(path: Path, payload: dict) -> None:
    write_json_atomic(path, payload, parents=True)
    print(f'wrote {path}')


def _listed(array) -> list:
    return np.asarray(array, dtype=float).tolist()


# -- analyses -----------------------------------------------------------------------------


def _static(args) -> int:
    from fe_params.frame import build_frame

    path, structure, material, flat, q, options = _inputs(args)
    tip_load = _tip_load(args, flat, path)
    model = build_frame(structure, material, q, **options)
    result = model.static(model.tip_load(tip_load))
    summary = _model_summary(path, structure, material, model, q, options)
    tip = result.displacements[model.tip_node]
    reaction = result.reactions[0]
    _print_header(summary)
    print(f'tip load      : {tip_load:g} N along -z at tool0')
    print(
        f'tip u [um]    : {np.array2string(tip[:3] * 1e6, precision=4)}, rotation [urad] '
        f'{np.array2string(tip[3:] * 1e6, precision=4)}'
    )
    print(
        f'base reaction : F = {np.array2string(reaction[:3], precision=4)} N, '
        f'M = {np.array2string(reaction[3:], precision=4)} N m'
    )
    print('joint            torque [N m]   rotation [rad]')
    for joint, torque, phi in zip(
        model.joints, result.joint_torque_nm, result.joint_rotation_rad, strict=True
    ):
        print(f'{joint.name:<12} {torque:>15.6g} {phi:>16.6g}')
    if args.json is not None:
        _write_json(
            args.json,
            {
                'analysis': 'static',
                'model': summary,
                'tip_load_n': tip_load,
                'tip_node': model.tip_node,
                'tip_displacement': _listed(tip),
                'base_reaction': {
                    'force_n': _listed(reaction[:3]),
                    'moment_nm': _listed(reaction[3:]),
                },
                'joint_torque_nm': dict(
                    zip(structure.joint_names, _listed(result.joint_torque_nm), strict=True)
                ),
                'joint_rotation_rad': dict(
                    zip(structure.joint_names, _listed(result.joint_rotation_rad), strict=True)
                ),
                'node_coordinates_m': _listed(model.node_coordinates),
                'displacements': _listed(result.displacements),
            },
        )
    return 0


def _stiffness(args) -> int:
    from fe_params.frame import build_frame, joint_stiffness_large_rotation
    from fe_params.frame_sections import FrameError

    path, structure, material, flat, q, options = _inputs(args)
    tip_load = _tip_load(args, flat, path)
    joints = args.joint or list(range(1, 7))
    for j in joints:
        if not 1 <= j <= 6:
            raise FrameError(f'--joint: expected a joint number in 1..6, found {j}')
    if args.rotation is not None:
        if not (math.isfinite(args.rotation) and args.rotation != 0.0):
            raise FrameError(
                f'--rotation: expected a finite non-zero angle [rad], found {args.rotation}'
            )
        rotations = np.full(6, args.rotation)
    elif 'fe.rotation_angle_rad' in flat:
        rotations = np.asarray(flat['fe.rotation_angle_rad'], dtype=float).reshape(-1)
        if rotations.size != 6:
            raise FrameError(
                f"{path}: key 'fe.rotation_angle_rad': expected 6 values, found {rotations.size}"
            )
    else:
        raise FrameError(f"{path}: key 'fe.rotation_angle_rad': missing (or pass --rotation)")
    paper_torque = np.asarray(
        flat.get('fe.reaction_torque_nm', [math.nan] * 6), dtype=float
    ).reshape(-1)
    paper_angle = np.asarray(
        flat.get('fe.rotation_angle_rad', [math.nan] * 6), dtype=float
    ).reshape(-1)
    model = build_frame(structure, material, q, **options)
    frame_options = {k: v for k, v in options.items() if k != 'base'}
    rows = []
    for j in joints:
        i = j - 1
        linear = model.joint_stiffness(i, rotations[i], tip_load)
        held = model.joint_stiffness(i, rotations[i], tip_load, restrain_tip=True)
        large = joint_stiffness_large_rotation(
            structure, material, i, rotations[i], tip_load, q, **frame_options
        )
        rows.append(
            {
                'joint': structure.joint_names[i],
                'rotation_rad': float(rotations[i]),
                'paper': {
                    'reaction_torque_nm': float(paper_torque[i]),
                    'rotation_angle_rad': float(paper_angle[i]),
                    'torque_over_angle_nm_per_rad': float(paper_torque[i] / paper_angle[i]),
                    'stiffness_nm_per_rad': float(structure.stiffness_nm_per_rad[i]),
                },
                'linear': _stiffness_dict(linear),
                'tip_rotation_held': _stiffness_dict(held),
                'large_rotation': _stiffness_dict(large),
            }
        )
    summary = _model_summary(path, structure, material, model, q, options)
    _print_header(summary)
    print(f'tip load      : {tip_load:g} N along -z at tool0; K = T / dtheta (eq. 27)')
    print('              |------ paper ------|  eq. 27, linear   eq. 27, large rot.  structure')
    print('joint  dtheta    T     T/dth     K     T        K        T        K       K_tip_held')
    for row in rows:
        p, lin, big = row['paper'], row['linear'], row['large_rotation']
        print(
            f'{row["joint"]:<6} {row["rotation_rad"]:>5.2f} {p["reaction_torque_nm"]:>7.3f} '
            f'{p["torque_over_angle_nm_per_rad"]:>7.2f} {p["stiffness_nm_per_rad"]:>7.2f} '
            f'{_g(lin["torque_nm"])} {_g(lin["stiffness_nm_per_rad"])} '
            f'{_g(big["torque_nm"])} {_g(big["stiffness_nm_per_rad"])} '
            f'{row["tip_rotation_held"]["elastic_stiffness_nm_per_rad"]:>10.4g}'
        )
    print(
        "linear: the part beyond the joint is free, so T is the tip load's moment about "
        'the axis (independent of dtheta);\nlarge rot.: the same moment in the rotated '
        'pose; K_tip_held: tool rotation about the axis held, the rotational stiffness of '
        'the chain base -> tool (links and other spring joints in series).'
    )
    if args.json is not None:
        _write_json(
            args.json,
            {'analysis': 'stiffness', 'model': summary, 'tip_load_n': tip_load, 'joints': rows},
        )
    return 0


def _g(value: float) -> str:
    return f'{0.0 if abs(value) < 1e-6 else value:>8.3f}'


def _stiffness_dict(result) -> dict:
    return {
        'torque_nm': result.torque_nm,
        'stiffness_nm_per_rad': result.stiffness_nm_per_rad,
        'load_torque_nm': result.load_torque_nm,
        'elastic_stiffness_nm_per_rad': result.elastic_stiffness_nm_per_rad,
        'method': result.method,
    }


def _modal(args) -> int:
    from fe_params.frame import build_frame

    path, structure, material, flat, q, options = _inputs(args, base=args.base)
    model = build_frame(structure, material, q, **options)
    result = model.modal(args.modes)
    summary = _model_summary(path, structure, material, model, q, options)
    _print_header(summary)
    paper = structure.modal_omega_rad_s
    print('mode   omega [rad/s]      f [Hz]   paper omega [rad/s]   dominant joint rotation')
    for k, (omega, f) in enumerate(zip(result.omega_rad_s, result.frequency_hz, strict=True)):
        ref = f'{paper[k]:>12.2f}' if k < paper.size else ' ' * 12
        phi = result.joint_rotations[k]
        dominant = (
            f'{structure.joint_names[int(np.argmax(np.abs(phi)))]}'
            if args.joints == 'springs' and np.abs(phi).max() > 0
            else '-'
        )
        print(f'{k + 1:>4} {omega:>15.2f} {f:>11.2f} {ref:>21}   {dominant}')
    if args.json is not None:
        _write_json(
            args.json,
            {
                'analysis': 'modal',
                'model': summary,
                'omega_rad_s': _listed(result.omega_rad_s),
                'frequency_hz': _listed(result.frequency_hz),
                'paper_omega_rad_s': _listed(paper),
                'node_coordinates_m': _listed(model.node_coordinates),
                'shapes': _listed(result.shapes),
                'joint_rotations': _listed(result.joint_rotations),
            },
        )
    return 0
