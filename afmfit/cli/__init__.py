"""The command line: the click group ``afmfit`` and one module per command.

Each command module imports only click and the standard library at module level; the library
is imported inside the commands, so ``afmfit --help`` stays fast. Every AfmfitError becomes one
line on stderr and its exit code (2 for bad input), never a traceback.
"""

from __future__ import annotations

import click

from afmfit import __version__
from afmfit.cli import build_table as _build_table
from afmfit.cli import fit as _fit
from afmfit.cli import report as _report
from afmfit.cli import simulate as _simulate

__all__ = ["main"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="afmfit")
def main():
    """afmfit: AFM force curves of soft solids with a spherical tip, with surface tension."""


for _module, _name in ((_fit, "fit"), (_report, "report"), (_simulate, "simulate"),
                       (_build_table, "build_table_cmd")):
    main.add_command(getattr(_module, _name))
