"""Worker processes: how many (``jobs="auto"``), and one BLAS thread per process (the
`--jobs` and Dask workers and the in-process fit).

Several processes whose BLAS pools busy-wait on the same cores slow each other down many times
over, and a different thread count sums in a different order (results ~1 ulp apart). Setting
the thread counts in the environment before the workers start covers the libraries they load;
:func:`pin_blas_threads` covers the ones already loaded (forked workers).
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

from .errors import InputError

#: environment variables that size the BLAS/OpenMP thread pools of a new process
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


@contextmanager
def single_blas_thread_env():
    """*_NUM_THREADS=1 inside the block, for the processes started in it; restored after."""
    old = {v: os.environ.get(v) for v in THREAD_VARS}
    os.environ.update({v: "1" for v in THREAD_VARS})
    try:
        yield
    finally:
        for v, val in old.items():
            if val is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = val


def pin_loaded_blas_threads() -> None:
    """One thread in the BLAS libraries already loaded in this process (numpy's, in a
    worker forked inside :func:`single_blas_thread_env`, which sizes any loaded later: a
    scipy imported by a fit reads *_NUM_THREADS=1 when it loads). What the ``--jobs``
    workers run at start, instead of :func:`pin_blas_threads`' import of scipy.linalg,
    which a CSV fit never needs. Best effort."""
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # noqa: BLE001 - best effort
        pass


def pin_blas_threads() -> None:
    """One thread in every BLAS library loaded in this process (threadpoolctl acts only on
    libraries already loaded, hence scipy.linalg first). Best effort."""
    try:
        import scipy.linalg  # noqa: F401
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except Exception:  # noqa: BLE001 - best effort
        pass


@contextmanager
def one_blas_thread():
    """One BLAS thread inside the block, in this process: the in-process fit then does the
    same arithmetic as the pinned workers, so rows are bitwise the same for every --jobs and
    --dask (a two-thread BLAS sums in another order: ~1 ulp apart). The libraries loaded
    already are pinned (threadpoolctl), and *_NUM_THREADS=1 sizes those loaded inside the
    block (scipy's, should a fit import it), so a fit that needs only numpy never imports
    scipy.linalg for this. Best effort."""
    with single_blas_thread_env():
        try:
            from threadpoolctl import threadpool_limits
        except Exception:  # noqa: BLE001 - best effort
            yield
            return
        with threadpool_limits(1):
            yield


#: work units (files of a folder, else curves) each worker of ``jobs="auto"`` gets at least:
#: a batch of fewer than twice this is fitted in this process. Two workers against one on 2
#: CPUs: 0.77-1.01x as fast at 2-8 curves, 0.96-1.07x at 16-32, 1.24-1.36x at 64, 1.49-1.58x
#: at 128 (CSV files, JPK files, a force map: benchmarks/results/jobs_default.txt)
MIN_UNITS_PER_JOB = 16


#: the most worker processes ProcessPoolExecutor takes on Windows
WINDOWS_MAX_WORKERS = 61


def available_cpus() -> int:
    """The CPUs this process may run on: its affinity mask where the OS has one, within the
    CPU quota of its cgroup (a container's ``--cpus``), at most :data:`WINDOWS_MAX_WORKERS`
    on Windows."""
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        n = os.cpu_count() or 1
    quota = _cgroup_cpu_quota()
    if quota is not None:
        n = min(n, max(1, int(quota)))
    if sys.platform == "win32":
        n = min(n, WINDOWS_MAX_WORKERS)
    return max(1, n)


def _cgroup_cpu_quota(path: str = "/sys/fs/cgroup/cpu.max") -> float | None:
    """CPUs the cgroup v2 quota allows (``quota period`` in `path`), None without one."""
    try:
        with open(path, encoding="ascii") as fh:
            quota, period = fh.read().split()[:2]
        return None if quota == "max" else float(quota) / float(period)
    except (OSError, ValueError):
        return None


def auto_jobs(n_units: int) -> int:
    """The worker processes of ``jobs="auto"`` for `n_units` files or curves: one per
    available CPU, as long as each gets :data:`MIN_UNITS_PER_JOB` of them (1: this
    process)."""
    return max(1, min(available_cpus(), int(n_units) // MIN_UNITS_PER_JOB))


def check_jobs(jobs) -> int | str:
    """`jobs` as given to :func:`afmfit.batch.iter_fit_paths`: a positive int or ``"auto"``;
    InputError otherwise."""
    if isinstance(jobs, str) and jobs.strip().lower() == "auto":
        return "auto"
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InputError(f"jobs must be a number of processes >= 1 or 'auto', got {jobs!r}")
    return jobs
