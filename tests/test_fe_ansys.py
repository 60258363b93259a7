"""The project's solid solver against ANSYS, on the example files ansys-mapdl-reader ships.

What the shipped files are (found by reading them, ``ansys.mapdl.reader.examples``):

* ``HexBeam.cdb``: a 1 x 1 x 5 beam (z along the length), 2 x 2 x 10 SOLID186 20-node
  hexahedra, 321 nodes; MPDATA material 1: E = 7e10, ν = 0.35, ρ = 2700 (aluminium, SI);
  no D commands (no constraint in the archive); no KEYOPT, so SOLID186's default uniform
  reduced (2x2x2) integration.
* ``file.rst``: a modal analysis (ANTYPE 2) of the *same mesh* (same 321 nodes and
  connectivity) but another material, stored in the result's material table: E = 1.69e7,
  ν = 0.31, ρ = 4.1408e-4 (titanium in lbf-in-s units). No node has zero displacement in
  any of its 6 modes, the modes come in bending pairs with nodes at the beam's ends/middle
  pattern of a free beam, and there are no zero frequencies: it is the **free-free** beam's
  first six elastic modes (ANSYS was given a frequency shift past the rigid-body modes).
* ``file.full``: K and M of the same mesh with the rst's material, 963 DOFs of which the 63
  of the 21 nodes at z = 0 are constrained: the **cantilever** clamped at z = 0.
* ``TetBeam.cdb``: a 10 x 1 x 1 beam (x along the length), 3913 elements of type SOLID187
  written with corner nodes only (VTK tetra); no material. No ANSYS result belongs to it,
  so it is checked against beam theory (with HexBeam's aluminium).

So the .cdb's own material is *not* the one of the results: the comparisons use the rst's
material table on the HexBeam mesh, which is the honest match (the .full's K equals ours
with that material to round-off, which proves it).
"""

import json
import shutil
import subprocess

from ansys.mapdl.reader import examples
from conftest import TWIN
from fe_params.ansys_import import (
    AnsysImportError,
    analysis_type,
    full_modes,
    modal_assurance,
    read_full,
    read_rst_modes,
)
from fe_params.mesh import read_mesh
from fe_params.solid import Material, assemble, modal_analysis
import numpy as np
import pytest

RST_FREQ_HZ = [7366.49504, 7366.49504, 11504.8952, 17285.7046, 17285.7046, 20137.1930]


@pytest.fixture(scope='module')
def rst():
    return read_rst_modes(examples.rstfile)


@pytest.fixture(scope='module')
def hexbeam():
    return read_mesh(examples.hexarchivefile)


@pytest.fixture(scope='module')
def rst_material(rst):
    return Material.from_ansys(rst.materials[1], name='file.rst material 1')


@pytest.fixture(scope='module')
def model(hexbeam, rst_material):
    return assemble(hexbeam, rst_material, integration=hexbeam.integration_hint)


def static_rst(tmp_path):
    """A copy of file.rst whose header says ANTYPE 0 (static)."""
    data = bytearray(open(examples.rstfile, 'rb').read())
    # Result header: fun12, maxn, nnod, resmax, numdof, maxe, nelm, kan (analysis type).
    pattern = np.array([12, 321, 321, 10000, 3, 40, 40, 2], dtype='<i4').tobytes()
    at = bytes(data).find(pattern)
    assert at > 0
    data[at + 28 : at + 32] = np.array([0], dtype='<i4').tobytes()
    path = tmp_path / 'static.rst'
    path.write_bytes(bytes(data))
    return path


def test_shipped_files_are_what_the_docstring_says(rst, hexbeam):
    assert hexbeam.kind == 'hex20' and hexbeam.n_elements == 40
    assert hexbeam.materials == {1: {'EX': 7e10, 'NUXY': 0.35, 'DENS': 2700.0}}
    assert hexbeam.integration_hint == 'reduced'
    assert hexbeam.midside_offset() < 1e-12
    np.testing.assert_array_equal(rst.node_ids, hexbeam.node_ids)
    np.testing.assert_allclose(rst.nodes, hexbeam.nodes)
    assert analysis_type(examples.rstfile) == 'modal'
    np.testing.assert_allclose(rst.frequencies_hz, RST_FREQ_HZ, rtol=1e-8)
    assert rst.materials[1]['EX'] == pytest.approx(1.69e7)
    assert rst.shapes.shape == (321, 3, 6)
    # Every node moves in some mode: nothing is clamped (a free beam).
    amplitude = np.linalg.norm(rst.shapes, axis=1)
    assert np.all(amplitude.max(axis=1) > 1e-3 * amplitude.max())
    mats = read_full(examples.fullfile)
    clamped = np.unique(mats.dof_ref[mats.constrained, 0])
    z = hexbeam.nodes[np.isin(hexbeam.node_ids, clamped), 2]
    assert clamped.size == 21 and np.all(z == 0.0)


def test_our_stiffness_equals_the_full_files(model, hexbeam):
    """Same element space (20-node serendipity), same reduced quadrature: K agrees with
    ANSYS's entry by entry. (The mass matrix differs entry-wise, ANSYS integrates it
    differently, but totals and frequencies agree, see below.)"""
    mats = read_full(examples.fullfile)
    row = {int(n): i for i, n in enumerate(hexbeam.node_ids)}
    ours = np.array([3 * model.node_dof[row[int(n)]] + int(c) for n, c in mats.dof_ref])
    keep = ~mats.constrained
    k_ours = model.stiffness[ours][:, ours][keep][:, keep]
    k_ansys = mats.stiffness[keep][:, keep]
    assert abs(k_ours - k_ansys).max() <= 1e-10 * abs(k_ansys).max()
    m_ours = model.mass[ours][:, ours][keep][:, keep]
    m_ansys = mats.mass[keep][:, keep]
    assert m_ours.sum() == pytest.approx(m_ansys.sum(), rel=1e-10)


def test_full_file_frequencies_and_our_cantilever_agree_within_1_percent(model, hexbeam):
    ansys = full_modes(examples.fullfile, 10)
    assert ansys.rigid_body_modes == 0 and ansys.n_constrained_dofs == 63
    np.testing.assert_allclose(
        ansys.frequencies_hz[:4], [1283.20037, 1283.20037, 5781.97486, 6919.39888], rtol=1e-7
    )
    ours = modal_analysis(model, 10, hexbeam.select_nodes('zmin'))
    np.testing.assert_allclose(ours.frequencies_hz, ansys.frequencies_hz, rtol=0.01)
    # In fact far closer: same K, differently integrated consistent M.
    np.testing.assert_allclose(ours.frequencies_hz, ansys.frequencies_hz, rtol=1e-4)


def test_full_integration_changes_the_coarse_hex_result(hexbeam, rst_material):
    """With 3x3x3 stiffness quadrature the 2x2x10 mesh is stiffer (+0.1..0.5 %): still
    within 1 %, but the reduced quadrature is what ANSYS ran."""
    ansys = full_modes(examples.fullfile, 6)
    stiff = modal_analysis(
        assemble(hexbeam, rst_material, integration='full'), 6, hexbeam.select_nodes('zmin')
    )
    ratio = stiff.frequencies_hz / ansys.frequencies_hz - 1
    assert np.all(ratio > 0) and np.all(ratio < 0.01)


def test_free_beam_matches_the_rst_modes_and_shapes(model, rst):
    ours = modal_analysis(model, 6, None)
    assert ours.rigid_body_modes == 6
    np.testing.assert_allclose(ours.frequencies_hz, rst.frequencies_hz, rtol=0.01)
    np.testing.assert_allclose(ours.frequencies_hz, rst.frequencies_hz, rtol=1e-4)
    # Shapes: same nodes in the same order. Non-repeated modes (3: torsion, 6: axial) match
    # one to one; each repeated bending pair spans the same plane as ANSYS's pair.
    mac = modal_assurance(ours.shapes, rst.shapes)
    assert mac[2, 2] > 0.999 and mac[5, 5] > 0.999
    for pair in ((0, 1), (3, 4)):
        sub = mac[np.ix_(pair, pair)]
        assert sub.sum(axis=0) == pytest.approx([1.0, 1.0], abs=1e-3)


def test_tet_archive_solved_by_the_project_solver():
    """TetBeam.cdb (SOLID187 given by its corner nodes: promoted to 10-node tetrahedra),
    clamped at x = 0, aluminium: first bending pair within 2 % of Euler-Bernoulli
    (L/h = 10, Timoshenko correction about 0.6 %)."""
    mesh = read_mesh(examples.tetarchivefile)
    assert mesh.kind == 'tet4' and mesh.n_elements == 3913 and not mesh.materials
    alu = Material(7e10, 0.35, 2700.0)
    result = modal_analysis(assemble(mesh, alu), 4, mesh.select_nodes('xmin'))
    length, side = 10.0, 1.0
    eb = (
        1.8751**2
        * np.sqrt(alu.youngs_modulus * side**4 / 12 / (alu.density * side**2 * length**4))
        / (2 * np.pi)
    )
    np.testing.assert_allclose(result.frequencies_hz[:2], eb, rtol=0.02)


# --- bad input ----------------------------------------------------------------------------


def test_non_modal_rst_is_rejected(tmp_path):
    path = static_rst(tmp_path)
    assert analysis_type(path) == 'static'
    with pytest.raises(
        AnsysImportError,
        match=r'static.rst: expected a modal analysis '
        r'\(ANTYPE 2\), found static \(ANTYPE 0\)',
    ):
        read_rst_modes(path)


def test_foreign_files_are_rejected(tmp_path):
    fake = tmp_path / 'fake.rst'
    fake.write_text('hello\n')
    with pytest.raises(AnsysImportError, match='fake.rst: expected an ANSYS result'):
        read_rst_modes(fake)
    with pytest.raises(AnsysImportError, match='missing.full: file not found'):
        full_modes(tmp_path / 'missing.full')


def _twin(*args, cwd):
    return subprocess.run(
        [str(TWIN), 'fe', *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=300
    )


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_cli_import_of_ansys_results(tmp_path):
    run = _twin('import', examples.rstfile, '--json', tmp_path / 'rst.json', cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    rst = json.loads((tmp_path / 'rst.json').read_text())
    np.testing.assert_allclose(rst['frequencies_hz'], RST_FREQ_HZ, rtol=1e-8)
    # Rayleigh from the first two distinct modes (the first pair is repeated).
    assert rst['rayleigh']['omega_rad_s'][1] == pytest.approx(2 * np.pi * 11504.8952)
    run = _twin(
        'import', examples.fullfile, '--modes', '6', '--json', tmp_path / 'f.json', cwd=tmp_path
    )
    assert run.returncode == 0, run.stderr
    full = json.loads((tmp_path / 'f.json').read_text())
    np.testing.assert_allclose(full['frequencies_hz'][:2], 1283.20037, rtol=1e-7)


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_cli_modal_on_the_ansys_mesh(tmp_path):
    full = full_modes(examples.fullfile, 6).to_json()
    cdb = shutil.copy(examples.hexarchivefile, tmp_path / 'HexBeam.cdb')
    run = _twin(
        'modal',
        cdb,
        '--fix',
        'zmin',
        '--material',
        '1.69e7',
        '0.31',
        '4.1408e-4',
        '--modes',
        '6',
        '--json',
        tmp_path / 'm.json',
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    ours = json.loads((tmp_path / 'm.json').read_text())
    assert ours['integration'] == 'reduced' and ours['rigid_body_modes'] == 0
    assert ours['n_elements'] == 40 and ours['solve_s'] > 0
    np.testing.assert_allclose(ours['frequencies_hz'], full['frequencies_hz'], rtol=0.01)
    run = _twin(
        'modal',
        cdb,
        '--free',
        '--material',
        '1.69e7',
        '0.31',
        '4.1408e-4',
        '--json',
        tmp_path / 'free.json',
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    free = json.loads((tmp_path / 'free.json').read_text())
    assert free['rigid_body_modes'] == 6
    np.testing.assert_allclose(free['frequencies_hz'], RST_FREQ_HZ, rtol=0.01)


@pytest.mark.graph  # runs the twin CLI in a subprocess
def test_cli_rejects_a_non_modal_rst_and_writes_nothing(tmp_path):
    path = static_rst(tmp_path)
    out = tmp_path / 'out.json'
    run = _twin('import', path, '--json', out, cwd=tmp_path)
    assert run.returncode == 2
    assert 'static.rst: expected a modal analysis' in run.stderr
    assert 'Traceback' not in run.stderr
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['static.rst']
