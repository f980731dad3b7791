"""``afmfit report``: the PDF report of a fit (re-fitted from curve files, or from saved rows).

Registered in the group of :mod:`afmfit.cli`. Only click, sys and pathlib are imported here at
module level; matplotlib and the fitting code are imported inside the command, so
``import afmfit.cli`` stays light.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from afmfit.cli.choices import RegistryChoice, onset_choices
from afmfit.errors import friendly_errors


@click.command("report")
@click.argument("inputs", nargs=-1, required=True, type=click.Path())
@click.option("--pdf", "pdf_path", type=click.Path(dir_okay=False), required=True,
              help="output PDF file (written atomically)")
@click.option("--max-curves", type=int, default=None,
              help="draw at most N per-curve pages (the rest are in the summary table)")
@click.option("--png-dir", type=click.Path(file_okay=False), default=None,
              help="also save every page as a PNG in this folder")
@click.option("--r", "r", type=float, default=None, help="tip radius (m)")
@click.option("--E", "E", type=float, default=None, help="Young's modulus (Pa)")
@click.option("--t", "t", type=float, default=None, help="surface tension (N/m)")
@click.option("--nu", type=float, default=0.5, show_default=True, help="Poisson's ratio")
@click.option("--contact", type=click.Choice(["frictionless", "bonded"]),
              default="frictionless", show_default=True)
@click.option("--onset", default="fit", show_default=True, type=RegistryChoice(onset_choices),
              help="contact point: fitted (fit) or a method of the onset registry")
@click.option("--range", "fit_range", default=None,
              help="fit range, e.g. 0:12nm, 0:0.25r or 2nm:0.25r (as for 'afmfit fit')")
@click.option("--segment", type=click.Choice(["approach", "retract"]), default="approach",
              show_default=True)
@click.option("--k", "k", type=float, default=None, help="spring constant (N/m)")
@click.option("--invols", type=float, default=None, help="deflection sensitivity (m/V)")
@click.option("--table", "table_path", type=click.Path(), default=None,
              help="force table (default: the rows' table, else the shipped one)")
@click.option("--jobs", type=int, default=1, show_default=True, help="parallel fit processes")
@click.option("--quiet", is_flag=True, help="no progress bars")
@friendly_errors
def report(inputs, pdf_path, max_curves, png_dir, r, E, t, nu, contact, onset, fit_range,
           segment, k, invols, table_path, jobs, quiet):
    """PDF report: summary, one page per curve, the model (b vs tau), the batch.

    INPUTS are either saved results (the JSON of 'afmfit fit --json' or the CSV of
    'afmfit fit --out') or curve files to fit now with the fit options given here.
    """
    from afmfit.errors import InputError

    try:
        if max_curves is not None and max_curves < 0:
            raise InputError("--max-curves must be >= 0")
        from afmfit.fitting.schema import is_rows_csv

        saved = [str(p).lower().endswith(".json") or (str(p).lower().endswith(".csv")
                 and is_rows_csv(p)) for p in inputs]
        if any(saved) and not all(saved):
            raise InputError("give either saved results (.json, or the .csv of 'afmfit fit "
                             "--out') or curve files, not both")
        from afmfit import api

        if all(saved):
            given = [name for name, v in (("--r", r), ("--E", E), ("--t", t), ("--range",
                     fit_range), ("--k", k), ("--invols", invols)) if v is not None]
            if given:
                click.echo(f"afmfit: note: {', '.join(given)} ignored: reporting saved "
                           "results (re-fit the curve files to change them)", err=True)
            from afmfit import reporting as rep

            rows = []
            for p in inputs:
                rows += rep.load_rows(p)
            base_dir = Path(inputs[0]).resolve().parent
        else:
            rows = api.fit(list(inputs), r=r, E=E, t=t, nu=nu, contact=contact, onset=onset,
                           fit_range=fit_range, segment=segment, k=k, invols=invols,
                           table=table_path, jobs=jobs, progress=not quiet).rows
            base_dir = None
        info = api.report(rows, pdf_path, table=table_path, max_curves=max_curves,
                          progress=False if quiet else None, base_dir=base_dir,
                          png_dir=png_dir)
    except OSError as exc:  # the PNG folder
        click.echo(f"afmfit: error: cannot write {png_dir or pdf_path}: "
                   f"{exc.strerror or exc}", err=True)
        sys.exit(2)
    n_bad = info["n_failed"]
    n_curves = info["n_curves"]
    msg = (f"wrote {info['path']}: {len(info['pages'])} pages, {n_curves} "
           f"curve{'' if n_curves == 1 else 's'}"
           + (f" ({n_bad} failed, listed in the summary)" if n_bad else ""))
    click.echo(msg)
    if png_dir is not None:
        click.echo(f"{len(info['png'])} PNG pages in {png_dir}")
    if info["n_curves"] and n_bad == info["n_curves"]:
        # a report of nothing but failures is a failed run, as 'afmfit fit' says (exit 2
        # when each failed on its input or settings, else 1); the PDF lists why
        first = next((r.get("error") for r in rows if r.get("error")), None)
        inputs_only = all(r.get("error_stage") in ("load", "settings") for r in rows)
        click.echo(f"afmfit: error: nothing could be fitted: {first or 'every curve failed'}"
                   + (f" (and {n_bad - 1} more)" if n_bad > 1 else ""), err=True)
        sys.exit(2 if inputs_only else 1)
