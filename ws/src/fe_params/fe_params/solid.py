"""Linear-elastic solid model: quadratic elements, static and modal analysis (paper Sec. 3.1).

The open replacement for the paper's ANSYS Mechanical runs. A :class:`SolidMesh`
(:mod:`fe_params.mesh`) is assembled with scikit-fem on **quadratic** elements whatever
the file's order: 10-node tetrahedra (``ElementTetP2``) for tetrahedral meshes, 20-node
serendipity hexahedra (``ElementHexS2``, the element space of ANSYS SOLID186) for
hexahedral ones. Linear tetrahedra/hexahedra from gmsh get their midside nodes at the
edge midpoints; curved 10-node tetrahedra keep their geometry (``MeshTet2``).

Equations, isotropic linear elasticity with Lamé constants
``λ = Eν/((1+ν)(1−2ν))``, ``μ = E/(2(1+ν))``:

* stiffness ``K_ab = ∫ (λ ∇·φ_a ∇·φ_b + 2μ ε(φ_a):ε(φ_b)) dV``;
* consistent mass ``M_ab = ∫ ρ φ_a·φ_b dV``;
* static ``K u = f`` (fixed DOFs removed), modal ``K φ = ω² M φ`` (shift-invert Lanczos,
  ``scipy.sparse.linalg.eigsh``).

Element matrices are formed from scikit-fem's basis gradients and quadrature weights in
batched numpy products (faster than ``asm`` of the generic weak form, same result to
round-off, see ``tests/test_fe_solid.py``) and summed into CSR.

Solvers: ``direct`` factorises ``K − σM`` with SuperLU (robust; memory and time grow
fast beyond ~150 000 DOFs); ``iterative`` solves each shift-invert system with conjugate
gradients preconditioned by a two-level p-multigrid (quadratic → linear elements on the
same mesh, Galerkin coarse matrix factorised with SuperLU, Chebyshev-accelerated
3x3-block-Jacobi smoothing); ``auto`` picks ``direct`` up to 150 000 free DOFs. Stage
timings are reported through an optional ``log`` callable (the CLI prints them to stderr).
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
import time
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fe_params.mesh import MeshError, SolidMesh

DIRECT_MAX_DOFS = 150_000
_HEX_SKFEM_FROM_VTK = [0, 4, 3, 1, 7, 5, 2, 6]
# Modes with ω² below this fraction of |σ| are rigid-body modes (see modal_analysis).
_RIGID_FRACTION = 1e-3
_SHIFT_FRACTION = 1e-7

Log = Callable[[str], None] | None


class SolidModelError(ValueError):
    """Invalid material, boundary condition or analysis request for the solid model."""


@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic material in consistent units (SI: Pa, kg/m³).

    Raises
    ------
    SolidModelError
        ``E <= 0``, ``ρ <= 0``, ``ν`` outside (-1, 0.5), or a value not finite.
    """

    youngs_modulus: float
    poisson_ratio: float
    density: float
    name: str = ''

    def __post_init__(self):
        for label, value, ok, need in (
                ('youngs_modulus', self.youngs_modulus, lambda v: v > 0, '> 0'),
                ('density', self.density, lambda v: v > 0, '> 0'),
                ('poisson_ratio', self.poisson_ratio, lambda v: -1.0 < v < 0.5,
                 'in (-1, 0.5)')):
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise SolidModelError(f'material {label}: expected a number, found '
                                      f'{value!r}') from None
            if not np.isfinite(number) or not ok(number):
                raise SolidModelError(f'material {label}: expected a finite value {need}, '
                                      f'found {value!r}')
            object.__setattr__(self, label, number)

    @classmethod
    def from_params(cls, flat: Mapping[str, Any], prefix: str = 'fe.material.'
                    ) -> 'Material':
        """The material of a structural params file (Table 2: ``fe.material.*``)."""
        try:
            return cls(flat[prefix + 'youngs_modulus_pa'], flat[prefix + 'poisson_ratio'],
                       flat[prefix + 'density_kg_m3'], name='Table 2 aluminium alloy')
        except KeyError as exc:
            raise SolidModelError(f'material: key {exc.args[0]!r}: missing') from None

    @classmethod
    def from_ansys(cls, table: Mapping[str, float], name: str = 'ANSYS') -> 'Material':
        """From an ANSYS material table (``EX``, ``NUXY`` or ``PRXY``, ``DENS``)."""
        nu = table.get('NUXY', table.get('PRXY'))
        missing = [k for k, v in (('EX', table.get('EX')), ('NUXY/PRXY', nu),
                                  ('DENS', table.get('DENS'))) if v is None]
        if missing:
            raise SolidModelError(f'{name}: material: expected EX, NUXY/PRXY and DENS, '
                                  f'missing {missing}')
        return cls(float(table['EX']), float(nu), float(table['DENS']), name=name)

    @property
    def lame(self) -> tuple[float, float]:
        """``(λ, μ)``."""
        e, nu = self.youngs_modulus, self.poisson_ratio
        return e * nu / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))

    @property
    def shear_modulus(self) -> float:
        return self.lame[1]


def _stage(log: Log, timings: dict, name: str, t0: float, detail: str = '') -> float:
    now = time.perf_counter()
    timings[name] = timings.get(name, 0.0) + now - t0
    if log is not None:
        log(f'[fe] {name}: {now - t0:.2f} s{"  " + detail if detail else ""}')
    return now


@dataclass(frozen=True, eq=False)
class SolidModel:
    """An assembled solid: global ``K`` and ``M`` on quadratic elements.

    Global DOF ``3 s + c`` is displacement component ``c`` (x, y, z) of scalar
    scikit-fem DOF ``s`` (a vertex or an edge midpoint).

    Attributes
    ----------
    mesh : SolidMesh
    material : Material
    stiffness, mass : scipy.sparse.csr_matrix, shape (3N, 3N)
    dof_coords : numpy.ndarray, shape (N, 3)
        Location of each scalar DOF.
    node_dof : numpy.ndarray, shape (n_nodes,)
        Scalar DOF of each mesh node.
    vertex_dof, edge_dof, edges : numpy.ndarray
        Scalar DOFs of the skfem vertices, of the edges, and the edges' vertex pairs
        (2, n_edges) — used for boundary selections and the multigrid coarse space.
    vertex_node : numpy.ndarray
        Mesh node of each skfem vertex.
    element : str
        Element used, e.g. ``'10-node tetrahedron (P2)'``.
    timings_s : dict
        Stage timings of the assembly [s].
    """

    mesh: SolidMesh
    material: Material
    stiffness: sp.csr_matrix
    mass: sp.csr_matrix
    dof_coords: np.ndarray
    node_dof: np.ndarray
    vertex_dof: np.ndarray
    edge_dof: np.ndarray
    edges: np.ndarray
    vertex_node: np.ndarray
    element: str
    integration: str
    skfem_mesh: Any = field(repr=False)
    skfem_element: Any = field(repr=False)
    timings_s: dict = field(default_factory=dict)

    @property
    def n_dofs(self) -> int:
        return int(self.stiffness.shape[0])

    @property
    def n_elements(self) -> int:
        return self.mesh.n_elements

    def dofs_of_nodes(self, nodes: np.ndarray) -> np.ndarray:
        """Global DOFs (all 3 components) of the given mesh nodes **and** of the edge
        midpoints between two of them (midside DOFs the file has no node for)."""
        nodes = np.unique(np.asarray(nodes, dtype=np.int64))
        scalar = set(self.node_dof[nodes].tolist())
        selected = np.zeros(self.mesh.n_nodes, dtype=bool)
        selected[nodes] = True
        on_vertex = selected[self.vertex_node]
        both = on_vertex[self.edges[0]] & on_vertex[self.edges[1]]
        scalar.update(self.edge_dof[both].tolist())
        s = np.fromiter(sorted(scalar), dtype=np.int64)
        return (3 * s[:, None] + np.arange(3)).ravel()

    def mass_total(self) -> float:
        """Total mass from the consistent mass matrix (``1ᵀ M_x 1``) [file units]."""
        ones = np.zeros(self.n_dofs)
        ones[0::3] = 1.0
        return float(ones @ (self.mass @ ones))


def _skfem_mesh(mesh: SolidMesh):
    """scikit-fem mesh + scalar quadratic element + skfem vertex -> mesh node map."""
    from skfem import ElementHexS2, ElementTetP2, MeshHex1, MeshTet1

    corners = mesh.corner_cells
    vertex_node = np.unique(corners)
    local = -np.ones(mesh.n_nodes, dtype=np.int64)
    local[vertex_node] = np.arange(vertex_node.size)
    p = np.ascontiguousarray(mesh.nodes[vertex_node].T)
    if mesh.kind.startswith('tet'):
        if mesh.kind == 'tet10' and mesh.midside_offset() > 1e-9:
            import meshio
            from scipy.spatial import cKDTree
            from skfem.io.meshio import from_meshio

            sk = from_meshio(meshio.Mesh(mesh.nodes, [('tetra10', mesh.cells)]))
            _dist, vertex_node = cKDTree(mesh.nodes).query(sk.p.T)
            return sk, ElementTetP2(), vertex_node.astype(np.int64), 'curved'
        t = np.ascontiguousarray(local[corners].T)
        return MeshTet1(p, t), ElementTetP2(), vertex_node, 'straight'
    offset = mesh.midside_offset()
    if offset > 1e-6:
        raise MeshError(f'{mesh.source}: curved 20-node hexahedra (midside offset '
                        f'{offset:.3g} of the edge length): expected straight-sided ones')
    t = np.ascontiguousarray(local[corners][:, _HEX_SKFEM_FROM_VTK].T)
    return MeshHex1(p, t), ElementHexS2(), vertex_node, 'straight'


def _gradients(basis) -> tuple[np.ndarray, np.ndarray]:
    """(ne, nq, nb, 3) basis gradients and (ne, nq) quadrature weights x |det J|."""
    grads = np.stack([basis.basis[a][0].grad for a in range(len(basis.basis))], axis=0)
    return np.ascontiguousarray(np.transpose(grads, (2, 3, 0, 1))), basis.dx


def _assemble_blocks(element_dofs: np.ndarray, n: int, local_fn, chunk: int = 8000
                     ) -> sp.csr_matrix:
    """Sum element matrices (computed in chunks of elements) into a CSR matrix of size n."""
    ne, k = element_dofs.shape
    index = np.int32 if n < 2 ** 31 else np.int64
    rows = np.empty(ne * k * k, dtype=index)
    cols = np.empty(ne * k * k, dtype=index)
    data = np.empty(ne * k * k)
    for start in range(0, ne, chunk):
        gd = element_dofs[start:start + chunk].astype(index)
        m = gd.shape[0]
        span = slice(start * k * k, (start + m) * k * k)
        rows[span] = np.repeat(gd, k, axis=1).ravel()
        cols[span] = np.tile(gd, (1, k)).ravel()
        data[span] = local_fn(slice(start, start + m)).reshape(-1)
    return sp.coo_matrix((data, (rows, cols)), shape=(n, n)).tocsr()


def assemble(mesh: SolidMesh, material: Material, *, integration: str = 'full',
             log: Log = None) -> SolidModel:
    """Assemble stiffness and consistent mass of a solid on quadratic elements.

    Parameters
    ----------
    mesh : SolidMesh
    material : Material
    integration : {'full', 'reduced'}
        Stiffness quadrature of hexahedra: ``'full'`` 3x3x3 Gauss points, ``'reduced'``
        2x2x2 (ANSYS SOLID186's default, KEYOPT(2)=0). Tetrahedra always use the exact
        4-point rule for the stiffness of straight P2 elements.
    log : callable, optional
        Receives one line per stage with its time.

    Returns
    -------
    SolidModel

    Raises
    ------
    SolidModelError
        Unknown ``integration``.
    MeshError
        Curved hexahedra, or a mesh node that does not coincide with a DOF location.
    """
    from scipy.spatial import cKDTree
    from skfem import Basis

    if integration not in ('full', 'reduced'):
        raise SolidModelError(f"integration: expected 'full' or 'reduced', found "
                              f'{integration!r}')
    timings: dict = {}
    t0 = time.perf_counter()
    sk, elem, vertex_node, geometry = _skfem_mesh(mesh)
    is_tet = mesh.kind.startswith('tet')
    curved = geometry == 'curved'
    k_order = (4 if curved else 2) if is_tet else (3 if integration == 'reduced' else 5)
    m_order = (6 if curved else 4) if is_tet else 5
    basis_k = Basis(sk, elem, intorder=k_order)
    basis_m = basis_k if m_order == k_order else Basis(sk, elem, intorder=m_order)
    n_scalar = basis_k.N
    t0 = _stage(log, timings, 'basis', t0, f'{mesh.n_elements} elements, '
                f'{3 * n_scalar} DOFs')
    lam, mu = material.lame
    grads, dx = _gradients(basis_k)
    nb = grads.shape[2]
    sdofs = basis_k.element_dofs.T
    vdofs = (3 * sdofs[:, :, None] + np.arange(3)).reshape(sdofs.shape[0], -1)

    def stiffness_block(sel):
        g = grads[sel]
        gw = g * dx[sel][:, :, None, None]
        ne, nq = g.shape[:2]
        # A[e, a i, b j] = Σ_q w g_a,i g_b,j
        a = np.matmul(gw.reshape(ne, nq, 3 * nb).transpose(0, 2, 1),
                      g.reshape(ne, nq, 3 * nb)).reshape(ne, nb, 3, nb, 3)
        lap = a[:, :, 0, :, 0] + a[:, :, 1, :, 1] + a[:, :, 2, :, 2]
        ke = lam * a
        ke += mu * np.swapaxes(a, 2, 4)
        for i in range(3):
            ke[:, :, i, :, i] += mu * lap
        return ke

    stiffness = _assemble_blocks(vdofs, 3 * n_scalar, stiffness_block)
    t0 = _stage(log, timings, 'stiffness', t0, f'nnz {stiffness.nnz}')
    phi = np.ascontiguousarray(np.transpose(
        np.stack([np.asarray(basis_m.basis[a][0]) for a in range(nb)], axis=0), (1, 2, 0)))
    dxm = basis_m.dx

    def mass_block(sel):
        f = phi[sel]
        return np.matmul((f * dxm[sel][:, :, None]).transpose(0, 2, 1), f) * material.density

    mass_scalar = _assemble_blocks(sdofs, n_scalar, mass_block)
    mass = sp.kron(mass_scalar, sp.eye(3), format='csr')
    t0 = _stage(log, timings, 'mass', t0)
    coords = basis_k.doflocs.T
    tree = cKDTree(coords)
    scale = float(np.linalg.norm(coords.max(axis=0) - coords.min(axis=0)))
    dist, node_dof = tree.query(mesh.nodes)
    if np.any(dist > 1e-8 * scale):
        worst = int(np.argmax(dist))
        raise MeshError(f'{mesh.source}: node {int(mesh.node_ids[worst])} is not at a '
                        f'vertex or edge midpoint of its elements (distance {dist[worst]:.3g})'
                        f'; expected straight-sided elements with midside nodes at midpoints')
    name = ('10-node tetrahedron (P2)' if is_tet else '20-node serendipity hexahedron (S2)')
    return SolidModel(
        mesh=mesh, material=material, stiffness=stiffness, mass=mass, dof_coords=coords,
        node_dof=node_dof.astype(np.int64), vertex_dof=basis_k.nodal_dofs[0],
        edge_dof=basis_k.edge_dofs[0], edges=np.asarray(sk.edges), vertex_node=vertex_node,
        element=name + (', curved' if curved else ''),
        integration='exact' if is_tet else integration, skfem_mesh=sk, skfem_element=elem,
        timings_s=timings)


# --- linear solvers -----------------------------------------------------------------------

class _TwoLevel:
    """p-multigrid preconditioner for an SPD system on the quadratic DOFs ``A``.

    Coarse space: linear elements on the mesh vertices (prolongation ``P``: vertex DOFs
    copy, edge DOFs average their two vertices); coarse matrix ``Pᵀ A P`` factorised with
    SuperLU; smoother: Chebyshev iteration (degree 2) on 3x3-block-Jacobi ``D⁻¹ A``.
    """

    def __init__(self, model: SolidModel, free: np.ndarray, a: sp.csr_matrix, log: Log,
                 timings: dict):
        t0 = time.perf_counter()
        n_scalar = model.dof_coords.shape[0]
        nv = model.vertex_dof.size
        rows = np.concatenate([model.vertex_dof, model.edge_dof, model.edge_dof])
        cols = np.concatenate([np.arange(nv), model.edges[0], model.edges[1]])
        vals = np.concatenate([np.ones(nv), np.full(2 * model.edge_dof.size, 0.5)])
        ps = sp.csr_matrix((vals, (rows, cols)), shape=(n_scalar, nv))
        self.p = sp.kron(ps, sp.eye(3), format='csr')[free]
        keep = np.flatnonzero(np.asarray(abs(self.p).sum(axis=0)).ravel() > 0)
        self.p = self.p[:, keep].tocsr()
        self.pt = self.p.T.tocsr()
        self.a = a
        coarse = (self.pt @ a @ self.p).tocsc()
        self.coarse = spla.splu(coarse, permc_spec='MMD_AT_PLUS_A', diag_pivot_thresh=0.0,
                                options={'SymmetricMode': True})
        t0 = _stage(log, timings, 'coarse factorisation', t0,
                    f'{coarse.shape[0]} DOFs, fill {self.coarse.L.nnz + self.coarse.U.nnz}')
        # 3x3 diagonal blocks of the free DOFs (a node with some DOFs fixed gets a smaller
        # block: use the scalar diagonal there).
        node = free // 3
        coo = a.tocoo()
        same = node[coo.row] == node[coo.col]
        full_nodes, counts = np.unique(node, return_counts=True)
        block_of = -np.ones(int(node.max()) + 1, dtype=np.int64)
        triple = full_nodes[counts == 3]
        block_of[triple] = np.arange(triple.size)
        blocks = np.zeros((triple.size, 3, 3))
        in_block = same & (block_of[node[coo.row]] >= 0)
        blocks[block_of[node[coo.row[in_block]]], free[coo.row[in_block]] % 3,
               free[coo.col[in_block]] % 3] = coo.data[in_block]
        self.block_rows = np.flatnonzero(block_of[node] >= 0)
        order = np.argsort(block_of[node[self.block_rows]] * 3 + free[self.block_rows] % 3,
                           kind='stable')
        self.block_rows = self.block_rows[order]
        self.block_inv = np.linalg.inv(blocks)
        self.scalar_rows = np.flatnonzero(block_of[node] < 0)
        self.scalar_inv = 1.0 / a.diagonal()[self.scalar_rows]
        x = np.random.default_rng(0).standard_normal(a.shape[0])
        lmax = 1.0
        for _ in range(12):
            y = self._jacobi(a @ x)
            lmax = float(np.linalg.norm(y) / np.linalg.norm(x))
            x = y / np.linalg.norm(y)
        self.lmax = 1.1 * lmax
        _stage(log, timings, 'smoother setup', t0)

    def _jacobi(self, r: np.ndarray) -> np.ndarray:
        out = np.empty_like(r)
        rb = r[self.block_rows].reshape(-1, 3, 1)
        out[self.block_rows] = np.matmul(self.block_inv, rb).ravel()
        out[self.scalar_rows] = self.scalar_inv * r[self.scalar_rows]
        return out

    def _chebyshev(self, r: np.ndarray, x: np.ndarray | None, degree: int = 2) -> np.ndarray:
        lo, hi = self.lmax / 30.0, self.lmax
        theta, delta = 0.5 * (hi + lo), 0.5 * (hi - lo)
        sigma = theta / delta
        x = np.zeros_like(r) if x is None else x.copy()
        res = r - self.a @ x if x.any() else r.copy()
        rho = 1.0 / sigma
        d = self._jacobi(res) / theta
        for k in range(degree):
            x += d
            if k == degree - 1:
                break
            res -= self.a @ d
            rho_new = 1.0 / (2.0 * sigma - rho)
            d = rho_new * rho * d + 2.0 * rho_new / delta * self._jacobi(res)
            rho = rho_new
        return x

    def __call__(self, r: np.ndarray) -> np.ndarray:
        x = self._chebyshev(r, None)
        x += self.p @ self.coarse.solve(self.pt @ (r - self.a @ x))
        return self._chebyshev(r, x)


class _Solver:
    """Solves ``A x = b`` for the SPD ``A = K_ff − σ M_ff`` (direct or iterative)."""

    def __init__(self, model: SolidModel, free: np.ndarray, a: sp.csr_matrix, method: str,
                 log: Log, timings: dict, rtol: float = 1e-10):
        self.method = method
        self.log = log
        self.calls = 0
        self.rtol = rtol
        t0 = time.perf_counter()
        if method == 'direct':
            self.lu = spla.splu(a.tocsc(), permc_spec='MMD_AT_PLUS_A', diag_pivot_thresh=0.0,
                                options={'SymmetricMode': True})
            _stage(log, timings, 'factorisation', t0,
                   f'{a.shape[0]} DOFs, fill {self.lu.L.nnz + self.lu.U.nnz}')
        else:
            self.a = a
            pre = _TwoLevel(model, free, a, log, timings)
            self.pre = spla.LinearOperator(a.shape, matvec=pre, dtype=float)

    def __call__(self, b: np.ndarray) -> np.ndarray:
        self.calls += 1
        if self.method == 'direct':
            return self.lu.solve(b)
        t0 = time.perf_counter()
        its = [0]

        def count(_x):
            its[0] += 1

        x, info = spla.cg(self.a, b, rtol=self.rtol, maxiter=500, M=self.pre, callback=count)
        if info != 0:
            raise SolidModelError(f'iterative solve: expected convergence to rtol '
                                  f'{self.rtol:g}, found none after {its[0]} iterations')
        if self.log is not None and (self.calls <= 2 or self.calls % 5 == 0):
            self.log(f'[fe] solve {self.calls}: {its[0]} CG iterations, '
                     f'{time.perf_counter() - t0:.2f} s')
        return x


def _free_dofs(model: SolidModel, fixed_nodes) -> np.ndarray:
    if fixed_nodes is None:
        return np.arange(model.n_dofs)
    fixed = model.dofs_of_nodes(fixed_nodes)
    mask = np.ones(model.n_dofs, dtype=bool)
    mask[fixed] = False
    return np.flatnonzero(mask)


def _choose(method: str, n_free: int) -> str:
    if method not in ('auto', 'direct', 'iterative'):
        raise SolidModelError(f"solver: expected 'auto', 'direct' or 'iterative', found "
                              f'{method!r}')
    if method == 'auto':
        return 'direct' if n_free <= DIRECT_MAX_DOFS else 'iterative'
    return method


# --- modal analysis -------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class ModalResult:
    """Natural frequencies and mode shapes of a solid.

    Attributes
    ----------
    frequencies_hz : numpy.ndarray, shape (n_modes,)
        Elastic modes only, ascending [Hz] (in the units' time base).
    omega_rad_s : numpy.ndarray
        ``2π f``.
    shapes : numpy.ndarray, shape (n_nodes, 3, n_modes)
        Mass-normalised displacements at the mesh nodes.
    rigid_body_modes : int
        Number of (near-)zero modes found and reported apart (6 per free piece).
    rigid_eigenvalues : numpy.ndarray
        Their ``ω²`` (round-off size).
    n_elements, n_dofs, n_free_dofs : int
    solver : str
    solve_s : float
        Wall time of the eigen-solution including factorisation [s].
    timings_s : dict
    """

    frequencies_hz: np.ndarray
    omega_rad_s: np.ndarray
    shapes: np.ndarray
    rigid_body_modes: int
    rigid_eigenvalues: np.ndarray
    n_elements: int
    n_dofs: int
    n_free_dofs: int
    solver: str
    solve_s: float
    timings_s: dict

    def to_json(self) -> dict:
        return {
            'frequencies_hz': [float(f) for f in self.frequencies_hz],
            'n_elements': self.n_elements,
            'n_dofs': self.n_dofs,
            'solve_s': round(self.solve_s, 3),
            'rigid_body_modes': self.rigid_body_modes,
            'solver': self.solver,
            'timings_s': {k: round(v, 3) for k, v in self.timings_s.items()},
        }


def _rigid_body_basis(model: SolidModel, mass: sp.csr_matrix) -> np.ndarray:
    """M-orthonormal rigid-body motions (3 translations, 3 rotations) of each piece."""
    from scipy.sparse.csgraph import connected_components

    t = model.skfem_mesh.t
    nv = model.skfem_mesh.p.shape[1]
    rows = np.repeat(t, t.shape[0], axis=0).ravel()
    cols = np.tile(t, (t.shape[0], 1)).ravel()
    pieces, label_v = connected_components(
        sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(nv, nv)), directed=False)
    label = np.zeros(model.dof_coords.shape[0], dtype=np.int64)
    label[model.vertex_dof] = label_v
    label[model.edge_dof] = label_v[model.edges[0]]
    columns = []
    for piece in range(pieces):
        sel = np.flatnonzero(label == piece)
        x = model.dof_coords[sel] - model.dof_coords[sel].mean(axis=0)
        for c in range(3):
            col = np.zeros((model.dof_coords.shape[0], 3))
            col[sel, c] = 1.0
            columns.append(col.ravel())
        for axis in np.eye(3):
            col = np.zeros((model.dof_coords.shape[0], 3))
            col[sel] = np.cross(axis, x)
            columns.append(col.ravel())
    r = np.column_stack(columns)
    gram = r.T @ (mass @ r)
    chol = np.linalg.cholesky(gram)
    return np.linalg.solve(chol, r.T).T


def modal_analysis(model: SolidModel, n_modes: int = 6, fixed_nodes=None, *,
                   solver: str = 'auto', log: Log = None) -> ModalResult:
    """Lowest natural frequencies and mode shapes, ``K φ = ω² M φ``.

    Shift-invert Lanczos about ``σ = −10⁻⁷ median(diag K / diag M)`` (a negative shift
    well below the lowest elastic mode, so ``K − σM`` is positive definite also for a
    free structure). For a free structure the six rigid-body motions of each connected
    piece are deflated (the operator is M-orthogonally projected onto their complement)
    and counted in ``rigid_body_modes``, never returned as frequencies; any further mode
    with ``ω² < 10⁻³ |σ|`` (a mechanism) is counted there too.

    Parameters
    ----------
    model : SolidModel
    n_modes : int
        Number of elastic modes wanted, >= 1.
    fixed_nodes : array_like of int, optional
        Mesh nodes whose three displacements are zero; ``None`` for a free structure.
    solver : {'auto', 'direct', 'iterative'}
    log : callable, optional

    Returns
    -------
    ModalResult

    Raises
    ------
    SolidModelError
        ``n_modes < 1``, more modes than free DOFs, or an unknown solver.
    """
    if int(n_modes) < 1:
        raise SolidModelError(f'n_modes: expected >= 1, found {n_modes!r}')
    timings: dict = {}
    t_start = t0 = time.perf_counter()
    free = _free_dofs(model, fixed_nodes)
    k = int(n_modes)
    if k >= free.size - 1:
        raise SolidModelError(f'n_modes: expected fewer than {free.size - 1} modes for '
                              f'{free.size} free DOFs, found {n_modes}')
    kff = model.stiffness[free][:, free].tocsr()
    mff = model.mass[free][:, free].tocsr()
    diag_m = mff.diagonal()
    sigma = -_SHIFT_FRACTION * float(np.median(kff.diagonal()[diag_m > 0] /
                                               diag_m[diag_m > 0]))
    a = (kff - sigma * mff).tocsr()
    method = _choose(solver, free.size)
    # A free structure's rigid-body modes are one exactly repeated eigenvalue (0), which
    # Lanczos may not resolve fully: deflate them (M-orthogonal projection) and count them.
    rigid_basis = _rigid_body_basis(model, mff) if fixed_nodes is None else None
    t0 = _stage(log, timings, 'constraints', t0, f'{free.size} free DOFs, solver {method}')
    solve = _Solver(model, free, a, method, log, timings)
    if rigid_basis is None:
        op = spla.LinearOperator(a.shape, matvec=solve, dtype=float)
        v0 = None
    else:
        mr = mff @ rigid_basis

        def project(x):
            return x - rigid_basis @ (mr.T @ x)

        op = spla.LinearOperator(a.shape, matvec=lambda b: project(solve(b)), dtype=float)
        v0 = project(np.random.default_rng(0).standard_normal(a.shape[0]))
    t0 = time.perf_counter()
    lam, vec = spla.eigsh(kff, k=k, M=mff, sigma=sigma, OPinv=op, which='LM', v0=v0,
                          tol=1e-10 if method == 'direct' else 1e-8)
    _stage(log, timings, 'eigensolution', t0, f'{k} modes, {solve.calls} solves')
    order = np.argsort(lam)
    lam, vec = lam[order], vec[:, order]
    # Zero-energy modes that are not rigid motions of a piece (mechanisms) show up here.
    rigid = lam < _RIGID_FRACTION * abs(sigma)
    rigid_lam = lam[rigid]
    if rigid_basis is not None:
        rq = np.einsum('ij,ij->j', rigid_basis, kff @ rigid_basis)
        rigid_lam = np.concatenate([rq, rigid_lam])
    lam_e, vec_e = lam[~rigid], vec[:, ~rigid]
    full = np.zeros((model.n_dofs, lam_e.size))
    full[free] = vec_e
    shapes = full.reshape(-1, 3, lam_e.size)[model.node_dof]
    omega = np.sqrt(np.clip(lam_e, 0.0, None))
    solve_s = time.perf_counter() - t_start
    return ModalResult(
        frequencies_hz=omega / (2 * np.pi), omega_rad_s=omega, shapes=shapes,
        rigid_body_modes=int(rigid_lam.size), rigid_eigenvalues=rigid_lam,
        n_elements=model.n_elements, n_dofs=model.n_dofs, n_free_dofs=int(free.size),
        solver=method, solve_s=solve_s, timings_s={**model.timings_s, **timings})


# --- static analysis ------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class StaticResult:
    """Displacements of a static solution.

    Attributes
    ----------
    displacement : numpy.ndarray, shape (n_nodes, 3)
        At the mesh nodes.
    dof_displacement : numpy.ndarray, shape (N, 3)
        At every scalar DOF (includes edge midpoints a linear mesh has no node for).
    load_area : float
        Area the traction was spread over.
    solve_s : float
    """

    displacement: np.ndarray
    dof_displacement: np.ndarray
    load_area: float
    solve_s: float


def surface_traction_load(model: SolidModel, nodes, total_force) -> tuple[np.ndarray, float]:
    """Consistent load vector of a uniform traction over the boundary faces whose nodes
    all belong to ``nodes``, scaled so the traction sums to ``total_force``.

    ``f_{3s+c} = F_c ∫_Γ φ_s dA / A``.

    Raises
    ------
    SolidModelError
        No boundary face lies in the selection, or ``total_force`` is not 3 finite values.
    """
    from skfem import FacetBasis, LinearForm

    force = np.asarray(total_force, dtype=float).reshape(-1)
    if force.size != 3 or not np.all(np.isfinite(force)):
        raise SolidModelError(f'total_force: expected 3 finite values, found {total_force!r}')
    sk = model.skfem_mesh
    selected = np.zeros(model.mesh.n_nodes, dtype=bool)
    selected[np.asarray(nodes, dtype=np.int64)] = True
    on_vertex = selected[model.vertex_node]
    boundary = sk.boundary_facets()
    facets = boundary[np.all(on_vertex[sk.facets[:, boundary]], axis=0)]
    if facets.size == 0:
        raise SolidModelError(f'{model.mesh.source}: load selection: expected boundary '
                              f'faces with all nodes selected, found none')
    fb = FacetBasis(sk, model.skfem_element, facets=facets, intorder=4)

    @LinearForm
    def unit(v, w):
        return v

    weights = unit.assemble(fb)
    area = float(weights.sum())
    f = np.zeros(model.n_dofs)
    for c in range(3):
        f[c::3] = force[c] * weights / area
    return f, area


def static_analysis(model: SolidModel, fixed_nodes, load_nodes, total_force, *,
                    solver: str = 'auto', log: Log = None) -> StaticResult:
    """Static displacement under a uniform traction: ``K_ff u_f = f_f`` (27)'s FE step.

    Parameters
    ----------
    model : SolidModel
    fixed_nodes : array_like of int
        Clamped mesh nodes (all three displacements zero); must not be empty.
    load_nodes : array_like of int
        Nodes of the loaded boundary faces.
    total_force : array_like, shape (3,)
        Resultant force of the traction (file units).

    Returns
    -------
    StaticResult

    Raises
    ------
    SolidModelError
        No fixed node, or an invalid load.
    """
    if fixed_nodes is None or len(fixed_nodes) == 0:
        raise SolidModelError('static_analysis: fixed_nodes: expected at least one node, '
                              'found none (a free structure has no static solution)')
    timings: dict = {}
    t0 = time.perf_counter()
    f, area = surface_traction_load(model, load_nodes, total_force)
    free = _free_dofs(model, fixed_nodes)
    a = model.stiffness[free][:, free].tocsr()
    solve = _Solver(model, free, a, _choose(solver, free.size), log, timings)
    u = np.zeros(model.n_dofs)
    u[free] = solve(f[free])
    u3 = u.reshape(-1, 3)
    _stage(log, timings, 'static solve', t0)
    return StaticResult(displacement=u3[model.node_dof], dof_displacement=u3,
                        load_area=area, solve_s=time.perf_counter() - t0)


# --- benchmark ------------------------------------------------------------------------

def bench_modal(n_elements_targets=(10_000, 30_000, 100_000), n_modes: int = 6, *,
                solver: str = 'auto', log: Log = None) -> list[dict]:
    """Time mesh generation, assembly and modal solution of the parametric arm.

    For each target, the arm solid (:func:`fe_params.mesh.arm_mesh`, Table 1 links,
    Table 2 aluminium) is meshed with about that many tetrahedra, promoted to 10-node
    elements, clamped at the base and solved for ``n_modes`` modes. Called by
    ``twin bench``; a 100 000-element case takes minutes on 2 cores.

    Returns
    -------
    list of dict
        Per target: ``target_elements``, ``n_elements``, ``n_dofs``, ``mesh_s``,
        ``assemble_s``, ``solve_s``, ``total_s``, ``solver``, ``frequencies_hz``.
    """
    from twin_common.params_file import read_node_params
    from twin_description.structure import StructuralParams, package_config

    from fe_params.mesh import ArmGeometry, arm_mesh

    path = package_config('paper_as_printed')
    structure = StructuralParams.from_files(path)
    material = Material.from_params(read_node_params([path], 'fe'))
    geometry = ArmGeometry.from_links(structure.link_length_m, structure.link_mass_kg,
                                      material.density)
    rows = []
    for target in n_elements_targets:
        t0 = time.perf_counter()
        mesh = arm_mesh(geometry, int(target))
        t1 = time.perf_counter()
        if log is not None:
            log(f'[fe] bench: mesh {mesh.n_elements} elements in {t1 - t0:.1f} s')
        model = assemble(mesh, material, log=log)
        t2 = time.perf_counter()
        result = modal_analysis(model, n_modes, mesh.select_nodes('base'), solver=solver,
                                log=log)
        t3 = time.perf_counter()
        rows.append({'target_elements': int(target), 'n_elements': mesh.n_elements,
                     'n_dofs': model.n_dofs, 'mesh_s': t1 - t0, 'assemble_s': t2 - t1,
                     'solve_s': t3 - t2, 'total_s': t3 - t0, 'solver': result.solver,
                     'frequencies_hz': [float(f) for f in result.frequencies_hz]})
    return rows
