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

import dataclasses
import glob as _glob
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from . import __version__
from .errors import AfmfitError
from .fitting.row import error_row as _error_row
from .fitting.row import fit_one
from .fitting.schema import PARAM_KEY as _PARAM_KEY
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
# profile and calibration re-fits
# --------------------------------------------------------------------------------------
def _rss_of(fit) -> float:
    return float(fit.rms_N) ** 2 * fit.n_points


def _rss_held(prepared, model, params, z0, window) -> tuple[float, int]:
    """RSS of model(params) on the curve with the contact held at z0 (no free parameter),
    on the fit window (dict of delta_max, delta_min; see fitting.fit_model)."""
    import numpy as np

    from .fitting import fit_window

    z, f = prepared.tip_position_m, prepared.force_N
    keep = fit_window(z, z0, window.get("delta_max"), window.get("delta_min"))
    d, f = z0 - z[keep], f[keep]
    pred = np.zeros_like(d)
    m = d > 0
    if np.any(m):
        pred[m] = model(d[m], **params)
    return float(np.sum((pred - f) ** 2)), int(d.size)


def _profile_rss(prepared, model, fixed, free_E, onset_held, z0, window, E0,
                 e_bounds=None):
    """RSS with t fixed (in `fixed`), E re-fitted if `free_E` (within `e_bounds`, the main
    fit's), contact free unless held."""
    from . import fitting as F

    if not free_E and onset_held:
        return _rss_held(prepared, model, fixed, z0, window)[0]
    kw = {"contact_point_m": z0} if onset_held else {"start_contact_m": z0}
    fit = F.fit_model(prepared, model, {"E": E0} if free_E else {}, fixed,
                      n_grid=3, bounds=e_bounds if free_E else None, **window, **kw)
    return _rss_of(fit)


def _t_upper_bound(prepared, model, base_fixed, *, free_E, E0, r, nu, onset_held, z0,
                   window, rss_min, thresh, e_bounds=None):
    """Largest t with RSS_profile(t) − RSS_min ≤ thresh (log grid in τ); None if not found."""
    import numpy as np

    from . import reference

    estar = float(reference.reduced_modulus(E0, nu))
    taus = np.geomspace(1e-4, 1e3, 36)
    prev_t, prev_g = 0.0, None
    for tau in taus:
        t = float(tau * r * estar)
        fixed = dict(base_fixed, t=t)
        if not free_E:
            fixed["E"] = E0
        try:
            g = _profile_rss(prepared, model, fixed, free_E, onset_held, z0, window,
                             E0, e_bounds) - rss_min - thresh
        except AfmfitError:
            return None
        if g > 0:
            if prev_g is None or prev_t <= 0:
                return t
            w = -prev_g / (g - prev_g)  # linear in log t between the two grid points
            return float(math.exp(math.log(prev_t) + w * (math.log(t) - math.log(prev_t))))
        prev_t, prev_g = t, g
    return None


def _calibration(prepared, model, res, solve, fixed, settings, window):
    """Sensitivities of ln p to the force scale and r; widened intervals (module docstring)."""
    from . import fitting as F

    eF = math.hypot(settings.get("k_err") or 0.0, settings.get("invols_err") or 0.0)
    er = settings.get("r_err") or 0.0
    if eF == 0 and er == 0:
        return None
    h = 0.01
    start = {p: getattr(res, _PARAM_KEY[p]) for p in solve}
    if any(v is None for v in start.values()):
        return None
    # from the main fit, within its bounds
    bnd = {p: tuple(v) for p, v in (res.fit_bounds or {}).items() if p in start}
    base = F.fit_model(prepared, model, start, fixed, contact_point_m=res.contact_point_m,
                       bounds=bnd or None, **window)
    out = {"force_scale_rel_err": eF, "r_rel_err": er, "method": "refit (contact held), "
           "1 % steps; added in quadrature in log space", "parameters": {}}
    scaled = dataclasses.replace(prepared, force_N=prepared.force_N * (1 + h))
    fF = F.fit_model(scaled, model, start, fixed, contact_point_m=res.contact_point_m,
                     bounds=bnd or None, **window)
    fr = None
    if er and "r" in fixed:
        fixed_r = dict(fixed, r=fixed["r"] * (1 + h))
        fr = F.fit_model(prepared, model, start, fixed_r, contact_point_m=res.contact_point_m,
                         bounds=bnd or None, **window)
    q = F._tq(max(res.n_points - len(solve) - 1, 1), 0.95)
    for p in solve:
        v0 = base.values[p]
        sF = math.log(fF.values[p] / v0) / math.log1p(h)
        sr = math.log(fr.values[p] / v0) / math.log1p(h) if fr is not None else 0.0
        cal = math.hypot(sF * eF, sr * er)
        key = "interval_" + _PARAM_KEY[p]
        iv = getattr(res, key)
        v = getattr(res, _PARAM_KEY[p])
        info = {"S_force": sF, "S_r": sr, "se_log_calibration": cal}
        if iv and iv[0] and iv[0] > 0 and v:
            se_stat = math.log(iv[1] / iv[0]) / (2 * q)
            se_tot = math.hypot(se_stat, cal)
            w = se_tot / se_stat if se_stat > 0 else 1.0
            new = [float(v * (iv[0] / v) ** w), float(v * (iv[1] / v) ** w)]
            info.update(se_log_statistical=se_stat, interval_statistical=list(iv),
                        widening=w)
            setattr(res, key, new)
        out["parameters"][p] = info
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
