"""Figure of the first mode shapes of a solid (the paper's Figure 3), matplotlib 3D.

Each panel shows the undeformed surface as a grey wireframe and the deformed surface
(``x + s φ``, ``s`` chosen so the largest displacement is a fixed fraction of the model
size) coloured by the displacement magnitude. Off-screen (Agg); no display needed.
"""

from pathlib import Path

import numpy as np

from fe_params.mesh import SolidMesh


def _surface_edges(faces: np.ndarray) -> np.ndarray:
    edges = np.concatenate(
        [
            np.stack([faces[:, i], faces[:, (i + 1) % faces.shape[1]]], axis=1)
            for i in range(faces.shape[1])
        ]
    )
    return np.unique(np.sort(edges, axis=1), axis=0)


def mode_shapes_figure(
    mesh: SolidMesh,
    shapes: np.ndarray,
    frequencies_hz,
    path: str | Path,
    *,
    title: str = '',
    scale_fraction: float = 0.12,
    n_modes: int = 6,
    dpi: int = 110,
) -> Path:
    """Draw up to ``n_modes`` mode shapes in a 2x3 grid and save a PNG.

    Parameters
    ----------
    mesh : SolidMesh
        The solid (its boundary faces are drawn).
    shapes : numpy.ndarray, shape (n_nodes, 3, k)
        Mode shapes at the mesh nodes.
    frequencies_hz : array_like, shape (k,)
    path : path
        Output PNG (written as given; callers write to a temporary name and rename).
    title : str
    scale_fraction : float
        Largest drawn displacement as a fraction of the bounding-box diagonal.

    Returns
    -------
    pathlib.Path
    """
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    faces = mesh.boundary_faces()
    edges = _surface_edges(faces)
    x = mesh.nodes
    lo, hi = x.min(axis=0), x.max(axis=0)
    size = float(np.linalg.norm(hi - lo))
    centre = 0.5 * (lo + hi)
    k = min(int(n_modes), shapes.shape[2])
    cols = 3
    rows = int(np.ceil(k / cols))
    fig = plt.figure(figsize=(4.2 * cols, 4.4 * rows))
    cmap = plt.get_cmap('jet')
    for m in range(k):
        phi = shapes[:, :, m]
        amp = np.linalg.norm(phi, axis=1)
        s = scale_fraction * size / max(float(amp.max()), 1e-300)
        xd = x + s * phi
        ax = fig.add_subplot(rows, cols, m + 1, projection='3d')
        ax.add_collection3d(
            Line3DCollection(x[edges], colors=(0.55, 0.55, 0.55), linewidths=0.25, alpha=0.6)
        )
        level = amp[faces].mean(axis=1) / max(float(amp.max()), 1e-300)
        poly = Poly3DCollection(xd[faces], facecolors=cmap(level), edgecolors='none', alpha=0.95)
        ax.add_collection3d(poly)
        half = 0.5 * size * (1 + scale_fraction)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=18, azim=-35)
        ax.locator_params(nbins=3)
        ax.set_title(
            f'({"abcdef"[m] if m < 6 else m + 1}) Mode {m + 1}: {frequencies_hz[m]:.4g} Hz',
            fontsize=10,
        )
        ax.tick_params(labelsize=6)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 1))
    fig.colorbar(sm, ax=fig.axes, shrink=0.5, label='|displacement| / max (per mode)')
    if title:
        fig.suptitle(title, fontsize=11)
    path = Path(path)
    fig.savefig(path, dpi=dpi, format='png')
    plt.close(fig)
    return path
