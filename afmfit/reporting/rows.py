"""Result rows for the report: reading them, the fields it looks up, and the page plan.

No plotting here (and no matplotlib import): :func:`load_rows`, :func:`page_plan` and the row
accessors are cheap to import.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from afmfit.errors import InputError

#: results-table lines per summary page
ROWS_PER_SUMMARY_PAGE = 28
#: parameter name -> (row key, SI unit)
UNITS = {"E": ("E_Pa", "Pa"), "t": ("t_N_per_m", "N/m"), "r": ("r_m", "m")}


def load_rows(path) -> list[dict]:
    """Read result rows from a file of ``afmfit fit``.

    Parameters
    ----------
    path : str or os.PathLike
        The JSON list of ``afmfit fit --json`` (or :meth:`afmfit.FitResults.to_json`), or
        the CSV of ``afmfit fit --out`` (read by :func:`afmfit.fitting.schema.read_csv`).

    Returns
    -------
    list of dict
        The rows, in file order.

    Raises
    ------
    InputError
        The file is missing, a folder, unreadable, not JSON (or a rows CSV), empty, or not
        fit results (no ``E_Pa``/``solved_for``/``error`` key in any row).
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    if p.is_dir():
        raise InputError(f"{p}: is a directory; give the JSON of 'afmfit fit --json'")
    if p.suffix.lower() == ".csv":
        from afmfit.fitting.schema import read_csv

        return read_csv(p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read it ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}: not valid JSON (line {exc.lineno}: {exc.msg}); give the output "
                         "of 'afmfit fit --json'") from None
    if not isinstance(data, list) or not data:
        raise InputError(f"{p}: holds no result rows (expected the JSON list of "
                         "'afmfit fit --json')")
    bad = [i for i, r in enumerate(data) if not isinstance(r, Mapping)]
    if bad:
        raise InputError(f"{p}: entry {bad[0]} is not a JSON object (a fit result row)")
    rows = [dict(r) for r in data]
    if not any(("E_Pa" in r or "error" in r or "solved_for" in r) for r in rows):
        raise InputError(f"{p}: these are not afmfit fit results (no E_Pa/solved_for/error "
                         "keys); give the output of 'afmfit fit --json'")
    return rows


def check_rows(rows) -> list[dict]:
    """`rows` (one mapping or an iterable of them) as a new list of dicts; InputError if
    there are none or one is not a mapping."""
    if isinstance(rows, Mapping):
        rows = [rows]
    rows = list(rows)
    if not rows:
        raise InputError("nothing to report: no result rows")
    for i, r in enumerate(rows):
        if not isinstance(r, Mapping):
            raise InputError(f"result row {i} is not a dict (got {type(r).__name__})")
    return [dict(r) for r in rows]


def setting(row: Mapping, name: str, default=None):
    """The fit option `name` the row was fitted with (its ``settings``, a key of
    :data:`afmfit.fitting.settings.ROW_SETTINGS`), `default` when it is None or absent."""
    settings = row.get("settings")
    v = settings.get(name) if isinstance(settings, Mapping) else None
    return default if v is None else v


def row_file(row: Mapping) -> str | None:
    """The source file of a row.

    Parameters
    ----------
    row : mapping
        A result row; the file is its ``file`` (as given to ``afmfit fit``).

    Returns
    -------
    str or None
        The path as written in the row, None when it names none.
    """
    v = row.get("file")
    return None if v is None else str(v)


def row_curve_index(row: Mapping) -> int:
    """The curve index within its file.

    Parameters
    ----------
    row : mapping
        A result row; the index is its ``curve``.

    Returns
    -------
    int
        The index, 0 when the row has none (a file that could not be read).
    """
    v = row.get("curve")
    try:
        return int(v)
    except (TypeError, ValueError):
        return 0


def label(row: Mapping, i: int) -> str:
    """The curve's name on the pages: file name and index (``c0.csv#0``), ``curve i`` when
    the row names no file."""
    f = row_file(row)
    if not f:
        return f"curve {i}"
    return Path(f).name if row.get("curve") is None else f"{Path(f).name}#{row_curve_index(row)}"


def is_bad(row: Mapping) -> bool:
    """True for a curve that could not be fitted (the row has an ``error``)."""
    return bool(row.get("error"))


def num(v) -> float:
    """`v` as a float, NaN when it is not a number."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        return float("nan")
    return x


def fin(v) -> bool:
    """True when `v` is a finite number."""
    return math.isfinite(num(v))


def main_param(row: Mapping) -> str:
    """The deduced parameter's name (first of ``solved_for``; ``"E"`` by default)."""
    sf = row.get("solved_for") or ["E"]
    return str(sf[0]) if sf else "E"


def contact_of(row: Mapping) -> str:
    """The tip-sample contact condition of the row (its ``contact``, else its settings';
    ``frictionless`` by default)."""
    return str(row.get("contact") or setting(row, "contact", "frictionless"))


def is_map(positions: Sequence | None) -> bool:
    """True when at least two rows have a force-map grid position (see
    :func:`afmfit.reporting.data.map_positions`)."""
    return sum(p is not None for p in positions or ()) >= 2


def page_plan(rows: Sequence[Mapping], max_curves: int | None = None,
              positions: Sequence | None = None) -> list[str]:
    """Names of the pages of the report of `rows`, in order.

    Parameters
    ----------
    rows : sequence of mapping
        Result rows.
    max_curves : int, optional
        At most this many ``curve:<i>`` (and ``row:<i>``) pages, in row order (None: one
        per row).
    positions : sequence, optional
        The rows' (x, y) grid indices on a force map, None for a row off a map
        (:func:`afmfit.reporting.data.map_positions`); None: no map page.

    Returns
    -------
    list of str
        ``summary:<k>`` (one per :data:`ROWS_PER_SUMMARY_PAGE` rows), ``curve:<i>`` (fitted
        or failed), ``model``, ``batch`` (two or more fitted curves), ``map`` (two or more
        rows with a grid position), then the appendix ``row:<i>`` (every field of the
        curve's row); see docs/method/report.md.
    """
    n = len(rows)
    n_sum = max(1, math.ceil(n / ROWS_PER_SUMMARY_PAGE))
    pages = [f"summary:{k}" for k in range(n_sum)]
    good = [i for i, r in enumerate(rows) if not is_bad(r)]
    # a failed curve gets its page too (raw curve, the stage it stopped at, why)
    drawn = list(range(n)) if max_curves is None else list(range(n))[:max(0, int(max_curves))]
    pages += [f"curve:{i}" for i in drawn]
    pages.append("model")
    if len(good) >= 2:
        pages.append("batch")
    if is_map(positions):
        pages.append("map")
    pages += [f"row:{i}" for i in drawn]
    return pages
