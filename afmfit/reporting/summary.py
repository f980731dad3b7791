"""The summary pages of the report: settings, the results table, failures and warnings."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence

from afmfit.reporting.canvas import new_page
from afmfit.reporting.formatting import (
    SUMMARY_FOOT,
    SUMMARY_HEAD,
    settings_lines,
    summary_line,
    wrap,
)
from afmfit.reporting.rows import ROWS_PER_SUMMARY_PAGE, is_bad, label

_MONO = {"family": "monospace", "fontsize": 6.4}


def _settings_block(fig, rows, table, table_note, max_curves, y: float) -> float:
    """The first page's settings lines (and the --max-curves note) from height `y` down;
    returns the height below them."""
    for line in settings_lines(rows, table, table_note):
        fig.text(0.05, y, line, fontsize=7.5)
        y -= 0.017
    n = len(rows)
    if max_curves is not None and n > max_curves:
        fig.text(0.05, y, f"per-curve pages: the first {max(0, max_curves)} of "
                 f"{n} curves (--max-curves); the others are "
                 "summarised in this table and on the batch page", fontsize=7.5,
                 color="tab:blue")
        y -= 0.017
    return y - 0.01


def _failures(fig, rows: Sequence[Mapping], chunk, y: float) -> float:
    bad = [i for i in chunk if is_bad(rows[i])]
    if bad:
        fig.text(0.05, y, "Curves that could not be fitted:", fontweight="bold",
                 fontsize=8, color="tab:red")
        y -= 0.016
        for i in bad:
            for piece in wrap(f"{i}: {label(rows[i], i)}: {rows[i]['error']}", 125):
                fig.text(0.05, y, piece, fontsize=7, color="tab:red")
                y -= 0.014
        y -= 0.006
    return y


def _warnings(fig, rows: Sequence[Mapping], chunk, y: float) -> None:
    """The warnings of the chunk's curves, as many as the page holds; the number left out,
    and where they are, when it does not hold them all (they were cut off unsaid)."""
    warned = [i for i in chunk if not is_bad(rows[i]) and rows[i].get("warnings")]
    if not warned:
        return
    items = [(i, w) for i in warned for w in rows[i]["warnings"]]
    shown = 0
    if y > 0.08:
        fig.text(0.05, y, "Warnings (column w):", fontweight="bold", fontsize=8)
        y -= 0.016
        for i, w in items:
            pieces = wrap(f"{i}: {w}", 130)
            if y - 0.013 * len(pieces) < 0.05:
                break
            for piece in pieces:
                fig.text(0.05, y, piece, fontsize=6.5)
                y -= 0.013
            shown += 1
    if shown < len(items):
        left = {i for i, _ in items[shown:]}
        fig.text(0.05, max(y, 0.037), f"... {len(items) - shown} more warnings (curves "
                 f"{', '.join(str(i) for i in sorted(left))}): on their curve and row pages",
                 fontsize=6.5, color="tab:blue")


def summary_pages(rows: Sequence[Mapping], table, table_note, max_curves) -> Iterator:
    """Yield ``("summary:<k>", figure)``: :data:`ROWS_PER_SUMMARY_PAGE` table lines per
    page, the settings on the first, each page's failed curves and warnings below its lines."""
    n = len(rows)
    n_pages = max(1, math.ceil(n / ROWS_PER_SUMMARY_PAGE))
    for k in range(n_pages):
        fig = new_page("afmfit report: summary" + (f" ({k + 1}/{n_pages})" if n_pages > 1
                                                   else ""))
        y = 0.955
        if k == 0:
            y = _settings_block(fig, rows, table, table_note, max_curves, y)
        fig.text(0.03, y, SUMMARY_HEAD, fontweight="bold", **_MONO)
        y -= 0.015
        chunk = range(k * ROWS_PER_SUMMARY_PAGE, min(n, (k + 1) * ROWS_PER_SUMMARY_PAGE))
        for i in chunk:
            color = {"color": "tab:red"} if is_bad(rows[i]) else {}
            fig.text(0.03, y, summary_line(i, rows[i], table), **color, **_MONO)
            y -= 0.0145
        y = _failures(fig, rows, chunk, y - 0.01)
        _warnings(fig, rows, chunk, y)
        fig.text(0.05, 0.02, SUMMARY_FOOT, fontsize=6.5, color="0.35")
        yield f"summary:{k}", fig
