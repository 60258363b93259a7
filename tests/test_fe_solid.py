"""The solid model (quadratic tetrahedra, scikit-fem) against beam theory, and bad input.

Reference beam: aluminium cantilever L = 1 m, b = 0.05 m, h = 0.025 m (L/h = 40) bending
about its thin direction z. Euler-Bernoulli: ω_n = (β_n L)² √(EI/(ρAL⁴)),
β_n L = 1.8751, 4.6941, 7.8548; the Timoshenko correction (shear, rotary inertia) at
L/h = 40 is below 0.2, 0.4 and 0.8 % for modes 1-3, so EB is the reference within the
2 % asked. Static tip deflection under an end load P: δ = PL³/(3EI) + PL/(κGA) with
Cowper's κ = 10(1+ν)/(12+11ν) for a rectangle.
"""

from fe_params.mesh import MeshError, SolidMesh, beam_mesh, read_mesh, write_msh
from fe_params.solid import (
    Material,
    SolidModelError,
    assemble,
    bench_modal,
    modal_analysis,
    static_analysis,
)
import numpy as np
import pytest

L, B, H = 1.0, 0.05, 0.025
ALU = Material(7.0e10, 0.33, 2700.0)
EB_ROOTS = np.array([1.87510407, 4.69409113, 7.85475744])
FREE_ROOT = 4.73004074


@pytest.fixture(scope='module')
def beam():
    mesh = beam_mesh(L, B, H, target_elements=3000)
    return mesh, assemble(mesh, ALU)


def _eb(inertia, roots=EB_ROOTS):
    area = B * H
    return (
        roots**2
        * np.sqrt(ALU.youngs_modulus * inertia / (ALU.density * area * L**4))
        / (2 * np.pi)
    )


def _z_bending(result, tol=0.9):
    """Frequencies of the modes whose displacement is mostly along z."""
    phi = result.shapes
    share = (phi[:, 2, :] ** 2).sum(axis=0) / (phi**2).sum(axis=(0, 1))
    return result.frequencies_hz[share > tol]


def test_mass_matrix_integrates_the_volume(beam):
    mesh, model = beam
    assert model.mass_total() == pytest.approx(ALU.density * L * B * H, rel=1e-12)
    assert model.element.startswith('10-node tetrahedron')


def test_assembly_equals_scikit_fem_generic_forms():
    """The batched element matrices equal scikit-fem's asm() of the textbook weak forms
    (linear_elasticity and ρ u·v on ElementVector(ElementTetP2()))."""
    from skfem import Basis, BilinearForm, ElementTetP2, ElementVector, asm
    from skfem.helpers import dot
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    mesh = beam_mesh(0.2, 0.05, 0.03, target_elements=150)
    model = assemble(mesh, ALU)
    vb = Basis(model.skfem_mesh, ElementVector(ElementTetP2()), intorder=4)
    sb = Basis(model.skfem_mesh, ElementTetP2())
    perm = np.empty(vb.N, dtype=np.int64)
    for c in range(3):
        perm[3 * sb.nodal_dofs[0] + c] = vb.nodal_dofs[c]
        perm[3 * sb.edge_dofs[0] + c] = vb.edge_dofs[c]
    k_ref = asm(linear_elasticity(*lame_parameters(ALU.youngs_modulus, ALU.poisson_ratio)), vb)[
        perm
    ][:, perm]

    @BilinearForm
    def mass(u, v, w):
        return ALU.density * dot(u, v)

    m_ref = asm(mass, vb)[perm][:, perm]
    assert abs(model.stiffness - k_ref).max() <= 1e-10 * abs(k_ref).max()
    assert abs(model.mass - m_ref).max() <= 1e-12 * abs(m_ref).max()


def test_cantilever_bending_frequencies_within_2_percent_of_beam_theory(beam):
    mesh, model = beam
    result = modal_analysis(model, 8, mesh.select_nodes('root'))
    assert result.rigid_body_modes == 0
    fz = _z_bending(result)[:3]
    expected = _eb(B * H**3 / 12)
    assert fz.size == 3
    np.testing.assert_allclose(fz, expected, rtol=0.02)
    assert result.n_elements == mesh.n_elements
    assert result.solve_s > 0


def test_cantilever_tip_deflection_within_1_percent(beam):
    mesh, model = beam
    force = -100.0
    result = static_analysis(
        model, mesh.select_nodes('root'), mesh.select_nodes('tip'), [0.0, 0.0, force]
    )
    inertia = B * H**3 / 12
    kappa = 10 * (1 + ALU.poisson_ratio) / (12 + 11 * ALU.poisson_ratio)
    expected = force * L**3 / (3 * ALU.youngs_modulus * inertia) + force * L / (
        kappa * ALU.shear_modulus * B * H
    )
    tip = mesh.select_nodes('tip')
    assert result.load_area == pytest.approx(B * H, rel=1e-10)
    assert result.displacement[tip, 2].mean() == pytest.approx(expected, rel=0.01)
    # Nothing moves at the clamp.
    assert np.abs(result.displacement[mesh.select_nodes('root')]).max() == 0.0


def test_free_beam_reports_six_rigid_body_modes_apart(beam):
    mesh, model = beam
    result = modal_analysis(model, 3, None)
    assert result.rigid_body_modes == 6
    assert np.all(np.abs(result.rigid_eigenvalues) < 1e-3 * result.omega_rad_s[0] ** 2)
    assert result.frequencies_hz.size == 3
    assert result.frequencies_hz[0] == pytest.approx(_eb(B * H**3 / 12, FREE_ROOT), rel=0.02)


def test_gmsh_msh_round_trip(tmp_path, beam):
    mesh, model = beam
    path = tmp_path / 'beam.msh'
    write_msh(mesh, path)
    again = read_mesh(path)
    assert again.kind == 'tet4' and again.n_elements == mesh.n_elements
    np.testing.assert_allclose(again.nodes[again.cells], mesh.nodes[mesh.cells])
    assert again.volume() == pytest.approx(L * B * H, rel=1e-10)


def test_quadratic_tetrahedra_from_a_file_keep_their_midside_nodes():
    """A tet10 mesh (midside nodes at the midpoints) gives the same model as its tet4
    corners promoted to P2."""
    from fe_params.mesh import TET_EDGES

    lin = beam_mesh(0.3, 0.05, 0.05, target_elements=200)
    edges = np.sort(np.concatenate([lin.cells[:, list(e)] for e in TET_EDGES]), axis=1)
    unique, inverse = np.unique(edges, axis=0, return_inverse=True)
    mid = 0.5 * (lin.nodes[unique[:, 0]] + lin.nodes[unique[:, 1]])
    cells10 = np.hstack([lin.cells, lin.n_nodes + inverse.reshape(6, -1).T])
    quad = SolidMesh(np.vstack([lin.nodes, mid]), cells10, 'tet10', source='tet10 beam')
    a = modal_analysis(assemble(lin, ALU), 3, lin.select_nodes('xmin'))
    b = modal_analysis(assemble(quad, ALU), 3, quad.select_nodes('xmin'))
    np.testing.assert_allclose(b.frequencies_hz, a.frequencies_hz, rtol=1e-9)
    assert b.shapes.shape == (quad.n_nodes, 3, 3)


# --- bad input ----------------------------------------------------------------------------


def _one_tet(points):
    return SolidMesh(np.asarray(points, dtype=float), [[0, 1, 2, 3]], 'tet4', source='t.msh')


def test_inverted_and_degenerate_elements_are_rejected():
    good = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]
    _one_tet(good)
    with pytest.raises(
        MeshError,
        match=r't.msh: 1 inverted \(negative Jacobian determinant'
        r'\) element\(s\) of 1, e.g. element\(s\) \[1\]',
    ):
        _one_tet([good[1], good[0], good[2], good[3]])
    with pytest.raises(MeshError, match=r'degenerate \(zero volume\)'):
        _one_tet([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    with pytest.raises(MeshError, match=r'expected shape \(ne, 4\) for tet4'):
        SolidMesh(np.asarray(good, float), [[0, 1, 2]], 'tet4')


def test_inverted_hexahedron_is_rejected():
    cube = np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]],
        dtype=float,
    )
    SolidMesh(cube, [list(range(8))], 'hex8')
    with pytest.raises(MeshError, match='inverted'):
        SolidMesh(cube, [[4, 5, 6, 7, 0, 1, 2, 3]], 'hex8')


@pytest.mark.parametrize(
    'e, nu, rho, match',
    [
        (0.0, 0.3, 2700.0, r'youngs_modulus: expected a finite value > 0, found 0.0'),
        (-7e10, 0.3, 2700.0, 'youngs_modulus: expected a finite value > 0'),
        (7e10, 0.3, 0.0, r'density: expected a finite value > 0, found 0.0'),
        (7e10, 0.5, 2700.0, r'poisson_ratio: expected a finite value in \(-1, 0.5\)'),
        (float('nan'), 0.3, 2700.0, 'youngs_modulus'),
    ],
)
def test_material_rejects_non_physical_values(e, nu, rho, match):
    with pytest.raises(SolidModelError, match=match):
        Material(e, nu, rho)


def test_bad_requests(beam):
    mesh, model = beam
    with pytest.raises(SolidModelError, match='n_modes: expected >= 1'):
        modal_analysis(model, 0, None)
    with pytest.raises(SolidModelError, match='fixed_nodes: expected at least one node'):
        static_analysis(model, [], mesh.select_nodes('tip'), [0, 0, 1.0])
    with pytest.raises(MeshError, match="selection 'nowhere': expected one of"):
        mesh.select_nodes('nowhere')
    with pytest.raises(MeshError, match=r"selection 'x=5': expected at least one node"):
        mesh.select_nodes('x=5')
    with pytest.raises(
        ValueError,
        match="solver: expected one of auto, pardiso, cholmod, superlu, slepc, found 'magic'",
    ):
        modal_analysis(model, 2, None, solver='magic')


def test_missing_or_foreign_mesh_file(tmp_path):
    with pytest.raises(MeshError, match='mesh file not found'):
        read_mesh(tmp_path / 'nope.msh')
    junk = tmp_path / 'junk.msh'
    junk.write_text('not a mesh\n')
    with pytest.raises(MeshError, match='junk.msh: not a readable mesh file'):
        read_mesh(junk)


def test_bench_modal_returns_one_row_per_target():
    rows = bench_modal([600], n_modes=2)
    assert len(rows) == 1
    row = rows[0]
    assert set(row) >= {
        'target_elements',
        'n_elements',
        'n_dofs',
        'solve_s',
        'total_s',
        'frequencies_hz',
    }
    assert 300 < row['n_elements'] < 1200
    assert len(row['frequencies_hz']) == 2 and row['frequencies_hz'][0] > 0
