"""Batch fitting behind ``afmfit fit``: files, globs, folders and force maps -> one row per curve.

:func:`fit_paths` expands the paths, loads every curve and fits them with
:func:`afmfit.fitting.many.fit_many` (up to ``BATCH_CURVES`` = 32 curves together, their
solves batched; each row the one :func:`~afmfit.fitting.row.fit_one` gives alone; settings:
:class:`~afmfit.fitting.settings.FitSettings`), returning one plain dict per curve (SI
units; keys: :mod:`afmfit.fitting.schema`). A file that cannot be read, or a curve that
cannot be fitted, gives an *error row* and the batch goes on.
What is solved for, t's identifiability, calibration, fit range: docs/method/pipeline.md.

Parallel: ``jobs > 1`` fits in a process pool with one BLAS thread per process
(:mod:`afmfit.parallel`). With many files (at least 4 per job) each worker loads and fits
whole files, so only paths cross processes; with few files (e.g. one force map) the files are
loaded here and their curves spread over the workers. Rows keep the order of the paths. A
worker that dies (killed for its memory, a crash in a library) costs only the file or curve it
was fitting: the few tasks it took down are fitted again item by item, as many at once as
there are workers, then alone (:mod:`afmfit.workerpool`); the item that kills gets an error
row, and the rest of the batch goes on. ``jobs="auto"`` (the CLI's default): one worker per
available CPU for batches large enough to gain from them
(:data:`afmfit.parallel.MIN_UNITS_PER_JOB`). A tqdm bar on stderr when there are more than a
few files or curves.
"""

from __future__ import annotations

import glob as _glob
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path
from typing import Any, NamedTuple

from . import __version__
from . import parallel as workers
from .errors import AfmfitError
from .fitting.many import BATCH_CURVES, fit_many
from .fitting.row import error_row as _error_row
from .fitting.row import fit_one
from .fitting.schema import STABLE_KEYS
from .fitting.settings import FitSettings, parse_range
from .parallel import one_blas_thread, pin_loaded_blas_threads, single_blas_thread_env

__all__ = ["STABLE_KEYS", "expand_paths", "fit_one", "fit_paths", "iter_fit_paths", "load_file",
           "parse_range"]

#: curves above which a progress bar is shown
PROGRESS_MIN = 5


# --------------------------------------------------------------------------------------
# paths
# --------------------------------------------------------------------------------------
def expand_paths(paths: list[str]) -> list[tuple[str, str | None]]:
    """The files to fit: globs and folders expanded (folders: supported files, sorted,
    recursively).

    Parameters
    ----------
    paths : list
        Files, globs, folders (str); anything else (a loaded curve) passes through.

    Returns
    -------
    list of (str or Curve, str or None)
        (path, None), or (pattern, why) for a pattern, folder or file that gives nothing.
    """
    from .curves.io import SUPPORTED_SUFFIXES

    out: list[tuple[str, str | None]] = []
    for p in paths:
        if not isinstance(p, str):  # a curve loaded already (the Python API)
            out.append((p, None))
            continue
        if any(c in p for c in "*?[") and not os.path.exists(p):
            hits = sorted(_glob.glob(p, recursive=True))
            if not hits:
                out.append((p, f"{p}: no file matches this pattern"))
            for h in hits:
                out.extend(expand_paths([h]) if os.path.isdir(h) else [(h, None)])
        elif os.path.isdir(p):
            hits = sorted(str(q) for q in Path(p).rglob("*")
                          if q.is_file() and q.suffix.lower() in SUPPORTED_SUFFIXES
                          and not q.name.startswith("."))
            if not hits:
                out.append((p, f"{p}: folder holds no force-curve file "
                               f"({', '.join(SUPPORTED_SUFFIXES)})"))
            out.extend((h, None) for h in hits)
        elif not os.path.exists(p):
            out.append((p, f"{p}: no such file"))
        else:
            out.append((p, None))
    return out


# --------------------------------------------------------------------------------------
# the batch
# --------------------------------------------------------------------------------------
class _Range(NamedTuple):
    """Curves start..stop-1 of the file `path`, read and fitted where the task runs."""

    path: str
    start: int
    stop: int


#: a file that streams (a force map through the fast JPK reader) with more curves than this
#: is shared out as ranges of curves read where they are fitted: neither the client nor a
#: worker holds more than one curve's arrays (a 12030-point map curve is ~0.8 MB), or the
#: the BATCH_CURVES curves whose fits are stacked (:func:`~afmfit.fitting.many.fit_many`)
STREAM_MIN_CURVES = 32
#: the most curves of one range task
RANGE_CURVES = 64


def _work_group(args) -> list:
    """One task: consecutive items of the batch (files, loaded curves or ranges), their
    curves fitted together (:func:`afmfit.fitting.many.fit_many`); per item its result (a
    file's or a range's row list, a curve's row)."""
    items, settings, by_file = args
    if by_file:
        return _work_files(items, settings)
    out: list[Any] = [None] * len(items)
    curves = [(j, x) for j, x in enumerate(items) if not isinstance(x, _Range)]
    for (j, _), row in zip(curves, fit_many([x for _, x in curves], settings), strict=True):
        out[j] = row
    for j, x in enumerate(items):
        if isinstance(x, _Range):
            out[j] = _work_range(x, settings)
    return out


def _pool_results(groups: list, settings: FitSettings, by_file: bool, jobs: int):
    """(group, its _work_group results) of every group of tasks, fitted by `jobs` worker
    processes; the groups done first come first. A worker that dies (killed by the system
    for its memory, a crash in a library) costs only the tasks it took down: they are fitted
    again alone, halved until the item that kills is found
    (:func:`afmfit.workerpool.surviving_results`), and only that item gets an error row."""
    from .workerpool import surviving_results

    yield from surviving_results(
        groups, _work_group, lambda grp: ([x for _, x, _ in grp], settings, by_file), jobs,
        lambda task, exc: _lone(task[1], settings, by_file, exc), pool=_pool)


@contextmanager
def _pool(jobs: int):
    """A fresh pool of `jobs` worker processes, each with one BLAS thread."""
    from concurrent.futures import ProcessPoolExecutor

    with single_blas_thread_env(), ProcessPoolExecutor(
            max_workers=int(jobs), initializer=pin_loaded_blas_threads) as ex:
        yield ex


def _lone(x, settings: FitSettings, by_file: bool, exc: BaseException):
    """The result of item `x`, whose worker died (or which raised `exc`) while it ran alone:
    a range of a map's curves is halved and each half fitted alone again (:func:`_alone`), so
    that only the curve that kills is blamed; any other item gets its error rows."""
    if isinstance(x, _Range) and x.stop - x.start > 1:
        mid = (x.start + x.stop) // 2
        return [row for part in (_Range(x.path, x.start, mid), _Range(x.path, mid, x.stop))
                for row in _alone(part, settings, by_file)]
    return _died(x, settings, exc)


def _alone(x, settings: FitSettings, by_file: bool):
    """What :func:`_work_group` gives for the one item `x`, fitted in a worker process of its
    own; if that dies too, :func:`_lone`'s answer."""
    try:
        with _pool(1) as ex:
            return ex.submit(_work_group, ([x], settings, by_file)).result()[0]
    except Exception as exc:  # noqa: BLE001 - the worker died again, or the task raised
        return _lone(x, settings, by_file, exc)


def _died(x, settings: FitSettings, exc: BaseException):
    """The error rows (a file's or a range's list, a curve's row) of item `x`, whose worker
    process died each time it fitted it."""
    from concurrent.futures.process import BrokenProcessPool

    if isinstance(exc, BrokenProcessPool):
        why = ("the worker process fitting it died each time (killed by the system, e.g. out "
               "of memory, or a crash in a library); the other curves are fitted")
    else:
        said = " ".join(str(exc).split())[:200] or "no reason given"
        why = f"its worker process stopped it ({said}); the other curves are fitted"
    if isinstance(x, _Range):
        return [_error_row(settings, x.path, x.start, f"{x.path} #{x.start}: {why}", "fit")]
    if isinstance(x, str):
        return [_error_row(settings, x, None, f"{x}: {why}", "fit")]
    return _error_row(settings, str(x.source), x.index, f"{x.label}: {why}", "fit")


def _open_file(path: str, settings: FitSettings, start: int = 0, stop: int | None = None):
    """(curves in the file, an iterator of the curves start..stop-1, streamed) of `path`,
    or its error row: never an exception for a bad file (as :func:`load_file`)."""
    from .curves import iter_curves

    try:
        return iter_curves(path, k=settings.k, invols=settings.invols, units=settings.units,
                           start=start, stop=stop)
    except AfmfitError as exc:
        return _error_row(settings, path, None, str(exc), "load")
    except Exception as exc:  # noqa: BLE001 - vendor readers raise anything
        return _error_row(settings, path, None, _unreadable(path, exc), "load")


def _unreadable(path, exc) -> str:
    why = str(exc)[:200] or "the reader gave no reason"
    return f"{path}: cannot read the file ({why}); check that it is a force-curve export"


def _fit_stream(path: str, curves, settings: FitSettings, first: int, last: int) -> list:
    """The rows of curves first..last-1 of `path` as `curves` yields them, fitted
    :data:`~afmfit.fitting.many.BATCH_CURVES` at a time; from a curve the reader cannot
    give on, error rows (one per curve, the reader's reason)."""
    rows: list[dict] = []
    chunk: list = []
    msg = None
    try:
        for c in curves:
            chunk.append(c)
            if len(chunk) == BATCH_CURVES:
                rows += fit_many(chunk, settings)
                chunk = []
    except AfmfitError as exc:
        msg = str(exc)
    except Exception as exc:  # noqa: BLE001 - vendor readers raise anything
        msg = _unreadable(path, exc)
    rows += fit_many(chunk, settings)
    if msg is None:
        return rows
    return rows + [_error_row(settings, path, i, msg, "load")
                   for i in range(first + len(rows), last)]


def _work_range(job: _Range, settings: FitSettings) -> list[dict]:
    """Read and fit the curves of one range (in a worker: only the path crosses over)."""
    got = _open_file(job.path, settings, job.start, job.stop)
    if isinstance(got, dict):
        return [{**got, "curve": i} for i in range(job.start, job.stop)]
    return _fit_stream(job.path, got[1], settings, job.start, job.stop)


def load_file(path: str, *, k=None, invols=None, units=None) -> tuple[list, str | None]:
    """The curves of one file, never an exception for a bad file.

    Parameters
    ----------
    path : str
    k, invols : float, optional
        Spring constant (N/m) and InvOLS (m/V) overriding the file's.
    units : str, optional
        Units of CSV columns without one.

    Returns
    -------
    tuple of (list of Curve, str or None)
        (curves, None), or ([], the one-line reason the file cannot be read).
    """
    from .curves import load_curves

    try:
        return load_curves(path, k=k, invols=invols, units=units), None
    except AfmfitError as exc:
        return [], str(exc)
    except Exception as exc:  # noqa: BLE001 - vendor readers raise anything
        why = str(exc)[:200] or "the reader gave no reason"
        return [], (f"{path}: cannot read the file ({why}); check that it is a force-curve "
                    "export")


def _load(path, settings: FitSettings) -> tuple[list, dict | None]:
    """(curves, None) or ([], error row) for one file; an already loaded curve is itself."""
    if not isinstance(path, str):
        return [path], None
    curves, err = load_file(path, k=settings.k, invols=settings.invols, units=settings.units)
    if err is not None:
        return [], _error_row(settings, path, None, err, "load")
    return curves, None


def _work_file(args) -> list[dict]:
    """Load one file and fit all its curves (in a worker: only the path crosses over); a
    file that streams is read one curve at a time."""
    path, settings = args
    return _work_files([path], settings)[0]


def _work_files(paths: list, settings: FitSettings) -> list[list[dict]]:
    """Load files and fit their curves, the curves of small files together
    (:func:`afmfit.fitting.many.fit_many`, at most BATCH_CURVES read ahead); a force map
    that streams is fitted as it is read. One row list per path, in order."""
    out: list[Any] = [None] * len(paths)
    pending: list[tuple[int, list, list]] = []  # (path index, its curves, its error rows)

    def flush():
        rows = fit_many([c for _, cs, _ in pending for c in cs], settings)
        i = 0
        for j, cs, tail in pending:
            out[j] = rows[i:i + len(cs)] + tail
            i += len(cs)
        pending.clear()

    for j, path in enumerate(paths):
        if not isinstance(path, str):
            pending.append((j, [path], []))
        else:
            got = _open_file(path, settings)
            if isinstance(got, dict):
                out[j] = [got]
                continue
            n, curves, streamed = got
            if streamed and n > STREAM_MIN_CURVES:
                out[j] = _fit_stream(path, curves, settings, 0, n)
                continue
            pending.append((j, *_read_stream(path, curves, settings, 0, n)))
        if sum(len(cs) for _, cs, _ in pending) >= BATCH_CURVES:
            flush()
    flush()
    return out


def _read_stream(path: str, curves, settings: FitSettings, first: int, last: int
                 ) -> tuple[list, list[dict]]:
    """(the curves `curves` yields, error rows from the first curve the reader cannot
    give on): :func:`_fit_stream` without the fitting."""
    got: list = []
    try:
        for c in curves:
            got.append(c)
        return got, []
    except AfmfitError as exc:
        msg = str(exc)
    except Exception as exc:  # noqa: BLE001 - vendor readers raise anything
        msg = _unreadable(path, exc)
    return got, [_error_row(settings, path, i, msg, "load")
                 for i in range(first + len(got), last)]


def fit_paths(paths: list, settings: FitSettings | None = None, **options) -> list[dict]:
    """One row per curve of every file in `paths`, in order (SI units).

    Parameters
    ----------
    paths : list
        Files, globs, folders (str) and loaded curves.
    settings : FitSettings, optional
        The fit options; else built from the fit options among `options`.
    **options
        Those of :func:`iter_fit_paths`.

    Returns
    -------
    list of dict
        The rows (:mod:`afmfit.fitting.schema`).

    Raises
    ------
    InputError, TableError
        Only bad settings (a usage error for the whole batch); problems of one file or
        curve become error rows.
    """
    return list(iter_fit_paths(paths, settings, **options))


def iter_fit_paths(paths: list, settings: FitSettings | None = None, *, jobs: int | str = 1,
                   progress: bool = True, client=None, journal=None, resume: bool = False,
                   **options) -> Iterator[dict]:
    """The rows of :func:`fit_paths` one at a time, in the order of `paths`, as they are done.

    A row is handed on as soon as it and every row before it are done and then dropped, so
    the caller's memory does not grow with the number of curves (files are planned up front;
    with few files and ``jobs > 1`` their curves are loaded up front to be shared out).

    Parameters
    ----------
    paths : list
        Files, globs, folders (str) and loaded curves.
    settings : FitSettings, optional
        The fit options; else ``FitSettings(**options)``.
    jobs : int or "auto"
        Local worker processes; "auto" (the CLI's default): one per available CPU, as many as
        keep :data:`afmfit.parallel.MIN_UNITS_PER_JOB` files or curves each (a small batch:
        this process). The rows are the same for every `jobs`.
    progress : bool
        A progress bar on stderr for more than a few files or curves.
    client : distributed.Client, optional
        Fit the files on its workers (:mod:`afmfit.distributed`) instead.
    journal : path-like, optional
        Every finished file (or curve) is appended to it (:mod:`afmfit.journal`).
    resume : bool
        Read back the `journal` of an interrupted run of the same batch, fit the rest.
    **options
        The fields of :class:`~afmfit.fitting.settings.FitSettings`, without `settings`.

    Returns
    -------
    iterator of dict

    Raises
    ------
    InputError, TableError
        Bad settings, before this returns.
    TypeError
        Both `settings` and fit options.
    """
    if settings is None:
        settings = FitSettings(**options)
    elif options:
        raise TypeError(f"give the fit options in settings or as keywords, not both: "
                        f"{', '.join(options)}")
    settings = settings.with_table()  # a table model may be needed: fail early and once
    entries = expand_paths(list(paths))
    jrn = None
    if journal is not None:
        from .journal import Journal, batch_fingerprint

        jrn = Journal(journal, batch_fingerprint(settings, entries, __version__),
                      resume=resume)
    files = [p for p, problem in entries if not problem]
    jobs = workers.check_jobs(jobs)
    auto = jobs == "auto"
    if auto:  # many files: how many curves they hold decides; else the curves, below
        jobs = _auto_file_jobs(files, settings)
    parallel = jobs > 1
    # many files: each worker loads and fits whole files (only paths cross processes);
    # few files (e.g. one force map) or loaded curves: load here and spread the curves over
    # the workers; on a Dask cluster, always whole files (the workers read them)
    by_file = client is not None or (parallel and len(files) >= 4 * jobs and all(
        isinstance(p, str) for p in files))
    if jrn is not None and jrn.done and client is None:  # as the journal was written (the
        by_file = jrn.holds_any(p for p in files if isinstance(p, str))  # CPUs decide)
        if by_file and auto:  # whole files however few per CPU: their curves decide
            jobs = _auto_file_jobs(files, settings, few=True)
            parallel = jobs > 1
    plan_jobs = workers.available_cpus() if auto and not by_file else jobs  # a map's range sizes
    slots: list[Any] = []       # per entry: a row list, or None (filled by the workers)
    tasks = []                  # (slot, path or curve, journal unit)
    for path, problem in entries:
        if problem:
            slots.append([_error_row(settings, path, None, problem, "load")])
        elif by_file:
            slots.append(jrn.get(path) if jrn else None)
            if slots[-1] is None:
                tasks.append((len(slots) - 1, path, path))
        else:
            curves = _curves_or_ranges(path, settings, plan_jobs, jrn, slots, tasks)
            for c in curves:
                unit = f"{c.source}#{c.index}"
                rows = jrn.get(unit) if jrn else None
                slots.append(None if rows is None else rows)
                if rows is None:
                    tasks.append((len(slots) - 1, c, unit))
    if auto and not by_file:  # the curves to fit decide
        jobs = workers.auto_jobs(sum(len(u) if isinstance(u, list) else 1
                                      for _, _, u in tasks))
        parallel = jobs > 1
    return _run(slots, tasks, settings, jrn, by_file, parallel, jobs, client, progress)


def _auto_file_jobs(files: list, settings: FitSettings, few: bool = False) -> int:
    """``jobs="auto"`` for a batch fitted as whole files: when there are 4 files per CPU or
    more (paths only; `few`: however few, a resumed journal of whole files), one worker per
    :data:`~afmfit.parallel.MIN_UNITS_PER_JOB` curves up to every CPU, the curves counted as
    the files times the first file's curves (a folder of force maps uses every CPU, a folder
    of single curves one per 16 files); 1 otherwise (few files: their curves decide once
    loaded)."""
    cpus = workers.available_cpus()
    if cpus < 2 or not all(isinstance(p, str) for p in files) or (
            len(files) < 4 * cpus and not few):
        return 1
    got = _open_file(files[0], settings)
    per_file = 1 if isinstance(got, dict) else max(1, int(got[0]))
    return workers.auto_jobs(len(files) * per_file)


def _curves_or_ranges(path, settings: FitSettings, jobs, jrn, slots, tasks) -> list:
    """The curves of `path` to share out one by one; or, for a file that streams more than
    STREAM_MIN_CURVES curves (a map), none: its range tasks are added instead. A file that
    cannot be read gets its error row."""
    if not isinstance(path, str):
        return [path]  # a loaded curve
    got = _open_file(path, settings)
    if isinstance(got, dict):
        slots.append([got])
        return []
    n, curves, streamed = got
    if streamed and n > STREAM_MIN_CURVES:
        _add_ranges(path, n, jobs, jrn, slots, tasks)
        return []
    try:
        return list(curves)
    except Exception:  # noqa: BLE001 - a curve the stream could not give: the file's own
        out, err = _load(path, settings)  # loading path says why, as before streaming
        if err is not None:
            slots.append([err])
        return out


def _add_ranges(path: str, n: int, jobs, jrn, slots, tasks) -> None:
    """The slots and range tasks of the `n` curves of `path` (ranges of at most RANGE_CURVES,
    about eight per worker; the curves the journal has are its rows)."""
    size = max(1, min(RANGE_CURVES, -(-n // (8 * max(int(jobs or 1), 1)))))
    units = [f"{Path(path)}#{i}" for i in range(n)]
    known = [jrn.get(u) if jrn else None for u in units]
    i = 0
    while i < n:
        if known[i] is not None:
            slots.append(known[i])
            i += 1
            continue
        j = i
        while j < n and j - i < size and known[j] is None:
            j += 1
        slots.append(None)
        tasks.append((len(slots) - 1, _Range(path, i, j), units[i:j]))
        i = j


def _run(slots, tasks, settings, jrn, by_file, parallel, jobs, client, progress):
    """Generator behind :func:`iter_fit_paths`: fills `slots`, hands rows on in order."""
    import numpy as np

    emitted = 0

    def ready():
        nonlocal emitted
        while emitted < len(slots) and slots[emitted] is not None:
            rows, slots[emitted] = slots[emitted], ()  # handed on: drop our reference
            emitted += 1
            yield from rows

    def done(slot, unit, rows):
        slots[slot] = rows
        if jrn is not None:
            if isinstance(unit, list):  # a range: each curve its journal unit
                for u, row in zip(unit, rows, strict=True):
                    jrn.record(u, [row])
            else:
                jrn.record(unit, rows)

    def rows_of(item, res):
        return res if by_file or isinstance(item, _Range) else [res]

    yield from ready()  # the rows known already: unreadable paths, a resumed journal
    if client is not None:
        from .distributed import fit_files_on_dask

        for slot, path, rows in fit_files_on_dask(
                client, [(i, p) for i, p, _ in tasks], settings,
                progress=progress and len(tasks) > PROGRESS_MIN):
            done(slot, path, rows)
            yield from ready()
        return
    n_bar = sum(len(u) if isinstance(u, list) else 1 for _, _, u in tasks)
    bar = None
    if progress and n_bar > PROGRESS_MIN:
        from tqdm import tqdm

        bar = tqdm(total=n_bar, file=sys.stderr, unit="file" if by_file else "curve",
                   desc="afmfit fit")
    if settings.table is not None:  # splines built once, before the workers fork
        from .forcetable import load_table

        load_table(settings.table).force(np.array([1e-9]), 1e-6, 1e4, 0.0)
    if parallel and len(tasks) > 1:
        # small groups: the last ones do not leave a worker idle for long
        ranged = any(isinstance(x, _Range) for _, x, _ in tasks)
        size = 1 if ranged else max(1, min(BATCH_CURVES, len(tasks) // (8 * int(jobs))))
        groups = [tasks[g:g + size] for g in range(0, len(tasks), size)]
        results, blas = _pool_results(groups, settings, by_file, jobs), nullcontext()
    else:  # in this process, with the workers' one BLAS thread (the same bits)
        # a map's ranges alone (16 were 1024 curves before the first row), the rest stacked
        groups: list = []
        for task in tasks:
            ranged = isinstance(task[1], _Range) or (groups and isinstance(groups[-1][-1][1],
                                                                            _Range))
            if ranged or not groups or len(groups[-1]) == BATCH_CURVES:
                groups.append([task])
            else:
                groups[-1].append(task)
        results = ((grp, _work_group(([x for _, x, _ in grp], settings, by_file)))
                   for grp in groups)
        blas = one_blas_thread()
    try:
        with blas:
            for grp, res in results:
                for (i, x, unit), got in zip(grp, res, strict=True):
                    rows = rows_of(x, got)
                    done(i, unit, rows)
                    if bar:
                        bar.update(len(rows) if isinstance(x, _Range) else 1)
                yield from ready()
    finally:
        results.close()  # the pool shuts down now, not when this frame is collected
        if bar:
            bar.close()
    yield from ready()
