"""``twin fe ...`` end to end: report, parameter sets, modal on a .msh, figure, bad input."""

import json
import subprocess

from conftest import PAPER_PARAMS, ROOT, TWIN
from fe_params.mesh import SolidMesh, beam_mesh, write_msh
import numpy as np
import pytest
from twin_description.structure import StructuralParams


def _twin(*args, cwd):
    return subprocess.run(
        [str(TWIN), 'fe', *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=300
    )


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_report_and_parameter_sets(tmp_path):
    report = tmp_path / 'report.md'
    run = _twin('report', '--solid-elements', '0', '--out', report, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    text = report.read_text()
    assert text.count('**MISMATCH**') >= 7
    assert 'flagged: table3_vs_K, rayleigh_alpha, rayleigh_beta' in run.stderr
    out = tmp_path / 'sc.yaml'
    run = _twin('params', '--set', 'self_consistent', '--out', out, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    written = StructuralParams.from_files(out)
    shipped = StructuralParams.from_files(
        ROOT / 'ws/src/twin_description/config/paper_self_consistent.yaml'
    )
    assert written == shipped
    assert written.parameter_set == 'paper_self_consistent'
    assert written.rayleigh_alpha_per_s == pytest.approx(4.3294, rel=1e-4)
    out = tmp_path / 'printed.yaml'
    run = _twin('params', '--set', 'as_printed', '--out', out, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert StructuralParams.from_files(out) == StructuralParams.from_files(PAPER_PARAMS)


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_modal_on_a_gmsh_file_reports_rigid_body_modes_apart(tmp_path):
    mesh = beam_mesh(1.0, 0.05, 0.025, target_elements=800)
    path = tmp_path / 'beam.msh'
    write_msh(mesh, path)
    out = tmp_path / 'free.json'
    run = _twin(
        'modal',
        path,
        '--free',
        '--modes',
        '3',
        '--material',
        '7e10',
        '0.33',
        '2700',
        '--json',
        out,
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    data = json.loads(out.read_text())
    assert data['rigid_body_modes'] == 6
    assert len(data['frequencies_hz']) == 3 and min(data['frequencies_hz']) > 100
    assert data['n_elements'] == mesh.n_elements and data['solve_s'] > 0
    out = tmp_path / 'clamped.json'
    run = _twin('modal', path, '--fix', 'xmin', '--modes', '3', '--json', out, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    data = json.loads(out.read_text())
    assert data['rigid_body_modes'] == 0
    assert data['material']['from'].startswith('Table 2')
    assert 19 < data['frequencies_hz'][0] < 21.5


def _inverted_msh(tmp_path):
    mesh = beam_mesh(0.2, 0.05, 0.05, target_elements=100)
    cells = mesh.cells.copy()
    cells[3, [0, 1]] = cells[3, [1, 0]]
    path = tmp_path / 'inverted.msh'
    import meshio

    meshio.write(str(path), meshio.Mesh(mesh.nodes, [('tetra', cells)]), file_format='gmsh')
    return path


@pytest.mark.graph  # runs the twin CLI in a subprocess
@pytest.mark.parametrize(
    'extra, match',
    [
        # (argparse takes '-70000000000' as a number, but not '-7e10')
        (
            ['--material', '-70000000000', '0.33', '2700'],
            '--material: material youngs_modulus: expected a finite value > 0, '
            'found -70000000000.0',
        ),
        (
            ['--material', '7e10', '0.33', '0'],
            '--material: material density: expected a finite value > 0, found 0.0',
        ),
        (['--fix', 'nowhere'], "selection 'nowhere': expected one of"),
        (
            ['--solver', 'superlu', '--mpi', '2'],
            '--mpi/--hostfile: expected --solver slepc, found --solver superlu',
        ),
        (['--solver', 'slepc', '--mpi', '0'], '--mpi: expected >= 1 ranks, found 0'),
    ],
)
def test_modal_bad_arguments_fail_cleanly_and_write_nothing(tmp_path, extra, match):
    mesh = beam_mesh(0.2, 0.05, 0.05, target_elements=100)
    path = tmp_path / 'ok.msh'
    write_msh(mesh, path)
    out = tmp_path / 'out.json'
    run = _twin('modal', path, *extra, '--json', out, cwd=tmp_path)
    assert run.returncode == 2
    assert match in run.stderr and 'Traceback' not in run.stderr
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['ok.msh']


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_inverted_mesh_fails_naming_the_file(tmp_path):
    path = _inverted_msh(tmp_path)
    out = tmp_path / 'out.json'
    run = _twin('modal', path, '--free', '--json', out, cwd=tmp_path)
    assert run.returncode == 2
    assert f'{path}: 1 inverted (negative Jacobian determinant) element(s)' in run.stderr
    assert not out.exists()
    # A degenerate element: all four corners in the plane z = 0.
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], dtype=float)
    SolidMesh(nodes[:4], [[0, 1, 2, 3]], 'tet4')  # the first one alone is fine
    import meshio

    flat = tmp_path / 'flat.msh'
    meshio.write(
        str(flat),
        meshio.Mesh(nodes, [('tetra', [[0, 1, 2, 3], [0, 1, 4, 2]])]),
        file_format='gmsh',
    )
    run = _twin('modal', flat, '--free', '--json', out, cwd=tmp_path)
    assert run.returncode == 2 and 'degenerate (zero volume)' in run.stderr
    assert not out.exists()


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_output_directory_must_exist(tmp_path):
    run = _twin('params', '--set', 'as_printed', '--out', tmp_path / 'no' / 'x.yaml', cwd=tmp_path)
    assert run.returncode == 2 and 'does not exist' in run.stderr


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_modes_figure(tmp_path):
    out = tmp_path / 'modes.png'
    run = _twin('modes-figure', '--elements', '1500', '--out', out, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    data = out.read_bytes()
    assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 50_000
    assert [p.name for p in tmp_path.iterdir()] == ['modes.png']
