"""Fitting files on a Dask cluster (`afmfit fit --dask`): chunks out, rows back as they complete.

Work is shipped in chunks of whole files; the workers load the files themselves, so the paths
must be reachable from them (a shared file system; give absolute paths to a remote cluster):
the first chunk's paths are checked on a worker before anything is fitted. Results stream back
as chunks complete, are journaled (:mod:`afmfit.journal`) and advance the progress bar. A
chunk whose worker dies is run once more by Dask on another worker; the files of a chunk that
fails again are tried one at a time once the other chunks are done, each alone on the cluster,
and a file that kills its worker then becomes that file's error row: the batch goes on. Work
the cluster cancels (the scheduler connection lost, the scheduler restarted) stops the batch with
one line instead: what is done stays in the journal, and ``--resume`` fits the rest. The client
and its cluster: :mod:`afmfit.dask_client`.
"""

from __future__ import annotations

import math
import sys
import uuid
from collections import deque
from collections.abc import Iterator
from concurrent.futures import CancelledError

from .dask_client import _import_distributed, check_reachable, n_workers
from .errors import InputError

#: chunks per worker: enough that the last chunks leave no worker idle for long
CHUNKS_PER_WORKER = 4
#: files per chunk at most: every task costs this process 2-6 ms of CPU (scheduler, comms), so
#: 10^4 one-curve files in chunks of 16 (625 tasks) cost seconds; 64 one-curve files are ~0.6 s
#: of fitting, short enough for the last chunks to leave no worker idle for long
MAX_CHUNK_FILES = 64


def _fit_files(paths: list[str], settings: dict) -> list[list[dict]]:
    """On a worker: load and fit whole files (the curves of small files together); one row
    list per file."""
    from .batch import _work_files

    return _work_files(paths, settings)


#: the function the workers run on a chunk of paths (a module attribute, so tests can inject
#: faults into it)
WORK = _fit_files


def _died_row(settings, path, exc) -> dict:
    """The error row of a file whose task failed when it ran alone (`exc`: why)."""
    from distributed import KilledWorker

    from .batch import _error_row

    why = " ".join(str(exc).split())[:200]
    if isinstance(exc, KilledWorker):
        msg = (f"{path}: the Dask workers died each time they fitted this file ({why}); it may "
               "crash the reader or exhaust a worker's memory")
    else:  # the task raised, not the fit (that makes error rows): the worker's set-up
        msg = (f"{path}: fitting this file raised {type(exc).__name__} on the Dask workers "
               f"({why}); check that they run this afmfit and its dependencies")
    return _error_row(settings, path, None, msg, "fit")


def _cancelled(exc) -> InputError:
    why = " ".join(str(exc).split())[:200]
    return InputError(f"the Dask cluster cancelled the batch ({why}); with --out, what is "
                      "done is kept: rerun the same command with --resume to fit the rest")


def fit_files_on_dask(client, files: list[tuple[int, str]], settings: dict, *,
                      progress: bool = True) -> Iterator[tuple[int, str, list[dict]]]:
    """Fit `files` ((slot, path) pairs) on `client`; yields (slot, path, rows) per file, as
    the chunks complete (in no particular order).

    Raises
    ------
    InputError
        The workers cannot see the first chunk's files or cannot run afmfit; the cluster
        cancelled the work (the rows yielded before stay valid).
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
    # the files of a chunk that failed (KilledWorker: its workers died) are re-run one at a
    # time, once every chunk of the map is done: a worker that dies costs every task queued on
    # it a failure, so a file is blamed for a death only when it ran alone on the cluster
    alone: deque = deque()
    in_map = len(futures)
    lone_running = False

    def run_next_alone() -> None:
        nonlocal lone_running
        if alone and not in_map and not lone_running:
            item = alone.popleft()
            sub = client.submit(WORK, [item[1]], settings, retries=0, pure=False,
                                key=f"afmfit-alone-{token}-{item[0]}")
            futures[sub] = ([item], True)
            pending.add(sub)
            lone_running = True

    try:
        for fut, results in pending:
            chunk, was_alone = futures.pop(fut)
            if was_alone:
                lone_running = False
            else:
                in_map -= 1
            try:
                if isinstance(results, CancelledError):
                    # not the files' doing: an error row would be journaled and never redone
                    raise _cancelled(results)
                if isinstance(results, tuple):  # (type, exception, traceback): it failed
                    exc = results[1]  # KilledWorker, or the task raised (twice in the map)
                    if not was_alone:
                        alone.extend(chunk)
                        run_next_alone()
                        continue
                    # a file that failed when it ran alone, after failing in its chunk
                    results = [[_died_row(settings, chunk[0][1], exc)]]
            finally:
                fut.release()
            run_next_alone()
            for (slot, path), rows in zip(chunk, results, strict=True):
                yield slot, path, rows
            if bar:
                bar.update(len(chunk))
    finally:
        # also when the generator is closed late (Ctrl-C elsewhere), its client maybe gone
        if futures and client.status == "running":
            try:
                client.cancel(list(futures))
            except Exception:  # noqa: BLE001 - a closing client has nothing left to cancel
                pass
        if bar:
            bar.close()
