"""ANSYS results without ANSYS: modal ``.rst``, ``.full`` matrices, ``.cdb`` meshes.

Uses ``ansys-mapdl-reader``. Everything lands in the same containers as the project's
own solid solver (:class:`AnsysModes` mirrors :class:`fe_params.solid.ModalResult`), so
the derivations of :mod:`fe_params.derivations` (Rayleigh coefficients from the first
modes, eqs. 29-30) apply to either.

* ``.rst``: natural frequencies (the result sets' time values of a modal analysis,
  ANTYPE 2) and nodal mode shapes; another analysis type is rejected.
* ``.full``: assembled stiffness ``K`` and mass ``M`` (upper triangles, symmetrised
  here) with the constrained DOFs the file lists; the generalized eigenproblem
  ``K φ = ω² M φ`` on the unconstrained DOFs gives the frequencies.
* ``.cdb``: read by :func:`fe_params.mesh.read_cdb` and solved by :mod:`fe_params.solid`.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

# ANSYS ANTYPE codes as stored in the result header key 'kan'.
ANALYSIS_TYPES = {
    0: 'static',
    1: 'buckling',
    2: 'modal',
    3: 'harmonic',
    4: 'transient',
    7: 'substructuring',
    8: 'spectrum',
}
MODAL = 2


class AnsysImportError(ValueError):
    """An ANSYS file is missing, unreadable or holds the wrong kind of analysis."""


@dataclass(frozen=True, eq=False)
class AnsysModes:
    """Modes read or computed from an ANSYS file.

    Attributes
    ----------
    source : str
        File path.
    kind : str
        ``'rst'`` (ANSYS's own eigen-solution) or ``'full'`` (eigen-solution of the
        file's ``K``, ``M`` here).
    frequencies_hz : numpy.ndarray
        Elastic natural frequencies, ascending [Hz].
    rigid_body_modes : int
        Near-zero modes set apart (``.full`` of an unconstrained model).
    node_ids : numpy.ndarray, shape (n,)
        ANSYS node numbers of the rows of ``nodes`` and ``shapes`` (``.rst``).
    nodes : numpy.ndarray or None, shape (n, 3)
    shapes : numpy.ndarray or None, shape (n, 3, n_modes)
        Nodal displacement of each mode (``.rst``).
    materials : dict
        Material table (``.rst``).
    n_dofs, n_constrained_dofs : int
    """

    source: str
    kind: str
    frequencies_hz: np.ndarray
    rigid_body_modes: int
    node_ids: np.ndarray | None
    nodes: np.ndarray | None
    shapes: np.ndarray | None
    materials: dict
    n_dofs: int
    n_constrained_dofs: int

    def to_json(self) -> dict:
        return {
            'source': self.source,
            'kind': self.kind,
            'frequencies_hz': [float(f) for f in self.frequencies_hz],
            'rigid_body_modes': self.rigid_body_modes,
            'n_dofs': self.n_dofs,
            'n_constrained_dofs': self.n_constrained_dofs,
        }


def _open(path: str | Path, expected: str):
    from ansys.mapdl import reader as mapdl_reader

    path = Path(path)
    if not path.is_file():
        raise AnsysImportError(f'{path}: file not found')
    try:
        return mapdl_reader.read_binary(str(path))
    except Exception as exc:  # the reader raises assorted types on foreign files
        raise AnsysImportError(
            f'{path}: expected an ANSYS {expected} file, cannot read it '
            f'({type(exc).__name__}: {exc})'
        ) from None


def analysis_type(path: str | Path) -> str:
    """The analysis type (``'modal'``, ``'static'``, ...) recorded in a ``.rst`` header."""
    result = _open(path, 'result (.rst)')
    header = getattr(result, '_resultheader', None)
    if header is None or 'kan' not in header:
        raise AnsysImportError(
            f'{path}: expected an ANSYS result (.rst) file with an '
            f'analysis-type header, found {type(result).__name__}'
        )
    code = int(header['kan'])
    return ANALYSIS_TYPES.get(code, f'ANTYPE {code}')


def read_rst_modes(path: str | Path) -> AnsysModes:
    """Frequencies and mode shapes of a modal ``.rst``.

    Raises
    ------
    AnsysImportError
        The file is missing, not an ANSYS result file, or not a modal analysis
        (the message names the analysis type found).
    """
    path = Path(path)
    result = _open(path, 'result (.rst)')
    header = getattr(result, '_resultheader', None)
    if header is None or 'kan' not in header:
        raise AnsysImportError(
            f'{path}: expected an ANSYS result (.rst) file, found {type(result).__name__}'
        )
    code = int(header['kan'])
    if code != MODAL:
        raise AnsysImportError(
            f'{path}: expected a modal analysis (ANTYPE {MODAL}), found '
            f'{ANALYSIS_TYPES.get(code, "unknown")} (ANTYPE {code})'
        )
    freqs = np.asarray(result.time_values, dtype=float)
    node_ids = np.asarray(result.mesh.nnum, dtype=np.int64)
    shapes = np.stack(
        [
            np.asarray(result.nodal_displacement(i)[1], dtype=float)[:, :3]
            for i in range(result.nsets)
        ],
        axis=2,
    )
    materials = {
        int(k): {str(n): float(v) for n, v in m.items()} for k, m in result.materials.items()
    }
    return AnsysModes(
        source=str(path),
        kind='rst',
        frequencies_hz=freqs,
        rigid_body_modes=0,
        node_ids=node_ids,
        nodes=np.asarray(result.mesh.nodes, dtype=float),
        shapes=shapes,
        materials=materials,
        n_dofs=int(3 * node_ids.size),
        n_constrained_dofs=0,
    )


@dataclass(frozen=True, eq=False)
class AnsysMatrices:
    """``K`` and ``M`` of a ``.full`` file, full symmetric CSR, and its DOF table.

    Attributes
    ----------
    stiffness, mass : scipy.sparse.csr_matrix, shape (n, n)
    dof_ref : numpy.ndarray, shape (n, 2)
        ANSYS node number and DOF index (0 = UX, 1 = UY, 2 = UZ, ...) of each row.
    constrained : numpy.ndarray of bool, shape (n,)
        Rows the file constrains (zero rows in ``K`` and ``M``).
    source : str
    """

    stiffness: sp.csr_matrix
    mass: sp.csr_matrix
    dof_ref: np.ndarray
    constrained: np.ndarray
    source: str


def read_full(path: str | Path) -> AnsysMatrices:
    """Stiffness and mass matrices of an ANSYS ``.full`` file.

    Raises
    ------
    AnsysImportError
        Missing or unreadable file, or a file without both matrices.
    """
    path = Path(path)
    full = _open(path, 'full (.full)')
    if not hasattr(full, 'load_km'):
        raise AnsysImportError(
            f'{path}: expected an ANSYS .full file with K and M, found {type(full).__name__}'
        )
    try:
        dof_ref, k, m = full.load_km(sort=True)
    except Exception as exc:
        raise AnsysImportError(
            f'{path}: cannot read K and M ({type(exc).__name__}: {exc})'
        ) from None
    if k is None or m is None:
        raise AnsysImportError(f'{path}: expected both stiffness and mass matrices')
    k = sp.csr_matrix(k)
    m = sp.csr_matrix(m)
    # The file stores upper triangles.
    k = (k + sp.triu(k, 1).T).tocsr()
    m = (m + sp.triu(m, 1).T).tocsr()
    constrained = (k.diagonal() == 0) & (m.diagonal() == 0)
    return AnsysMatrices(
        stiffness=k, mass=m, dof_ref=np.asarray(dof_ref), constrained=constrained, source=str(path)
    )


def full_modes(path: str | Path, n_modes: int = 10) -> AnsysModes:
    """Natural frequencies of the ``K``, ``M`` in a ``.full`` file (constrained DOFs out).

    Shift-invert Lanczos about ``σ = −10⁻⁷ median(diag K / diag M)``, as
    :func:`fe_params.solid.modal_analysis`; modes with ``ω² < 10⁻³|σ|`` are rigid-body
    modes, counted apart (``n_modes + 6`` are computed so that up to six can be set
    apart).

    Raises
    ------
    AnsysImportError
        Unreadable file, or ``n_modes`` out of range.
    """
    mats = read_full(path)
    free = np.flatnonzero(~mats.constrained)
    if not 1 <= int(n_modes) < free.size - 7:
        raise AnsysImportError(f'{path}: n_modes: expected 1..{free.size - 8}, found {n_modes}')
    kff = mats.stiffness[free][:, free].tocsc()
    mff = mats.mass[free][:, free].tocsc()
    dm = mff.diagonal()
    sigma = -1e-7 * float(np.median(kff.diagonal()[dm > 0] / dm[dm > 0]))
    lu = spla.splu(
        (kff - sigma * mff).tocsc(),
        permc_spec='MMD_AT_PLUS_A',
        diag_pivot_thresh=0.0,
        options={'SymmetricMode': True},
    )
    op = spla.LinearOperator(kff.shape, matvec=lu.solve, dtype=float)
    lam = np.sort(
        spla.eigsh(
            kff,
            k=int(n_modes) + 6,
            M=mff,
            sigma=sigma,
            OPinv=op,
            return_eigenvectors=False,
            tol=1e-10,
        )
    )
    rigid = lam < 1e-3 * abs(sigma)
    elastic = lam[~rigid][: int(n_modes)]
    return AnsysModes(
        source=str(path),
        kind='full',
        frequencies_hz=np.sqrt(elastic) / (2 * np.pi),
        rigid_body_modes=int(rigid.sum()),
        node_ids=None,
        nodes=None,
        shapes=None,
        materials={},
        n_dofs=int(mats.constrained.size),
        n_constrained_dofs=int(mats.constrained.sum()),
    )


def import_modes(path: str | Path, n_modes: int = 10) -> AnsysModes:
    """``.rst`` → :func:`read_rst_modes`, ``.full`` → :func:`full_modes` (by suffix)."""
    suffix = Path(path).suffix.lower()
    if suffix == '.rst':
        return read_rst_modes(path)
    if suffix == '.full':
        return full_modes(path, n_modes)
    raise AnsysImportError(f'{path}: expected a .rst or .full file, found suffix {suffix!r}')


def modal_assurance(shapes_a: np.ndarray, shapes_b: np.ndarray) -> np.ndarray:
    """Modal assurance criterion ``MAC_ij = |a_iᵀ b_j|² / (a_iᵀ a_i · b_jᵀ b_j)``.

    Parameters
    ----------
    shapes_a, shapes_b : numpy.ndarray, shape (n, 3, ka) and (n, 3, kb)
        Mode shapes at the same nodes.

    Returns
    -------
    numpy.ndarray, shape (ka, kb)
    """
    a = shapes_a.reshape(-1, shapes_a.shape[-1])
    b = shapes_b.reshape(-1, shapes_b.shape[-1])
    num = (a.T @ b) ** 2
    return num / np.outer((a * a).sum(axis=0), (b * b).sum(axis=0))
