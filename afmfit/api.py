"""The Python API: what ``import afmfit`` offers, and what the command line is a thin layer on.

Names and keys are the CLI's: the keyword arguments of :func:`fit` are the options of
``afmfit fit`` (without the dashes), the rows' keys are the columns of ``afmfit fit --out``,
all in SI units (m, N, Pa, N/m). Problems the user can fix raise the package's own
exceptions (:class:`afmfit.errors.AfmfitError` and its subclasses) with the messages the CLI
prints; a curve that cannot be fitted is not an exception but a result whose ``error`` says why,
so one bad curve never costs the others theirs.

The rows follow :mod:`afmfit.fitting.schema` (one :class:`CurveResult` per curve); the fit
options are :class:`afmfit.fitting.FitSettings`. h5py, pandas and matplotlib are imported by
the functions that need them.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any

from .errors import InputError
from .fitting.schema import CurveResult

__all__ = ["CurveResult", "FitResults", "build_table", "fit", "iter_fit", "load", "report",
           "simulate"]


# --------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------
class FitResults(Sequence):
    """The results of :func:`fit`: a sequence of :class:`CurveResult`, one per curve.

    ``results[0].E_Pa``, ``results.to_dataframe()`` (pandas, the columns of
    ``afmfit fit --out``), ``results.to_csv(path)``, ``results.to_json()``.
    """

    def __init__(self, rows: Iterable[Mapping[str, Any]]):
        self._results = [CurveResult.from_row(r) for r in rows]

    def __getitem__(self, i):
        if isinstance(i, slice):
            return FitResults(r.row for r in self._results[i])
        return self._results[i]

    def __len__(self) -> int:
        return len(self._results)

    def __iter__(self) -> Iterator[CurveResult]:
        return iter(self._results)

    def __repr__(self) -> str:
        return f"<FitResults: {len(self)} curves, {len(self.failed)} failed>"

    @property
    def rows(self) -> list[dict]:
        """The rows as plain dicts (what ``afmfit fit --json`` prints)."""
        return [r.row for r in self._results]

    @property
    def failed(self) -> list[CurveResult]:
        """The curves that could not be fitted (their ``error`` says why)."""
        return [r for r in self._results if r.error]

    def columns(self) -> list[str]:
        """Column names of the CSV / DataFrame: the stable keys first, then the rest."""
        from .fitting.schema import columns

        return columns(self.rows)

    def to_dataframe(self):
        """A pandas DataFrame, one row per curve, the columns of ``afmfit fit --out`` (SI).

        Nested values (intervals, bounds, settings) stay Python lists and dicts; the CSV
        holds them as JSON text.
        """
        import pandas as pd

        cols = self.columns()
        df = pd.DataFrame([[row.get(k) for k in cols] for row in self.rows], columns=cols)
        if "curve" in df:  # an index: integers, missing where a file failed to load (not 0.0)
            df["curve"] = df["curve"].astype("Int64")
        return df

    def to_csv(self, path) -> None:
        """Write the rows as ``afmfit fit --out`` does (atomically, nested values as JSON)."""
        from .fitting.schema import write_csv

        write_csv(self.rows, path)

    def to_json(self, path=None) -> str:
        """The rows as ``afmfit fit --json`` prints them; also written to `path` if given."""
        text = json.dumps(self.rows, allow_nan=False)
        if path is not None:
            from .atomic import atomic_path

            with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
                fh.write(text)
        return text


# --------------------------------------------------------------------------------------
# functions
# --------------------------------------------------------------------------------------
def load(path, *, k: float | None = None, invols: float | None = None,
         units: str | None = None) -> list:
    """Force curves of one file (a single curve, a force map or a QI series).

    Parameters
    ----------
    path : str or path-like
        JPK, Asylum, AFM Workshop, NT-MDT or afmformats files, or a CSV/TSV table in one of
        the layouts of ``docs/user-guide.md``.
    k : float, optional
        Spring constant (N/m); overrides the file's.
    invols : float, optional
        Deflection sensitivity (m/V); overrides the file's.
    units : str, optional
        Units of CSV columns without one, e.g. ``"force=nN,height=nm"``.

    Returns
    -------
    list of afmfit.curves.Curve
        One per curve in the file (SI units).

    Raises
    ------
    InputError
        The file cannot be read; the message says why and how to fix it.
    """
    from .batch import load_file

    curves, err = load_file(os.fspath(path), k=k, invols=invols, units=units)
    if err is not None:
        raise InputError(err)
    return curves


def fit(data, settings=None, *, jobs: int | str = 1, progress: bool = False, client=None,
        journal=None, resume: bool = False, **options) -> FitResults:
    """Fit force curves and deduce the missing one of r, E, t (``afmfit fit``).

    Give two of r, E, t to deduce the third; r alone deduces E and t together when the data
    determine t (else E at t = 0 and an upper bound on t). r defaults to the file's
    ``# tip radius``.

    Parameters
    ----------
    data : path, curve, or a list of them
        Files, globs, folders, force maps (str or path-like), or curves from :func:`load`.
    settings : afmfit.fitting.FitSettings, optional
        The fit options as one object; else given as keywords (`options`).
    jobs : int or "auto"
        Parallel processes; "auto" (``afmfit fit``'s default): one per available CPU when
        the batch is large enough to gain from them (:func:`afmfit.parallel.auto_jobs`). The
        default 1 starts no process: a script that calls this on macOS or Windows (spawned
        workers) needs the ``if __name__ == "__main__":`` guard for more. The rows are the
        same for every `jobs`.
    progress : bool
        A progress bar on stderr for more than a few curves.
    client : distributed.Client, optional
        Fit on this Dask cluster's workers (they read the files: the paths must be reachable
        from them) instead of `jobs` local processes.
    journal : path-like, optional
        Append every finished file (or curve) to this file as it completes, so that an
        interrupted batch loses nothing (``afmfit fit --out X`` uses ``X.journal``).
    resume : bool
        Read back the `journal` of an interrupted run of the same batch and fit only what is
        missing.
    **options
        The fit options, the fields of :class:`afmfit.fitting.FitSettings` (the options of
        ``afmfit fit`` without the dashes, SI): `r` (m), `E` (Pa), `t` (N/m), `nu`,
        `contact`, `onset` (``"fit"`` or a method of the onset registry,
        :data:`afmfit.curves.onset.ONSET_CHOICES`, one added with ``register_onset``
        included), `fit_range` (``"0:0.25r"``), `segment`, `k` (N/m), `invols` (m/V),
        `units`, `table` (a path or a ForceTable), `interval`, `k_err`, `invols_err`,
        `r_err`, `sensitivity`, `model` (``"table"`` or a name of the force-model registry,
        :func:`afmfit.fitting.models.register_model`; None: the table, or Sneddon when
        only E is deduced at t = 0), `adhesion` (also fit the retract with adhesion: the
        row's ``w_J_per_m2`` and ``adhesion_*`` fields) and `w` (J/m², the work of adhesion
        held known; None: fitted).

    Returns
    -------
    FitResults
        One :class:`CurveResult` per curve, in the order of `data`.

    Raises
    ------
    InputError, TableError
        Settings that no curve can be fitted with (the CLI's exit code 2), e.g. a `model`
        asked to deduce a parameter it does not fit. Problems of one file or curve are
        results with ``error`` set instead.
    """
    from .batch import fit_paths

    items, settings = _fit_arguments(data, settings, jobs, options)
    return FitResults(fit_paths(items, settings, jobs=jobs, progress=progress, client=client,
                                journal=journal, resume=resume))


def iter_fit(data, settings=None, *, jobs: int | str = 1, progress: bool = False, client=None,
             journal=None, resume: bool = False, **options) -> Iterator[CurveResult]:
    """The results of :func:`fit` one at a time, in order, as they are done.

    Takes the arguments of :func:`fit`. Each result is handed on as soon as it and all before
    it are done and is not kept, so a batch of 10⁶ curves does not fill the memory (with
    ``journal=`` nothing is lost if the loop is interrupted).

    Yields
    ------
    CurveResult

    Raises
    ------
    InputError, TableError
        As :func:`fit`, before the first result.
    """
    from .batch import iter_fit_paths

    items, settings = _fit_arguments(data, settings, jobs, options)
    rows = iter_fit_paths(items, settings, jobs=jobs, progress=progress, client=client,
                          journal=journal, resume=resume)
    return (CurveResult.from_dict(row) for row in rows)


def _fit_arguments(data, settings, jobs, options) -> tuple[list, Any]:
    """`data` as a list of paths (str) and curves, and the settings built and checked;
    InputError."""
    from .curves import Curve
    from .fitting.settings import FitSettings

    items = [data] if isinstance(data, (str, os.PathLike)) or not isinstance(
        data, Iterable) else list(data)
    items = [os.fspath(x) if isinstance(x, os.PathLike) else x for x in items]
    if not items:
        raise InputError("nothing to fit: give at least one file or curve")
    for x in items:
        if not isinstance(x, (str, Curve)):
            raise InputError(f"afmfit.fit takes file paths or curves from afmfit.load; got "
                             f"{type(x).__name__} {str(x)[:40]!r}")
    table = options.get("table")
    if table is not None and not isinstance(table, (str, os.PathLike)):
        options["table"] = getattr(table, "path", table)
    from .parallel import check_jobs

    check_jobs(jobs)
    if settings is None:
        settings = FitSettings(**options)
    elif options:
        raise TypeError(f"give the fit options in settings or as keywords, not both: "
                        f"{', '.join(options)}")
    return items, settings


def simulate(r: float, E: float, *, nu: float = 0.5, t: float = 0.0, deltas=None,
             delta_max: float | None = None, delta_min: float | None = None, n: int = 50,
             accuracy: float = 1e-3, contact: str = "frictionless", surface: str = "auto",
             model: str = "auto", table=None, sample_radius: float | None = None,
             sample_thickness: float | None = None, w: float | None = None,
             k: float | None = None):
    """Force-depth curve F(δ) of a scene by the cheapest model meeting the accuracy.

    Parameters
    ----------
    r, E : float
        Tip radius (m) and Young's modulus (Pa).
    nu : float
        Poisson's ratio.
    t : float
        Surface tension (N/m).
    deltas : array_like, optional
        Depths (m). Default: `n` depths from `delta_min` to `delta_max`.
    delta_max, delta_min : float, optional
        Depth range (m); default delta_max = r/4, delta_min = delta_max/n.
    n : int
        Number of depths when `deltas` is not given.
    accuracy : float
        Wanted relative accuracy of the force.
    contact : {"frictionless", "bonded"}
    surface : {"auto", "linear", "exact"}
        Surface-area model of the FEM.
    model : {"auto", "analytic", "fem", "table"}
    table : path or ForceTable, optional
        For ``model="table"`` (default: the shipped table).
    sample_radius, sample_thickness : float, optional
        A finite sample (m); None is a half-space.
    w : float, optional
        Work of adhesion (J/m²): the adhesive (JKR-type) curve with the tension, both
        branches, parameterised by the contact radius (`n` points up to `delta_max`;
        frictionless, linearised tension; `deltas` and `delta_min` do not apply).
    k : float, optional
        With `w`: the cantilever spring constant (N/m) for the jump-off under its control.

    Returns
    -------
    afmfit.simulation.Simulation
        ``delta_m`` (m), ``force_N`` (N), ``plan`` (model and reasons), ``warnings``;
        ``to_dict()`` is what ``afmfit simulate --json`` prints (with `w` also the branch,
        the contact radius and the pull-off forces).

    Raises
    ------
    InputError, OutOfRangeError, TableError
    """
    import numpy as np

    from .fitting.settings import check_plausible, check_positive
    from .scene import Scene
    from .simulation import simulate as run

    # the checks fit makes: a number, and in the range of an AFM scene (r = 10 is 10 m)
    r = check_plausible("r", check_positive("--r", r))
    E = check_plausible("E", check_positive("--E", E))
    t = check_plausible("t", check_positive("--t", t, allow_zero=True))
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"--n must be a whole number >= 1, got {n!r}")
    if delta_max is not None and not delta_max > 0:
        raise InputError("--delta-max must be > 0")
    if w is not None:
        if deltas is not None or delta_min is not None:
            raise InputError("--w: the adhesive curve is parameterised by the contact radius; "
                             "--deltas, --delta-min and --raw do not apply (use --delta-max, "
                             "--n)")
        if model not in ("auto", "fem"):
            raise InputError("--w needs the FEM: use --model auto or fem")
        if n < 10:
            raise InputError("--n must be >= 10 with --w")
        from .simulation import simulate_adhesive

        scene = Scene(r=r, E=E, nu=nu, t=t, contact=contact, delta_max=delta_max,
                      accuracy=accuracy, sample_radius=sample_radius,
                      sample_thickness=sample_thickness, surface=surface)
        return simulate_adhesive(scene, w, n=n, k=k)
    scene = Scene(r=r, E=E, nu=nu, t=t, contact=contact, delta_max=delta_max,
                  delta_min=delta_min, accuracy=accuracy, sample_radius=sample_radius,
                  sample_thickness=sample_thickness, surface=surface)
    d = scene.depths(n) if deltas is None else np.atleast_1d(np.asarray(deltas, dtype=float))
    if d.size == 0 or not np.all(np.isfinite(d)) or np.any(d < 0):
        raise InputError("the depths must be finite and >= 0 (m)")
    return run(scene, d, model=model, table=table)


def report(results, pdf, *, max_curves: int | None = None, png_dir=None, table=None,
           progress: bool | None = False, base_dir=None) -> dict:
    """Write the PDF report of fitted curves (``afmfit report``).

    Parameters
    ----------
    results : FitResults, list of CurveResult or of row dicts, or a path to saved rows
        What to report: rows, or the JSON of ``afmfit fit --json`` /
        :meth:`FitResults.to_json`, or the CSV of ``afmfit fit --out`` /
        :meth:`FitResults.to_csv`.
    pdf : str or path-like
        Output PDF, written atomically.
    max_curves : int, optional
        Draw at most this many per-curve pages.
    png_dir : str or path-like, optional
        Also save every page as a PNG in this folder.
    table : path or ForceTable, optional
        Force table for the model pages (default: the rows', else the shipped one).
    progress : bool, optional
        A progress bar on stderr (None: when there are more than 5 pages).
    base_dir : path, optional
        Folder relative file names in the rows are resolved against.

    Returns
    -------
    dict
        ``{"path", "pages", "n_curves", "n_failed", "png"}``.

    Raises
    ------
    InputError
        No rows, an unwritable PDF, a bad results file.
    """
    from . import reporting as rep

    if isinstance(results, (str, os.PathLike)):
        from pathlib import Path

        rows = rep.load_rows(results)
        base_dir = base_dir or Path(results).resolve().parent
    else:
        rows = [r.row if isinstance(r, CurveResult) else dict(r) for r in results]
    if table is not None and not isinstance(table, (str, os.PathLike)):
        table = getattr(table, "path", table)
    try:
        return rep.write_report(rows, pdf, table=table, max_curves=max_curves,
                                progress=progress, base_dir=base_dir, png_dir=png_dir)
    except OSError as exc:
        where = exc.filename or os.fspath(pdf)
        name = os.path.basename(os.fspath(where))
        if name.startswith(".") and name.endswith(".tmp"):
            where = os.fspath(pdf)  # the atomic write's temporary file: name what was asked
        raise InputError(f"cannot write {where}: {exc.strerror or exc}") from None


def build_table(out, *, tau_min: float = 1e-4, tau_max: float = 1e3, n_tau: int = 43,
                delta_min: float = 1e-3, delta_max: float = 0.5, n_delta: int = 100,
                nus: Sequence[float] = (0.5,), contacts: Sequence[str] = ("frictionless",),
                accuracy: float = 1e-3, jobs: int = 1, resume: bool = False,
                progress: bool = True, command_line: str = "", client=None):
    """Compute a force table F/(E* r²)(τ, δ/r) with the FEM (``afmfit build-table``).

    Parameters
    ----------
    out : str or path-like
        Output HDF5 file (written atomically; checkpoints beside it).
    tau_min, tau_max, n_tau : float, float, int
        τ = t/(r E*) grid (log-spaced).
    delta_min, delta_max, n_delta : float, float, int
        δ/r grid (log-spaced, fractions of r).
    nus : sequence of float
        Poisson's ratios.
    contacts : sequence of {"frictionless", "bonded"}
    accuracy : float
        Wanted relative accuracy of the solver.
    jobs : int
        Parallel processes (one per (ν, contact) group).
    resume : bool
        Continue an interrupted build from its checkpoints.
    progress : bool
        A progress bar on stderr.
    command_line : str
        Stored in the file's ``command_line`` attribute.
    client : distributed.Client, optional
        Compute the τ slices on this Dask cluster (the folder of `out` must be reachable
        from its workers, which write the checkpoints there).

    Returns
    -------
    afmfit.forcetable.ForceTable
        The table, loaded and validated.

    Raises
    ------
    InputError
        A bad grid or option.
    """
    from .forcetable import load_table
    from .forcetable.build import build_table as run

    path = run(out, tau_min=tau_min, tau_max=tau_max, n_tau=n_tau, delta_min=delta_min,
               delta_max=delta_max, n_delta=n_delta, nus=tuple(nus), contacts=tuple(contacts),
               accuracy=accuracy, jobs=jobs, resume=resume, command_line=command_line,
               progress=progress, client=client)
    return load_table(path)

