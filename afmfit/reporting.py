"""The PDF report of a batch of fits (``afmfit report``): the pictures an AFM scientist looks at.

Input: result rows, i.e. the dicts of ``afmfit fit --json`` (one per curve:
:meth:`afmfit.fitting.FitResult.to_dict` plus the batch's settings: source file, curve index,
preprocessing options, table path and hash...), either in memory or from a saved JSON file
(:func:`load_rows`). :func:`write_report` writes the PDF atomically (temporary file, then
``os.replace``); :func:`report_figures` yields the same figures one page at a time (for PNG
output and tests); :func:`page_plan` says which pages a report of given rows has.

Pages, in order (:func:`page_plan`):

``summary`` (one or more pages)
    settings (model, ν, contact, onset method, fit range, table path/hash/accuracy, afmfit
    version), the results table (one line per curve: deduced parameter with its interval, a,
    b, Hertz E, τ, regime, number of warnings), the curves that failed with the reason, and
    the warnings in full.
``curve:<i>`` (one per curve, fitted or failed, at most `max_curves`; the rest are in the
    table only)
    raw force vs tip position with the onset marked; force vs indentation, linear and
    log-log, with the data, the power law ``a δ^b``, Hertz (``hertz_E_Pa``) and the fitted
    (table) model; residuals of the model; onset sensitivity (seed fig. 12); apparent Hertz
    E against depth with the model's prediction of it; the adhesion check (retract where
    there is one). The curve is reloaded from its source (``load_curves`` + ``prepare``
    with the row's preprocessing settings); when the source is gone the page draws what the
    row holds (models, onset sensitivity, apparent E) and says so. The row's quality
    verdict (``quality``, ``quality_reasons``) heads the page. A curve that could not be
    fitted gets a page too: its raw curve, the stage it stopped at (``error_stage``), why
    (``error``), the other failed stages (``errors``) and what was found before.
``model``
    b against τ from the table (canonical power law on (0, r/4] at each grid τ) with the
    seed's eq. 3 and this batch's curves on it (seed fig. 11); F/F_Hertz over (τ, δ/r).
``batch`` (two or more fitted curves)
    histogram of the deduced parameter.
``map`` (when the rows carry force-map grid positions)
    the deduced parameter and b as images.

matplotlib is imported inside the functions (Agg backend, no LaTeX); importing this module
is cheap.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from afmfit import __version__
from afmfit.atomic import atomic_path
from afmfit.errors import AfmfitError, InputError

__all__ = [
    "ROWS_PER_SUMMARY_PAGE",
    "load_rows",
    "page_plan",
    "report_figures",
    "write_report",
    "format_value",
    "param_text",
    "row_file",
    "row_curve_index",
]

#: results-table lines per summary page
ROWS_PER_SUMMARY_PAGE = 28
#: F/F_Sneddon departure below which a curve is called "Sneddon/Hertz ok" in the regime column
REGIME_TOLERANCE = 0.01
PAGE_SIZE = (8.27, 11.69)  # A4 portrait, inches
_UNITS = {"E": ("E_Pa", "Pa"), "t": ("t_N_per_m", "N/m"), "r": ("r_m", "m")}


# --------------------------------------------------------------------------------------
# rows
# --------------------------------------------------------------------------------------
def load_rows(path) -> list[dict]:
    """Result rows from a JSON file: a list of row objects, one object, or ``{"rows": [...]}``
    (also ``"results"``/``"curves"``). One clear InputError for anything else."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a directory; give the JSON of 'afmfit fit --json'")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read it ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON (line {exc.lineno}: {exc.msg}); give the output "
                         "of 'afmfit fit --json'") from None
    if isinstance(data, Mapping):
        for key in ("rows", "results", "curves"):
            if isinstance(data.get(key), list):
                data = data[key]
                break
        else:
            data = [data]
    if not isinstance(data, list) or not data:
        raise InputError(f"{p}: holds no result rows (expected a JSON list of fit results)")
    bad = [i for i, r in enumerate(data) if not isinstance(r, Mapping)]
    if bad:
        raise InputError(f"{p}: entry {bad[0]} is not a JSON object (a fit result row)")
    rows = [dict(r) for r in data]
    if not any(("E_Pa" in r or "error" in r or "solved_for" in r) for r in rows):
        raise InputError(f"{p}: these are not afmfit fit results (no E_Pa/solved_for/error "
                         "keys); give the output of 'afmfit fit --json'")
    return rows


def _get(row: Mapping, *keys, default=None):
    for k in keys:
        if k in row and row[k] is not None:
            return row[k]
    settings = row.get("settings")
    if isinstance(settings, Mapping):
        for k in keys:
            if k in settings and settings[k] is not None:
                return settings[k]
    return default


def row_file(row: Mapping) -> str | None:
    """The source file of a row (``file``, ``source``, ``path``)."""
    v = _get(row, "source_path", "file", "source", "path")
    return None if v is None else str(v)


def row_curve_index(row: Mapping) -> int:
    """The curve index within its file (``curve``, ``curve_index``, ``index``; default 0)."""
    v = _get(row, "curve", "curve_index", "index", default=0)
    try:
        return int(v)
    except (TypeError, ValueError):
        return 0


def _label(row: Mapping, i: int) -> str:
    lab = row.get("label")
    if lab:
        return str(lab)
    f = row_file(row)
    if f:
        c = _get(row, "curve", "curve_index", "index")
        return Path(f).name if c is None else f"{Path(f).name}#{row_curve_index(row)}"
    return f"curve {i}"


def _is_bad(row: Mapping) -> bool:
    return bool(row.get("error"))


def _num(v) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return float("nan")
    return x


def _fin(v) -> bool:
    return math.isfinite(_num(v))


def _main_param(row: Mapping) -> str:
    sf = row.get("solved_for") or ["E"]
    return str(sf[0]) if sf else "E"


# --------------------------------------------------------------------------------------
# formatting (the summary prints exactly these strings)
# --------------------------------------------------------------------------------------
_PREFIX = [(1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m"), (1e-6, "µ"),
           (1e-9, "n"), (1e-12, "p"), (1e-15, "f")]


def _scale(value: float) -> tuple[float, str]:
    a = abs(value)
    if not math.isfinite(a) or a == 0:
        return 1.0, ""
    for s, p in _PREFIX:
        if a >= s * 0.9995:
            return s, p
    return _PREFIX[-1]


def format_value(value, unit: str = "", digits: int = 4) -> str:
    """``5012.07`` Pa -> ``'5.012 kPa'``; None/NaN -> ``'-'``."""
    if not _fin(value):
        return "-"
    v = float(value)
    if not unit:
        return f"{v:.{digits}g}"
    s, p = _scale(v)
    return f"{v / s:.{digits}g} {p}{unit}"


def _interval_text(lo, hi, unit: str, scale_of: float) -> str:
    if not (_fin(lo) and _fin(hi)):
        return ""
    s, p = _scale(scale_of)
    return f" [{float(lo) / s:.4g}, {float(hi) / s:.4g}]"


def param_text(row: Mapping, name: str | None = None) -> str:
    """The deduced parameter as printed in the summary, e.g. ``'E = 5.012 kPa [4.995, 5.029]'``."""
    name = name or _main_param(row)
    key, unit = _UNITS.get(name, (name, ""))
    v = row.get(key)
    iv = row.get(f"interval_{key}") or [None, None]
    if not _fin(v):
        bound = row.get("bound")
        if isinstance(bound, Mapping) and bound.get("parameter") in (name, key):
            side = bound.get("side", "")
            op = "<" if str(side).startswith(("u", "<", "max")) else ">"
            return f"{name} {op} {format_value(bound.get('value'), unit)} (bound)"
        return f"{name} = -"
    return f"{name} = {format_value(v, unit)}{_interval_text(iv[0], iv[1], unit, float(v))}"


def _regime(row: Mapping, table) -> str:
    """Short regime text: the row's verdict (abbreviated) and, with a table, the tension's
    share of the force at the deepest fitted depth (F/F_Sneddon − 1)."""
    reg = row.get("regime")
    if isinstance(reg, Mapping):
        reg = reg.get("name")
    short = None
    if isinstance(reg, str) and reg:
        low = reg.lower()
        short = ("Hertz ok" if "within" in low else "tension" if "tension" in low
                 else reg[:12])
    derived = _derived_regime(row, table)
    if short is None:
        return derived
    return f"{short} {derived[derived.index('('):]}" if "(" in derived else short


def _derived_regime(row: Mapping, table) -> str:
    tau = _num(row.get("tau"))
    if not math.isfinite(tau):
        return "Sneddon (t=0)"
    if tau <= 0:
        return "t = 0"
    r = _num(row.get("r_m"))
    dmax = _num(row.get("powerlaw_delta_max_m"))
    dr = 0.25 if not (math.isfinite(dmax) and math.isfinite(r) and r > 0) else dmax / r
    excess = None
    if table is not None:
        try:
            dr = min(max(dr, float(table.delta[0])), float(table.delta[-1]))
            excess = math.expm1(float(table.log_ratio(dr, tau, _num(row.get("nu")) if
                                                      _fin(row.get("nu")) else 0.5,
                                                      _contact(row))))
        except AfmfitError:
            excess = None
    if excess is None:
        return "tension" if tau > 1e-2 else "Hertz-like"
    if abs(excess) < REGIME_TOLERANCE:
        return f"Hertz ok ({100 * excess:+.1f}%)"
    return f"tension ({100 * excess:+.0f}%)"


def _contact(row: Mapping) -> str:
    return str(_get(row, "contact", default="frictionless"))


# --------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------
def _table_for(rows: Sequence[Mapping], table) -> tuple[Any, str | None]:
    """(ForceTable or None, note). `table`: a ForceTable, a path, or None (the rows' table,
    else the default)."""
    from afmfit.forcetable import ForceTable, load_table

    if isinstance(table, ForceTable):
        return table, None
    cands = []
    if table is not None:
        cands.append(str(table))
    for r in rows:
        p = _get(r, "table_path", "table")
        if isinstance(p, str) and p and p not in cands:
            cands.append(p)
    cands.append(None)
    notes = []
    for c in cands:
        try:
            return load_table(c), None
        except AfmfitError as exc:
            notes.append(str(exc))
    return None, notes[0] if notes else "no force table"


# --------------------------------------------------------------------------------------
# the page plan
# --------------------------------------------------------------------------------------
def _grid_position(row: Mapping):
    for keys in (("grid_x", "grid_y"), ("ix", "iy"), ("map_x", "map_y"), ("x_m", "y_m"),
                 ("position_x_m", "position_y_m")):
        if all(_fin(_get(row, k)) for k in keys):
            return float(_get(row, keys[0])), float(_get(row, keys[1]))
    for key in ("grid_index", "map_index", "grid", "position_m", "position"):
        v = _get(row, key)
        if isinstance(v, Sequence) and not isinstance(v, str) and len(v) == 2 \
                and all(_fin(x) for x in v):
            return float(v[0]), float(v[1])
    return None


def _is_map(rows: Sequence[Mapping]) -> bool:
    pos = [_grid_position(r) for r in rows]
    return sum(p is not None for p in pos) >= 2


def page_plan(rows: Sequence[Mapping], max_curves: int | None = None) -> list[str]:
    """Names of the pages of the report of `rows`, in order (see the module docstring)."""
    n = len(rows)
    n_sum = max(1, math.ceil(n / ROWS_PER_SUMMARY_PAGE))
    pages = [f"summary:{k}" for k in range(n_sum)]
    good = [i for i, r in enumerate(rows) if not _is_bad(r)]
    # a failed curve gets its page too (raw curve, the stage it stopped at, why); at most
    # `max_curves` curve pages in all, in row order
    drawn = list(range(n)) if max_curves is None else list(range(n))[:max(0, int(max_curves))]
    pages += [f"curve:{i}" for i in drawn]
    pages.append("model")
    if len(good) >= 2:
        pages.append("batch")
    if _is_map(rows):
        pages.append("map")
    return pages


# --------------------------------------------------------------------------------------
# curve data
# --------------------------------------------------------------------------------------
class _CurveData:
    """What can be drawn of one curve: the prepared approach/retract, or None with a note."""

    def __init__(self, approach=None, retract=None, note: str | None = None):
        self.approach = approach
        self.retract = retract
        self.note = note


def _reload(row: Mapping, base_dir: Path | None) -> _CurveData:
    from afmfit.curves import load_curves, prepare

    src = row_file(row)
    if not src:
        return _CurveData(note="the row names no source file")
    cands = [Path(str(v)) for v in (row.get("source_path"), row.get("file"), src) if v]
    if base_dir is not None:
        cands += [base_dir / c for c in cands if not c.is_absolute()]
        cands += [base_dir / c.name for c in cands]
    p = next((c for c in cands if c.is_file()), Path(src))
    if not p.exists():
        return _CurveData(note=f"source {src} not found")
    kw = {}
    for key, opt in (("k", "k"), ("k_N_per_m", "k"), ("spring_constant_N_per_m", "k"),
                     ("invols", "invols"), ("invols_m_per_V", "invols"),
                     ("sensitivity_m_per_V", "invols"), ("units", "units")):
        v = _get(row, key)
        if v is None and isinstance(row.get("preprocessing"), Mapping):
            v = row["preprocessing"].get(key)
        if v is not None and opt not in kw:
            kw[opt] = v
    segment = str(_get(row, "segment", default="approach"))
    prep_kw = {}
    tilt = _get(row, "tilt", "baseline_tilt")
    if isinstance(tilt, bool):
        prep_kw["tilt"] = tilt
    try:
        curves = load_curves(p, **kw)
        i = row_curve_index(row)
        if not 0 <= i < len(curves):
            return _CurveData(note=f"{src} has {len(curves)} curves; no curve {i}")
        c = curves[i]
        app = prepare(c, segment, **prep_kw)
        ret = None
        other = "retract" if segment == "approach" else None
        if other and c.retract is not None and len(c.retract) > 0:
            ret = prepare(c, other, **prep_kw)
        return _CurveData(app, ret)
    except AfmfitError as exc:
        return _CurveData(note=f"cannot reload {src}: {exc}")


def _model_force(row: Mapping, table):
    """F(δ) of the fitted model (table when available, else Sneddon with t = 0), or None."""
    from afmfit import reference

    r, E = _num(row.get("r_m")), _num(row.get("E_Pa"))
    nu = _num(row.get("nu")) if _fin(row.get("nu")) else 0.5
    t = _num(row.get("t_N_per_m")) if _fin(row.get("t_N_per_m")) else 0.0
    if not (r > 0 and E > 0):
        return None, ""
    if table is not None:
        def f(d):
            return table.force(np.asarray(d, dtype=float), r, E, t, nu, _contact(row))
        name = "table model" if t else "table model (t=0)"
        try:
            f(np.array([1e-3 * r]))
            return f, name
        except AfmfitError:
            pass
    if t:
        return None, ""
    Es = reference.reduced_modulus(E, nu)
    return (lambda d: reference.sneddon_force(np.asarray(d, dtype=float), r, Es)), "Sneddon"


def _safe(fn, d):
    try:
        with np.errstate(all="ignore"):
            return np.asarray(fn(d), dtype=float)
    except (AfmfitError, ValueError, FloatingPointError):
        return np.full(np.shape(d), np.nan)


def _apparent_E_model(fn, depths, r, nu, n=300):
    """Apparent Hertz E of the model curve itself, fitted on [0, depth] (uniform samples)."""
    out = []
    for dep in np.asarray(depths, dtype=float):
        d = np.linspace(dep / n, dep, n)
        F = _safe(fn, d)
        g = d ** 1.5
        c = float(np.sum(g * F) / np.sum(g * g))
        out.append(0.75 * c * (1 - nu * nu) / math.sqrt(r))
    return np.array(out)


# --------------------------------------------------------------------------------------
# pages
# --------------------------------------------------------------------------------------
def _new_page(title: str):
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=PAGE_SIZE)
    fig.suptitle(title, fontsize=13, x=0.05, ha="left", y=0.985)
    fig.text(0.95, 0.01, f"afmfit {__version__}", ha="right", fontsize=7, color="0.4")
    return fig


def _settings_lines(rows: Sequence[Mapping], table, table_note) -> list[str]:
    def uniq(*keys):
        vals = []
        for r in rows:
            if _is_bad(r) and not any(k in r for k in keys):
                continue
            v = _get(r, *keys)
            if isinstance(v, list | dict):
                v = json.dumps(v)
            elif isinstance(v, float):
                v = f"{v:.4g}"
            if v is not None and v not in vals:
                vals.append(v)
        if not vals:
            return "-"
        return ", ".join(str(v) for v in vals[:4]) + (" ..." if len(vals) > 4 else "")

    good = [r for r in rows if not _is_bad(r)]
    lines = [
        f"curves: {len(rows)} ({len(good)} fitted, {len(rows) - len(good)} failed)",
        f"solved for: {uniq('solved_for')}    model: {uniq('model')}    nu: {uniq('nu')}    "
        f"contact: {_contact(rows[0]) if rows else '-'}",
        f"onset: {uniq('onset_method', 'onset', 'contact_method')}    fit range: "
        f"{uniq('fit_range', 'range')} (deepest fitted δ: {uniq('fit_delta_max_m')} m)    "
        f"segment: {uniq('segment')}",
        f"tip radius r: {uniq('r_m')} m    interval: {uniq('interval_level')} "
        f"({_methods(rows)})",
        f"afmfit version (fit): {uniq('afmfit_version', 'version')}    (report): {__version__}",
    ]
    hashes = uniq("table_hash", "table_sha256", "table_content_hash")
    if table is not None:
        lines.append(f"table: {table.path}")
        lines.append(f"  sha256 {table.content_hash}")
        lines.append(f"  tau in [{table.tau[0]:.3g}, {table.tau[-1]:.3g}], delta/r in "
                     f"[{table.delta[0]:.3g}, {table.delta[-1]:.3g}], slices "
                     f"{', '.join(sorted(table.slices))}")
        lines.append(f"  measured accuracy (relative error of F): {table.accuracy:.2g}")
        if hashes != "-" and table.content_hash and table.content_hash not in hashes:
            lines.append(f"  NOTE: the fits used table hash {hashes}, not this one")
    else:
        lines.append(f"table: none loaded ({table_note}); rows name {uniq('table_path', 'table')}"
                     f" {hashes}")
    return lines


def _methods(rows) -> str:
    out = []
    for r in rows:
        m = r.get("interval_method")
        vals = m.values() if isinstance(m, Mapping) else ([m] if m else [])
        out += [str(v) for v in vals if str(v) not in out]
    return ", ".join(dict.fromkeys(out)) or "-"


def _summary_pages(rows, table, table_note, max_curves) -> Iterator:
    n = len(rows)
    n_pages = max(1, math.ceil(n / ROWS_PER_SUMMARY_PAGE))
    head = f"{'#':>3} {'curve':<22} {'deduced':<34} {'a':>9} {'b':>7} {'Hertz E':>11} " \
           f"{'tau':>9} {'regime':<18} {'w':>2}"
    for k in range(n_pages):
        fig = _new_page("afmfit report: summary" + (f" ({k + 1}/{n_pages})" if n_pages > 1
                                                    else ""))
        y = 0.955
        mono = {"family": "monospace", "fontsize": 6.4}
        if k == 0:
            for line in _settings_lines(rows, table, table_note):
                fig.text(0.05, y, line, fontsize=7.5)
                y -= 0.017
            if max_curves is not None and n > max_curves:
                fig.text(0.05, y, f"per-curve pages: the first {max(0, max_curves)} of "
                         f"{n} curves (--max-curves); the others are "
                         "summarised in this table and on the batch page", fontsize=7.5,
                         color="tab:blue")
                y -= 0.017
            y -= 0.01
        fig.text(0.03, y, head, fontweight="bold", **mono)
        y -= 0.015
        chunk = range(k * ROWS_PER_SUMMARY_PAGE, min(n, (k + 1) * ROWS_PER_SUMMARY_PAGE))
        for i in chunk:
            r = rows[i]
            lab = _label(r, i)
            lab = lab if len(lab) <= 22 else "..." + lab[-19:]
            if _is_bad(r):
                fig.text(0.03, y, f"{i:>3} {lab:<22} FAILED: see below", color="tab:red",
                         **mono)
            else:
                line = (f"{i:>3} {lab:<22} {param_text(r):<34} "
                        f"{format_value(r.get('a')):>9} {format_value(r.get('b')):>7} "
                        f"{format_value(r.get('hertz_E_Pa'), 'Pa'):>11} "
                        f"{format_value(r.get('tau'), '', 3):>9} "
                        f"{_regime(r, table)[:18]:<18} {len(r.get('warnings') or []):>2}")
                fig.text(0.03, y, line, **mono)
            y -= 0.0145
        # failed curves and warnings (first page for failures; warnings of this chunk)
        y -= 0.01
        bad = [i for i in chunk if _is_bad(rows[i])]
        if bad:
            fig.text(0.05, y, "Curves that could not be fitted:", fontweight="bold",
                     fontsize=8, color="tab:red")
            y -= 0.016
            for i in bad:
                for piece in _wrap(f"{i}: {_label(rows[i], i)}: {rows[i]['error']}", 125):
                    fig.text(0.05, y, piece, fontsize=7, color="tab:red")
                    y -= 0.014
            y -= 0.006
        warned = [i for i in chunk if not _is_bad(rows[i]) and rows[i].get("warnings")]
        if warned and y > 0.08:
            fig.text(0.05, y, "Warnings (column w):", fontweight="bold", fontsize=8)
            y -= 0.016
            for i in warned:
                for w in rows[i]["warnings"]:
                    for piece in _wrap(f"{i}: {w}", 130):
                        if y < 0.04:
                            break
                        fig.text(0.05, y, piece, fontsize=6.5)
                        y -= 0.013
        fig.text(0.05, 0.02, "deduced: value [95 % interval, same unit]; a [N/m^b], b of "
                 "F = a·δ^b on (0, r/4]; Hertz E: paraboloid, t = 0; tau = t/(r E*); "
                 "w: number of warnings", fontsize=6.5, color="0.35")
        yield f"summary:{k}", fig


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(str(text), width) or [""]


def _failed_page(i: int, row: Mapping, base_dir) -> Any:
    """The page of a curve that could not be fitted: its raw curve (when it can be read),
    the stage it stopped at and why, the stages that failed besides and what was found."""
    fig = _new_page(f"curve {i}: {_label(row, i)} (not fitted)")
    gs = fig.add_gridspec(2, 1, left=0.1, right=0.96, top=0.9, bottom=0.08, hspace=0.35)
    ax = fig.add_subplot(gs[0, 0])
    data = _reload(row, base_dir)
    if data.approach is not None:
        ax.plot(data.approach.tip_position_m * 1e9, data.approach.force_N * 1e9, ".",
                ms=1.5, color="0.3", label="approach")
        if data.retract is not None:
            ax.plot(data.retract.tip_position_m * 1e9, data.retract.force_N * 1e9, ".",
                    ms=1.0, color="tab:blue", alpha=0.5, label="retract")
        ax.set_xlabel("tip position (nm)", fontsize=7)
        ax.set_ylabel("force (nN)", fontsize=7)
        ax.legend(fontsize=6)
        ax.set_title("raw curve (baseline removed)", fontsize=8)
    else:
        _empty(ax, data.note or "no data")
    ax = fig.add_subplot(gs[1, 0])
    ax.axis("off")
    stage = row.get("error_stage") or "-"
    lines = [(f"stopped at stage: {stage}", "tab:red")]
    lines += [(piece, "tab:red") for piece in _wrap(f"why: {row.get('error')}", 110)]
    for st, msg in (row.get("errors") or {}).items():
        if st != stage:
            lines += [(piece, "0.2") for piece in _wrap(f"also not computed: {st}: {msg}",
                                                         110)]
    if _fin(row.get("hertz_E_Pa")) or _fin(row.get("sneddon_E_Pa")):
        lines.append((f"found before it stopped: Hertz E = "
                      f"{format_value(row.get('hertz_E_Pa'), 'Pa')}   Sneddon E = "
                      f"{format_value(row.get('sneddon_E_Pa'), 'Pa')}", "0.2"))
    y = 1.0
    for text, color in lines:
        ax.text(0, y, text, fontsize=7.5, transform=ax.transAxes, va="top", color=color)
        y -= 0.07
    return fig


def _quality_text(row: Mapping) -> str:
    q = row.get("quality")
    if not q:
        return ""
    reasons = row.get("quality_reasons") or []
    return f"quality: {q}" + (" (" + "; ".join(reasons) + ")" if reasons else "")


def _curve_page(i: int, row: Mapping, table, base_dir) -> Any:
    from afmfit import reference

    if _is_bad(row):
        return _failed_page(i, row, base_dir)
    fig = _new_page(f"curve {i}: {_label(row, i)}")
    qt = _quality_text(row)
    if qt:
        for k, piece in enumerate(_wrap(qt, 140)[:2]):
            fig.text(0.1, 0.928 - 0.011 * k, piece, fontsize=7,
                     color="tab:red" if row.get("quality") == "poor" else "tab:green")
    gs = fig.add_gridspec(4, 2, left=0.1, right=0.96, top=0.915, bottom=0.06,
                          hspace=0.45, wspace=0.3)
    data = _reload(row, base_dir)
    z0 = _num(row.get("contact_point_m"))
    r = _num(row.get("r_m"))
    nu = _num(row.get("nu")) if _fin(row.get("nu")) else 0.5
    fn, model_name = _model_force(row, table)
    a, b = _num(row.get("a")), _num(row.get("b"))
    hz = _num(row.get("hertz_E_Pa"))
    par = _main_param(row)
    note = data.note
    fig.text(0.1, 0.955, param_text(row) + f"    model: {row.get('model') or '-'}    "
             f"rms {format_value(row.get('rms_N'), 'N', 3)}    R² "
             f"{format_value(row.get('r2'), '', 5)}", fontsize=8.5)
    if note:
        fig.text(0.1, 0.941, f"{note}: drawing what the result row holds (no data points)",
                 fontsize=7.5, color="tab:red")

    nm = 1e9
    app = data.approach
    delta = force = None
    if app is not None and math.isfinite(z0):
        delta = z0 - app.tip_position_m
        force = app.force_N
    # depth range to draw the models over
    dmax = np.nan
    if delta is not None and np.any(delta > 0):
        dmax = float(np.max(delta))
    else:
        dep = (row.get("apparent_E") or {}).get("depth_m") or []
        dep = [x for x in dep if _fin(x)]
        dmax = max(dep) if dep else _num(row.get("powerlaw_delta_max_m"))
    if not (dmax > 0) and r > 0:
        dmax = 0.25 * r
    dm = np.linspace(dmax / 400, dmax, 400) if dmax > 0 else np.array([])

    def models():
        out = []
        if dm.size and math.isfinite(a) and math.isfinite(b):
            out.append(("power law a·δ^b", a * dm ** b, "tab:green", "--"))
        if dm.size and math.isfinite(hz) and r > 0:
            out.append(("Hertz (t=0)", reference.hertz_force(
                dm, r, reference.reduced_modulus(hz, nu)), "tab:orange", ":"))
        if dm.size and fn is not None:
            out.append((model_name, _safe(fn, dm), "tab:red", "-"))
        return out

    # (1) raw force vs tip position
    ax = fig.add_subplot(gs[0, 0])
    if app is not None:
        ax.plot(app.tip_position_m * nm, app.force_N * nm, ".", ms=1.5, color="0.3",
                label="approach")
        if math.isfinite(z0):
            how = row.get("onset_method") or row.get("contact_method") or "fit"
            ax.axvline(z0 * nm, color="tab:red", lw=1, label=f"onset ({how})")
        ax.legend(fontsize=6)
    else:
        _empty(ax, "no data")
    ax.set_xlabel("tip position z (nm)", fontsize=7)
    ax.set_ylabel("force (nN)", fontsize=7)
    ax.set_title("raw curve", fontsize=8)

    # (2) adhesion
    ax = fig.add_subplot(gs[0, 1])
    adh = row.get("adhesion") or {}
    if app is not None:
        ax.plot(app.tip_position_m * nm, app.force_N * nm, "-", lw=0.7, color="0.3",
                label="approach")
        if data.retract is not None:
            ax.plot(data.retract.tip_position_m * nm, data.retract.force_N * nm, "-", lw=0.7,
                    color="tab:blue", label="retract")
        if _fin(adh.get("pull_off_N")):
            ax.axhline(float(adh["pull_off_N"]) * nm, color="tab:blue", ls=":", lw=0.8,
                       label="pull-off")
        if _fin(adh.get("snap_in_N")):
            ax.axhline(float(adh["snap_in_N"]) * nm, color="0.3", ls=":", lw=0.8,
                       label="snap-in")
        ax.legend(fontsize=6)
        fmax = _num(adh.get("max_force_N"))
        if math.isfinite(fmax) and fmax > 0:
            ax.set_ylim(-0.3 * fmax * nm, 0.3 * fmax * nm)
    else:
        _empty(ax, "no data")
    msg = []
    if _fin(adh.get("pull_off_N")):
        frac = _num(adh.get("pull_off_fraction"))
        msg.append(f"pull-off {format_value(adh['pull_off_N'], 'N', 3)}"
                   + (f" ({100 * frac:.1f} % of F max)" if math.isfinite(frac) else ""))
    elif data.retract is None:
        msg.append("no retract segment")
    if _fin(adh.get("snap_in_N")):
        msg.append(f"snap-in {format_value(adh['snap_in_N'], 'N', 3)}")
    ax.set_title("adhesion check", fontsize=8)
    ax.text(0.03, 0.04, "\n".join(msg), transform=ax.transAxes, fontsize=6.5, va="bottom",
            color="tab:red" if adh.get("warning") else "black")
    ax.set_xlabel("tip position z (nm)", fontsize=7)
    ax.set_ylabel("force (nN)", fontsize=7)

    # (3) force vs indentation, linear; (4) log-log
    for col, log in ((0, False), (1, True)):
        ax = fig.add_subplot(gs[1, col])
        if delta is not None:
            m = delta > 0 if log else delta > -0.1 * dmax
            if log:
                m &= force > 0
            ax.plot(delta[m] * nm, force[m] * nm, ".", ms=1.5, color="0.3", label="data")
        for name, F, c, ls in models():
            ok = np.isfinite(F) & ((F > 0) if log else True)
            ax.plot(dm[ok] * nm, F[ok] * nm, ls, color=c, lw=1.2, label=name)
        if log:
            ax.set_xscale("log")
            ax.set_yscale("log")
            if math.isfinite(b):
                ax.text(0.04, 0.9, f"b = {b:.4f}", transform=ax.transAxes, fontsize=7)
        ax.set_xlabel("indentation δ (nm)", fontsize=7)
        ax.set_ylabel("force (nN)", fontsize=7)
        ax.set_title("force vs indentation" + (" (log-log)" if log else ""), fontsize=8)
        ax.legend(fontsize=6, loc="lower right" if log else "upper left")

    # (5) residuals
    ax = fig.add_subplot(gs[2, 0])
    if delta is not None and fn is not None:
        m = delta > -0.1 * dmax
        pred = np.zeros_like(delta)
        pos = delta > 0
        pred[pos] = _safe(fn, delta[pos])
        ax.plot(delta[m] * nm, (force[m] - pred[m]) * 1e12, ".", ms=1.5, color="0.3")
        ax.axhline(0, color="tab:red", lw=0.8)
        ax.set_ylabel("data − model (pN)", fontsize=7)
    else:
        _empty(ax, "no data" if delta is None else "no model to compare")
    ax.set_xlabel("indentation δ (nm)", fontsize=7)
    ax.set_title(f"residuals of the {model_name or 'model'}", fontsize=8)

    # (6) onset sensitivity
    ax = fig.add_subplot(gs[2, 1])
    os_ = row.get("onset_sensitivity") or {}
    s, v = os_.get("shift_m") or [], os_.get("value") or []
    pname = os_.get("parameter") or par
    key, unit = _UNITS.get(pname, (pname, ""))
    if s and v and len(s) == len(v):
        s = np.array([_num(x) for x in s])
        v = np.array([_num(x) for x in v])
        ok = np.isfinite(s) & np.isfinite(v)
        sc, pre = _scale(float(np.nanmedian(v[ok])) if ok.any() else 1.0)
        ax.plot(s[ok] * nm, v[ok] / sc, "o-", ms=3, color="tab:purple")
        if _fin(row.get(key)):
            ax.axhline(float(row[key]) / sc, color="0.5", lw=0.7, ls=":")
        ax.set_ylabel(f"{pname} ({pre}{unit})", fontsize=7)
        u = _num(os_.get("unit_shift_m"))
        ax.set_title(f"onset sensitivity (unit shift {format_value(u, 'm', 3)})", fontsize=8)
    else:
        _empty(ax, "not computed")
        ax.set_title("onset sensitivity", fontsize=8)
    ax.set_xlabel("onset shift (nm, + = earlier contact)", fontsize=7)

    # (7) apparent E vs depth
    ax = fig.add_subplot(gs[3, 0])
    ae = row.get("apparent_E") or {}
    dep = np.array([_num(x) for x in (ae.get("depth_m") or [])])
    eap = np.array([_num(x) for x in (ae.get("E_app_Pa") or [])])
    if dep.size and dep.size == eap.size:
        ok = np.isfinite(dep) & np.isfinite(eap) & (dep > 0)
        sc, pre = _scale(float(np.nanmedian(eap[ok])) if ok.any() else 1.0)
        ax.plot(dep[ok] * nm, eap[ok] / sc, "o", ms=3, color="0.3", label="data (Hertz fit)")
        if fn is not None and r > 0 and ok.any():
            em = _apparent_E_model(fn, dep[ok], r, nu)
            ax.plot(dep[ok] * nm, em / sc, "-", color="tab:red", label=f"{model_name} prediction")
        ax.set_ylabel(f"apparent E ({pre}Pa)", fontsize=7)
        ax.legend(fontsize=6)
    else:
        _empty(ax, "not computed")
    ax.set_xlabel("fit depth δ max (nm)", fontsize=7)
    ax.set_title("apparent Hertz E vs depth", fontsize=8)

    # (8) text: values and warnings
    ax = fig.add_subplot(gs[3, 1])
    ax.axis("off")
    lines = [
        param_text(row, "E") if "E" in (row.get("solved_for") or []) else
        f"E = {format_value(row.get('E_Pa'), 'Pa')} (held)",
        f"t = {format_value(row.get('t_N_per_m'), 'N/m')}"
        + (_interval_text(*(row.get('interval_t_N_per_m') or [None, None]), 'N/m',
                          _num(row.get('t_N_per_m'))) if _fin(row.get('t_N_per_m')) else ""),
        f"r = {format_value(row.get('r_m'), 'm')}   ν = {format_value(row.get('nu'), '', 3)}",
        f"τ = t/(r E*) = {format_value(row.get('tau'), '', 4)}   eq. 3: "
        f"{format_value(row.get('tau_eq3'), '', 3)}",
        f"a = {format_value(row.get('a'))} N/m^b   b = {format_value(row.get('b'))}"
        f" ± {format_value(row.get('se_b'), '', 2)}",
        f"Hertz E = {format_value(row.get('hertz_E_Pa'), 'Pa')}   Sneddon E = "
        f"{format_value(row.get('sneddon_E_Pa'), 'Pa')}",
        f"contact point = {format_value(row.get('contact_point_m'), 'm', 6)}",
        f"regime: {_regime(row, table)}",
    ]
    y = 1.0
    for ln in lines:
        ax.text(0, y, ln, fontsize=7, transform=ax.transAxes, va="top")
        y -= 0.09
    for w in (row.get("warnings") or [])[:6]:
        for piece in _wrap("! " + w, 70):
            if y < -0.1:
                break
            ax.text(0, y, piece, fontsize=6, transform=ax.transAxes, va="top",
                    color="tab:red")
            y -= 0.075
    for a_ in fig.axes:
        a_.tick_params(labelsize=6)
    return fig


def _empty(ax, text: str):
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=8,
            color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def _table_b_of_tau(table, nu: float, contact: str):
    """(tau grid, b) of the canonical power law of the table model at each grid τ."""
    from afmfit import reference

    taus, bs = [], []
    E = 1.0 - nu * nu  # so that E* = 1, r = 1: t = tau
    for tau in table.tau:
        try:
            pl = reference.canonical_powerlaw(
                lambda d, tau=tau: table.force(d, 1.0, E, float(tau), nu, contact), 1.0)
        except (AfmfitError, ValueError, np.linalg.LinAlgError):
            continue
        taus.append(float(tau))
        bs.append(pl.b)
    return np.array(taus), np.array(bs)


def _model_page(rows, table, table_note):
    from afmfit import reference

    fig = _new_page("the model: exponent b and F/F_Hertz against τ = t/(r E*)")
    good = [r for r in rows if not _is_bad(r)]
    nu = next((_num(r.get("nu")) for r in good if _fin(r.get("nu"))), 0.5)
    contact = _contact(good[0]) if good else "frictionless"
    ax = fig.add_axes([0.12, 0.55, 0.8, 0.36])
    tt = np.logspace(-4, 3, 300)
    if table is not None:
        try:
            taus, bs = _table_b_of_tau(table, nu, contact)
            ax.plot(taus, bs, "o-", ms=3, color="tab:blue",
                    label=f"table (ν = {nu:g}, {contact}): canonical fit on (0, r/4]")
        except AfmfitError as exc:
            ax.text(0.02, 0.05, f"table: {exc}", transform=ax.transAxes, fontsize=7)
    else:
        ax.text(0.02, 0.05, f"no table: {table_note}", transform=ax.transAxes, fontsize=7,
                color="tab:red")
    ax.plot(tt, reference.seed_eq3_b(tt), "-", color="k", lw=1,
            label="seed eq. 3: b = 1.09 + 0.41/(1 + (τ/0.2)^(1/1.15))")
    first_fit = first_eq3 = True
    for r in good:
        b, tau, se_b = _num(r.get("b")), _num(r.get("tau")), _num(r.get("se_b"))
        if not math.isfinite(b):
            continue
        if math.isfinite(tau) and tau > 0:
            ax.errorbar(tau, b, yerr=se_b if math.isfinite(se_b) else None, fmt="s", ms=5,
                        color="tab:red", label="this batch: fitted τ" if first_fit else None)
            first_fit = False
        elif _fin(r.get("tau_eq3")) and float(r["tau_eq3"]) > 0:
            ax.plot(float(r["tau_eq3"]), b, "D", ms=5, mfc="none", color="tab:orange",
                    label="this batch: τ from eq. 3 (t not fitted)" if first_eq3 else None)
            first_eq3 = False
    ax.set_xscale("log")
    ax.set_xlabel("τ = t / (r E*)")
    ax.set_ylabel("b (F = a δ^b on (0, r/4])")
    ax.set_title("b against τ (the seed's figure 11)", fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3)

    ax2 = fig.add_axes([0.12, 0.08, 0.7, 0.36])
    if table is not None:
        try:
            T, D = np.meshgrid(table.tau, table.delta, indexing="ij")
            lr = table.log_ratio(D, T, nu, contact)
            Es = 1.0
            ratio = np.exp(lr) * reference.sneddon_force(D, 1.0, Es) / \
                reference.hertz_force(D, 1.0, Es)
            im = ax2.pcolormesh(table.tau, table.delta, np.log10(ratio).T, shading="auto",
                                cmap="viridis")
            cs = ax2.contour(table.tau, table.delta, ratio.T, levels=[1.01, 1.1, 2, 10, 100],
                             colors="w", linewidths=0.7)
            ax2.clabel(cs, fmt=lambda v: f"{v:g}", fontsize=6)
            cb = fig.colorbar(im, cax=fig.add_axes([0.85, 0.08, 0.025, 0.36]))
            cb.set_label("log10 F / F_Hertz")
            for r in good:
                tau, rr = _num(r.get("tau")), _num(r.get("r_m"))
                dpl = _num(r.get("powerlaw_delta_max_m"))
                if math.isfinite(tau) and tau > 0 and rr > 0 and dpl > 0:
                    ax2.plot([tau, tau], [table.delta[0], min(dpl / rr, table.delta[-1])],
                             color="tab:red", lw=1.5)
            ax2.set_xscale("log")
            ax2.set_yscale("log")
        except AfmfitError as exc:
            _empty(ax2, f"table: {exc}")
    else:
        _empty(ax2, "no force table")
    ax2.set_xlabel("τ = t / (r E*)")
    ax2.set_ylabel("δ / r")
    ax2.set_title("F / F_Hertz (where tension matters; red: this batch's curves)", fontsize=10)
    return fig


def _batch_page(rows):
    fig = _new_page("batch: distribution of the deduced parameter")
    good = [r for r in rows if not _is_bad(r)]
    par = _main_param(good[0]) if good else "E"
    key, unit = _UNITS.get(par, (par, ""))
    vals = np.array([_num(r.get(key)) for r in good])
    vals = vals[np.isfinite(vals)]
    ax = fig.add_axes([0.12, 0.55, 0.8, 0.36])
    if vals.size:
        sc, pre = _scale(float(np.median(vals)))
        ax.hist(vals / sc, bins=min(30, max(5, vals.size // 2)), color="tab:blue",
                edgecolor="w")
        ax.set_xlabel(f"{par} ({pre}{unit})")
        q = np.percentile(vals, [25, 50, 75])
        ax.set_title(f"{par}: n = {vals.size}, median {format_value(q[1], unit)}, "
                     f"IQR [{format_value(q[0], unit)}, {format_value(q[2], unit)}]",
                     fontsize=9)
    else:
        _empty(ax, "no values")
    ax.set_ylabel("curves")
    ax2 = fig.add_axes([0.12, 0.08, 0.8, 0.36])
    bs = np.array([_num(r.get("b")) for r in good])
    bs = bs[np.isfinite(bs)]
    if bs.size:
        ax2.hist(bs, bins=min(30, max(5, bs.size // 2)), color="tab:green", edgecolor="w")
        ax2.axvline(1.5, color="k", ls=":", lw=0.8)
        ax2.set_xlabel("b (1.5: Hertz)")
    else:
        _empty(ax2, "no b values")
    ax2.set_ylabel("curves")
    n_bad = sum(_is_bad(r) for r in rows)
    fig.text(0.12, 0.94, f"{len(good)} fitted curves, {n_bad} failed", fontsize=8)
    return fig


def _map_page(rows):
    fig = _new_page("force map")
    pos = [(_grid_position(r), r) for r in rows]
    pos = [(p, r) for p, r in pos if p is not None]
    xs = sorted({p[0] for p, _ in pos})
    ys = sorted({p[1] for p, _ in pos})
    good = [r for _, r in pos if not _is_bad(r)]
    par = _main_param(good[0]) if good else "E"
    key, unit = _UNITS.get(par, (par, ""))
    for k, (name, getter, u) in enumerate(((par, lambda r: _num(r.get(key)), unit),
                                           ("b", lambda r: _num(r.get("b")), ""))):
        img = np.full((len(ys), len(xs)), np.nan)
        for p, r in pos:
            img[ys.index(p[1]), xs.index(p[0])] = np.nan if _is_bad(r) else getter(r)
        sc, pre = _scale(float(np.nanmedian(img))) if np.isfinite(img).any() else (1.0, "")
        ax = fig.add_axes([0.12, 0.55 - 0.47 * k, 0.65, 0.36])
        im = ax.imshow(img / sc, origin="lower", cmap="magma", aspect="auto")
        cb = fig.colorbar(im, ax=ax)
        cb.set_label(f"{name} ({pre}{u})" if u else name)
        ax.set_title(f"{name} over the map (white: failed or missing)", fontsize=9)
        ax.set_xlabel("x index")
        ax.set_ylabel("y index")
    return fig


# --------------------------------------------------------------------------------------
# drivers
# --------------------------------------------------------------------------------------
def _check_rows(rows) -> list[dict]:
    if isinstance(rows, Mapping):
        rows = [rows]
    rows = list(rows)
    if not rows:
        raise InputError("nothing to report: no result rows")
    for i, r in enumerate(rows):
        if not isinstance(r, Mapping):
            raise InputError(f"result row {i} is not a dict (got {type(r).__name__})")
    return [dict(r) for r in rows]


def report_figures(rows: Iterable[Mapping], *, table=None, max_curves: int | None = None,
                   base_dir=None) -> Iterator[tuple[str, Any]]:
    """Yield ``(page name, matplotlib Figure)`` for every page of :func:`page_plan`.

    The caller closes each figure. `table`: ForceTable, path, or None (the rows' table, else
    the default one); `base_dir`: where relative source paths are also looked for.
    """
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "cairo"):
        try:
            matplotlib.use("Agg", force=True)
        except Exception:  # noqa: BLE001 - interactive backend already in use
            pass
    import matplotlib.pyplot as plt

    rows = _check_rows(rows)
    tab, note = _table_for(rows, table)
    bd = Path(base_dir) if base_dir is not None else None
    plan = page_plan(rows, max_curves)
    with plt.rc_context({"pdf.fonttype": 42, "font.size": 8, "axes.titlesize": 8,
                         "text.usetex": False}):
        summaries = _summary_pages(rows, tab, note, max_curves)
        for name in plan:
            if name.startswith("summary:"):
                yield next(summaries)
            elif name.startswith("curve:"):
                i = int(name.split(":")[1])
                yield name, _curve_page(i, rows[i], tab, bd)
            elif name == "model":
                yield name, _model_page(rows, tab, note)
            elif name == "batch":
                yield name, _batch_page(rows)
            elif name == "map":
                yield name, _map_page(rows)


def write_report(rows: Iterable[Mapping], pdf_path, *, table=None,
                 max_curves: int | None = None, progress: bool | None = None,
                 base_dir=None, png_dir=None, png_dpi: int = 60) -> dict:
    """Write the PDF report of `rows` to `pdf_path` atomically; returns a summary dict
    ``{"path", "pages": [names], "n_curves", "n_failed"}``.

    `progress`: a tqdm bar on stderr (default: when there are more than 5 pages).
    `png_dir`: also save every page as ``<png_dir>/page-NN-<name>.png`` (Agg, `png_dpi`);
    their paths are in the returned ``"png"`` list.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    rows = _check_rows(rows)
    out = Path(pdf_path)
    if out.is_dir():
        raise InputError(f"{out}: is a directory; give a .pdf file name")
    parent = out.resolve().parent
    if not parent.exists():
        raise InputError(f"{out}: the folder {parent} does not exist")
    plan = page_plan(rows, max_curves)
    if progress is None:
        progress = len(plan) > 5
    names: list[str] = []
    pngs: list[str] = []
    if png_dir is not None:
        Path(png_dir).mkdir(parents=True, exist_ok=True)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(plan), desc="report", unit="page", leave=False)
    try:
        with atomic_path(out) as tmp, plt.rc_context({"pdf.fonttype": 42}), \
                PdfPages(tmp) as pdf:
            for name, fig in report_figures(rows, table=table, max_curves=max_curves,
                                            base_dir=base_dir):
                pdf.savefig(fig)
                if png_dir is not None:
                    png = Path(png_dir) / f"page-{len(names):02d}-{name.replace(':', '-')}.png"
                    fig.savefig(png, dpi=png_dpi, format="png")
                    pngs.append(str(png))
                plt.close(fig)
                names.append(name)
                if bar is not None:
                    bar.update(1)
            info = pdf.infodict()
            info["Title"] = "afmfit report"
            info["Creator"] = f"afmfit {__version__}"
    finally:
        if bar is not None:
            bar.close()
    return {"path": str(out), "pages": names, "png": pngs, "n_curves": len(rows),
            "n_failed": sum(_is_bad(r) for r in rows)}
