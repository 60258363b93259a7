"""Sparse SPD factorisations behind the FE solvers: PARDISO, CHOLMOD, SuperLU (+ SLEPc).

The modal solver (shift-invert Lanczos, :func:`fe_params.solid.modal_analysis`) and the
static solver need ``A x = b`` for the symmetric positive definite ``A = K − σ M`` many
times with one ``A``: each backend factorises ``A`` once and solves with the factor.
``A`` arrives as the CSR of its **upper triangle** (:mod:`fe_params.block_pattern`), which
is what PARDISO (matrix type 2, real SPD) and CHOLMOD read; SuperLU gets the full matrix.

* ``pardiso``: Intel MKL PARDISO through the MKL runtime of the ``mkl`` wheel (found by
  ``pypardiso``), called directly: SPD Cholesky (mtype 2), METIS ordering, zero-based
  indices, two-level parallel factorisation; the analysis (ordering and symbolic
  factorisation, phase 11) reads only the sparsity pattern, so it can run on a thread
  while the matrix values are still being computed (:func:`start_analysis`); then one
  numerical factorisation (phase 22) and solves with phase 33; threads = usable cores
  from :data:`THREADED_MIN_DOFS` on (one thread below: faster on a shared machine).
* ``cholmod``: SuiteSparse CHOLMOD (``scikit-sparse`` 0.4.16, built against Debian's
  ``libsuitesparse-dev``): supernodal Cholesky.
* ``superlu``: SciPy's SuperLU in symmetric mode (always there; slow and memory-hungry
  beyond ~10⁵ DOFs).
* ``slepc``: not a factorisation: SLEPc Krylov–Schur with MUMPS Cholesky under MPI, a
  separate solver (:mod:`fe_params.slepc_modal`).

``auto`` (:func:`choose`) takes the first installed of pardiso, cholmod, superlu whose
memory estimate (:func:`estimate_factor_bytes`) fits in the available memory, and says
which; it never picks SuperLU above :data:`SUPERLU_WARN_DOFS` without saying how much
slower it is and what to install.
"""

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
import ctypes
import importlib.util
import os
import time

import numpy as np
import scipy.sparse as sp

BACKENDS = ('pardiso', 'cholmod', 'superlu', 'slepc')
CHOICES = ('auto', *BACKENDS)
SERIAL = ('pardiso', 'cholmod', 'superlu')
INSTALL = {
    'pardiso': 'pip install pypardiso==0.4.7 mkl==2026.2.2 (requirements.txt; scripts/setup '
    'installs them)',
    'cholmod': 'apt-get install -y libsuitesparse-dev && pip install scikit-sparse==0.4.16',
    'superlu': 'scipy (requirements.txt)',
    'slepc': 'apt-get install -y python3-petsc4py python3-slepc4py python3-mpi4py '
    '(scripts/setup does it when run as root)',
}
SUPERLU_WARN_DOFS = 100_000
THREADED_MIN_DOFS = 100_000
# Peak factor memory [bytes] ≈ C (n / 10⁵)^1.45: PARDISO's own reports on the arm meshes
# (docs/performance.md, FE section) grow as n^1.45 (nested dissection in 3D: n^(4/3) and up).
_FILL_EXPONENT = 1.45
_FACTOR_BYTES_AT_1E5 = {'pardiso': 0.5e9, 'cholmod': 0.55e9, 'superlu': 2.5e9}
_MEMORY_HEADROOM = 0.8

Log = Callable[[str], None] | None


class BackendError(ValueError):
    """An unknown, missing or unsuitable solver backend."""


def usable_cores() -> int:
    """Cores this process may run on (the affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def available_memory_bytes() -> int:
    """``MemAvailable`` of /proc/meminfo (all of physical memory when unreadable)."""
    try:
        with open('/proc/meminfo') as fh:
            for line in fh:
                if line.startswith('MemAvailable:'):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')


def is_installed(name: str) -> bool:
    """Whether backend ``name`` can run here (without importing it)."""
    if name == 'pardiso':
        return importlib.util.find_spec('pypardiso') is not None
    if name == 'cholmod':
        return importlib.util.find_spec('sksparse') is not None
    if name == 'superlu':
        return True
    if name == 'slepc':
        from fe_params.slepc_modal import mpi_runtime

        return mpi_runtime() is not None
    raise BackendError(f'solver: expected one of {", ".join(CHOICES)}, found {name!r}')


def require(name: str) -> None:
    """Raise one line naming what to install when backend ``name`` is missing."""
    if not is_installed(name):
        raise BackendError(f'solver {name}: not installed here; install it with: {INSTALL[name]}')


def estimate_factor_bytes(n_dofs: int, backend: str) -> float:
    """Peak memory of factorising ``n_dofs`` P2-solid DOFs with ``backend`` [bytes]."""
    return _FACTOR_BYTES_AT_1E5[backend] * (n_dofs / 1e5) ** _FILL_EXPONENT


def choose(solver: str, n_dofs: int, log: Log = None) -> str:
    """The backend that runs: ``solver`` itself (checked installed) or auto's pick.

    Raises
    ------
    BackendError
        Unknown name, a named backend that is not installed, or (auto) no installed
        serial backend whose estimate fits in memory (the message says how much is
        needed, per MPI rank too).
    """
    if solver not in CHOICES:
        raise BackendError(f'solver: expected one of {", ".join(CHOICES)}, found {solver!r}')
    if solver != 'auto':
        require(solver)
        return solver
    free = available_memory_bytes()
    skipped = []
    for name in SERIAL:
        if not is_installed(name):
            skipped.append(f'{name} not installed ({INSTALL[name]})')
            continue
        need = estimate_factor_bytes(n_dofs, name)
        if need > _MEMORY_HEADROOM * free:
            skipped.append(f'{name} needs ~{need / 1e9:.1f} GB')
            continue
        if log is not None:
            why = f' ({"; ".join(skipped)})' if skipped else ''
            log(
                f'[fe] solver auto: {name}, ~{need / 1e9:.1f} GB estimated of '
                f'{free / 1e9:.1f} GB available{why}'
            )
            if name == 'superlu' and n_dofs > SUPERLU_WARN_DOFS:
                log(
                    f'[fe] warning: superlu on {n_dofs} DOFs is ~30x slower than pardiso: '
                    f'{INSTALL["pardiso"]}'
                )
        return name
    need = estimate_factor_bytes(n_dofs, 'pardiso')
    raise BackendError(
        f'solver auto: {n_dofs} DOFs need ~{need / 1e9:.1f} GB to factorise, '
        f'{free / 1e9:.1f} GB available ({"; ".join(skipped)}); run the slepc backend on '
        f'more machines: twin fe modal --solver slepc --mpi N --hostfile FILE '
        f'(~{need / 1e9 / 2:.1f} GB per rank at N = 2)'
    )


class Factorisation:
    """A factorised SPD matrix; ``solve(b)`` returns ``A⁻¹ b`` for (n,) or (n, m) ``b``.

    Attributes
    ----------
    backend : str
    n : int
    factor_nnz : int or None
        Non-zeros of the factor, where the backend reports them.
    factor_bytes : float or None
        Memory held by the factor [bytes], where the backend reports it.
    """

    backend = ''

    def __init__(self, n: int):
        self.n = n
        self.factor_nnz: int | None = None
        self.factor_bytes: float | None = None
        self.calls = 0

    def solve(self, b: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        """Release the factor's memory."""


class _SuperLU(Factorisation):
    backend = 'superlu'

    def __init__(self, upper: sp.csr_matrix):
        import scipy.sparse.linalg as spla

        from fe_params.block_pattern import symmetric_from_upper

        super().__init__(upper.shape[0])
        self.lu = spla.splu(
            symmetric_from_upper(upper).tocsc(),
            permc_spec='MMD_AT_PLUS_A',
            diag_pivot_thresh=0.0,
            options={'SymmetricMode': True},
        )
        self.factor_nnz = int(self.lu.L.nnz + self.lu.U.nnz)
        self.factor_bytes = 12.0 * self.factor_nnz

    def solve(self, b):
        self.calls += 1
        return self.lu.solve(np.asarray(b, dtype=float))


class _Cholmod(Factorisation):
    backend = 'cholmod'

    def __init__(self, upper: sp.csr_matrix):
        from sksparse.cholmod import cholesky

        super().__init__(upper.shape[0])
        # The upper triangle in CSR is the lower triangle in CSC: CHOLMOD reads that one.
        lower = sp.csc_matrix((upper.data, upper.indices, upper.indptr), shape=upper.shape)
        self.factor = cholesky(lower, ordering_method='metis')
        self.factor_nnz = int(self.factor.L().nnz) if upper.shape[0] < 50_000 else None

    def solve(self, b):
        self.calls += 1
        return self.factor(np.asarray(b, dtype=float))


class _Pardiso(Factorisation):
    """MKL PARDISO, real SPD (mtype 2) on the upper triangle, zero-based CSR.

    Construction runs the analysis (phase 11) of ``upper``'s sparsity pattern, whose
    values it does not read; :meth:`factor` the numerical factorisation (phase 22) with
    the values of that pattern.
    """

    backend = 'pardiso'
    _MTYPE_SPD = 2

    def __init__(
        self, upper: sp.csr_matrix, threads: int | None = None, iparm: dict | None = None
    ):
        from pypardiso.pardiso_wrapper import PyPardisoSolver

        super().__init__(upper.shape[0])
        if upper.nnz >= 2**31 - 1:
            raise BackendError(
                f'solver pardiso: {upper.nnz} non-zeros exceed the 32-bit '
                f'interface; use --solver slepc on several ranks'
            )
        lib = PyPardisoSolver().libmkl  # locates mkl_rt of the mkl wheel
        if threads is None:
            # Threads pay off on large factors only; on a busy machine a small solve on
            # several threads is several times slower than on one.
            threads = usable_cores() if self.n >= THREADED_MIN_DOFS else 1
        lib.MKL_Set_Num_Threads(ctypes.c_int(threads))
        self._pardiso = lib.pardiso
        self._pardiso.restype = None
        self._pt = np.zeros(64, dtype=np.int64)
        self._iparm = np.zeros(64, dtype=np.int32)
        self._iparm[0] = 1  # iparm(1): our values below, defaults elsewhere
        self._iparm[1] = 2  # iparm(2): METIS nested dissection
        self._iparm[17] = -1  # iparm(18): report non-zeros of the factor
        # iparm(24): two-level parallel factorisation; at 456k DOFs on 2 threads 81 and 73 s
        # of CPU against 90 and 88 s of the default in two pairs of runs (0.5 % more fill).
        self._iparm[23] = 1
        # iparm(25) = 2: the other parallel forward/backward substitution; at 456k DOFs on 2
        # threads a solve took 0.27-0.30 s against 0.30-0.35 s (medians of 8, alternated).
        self._iparm[24] = 2
        self._iparm[34] = 1  # iparm(35): zero-based ia, ja
        for index, value in (iparm or {}).items():
            self._iparm[index] = value
        # Hold the arrays PARDISO reads for the factor's lifetime (phase 33 reads them).
        self._data = np.ascontiguousarray(upper.data, dtype=np.float64)  # not read by phase 11
        self._indptr = np.ascontiguousarray(upper.indptr, dtype=np.int32)
        self._indices = np.ascontiguousarray(upper.indices, dtype=np.int32)
        self._perm = np.zeros(1, dtype=np.int32)
        t0 = time.perf_counter()
        self._call(11, np.zeros((self.n, 1), order='F'))
        self.analysis_s = time.perf_counter() - t0
        self.factor_nnz = int(self._iparm[17])
        # iparm(15..17) [kB]: analysis peak; permanent; factorisation and solve.
        peak_kb = max(int(self._iparm[14]), int(self._iparm[15]) + int(self._iparm[16]))
        self.factor_bytes = 1024.0 * peak_kb

    def factor(self, data: np.ndarray) -> '_Pardiso':
        """Numerical factorisation (phase 22) with ``data``, the values of the analysed
        pattern (CSR order); returns ``self``."""
        if data.shape != self._indices.shape:
            raise BackendError(
                f'solver pardiso: {data.size} values for an analysed pattern of '
                f'{self._indices.size} non-zeros'
            )
        self._data = np.ascontiguousarray(data, dtype=np.float64)
        self._call(22, np.zeros((self.n, 1), order='F'))
        return self

    def _call(self, phase: int, b: np.ndarray) -> np.ndarray:
        x = np.zeros_like(b)
        error = ctypes.c_int32(0)
        i32 = ctypes.POINTER(ctypes.c_int32)
        f64 = ctypes.c_void_p
        self._pardiso(
            self._pt.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
            ctypes.byref(ctypes.c_int32(1)),
            ctypes.byref(ctypes.c_int32(1)),
            ctypes.byref(ctypes.c_int32(self._MTYPE_SPD)),
            ctypes.byref(ctypes.c_int32(phase)),
            ctypes.byref(ctypes.c_int32(self.n)),
            ctypes.c_void_p(self._data.ctypes.data),
            self._indptr.ctypes.data_as(i32),
            self._indices.ctypes.data_as(i32),
            self._perm.ctypes.data_as(i32),
            ctypes.byref(ctypes.c_int32(b.shape[1])),
            self._iparm.ctypes.data_as(i32),
            ctypes.byref(ctypes.c_int32(0)),
            f64(b.ctypes.data),
            f64(x.ctypes.data),
            ctypes.byref(error),
        )
        if error.value != 0:
            what = {
                -4: 'zero pivot: the matrix is not positive definite (a free mechanism?)',
                -2: 'not enough memory',
            }.get(error.value, 'see the MKL PARDISO manual')
            raise BackendError(
                f'solver pardiso: phase {phase} failed with error {error.value} ({what})'
            )
        return x

    def solve(self, b):
        self.calls += 1
        b = np.asarray(b, dtype=np.float64)
        x = self._call(33, np.asfortranarray(b.reshape(self.n, -1)))
        return x.reshape(b.shape)

    def close(self):
        if self._pt.any():
            self._call(-1, np.zeros((self.n, 1), order='F'))
            self._pt[:] = 0

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: MKL may be gone already
            pass


def _check_serial(backend: str) -> None:
    if backend not in SERIAL:
        raise BackendError(
            f'solver {backend}: expected one of {", ".join(SERIAL)} for a factorisation'
        )
    require(backend)


def start_analysis(backend: str, structure: sp.csr_matrix) -> 'Future | None':
    """Start ``backend``'s analysis of the upper-triangle pattern ``structure`` (its
    values are not read) on a thread: a future of the analysed factorisation to pass to
    :func:`factorise`, or None for a backend without a separate analysis (cholmod,
    superlu). PARDISO's analysis runs in MKL, without Python's lock, so the caller's
    thread can compute the values meanwhile."""
    _check_serial(backend)
    if backend != 'pardiso':
        return None
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix='fe-analysis')
    future = pool.submit(_Pardiso, structure)
    pool.shutdown(wait=False)
    return future


def factorise(
    backend: str,
    upper: sp.csr_matrix,
    log: Log = None,
    timings: dict | None = None,
    analysis: 'Future | None' = None,
) -> Factorisation:
    """Factorise the SPD matrix given by its upper-triangle CSR with ``backend``;
    ``analysis``: :func:`start_analysis` of ``upper``'s pattern, waited for here.

    ``timings['factor']`` gets the time spent here (for an analysis started earlier: the
    wait for it plus the numerical factorisation); ``timings['analysis']`` the
    analysis's own time (PARDISO).

    Raises
    ------
    BackendError
        A backend that is not installed, ``slepc`` (not a factorisation), or a failed
        factorisation (not positive definite, out of memory).
    """
    _check_serial(backend)
    t0 = time.perf_counter()
    if backend == 'pardiso':
        analysed = analysis.result() if analysis is not None else _Pardiso(upper)
        fact = analysed.factor(upper.data)
    else:
        fact = {'cholmod': _Cholmod, 'superlu': _SuperLU}[backend](upper)
    elapsed = time.perf_counter() - t0
    analysis_s = getattr(fact, 'analysis_s', None)
    if timings is not None:
        timings['factor'] = timings.get('factor', 0.0) + elapsed
        if analysis_s is not None:
            timings['analysis'] = timings.get('analysis', 0.0) + analysis_s
    if log is not None:
        fill = '' if fact.factor_nnz is None else f', factor nnz {fact.factor_nnz}'
        mem = '' if fact.factor_bytes is None else f', ~{fact.factor_bytes / 1e9:.2f} GB'
        ahead = (
            f' (analysis {analysis_s:.2f} s, begun before the values)'
            if analysis is not None and analysis_s is not None
            else ''
        )
        log(
            f'[fe] factor: {elapsed:.2f} s{ahead}  {backend}, {fact.n} DOFs, matrix nnz '
            f'{upper.nnz} (upper){fill}{mem}'
        )
    return fact
