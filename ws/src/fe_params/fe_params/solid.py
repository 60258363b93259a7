"""Linear-elastic solid model: quadratic elements, static and modal analysis (paper Sec. 3.1).

The open replacement for the paper's ANSYS Mechanical runs. A :class:`SolidMesh`
(:mod:`fe_params.mesh`) is assembled on **quadratic** elements whatever the file's order:
10-node tetrahedra (P2) for tetrahedral meshes, 20-node serendipity hexahedra
(``ElementHexS2``, the element space of ANSYS SOLID186) for hexahedral ones. Linear
tetrahedra/hexahedra from gmsh get their midside nodes at the edge midpoints; curved
10-node tetrahedra keep their geometry (``MeshTet2``). scikit-fem numbers the DOFs.

Equations, isotropic linear elasticity with Lamé constants
``λ = Eν/((1+ν)(1−2ν))``, ``μ = E/(2(1+ν))``:

* stiffness ``K_ab = ∫ (λ ∇·φ_a ∇·φ_b + 2μ ε(φ_a):ε(φ_b)) dV``;
* consistent mass ``M_ab = ∫ ρ φ_a·φ_b dV``;
* static ``K u = f`` (fixed DOFs removed), modal ``K φ = ω² M φ`` (shift-invert Lanczos,
  ``scipy.sparse.linalg.eigsh``, or SLEPc under MPI).

Element matrices come from batched kernels (:mod:`fe_params.fe_kernels`; straight P2
tetrahedra in closed form, other elements from scikit-fem's basis gradients) and are
summed into a sparsity pattern built once per mesh (:mod:`fe_params.block_pattern`),
whose upper triangle over the free DOFs is what the factorisations read. Solver backends
(PARDISO, CHOLMOD, SuperLU, SLEPc): :mod:`fe_params.solver_backends`. Stage timings
(mesh, assemble, factor, iterate) go to an optional ``log`` callable (the CLI prints them
to stderr).
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
import os
import resource
import time
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fe_params import fe_kernels, solver_backends
from fe_params.block_pattern import BlockPattern, symmetric_from_upper
from fe_params.mesh import MeshError, SolidMesh

_HEX_SKFEM_FROM_VTK = [0, 4, 3, 1, 7, 5, 2, 6]
# Modes with ω² below this fraction of |σ| are rigid-body modes (see modal_analysis).
_RIGID_FRACTION = 1e-3
_SHIFT_FRACTION = 1e-7
_CHUNK = 16000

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
            ('poisson_ratio', self.poisson_ratio, lambda v: -1.0 < v < 0.5, 'in (-1, 0.5)'),
        ):
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise SolidModelError(
                    f'material {label}: expected a number, found {value!r}'
                ) from None
            if not np.isfinite(number) or not ok(number):
                raise SolidModelError(
                    f'material {label}: expected a finite value {need}, found {value!r}'
                )
            object.__setattr__(self, label, number)

    @classmethod
    def from_params(cls, flat: Mapping[str, Any], prefix: str = 'fe.material.') -> 'Material':
        """The material of a structural params file (Table 2: ``fe.material.*``)."""
        try:
            return cls(
                flat[prefix + 'youngs_modulus_pa'],
                flat[prefix + 'poisson_ratio'],
                flat[prefix + 'density_kg_m3'],
                name='Table 2 aluminium alloy',
            )
        except KeyError as exc:
            raise SolidModelError(f'material: key {exc.args[0]!r}: missing') from None

    @classmethod
    def from_ansys(cls, table: Mapping[str, float], name: str = 'ANSYS') -> 'Material':
        """From an ANSYS material table (``EX``, ``NUXY`` or ``PRXY``, ``DENS``)."""
        nu = table.get('NUXY', table.get('PRXY'))
        missing = [
            k
            for k, v in (('EX', table.get('EX')), ('NUXY/PRXY', nu), ('DENS', table.get('DENS')))
            if v is None
        ]
        if missing:
            raise SolidModelError(
                f'{name}: material: expected EX, NUXY/PRXY and DENS, missing {missing}'
            )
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
    """An assembled solid: ``K`` and ``M`` on quadratic elements, stored by slots.

    Global DOF ``3 s + c`` is displacement component ``c`` (x, y, z) of scalar
    scikit-fem DOF ``s`` (a vertex or an edge midpoint). ``K`` is kept as one 3x3 block
    per slot of the upper-triangle pattern (:class:`fe_params.block_pattern.BlockPattern`),
    ``M = m ⊗ I₃`` as one scalar per slot; :meth:`free_system` writes the free DOFs'
    matrices from them, :attr:`stiffness` / :attr:`mass` the full global ones (built on
    first use, for comparisons and small models).

    Attributes
    ----------
    mesh : SolidMesh
    material : Material
    pattern : BlockPattern
    stiffness_blocks : numpy.ndarray, shape (n_slots, 3, 3)
    mass_slots : numpy.ndarray, shape (n_slots,)
    dof_coords : numpy.ndarray, shape (N, 3)
        Location of each scalar DOF.
    node_dof : numpy.ndarray, shape (n_nodes,)
        Scalar DOF of each mesh node.
    vertex_dof, edge_dof, edges : numpy.ndarray
        Scalar DOFs of the skfem vertices, of the edges, and the edges' vertex pairs
        (2, n_edges) — used for boundary selections.
    vertex_node : numpy.ndarray
        Mesh node of each skfem vertex.
    element : str
        Element used, e.g. ``'10-node tetrahedron (P2)'``.
    element_dofs : numpy.ndarray, shape (ne, nb)
        Scalar DOFs of each element (scikit-fem's local order).
    timings_s : dict
        Stage timings of the assembly [s].
    """

    mesh: SolidMesh
    material: Material
    pattern: BlockPattern = field(repr=False)
    stiffness_blocks: np.ndarray = field(repr=False)
    mass_slots: np.ndarray = field(repr=False)
    dof_coords: np.ndarray
    node_dof: np.ndarray
    vertex_dof: np.ndarray
    edge_dof: np.ndarray
    edges: np.ndarray
    vertex_node: np.ndarray
    element: str
    integration: str
    element_dofs: np.ndarray = field(repr=False)
    skfem_mesh: Any = field(repr=False)
    skfem_element: Any = field(repr=False)
    timings_s: dict = field(default_factory=dict)

    @property
    def n_dofs(self) -> int:
        return 3 * int(self.dof_coords.shape[0])

    @property
    def n_elements(self) -> int:
        return self.mesh.n_elements

    @cached_property
    def stiffness(self) -> sp.csr_matrix:
        """Full global ``K`` (3N, 3N), built on first use."""
        return symmetric_from_upper(self.pattern.upper_csr(self.stiffness_blocks))

    @cached_property
    def mass(self) -> sp.csr_matrix:
        """Full global ``M = m ⊗ I₃`` (3N, 3N), built on first use."""
        return sp.kron(self.pattern.scalar_csr(self.mass_slots), sp.eye(3), format='csr')

    @cached_property
    def _node_dofs(self) -> '_NodeDofs':
        return _NodeDofs(
            self.mesh.n_nodes,
            self.dof_coords.shape[0],
            self.vertex_node,
            self.edges,
            self.node_dof,
            self.edge_dof,
        )

    def dofs_of_nodes(self, nodes: np.ndarray) -> np.ndarray:
        """Global DOFs (all 3 components) of the given mesh nodes **and** of the edge
        midpoints between two of them (midside DOFs the file has no node for)."""
        s = self.scalar_dofs_of_nodes(nodes)
        return (3 * s[:, None] + np.arange(3)).ravel()

    def scalar_dofs_of_nodes(self, nodes: np.ndarray) -> np.ndarray:
        """Scalar DOFs of the given mesh nodes and of the edge midpoints between them."""
        return self._node_dofs.scalar_dofs(nodes)

    def free_scalar(self, fixed_nodes) -> np.ndarray:
        """Boolean mask of the free scalar DOFs when ``fixed_nodes`` are clamped."""
        return self._node_dofs.free_scalar(fixed_nodes)

    def free_system(
        self, free: np.ndarray, shift: float = 0.0
    ) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """``(upper triangle of K_ff − shift·M_ff, scalar m_ff)`` of the free DOFs.

        Free DOF ``3 f + c`` is component ``c`` of the ``f``-th free scalar DOF; the
        3-component mass is ``m_ff ⊗ I₃``.
        """
        blocks = self.stiffness_blocks
        if shift != 0.0:
            blocks = blocks - shift * self.mass_slots[:, None, None] * np.eye(3)
        return (
            self.pattern.upper_csr(blocks, free),
            self.pattern.scalar_csr(self.mass_slots, free),
        )

    def mass_total(self) -> float:
        """Total mass from the consistent mass matrix (``1ᵀ m 1``) [file units]."""
        diagonal = self.pattern.rows == self.pattern.cols
        return float(2.0 * self.mass_slots.sum() - self.mass_slots[diagonal].sum())


@dataclass(frozen=True)
class _NodeDofs:
    """Mesh nodes to scalar DOFs: the vertices' and the midpoints' of edges between two."""

    n_nodes: int
    n_scalar: int
    vertex_node: np.ndarray
    edges: np.ndarray
    node_dof: np.ndarray
    edge_dof: np.ndarray

    def scalar_dofs(self, nodes) -> np.ndarray:
        nodes = np.unique(np.asarray(nodes, dtype=np.int64))
        selected = np.zeros(self.n_nodes, dtype=bool)
        selected[nodes] = True
        on_vertex = selected[self.vertex_node]
        both = on_vertex[self.edges[0]] & on_vertex[self.edges[1]]
        return np.union1d(self.node_dof[nodes], self.edge_dof[both])

    def free_scalar(self, fixed_nodes) -> np.ndarray:
        free = np.ones(self.n_scalar, dtype=bool)
        if fixed_nodes is not None:
            free[self.scalar_dofs(fixed_nodes)] = False
        return free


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
        raise MeshError(
            f'{mesh.source}: curved 20-node hexahedra (midside offset '
            f'{offset:.3g} of the edge length): expected straight-sided ones'
        )
    t = np.ascontiguousarray(local[corners][:, _HEX_SKFEM_FROM_VTK].T)
    return MeshHex1(p, t), ElementHexS2(), vertex_node, 'straight'


def _basis_arrays(basis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ne, nq, nb, 3) gradients, (ne, nq, nb) values and (ne, nq) weights x |det J|."""
    nb = len(basis.basis)
    grads = np.stack([basis.basis[a][0].grad for a in range(nb)], axis=0)
    values = np.stack([np.asarray(basis.basis[a][0]) for a in range(nb)], axis=0)
    return (
        np.ascontiguousarray(np.transpose(grads, (2, 3, 0, 1))),
        np.ascontiguousarray(np.transpose(values, (1, 2, 0))),
        basis.dx,
    )


def assemble(
    mesh: SolidMesh,
    material: Material,
    *,
    integration: str = 'full',
    log: Log = None,
    on_pattern: Callable[[BlockPattern, Callable[[Any], np.ndarray]], None] | None = None,
) -> SolidModel:
    """Assemble stiffness and consistent mass of a solid on quadratic elements.

    Straight P2 tetrahedra use the closed-form kernels of :mod:`fe_params.fe_kernels`
    (exact); hexahedra and curved tetrahedra scikit-fem's basis on Gauss points. Both are
    summed slot by slot into a pattern built once (:mod:`fe_params.block_pattern`).

    Parameters
    ----------
    mesh : SolidMesh
    material : Material
    integration : {'full', 'reduced'}
        Stiffness quadrature of hexahedra: ``'full'`` 3x3x3 Gauss points, ``'reduced'``
        2x2x2 (ANSYS SOLID186's default, KEYOPT(2)=0). Tetrahedra are always integrated
        exactly (straight P2 stiffness with the 4-point rule).
    log : callable, optional
        Receives one line per stage with its time.
    on_pattern : callable, optional
        Called as ``on_pattern(pattern, free_scalar)`` once the sparsity pattern and the
        node-to-DOF map are known, before the element matrices (``free_scalar(fixed_nodes)``
        is :meth:`SolidModel.free_scalar`): :func:`modal_analysis_of_mesh` starts the
        solver's ordering there.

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
    from skfem.assembly import Dofs

    if integration not in ('full', 'reduced'):
        raise SolidModelError(f"integration: expected 'full' or 'reduced', found {integration!r}")
    timings: dict = {}
    t_start = t0 = time.perf_counter()
    sk, elem, vertex_node, geometry = _skfem_mesh(mesh)
    is_tet = mesh.kind.startswith('tet')
    straight_tet = is_tet and geometry != 'curved'
    dofs = Dofs(sk, elem)
    sdofs = np.ascontiguousarray(dofs.element_dofs.T)
    n_scalar = int(dofs.N)
    pattern = BlockPattern(sdofs, n_scalar)
    vertex_dof, edge_dof = dofs.nodal_dofs[0], dofs.edge_dofs[0]
    if straight_tet:
        p = np.ascontiguousarray(sk.p.T)
        coords = np.empty((n_scalar, 3))
        coords[vertex_dof] = p
        coords[edge_dof] = 0.5 * (p[sk.edges[0]] + p[sk.edges[1]])
    else:
        k_order = 4 if is_tet else (3 if integration == 'reduced' else 5)
        basis_k = Basis(sk, elem, intorder=k_order)
        coords = basis_k.doflocs.T
    tree = cKDTree(coords)
    scale = float(np.linalg.norm(coords.max(axis=0) - coords.min(axis=0)))
    dist, node_dof = tree.query(mesh.nodes)
    if np.any(dist > 1e-8 * scale):
        worst = int(np.argmax(dist))
        raise MeshError(
            f'{mesh.source}: node {int(mesh.node_ids[worst])} is not at a '
            f'vertex or edge midpoint of its elements (distance {dist[worst]:.3g})'
            f'; expected straight-sided elements with midside nodes at midpoints'
        )
    node_dof = node_dof.astype(np.int64)
    t0 = _stage(
        log,
        timings,
        'pattern',
        t0,
        f'{mesh.n_elements} elements, {3 * n_scalar} DOFs, {pattern.n_slots} slots',
    )
    if on_pattern is not None:
        node_dofs = _NodeDofs(mesh.n_nodes, n_scalar, vertex_node, sk.edges, node_dof, edge_dof)
        on_pattern(pattern, node_dofs.free_scalar)
        t0 = time.perf_counter()
    lam, mu = material.lame
    if straight_tet:
        t = np.ascontiguousarray(sk.t.T)
        both = np.zeros((pattern.n_slots, 10))  # 9 stiffness components, then mass
        for start in range(0, mesh.n_elements, _CHUNK):
            ke, volume = fe_kernels.tet_p2_stiffness_pairs(p[t[start : start + _CHUNK]], lam, mu)
            values = np.empty((ke.shape[0], 100, 10))
            values[:, :, :9] = ke.transpose(0, 2, 1)
            values[:, :, 9] = fe_kernels.tet_p2_mass_blocks(volume, material.density).reshape(
                -1, 100
            )
            pattern.add(both, start, values)
        k_blocks = both[:, :9].reshape(-1, 3, 3).copy()
        m_slots = both[:, 9].copy()
        del both
    else:
        k_blocks = np.zeros((pattern.n_slots, 3, 3))
        m_slots = np.zeros(pattern.n_slots)
        basis_m = Basis(sk, elem, intorder=6 if is_tet else 5)
        grads, _values, dx = _basis_arrays(basis_k)
        _g, values, dxm = _basis_arrays(basis_m)
        for start in range(0, mesh.n_elements, _CHUNK):
            sel = slice(start, start + _CHUNK)
            ke = fe_kernels.stiffness_blocks(grads[sel], dx[sel], lam, mu)
            pattern.add(k_blocks, start, ke.transpose(0, 1, 3, 2, 4))
            pattern.add(
                m_slots, start, fe_kernels.mass_blocks(values[sel], dxm[sel], material.density)
            )
    t0 = _stage(log, timings, 'element matrices', t0)
    timings['assemble'] = time.perf_counter() - t_start
    name = '10-node tetrahedron (P2)' if is_tet else '20-node serendipity hexahedron (S2)'
    return SolidModel(
        mesh=mesh,
        material=material,
        pattern=pattern,
        stiffness_blocks=k_blocks,
        mass_slots=m_slots,
        dof_coords=coords,
        node_dof=node_dof,
        vertex_dof=vertex_dof,
        edge_dof=edge_dof,
        edges=np.asarray(sk.edges),
        vertex_node=vertex_node,
        element=name + ('' if straight_tet or not is_tet else ', curved'),
        integration='exact' if is_tet else integration,
        element_dofs=sdofs,
        skfem_mesh=sk,
        skfem_element=elem,
        timings_s=timings,
    )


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


def rigid_body_motions(model: SolidModel) -> np.ndarray:
    """Rigid-body motions of each connected piece (3 translations, 3 rotations about its
    centroid), columns of shape (3N,), not normalised."""
    from scipy.sparse.csgraph import connected_components

    pieces, label = connected_components(
        model.pattern.scalar_csr(np.ones(model.pattern.n_slots)), directed=False
    )
    columns = []
    n = model.dof_coords.shape[0]
    for piece in range(pieces):
        sel = np.flatnonzero(label == piece)
        x = model.dof_coords[sel] - model.dof_coords[sel].mean(axis=0)
        for c in range(3):
            col = np.zeros((n, 3))
            col[sel, c] = 1.0
            columns.append(col.ravel())
        for axis in np.eye(3):
            col = np.zeros((n, 3))
            col[sel] = np.cross(axis, x)
            columns.append(col.ravel())
    return np.column_stack(columns)


def _mass_matvec(m_scalar: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
    """``(m ⊗ I₃) x`` for x of shape (3n,) or (3n, k)."""
    k = 1 if x.ndim == 1 else x.shape[1]
    y = m_scalar @ x.reshape(m_scalar.shape[0], 3 * k)
    return y.reshape(x.shape)


def _m_orthonormal(r: np.ndarray, m_scalar: sp.csr_matrix) -> np.ndarray:
    gram = r.T @ _mass_matvec(m_scalar, r)
    return np.linalg.solve(np.linalg.cholesky(gram), r.T).T


def _check_n_modes(n_modes) -> None:
    if int(n_modes) < 1:
        raise SolidModelError(f'n_modes: expected >= 1, found {n_modes!r}')


def _shift(model: SolidModel, free: np.ndarray) -> float:
    """``σ = −10⁻⁷ median(diag K / diag M)`` over the free DOFs."""
    pattern = model.pattern
    diagonal = (pattern.rows == pattern.cols) & free[pattern.rows]
    k_diag = np.einsum('sii->si', model.stiffness_blocks[diagonal])
    m_diag = model.mass_slots[diagonal][:, None]
    ratio = (k_diag / m_diag)[np.broadcast_to(m_diag > 0, k_diag.shape)]
    return -_SHIFT_FRACTION * float(np.median(ratio))


def modal_analysis(
    model: SolidModel,
    n_modes: int = 6,
    fixed_nodes=None,
    *,
    solver: str = 'auto',
    ranks: int = 1,
    hostfile=None,
    log: Log = None,
    analysis=None,
) -> ModalResult:
    """Lowest natural frequencies and mode shapes, ``K φ = ω² M φ``.

    Shift-invert Lanczos about ``σ = −10⁻⁷ median(diag K / diag M)`` (a negative shift
    well below the lowest elastic mode, so ``K − σM`` is positive definite also for a
    free structure): ``eigsh`` on ``(K − σM)⁻¹ M`` with one factorisation of
    ``K − σM`` (serial backends), or SLEPc's Krylov–Schur with MUMPS under MPI
    (``solver='slepc'``). For a free structure the six rigid-body motions of each
    connected piece are deflated (the operator is M-orthogonally projected onto their
    complement) and counted in ``rigid_body_modes``, never returned as frequencies; any
    further mode with ``ω² < 10⁻³ |σ|`` (a mechanism) is counted there too.

    Parameters
    ----------
    model : SolidModel
    n_modes : int
        Number of elastic modes wanted, >= 1.
    fixed_nodes : array_like of int, optional
        Mesh nodes whose three displacements are zero; ``None`` for a free structure.
    solver : {'auto', 'pardiso', 'cholmod', 'superlu', 'slepc'}
        Backend (:mod:`fe_params.solver_backends`); ``auto`` logs its pick.
    ranks : int
        MPI ranks of the ``slepc`` backend.
    hostfile : path, optional
        MPI hostfile of the ``slepc`` backend (ranks on other machines).
    log : callable, optional
    analysis : concurrent.futures.Future, optional
        :func:`fe_params.solver_backends.start_analysis` of the free system's pattern
        with the backend ``solver`` names (:func:`modal_analysis_of_mesh` starts it).

    Returns
    -------
    ModalResult

    Raises
    ------
    SolidModelError
        ``n_modes < 1``, more modes than free DOFs.
    fe_params.solver_backends.BackendError
        Unknown or missing backend, or a model too large for the memory here.
    """
    _check_n_modes(n_modes)
    timings: dict = {}
    t_start = t0 = time.perf_counter()
    free = model.free_scalar(fixed_nodes)
    n_free = 3 * int(free.sum())
    k = int(n_modes)
    if k >= n_free - 1:
        raise SolidModelError(
            f'n_modes: expected fewer than {n_free - 1} modes for '
            f'{n_free} free DOFs, found {n_modes}'
        )
    backend = solver_backends.choose(solver, n_free, log)
    sigma = _shift(model, free)
    deflate = fixed_nodes is None
    rigid = None
    if backend == 'slepc':
        from fe_params import slepc_modal

        lam, vec, n_rigid_deflated, stage_times = slepc_modal.solve(
            model, free, k, sigma, deflate=deflate, ranks=ranks, hostfile=hostfile, log=log
        )
        timings.update(stage_times)
        rq = np.zeros(0)
        if n_rigid_deflated:
            from fe_params.block_pattern import upper_matvec

            k_upper, m_scalar = model.free_system(free)
            motions = _m_orthonormal(rigid_body_motions(model), m_scalar)
            rq = np.einsum('ij,ij->j', motions, upper_matvec(k_upper, motions))
    else:
        a_upper, m_scalar = model.free_system(free, sigma)
        t0 = _stage(log, timings, 'system', t0, f'{n_free} free DOFs, nnz {a_upper.nnz} (upper)')
        if deflate:
            # A free structure's rigid-body modes are one exactly repeated eigenvalue (0),
            # which Lanczos may not resolve fully: deflate them and count them.
            rigid = _m_orthonormal(rigid_body_motions(model), m_scalar)
        fact = solver_backends.factorise(backend, a_upper, log, timings, analysis)
        t0 = time.perf_counter()
        if not deflate:
            solve = fact.solve
            v0 = None
        else:
            mr = _mass_matvec(m_scalar, rigid)

            def solve(b):
                x = fact.solve(b)
                return x - rigid @ (mr.T @ x)

            v0 = solve(np.random.default_rng(0).standard_normal(n_free))
        shape = (n_free, n_free)
        op = spla.LinearOperator(shape, matvec=solve, dtype=float)
        m_op = spla.LinearOperator(shape, matvec=lambda x: _mass_matvec(m_scalar, x), dtype=float)
        a_op = spla.LinearOperator(shape, matvec=_unused, dtype=float)
        lam, vec = spla.eigsh(
            a_op, k=k, M=m_op, sigma=sigma, OPinv=op, which='LM', v0=v0, tol=1e-10
        )
        _stage(log, timings, 'iterate', t0, f'{k} modes, {fact.calls} solves')
        fact.close()
        rigid_lam = np.zeros(0)
        rq = np.zeros(0)
        if deflate:
            # Rayleigh quotients of the deflated motions: ω² = rᵀ K r = rᵀ (A + σM) r.
            from fe_params.block_pattern import upper_matvec

            rq = np.einsum('ij,ij->j', rigid, upper_matvec(a_upper, rigid)) + sigma * np.einsum(
                'ij,ij->j', rigid, _mass_matvec(m_scalar, rigid)
            )
    order = np.argsort(lam)
    lam, vec = lam[order], vec[:, order]
    # Zero-energy modes that are not rigid motions of a piece (mechanisms) show up here.
    zero = lam < _RIGID_FRACTION * abs(sigma)
    rigid_lam = np.concatenate([rq, lam[zero]])
    lam_e, vec_e = lam[~zero], vec[:, ~zero]
    full = np.zeros((model.dof_coords.shape[0], 3, lam_e.size))
    full[free] = vec_e.reshape(-1, 3, lam_e.size)
    shapes = full[model.node_dof]
    omega = np.sqrt(np.clip(lam_e, 0.0, None))
    solve_s = time.perf_counter() - t_start
    return ModalResult(
        frequencies_hz=omega / (2 * np.pi),
        omega_rad_s=omega,
        shapes=shapes,
        rigid_body_modes=int(rigid_lam.size),
        rigid_eigenvalues=rigid_lam,
        n_elements=model.n_elements,
        n_dofs=model.n_dofs,
        n_free_dofs=n_free,
        solver=backend,
        solve_s=solve_s,
        timings_s={**model.timings_s, **timings},
    )


def modal_analysis_of_mesh(
    mesh: SolidMesh,
    material: Material,
    n_modes: int = 6,
    fixed_nodes=None,
    *,
    integration: str = 'full',
    solver: str = 'auto',
    ranks: int = 1,
    hostfile=None,
    log: Log = None,
) -> tuple[SolidModel, ModalResult]:
    """:func:`assemble` then :func:`modal_analysis`, with the factorisation's analysis on a
    second thread while the element matrices are computed.

    The analysis (the fill-reducing ordering and the symbolic factorisation) reads only
    the sparsity pattern of the free system, known once the mesh's DOFs are numbered
    (``assemble``'s ``on_pattern``). At 100k elements PARDISO's analysis takes ≈ 7 s on one
    core and the element matrices and the system's values ≈ 4 s on the other
    (docs/performance.md, FE section). Parameters and errors: those of the two.

    Returns
    -------
    (SolidModel, ModalResult)
    """
    _check_n_modes(n_modes)
    started: dict = {'solver': solver, 'analysis': None}

    def start(pattern: BlockPattern, free_scalar) -> None:
        free = free_scalar(fixed_nodes)
        backend = solver_backends.choose(solver, 3 * int(free.sum()), log)
        started['solver'] = backend
        if backend in solver_backends.SERIAL:
            structure = pattern.upper_layout(free).structure()
            started['analysis'] = solver_backends.start_analysis(backend, structure)

    model = assemble(mesh, material, integration=integration, log=log, on_pattern=start)
    result = modal_analysis(
        model,
        n_modes,
        fixed_nodes,
        solver=started['solver'],
        ranks=ranks,
        hostfile=hostfile,
        log=log,
        analysis=started['analysis'],
    )
    return model, result


def _unused(_x):
    raise RuntimeError('shift-invert Lanczos multiplies by (K - σM)⁻¹ and M only')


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
        raise SolidModelError(
            f'{model.mesh.source}: load selection: expected boundary '
            f'faces with all nodes selected, found none'
        )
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


def static_analysis(
    model: SolidModel,
    fixed_nodes,
    load_nodes,
    total_force,
    *,
    solver: str = 'auto',
    log: Log = None,
) -> StaticResult:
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
    solver : {'auto', 'pardiso', 'cholmod', 'superlu'}

    Returns
    -------
    StaticResult

    Raises
    ------
    SolidModelError
        No fixed node, or an invalid load.
    fe_params.solver_backends.BackendError
        Unknown, missing or non-factorising (``slepc``) backend.
    """
    if fixed_nodes is None or len(fixed_nodes) == 0:
        raise SolidModelError(
            'static_analysis: fixed_nodes: expected at least one node, '
            'found none (a free structure has no static solution)'
        )
    timings: dict = {}
    t0 = time.perf_counter()
    f, area = surface_traction_load(model, load_nodes, total_force)
    free = model.free_scalar(fixed_nodes)
    backend = solver_backends.choose(solver, 3 * int(free.sum()), log)
    k_upper, _m = model.free_system(free)
    fact = solver_backends.factorise(backend, k_upper, log, timings)
    u3 = np.zeros((model.dof_coords.shape[0], 3))
    u3[free] = fact.solve(f.reshape(-1, 3)[free].ravel()).reshape(-1, 3)
    fact.close()
    _stage(log, timings, 'static solve', t0)
    return StaticResult(
        displacement=u3[model.node_dof],
        dof_displacement=u3,
        load_area=area,
        solve_s=time.perf_counter() - t0,
    )


# --- benchmark ------------------------------------------------------------------------


def bench_modal(
    n_elements_targets=(12_000, 50_000, 100_000),
    n_modes: int = 6,
    *,
    solver: str = 'auto',
    free: bool = False,
    log: Log = None,
) -> list[dict]:
    """Time mesh generation, assembly and modal solution of the parametric arm.

    For each target, the arm solid (:func:`fe_params.mesh.arm_mesh`, Table 1 links,
    Table 2 aluminium) is meshed with about that many tetrahedra, promoted to 10-node
    elements, clamped at the base (or free, rigid-body modes deflated) and solved for
    ``n_modes`` modes. Called by ``twin bench``.

    Returns
    -------
    list of dict
        Per target: ``target_elements``, ``n_elements``, ``n_dofs``, ``boundary``,
        ``mesh_s``, ``assemble_s``, ``solve_s``, ``total_s`` (mesh to frequencies),
        ``cpu_s`` (CPU time of this process, all threads), ``load_average`` (at the end),
        ``load_average_start`` (before meshing),
        ``solver``, ``stages_s`` (mesh, assemble, factor, iterate), ``analysis_s`` (the
        factorisation's analysis, overlapped with the assembly), ``frequencies_hz``,
        ``rigid_body_modes``.
    """
    from twin_common.params_file import read_node_params
    from twin_description.structure import StructuralParams, package_config

    from fe_params.mesh import ArmGeometry, arm_mesh

    path = package_config('paper_as_printed')
    structure = StructuralParams.from_files(path)
    material = Material.from_params(read_node_params([path], 'fe'))
    geometry = ArmGeometry.from_links(
        structure.link_length_m, structure.link_mass_kg, material.density
    )
    rows = []
    for target in n_elements_targets:
        load0 = list(os.getloadavg())
        t0 = time.perf_counter()
        cpu0 = time.process_time()
        mesh = arm_mesh(geometry, int(target))
        t1 = time.perf_counter()
        if log is not None:
            log(f'[fe] mesh: {t1 - t0:.2f} s  {mesh.n_elements} elements (gmsh)')
        model, result = modal_analysis_of_mesh(
            mesh,
            material,
            n_modes,
            None if free else mesh.select_nodes('base'),
            solver=solver,
            log=log,
        )
        t3 = time.perf_counter()
        timings = result.timings_s
        # Assembly is the pattern, the element matrices and the system's values; the
        # factorisation's analysis ran beside the element matrices ('analysis', included
        # in 'factor' only as far as 'factor' waited for it).
        t2 = t1 + timings['assemble'] + timings.get('system', 0.0)
        stages = {
            'mesh': t1 - t0,
            'assemble': t2 - t1,
            'factor': timings.get('factor', 0.0),
            'iterate': timings.get('iterate', 0.0),
        }
        rows.append(
            {
                'target_elements': int(target),
                'n_elements': mesh.n_elements,
                'n_dofs': model.n_dofs,
                'boundary': 'free' if free else 'base clamped',
                'n_modes': int(n_modes),
                'mesh_s': t1 - t0,
                'assemble_s': t2 - t1,
                'solve_s': t3 - t2,
                'total_s': t3 - t0,
                'cpu_s': time.process_time() - cpu0,
                'load_average': list(os.getloadavg()),
                'load_average_start': load0,
                'solver': result.solver,
                'stages_s': stages,
                # The factorisation's analysis, begun beside the element matrices: 'factor'
                # holds only the part of it that was still running when the values were in.
                'analysis_s': timings.get('analysis', 0.0),
                'rigid_body_modes': result.rigid_body_modes,
                'frequencies_hz': [float(f) for f in result.frequencies_hz],
            }
        )
        del model, result
        # The process's peak so far: targets run in ascending size give each its own peak.
        rows[-1]['peak_rss_gb'] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    return rows
