"""The report's appendix: one page per curve listing every field of its result row.

The fields are those of :data:`afmfit.fitting.schema.FIELDS`, in its order, each value in its
schema unit with an SI prefix and the field's meaning beside it (lines of
:func:`afmfit.reporting.formatting.row_lines`).
"""

from __future__ import annotations

from collections.abc import Mapping

from afmfit.reporting.canvas import new_page
from afmfit.reporting.formatting import row_lines, wrap
from afmfit.reporting.rows import label

_STEP = 0.0091  # line height (fraction of the page)
_BOTTOM = 0.045  # the lowest line's height: above the footer
_NAME = {"family": "monospace", "fontsize": 5.8}


def row_page(i: int, row: Mapping):
    """The appendix page of curve `i`: its row's fields, values (SI, prefixed) and meanings."""
    fig = new_page(f"curve {i}: {label(row, i)}: the result row")
    fig.text(0.04, 0.952, "every field of the row (afmfit fit --json / --out), values in "
             "the field's SI unit; long values are cut here, the JSON and CSV hold them "
             "whole", fontsize=6.5, color="0.35")
    y = 0.935
    entries = [(name, lines, wrap(meaning, 62)) for name, lines, meaning in row_lines(row)]
    # a long row (a force map's, with the adhesion fields) ran off the page and under the
    # footer: the lines shrink to fit between the heading and the footer
    height = _STEP * sum(max(len(lines), len(said)) for _, lines, said in entries)
    shrink = min(1.0, (y - _BOTTOM) / height) if height else 1.0
    step = _STEP * shrink
    name_kw = dict(_NAME, fontsize=_NAME["fontsize"] * shrink)
    for name, lines, said in entries:
        fig.text(0.04, y, name, **name_kw)
        for k, piece in enumerate(lines):
            fig.text(0.22, y - k * step, piece, fontsize=5.8 * shrink)
        for k, piece in enumerate(said):
            fig.text(0.66, y - k * step, piece, fontsize=5.3 * shrink, color="0.4")
        y -= step * max(len(lines), len(said))
    return fig
