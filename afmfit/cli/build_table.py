"""``afmfit build-table``: compute the HDF5 force table with the FEM.

Module level imports only click and sys; the library is imported inside the command.
"""

from __future__ import annotations

import sys

import click

from afmfit.errors import friendly_errors


@click.command("build-table", context_settings={"help_option_names": ["-h", "--help"]})
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="output HDF5 file (default: afmfit_table.h5 in the current folder; use it "
                   "with fit --table or $AFMFIT_TABLE)")
@click.option("--tau-min", type=float, default=1e-4, show_default=True)
@click.option("--tau-max", type=float, default=1e3, show_default=True)
@click.option("--n-tau", type=int, default=43, show_default=True)
@click.option("--delta-min", type=float, default=1e-3, show_default=True,
              help="shallowest depth, fraction of r")
@click.option("--delta-max", type=float, default=0.5, show_default=True,
              help="deepest depth, fraction of r")
@click.option("--n-delta", type=int, default=100, show_default=True)
@click.option("--nu", "nus", type=float, multiple=True, help="Poisson's ratio (repeatable)")
@click.option("--contact", "contacts", type=click.Choice(["frictionless", "bonded"]),
              multiple=True, help="contact condition (repeatable)")
@click.option("--accuracy", type=float, default=1e-3, show_default=True)
@click.option("--jobs", type=int, default=1, show_default=True,
              help="parallel processes (one per nu/contact group)")
@click.option("--dask", "dask", default=None, metavar="ADDRESS|local[:N]",
              help="compute the tau slices on a Dask cluster (scheduler address or local:N); "
                   "the workers write the checkpoints beside --out, which must be reachable "
                   "from them (pip install 'afmfit[dask]')")
@click.option("--resume", is_flag=True, help="continue an interrupted build")
@click.option("--from-table", "from_table", type=click.Path(dir_okay=False), default=None,
              help="take the slices of this existing table (built with the same options) "
                   "as done and compute only what it lacks, e.g. its adhesive groups")
@click.option("--quiet", is_flag=True, help="no progress bar")
@friendly_errors
def build_table_cmd(out, tau_min, tau_max, n_tau, delta_min, delta_max, n_delta, nus,
                    contacts, accuracy, jobs, dask, resume, from_table, quiet):
    """Compute the HDF5 force table F/(E* r^2)(tau, delta/r) and, per frictionless group,
    its adhesive contact functions, with the FEM."""
    import shlex
    from contextlib import nullcontext
    from pathlib import Path

    from afmfit import api

    out = out or "afmfit_table.h5"
    grid = dict(tau_min=tau_min, tau_max=tau_max, n_tau=n_tau, delta_min=delta_min,
                delta_max=delta_max, n_delta=n_delta, nus=nus or (0.5,),
                contacts=contacts or ("frictionless",), accuracy=accuracy)
    if from_table and not (resume and Path(out + ".partial").exists()):
        from afmfit.forcetable.build import seed_partial

        taken = seed_partial(from_table, out, **grid)
        click.echo(f"from {from_table}: {len(taken)} group(s) done ({', '.join(taken)})",
                   err=True)
    resume = resume or bool(from_table)
    if dask:
        from afmfit.dask_client import dask_client

        cluster = dask_client(dask)
    else:
        cluster = nullcontext()
    with cluster as client:
        tab = api.build_table(out, **grid, jobs=jobs, resume=resume, progress=not quiet,
            client=client,
            command_line="afmfit " + " ".join(shlex.quote(a) for a in sys.argv[1:]))
    click.echo(f"wrote {tab.describe()}")
    if "frictionless" in tab.contacts():
        from afmfit.forcetable.adhesive import load_adhesive

        click.echo(f"with the {load_adhesive(tab.path).describe()}")
    click.echo(f"build time {tab.attrs['build_wall_time_s']:.1f} s")
