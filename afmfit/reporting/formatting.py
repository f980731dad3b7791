"""The report's text: numbers with SI prefixes, the deduced parameter, regimes, page lines.

Every string the pages print is made here (no matplotlib): the summary's settings block and
table lines, the curve page's value lines, the failed curve's lines.
"""

from __future__ import annotations

import json
import math
import textwrap
from collections.abc import Mapping, Sequence

from afmfit import __version__
from afmfit.errors import AfmfitError
from afmfit.reporting.rows import (
    UNITS,
    contact_of,
    fin,
    is_bad,
    label,
    main_param,
    num,
    setting,
)

#: F/F_Sneddon departure below which a curve is called "Sneddon/Hertz ok" in the regime column
REGIME_TOLERANCE = 0.01
_PREFIX = [(1e9, "G"), (1e6, "M"), (1e3, "k"), (1.0, ""), (1e-3, "m"), (1e-6, "µ"),
           (1e-9, "n"), (1e-12, "p"), (1e-15, "f")]
#: header of the summary's results table (the widths of :func:`summary_line`)
SUMMARY_HEAD = (f"{'#':>3} {'curve':<22} {'E (or r)':<30} {'t':<30} {'b':>7} {'Hertz E':>11} "
                f"{'tau':>9} {'regime':<18} {'w':>2}")
#: footnote of every summary page
SUMMARY_FOOT = ("E, t (r where deduced): value [95 % interval, same unit], a bound, or given; "
                "b of F = a·δ^b on (0, r/4]; Hertz E: paraboloid, t = 0; tau = t/(r E*); "
                "w: number of warnings")


def scale(value: float) -> tuple[float, str]:
    """(factor, SI prefix) to print `value` with 1 to 999 before the prefix."""
    a = abs(value)
    if not math.isfinite(a) or a == 0:
        return 1.0, ""
    for s, p in _PREFIX:
        if a >= s * 0.9995:
            return s, p
    return _PREFIX[-1]


def format_value(value, unit: str = "", digits: int = 4) -> str:
    """A number as the report prints it, with an SI prefix when it has a unit.

    Parameters
    ----------
    value : float or None
        The value in SI units.
    unit : str, optional
        SI unit symbol (``"Pa"``, ``"N/m"``, ``"m"``); empty: no prefix.
    digits : int, optional
        Significant digits.

    Returns
    -------
    str
        e.g. ``format_value(5012.07, "Pa") == "5.012 kPa"``; ``"-"`` for None or NaN.
    """
    if not fin(value):
        return "-"
    v = float(value)
    if not unit:
        return f"{v:.{digits}g}"
    s, p = scale(v)
    return f"{v / s:.{digits}g} {p}{unit}"


def interval_text(lo, hi, unit: str, scale_of: float) -> str:
    """`` [lo, hi]`` in the prefix of `scale_of` (empty when a bound is missing)."""
    if not (fin(lo) and fin(hi)):
        return ""
    s, p = scale(scale_of)
    return f" [{float(lo) / s:.4g}, {float(hi) / s:.4g}]"


def param_text(row: Mapping, name: str | None = None) -> str:
    """The deduced parameter as the summary prints it.

    Parameters
    ----------
    row : mapping
        A result row.
    name : str, optional
        ``"E"``, ``"t"`` or ``"r"`` (default: the row's first ``solved_for``).

    Returns
    -------
    str
        e.g. ``"E = 5.012 kPa [4.995, 5.029]"``; ``"t < 1 mN/m (bound)"`` when the row
        holds a bound instead of a value; ``"E = -"`` when it holds neither.
    """
    name = name or main_param(row)
    key, unit = UNITS.get(name, (name, ""))
    v = row.get(key)
    iv = row.get(f"interval_{key}") or [None, None]
    if not fin(v):
        bound = row.get("bound")
        if isinstance(bound, Mapping) and bound.get("parameter") in (name, key):
            side = bound.get("side", "")
            if not fin(bound.get("value")):  # the walk found none ("t < - (bound)" before)
                return f"{name}: no {side or ''} bound found".replace("  ", " ")
            op = "<" if str(side).startswith(("u", "<", "max")) else ">"
            return f"{name} {op} {format_value(bound.get('value'), unit)} (bound)"
        return f"{name} = -"
    return f"{name} = {format_value(v, unit)}{interval_text(iv[0], iv[1], unit, float(v))}"


def regime(row: Mapping, table) -> str:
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
    tau = num(row.get("tau"))
    if not math.isfinite(tau):
        return "table (t=0)" if str(row.get("model") or "").startswith("table") else \
            "Sneddon (t=0)"
    if tau <= 0:
        return "t = 0"
    r = num(row.get("r_m"))
    dmax = num(row.get("powerlaw_delta_max_m"))
    dr = 0.25 if not (math.isfinite(dmax) and math.isfinite(r) and r > 0) else dmax / r
    excess = None
    if table is not None:
        try:
            dr = min(max(dr, float(table.delta[0])), float(table.delta[-1]))
            nu = num(row.get("nu")) if fin(row.get("nu")) else 0.5
            excess = math.expm1(float(table.log_ratio(dr, tau, nu, contact_of(row))))
        except AfmfitError:
            excess = None
    if excess is None:
        return "tension" if tau > 1e-2 else "Hertz-like"
    if abs(excess) < REGIME_TOLERANCE:
        return f"Hertz ok ({100 * excess:+.1f}%)"
    return f"tension ({100 * excess:+.0f}%)"


def wrap(text: str, width: int) -> list[str]:
    """`text` cut into lines of at most `width` characters (one empty line for no text)."""
    return textwrap.wrap(str(text), width) or [""]


def quality_text(row: Mapping) -> str:
    """``quality: <verdict> (<reasons>)``, empty when the row has no verdict."""
    q = row.get("quality")
    if not q:
        return ""
    reasons = row.get("quality_reasons") or []
    return f"quality: {q}" + (" (" + "; ".join(reasons) + ")" if reasons else "")


def _uniq(rows: Sequence[Mapping], key: str, of_settings: bool = False) -> str:
    """The distinct values of row key `key` (with `of_settings`: of the fit option `key`)
    over the rows, at most four, joined."""
    vals = []
    for r in rows:
        if is_bad(r) and not of_settings and key not in r:
            continue
        v = setting(r, key) if of_settings else r.get(key)
        if isinstance(v, list | dict):
            v = json.dumps(v)
        elif isinstance(v, float):
            v = f"{v:.4g}"
        if v is not None and v not in vals:
            vals.append(v)
    if not vals:
        return "-"
    return ", ".join(str(v) for v in vals[:4]) + (" ..." if len(vals) > 4 else "")


def _methods(rows: Sequence[Mapping]) -> str:
    out = []
    for r in rows:
        m = r.get("interval_method")
        vals = m.values() if isinstance(m, Mapping) else ([m] if m else [])
        out += [str(v) for v in vals if str(v) not in out]
    return ", ".join(dict.fromkeys(out)) or "-"


def settings_lines(rows: Sequence[Mapping], table, table_note) -> list[str]:
    """The settings block of the first summary page: batch settings, versions, the table."""
    good = [r for r in rows if not is_bad(r)]
    lines = [
        f"curves: {len(rows)} ({len(good)} fitted, {len(rows) - len(good)} failed)",
        f"solved for: {_uniq(rows, 'solved_for')}    model: {_uniq(rows, 'model')}    "
        f"nu: {_uniq(rows, 'nu')}    contact: {contact_of(rows[0]) if rows else '-'}",
        f"onset: {_uniq(rows, 'contact_method')}    fit range: "
        f"{_uniq(rows, 'fit_range')} (window up to δ = "
        f"{_uniq(rows, 'fit_delta_max_m')} m)    segment: {_uniq(rows, 'segment', True)}",
        f"tip radius r: {_uniq(rows, 'r_m')} m    interval: {_uniq(rows, 'interval_level')} "
        f"({_methods(rows)})",
        f"afmfit version (fit): {_uniq(rows, 'afmfit_version')}    (report): "
        f"{__version__}",
    ]
    hashes = _uniq(rows, "table_hash")
    if table is not None:
        lines.append(f"table: {table.path}")
        lines.append(f"  sha256 {table.content_hash}")
        lines.append(f"  tau in [{table.tau[0]:.3g}, {table.tau[-1]:.3g}], delta/r in "
                     f"[{table.delta[0]:.3g}, {table.delta[-1]:.3g}]")
        # a line of its own, wrapped: with six slices it ran off the page
        lines += [f"  {piece}" for piece in wrap(
            f"slices: {', '.join(sorted(table.slices))}", 110)]
        lines.append(f"  measured accuracy (relative error of F): {table.accuracy:.2g}")
        if hashes != "-" and table.content_hash and table.content_hash not in hashes:
            lines.append(f"  NOTE: the fits used table hash {hashes}, not this one")
    else:
        lines.append(f"table: none loaded ({table_note}); rows name "
                     f"{_uniq(rows, 'table_path')} {hashes}")
    return lines


def parameter_text(row: Mapping, name: str) -> str:
    """E, t or r as the report shows it: deduced (:func:`param_text`: value [interval], or
    its bound), else ``given`` with its value (t = 0 of a Sneddon fit too), or ``-``."""
    key, unit = UNITS.get(name, (name, ""))
    bound = row.get("bound")
    bounded = isinstance(bound, Mapping) and bound.get("parameter") == name
    if name in (row.get("solved_for") or []) or (bounded and not fin(row.get(key))):
        return param_text(row, name)
    v = row.get(key)
    return f"{name} = {format_value(v, unit)} (given)" if fin(v) else f"{name} = -"


def summary_line(i: int, row: Mapping, table) -> str:
    """Line `i` of the summary's results table (columns of :data:`SUMMARY_HEAD`)."""
    lab = label(row, i)
    lab = lab if len(lab) <= 22 else "..." + lab[-19:]
    if is_bad(row):
        return f"{i:>3} {lab:<22} FAILED: see below"
    first = "r" if "r" in (row.get("solved_for") or []) else "E"
    return (f"{i:>3} {lab:<22} {parameter_text(row, first):<30} "
            f"{parameter_text(row, 't'):<30} {format_value(row.get('b')):>7} "
            f"{format_value(row.get('hertz_E_Pa'), 'Pa'):>11} "
            f"{format_value(row.get('tau'), '', 3):>9} "
            f"{regime(row, table)[:18]:<18} {len(row.get('warnings') or []):>2}")


def headline(row: Mapping) -> str:
    """The first line of a curve page: the deduced parameter, model, rms and R²."""
    return (param_text(row) + f"    model: {row.get('model') or '-'}    "
            f"rms {format_value(row.get('rms_N'), 'N', 3)}    R² "
            f"{format_value(row.get('r2'), '', 5)}")


def value_lines(row: Mapping, table) -> list[str]:
    """The values block of a curve page: E, t, r, ν, τ, a, b, Hertz/Sneddon E, onset, regime."""
    return [
        parameter_text(row, "E"),
        parameter_text(row, "t"),
        f"{parameter_text(row, 'r')}   ν = {format_value(row.get('nu'), '', 3)}",
        f"τ = t/(r E*) = {format_value(row.get('tau'), '', 4)}   eq. 3: "
        f"{format_value(row.get('tau_eq3'), '', 3)}",
        f"a = {format_value(row.get('a'))} N/m^b   b = {format_value(row.get('b'))}"
        f" ± {format_value(row.get('se_b'), '', 2)}",
        f"Hertz E = {format_value(row.get('hertz_E_Pa'), 'Pa')}   Sneddon E = "
        f"{format_value(row.get('sneddon_E_Pa'), 'Pa')}",
        f"contact point = {format_value(row.get('contact_point_m'), 'm', 6)}",
        f"regime: {regime(row, table)}",
    ]


def failure_lines(row: Mapping) -> list[tuple[str, str]]:
    """(text, colour) lines of a failed curve's page: the stage it stopped at, why, the
    other stages that failed and what was found before it stopped."""
    stage = row.get("error_stage") or "-"
    lines = [(f"stopped at stage: {stage}", "tab:red")]
    lines += [(piece, "tab:red") for piece in wrap(f"why: {row.get('error')}", 110)]
    for st, msg in (row.get("errors") or {}).items():
        if st != stage:
            lines += [(piece, "0.2") for piece in wrap(f"also not computed: {st}: {msg}", 110)]
    if fin(row.get("hertz_E_Pa")) or fin(row.get("sneddon_E_Pa")):
        lines.append((f"found before it stopped: Hertz E = "
                      f"{format_value(row.get('hertz_E_Pa'), 'Pa')}   Sneddon E = "
                      f"{format_value(row.get('sneddon_E_Pa'), 'Pa')}", "0.2"))
    return lines


#: the SI unit of a key by its suffix (the schema's rule), longest suffix first
_SUFFIX_UNITS = (("_J_per_m2", "J/m^2"), ("_N_per_m", "N/m"), ("_m_per_V", "m/V"),
                 ("_Pa", "Pa"), ("_N", "N"), ("_m", "m"))
#: the unit of the fit options and parameters named without a suffix (settings, bounds)
_NAME_UNITS = {"r": "m", "E": "Pa", "t": "N/m", "k": "N/m", "invols": "m/V", "w": "J/m^2"}
#: lines of the appendix a field's value may take (the JSON and CSV hold it whole)
ROW_VALUE_LINES = 3
ROW_VALUE_WIDTH = 78


def _unit_of(key: str) -> str:
    k = str(key)
    return _NAME_UNITS.get(k) or next((u for s, u in _SUFFIX_UNITS if k.endswith(s)), "")


def _numbers(v) -> bool:
    return isinstance(v, list) and bool(v) and all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in v)


def value_text(v, unit: str = "") -> str:
    """A value of a row as the appendix prints it, in `unit` (SI) with an SI prefix.

    Parameters
    ----------
    v : number, str, list, dict, bool or None
    unit : str
        The SI unit of `v` (of its elements for a list of numbers).

    Returns
    -------
    str
        ``"5.012 kPa"``; an interval ``"[4.995, 5.029] kPa"``; longer lists of numbers as
        count and range; lists of text joined by ``"; "``; objects as ``key: value`` pairs
        (each in the unit its key names); ``"-"`` for None.
    """
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int) and not unit:
        return str(v)  # a count (n_points 12030, not 1.203e+04)
    if isinstance(v, int | float):
        return format_value(v, unit)
    if isinstance(v, str):
        return v
    if _numbers(v):
        finite = [float(x) for x in v if fin(x)]
        mags = [abs(x) for x in finite if x]
        if unit and len(v) <= 3 and mags and max(mags) > 1e3 * min(mags):  # own prefixes
            return "[" + ", ".join(format_value(x, unit) for x in v) + "]"
        s, p = scale(max(mags, default=1.0)) if unit else (1.0, "")
        tail = f" {p}{unit}" if unit else ""
        if len(v) <= 3:
            return "[" + ", ".join("-" if not fin(x) else f"{float(x) / s:.4g}" for x in v) \
                + "]" + tail
        if not finite:
            return f"{len(v)} values, none finite"
        return f"{len(v)} values, {min(finite) / s:.4g} to {max(finite) / s:.4g}{tail}"
    if isinstance(v, list):
        return "; ".join(value_text(x) for x in v) or "none"
    if isinstance(v, Mapping):
        if set(v) >= {"names", "matrix"}:  # a correlation matrix: its pairs
            n, m = v["names"], v["matrix"]
            return ", ".join(f"corr({n[i]}, {n[j]}) = {m[i][j]:.3f}" for i in range(len(n))
                             for j in range(i + 1, len(n))) or "-"
        # an onset sensitivity's values are in the unit of its parameter
        units = {k: _unit_of(v["parameter"]) if k == "value" and "parameter" in v
                 else _unit_of(k) for k in v}
        return ", ".join(f"{k}: {value_text(x, units[k])}" for k, x in v.items()) or "none"
    return str(v)


def row_lines(row: Mapping) -> list[tuple[str, list[str], str]]:
    """The appendix of a curve: every field of the row, in the schema's order.

    Parameters
    ----------
    row : mapping
        A result row.

    Returns
    -------
    list of (str, list of str, str)
        (key, its value as :func:`value_text` prints it in the field's schema unit, cut into
        at most :data:`ROW_VALUE_LINES` lines, the field's meaning), for every key of
        :data:`afmfit.fitting.schema.FIELDS` the row has; a value of a field with a unit
        ends in it (``E_Pa  5.012 kPa``).
    """
    from afmfit.fitting.schema import FIELDS

    out = []
    for f in FIELDS:
        if f.name not in row:
            continue
        lines = wrap(value_text(row[f.name], f.unit), ROW_VALUE_WIDTH)
        if len(lines) > ROW_VALUE_LINES:
            lines = lines[:ROW_VALUE_LINES]
            lines[-1] = lines[-1][:ROW_VALUE_WIDTH - 2] + " …"
        out.append((f.name, lines, f.meaning + (f" ({f.unit})" if f.unit else "")))
    return out
