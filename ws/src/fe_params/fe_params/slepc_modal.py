"""Distributed modal solver: SLEPc Krylov–Schur with MUMPS Cholesky, under MPI.

Two halves in one module:

* :func:`solve` (the project's venv) writes one problem file (the free DOFs' mesh:
  vertex coordinates, tetrahedra, element DOFs renumbered, material, shift, rigid-body
  motions to deflate) and runs ``mpirun -n N python3 -m fe_params.slepc_modal PROBLEM
  RESULT`` with Debian's Python 3, whose ``python3-petsc4py``, ``python3-slepc4py`` and
  ``python3-mpi4py`` (PETSc/SLEPc 3.18, OpenMPI) PyPI has no binary wheels for. Only
  this module and :mod:`fe_params.fe_kernels` (numpy only) run there, found through
  ``PYTHONPATH``; the venv's numpy 2 and Debian's numpy 1.24 never meet.
* :func:`main` (each MPI rank) reads the problem file, assembles the block rows it owns
  (contiguous ranges of free scalar DOFs, numbered along the model's longest axis so a
  rank's elements are neighbours), stores ``K`` and ``M`` as symmetric block matrices
  (``SBAIJ``, 3x3 blocks, upper triangle) and solves ``K φ = ω² M φ`` with shift-invert
  about ``σ`` (MUMPS Cholesky of ``K − σM``), rigid-body motions deflated for a free
  structure. Rank 0 writes eigenvalues and vectors.

Across machines: pass an OpenMPI hostfile (``--hostfile``); every host needs the same
Debian packages, this checkout at the same path, and the work directory
(``TWIN_MPI_WORKDIR``, default a temporary directory) on a shared file system.
"""

import glob
import os
from pathlib import Path
import shlex
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

_PETSC_GLOB = '/usr/lib/petscdir/petsc*/*-real'
_SLEPC_GLOB = '/usr/lib/slepcdir/slepc*/*-real'
_DIST = 'lib/python3/dist-packages'


def mpi_runtime() -> dict | None:
    """``{'mpirun', 'python', 'env'}`` of the Debian MPI stack, or ``None`` if absent.

    Looked up by files only (nothing imported): ``mpirun``, Debian's ``python3``
    (``TWIN_MPI_PYTHON`` overrides), ``mpi4py`` and the real-scalar petsc4py/slepc4py.
    """
    mpirun = shutil.which('mpirun', path='/usr/bin:/usr/local/bin')
    python = os.environ.get('TWIN_MPI_PYTHON', '/usr/bin/python3')
    petsc = sorted(glob.glob(_PETSC_GLOB))
    slepc = sorted(glob.glob(_SLEPC_GLOB))
    have_mpi4py = Path('/usr/lib/python3/dist-packages/mpi4py').is_dir()
    if not (
        mpirun
        and Path(python).is_file()
        and petsc
        and slepc
        and have_mpi4py
        and Path(petsc[-1], _DIST, 'petsc4py').is_dir()
        and Path(slepc[-1], _DIST, 'slepc4py').is_dir()
    ):
        return None
    package_root = str(Path(__file__).resolve().parent.parent)
    return {
        'mpirun': mpirun,
        'python': python,
        'env': {
            'PETSC_DIR': petsc[-1],
            'SLEPC_DIR': slepc[-1],
            'PYTHONPATH': package_root,
            'OMP_NUM_THREADS': '1',
        },
    }


# Peak memory of one rank [bytes] ≈ C (n / 10⁵)^(4/3) / ranks + the rank's share of the
# matrices; C fitted to the measurements in docs/performance.md (FE section).
_RANK_BYTES_AT_1E5 = 0.9e9


def estimate_rank_bytes(n_dofs: int, ranks: int) -> float:
    """Estimated peak memory of one MPI rank solving ``n_dofs`` P2-solid DOFs [bytes]."""
    return _RANK_BYTES_AT_1E5 * (n_dofs / 1e5) ** (4.0 / 3.0) / ranks + 2e3 * n_dofs / ranks


def _axis_order(coords: np.ndarray) -> np.ndarray:
    """Order of points along the longest side of their bounding box."""
    axis = int(np.argmax(np.ptp(coords, axis=0)))
    return np.argsort(coords[:, axis], kind='stable')


def write_problem(
    path: Path, model, free: np.ndarray, n_modes: int, sigma: float, deflate: bool
) -> np.ndarray:
    """The problem file of :func:`main`; returns ``order`` (new index → free index)."""
    from fe_params.solid import SolidModelError, rigid_body_motions

    if not model.element.startswith('10-node tetrahedron') or 'curved' in model.element:
        raise SolidModelError(
            f'solver slepc: expected straight 10-node tetrahedra, found '
            f'{model.element} (use pardiso, cholmod or superlu)'
        )
    free_dofs = np.flatnonzero(free)
    order = _axis_order(model.dof_coords[free_dofs])  # new → free index
    new_of_scalar = -np.ones(free.size, dtype=np.int64)
    new_of_scalar[free_dofs[order]] = np.arange(order.size)
    element_dofs = new_of_scalar[model.element_dofs]
    sk = model.skfem_mesh
    data = {
        'points': np.ascontiguousarray(sk.p.T),
        'tets': np.ascontiguousarray(sk.t.T),
        'element_dofs': element_dofs,
        'n_free_scalar': np.array(order.size),
        'lame': np.array(model.material.lame),
        'density': np.array(model.material.density),
        'sigma': np.array(sigma),
        'n_modes': np.array(n_modes),
    }
    if deflate:
        rigid = rigid_body_motions(model).reshape(free.size, 3, -1)
        data['rigid'] = rigid[free_dofs[order]].reshape(3 * order.size, -1)
    np.savez(path, **data)
    return order


def solve(
    model,
    free: np.ndarray,
    n_modes: int,
    sigma: float,
    *,
    deflate: bool,
    ranks: int = 1,
    hostfile=None,
    log=None,
):
    """Run :func:`main` on ``ranks`` MPI ranks; returns what ``modal_analysis`` needs.

    Returns
    -------
    eigenvalues : numpy.ndarray, shape (n_modes,)
    vectors : numpy.ndarray, shape (n_free_dofs, n_modes)
        In the free-DOF order of :meth:`fe_params.solid.SolidModel.free_system`.
    n_deflated : int
        Rigid-body motions deflated.
    timings : dict
        ``assemble``, ``factor``, ``iterate`` of rank 0 and ``mpi`` (the whole run) [s].

    Raises
    ------
    fe_params.solver_backends.BackendError
        The MPI stack is missing, or the MPI run failed (its last lines in the message).
    """
    from fe_params.solver_backends import INSTALL, BackendError, available_memory_bytes

    runtime = mpi_runtime()
    if runtime is None:
        raise BackendError(
            f'solver slepc: not installed here; install it with: {INSTALL["slepc"]}'
        )
    n_free = 3 * int(free.sum())
    per_rank = estimate_rank_bytes(n_free, ranks)
    available = available_memory_bytes()
    on_this_host = per_rank * (ranks if hostfile is None else 1)
    if log is not None:
        log(
            f'[fe] slepc: ~{per_rank / 1e9:.1f} GB per rank estimated on {ranks} rank(s), '
            f'{available / 1e9:.1f} GB available here'
        )
    if on_this_host > available:
        need = int(np.ceil(estimate_rank_bytes(n_free, 1) / (0.8 * available)))
        raise BackendError(
            f'solver slepc: {n_free} DOFs need ~{on_this_host / 1e9:.1f} GB on '
            f'this machine, {available / 1e9:.1f} GB available: run on more '
            f'machines, e.g. --mpi {max(need, ranks + 1)} --hostfile FILE'
        )
    t0 = time.perf_counter()
    workdir = Path(tempfile.mkdtemp(prefix='twin-fe-mpi-', dir=os.environ.get('TWIN_MPI_WORKDIR')))
    try:
        problem, result = workdir / 'problem.npz', workdir / 'result.npz'
        order = write_problem(problem, model, free, n_modes, sigma, deflate)
        cmd = [runtime['mpirun'], '-n', str(int(ranks))]
        if os.geteuid() == 0:
            cmd.append('--allow-run-as-root')
        if ranks > len(os.sched_getaffinity(0)) and hostfile is None:
            cmd.append('--oversubscribe')
        if hostfile is not None:
            cmd += ['--hostfile', str(hostfile)]
        # A waiting rank yields its core instead of spinning: on a shared or oversubscribed
        # machine spinning ranks starve the rank they wait for.
        cmd += ['--mca', 'mpi_yield_when_idle', '1']
        for name in runtime['env']:
            cmd += ['-x', name]
        cmd += [runtime['python'], '-m', 'fe_params.slepc_modal', str(problem), str(result)]
        if log is not None:
            log(f'[fe] mpi: {shlex.join(cmd)}')
        env = {**os.environ, **runtime['env']}
        proc = subprocess.Popen(
            cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        tail = []
        for line in proc.stdout:
            line = line.rstrip()
            tail = (tail + [line])[-8:]
            if log is not None and line.startswith('[fe]'):
                log(line)
        if proc.wait() != 0 or not result.is_file():
            raise BackendError(
                f'solver slepc: mpirun exited with {proc.returncode}: ' + ' | '.join(tail)
            )
        out = np.load(result)
        vectors = np.empty_like(out['vectors'])
        rows = (3 * order[:, None] + np.arange(3)).ravel()
        vectors[rows] = out['vectors']
        timings = {
            k: float(v) for k, v in zip(out['timing_names'], out['timing_values'], strict=True)
        }
        timings['mpi'] = time.perf_counter() - t0
        n_deflated = 0 if not deflate else int(out['n_deflated'])
        return out['eigenvalues'], vectors, n_deflated, timings
    finally:
        shutil.rmtree(workdir, ignore_errors=True)


# --- MPI rank side (Debian python3, numpy 1.24, petsc4py, slepc4py) ---------------------


def _owned_blocks(data, lo: int, hi: int):
    """Block CSR (upper triangle) of ``K`` and ``M`` for block rows ``lo .. hi``."""
    from fe_params import fe_kernels

    dofs = data['element_dofs']
    touch = np.any((dofs >= lo) & (dofs < hi), axis=1)
    dofs = dofs[touch]
    tets = data['tets'][touch]
    lam, mu = (float(x) for x in data['lame'])
    n = int(data['n_free_scalar'])
    a, b = np.divmod(np.arange(100), 10)
    keys, values = [], []
    for start in range(0, dofs.shape[0], 16000):
        d = dofs[start : start + 16000]
        ke, volume = fe_kernels.tet_p2_stiffness_pairs(
            data['points'][tets[start : start + 16000]], lam, mu
        )
        me = fe_kernels.tet_p2_mass_blocks(volume, float(data['density'])).reshape(-1, 100)
        ra, rb = d[:, a], d[:, b]
        keep = (ra >= lo) & (ra < hi) & (rb >= ra)  # owned row, upper triangle, both free
        keys.append((ra[keep] - lo) * n + rb[keep])
        v = np.empty((int(keep.sum()), 10))
        v[:, :9] = ke.transpose(0, 2, 1)[keep]
        v[:, 9] = me[keep]
        values.append(v)
    keys = np.concatenate(keys)
    values = np.concatenate(values)
    unique, slot = np.unique(keys, return_inverse=True)
    slot = slot.ravel()
    summed = np.stack(
        [np.bincount(slot, weights=values[:, c], minlength=unique.size) for c in range(10)], axis=1
    )
    row, col = np.divmod(unique, n)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(row, minlength=hi - lo))])
    k_blocks = summed[:, :9].reshape(-1, 3, 3)
    m_blocks = summed[:, 9][:, None, None] * np.eye(3)
    return indptr, col, k_blocks, m_blocks


def main(argv=None) -> int:
    """One MPI rank: assemble owned rows, solve with SLEPc, rank 0 writes the result."""
    import petsc4py

    petsc4py.init(
        sys.argv[:1] + ['-st_pc_factor_mat_solver_type', 'mumps', '-mat_mumps_icntl_7', '5']
    )
    from petsc4py import PETSc
    from slepc4py import SLEPc

    problem, result = (argv or sys.argv[1:])[:2]
    comm = PETSc.COMM_WORLD
    rank, size = comm.getRank(), comm.getSize()

    def say(text):
        if rank == 0:
            print(f'[fe] {text}', flush=True)

    timings = {}
    t0 = time.perf_counter()
    data = np.load(problem)
    n = int(data['n_free_scalar'])
    lo, hi = rank * n // size, (rank + 1) * n // size
    indptr, col, k_blocks, m_blocks = _owned_blocks(data, lo, hi)
    sizes = ((3 * (hi - lo), 3 * n), (3 * (hi - lo), 3 * n))
    pi = PETSc.IntType
    matrices = []
    for blocks in (k_blocks, m_blocks):
        mat = PETSc.Mat().createSBAIJ(
            sizes,
            3,
            csr=(indptr.astype(pi), col.astype(pi), np.ascontiguousarray(blocks).ravel()),
            comm=comm,
        )
        mat.assemble()
        matrices.append(mat)
    stiffness, mass = matrices
    comm.tompi4py().Barrier()
    timings['assemble'] = time.perf_counter() - t0
    say(
        f'assemble: {timings["assemble"]:.2f} s  {size} ranks, {3 * n} free DOFs, '
        f'{3 * (hi - lo)} on rank 0'
    )
    sigma = float(data['sigma'])
    eps = SLEPc.EPS().create(comm)
    eps.setOperators(stiffness, mass)
    eps.setProblemType(SLEPc.EPS.ProblemType.GHEP)
    eps.setDimensions(int(data['n_modes']))
    eps.setWhichEigenpairs(SLEPc.EPS.Which.TARGET_MAGNITUDE)
    eps.setTarget(sigma)
    eps.setTolerances(1e-10, 500)
    st = eps.getST()
    st.setType(SLEPc.ST.Type.SINVERT)
    st.setShift(sigma)
    st.setMatStructure(PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
    ksp = st.getKSP()
    ksp.setType(PETSc.KSP.Type.PREONLY)
    ksp.getPC().setType(PETSc.PC.Type.CHOLESKY)
    n_deflated = 0
    if 'rigid' in data.files:
        rigid = data['rigid'][3 * lo : 3 * hi]
        space = []
        for c in range(rigid.shape[1]):
            v = stiffness.createVecRight()
            v.setArray(np.ascontiguousarray(rigid[:, c]))
            space.append(v)
        eps.setDeflationSpace(space)
        n_deflated = len(space)
    eps.setFromOptions()
    t0 = time.perf_counter()
    eps.setUp()
    timings['factor'] = time.perf_counter() - t0
    say(f'factor: {timings["factor"]:.2f} s  MUMPS Cholesky of K - sigma M')
    t0 = time.perf_counter()
    eps.solve()
    timings['iterate'] = time.perf_counter() - t0
    k = int(data['n_modes'])
    nconv = eps.getConverged()
    say(
        f'iterate: {timings["iterate"]:.2f} s  Krylov-Schur, {nconv} converged, '
        f'{eps.getIterationNumber()} restarts'
    )
    if nconv < k:
        say(f'error: expected {k} converged modes, found {nconv}')
        return 1
    vr = stiffness.createVecRight()
    values, vectors = [], []
    for i in range(k):
        values.append(eps.getEigenpair(i, vr).real)
        scatter, whole = PETSc.Scatter.toZero(vr)
        scatter.scatter(vr, whole, PETSc.InsertMode.INSERT, PETSc.ScatterMode.FORWARD)
        if rank == 0:
            vectors.append(whole.getArray().copy())
        scatter.destroy()
        whole.destroy()
    if rank == 0:
        names = sorted(timings)
        np.savez(
            result,
            eigenvalues=np.array(values),
            vectors=np.column_stack(vectors),
            n_deflated=np.array(n_deflated),
            timing_names=np.array(names),
            timing_values=np.array([timings[x] for x in names]),
        )
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
