"""Batch fitting behind ``afmfit fit``: files, globs, folders and force maps -> one row per curve.

:func:`fit_paths` expands the paths, loads every curve and fits each with
:func:`afmfit.fitting.row.fit_one` (settings: :class:`~afmfit.fitting.settings.FitSettings`),
returning one plain dict per curve (SI units; keys: :mod:`afmfit.fitting.schema`). A file that
cannot be read, or a curve that cannot be fitted, gives an *error row* and the batch goes on.
What is solved for, the identifiability of t, the calibration uncertainties, the fit range and
the stages of a row are described in docs/method/pipeline.md.

Parallel: ``jobs > 1`` fits in a process pool with one BLAS thread per process
(:mod:`afmfit.parallel`). With many files (at least 4 per job) each worker loads and fits
whole files, so only paths cross processes; with few files (e.g. one force map) the files are
loaded here and their curves spread over the workers. Rows keep the order of the paths. A tqdm
bar on stderr when there are more than a few files or curves.
"""

from __future__ import annotations

import glob as _glob
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from . import __version__
from .errors import AfmfitError
from .fitting.row import error_row as _error_row
from .fitting.row import fit_one
from .fitting.schema import STABLE_KEYS
from .fitting.settings import FitSettings, parse_range
from .parallel import one_blas_thread, pin_blas_threads, single_blas_thread_env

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
def _work(args):
    curve, settings = args
    return fit_one(curve, settings)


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
    """Load one file and fit all its curves (in a worker: only the path crosses over)."""
    path, settings = args
    curves, err = _load(path, settings)
    if err is not None:
        return [err]
    return [fit_one(c, settings) for c in curves]


def _fingerprint(settings: FitSettings, entries) -> dict:
    """What a journal must match to be resumed: the settings and the paths, JSON-plain."""
    plain = {k: (list(v) if isinstance(v, tuple) else v)
             for k, v in settings.as_dict().items()}
    return {"settings": plain, "paths": [str(p) for p, _ in entries],
            "afmfit_version": __version__}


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


def iter_fit_paths(paths: list, settings: FitSettings | None = None, *, jobs: int = 1,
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
    jobs : int
        Local worker processes.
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
        from .journal import Journal

        jrn = Journal(journal, _fingerprint(settings, entries), resume=resume)
    files = [p for p, problem in entries if not problem]
    parallel = bool(jobs and jobs > 1)
    # many files: each worker loads and fits whole files (only paths cross processes);
    # few files (e.g. one force map): load here and spread the curves over the workers;
    # on a Dask cluster, always whole files (the workers read them)
    by_file = client is not None or (parallel and len(files) >= 4 * int(jobs))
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
            curves, err = _load(path, settings)
            if err is not None:
                slots.append([err])
                continue
            for c in curves:
                unit = f"{c.source}#{c.index}"
                rows = jrn.get(unit) if jrn else None
                slots.append(None if rows is None else rows)
                if rows is None:
                    tasks.append((len(slots) - 1, c, unit))
    return _run(slots, tasks, settings, jrn, by_file, parallel, jobs, client, progress)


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
            jrn.record(unit, rows)

    yield from ready()  # the rows known already: unreadable paths, a resumed journal
    if client is not None:
        from .distributed import fit_files_on_dask

        for slot, path, rows in fit_files_on_dask(
                client, [(i, p) for i, p, _ in tasks], settings,
                progress=progress and len(tasks) > PROGRESS_MIN):
            done(slot, path, rows)
            yield from ready()
        return
    n_bar = len(tasks)
    bar = None
    if progress and n_bar > PROGRESS_MIN:
        from tqdm import tqdm

        bar = tqdm(total=n_bar, file=sys.stderr, unit="file" if by_file else "curve",
                   desc="afmfit fit")
    if settings.table is not None:  # splines built once, before the workers fork
        from .forcetable import load_table

        load_table(settings.table).force(np.array([1e-9]), 1e-6, 1e4, 0.0)
    try:
        if parallel and len(tasks) > 1:
            from concurrent.futures import ProcessPoolExecutor

            fn = _work_file if by_file else _work
            with single_blas_thread_env(), ProcessPoolExecutor(
                    max_workers=int(jobs), initializer=pin_blas_threads) as ex:
                # small chunks: the last ones do not leave a worker idle for long
                chunk = max(1, min(16, len(tasks) // (8 * int(jobs))))
                results = ex.map(fn, [(x, settings) for _, x, _ in tasks], chunksize=chunk)
                for (i, _, unit), res in zip(tasks, results, strict=True):
                    done(i, unit, res if by_file else [res])
                    if bar:
                        bar.update(1)
                    yield from ready()
        else:
            with one_blas_thread():
                for i, c, unit in tasks:
                    done(i, unit,
                         _work_file((c, settings)) if by_file else [fit_one(c, settings)])
                    if bar:
                        bar.update(1)
                    yield from ready()
    finally:
        if bar:
            bar.close()
    yield from ready()
