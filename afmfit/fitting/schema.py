"""The row of one fitted curve, declared once: every field's name, unit, type and meaning.

The JSON of ``afmfit fit --json``, the CSV of ``--out`` (:func:`write_csv`, its header led by
:data:`STABLE_KEYS`; :func:`read_csv` reads it back), the Python API's :class:`CurveResult` /
``FitResults``, the CLI summary and the report (its ``row:<i>`` appendix) all read
:data:`FIELDS`; ``docs/user-guide.md`` ("Output columns") documents the
same fields with the same units (tests/test_schema.py checks both). Values are SI; the key
of a quantity with a unit ends in it (``_m``, ``_Pa``, ``_N_per_m``, ``_N``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

__all__ = ["ADHESION_KEYS", "DISPLAY", "FIELDS", "PARAM_KEY", "STABLE_KEYS", "CurveResult",
           "Field", "display", "field", "is_rows_csv", "read_csv", "write_csv"]


class Field(NamedTuple):
    """One key of a row.

    `unit`: its SI unit ("" when dimensionless or structured); `type`: the JSON type
    (``"number"``, ``"integer"``, ``"string"``, ``"list"``, ``"object"``, optionally
    ``" | null"``); `stable`: in every row, first in every CSV; `summary`: how the CLI summary
    shows it, a format of ``value`` found in its text (None: left out of the summary on
    purpose, JSON and CSV carry it).
    """

    name: str
    unit: str
    type: str
    meaning: str
    stable: bool = False
    summary: str | None = None


_N, _S, _L, _O, _I = "number | null", "string | null", "list | null", "object | null", \
    "integer | null"

#: every key a row can have, in the order a fitted row has them (the CSV's column order)
FIELDS: tuple[Field, ...] = (
    Field("file", "", "string", "the file, as given", True, "{value}"),
    Field("curve", "", _I, "index of the curve in its file (force maps, QI series)", True,
          "#{value}"),
    Field("solved_for", "", _L, "the deduced parameters, e.g. [\"E\"] or [\"E\", \"t\"]",
          True, "solved for {value[0]}"),
    Field("r_m", "m", _N, "tip radius, given or deduced", True, "r = "),
    Field("E_Pa", "Pa", _N, "Young's modulus (E, not E*), given or deduced", True, "E = "),
    Field("t_N_per_m", "N/m", _N, "surface tension of the solid, given or deduced", True,
          "t = "),
    Field("interval_E_Pa", "Pa", _L, "95 % interval [low, high] of E when deduced", True,
          "(95 %)"),
    Field("interval_t_N_per_m", "N/m", _L, "95 % interval of t when deduced", True, "(95 %)"),
    Field("interval_r_m", "m", _L, "95 % interval of r when deduced", True, "(95 %)"),
    Field("corr_E_t", "", _N, "correlation of E and t when both are deduced", True,
          "corr(E, t) = "),
    Field("bound", "", _O, "a parameter the data do not determine: parameter, side, value "
          "(SI), level, reason", True, "bound: {value[parameter]}"),
    Field("hertz_E_Pa", "Pa", _N, "E of the plain Hertz (paraboloid) fit, no tension", True,
          "Hertz E = "),
    Field("sneddon_E_Pa", "Pa", _N, "E of Sneddon's exact sphere fit, no tension", True,
          "Sneddon E = "),
    Field("a", "N/m^b", _N, "prefactor of the power law F = a·δ^b", True, "a = "),
    Field("b", "", _N, "exponent of the power law", True, "b = "),
    Field("tau", "", _N, "τ = t/(r E*)", True, "tau = "),
    Field("contact_point_m", "m", _N, "tip position at first contact (the onset)", True,
          "contact point = "),
    Field("error", "", _S, "why the curve could not be fitted (None when it was)", True,
          "ERROR {value}"),
    Field("source_path", "", _S, "the file's absolute path"),
    Field("afmfit_version", "", "string", "the version that wrote the row"),
    Field("settings", "", "object", "the options the curve was fitted with (SI)"),
    Field("table_path", "", _S, "the force table used"),
    Field("table_hash", "", _S, "sha256 of the table's content"),
    Field("table_accuracy", "", _N, "the table's measured relative accuracy"),
    Field("tension_lr", "", "object", "likelihood-ratio test of t against t = 0"),
    Field("model", "", "string", "the force model fitted", summary="({value},"),
    Field("nu", "", _N, "Poisson's ratio used", summary="nu = {value}"),
    Field("se_E_Pa", "Pa", _N, "standard error of E when deduced"),
    Field("se_t_N_per_m", "N/m", _N, "standard error of t when deduced"),
    Field("se_r_m", "m", _N, "standard error of r when deduced"),
    Field("interval_method", "", "object", "how each interval was computed"),
    Field("interval_level", "", _N, "the intervals' confidence level"),
    Field("corr", "", "object", "correlation matrix of the fitted parameters"),
    Field("variance_inflation", "", "object", "each parameter of the main fit: its variance "
          "over the one independent, equal errors give (correlated, uneven noise)"),
    Field("se_a", "N/m^b", _N, "standard error of a"),
    Field("se_b", "", _N, "standard error of b"),
    Field("powerlaw_delta_max_m", "m", _N, "deepest indentation of the power-law fit"),
    Field("tau_eq3", "", _N, "τ from the seed's eq. 3 and b", summary="tau(eq. 3) = "),
    Field("se_contact_point_m", "m", _N, "standard error of the contact point when fitted"),
    Field("contact_method", "", "string", "how the contact point was found (fit or the "
          "--onset method)", summary="onset {value}"),
    Field("rms_N", "N", _N, "residual RMS of the model fit", summary="residual RMS = "),
    Field("r2", "", _N, "coefficient of determination of the model fit", summary="R2 = "),
    Field("n_points", "", _I, "points in the fit", summary="points = {value}"),
    Field("warnings", "", "list", "messages about this curve", summary="warning: {value[0]}"),
    Field("onset_sensitivity", "", "object", "the deduced value with the contact point "
          "shifted"),
    Field("apparent_E", "", "object", "Hertz E of the data against depth"),
    Field("adhesion", "", "object", "snap-in, pull-off and their ratio to the maximum force"),
    Field("sneddon_interval_E_Pa", "Pa", _L, "95 % interval of the Sneddon E",
          summary="Sneddon E = "),
    Field("sneddon_se_E_Pa", "Pa", _N, "standard error of the Sneddon E"),
    Field("sneddon_rms_N", "N", _N, "residual RMS of the Sneddon fit"),
    Field("sneddon_n_points", "", _I, "points of the Sneddon fit"),
    Field("sneddon_contact_point_m", "m", _N, "contact point of the Sneddon fit"),
    Field("quality", "", _S, "good, poor or failed", summary="quality: {value}"),
    Field("quality_reasons", "", "list", "why a fit is poor", summary="{value[0]}"),
    Field("residual_stats", "", "object", "reduced χ² and lag-1 autocorrelations"),
    Field("at_bound", "", "list", "the deduced parameters that ended on a bound"),
    Field("fit_bounds", "", "object", "the physical bounds of the main fit (SI)"),
    Field("bound_message", "", _S, "the likely cause of a fit on a bound"),
    Field("errors", "", "object", "side stages that failed, {stage: message}",
          summary="not computed: "),
    Field("error_stage", "", _S, "where the fit stopped"),
    Field("calibration", "", _O, "the calibration errors' effect on the intervals"),
    Field("regime", "", _S, "whether Hertz/Sneddon is within the accuracy at this τ"),
    Field("fit_range", "", _S, "the --range text"),
    Field("fit_delta_max_m", "m", _N, "the fit window's depth limit (--range's upper end or "
          "the table's depth; the curve may end shallower)"),
    Field("fit_delta_min_m", "m", _N, "the fit window's shallow limit (--range's lower end)"),
    Field("contact", "", "string", "contact condition", summary="{value})"),
    Field("r_source", "", "string", "where r came from (option --r, file, solved)"),
    Field("preprocessing", "", "object", "what was done to the raw curve"),
    # the adhesive fit of the retract (--adhesion): null in the rows of other fits
    Field("adhesion_model", "", _S, "the adhesive model fitted to the retract (--adhesion): "
          "jkr (t = 0) or jkr_tension", summary="adhesion ({value},"),
    Field("adhesion_solved_for", "", _L, "what the adhesive fit deduced, e.g. [\"E\", \"w\"]"),
    Field("w_J_per_m2", "J/m^2", _N, "work of adhesion of the retract fit, given or deduced",
          summary="w = "),
    Field("interval_w_J_per_m2", "J/m^2", _L, "95 % interval of w when deduced",
          summary="(95 %)"),
    Field("se_w_J_per_m2", "J/m^2", _N, "standard error of w when deduced"),
    Field("adhesion_E_Pa", "Pa", _N, "E of the adhesive retract fit, given or deduced",
          summary="adhesion E = "),
    Field("interval_adhesion_E_Pa", "Pa", _L, "95 % interval of the adhesive fit's E",
          summary="(95 %)"),
    Field("adhesion_t_N_per_m", "N/m", _N, "t of the adhesive retract fit (0 for jkr)",
          summary="adhesion t = "),
    Field("interval_adhesion_t_N_per_m", "N/m", _L, "95 % interval of the adhesive fit's t "
          "(jkr_tension)"),
    Field("corr_E_w", "", _N, "correlation of E and w in the adhesive fit",
          summary="corr(E, w) = "),
    Field("corr_t_w", "", _N, "correlation of t and w in the adhesive fit (jkr_tension)"),
    Field("adhesion_corr_E_t", "", _N, "correlation of E and t in the adhesive fit "
          "(jkr_tension)"),
    Field("pull_off_model_N", "N", _N, "the adhesive model's pull-off: its most negative "
          "force on the branch the cantilever follows", summary="pull-off: model "),
    Field("pull_off_measured_N", "N", _N, "the most negative force of the fitted retract",
          summary="measured "),
    Field("adhesion_k_N_per_m", "N/m", _N, "cantilever stiffness of the jump-off (null: "
          "displacement control)"),
    Field("adhesion_contact_point_m", "m", _N, "contact point of the adhesive retract fit"),
    Field("adhesion_rms_N", "N", _N, "residual RMS of the adhesive fit"),
    Field("adhesion_r2", "", _N, "coefficient of determination of the adhesive fit",
          summary="adhesion R2 = "),
    Field("adhesion_n_points", "", _I, "points in the adhesive fit"),
    Field("adhesion_bound", "", _O, "w or t the retract does not determine: parameter, side, "
          "value (SI), level, reason", summary="adhesion bound: {value[parameter]}"),
    Field("adhesion_fit", "", _O, "what the report draws: the adhesive model, its parameters "
          "(SI), the fitted window and the jump-off"),
)

_BY_NAME = {f.name: f for f in FIELDS}
#: the keys of the adhesive retract fit (``--adhesion``), the last of :data:`FIELDS`
ADHESION_KEYS = tuple(f.name for f in FIELDS[[f.name for f in FIELDS].index("adhesion_model"):])
#: keys every row has, first in every CSV
STABLE_KEYS = tuple(f.name for f in FIELDS if f.stable)
#: the row key of each fit parameter
PARAM_KEY = {"E": "E_Pa", "t": "t_N_per_m", "r": "r_m"}
#: the units the CLI summary shows an SI unit in: (scale, unit shown) by magnitude
#: (:func:`display`)
DISPLAY = {"m": ((1e9, "nm"), (1e6, "µm"), (1e3, "mm")),
           "Pa": ((1.0, "Pa"), (1e-3, "kPa"), (1e-6, "MPa"), (1e-9, "GPa")),
           "N/m": ((1e3, "mN/m"),),
           "N": ((1e12, "pN"), (1e9, "nN"), (1e6, "µN")),
           "J/m^2": ((1e3, "mJ/m^2"),)}


def display(unit: str, value) -> tuple[float, str]:
    """(scale, unit) the CLI summary shows a `value` [SI `unit`] in: the first of
    :data:`DISPLAY`'s choices in which it prints below 1000 (a 10 µm tip as 10 µm, not
    1e+04 nm), the last one beyond. Surface tension and work of adhesion stay in mN/m and
    mJ/m^2, their usual units.

    Parameters
    ----------
    unit : str
        A key of :data:`DISPLAY`.
    value : float or None
        The value [SI]; None or not finite: the first choice.

    Returns
    -------
    (float, str)
        The factor from SI and the unit shown.
    """
    choices = DISPLAY[unit]
    try:
        a = abs(float(value))
    except (TypeError, ValueError):
        return choices[0]
    if not math.isfinite(a):
        return choices[0]
    for scale, shown in choices:
        if a * scale < 999.95:  # 999.95 prints as 1000 with 4 digits
            return scale, shown
    return choices[-1]


def field(name: str) -> Field:
    """The declaration of a row key.

    Parameters
    ----------
    name : str

    Returns
    -------
    Field

    Raises
    ------
    KeyError
        `name` is not a row key.
    """
    return _BY_NAME[name]


@dataclass(frozen=True)
class CurveResult:
    """One fitted curve: a row of ``afmfit fit --out`` (SI), every field of :data:`FIELDS`
    an attribute (None when the row lacks it), e.g. ``res.E_Pa``, ``res.interval_E_Pa``.

    Attributes
    ----------
    row : dict
        The whole row, in its order: every key of ``afmfit fit --json``.
    """

    row: dict

    @classmethod
    def from_dict(cls, row: Mapping[str, Any]) -> CurveResult:
        """The result of one row (a dict as ``afmfit fit --json`` prints it)."""
        return cls(dict(row))

    from_row = from_dict

    def to_dict(self) -> dict:
        """The row as a plain, JSON-able dict (SI units)."""
        return dict(self.row)

    def replace(self, **changes) -> CurveResult:
        """A copy with some fields changed (rows are not mutated)."""
        return CurveResult({**self.row, **changes})

    @property
    def ok(self) -> bool:
        """True when the curve was fitted (no ``error``)."""
        return not self.row.get("error")

    def __getitem__(self, key: str) -> Any:
        """Any key of the row, e.g. ``res["tau"]``."""
        return self.row[key]

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={getattr(self, k)!r}" for k in _REPR)
        return f"CurveResult({shown})"

    def summary(self) -> str:
        """The block ``afmfit fit`` prints for this curve (values with intervals in the units
        that suit them, references, quality, warnings); ``print(res)`` prints it."""
        from .text import summary_lines  # text imports this module

        return "\n".join(summary_lines(self.row))

    __str__ = summary


_REPR = ("file", "curve", "solved_for", "r_m", "E_Pa", "t_N_per_m", "interval_r_m",
         "interval_E_Pa", "interval_t_N_per_m", "hertz_E_Pa", "sneddon_E_Pa", "error")


def _attribute(f: Field) -> property:
    doc = f.meaning + (f" ({f.unit})" if f.unit else "")
    if f.type.startswith("list") and not f.unit:  # lists of names: empty, never None
        return property(lambda self: list(self.row.get(f.name) or []), doc=doc)
    return property(lambda self: self.row.get(f.name), doc=doc)


for _f in FIELDS:
    setattr(CurveResult, _f.name, _attribute(_f))


def columns(rows) -> list[str]:
    """The CSV columns of some rows.

    Parameters
    ----------
    rows : iterable of dict

    Returns
    -------
    list of str
        :data:`STABLE_KEYS`, then every other key in order of first appearance.
    """
    keys = list(STABLE_KEYS)
    known = set(keys)
    for row in rows:
        for k in row:
            if k not in known:
                keys.append(k)
                known.add(k)
    return keys


_columns = columns  # write_csv's parameter of that name hides the function there


#: nested values' JSON (one encoder: json.dumps with an option builds one per call)
_JSON = json.JSONEncoder(allow_nan=False).encode


def _csv_value(v):
    if v is None:
        return ""
    if isinstance(v, (dict, list)):
        return _JSON(v)
    return v


def write_csv(rows, path, columns=None) -> None:
    """Write rows as ``afmfit fit --out`` does: one per curve, the columns of :func:`columns`,
    nested values as JSON, atomically (temp + replace).

    Parameters
    ----------
    rows : list of dict, an iterable of them, or a callable returning a fresh iterator
        A callable is called twice (once for the columns, once for the rows), so a long
        batch need not be in memory; an iterable needs `columns`.
    path : str or path-like
    columns : list of str, optional
        The columns, as :func:`columns` gives them for these rows (a caller that saw the
        rows go by has them; then the rows are read once).

    Raises
    ------
    OSError
        The file cannot be written.
    """
    import csv

    from afmfit.atomic import atomic_path

    if columns is not None:
        keys, again = list(columns), (lambda: iter(rows))
    else:
        again = rows if callable(rows) else (lambda: iter(rows))
        keys = _columns(again())
    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for row in again():
            w.writerow([_csv_value(row.get(k)) for k in keys])


def _from_csv(name: str, text: str):
    """A CSV cell back to its value, by the field's declared type (unknown keys: as text)."""
    if text == "":
        return None
    f = _BY_NAME.get(name)
    kinds = f.type.split(" | ") if f is not None else ["string"]
    if "list" in kinds or "object" in kinds:
        return json.loads(text)
    if "integer" in kinds:
        return int(text)
    if "number" in kinds:
        return float(text)
    return text


def is_rows_csv(path) -> bool:
    """True when `path` is a CSV of :func:`write_csv` (its header starts with
    :data:`STABLE_KEYS`), not a force-curve table."""
    import csv

    try:
        with open(path, newline="", encoding="utf-8") as fh:
            header = next(csv.reader(fh), [])
    except (OSError, UnicodeDecodeError):
        return False
    return tuple(header[:len(STABLE_KEYS)]) == STABLE_KEYS


def read_csv(path) -> list[dict]:
    """The rows of a CSV written by :func:`write_csv` (``afmfit fit --out``).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    list of dict
        One row per line, each value back to its :data:`FIELDS` type (nested values parsed
        from their JSON, empty cells None); a key the row did not have in the batch (an
        empty cell of a column other rows fill) is None, as in the DataFrame.

    Raises
    ------
    InputError
        The file cannot be read, is not a CSV of ``afmfit fit --out``, or a cell does not
        hold its field's type.
    """
    import csv

    from afmfit.errors import InputError

    if not is_rows_csv(path):
        raise InputError(f"{path}: not a CSV of 'afmfit fit --out' (its header must start "
                         f"with {','.join(STABLE_KEYS[:3])},...)")
    rows = []
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        keys = next(reader)
        for n, cells in enumerate(reader, start=2):
            if len(cells) != len(keys):
                raise InputError(f"{path}, line {n}: {len(cells)} cells for {len(keys)} "
                                 "columns; give the CSV as 'afmfit fit --out' wrote it")
            try:
                rows.append({k: _from_csv(k, c) for k, c in zip(keys, cells, strict=True)})
            except ValueError as exc:
                raise InputError(f"{path}, line {n}: cannot read a cell ({exc})") from None
    if not rows:
        raise InputError(f"{path}: holds no result rows")
    return rows
