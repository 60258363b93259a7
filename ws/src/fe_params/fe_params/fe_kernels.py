"""Element kernels of linear elasticity, batched over elements (numpy only).

Pure numpy, no SciPy and no scikit-fem, so that the MPI ranks of the SLEPc backend
(:mod:`fe_params.slepc_modal`, run by Debian's Python with its own numpy) assemble with
exactly the code the serial path uses.

Equations, isotropic material with Lamé constants ``λ, μ``, basis functions ``φ_a``:

* ``A_{a i, b j} = Σ_q w_q ∂_i φ_a ∂_j φ_b`` (quadrature weights include ``|det J|``);
* stiffness ``K_{a i, b j} = λ A_{a i, b j} + μ A_{a j, b i} + μ δ_ij Σ_k A_{a k, b k}``,
  i.e. ``∫ λ (∇·u)(∇·v) + 2μ ε(u):ε(v) dV`` for ``u = φ_b e_j``, ``v = φ_a e_i``;
* scalar consistent mass ``m_ab = ρ Σ_q w_q φ_a φ_b`` (``M = m ⊗ I₃``).

Straight-sided 10-node tetrahedra (P2) get their gradients in closed form from the
barycentric coordinates ``λ_k`` (constant ``∇λ_k`` per element):
``∇φ_k = (4λ_k − 1) ∇λ_k`` at the corners, ``∇φ_kl = 4 (λ_k ∇λ_l + λ_l ∇λ_k)`` on the
edges, integrated exactly with the 4-point rule (degree 2); their mass matrix is exact:
``m = ρ V m̂`` with ``m̂`` from ``∫ λ^α dV = 6 V α! / (|α| + 3)!``.
"""

from math import factorial

import numpy as np

# Edges of the P2 tetrahedron in scikit-fem's (and VTK's) local order.
TET_P2_EDGES = ((0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3))
_A4 = 0.5854101966249685
_B4 = 0.1381966011250105
# 4-point Gauss rule on the tetrahedron (barycentric points, weights sum to 1).
_TET_POINTS = np.array(
    [[_A4, _B4, _B4, _B4], [_B4, _A4, _B4, _B4], [_B4, _B4, _A4, _B4], [_B4, _B4, _B4, _A4]]
)


def _p2_polynomials():
    """Each P2 basis function as {barycentric exponent tuple: coefficient}."""
    out = []
    for k in range(4):
        sq = [0, 0, 0, 0]
        sq[k] = 2
        one = [0, 0, 0, 0]
        one[k] = 1
        out.append({tuple(sq): 2.0, tuple(one): -1.0})  # λ_k (2 λ_k − 1)
    for a, b in TET_P2_EDGES:
        e = [0, 0, 0, 0]
        e[a] = e[b] = 1
        out.append({tuple(e): 4.0})  # 4 λ_a λ_b
    return out


def _reference_p2_mass() -> np.ndarray:
    """``m̂_ab = (1/V) ∫ φ_a φ_b dV`` of a straight P2 tetrahedron, exact, (10, 10)."""
    polys = _p2_polynomials()
    m = np.zeros((10, 10))
    for a, pa in enumerate(polys):
        for b, pb in enumerate(polys):
            total = 0.0
            for ea, ca in pa.items():
                for eb, cb in pb.items():
                    alpha = [x + y for x, y in zip(ea, eb, strict=True)]
                    total += (
                        ca
                        * cb
                        * 6.0
                        * np.prod([factorial(x) for x in alpha])
                        / factorial(sum(alpha) + 3)
                    )
            m[a, b] = total
    return m


TET_P2_MASS = _reference_p2_mass()


def _integral(poly: dict) -> float:
    """``(1/V) ∫ p dV`` of a polynomial in barycentric coordinates."""
    return sum(
        c * 6.0 * np.prod([factorial(x) for x in alpha]) / factorial(sum(alpha) + 3)
        for alpha, c in poly.items()
    )


def _times(p: dict, q: dict) -> dict:
    out: dict = {}
    for ea, ca in p.items():
        for eb, cb in q.items():
            key = tuple(x + y for x, y in zip(ea, eb, strict=True))
            out[key] = out.get(key, 0.0) + ca * cb
    return out


def _reference_p2_gradients() -> np.ndarray:
    """``G[a b, k l] = (1/V) ∫ c_ak c_bl dV`` where ``∇φ_a = Σ_k c_ak ∇λ_k``, (100, 16)."""
    unit = [tuple(int(i == k) for i in range(4)) for k in range(4)]
    zero = (0, 0, 0, 0)
    coeff = [[{} for _ in range(4)] for _ in range(10)]
    for k in range(4):
        coeff[k][k] = {unit[k]: 4.0, zero: -1.0}  # ∇(λ(2λ − 1)) = (4λ − 1)∇λ
    for j, (a, b) in enumerate(TET_P2_EDGES):
        coeff[4 + j][a] = {unit[b]: 4.0}  # ∇(4 λ_a λ_b) = 4 λ_b ∇λ_a + 4 λ_a ∇λ_b
        coeff[4 + j][b] = {unit[a]: 4.0}
    g = np.zeros((10, 10, 4, 4))
    for a in range(10):
        for b in range(10):
            for k in range(4):
                for m in range(4):
                    if coeff[a][k] and coeff[b][m]:
                        g[a, b, k, m] = _integral(_times(coeff[a][k], coeff[b][m]))
    return g.reshape(100, 16)


TET_P2_GRADIENTS = _reference_p2_gradients()
_BLOCK_TRANSPOSE = [0, 3, 6, 1, 4, 7, 2, 5, 8]


def tet_p2_stiffness_pairs(
    corners: np.ndarray, lam: float, mu: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact stiffness of straight P2 tetrahedra by local DOF pair, and their volumes.

    ``A_{a i, b j} = V Σ_kl G[a b, k l] ∂_i λ_k ∂_j λ_l``; ``K`` (module docstring) is
    linear in ``O[k l, i j] = ∂_i λ_k ∂_j λ_l``, so ``λ``, ``μ`` are folded into ``O``
    first and all elements take one matrix product with ``G``.

    Returns
    -------
    stiffness : numpy.ndarray, shape (ne, 9, 100)
        ``K[e, 3 i + j, 10 a + b]``.
    volume : numpy.ndarray, shape (ne,)
    """
    glam, volume = tet_barycentric_gradients(corners)
    ne = corners.shape[0]
    outer = (glam[:, :, None, :, None] * glam[:, None, :, None, :]).reshape(ne, 16, 9)
    folded = lam * outer + mu * outer[:, :, _BLOCK_TRANSPOSE]
    trace = outer[:, :, 0] + outer[:, :, 4] + outer[:, :, 8]
    for d in (0, 4, 8):
        folded[:, :, d] += mu * trace
    folded *= volume[:, None, None]
    ke = np.ascontiguousarray(folded.transpose(0, 2, 1)).reshape(ne * 9, 16) @ TET_P2_GRADIENTS.T
    return ke.reshape(ne, 9, 100), volume


def tet_barycentric_gradients(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``∇λ_k`` (ne, 4, 3) and volume (ne,) of straight tetrahedra from corners (ne, 4, 3)."""
    jac = np.stack(
        [
            corners[:, 1] - corners[:, 0],
            corners[:, 2] - corners[:, 0],
            corners[:, 3] - corners[:, 0],
        ],
        axis=2,
    )  # columns: edge vectors
    det = np.linalg.det(jac)
    inv = np.linalg.inv(jac)  # rows: ∇λ_1, ∇λ_2, ∇λ_3
    grad = np.empty((corners.shape[0], 4, 3))
    grad[:, 1:] = inv
    grad[:, 0] = -inv.sum(axis=1)
    return grad, np.abs(det) / 6.0


def tet_p2_gradients(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P2 basis gradients at the 4 Gauss points (ne, 4, 10, 3) and weights (ne, 4)."""
    glam, volume = tet_barycentric_gradients(corners)
    lam = _TET_POINTS  # (nq, 4)
    grads = np.empty((corners.shape[0], lam.shape[0], 10, 3))
    for k in range(4):
        grads[:, :, k] = (4.0 * lam[:, k] - 1.0)[None, :, None] * glam[:, None, k]
    for j, (a, b) in enumerate(TET_P2_EDGES):
        grads[:, :, 4 + j] = 4.0 * (
            lam[:, a][None, :, None] * glam[:, None, b]
            + lam[:, b][None, :, None] * glam[:, None, a]
        )
    return grads, np.repeat(volume[:, None] / 4.0, 4, axis=1)


def stiffness_blocks(grads: np.ndarray, weights: np.ndarray, lam: float, mu: float) -> np.ndarray:
    """Element stiffness ``K[e, a, i, b, j]`` (module docstring), shape (ne, nb, 3, nb, 3).

    Parameters
    ----------
    grads : numpy.ndarray, shape (ne, nq, nb, 3)
        Basis gradients at the quadrature points.
    weights : numpy.ndarray, shape (ne, nq)
        Quadrature weights times ``|det J|``.
    lam, mu : float
        Lamé constants.
    """
    ne, nq, nb = grads.shape[:3]
    g = grads.reshape(ne, nq, 3 * nb)
    a = np.matmul((g * weights[:, :, None]).transpose(0, 2, 1), g).reshape(ne, nb, 3, nb, 3)
    lap = a[:, :, 0, :, 0] + a[:, :, 1, :, 1] + a[:, :, 2, :, 2]
    ke = lam * a
    ke += mu * np.swapaxes(a, 2, 4)
    for i in range(3):
        ke[:, :, i, :, i] += mu * lap
    return ke


def mass_blocks(values: np.ndarray, weights: np.ndarray, density: float) -> np.ndarray:
    """Scalar element mass ``m[e, a, b] = ρ Σ_q w φ_a φ_b``, (ne, nb, nb).

    ``values`` (ne, nq, nb) basis values at the quadrature points, ``weights`` (ne, nq).
    """
    return np.matmul((values * weights[:, :, None]).transpose(0, 2, 1), values) * density


def tet_p2_mass_blocks(volume: np.ndarray, density: float) -> np.ndarray:
    """Exact scalar mass of straight P2 tetrahedra, ``ρ V m̂``, (ne, 10, 10)."""
    return (density * volume)[:, None, None] * TET_P2_MASS[None]
