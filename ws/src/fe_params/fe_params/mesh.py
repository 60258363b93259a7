"""Solid meshes: one validated container, readers (.cdb, gmsh .msh) and gmsh generators.

:class:`SolidMesh` holds nodes and cells of one 3D solid element kind in VTK node order
(the order of ANSYS SOLID185/186/187 as well, and of meshio):

* ``tet4``  (VTK_TETRA): corners 0-3, ``(p1-p0) x (p2-p0) . (p3-p0) > 0``;
* ``tet10`` (VTK_QUADRATIC_TETRA, ANSYS SOLID187 I..R): corners 0-3, then the midside
  nodes of edges (0,1) (1,2) (2,0) (0,3) (1,3) (2,3);
* ``hex8``  (VTK_HEXAHEDRON): bottom face 0-3 counter-clockwise seen from the top face 4-7;
* ``hex20`` (VTK_QUADRATIC_HEXAHEDRON, ANSYS SOLID186 I..B): corners 0-7, then midside
  nodes of edges (0,1) (1,2) (2,3) (3,0) (4,5) (5,6) (6,7) (7,4) (0,4) (1,5) (2,6) (3,7).

The container rejects inverted elements (negative Jacobian determinant at a corner, or for
``tet10`` at the centroid) and degenerate ones (zero volume) with a :class:`MeshError`
naming the file and the first offending elements. Units are whatever the file uses; the
solver only needs them consistent with the material.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
import re
import signal
import threading

import numpy as np

KINDS = {'tet4': 4, 'tet10': 10, 'hex8': 8, 'hex20': 20}
_VTK_KIND = {10: 'tet4', 24: 'tet10', 12: 'hex8', 25: 'hex20'}
TET_EDGES = ((0, 1), (1, 2), (2, 0), (0, 3), (1, 3), (2, 3))
HEX_EDGES = (
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 0),
    (4, 5),
    (5, 6),
    (6, 7),
    (7, 4),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
)
# For each hex corner: the three corners joined to it by an edge, ordered so that the
# triple product is positive for a right-handed (non-inverted) element.
_HEX_CORNER_FRAMES = (
    (0, 1, 3, 4),
    (1, 2, 0, 5),
    (2, 3, 1, 6),
    (3, 0, 2, 7),
    (4, 7, 5, 0),
    (5, 4, 6, 1),
    (6, 5, 7, 2),
    (7, 6, 4, 3),
)
# An element is degenerate when |det J| is below this fraction of (longest edge)^3.
DEGENERATE_RATIO = 1e-8
# From this element count on, the generators calibrate the size on a coarse trial mesh and
# mesh with gmsh's parallel HXT algorithm (see _mesh_to_target).
LARGE_ELEMENTS = 16_000
_DELAUNAY, _HXT = 1, 10
# HXT at size h makes this fraction of the count predicted from its mesh at 2h (the arm at
# 10⁵ elements: 96.3k, 96.6k, 96.6k of 100k; the boundary layer's share shrinks with h).
_HXT_FINE_RATIO = 0.965


class MeshError(ValueError):
    """A mesh file is unreadable or its elements are unsupported, inverted or degenerate."""


def _edge_table(kind: str):
    return TET_EDGES if kind.startswith('tet') else HEX_EDGES


def _tet10_jacobians(xyz: np.ndarray) -> np.ndarray:
    """det J of the quadratic tetrahedron map at the 4 corners and the centroid, (ne, 5)."""
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.25, 0.25, 0.25]])
    dets = []
    for xi, eta, zeta in points:
        lam = np.array([1 - xi - eta - zeta, xi, eta, zeta])
        dlam = np.array([[-1, -1, -1], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
        grad = np.zeros((10, 3))
        for i in range(4):
            grad[i] = (4 * lam[i] - 1) * dlam[i]
        for j, (a, b) in enumerate(TET_EDGES):
            grad[4 + j] = 4 * (lam[a] * dlam[b] + lam[b] * dlam[a])
        jac = np.einsum('enx,nr->exr', xyz, grad)
        dets.append(np.linalg.det(jac))
    return np.stack(dets, axis=1)


def element_quality(nodes: np.ndarray, cells: np.ndarray, kind: str) -> np.ndarray:
    """Smallest scaled Jacobian determinant of each element, ``min det J / h_max³``.

    ``det J`` is the triple product of the edge vectors at each corner (and for ``tet10``
    the isoparametric Jacobian at corners and centroid); ``h_max`` is the longest corner
    edge. A right-handed, well-shaped element gives a value of order 0.1-1; an inverted
    one a negative value; a degenerate one about zero.

    Returns
    -------
    numpy.ndarray, shape (ne,)
    """
    corners = nodes[cells[:, : 4 if kind.startswith('tet') else 8]]
    edges = TET_EDGES if kind.startswith('tet') else HEX_EDGES
    h = np.max([np.linalg.norm(corners[:, b] - corners[:, a], axis=1) for a, b in edges], axis=0)
    if kind.startswith('tet'):
        d1 = corners[:, 1] - corners[:, 0]
        d2 = corners[:, 2] - corners[:, 0]
        d3 = corners[:, 3] - corners[:, 0]
        det = np.einsum('ij,ij->i', np.cross(d1, d2), d3)[:, None]
        if kind == 'tet10':
            det = np.minimum(det, _tet10_jacobians(nodes[cells]))
    else:
        det = np.stack(
            [
                np.einsum(
                    'ij,ij->i',
                    np.cross(corners[:, a] - corners[:, o], corners[:, b] - corners[:, o]),
                    corners[:, c] - corners[:, o],
                )
                for o, a, b, c in _HEX_CORNER_FRAMES
            ],
            axis=1,
        )
    with np.errstate(divide='ignore', invalid='ignore'):
        scaled = det.min(axis=1) / h**3
    return np.where(h > 0, scaled, 0.0)


@dataclass(frozen=True, eq=False)
class SolidMesh:
    """A 3D solid mesh of one element kind, VTK node order (see module docstring).

    Attributes
    ----------
    nodes : numpy.ndarray, shape (n, 3)
        Node coordinates (file units).
    cells : numpy.ndarray, shape (ne, k)
        Node indices (0-based rows of ``nodes``) of each element.
    kind : str
        ``'tet4' | 'tet10' | 'hex8' | 'hex20'``.
    source : str
        Where the mesh came from (file name or generator), used in error messages.
    node_ids : numpy.ndarray, shape (n,)
        External node numbers (ANSYS NNUM, gmsh tags); default ``1..n``.
    element_ids : numpy.ndarray, shape (ne,)
        External element numbers; default ``1..ne``.
    node_sets : mapping of str to numpy.ndarray
        Named node selections (``.cdb`` components, gmsh physical groups), 0-based indices.
    materials : mapping of int to mapping
        Material table of the file (``.cdb`` MPDATA: ``EX``, ``NUXY``/``PRXY``, ``DENS``).
    constrained_nodes : numpy.ndarray
        0-based indices of nodes with ``D`` constraints in the file (``.cdb``), if any.
    integration_hint : str
        Stiffness quadrature the file's element type asks for (``'reduced'`` for ANSYS
        SOLID186 with KEYOPT(2) = 0, its default; ``'full'`` with KEYOPT(2) = 1), or ``''``.
    """

    nodes: np.ndarray
    cells: np.ndarray
    kind: str
    source: str = '<mesh>'
    node_ids: np.ndarray | None = None
    element_ids: np.ndarray | None = None
    node_sets: Mapping[str, np.ndarray] = field(default_factory=dict)
    materials: Mapping[int, Mapping[str, float]] = field(default_factory=dict)
    constrained_nodes: np.ndarray | None = None
    integration_hint: str = ''

    def __post_init__(self):
        if self.kind not in KINDS:
            raise MeshError(
                f'{self.source}: element kind: expected one of {sorted(KINDS)}, '
                f'found {self.kind!r}'
            )
        nodes = np.ascontiguousarray(self.nodes, dtype=float)
        cells = np.ascontiguousarray(self.cells, dtype=np.int64)
        if nodes.ndim != 2 or nodes.shape[1] != 3 or nodes.shape[0] == 0:
            raise MeshError(f'{self.source}: nodes: expected shape (n, 3), found {nodes.shape}')
        if not np.all(np.isfinite(nodes)):
            raise MeshError(f'{self.source}: nodes: expected finite coordinates')
        k = KINDS[self.kind]
        if cells.ndim != 2 or cells.shape[1] != k or cells.shape[0] == 0:
            raise MeshError(
                f'{self.source}: cells: expected shape (ne, {k}) for '
                f'{self.kind}, found {cells.shape}'
            )
        if cells.min() < 0 or cells.max() >= nodes.shape[0]:
            raise MeshError(
                f'{self.source}: cells: node index out of range 0..{nodes.shape[0] - 1}'
            )
        ids = (
            np.arange(1, nodes.shape[0] + 1)
            if self.node_ids is None
            else np.asarray(self.node_ids, dtype=np.int64)
        )
        eids = (
            np.arange(1, cells.shape[0] + 1)
            if self.element_ids is None
            else np.asarray(self.element_ids, dtype=np.int64)
        )
        if ids.shape != (nodes.shape[0],) or eids.shape != (cells.shape[0],):
            raise MeshError(
                f'{self.source}: node/element ids: expected one per node and '
                f'element, found {ids.shape} and {eids.shape}'
            )
        constrained = (
            np.zeros(0, dtype=np.int64)
            if self.constrained_nodes is None
            else np.asarray(self.constrained_nodes, dtype=np.int64)
        )
        for name, value in (
            ('nodes', nodes),
            ('cells', cells),
            ('node_ids', ids),
            ('element_ids', eids),
            ('constrained_nodes', constrained),
        ):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        sets = {str(n): np.asarray(v, dtype=np.int64) for n, v in self.node_sets.items()}
        object.__setattr__(self, 'node_sets', sets)
        self._check_elements()

    def _check_elements(self) -> None:
        quality = element_quality(self.nodes, self.cells, self.kind)
        for label, bad in (
            ('inverted (negative Jacobian determinant)', quality < -DEGENERATE_RATIO),
            ('degenerate (zero volume)', np.abs(quality) <= DEGENERATE_RATIO),
        ):
            if bad.any():
                which = self.element_ids[bad][:5].tolist()
                raise MeshError(
                    f'{self.source}: {int(bad.sum())} {label} element(s) of '
                    f'{self.n_elements}, e.g. element(s) {which}; expected '
                    f'every element right-handed with non-zero volume'
                )

    @property
    def n_elements(self) -> int:
        return int(self.cells.shape[0])

    @property
    def n_nodes(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def is_quadratic(self) -> bool:
        return self.kind in ('tet10', 'hex20')

    @property
    def corner_cells(self) -> np.ndarray:
        """Corner nodes only, shape (ne, 4) or (ne, 8)."""
        return self.cells[:, : 4 if self.kind.startswith('tet') else 8]

    def midside_offset(self) -> float:
        """Largest distance of a midside node from its edge midpoint, relative to that
        edge's length (0 for straight-sided elements and for linear kinds)."""
        if not self.is_quadratic:
            return 0.0
        n_corner = 4 if self.kind.startswith('tet') else 8
        worst = 0.0
        for j, (a, b) in enumerate(_edge_table(self.kind)):
            pa, pb = self.nodes[self.cells[:, a]], self.nodes[self.cells[:, b]]
            mid = self.nodes[self.cells[:, n_corner + j]]
            off = np.linalg.norm(mid - 0.5 * (pa + pb), axis=1)
            worst = max(worst, float(np.max(off / np.linalg.norm(pb - pa, axis=1))))
        return worst

    def boundary_faces(self) -> np.ndarray:
        """Corner nodes of the faces that belong to one element only, (nf, 3) or (nf, 4)."""
        if self.kind.startswith('tet'):
            local = ((0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3))
        else:
            local = (
                (0, 3, 2, 1),
                (4, 5, 6, 7),
                (0, 1, 5, 4),
                (1, 2, 6, 5),
                (2, 3, 7, 6),
                (3, 0, 4, 7),
            )
        faces = np.concatenate([self.cells[:, list(f)] for f in local])
        key = np.sort(faces, axis=1)
        _u, index, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
        return faces[index[counts == 1]]

    def volume(self) -> float:
        """Total volume of the corner (straight-sided) elements [file units³]."""
        c = self.nodes[self.corner_cells]
        if self.kind.startswith('tet'):
            return float(
                np.sum(
                    np.einsum(
                        'ij,ij->i',
                        np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]),
                        c[:, 3] - c[:, 0],
                    )
                )
                / 6.0
            )
        # Hexahedron as 6 tetrahedra along the 0-6 diagonal (exact for trilinear parallel-
        # epipeds, second order otherwise).
        total = 0.0
        for a, b in ((1, 2), (2, 3), (3, 7), (7, 4), (4, 5), (5, 1)):
            total += np.sum(
                np.einsum(
                    'ij,ij->i', np.cross(c[:, a] - c[:, 0], c[:, b] - c[:, 0]), c[:, 6] - c[:, 0]
                )
            )
        return float(total / 6.0)

    def select_nodes(self, selection: str) -> np.ndarray:
        """0-based indices of the nodes named by ``selection``.

        ``selection`` is one of: a node-set name of the file (``.cdb`` component, gmsh
        physical group); ``xmin|xmax|ymin|ymax|zmin|zmax`` (the nodes on that face of the
        bounding box, tolerance 1e-6 of its diagonal); ``x=VALUE`` (``y=``, ``z=``) for a
        plane; ``cdb:D`` for the nodes the file constrains with ``D`` commands.

        Raises
        ------
        MeshError
            Unknown selection, or a selection that contains no node.
        """
        selection = selection.strip()
        lo, hi = self.nodes.min(axis=0), self.nodes.max(axis=0)
        tol = 1e-6 * float(np.linalg.norm(hi - lo))
        match = re.fullmatch(r'([xyz])(min|max|=(.+))', selection)
        if selection in self.node_sets:
            found = self.node_sets[selection]
        elif selection == 'cdb:D':
            found = self.constrained_nodes
        elif match:
            axis = 'xyz'.index(match.group(1))
            if match.group(2) in ('min', 'max'):
                value = lo[axis] if match.group(2) == 'min' else hi[axis]
            else:
                try:
                    value = float(match.group(3))
                except ValueError:
                    raise MeshError(
                        f'{self.source}: selection {selection!r}: expected {match.group(1)}=NUMBER'
                    ) from None
            found = np.flatnonzero(np.abs(self.nodes[:, axis] - value) <= tol)
        else:
            names = sorted(self.node_sets) + [
                'xmin',
                'xmax',
                'ymin',
                'ymax',
                'zmin',
                'zmax',
                'x=VALUE',
                'cdb:D',
            ]
            raise MeshError(f'{self.source}: selection {selection!r}: expected one of {names}')
        if len(found) == 0:
            raise MeshError(
                f'{self.source}: selection {selection!r}: expected at least one node, found none'
            )
        return np.unique(np.asarray(found, dtype=np.int64))


# --- readers ----------------------------------------------------------------------------


def read_mesh(path: str | Path) -> SolidMesh:
    """Read a solid mesh from an ANSYS archive (``.cdb``) or a gmsh/meshio file (``.msh``,
    ``.vtu``, ...), dispatching on the suffix.

    Raises
    ------
    MeshError
        The file is missing or unreadable, holds no supported solid cells, or has
        inverted or degenerate elements.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshError(f'{path}: mesh file not found')
    if path.suffix.lower() == '.cdb':
        return read_cdb(path)
    return read_meshio(path)


def _parse_cdb_materials_and_constraints(path: Path) -> tuple[dict, list[int]]:
    """MPDATA (first temperature point) and D-command nodes of an ANSYS archive."""
    materials: dict[int, dict[str, float]] = {}
    constrained: list[int] = []
    for line in path.read_text(errors='replace').splitlines():
        fields = [f.strip() for f in line.split(',')]
        head = fields[0].upper()
        if head == 'MPDATA' and len(fields) >= 7:
            # MPDATA,R5.0, 1,EX  ,  mat, loc, value, ...
            try:
                name, mat, value = fields[3].upper(), int(fields[4]), float(fields[6])
            except (ValueError, IndexError):
                continue
            materials.setdefault(mat, {}).setdefault(name, value)
        elif head == 'D' and len(fields) >= 3:
            try:
                constrained.append(int(fields[1]))
            except ValueError:
                continue
    return materials, constrained


_CDB_NUMBERS = re.compile(r'^[\s0-9eE+\-.]*$')
_CDB_FORMAT_COUNT = re.compile(r'\((\d+)i\d+\)', re.IGNORECASE)


def _check_cdb_blocks(path: Path) -> None:
    """Refuse an archive whose NBLOCK, EBLOCK or CMBLOCK is cut short or holds non-numbers.

    ``ansys.mapdl.reader`` parses these blocks in C and crashes (SIGSEGV) on a file cut in
    the middle of one, so a truncated or damaged archive is caught here, by line.
    """
    lines = path.read_text(errors='replace').splitlines()
    i = 0
    while i < len(lines):
        fields = [f.strip() for f in lines[i].split('!')[0].split(',')]
        head = fields[0].upper()
        if head in ('NBLOCK', 'EBLOCK', 'CMBLOCK'):
            start = i
            if head == 'CMBLOCK':
                per_line = _CDB_FORMAT_COUNT.search(lines[i + 1]) if i + 1 < len(lines) else None
                try:
                    count = int(fields[3])
                except (IndexError, ValueError):
                    raise MeshError(f'{path}: line {i + 1}: damaged CMBLOCK header') from None
                n_lines = -(-count // int(per_line.group(1))) if per_line else -1
                block = lines[i + 2 : i + 2 + n_lines]
                if n_lines < 0 or len(block) < n_lines:
                    raise MeshError(
                        f'{path}: CMBLOCK at line {start + 1} is cut short (a truncated file)'
                    )
                end = i + 2 + n_lines
            else:
                end = i + 2
                while end < len(lines) and not (
                    lines[end].strip().upper().startswith('N,')
                    if head == 'NBLOCK'
                    else lines[end].strip() == '-1'
                ):
                    end += 1
                if end >= len(lines):
                    raise MeshError(
                        f'{path}: {head} at line {start + 1} has no end (a truncated file)'
                    )
                block = lines[i + 2 : end]
            for offset, line in enumerate(block):
                if not _CDB_NUMBERS.match(line):
                    raise MeshError(
                        f'{path}: line {i + 3 + offset}: damaged {head} '
                        f'(expected numbers, found {line.strip()[:30]!r})'
                    )
            i = end
        i += 1


def read_cdb(path: str | Path) -> SolidMesh:
    """Read an ANSYS archive with ``ansys.mapdl.reader.Archive``.

    SOLID185/186/187 (and any element the reader turns into VTK tetra/hexahedron cells,
    linear or quadratic) are supported; node components (``CMBLOCK ... NODE``) become node
    sets, ``MPDATA`` lines the material table, ``D`` commands ``constrained_nodes``.

    Raises
    ------
    MeshError
        Unreadable file, no solid cells, mixed solid kinds, inverted/degenerate elements.
    """
    from ansys.mapdl import reader as mapdl_reader

    path = Path(path)
    _check_cdb_blocks(path)
    try:
        archive = mapdl_reader.Archive(str(path))
        grid = archive.grid
    except Exception as exc:  # the reader raises assorted types on foreign files
        raise MeshError(f'{path}: not a readable ANSYS archive ({exc})') from None
    if grid is None or grid.n_cells == 0 or grid.n_points == 0:
        raise MeshError(
            f'{path}: no elements (an empty, truncated or foreign file, not an '
            'ANSYS archive with NBLOCK and EBLOCK)'
        )
    kinds = {}
    for vtk_type, conn in grid.cells_dict.items():
        if int(vtk_type) in _VTK_KIND:
            kinds[_VTK_KIND[int(vtk_type)]] = (int(vtk_type), np.asarray(conn))
    if not kinds:
        raise MeshError(
            f'{path}: expected solid elements (tetrahedra or hexahedra), found '
            f'VTK cell types {sorted(int(t) for t in grid.cells_dict)}'
        )
    if len(kinds) > 1:
        raise MeshError(f'{path}: expected one solid element kind, found {sorted(kinds)}')
    kind, (vtk_type, cells) = next(iter(kinds.items()))
    mask = np.asarray(grid.celltypes) == vtk_type
    node_ids = np.asarray(grid.point_data['ansys_node_num'], dtype=np.int64)
    elem_ids = np.asarray(grid.cell_data['ansys_elem_num'], dtype=np.int64)[mask]
    index_of = {int(n): i for i, n in enumerate(node_ids)}
    sets = {}
    for name, numbers in archive.node_components.items():
        idx = [index_of[int(n)] for n in np.asarray(numbers).ravel() if int(n) in index_of]
        if idx:
            sets[str(name)] = np.asarray(idx)
    materials, constrained = _parse_cdb_materials_and_constraints(path)
    hint = ''
    if kind.startswith('hex'):
        # SOLID186 KEYOPT(2): 0 (default) uniform reduced integration, 1 full integration.
        keyopts = {}
        for et_id, options in (getattr(archive, 'key_option', None) or {}).items():
            for number, value in np.asarray(options).reshape(-1, 2):
                keyopts[(int(et_id), int(number))] = int(value)
        types = np.unique(np.asarray(grid.cell_data['ansys_elem_type_num'])[mask])
        full = [keyopts.get((int(t), 2), 0) == 1 for t in types]
        hint = 'full' if all(full) else 'reduced'
    return SolidMesh(
        nodes=np.asarray(grid.points),
        cells=cells,
        kind=kind,
        source=str(path),
        node_ids=node_ids,
        element_ids=elem_ids,
        node_sets=sets,
        materials=materials,
        constrained_nodes=[index_of[n] for n in constrained if n in index_of],
        integration_hint=hint,
    )


_MESHIO_KIND = {'tetra': 'tet4', 'tetra10': 'tet10', 'hexahedron': 'hex8', 'hexahedron20': 'hex20'}


def read_meshio(path: str | Path) -> SolidMesh:
    """Read a gmsh ``.msh`` (or any meshio format) solid mesh.

    meshio converts node order to its (VTK) convention. Named gmsh physical groups of any
    dimension become node sets (the nodes of their cells).

    Raises
    ------
    MeshError
        Unreadable file, no solid cells, mixed solid kinds, inverted/degenerate elements.
    """
    import meshio

    path = Path(path)
    try:
        data = meshio.read(str(path))
    except (Exception, SystemExit) as exc:  # meshio raises assorted errors, or exits
        raise MeshError(
            f'{path}: not a readable mesh file ({type(exc).__name__}: {exc})'
        ) from None
    solid = [(i, block) for i, block in enumerate(data.cells) if block.type in _MESHIO_KIND]
    if not solid:
        raise MeshError(
            f'{path}: expected solid cells (tetra, tetra10, hexahedron, '
            f'hexahedron20), found {sorted({b.type for b in data.cells})}'
        )
    kinds = {_MESHIO_KIND[b.type] for _, b in solid}
    if len(kinds) > 1:
        raise MeshError(f'{path}: expected one solid element kind, found {sorted(kinds)}')
    cells = np.concatenate([b.data for _, b in solid])
    used = np.unique(cells)
    # Drop nodes no solid cell uses (gmsh keeps geometry points), renumbering cells.
    new_index = -np.ones(len(data.points), dtype=np.int64)
    new_index[used] = np.arange(used.size)
    sets = {}
    physical = data.cell_data.get('gmsh:physical')
    if physical is not None and data.field_data:
        tag_name = {int(v[0]): (str(k), int(v[1])) for k, v in data.field_data.items()}
        for block, tags in zip(data.cells, physical, strict=True):
            for tag in np.unique(tags):
                if int(tag) not in tag_name:
                    continue
                name, _dim = tag_name[int(tag)]
                nodes = new_index[np.unique(block.data[np.asarray(tags) == tag])]
                nodes = nodes[nodes >= 0]
                if nodes.size:
                    sets[name] = np.union1d(sets.get(name, np.zeros(0, np.int64)), nodes)
    return SolidMesh(
        nodes=np.asarray(data.points, dtype=float)[used, :3],
        cells=new_index[cells],
        kind=kinds.pop(),
        source=str(path),
        node_ids=used + 1,
        node_sets=sets,
    )


# --- gmsh generators --------------------------------------------------------------------


def _gmsh_session():
    import gmsh

    gmsh.initialize(interruptible=False)
    gmsh.option.setNumber('General.Terminal', 0)
    # One thread, except in HXT's 3D step (_generate): gmsh's threaded 1D/2D meshing
    # crashed (SIGSEGV) in a process that had run MKL's OpenMP before.
    gmsh.option.setNumber('General.NumThreads', 1)
    gmsh.model.add('fe_params')
    return gmsh


def _finalize(gmsh) -> None:
    """End the gmsh session and restore Python's SIGPIPE disposition (ignored): meshing
    resets it to the default behind Python's back, and a later write to a closed socket
    (a Dask connection, a closed pipe) would then kill the process with exit code 141."""
    gmsh.finalize()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)


def _collect(gmsh, source: str, groups: Mapping[str, list[tuple[int, int]]]) -> SolidMesh:
    """Nodes, tetrahedra and physical groups of the current gmsh model."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.zeros(int(tags.max()) + 1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(tags.size)
    types, _etags, enodes = gmsh.model.mesh.getElements(3)
    cells = [
        index[en.astype(np.int64)].reshape(-1, 4)
        for t, en in zip(types, enodes, strict=True)
        if t == 4
    ]
    if not cells:
        raise MeshError(f'{source}: gmsh produced no tetrahedra')
    sets = {}
    for name, entities in groups.items():
        found = []
        for dim, tag in entities:
            ntags, _c = gmsh.model.mesh.getNodesForPhysicalGroup(dim, tag)
            found.append(index[ntags.astype(np.int64)])
        sets[name] = np.unique(np.concatenate(found))
    return SolidMesh(
        nodes=coords.reshape(-1, 3),
        cells=np.concatenate(cells),
        kind='tet4',
        source=source,
        node_ids=tags.astype(np.int64),
        node_sets=sets,
    )


def _count_tets(gmsh) -> int:
    types, etags, _nodes = gmsh.model.mesh.getElements(3)
    return int(sum(t.size for kind, t in zip(types, etags, strict=True) if kind == 4))


def _generate(gmsh, size: float, algorithm: int) -> int:
    """Mesh at sizes in ``[size/2, size]``; the number of tetrahedra. HXT refuses some
    coarse surface meshes ("PLC Error: two segments intersect"): Delaunay then."""
    from fe_params.solver_backends import usable_cores

    gmsh.model.mesh.clear()
    gmsh.option.setNumber('Mesh.MeshSizeMin', 0.5 * size)
    gmsh.option.setNumber('Mesh.MeshSizeMax', size)
    gmsh.option.setNumber('Mesh.Algorithm3D', algorithm)
    gmsh.option.setNumber('Mesh.MaxNumThreads3D', usable_cores() if algorithm == _HXT else 1)
    try:
        gmsh.model.mesh.generate(3)
    except Exception:  # gmsh raises a bare Exception with its last error message
        if algorithm == _DELAUNAY:
            raise
        return _generate(gmsh, size, _DELAUNAY)
    types, etags, _nodes = gmsh.model.mesh.getElements(3)
    return int(sum(t.size for kind, t in zip(types, etags, strict=True) if kind == 4))


def _mesh_to_target(
    gmsh, volume: float, target_elements: int, source: str, groups_fn
) -> SolidMesh:
    """Mesh the current model with about ``target_elements`` tetrahedra (within
    0.8-1.25 of it).

    Sizes in ``[h/2, h]`` give ``n ≈ c V / h³``: a regular tetrahedron of edge ``h`` has
    volume ``h³/(6√2)``, and ``c`` (about 4.6 on a box, 12 on the slender arm) depends on
    the geometry's surface. From :data:`LARGE_ELEMENTS` on, a first mesh at ``2h`` (1/8
    of the elements and of the time) measures ``c``, the mesh at the predicted size
    follows, and both use gmsh's HXT algorithm (Marot et al. 2019: parallel, half the CPU
    time of the default Delaunay on the arm at 10⁵ tetrahedra, better worst elements). A
    count outside the band is corrected by ``h ← h (n/target)^(1/3)`` (at most 3 times).
    """
    size = (6.0 * np.sqrt(2.0) * volume / (4.6 * target_elements)) ** (1.0 / 3.0)
    groups = groups_fn()
    algorithm = _DELAUNAY
    if target_elements >= LARGE_ELEMENTS:
        algorithm = _HXT
        trial = _generate(gmsh, 2.0 * size, algorithm)
        size *= (_HXT_FINE_RATIO * trial / (target_elements / 8.0)) ** (1.0 / 3.0)
    for _ in range(3):
        ratio = _generate(gmsh, size, algorithm) / target_elements
        if 0.8 <= ratio <= 1.25:
            break
        size *= ratio ** (1.0 / 3.0)
    return _collect(gmsh, source, groups)


def beam_mesh(
    length: float, width: float, height: float, target_elements: int = 5000
) -> SolidMesh:
    """A box beam ``[0, length] x [-width/2, width/2] x [-height/2, height/2]`` meshed with
    linear tetrahedra by gmsh (the solver promotes them to 10-node tetrahedra).

    Node sets ``root`` (x = 0) and ``tip`` (x = length).

    Raises
    ------
    MeshError
        Non-positive dimensions or element count.
    """
    dims = np.array([length, width, height], dtype=float)
    if not np.all(np.isfinite(dims)) or np.any(dims <= 0) or target_elements < 1:
        raise MeshError(
            f'beam_mesh: expected positive length, width, height and element '
            f'count, found {dims.tolist()}, {target_elements}'
        )
    gmsh = _gmsh_session()
    try:
        box = gmsh.model.occ.addBox(0.0, -width / 2, -height / 2, length, width, height)
        gmsh.model.occ.synchronize()

        def groups():
            out = {}
            for name, x in (('root', 0.0), ('tip', length)):
                eps = 1e-6 * length
                faces = gmsh.model.getEntitiesInBoundingBox(
                    x - eps, -width, -height, x + eps, width, height, 2
                )
                tag = gmsh.model.addPhysicalGroup(2, [t for _d, t in faces])
                out[name] = [(2, tag)]
            return out

        del box
        return _mesh_to_target(
            gmsh,
            length * width * height,
            target_elements,
            f'beam {length}x{width}x{height}',
            groups,
        )
    finally:
        _finalize(gmsh)


@dataclass(frozen=True)
class ArmGeometry:
    """Parametric solid of the arm at ``q = 0``: one solid cylinder per link, stacked.

    Link ``i`` is a cylinder of length ``L_i`` (Table 1) along its frame's ``z`` from joint
    ``i`` (links stand upright at ``q = 0``, as in :mod:`twin_description.robot_description`),
    with the radius that gives Table 1's mass at the material density:
    ``r_i = sqrt(m_i / (ρ π L_i))``. The cylinders are fused into one solid.
    """

    length_m: tuple[float, ...]
    radius_m: tuple[float, ...]

    @classmethod
    def from_links(cls, length_m, mass_kg, density_kg_m3: float) -> 'ArmGeometry':
        length = np.asarray(length_m, dtype=float)
        mass = np.asarray(mass_kg, dtype=float)
        if (
            length.shape != mass.shape
            or np.any(~(length > 0))
            or np.any(~(mass > 0))
            or not density_kg_m3 > 0
        ):
            raise MeshError(
                f'arm geometry: expected positive lengths, masses and density, '
                f'found {length.tolist()}, {mass.tolist()}, {density_kg_m3}'
            )
        radius = np.sqrt(mass / (density_kg_m3 * np.pi * length))
        return cls(tuple(length.tolist()), tuple(radius.tolist()))

    @property
    def height_m(self) -> float:
        return float(sum(self.length_m))

    def volume_m3(self) -> float:
        radius, length = np.asarray(self.radius_m), np.asarray(self.length_m)
        return float(np.sum(np.pi * radius**2 * length))


def arm_mesh(geometry: ArmGeometry, target_elements: int = 5000) -> SolidMesh:
    """Mesh the parametric arm (:class:`ArmGeometry`) with linear tetrahedra by gmsh.

    Node sets: ``base`` (the bottom face, z = 0) and ``tool`` (the top face).
    """
    if target_elements < 1:
        raise MeshError(f'arm_mesh: expected a positive element count, found {target_elements}')
    gmsh = _gmsh_session()
    try:
        z = 0.0
        volumes = []
        for length, radius in zip(geometry.length_m, geometry.radius_m, strict=True):
            volumes.append((3, gmsh.model.occ.addCylinder(0, 0, z, 0, 0, length, radius)))
            z += length
        if len(volumes) > 1:
            gmsh.model.occ.fuse(volumes[:1], volumes[1:])
        gmsh.model.occ.synchronize()
        big = 2.0 * max(geometry.radius_m)

        def groups():
            out = {}
            for name, zz in (('base', 0.0), ('tool', z)):
                eps = 1e-6 * geometry.height_m
                faces = gmsh.model.getEntitiesInBoundingBox(
                    -big, -big, zz - eps, big, big, zz + eps, 2
                )
                tag = gmsh.model.addPhysicalGroup(2, [t for _d, t in faces])
                out[name] = [(2, tag)]
            return out

        return _mesh_to_target(
            gmsh, geometry.volume_m3(), target_elements, 'parametric arm', groups
        )
    finally:
        _finalize(gmsh)


def write_msh(mesh: SolidMesh, path: str | Path) -> None:
    """Write a mesh as a gmsh ``.msh`` file (meshio; volume cells only)."""
    import meshio

    cell_type = {v: k for k, v in _MESHIO_KIND.items()}[mesh.kind]
    meshio.write(str(path), meshio.Mesh(mesh.nodes, [(cell_type, mesh.cells)]), file_format='gmsh')
