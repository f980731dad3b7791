"""The --jobs workers run one BLAS thread in every BLAS library, loaded before or after they
start (afmfit.parallel): several pools busy-waiting on the same cores slow each other down,
and another thread count sums in another order (rows ~1 ulp apart)."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

from afmfit.parallel import pin_loaded_blas_threads, single_blas_thread_env


def _blas_threads(_):
    import scipy.linalg  # noqa: F401 - a library a fit may load after the worker started
    from threadpoolctl import threadpool_info

    return [(info["filepath"], info["num_threads"]) for info in threadpool_info()
            if info["user_api"] == "blas"]


def test_workers_run_one_blas_thread_in_libraries_loaded_before_and_after_they_start():
    with single_blas_thread_env(), ProcessPoolExecutor(
            max_workers=2, initializer=pin_loaded_blas_threads) as ex:
        seen = list(ex.map(_blas_threads, range(2)))
    for libs in seen:
        assert len(libs) >= 2  # numpy's OpenBLAS and scipy's
        assert all(n == 1 for _, n in libs), libs
