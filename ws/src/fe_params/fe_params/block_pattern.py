"""Sparsity pattern of a 3-component FE matrix, built once per mesh, stored by its upper half.

Global DOF ``3 s + c`` is component ``c`` of scalar DOF ``s``. Two scalar DOFs that share
an element couple through a 3x3 block, so the pattern is that of the scalar DOF graph:
one *slot* per scalar pair ``(r, c)``, ``r <= c``, that shares an element, sorted by
``(r, c)``. Element matrices are summed slot by slot (``numpy.bincount``, no
triplet-to-CSR conversion of the full matrix), and the matrix of the **free** DOFs is
written directly as CSR of its upper triangle: no ``[free][:, free]`` slicing.

Free DOFs are whole scalar DOFs (a clamp holds all three components). Keeping the scalar
order, a free DOF ``3 s + c`` becomes ``3 f(s) + c`` with ``f`` the rank of ``s`` among
the free scalar DOFs, so an upper-triangle slot stays one.

Row ``3 r + i`` of the upper-triangle CSR holds, for the ``k``-th slot ``(r, c)`` of
scalar row ``r`` (``k = 0`` is the diagonal slot ``(r, r)``), the entries
``(3 r + i, 3 c + j)`` at offset ``3 k + j − i``, for ``j >= i`` when ``k = 0``.
"""

import numpy as np
import scipy.sparse as sp


class BlockPattern:
    """The slot structure of the element DOF table ``element_dofs`` (ne, nb).

    Attributes
    ----------
    rows, cols : numpy.ndarray, shape (n_slots,)
        Scalar DOF pair of each slot, ``rows <= cols``, sorted.
    n_scalar : int
    """

    def __init__(self, element_dofs: np.ndarray, n_scalar: int):
        dofs = np.asarray(element_dofs, dtype=np.int64)
        self.n_scalar = int(n_scalar)
        self.n_elements, self.nb = dofs.shape
        a, b = np.divmod(np.arange(self.nb * self.nb), self.nb)
        ra, rb = dofs[:, a], dofs[:, b]
        # Each element pair (a, b) with s_a <= s_b lands in one slot: the other half of the
        # element matrix is its transpose, which the upper triangle does not store.
        self._keep = ra <= rb
        keys = ra[self._keep] * self.n_scalar + rb[self._keep]
        unique, self._slot = np.unique(keys, return_inverse=True)
        self._slot = self._slot.astype(np.int64).ravel()
        self.rows, self.cols = np.divmod(unique, self.n_scalar)
        self._offset = np.concatenate([[0], np.cumsum(self._keep.sum(axis=1))])

    @property
    def n_slots(self) -> int:
        return int(self.rows.size)

    def add(self, out: np.ndarray, start: int, values: np.ndarray) -> None:
        """Sum element values of elements ``start .. start + len(values)`` into ``out``.

        ``values`` has shape (m, nb, nb, *block) or (m, nb * nb, *block) (entry
        ``[e, a, b]`` couples local DOFs ``a`` and ``b``), ``out`` shape (n_slots, *block).
        """
        m = values.shape[0]
        flat = values.reshape(m, self.nb * self.nb, -1)[self._keep[start : start + m]]
        width = flat.shape[1]
        slots = self._slot[self._offset[start] : self._offset[start + m]]
        index = (slots[:, None] * width + np.arange(width)).ravel()
        out.reshape(-1)[:] += np.bincount(
            index, weights=flat.ravel(), minlength=self.n_slots * width
        )

    def free_index(self, free: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, int]:
        """(slot mask, new scalar index of every scalar DOF (-1 if fixed), n_free)."""
        if free is None:
            return (np.ones(self.n_slots, dtype=bool), np.arange(self.n_scalar), self.n_scalar)
        free = np.asarray(free, dtype=bool)
        index = np.where(free, np.cumsum(free) - 1, -1)
        return free[self.rows] & free[self.cols], index, int(free.sum())

    def upper_layout(self, free: np.ndarray | None = None) -> 'UpperLayout':
        """The upper-triangle CSR layout of the free DOFs (the last one is kept: a modal
        solve asks for its pattern before the values and again with them)."""
        free = None if free is None else np.asarray(free, dtype=bool)
        key = None if free is None else free.tobytes()
        cached = getattr(self, '_layout', None)
        if cached is None or cached[0] != key:
            cached = self._layout = (key, UpperLayout(self, free))
        return cached[1]

    def upper_csr(self, blocks: np.ndarray, free: np.ndarray | None = None) -> sp.csr_matrix:
        """Upper triangle (diagonal included) of the 3-component matrix of the free DOFs.

        Parameters
        ----------
        blocks : numpy.ndarray, shape (n_slots, 3, 3)
            Summed 3x3 blocks of every slot.
        free : numpy.ndarray of bool, shape (n_scalar,), optional
            Free scalar DOFs; all when ``None``.
        """
        return self.upper_layout(free).csr(blocks)

    def scalar_csr(self, values: np.ndarray, free: np.ndarray | None = None) -> sp.csr_matrix:
        """The full symmetric scalar matrix of the free scalar DOFs from slot values."""
        keep, index, n_free = self.free_index(free)
        r, c, v = index[self.rows[keep]], index[self.cols[keep]], values[keep]
        upper = sp.csr_matrix((v, (r, c)), shape=(n_free, n_free))
        return (upper + upper.T - sp.diags(upper.diagonal())).tocsr()


def symmetric_from_upper(upper: sp.csr_matrix) -> sp.csr_matrix:
    """``U + Uᵀ − diag(U)``: the full symmetric matrix of an upper-triangle CSR."""
    return (upper + upper.T - sp.diags(upper.diagonal())).tocsr()


def upper_matvec(upper: sp.csr_matrix, x: np.ndarray) -> np.ndarray:
    """``A x`` for the symmetric ``A`` stored as its upper triangle ``U``."""
    d = upper.diagonal()
    y = upper @ x + upper.T @ x
    return y - (d[:, None] * x if x.ndim == 2 else d * x)


class UpperLayout:
    """Where every slot's 3x3 block goes in the upper-triangle CSR of the free DOFs.

    Row ``3 r + i`` of slot ``k`` of scalar row ``r`` holds entry ``(i, j)`` at offset
    ``3 k + j − i`` (``j >= i`` on the diagonal slot, ``k = 0``). Built once per free set;
    :meth:`structure` is the pattern alone (what an ordering reads), :meth:`csr` the
    matrix of given blocks.
    """

    def __init__(self, pattern: BlockPattern, free: np.ndarray | None):
        keep, index, n_free = pattern.free_index(free)
        slots = np.flatnonzero(keep)
        r, c = index[pattern.rows[slots]], index[pattern.cols[slots]]
        length = np.bincount(r, minlength=n_free)
        start = np.concatenate([[0], np.cumsum(length)])
        k = np.arange(r.size) - start[r]
        row_length = (3 * length[:, None] - np.arange(3)).ravel()
        indptr = np.concatenate([[0], np.cumsum(row_length)])
        nnz = int(indptr[-1])
        itype = np.int32 if max(nnz, 3 * n_free) < 2**31 - 1 else np.int64
        self.shape = (3 * n_free, 3 * n_free)
        self.indptr = indptr.astype(itype)
        self.indices = np.empty(nnz, dtype=itype)
        off_diagonal = k > 0
        self._slots = {True: slots, False: slots[off_diagonal]}
        self._positions = []  # (i, j, all slots?, positions in data)
        for i in range(3):
            row_start = indptr[3 * r + i]
            for j in range(3):
                every = j >= i
                valid = slice(None) if every else off_diagonal
                pos = (row_start + 3 * k + (j - i))[valid]
                self.indices[pos] = 3 * c[valid] + j
                self._positions.append((i, j, every, pos))

    def structure(self) -> sp.csr_matrix:
        """The pattern, values zero."""
        return sp.csr_matrix(
            (np.zeros(self.indices.size), self.indices, self.indptr), shape=self.shape
        )

    def csr(self, blocks: np.ndarray) -> sp.csr_matrix:
        """The upper-triangle CSR of ``blocks`` (n_slots, 3, 3)."""
        data = np.empty(self.indices.size)
        for i, j, every, pos in self._positions:
            data[pos] = blocks[self._slots[every], i, j]
        return sp.csr_matrix((data, self.indices, self.indptr), shape=self.shape)
