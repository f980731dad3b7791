"""Dask clusters for `afmfit fit` and `afmfit build-table` (--dask ADDRESS or local[:N]).

Work is shipped in chunks of whole files; the workers load the files themselves, so the paths
must be reachable from them (a shared file system; give absolute paths to a remote cluster):
the first chunk's paths are checked on a worker before anything is fitted. Results stream back
as chunks complete, are journaled (:mod:`afmfit.journal`) and advance the progress bar. A
chunk whose worker dies is run once more by Dask on another worker; a chunk that fails again is
split into its files, each tried alone, and a file that kills its workers again becomes that
file's error row: the batch goes on. Every worker runs one BLAS thread (:mod:`afmfit.parallel`).

dask.distributed is an optional dependency (``pip install 'afmfit[dask]'``), imported here only.
"""

from __future__ import annotations

import math
import os
import sys
import uuid
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from .errors import InputError

INSTALL_HINT = "--dask needs dask.distributed: pip install 'afmfit[dask]'"
#: chunks per worker: enough that the last chunks leave no worker idle for long
CHUNKS_PER_WORKER = 4
#: files per chunk at most: every task costs this process 2-6 ms of CPU (scheduler, comms), so
#: 10^4 one-curve files in chunks of 16 (625 tasks) cost seconds; 64 one-curve files are ~0.6 s
#: of fitting, short enough for the last chunks to leave no worker idle for long
MAX_CHUNK_FILES = 64
#: Dask settings of the clusters afmfit starts (--dask local): a task whose worker dies is run
#: once more elsewhere, then reported (a file that kills its worker twice becomes its error
#: row; Dask's default, 3, wastes workers). The rest quiets the periodic callbacks that the
#: scheduler and the nannies run in this process and the workers in theirs (their defaults:
#: event-loop tick 20 ms, statistical profiler 10 ms, memory monitor 100 ms, system monitor
#: 500 ms): on a laptop they share the cores with the fit. Dask sets MALLOC_TRIM_THRESHOLD_ in
#: its workers (to give freed memory back to the OS); that fixes glibc's mmap threshold too, so
#: every array over 128 kB is mapped and unmapped afresh: the fit runs ~15 % slower
LOCAL_CONFIG = {
    "distributed.scheduler.allowed-failures": 1,
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.admin.tick.interval": "500ms",
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "500ms",
    "distributed.admin.system-monitor.interval": "2s",
}


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(INSTALL_HINT) from None
    return distributed


def parse_dask(text: str) -> tuple[str, Any]:
    """``"local"`` -> ("local", None), ``"local:3"`` -> ("local", 3), else ("address", text)."""
    text = (text or "").strip()
    if text == "local":
        return "local", None
    if text.startswith("local:"):
        n = text.split(":", 1)[1]
        if not n.isdigit() or int(n) < 1:
            raise InputError(f"--dask {text}: give local:N with N >= 1 worker processes")
        return "local", int(n)
    if not text:
        raise InputError("--dask needs a scheduler address (tcp://host:8786) or local[:N]")
    return "address", text


def _pin_blas(worker=None) -> None:
    from .parallel import pin_blas_threads

    pin_blas_threads()


@contextmanager
def dask_client(spec: str):
    """A connected ``distributed.Client`` for ``--dask`` `spec`; a LocalCluster is closed after.

    Raises
    ------
    InputError
        dask is not installed, or the scheduler cannot be reached.
    """
    distributed = _import_distributed()
    kind, value = parse_dask(spec)
    cluster = None
    try:
        if kind == "local":
            import dask

            from .parallel import single_blas_thread_env

            n = value or os.cpu_count() or 1
            with single_blas_thread_env(), dask.config.set(LOCAL_CONFIG):
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1,
                                                   processes=True, dashboard_address=":0")
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(value, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise InputError(f"--dask {value}: cannot reach the scheduler ({exc}); start "
                                 "one (dask scheduler) or use --dask local") from None
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - cluster start-up raises many kinds
        if cluster is not None:
            cluster.close()
        raise InputError(f"--dask {spec}: cannot start the cluster ({exc})") from None
    try:
        prepare_client(client)
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def prepare_client(client) -> None:
    """Pin one BLAS thread in `client`'s workers, also in workers that start later."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class PinBlas(WorkerPlugin):
        name = "afmfit-pin-blas"

        def setup(self, worker):
            _pin_blas(worker)

    client.register_plugin(PinBlas(), name=PinBlas.name)


def n_workers(client) -> int:
    """The number of workers the scheduler knows (at least 1)."""
    try:
        return max(1, len(client.scheduler_info().get("workers", {})))
    except Exception:  # noqa: BLE001
        return 1


def _missing_paths(paths: list[str], folder: bool = False) -> list[str]:
    """On a worker: the paths it cannot open (files; folders with `folder`)."""
    ok = os.path.isdir if folder else os.path.isfile
    return [p for p in paths if not ok(p)]


def check_reachable(client, paths: list[str], *, folder: bool = False) -> None:
    """InputError unless a worker can open `paths` (files, or folders with `folder`)."""
    missing = client.submit(_missing_paths, paths, folder, pure=False).result()
    if missing:
        raise InputError(f"the Dask workers cannot open {missing[0]}"
                         + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
                         + ": the paths must be reachable from the workers (a shared file "
                           "system; give absolute paths to a remote cluster)")


def _fit_files(paths: list[str], settings: dict) -> list[list[dict]]:
    """On a worker: load and fit whole files; one row list per file."""
    from .batch import _work_file

    return [_work_file((p, settings)) for p in paths]


#: the function the workers run on a chunk of paths (a module attribute, so tests can inject
#: faults into it)
WORK = _fit_files


def _died_row(settings, path, exc) -> dict:
    from .batch import _error_row

    why = " ".join(str(exc).split())[:200]
    return _error_row(settings, path, None,
                      f"{path}: the Dask workers died each time they fitted this file "
                      f"({why}); it may crash the reader or exhaust a worker's memory", "fit")


def fit_files_on_dask(client, files: list[tuple[int, str]], settings: dict, *,
                      progress: bool = True) -> Iterator[tuple[int, str, list[dict]]]:
    """Fit `files` ((slot, path) pairs) on `client`; yields (slot, path, rows) per file, as
    the chunks complete (in no particular order).

    Raises
    ------
    InputError
        The workers cannot see the first chunk's files.
    """
    if not files:
        return
    distributed = _import_distributed()
    size = max(1, min(MAX_CHUNK_FILES,
                      math.ceil(len(files) / (CHUNKS_PER_WORKER * n_workers(client)))))
    chunks = [files[i:i + size] for i in range(0, len(files), size)]
    check_reachable(client, [p for _, p in chunks[0]])
    token = uuid.uuid4().hex[:8]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(files), file=sys.stderr, unit="file", desc="afmfit fit (dask)")
    # one map: one graph update for all the chunks (a submit each costs the scheduler more)
    keys = [f"afmfit-fit-{token}-{i}" for i in range(len(chunks))]
    futures = dict(zip(client.map(WORK, [[p for _, p in c] for c in chunks], settings=settings,
                                  retries=1, pure=False, key=keys),
                       ((c, None) for c in chunks), strict=True))
    # results arrive with their futures (no round trip per chunk from this thread)
    pending = distributed.as_completed(list(futures), with_results=True, raise_errors=False)
    # the files of a chunk that killed its workers, re-run one at a time: a worker that dies
    # costs every task queued on it a failure, so only a file run alone is blamed for its death
    alone: dict[str, deque] = {}

    def run_next_alone(name: str) -> None:
        if alone[name]:
            item = alone[name].popleft()
            sub = client.submit(WORK, [item[1]], settings, retries=0, pure=False,
                                key=f"{name}-{item[0]}")
            futures[sub] = ([item], name)
            pending.add(sub)

    try:
        for fut, results in pending:
            chunk, split_of = futures.pop(fut)
            try:
                if fut.status != "finished":  # KilledWorker, a crashed worker, cancelled...
                    exc = results[1] if isinstance(results, tuple) else results
                    if split_of is None and len(chunk) > 1:
                        alone[fut.key] = deque(chunk)
                        run_next_alone(fut.key)
                        continue
                    # one file that failed on two workers (Dask's retry, or run alone)
                    results = [[_died_row(settings, chunk[0][1], exc)]]
            finally:
                fut.release()
            if split_of is not None:
                run_next_alone(split_of)
            for (slot, path), rows in zip(chunk, results, strict=True):
                yield slot, path, rows
            if bar:
                bar.update(len(chunk))
    finally:
        for fut in list(futures):
            fut.cancel()
        if bar:
            bar.close()
