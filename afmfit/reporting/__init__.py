"""The PDF report of a batch of fits (``afmfit report``): result rows in, pages out.

The pages are described in docs/method/report.md. Rows are the dicts of
``afmfit fit --json`` (or :func:`load_rows` of its file); :func:`page_plan` names the pages,
:func:`report_figures` draws them, :func:`write_report` writes the PDF. The modules: ``rows``
(reading rows, the page plan), ``formatting`` (every printed string), ``data`` (what is
drawn, computed), and the drawing leaves ``canvas``, ``summary``, ``curve``, ``batch_pages``,
``appendix`` (every field of each row), ``writer``. Only the drawing leaves import
matplotlib, and this package reaches them on first use of :func:`report_figures` or
:func:`write_report`, so importing it is cheap.
"""

from __future__ import annotations

import importlib

from afmfit.reporting.formatting import format_value, param_text
from afmfit.reporting.rows import (
    ROWS_PER_SUMMARY_PAGE,
    load_rows,
    page_plan,
    row_curve_index,
    row_file,
)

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

#: names served by the matplotlib-importing ``writer`` module, loaded on first access
_DRAWING = {"report_figures", "write_report"}


def __getattr__(name: str):
    if name in _DRAWING:
        return getattr(importlib.import_module("afmfit.reporting.writer"), name)
    raise AttributeError(f"module 'afmfit.reporting' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | _DRAWING)
