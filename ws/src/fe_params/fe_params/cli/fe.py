"""``twin fe ...``: structural parameters from finite elements (paper Sec. 3.1).

``report`` (consistency of the paper's numbers), ``params`` (write a parameter set),
``modal`` (solve a mesh with the project's solid solver), ``import`` (ANSYS .rst/.full),
``modes-figure`` (Figure 3), ``mesh`` (write the parametric arm or a beam as .msh) and
``frame`` (the Timoshenko frame model, ``fe_params.cli.fe_frame``).

Outputs are written atomically (temporary file in the target directory, renamed after
success): a failed command leaves nothing behind.
"""

import argparse
from pathlib import Path
import sys

from twin_common.atomic_files import atomic_write, write_json_atomic
from twin_common.params_file import ParamsError, read_node_params, write_params_file
from twin_description.structure import parameter_set_file

from fe_params.cli import fe_frame
from fe_params.solver_backends import CHOICES

DEFAULT_XI = 0.01


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _write_json(path: Path, data: dict) -> None:
    write_json_atomic(path, data, indent=2)


def _printed_params(path: str | None) -> tuple[dict, str]:
    name = str(parameter_set_file(path))
    return read_node_params([name], 'fe'), name


def _rayleigh(frequencies_hz, xi: float) -> dict:
    import numpy as np

    from fe_params import derivations as dv

    two = dv.distinct_modes(frequencies_hz, 2)
    r = dv.rayleigh_coefficients(2 * np.pi * two, xi)
    return {
        'damping_ratio': xi,
        'omega_rad_s': [float(w) for w in r.omega_rad_s],
        'alpha_per_s': r.alpha_per_s,
        'beta_s': r.beta_s,
        'method': r.method,
        'note': 'first two distinct modes, eq. 30',
    }


def add_parser(subparsers) -> None:
    fe = subparsers.add_parser(
        'fe',
        help='finite-element structural parameters (paper Sec. 3.1)',
        description=__doc__.split('\n\n')[0],
    )
    sub = fe.add_subparsers(dest='fe_command', required=True, metavar='COMMAND')

    report = sub.add_parser('report', help="consistency report of the paper's numbers (Markdown)")
    report.add_argument(
        '--params',
        default=None,
        metavar='FILE',
        help='printed parameter set (default paper_as_printed)',
    )
    report.add_argument(
        '--out', type=Path, default=None, metavar='FILE', help='output Markdown (default: stdout)'
    )
    report.add_argument(
        '--solid-elements',
        type=int,
        default=4000,
        metavar='N',
        help='elements of the parametric solid arm shown in the report '
        '(0: leave the section out; default 4000)',
    )
    report.set_defaults(func=_report)

    params = sub.add_parser('params', help='write a structural parameter set (params YAML)')
    params.add_argument(
        '--set',
        dest='which',
        choices=('as_printed', 'self_consistent'),
        required=True,
        help='"paper, as printed" or "paper, self-consistent"',
    )
    params.add_argument(
        '--params',
        default=None,
        metavar='FILE',
        help='printed set to start from (default paper_as_printed)',
    )
    params.add_argument(
        '--xi',
        type=float,
        default=DEFAULT_XI,
        help=f'target damping ratio of the first two modes (default {DEFAULT_XI})',
    )
    params.add_argument('--out', type=Path, required=True, metavar='FILE')
    params.set_defaults(func=_params)

    modal = sub.add_parser(
        'modal', help="natural frequencies of a mesh (.cdb, .msh) with the project's solid solver"
    )
    modal.add_argument('mesh', type=Path, metavar='MESH')
    _solid_options(modal)
    modal.add_argument(
        '--modes', type=int, default=6, metavar='N', help='elastic modes (default 6)'
    )
    modal.add_argument(
        '--xi',
        type=float,
        default=DEFAULT_XI,
        help='damping ratio for the Rayleigh fit in the JSON',
    )
    modal.add_argument('--json', type=Path, required=True, metavar='OUT')
    modal.set_defaults(func=_modal)

    imp = sub.add_parser('import', help='modes of an ANSYS .rst (modal) or .full (K, M)')
    imp.add_argument('file', type=Path, metavar='RST|FULL')
    imp.add_argument(
        '--modes',
        type=int,
        default=10,
        metavar='N',
        help='modes to compute from a .full (default 10)',
    )
    imp.add_argument('--xi', type=float, default=DEFAULT_XI)
    imp.add_argument('--json', type=Path, required=True, metavar='OUT')
    imp.set_defaults(func=_import)

    fig = sub.add_parser('modes-figure', help='first six mode shapes (paper Figure 3), PNG')
    fig.add_argument(
        'mesh',
        type=Path,
        nargs='?',
        default=None,
        metavar='MESH',
        help='mesh file (default: the parametric solid arm, base clamped)',
    )
    _solid_options(fig)
    fig.add_argument(
        '--elements',
        type=int,
        default=6000,
        metavar='N',
        help='elements of the parametric arm (default 6000)',
    )
    fig.add_argument('--out', type=Path, required=True, metavar='PNG')
    fig.set_defaults(func=_figure)

    mesh = sub.add_parser('mesh', help='write the parametric solid arm (or a beam) as .msh')
    mesh.add_argument(
        '--beam',
        type=float,
        nargs=3,
        default=None,
        metavar=('L', 'B', 'H'),
        help='a box beam instead of the arm [m]',
    )
    mesh.add_argument('--elements', type=int, default=6000, metavar='N')
    mesh.add_argument('--out', type=Path, required=True, metavar='MSH')
    mesh.set_defaults(func=_mesh)

    fe_frame.add_parser(sub)


def _solid_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--material',
        type=float,
        nargs=3,
        default=None,
        metavar=('E', 'NU', 'RHO'),
        help="Young's modulus, Poisson ratio, density in the mesh's units "
        "(default: the .cdb's MPDATA, else Table 2 aluminium, SI)",
    )
    bc = parser.add_mutually_exclusive_group()
    bc.add_argument(
        '--free', action='store_true', help='no constraint (rigid-body modes are reported apart)'
    )
    bc.add_argument(
        '--fix',
        default=None,
        metavar='SELECTION',
        help='clamp these nodes: a node component / physical group name, '
        'xmin|xmax|ymin|ymax|zmin|zmax, x=VALUE, or cdb:D',
    )
    parser.add_argument(
        '--integration',
        choices=('auto', 'full', 'reduced'),
        default='auto',
        help='hexahedron stiffness quadrature (auto: the .cdb element '
        "type's, SOLID186 default reduced; full otherwise)",
    )
    parser.add_argument(
        '--solver',
        choices=CHOICES,
        default='auto',
        help='eigen solver backend (auto: the fastest installed one that fits '
        'in memory, printed; slepc: SLEPc + MUMPS under MPI)',
    )
    parser.add_argument(
        '--mpi', type=int, default=1, metavar='N', help='MPI ranks of --solver slepc (default 1)'
    )
    parser.add_argument(
        '--hostfile',
        type=Path,
        default=None,
        metavar='FILE',
        help='MPI hostfile for --solver slepc across machines (docs/performance.md, FE section)',
    )


def _material(args, mesh):
    from fe_params.solid import Material, SolidModelError

    if args.material is not None:
        try:
            return Material(*args.material, name='--material'), '--material'
        except SolidModelError as exc:
            raise SolidModelError(f'--material: {exc}') from None
    if mesh is not None and mesh.materials:
        number = sorted(mesh.materials)[0]
        return (
            Material.from_ansys(mesh.materials[number], name=f'{mesh.source} MP {number}'),
            f'{mesh.source} (MPDATA, material {number})',
        )
    flat, name = _printed_params(None)
    _say(f'[fe] no material given: Table 2 aluminium (SI units) from {name}')
    return Material.from_params(flat), 'Table 2 (paper_as_printed, SI)'


def _load_solid(args, mesh_path: Path | None, elements: int = 6000):
    """(mesh, material, material_source, fixed_nodes, description)."""
    from twin_description.structure import StructuralParams

    from fe_params.mesh import ArmGeometry, arm_mesh, read_mesh

    if mesh_path is None:
        flat, _name = _printed_params(None)
        structure = StructuralParams.from_params(flat)
        material, source = _material(args, None)
        geometry = ArmGeometry.from_links(
            structure.link_length_m, structure.link_mass_kg, material.density
        )
        mesh = arm_mesh(geometry, elements)
        fixed = None if args.free else mesh.select_nodes(args.fix or 'base')
        return mesh, material, source, fixed, 'parametric solid arm (Table 1), base clamped'
    mesh = read_mesh(mesh_path)
    material, source = _material(args, mesh)
    fixed = None if (args.free or args.fix is None) else mesh.select_nodes(args.fix)
    return mesh, material, source, fixed, str(mesh_path)


def _solve(args, mesh, material, fixed, n_modes: int):
    from fe_params.solid import modal_analysis_of_mesh

    integration = args.integration
    if integration == 'auto':
        integration = mesh.integration_hint or 'full'
    _say(
        f'[fe] {mesh.source}: {mesh.n_elements} {mesh.kind} elements, {mesh.n_nodes} '
        f'nodes; {"free" if fixed is None else f"{len(fixed)} nodes clamped"}'
    )
    if args.mpi < 1:
        raise ParamsError(f'--mpi: expected >= 1 ranks, found {args.mpi}')
    if (args.mpi > 1 or args.hostfile is not None) and args.solver != 'slepc':
        raise ParamsError(
            f'--mpi/--hostfile: expected --solver slepc, found --solver {args.solver}'
        )
    if args.hostfile is not None and not args.hostfile.is_file():
        raise ParamsError(f'--hostfile {args.hostfile}: file not found')
    return modal_analysis_of_mesh(
        mesh,
        material,
        n_modes,
        fixed,
        integration=integration,
        solver=args.solver,
        ranks=args.mpi,
        hostfile=args.hostfile,
        log=_say,
    )


def _modal(args) -> int:
    if args.modes < 1:
        raise ParamsError(f'--modes: expected >= 1, found {args.modes}')
    mesh, material, source, fixed, _desc = _load_solid(args, args.mesh)
    model, result = _solve(args, mesh, material, fixed, args.modes)
    data = result.to_json()
    data.update(
        {
            'mesh': str(args.mesh),
            'element': model.element,
            'integration': model.integration,
            'boundary': 'free' if fixed is None else f'clamped: {args.fix} ({len(fixed)} nodes)',
            'material': {
                'youngs_modulus': material.youngs_modulus,
                'poisson_ratio': material.poisson_ratio,
                'density': material.density,
                'from': source,
            },
            'rayleigh': _rayleigh(result.frequencies_hz, args.xi),
        }
    )
    _write_json(args.json, data)
    freqs = ', '.join(f'{f:.5g}' for f in result.frequencies_hz)
    print(
        f'{result.n_elements} elements, {result.n_dofs} DOFs, {result.solver} solver, '
        f'{result.solve_s:.2f} s; rigid-body modes {result.rigid_body_modes}; '
        f'f [Hz] = {freqs}'
    )
    print(f'wrote {args.json}')
    return 0


def _import(args) -> int:
    from fe_params.ansys_import import import_modes

    modes = import_modes(args.file, args.modes)
    data = modes.to_json()
    if modes.materials:
        data['materials'] = {str(k): v for k, v in modes.materials.items()}
    data['rayleigh'] = _rayleigh(modes.frequencies_hz, args.xi)
    _write_json(args.json, data)
    print(
        f'{args.file}: {modes.kind}, f [Hz] = '
        f'{", ".join(f"{f:.6g}" for f in modes.frequencies_hz)}'
    )
    print(f'wrote {args.json}')
    return 0


def _report(args) -> int:
    from fe_params.consistency import check_paper, render_report, self_consistent_params

    flat, name = _printed_params(args.params)
    checks = check_paper(flat, name)
    solid = None
    if args.solid_elements > 0:
        ns = argparse.Namespace(
            material=None,
            free=False,
            fix=None,
            integration='auto',
            solver='auto',
            mpi=1,
            hostfile=None,
        )
        mesh, material, _src, fixed, desc = _load_solid(ns, None, args.solid_elements)
        model, result = _solve(ns, mesh, material, fixed, 6)
        solid = {
            'description': 'one solid aluminium cylinder per link, Table 1 length, '
            'radius from Table 1 mass, fused, upright (q = 0)',
            'n_elements': result.n_elements,
            'n_dofs': result.n_dofs,
            'element': model.element,
            'solve_s': result.solve_s,
            'frequencies_hz': result.frequencies_hz.tolist(),
        }
    shown = Path(name)
    try:
        shown = shown.resolve().relative_to(Path.cwd().resolve())
    except ValueError:
        pass
    text = render_report(checks, self_consistent_params(flat), params_name=str(shown), solid=solid)
    if args.out is None:
        sys.stdout.write(text)
    else:
        atomic_write(args.out, lambda tmp: tmp.write_text(text))
        print(f'wrote {args.out}')
    flagged = [f.key for f in checks.findings if f.flagged]
    print(f'flagged: {", ".join(flagged) or "none"}', file=sys.stderr)
    return 0


def _params(args) -> int:
    from fe_params.consistency import SELF_CONSISTENT_HEADER, self_consistent_params

    flat, name = _printed_params(args.params)
    if args.which == 'as_printed':
        out = flat
        header = f'Structural parameter set "paper, as printed", copied from {name}.'
    else:
        out = self_consistent_params(flat, args.xi)
        header = SELF_CONSISTENT_HEADER.format(xi=args.xi)
    # Validate what is written (StructuralParams checks every array).
    from twin_description.structure import StructuralParams

    StructuralParams.from_params(out, str(args.out))
    atomic_write(args.out, lambda tmp: write_params_file(tmp, {'/**': out}, header=header))
    print(f'wrote {args.out} (parameter_set: {out["parameter_set"]})')
    return 0


def _figure(args) -> int:
    from fe_params.mode_figure import mode_shapes_figure

    mesh, material, _src, fixed, desc = _load_solid(args, args.mesh, args.elements)
    model, result = _solve(args, mesh, material, fixed, 6)
    title = f'{desc}: {result.n_elements} {model.element} elements' + (
        ', free' if fixed is None else ''
    )
    atomic_write(
        args.out,
        lambda tmp: mode_shapes_figure(
            mesh, result.shapes, result.frequencies_hz, tmp, title=title
        ),
    )
    print(f'wrote {args.out}')
    return 0


def _mesh(args) -> int:
    from twin_description.structure import StructuralParams

    from fe_params.mesh import ArmGeometry, arm_mesh, beam_mesh, write_msh
    from fe_params.solid import Material

    if args.beam is not None:
        mesh = beam_mesh(*args.beam, target_elements=args.elements)
    else:
        flat, _name = _printed_params(None)
        structure = StructuralParams.from_params(flat)
        geometry = ArmGeometry.from_links(
            structure.link_length_m, structure.link_mass_kg, Material.from_params(flat).density
        )
        mesh = arm_mesh(geometry, args.elements)
    atomic_write(args.out, lambda tmp: write_msh(mesh, tmp))
    print(f'wrote {args.out}: {mesh.n_elements} tetrahedra, {mesh.n_nodes} nodes')
    return 0
