"""Solver backends of the solid model: each installed one agrees with SuperLU; the free
system is the upper triangle of the sliced global matrices; a missing backend says what to
install in one line."""

from fe_params import solver_backends
from fe_params.block_pattern import symmetric_from_upper, upper_matvec
from fe_params.mesh import beam_mesh
from fe_params.solid import (
    Material,
    assemble,
    modal_analysis,
    modal_analysis_of_mesh,
    static_analysis,
)
import numpy as np
import pytest
import scipy.sparse as sp

ALU = Material(7.0e10, 0.33, 2700.0)


@pytest.fixture(scope='module')
def beam():
    mesh = beam_mesh(0.5, 0.05, 0.03, target_elements=600)
    return mesh, assemble(mesh, ALU)


@pytest.fixture(scope='module')
def reference(beam):
    mesh, model = beam
    return {
        'clamped': modal_analysis(model, 6, mesh.select_nodes('root'), solver='superlu'),
        'free': modal_analysis(model, 6, None, solver='superlu'),
    }


def _assert_same_shapes(result, ref):
    """Mode shapes equal up to sign (modes of a repeated frequency may mix: skipped)."""
    f = ref.frequencies_hz
    single = np.r_[True, np.diff(f) > 1e-6 * f[1:]] & np.r_[np.diff(f) > 1e-6 * f[:-1], True]
    dots = np.abs(np.einsum('nck,nck->k', result.shapes, ref.shapes))
    norms = np.linalg.norm(result.shapes, axis=(0, 1)) * np.linalg.norm(ref.shapes, axis=(0, 1))
    np.testing.assert_allclose((dots / norms)[single], 1.0, atol=1e-6)


def _installed_or_skip(name):
    if not solver_backends.is_installed(name):
        pytest.skip(f'{name} not installed here ({solver_backends.INSTALL[name]})')


@pytest.mark.parametrize('backend', ['pardiso', 'cholmod'])
@pytest.mark.parametrize('boundary', ['clamped', 'free'])
def test_backend_agrees_with_superlu(beam, reference, backend, boundary):
    _installed_or_skip(backend)
    mesh, model = beam
    fixed = mesh.select_nodes('root') if boundary == 'clamped' else None
    result = modal_analysis(model, 6, fixed, solver=backend)
    ref = reference[boundary]
    assert result.solver == backend
    assert result.rigid_body_modes == ref.rigid_body_modes == (6 if fixed is None else 0)
    np.testing.assert_allclose(result.frequencies_hz, ref.frequencies_hz, rtol=1e-8)
    _assert_same_shapes(result, ref)


@pytest.mark.parametrize('boundary', ['clamped', 'free'])
def test_analysis_begun_beside_the_element_matrices_gives_the_same_modes(beam, boundary):
    """modal_analysis_of_mesh (PARDISO's analysis on a thread, begun before the element
    matrices) gives the modes of assemble + modal_analysis (ARPACK's own random start
    vector differs between the two calls: round-off apart)."""
    _installed_or_skip('pardiso')
    mesh, model = beam
    fixed = mesh.select_nodes('root') if boundary == 'clamped' else None
    ref = modal_analysis(model, 6, fixed, solver='pardiso')
    lines = []
    piped_model, piped = modal_analysis_of_mesh(mesh, ALU, 6, fixed, log=lines.append)
    assert piped.solver == 'pardiso' and piped.timings_s['analysis'] > 0
    assert any('begun before the values' in line for line in lines), lines
    np.testing.assert_array_equal(piped_model.stiffness_blocks, model.stiffness_blocks)
    np.testing.assert_allclose(piped.frequencies_hz, ref.frequencies_hz, rtol=1e-12)
    _assert_same_shapes(piped, ref)


def test_pardiso_analysis_reads_the_pattern_only(beam):
    """A factor analysed from the pattern with zero values solves bit for bit like one
    analysed with the matrix; a factor given the wrong number of values is refused."""
    _installed_or_skip('pardiso')
    mesh, model = beam
    free = model.free_scalar(mesh.select_nodes('root'))
    upper, _m = model.free_system(free)
    structure = model.pattern.upper_layout(free).structure()
    assert not structure.data.any()
    b = np.random.default_rng(1).standard_normal((upper.shape[0], 2))
    direct = solver_backends.factorise('pardiso', upper)
    analysed = solver_backends.factorise(
        'pardiso', upper, analysis=solver_backends.start_analysis('pardiso', structure)
    )
    np.testing.assert_array_equal(analysed.solve(b), direct.solve(b))
    future = solver_backends.start_analysis('pardiso', structure)
    with pytest.raises(solver_backends.BackendError, match='values for an analysed pattern'):
        future.result().factor(upper.data[:-1])


@pytest.mark.parametrize('backend', ['pardiso', 'cholmod'])
def test_backend_static_agrees_with_superlu(beam, backend):
    _installed_or_skip(backend)
    mesh, model = beam
    args = (model, mesh.select_nodes('root'), mesh.select_nodes('tip'), [0.0, 0.0, -50.0])
    ref = static_analysis(*args, solver='superlu')
    ours = static_analysis(*args, solver=backend)
    np.testing.assert_allclose(
        ours.dof_displacement,
        ref.dof_displacement,
        rtol=0,
        atol=1e-9 * np.abs(ref.dof_displacement).max(),
    )


def test_free_system_is_the_upper_triangle_of_the_sliced_matrices(beam):
    mesh, model = beam
    free = model.free_scalar(mesh.select_nodes('root'))
    dofs = (3 * np.flatnonzero(free)[:, None] + np.arange(3)).ravel()
    sigma = -123.0
    upper, m_scalar = model.free_system(free, sigma)
    k_ff = model.stiffness[dofs][:, dofs]
    m_ff = model.mass[dofs][:, dofs]
    expected = sp.triu(k_ff - sigma * m_ff).tocsr()
    assert upper.has_sorted_indices
    assert abs(upper - expected).max() <= 1e-12 * abs(expected).max()
    assert abs(sp.kron(m_scalar, sp.eye(3)) - m_ff).max() <= 1e-15 * abs(m_ff).max()
    x = np.random.default_rng(1).standard_normal((upper.shape[0], 2))
    np.testing.assert_allclose(
        upper_matvec(upper, x),
        symmetric_from_upper(upper) @ x,
        rtol=1e-12,
        atol=1e-12 * abs(upper).max(),
    )
    # K is symmetric and positive semi-definite: the global assembly checks itself.
    assert abs(model.stiffness - model.stiffness.T).max() <= 1e-12 * abs(model.stiffness).max()


def test_missing_backend_names_what_to_install(beam, monkeypatch):
    mesh, model = beam
    monkeypatch.setattr(solver_backends, 'is_installed', lambda name: name == 'superlu')
    with pytest.raises(solver_backends.BackendError) as info:
        modal_analysis(model, 2, mesh.select_nodes('root'), solver='pardiso')
    message = str(info.value)
    assert '\n' not in message
    assert message.startswith(
        'solver pardiso: not installed here; install it with: pip install pypardiso=='
    )
    with pytest.raises(
        solver_backends.BackendError,
        match=r'solver cholmod: .*apt-get install -y libsuitesparse-dev && '
        r'pip install scikit-sparse==0.4.16',
    ):
        solver_backends.require('cholmod')
    lines = []
    result = modal_analysis(model, 2, mesh.select_nodes('root'), log=lines.append)
    assert result.solver == 'superlu'
    pick = [line for line in lines if 'solver auto' in line]
    assert pick and 'superlu' in pick[0] and 'pardiso not installed (pip install' in pick[0]


def test_auto_picks_pardiso_and_refuses_what_does_not_fit(monkeypatch):
    if solver_backends.is_installed('pardiso'):
        lines = []
        assert solver_backends.choose('auto', 10_000, lines.append) == 'pardiso'
        assert lines[0].startswith('[fe] solver auto: pardiso, ~')
    monkeypatch.setattr(solver_backends, 'available_memory_bytes', lambda: 2e9)
    with pytest.raises(
        solver_backends.BackendError,
        match=r'solver auto: 4000000 DOFs need ~\d+.\d GB to factorise, 2.0 GB '
        r'available .*--solver slepc --mpi N --hostfile FILE',
    ):
        solver_backends.choose('auto', 4_000_000)
    # A superlu run far beyond its size is never silent.
    monkeypatch.setattr(solver_backends, 'available_memory_bytes', lambda: 1e12)
    monkeypatch.setattr(solver_backends, 'is_installed', lambda name: name == 'superlu')
    lines = []
    assert solver_backends.choose('auto', 500_000, lines.append) == 'superlu'
    assert any('~30x slower than pardiso' in line for line in lines)


@pytest.mark.parametrize('boundary', ['clamped', 'free'])
def test_slepc_on_two_mpi_ranks_agrees_with_serial(beam, reference, boundary):
    """The distributed path (2 MPI ranks, each assembling its own rows) gives the serial
    frequencies and mode shapes."""
    _installed_or_skip('slepc')
    mesh, model = beam
    fixed = mesh.select_nodes('root') if boundary == 'clamped' else None
    lines = []
    result = modal_analysis(model, 6, fixed, solver='slepc', ranks=2, log=lines.append)
    ref = reference[boundary]
    assert result.solver == 'slepc'
    assert any(line.startswith('[fe] mpi: ') and ' -n 2 ' in line for line in lines)
    assert any('2 ranks' in line for line in lines)
    assert result.rigid_body_modes == ref.rigid_body_modes
    np.testing.assert_allclose(result.frequencies_hz, ref.frequencies_hz, rtol=1e-8)
    if fixed is None:
        assert np.all(np.abs(result.rigid_eigenvalues) < 1e-3 * result.omega_rad_s[0] ** 2)
    _assert_same_shapes(result, ref)


def test_slepc_rejects_hexahedra_in_one_line():
    from ansys.mapdl.reader import examples
    from fe_params.mesh import read_mesh

    _installed_or_skip('slepc')
    hexbeam = read_mesh(examples.hexarchivefile)
    model = assemble(hexbeam, ALU, integration='reduced')
    with pytest.raises(
        ValueError,
        match=r'solver slepc: expected straight 10-node tetrahedra, '
        r'found 20-node serendipity hexahedron \(S2\)',
    ):
        modal_analysis(model, 2, hexbeam.select_nodes('zmin'), solver='slepc')


def test_fe_bench_reports_backend_and_stage_times():
    """``twin bench``'s FE part on a small arm: mesh to frequencies per case, with the
    backend and the four stage times (the 100 000-element case runs in ``twin bench``)."""
    from twin_analysis.bench import _fe_seconds, format_fe_table, machine, run_fe

    fe, notes = run_fe([800], [800])
    assert notes == {}
    for boundary, modes in (('clamped', 6), ('free', 10)):
        (row,) = fe[boundary]
        assert row['n_modes'] == modes and len(row['frequencies_hz']) == modes
        assert row['rigid_body_modes'] == (6 if boundary == 'free' else 0)
        assert set(row['stages_s']) == {'mesh', 'assemble', 'factor', 'iterate'}
        assert sum(row['stages_s'].values()) <= row['total_s'] + 1e-6
        assert 0 < row['analysis_s'] < row['total_s']
        assert row['solver'] in solver_backends.SERIAL and row['peak_rss_gb'] > 0
    assert list(_fe_seconds(fe, 'clamped')) == [str(fe['clamped'][0]['n_elements'])]
    table = format_fe_table(fe, notes, machine())
    assert 'clamped, 6 modes' in table and 'free, 10 modes' in table
    assert f'{fe["free"][0]["solver"]}, ' in table and 'iterate' in table
