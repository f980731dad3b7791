"""The report's output: every page as a matplotlib figure, and the PDF (and PNG) writer."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import matplotlib
import matplotlib.pyplot as plt
from matplotlib.backends.backend_pdf import PdfPages

from afmfit import __version__
from afmfit.atomic import atomic_path
from afmfit.errors import InputError
from afmfit.reporting.appendix import row_page
from afmfit.reporting.batch_pages import batch_page, map_page, model_page
from afmfit.reporting.curve import curve_page
from afmfit.reporting.data import map_positions, table_for
from afmfit.reporting.rows import check_rows, is_bad, page_plan
from afmfit.reporting.summary import summary_pages

_RC = {"pdf.fonttype": 42, "font.size": 8, "axes.titlesize": 8, "text.usetex": False}


def report_figures(rows: Iterable[Mapping], *, table=None, max_curves: int | None = None,
                   base_dir=None, _positions=None) -> Iterator[tuple[str, Any]]:
    """Yield every page of the report of `rows` as a matplotlib figure.

    Parameters
    ----------
    rows : iterable of mapping
        Result rows (the dicts of ``afmfit fit --json``), or one row.
    table : ForceTable or path, optional
        Force table for the regimes and the model page (default: the rows' ``table_path``,
        else the shipped table; the pages say so when none can be loaded).
    max_curves : int, optional
        At most this many curve pages (None: one per row).
    base_dir : path, optional
        Folder where relative source paths of the rows are also looked for.

    Yields
    ------
    (str, matplotlib.figure.Figure)
        The page name of :func:`page_plan` and its figure; the caller closes each figure.

    Raises
    ------
    InputError
        No rows, or a row that is not a mapping.
    """
    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "cairo"):
        try:
            matplotlib.use("Agg", force=True)
        except Exception:  # noqa: BLE001 - interactive backend already in use
            pass
    rows = check_rows(rows)
    tab, note = table_for(rows, table)
    bd = Path(base_dir) if base_dir is not None else None
    positions = map_positions(rows, bd) if _positions is None else _positions
    plan = page_plan(rows, max_curves, positions)
    with plt.rc_context(_RC):
        summaries = summary_pages(rows, tab, note, max_curves)
        for name in plan:
            if name.startswith("summary:"):
                yield next(summaries)
            elif name.startswith("curve:"):
                i = int(name.split(":")[1])
                yield name, curve_page(i, rows[i], tab, bd)
            elif name == "model":
                yield name, model_page(rows, tab, note)
            elif name == "batch":
                yield name, batch_page(rows)
            elif name == "map":
                yield name, map_page(rows, positions)
            elif name.startswith("row:"):
                i = int(name.split(":")[1])
                yield name, row_page(i, rows[i])


def _output(pdf_path) -> Path:
    out = Path(pdf_path)
    if out.is_dir():
        raise InputError(f"{out}: is a directory; give a .pdf file name")
    parent = out.resolve().parent
    if not parent.exists():
        raise InputError(f"{out}: the folder {parent} does not exist")
    return out


def write_report(rows: Iterable[Mapping], pdf_path, *, table=None,
                 max_curves: int | None = None, progress: bool | None = None,
                 base_dir=None, png_dir=None, png_dpi: int = 110) -> dict:
    """Write the PDF report of `rows` atomically (temporary file, then ``os.replace``).

    Parameters
    ----------
    rows : iterable of mapping
        Result rows (the dicts of ``afmfit fit --json``), or one row.
    pdf_path : str or os.PathLike
        The PDF to write; its folder must exist.
    table, max_curves, base_dir
        As for :func:`report_figures`.
    progress : bool, optional
        A tqdm bar on stderr (None: when there are more than 5 pages).
    png_dir : str or os.PathLike, optional
        Also save every page as ``<png_dir>/page-NN-<name>.png`` (created if needed).
    png_dpi : int, optional
        Resolution of the PNG pages.

    Returns
    -------
    dict
        ``{"path", "pages": [names], "png": [paths], "n_curves", "n_failed"}``.

    Raises
    ------
    InputError
        No rows, a row that is not a mapping, `pdf_path` a folder or in a missing folder.
    OSError
        The PDF or a PNG cannot be written.
    """
    matplotlib.use("Agg", force=True)
    rows = check_rows(rows)
    out = _output(pdf_path)
    bd = Path(base_dir) if base_dir is not None else None
    positions = map_positions(rows, bd)
    plan = page_plan(rows, max_curves, positions)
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
                                            base_dir=base_dir, _positions=positions):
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
            "n_failed": sum(is_bad(r) for r in rows)}
