"""``afmfit fit``: fit AFM force curves and deduce the missing one of r, E, t.

A thin layer on :func:`afmfit.api.fit`, registered in the group of :mod:`afmfit.cli`.
Module level imports only click, json and sys; the library is imported inside the command.
Exit codes: 0 every curve fitted, 1 some failed (their rows say why), 2 bad usage or nothing
could be read. Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import json
import os
import sys

import click

from afmfit.cli.choices import RegistryChoice, model_choices, onset_choices


def _jobs(value: str) -> int | str:
    """``--jobs``: a number of processes >= 1, or ``auto``; one error line otherwise."""
    v = str(value).strip().lower()
    if v == "auto":
        return "auto"
    try:
        n = int(v)
    except ValueError:
        n = 0
    if n < 1:
        _fail(f"--jobs {value}: give a number of processes >= 1, or auto")
    return n


def _summary(row) -> list[str]:
    """:func:`afmfit.fitting.text.summary_lines` (imported on use: a light module)."""
    from afmfit.fitting.text import summary_lines

    return summary_lines(row)


def _param(p: str, value=None) -> tuple[str, float, str]:
    from afmfit.fitting.text import _param as param

    return param(p, value)


class _Spool:
    """Rows on disk beside the output, in order, read back once to write the CSV (flat
    memory), and the CSV's columns as they come.

    A private scratch file of this process, removed when the CSV is written (the journal,
    not this, is what an interrupted batch resumes from): pickled, not JSON lines, which with
    the single read makes the spool and the CSV 1.8x cheaper a row, the main process's share
    of a batch's time (benchmarks/output_cost.py)."""

    def __init__(self, out):
        from pathlib import Path

        from afmfit.fitting.schema import STABLE_KEYS

        self.path = Path(str(out) + ".rows.tmp")
        self.fh = open(self.path, "wb")  # noqa: SIM115 - closed in finish
        self.columns = list(STABLE_KEYS)  # schema.columns' order, kept as rows are added
        self._known = set(self.columns)

    def add(self, row) -> None:
        import pickle

        pickle.dump(row, self.fh, protocol=pickle.HIGHEST_PROTOCOL)
        for k in row:
            if k not in self._known:
                self.columns.append(k)
                self._known.add(k)

    def rows(self):
        import pickle

        with open(self.path, "rb") as fh:
            while True:
                try:
                    yield pickle.load(fh)
                except EOFError:
                    return

    def finish(self) -> None:
        self.fh.close()

    def remove(self) -> None:
        self.fh.close()
        self.path.unlink(missing_ok=True)


def _fail(msg, code=2):
    click.echo(f"afmfit: error: {msg}", err=True)
    sys.exit(code)


@click.command("fit", context_settings={"help_option_names": ["-h", "--help"]})
@click.argument("files", nargs=-1, required=True)
@click.option("--r", "r", type=float, default=None,
              help="tip radius in m (default: the file's '# tip radius'); leave out to solve "
                   "for r")
@click.option("--E", "E", type=float, default=None,
              help="Young's modulus in Pa (E, not E*); leave out to solve for E")
@click.option("--t", "t", type=float, default=None,
              help="surface tension in N/m; leave out to solve for t")
@click.option("--nu", type=float, default=0.5, show_default=True, help="Poisson's ratio")
@click.option("--contact", type=click.Choice(["frictionless", "bonded"]),
              default="frictionless", show_default=True, help="tip-sample contact condition")
@click.option("--onset", default="fit", show_default=True, type=RegistryChoice(onset_choices),
              help="contact point: fitted with the model (fit) or found first by a method "
                   "of the onset registry")
@click.option("--model", "model", default=None, type=RegistryChoice(model_choices),
              help="force model fitted: table (the force table) or a registered contact "
                   "model (default: the table, or sneddon when only E is deduced at t = 0); "
                   "the adhesive ones are fitted to the retract by --adhesion")
@click.option("--range", "fit_range", default=None,
              help="indentation range fitted, LOW:HIGH in lengths or fractions of r: 0:12nm, "
                   "0:0.25r, 2nm:0.25r (LOW > 0 leaves shallower contact points out; default: "
                   "the whole curve, within the table)")
@click.option("--segment", type=click.Choice(["approach", "retract"]), default="approach",
              show_default=True)
@click.option("--k", type=float, default=None, help="spring constant in N/m (overrides the file)")
@click.option("--invols", type=float, default=None,
              help="deflection sensitivity (InvOLS) in m/V (overrides the file)")
@click.option("--units", default=None,
              help="units of CSV columns without one, e.g. force=nN,height=nm")
@click.option("--table", "table", type=click.Path(dir_okay=False), default=None,
              help="force table (default: $AFMFIT_TABLE or the shipped one)")
@click.option("--interval", type=click.Choice(["jacobian", "profile"]), default="jacobian",
              show_default=True,
              help="95 % interval: Wald in log space (sandwich covariance), or profile "
                   "likelihood of the first deduced parameter (E when E and t are; the "
                   "others keep the Wald one, and the row says so)")
@click.option("--k-err", type=float, default=None, help="relative 1-sigma error of k (0.1 = 10 %)")
@click.option("--invols-err", type=float, default=None, help="relative 1-sigma error of InvOLS")
@click.option("--r-err", type=float, default=None, help="relative 1-sigma error of r")
@click.option("--sensitivity/--no-sensitivity", default=True, show_default=True,
              help="onset sensitivity: re-fit with the contact point held at 0, ±1, ±2, ±3 "
                   "noise widths (seed fig. 12); off saves ~20 % of a batch's time")
@click.option("--adhesion", is_flag=True,
              help="also fit the retract curve with adhesion (JKR on the sphere; with "
                   "surface tension when t is not 0), started from the approach fit; reports "
                   "w, its interval and its correlations with E and t")
@click.option("--w", "w", type=float, default=None,
              help="work of adhesion in J/m^2, held in the --adhesion fit (default: deduced)")
@click.option("--jobs", default="auto", show_default=True, metavar="N|auto",
              help="worker processes: a number, or auto (one per available CPU when the batch "
                   "has at least 16 files or curves per worker; else this process alone); the "
                   "rows are the same for every --jobs")
@click.option("--dask", "dask", default=None, metavar="ADDRESS|local[:N]",
              help="fit on a Dask cluster: a scheduler address (tcp://host:8786) or local:N "
                   "worker processes; the workers read the files, so paths must be "
                   "reachable from them (pip install 'afmfit[dask]')")
@click.option("--resume", is_flag=True,
              help="continue an interrupted --out batch from its journal (OUT.journal), "
                   "fitting only what is missing")
@click.option("--json", "as_json", is_flag=True,
              help="print a JSON list, one object per curve (SI units)")
@click.option("--out", "out", type=click.Path(dir_okay=False), default=None,
              help="write the results as CSV (one row per curve, SI units)")
@click.option("--quiet", is_flag=True,
              help="no progress bar; for a batch (more than 5 curves) only the closing "
                   "summary")
def fit(files, jobs, dask, resume, as_json, out, quiet, **options):
    """Fit force curves in FILES (files, globs, folders, force maps) and deduce the missing
    one of r, E, t; with only r, E and t together when the data determine t.

    Options are in SI: r in m, E in Pa, t in N/m, k in N/m, InvOLS in m/V. The summary shows
    nm, kPa and mN/m; --json and --out keep SI keys (r_m, E_Pa, t_N_per_m, ...).

    Exit code 0: every curve fitted; 1: some failed (rows say why); 2: bad usage or nothing
    could be read.
    """
    try:
        from afmfit.api import iter_fit as iter_api
        from afmfit.errors import AfmfitError
        from afmfit.fitting.schema import write_csv
        from afmfit.fitting.settings import FitSettings
        from afmfit.heap import keep_freed_memory
    except KeyboardInterrupt:  # pragma: no cover
        sys.exit(130)
    keep_freed_memory()  # before the workers fork: they inherit it
    jobs = _jobs(jobs)
    if resume and not out:
        _fail("--resume continues an interrupted --out batch: give the same --out FILE")
    from contextlib import nullcontext

    from afmfit.journal import journal_path

    journal = journal_path(out) if out else None
    spool = None
    if out:
        try:
            spool = _Spool(out)
        except OSError as exc:
            _fail(f"cannot write {out}: {exc.strerror or exc}")
    try:
        if dask:
            from afmfit.dask_client import dask_client

            cluster = dask_client(dask)
        else:
            cluster = nullcontext()
        with cluster as client:
            settings = FitSettings(**options)  # the options of the fit, checked once
            results = iter_api(list(files), settings, jobs=jobs, progress=not quiet,
                               client=client, journal=journal, resume=resume)
            counts = _print_rows(results, as_json, spool, quiet)
    except AfmfitError as exc:
        if spool is not None:
            spool.remove()
        if journal is not None and journal.exists() and journal.read_bytes().count(b"\n") <= 1:
            journal.unlink()  # a batch that fitted nothing leaves nothing to resume
        _fail(str(exc), exc.exit_code)
    except _StdoutClosed:
        sys.exit(1)  # the reader of the rows went away (| head): nothing to say it to
    except KeyboardInterrupt:
        if spool is not None:
            spool.remove()  # the journal holds what was done
        kept = (f"; the finished curves are kept in {journal}: rerun the same command with "
                "--resume to fit only the rest") if journal and journal.exists() else ""
        _fail(f"interrupted{kept}", 130)
    finally:
        if spool is not None:
            spool.finish()
    n_rows, n_err, only_input_errors, first_error, rows_shown = counts
    if out:
        try:
            write_csv(spool.rows(), out, columns=spool.columns)
        except OSError as exc:
            _fail(f"cannot write {out}: {exc.strerror or exc}")
        finally:
            spool.remove()
        journal.unlink(missing_ok=True)  # the CSV is complete: the journal has done its job
    if n_err:
        if only_input_errors:
            more = f" (and {n_err - 1} more)" if n_err > 1 else ""
            _fail(f"nothing could be fitted: {first_error}{more}", 2)
        if not rows_shown:  # --quiet's batch printed no rows: say where the reasons are
            where = f"the error column of {out}" if out else "the rows without --quiet"
            click.echo(f"afmfit: {n_err} of {n_rows} curves failed, the first: {first_error}; "
                       f"each curve's reason: {where}", err=True)
        else:
            click.echo(f"afmfit: {n_err} of {n_rows} curves failed (see their rows)", err=True)
        sys.exit(1)


#: more curves than this: one line per curve instead of a block, and a closing summary
BLOCK_MAX = 5


def _one_line(row) -> str:
    from afmfit.fitting.text import batch_line

    return batch_line(row)


class _Tally:
    """Counts and the deduced values of a batch, for the closing summary; a deduced value the
    data did not determine (only a bound was found) is counted apart, with its bounds."""

    def __init__(self):
        self.n = self.n_err = self.n_poor = 0
        self.values: dict[str, list[float]] = {}
        #: parameter -> (side, [bound values]) of the rows where only a bound was found
        self.bounds: dict[str, tuple[str, list[float]]] = {}
        self.no_bound: dict[str, int] = {}  # parameter -> rows with neither value nor bound

    def add(self, row) -> None:
        self.n += 1
        if row.get("error"):
            self.n_err += 1
            return
        if row.get("quality") == "poor":
            self.n_poor += 1
        b = row.get("bound") or {}
        solved = row.get("solved_for") or []
        for p in solved:
            v = row.get(_param(p)[0])
            if isinstance(v, (int, float)):
                self.values.setdefault(p, []).append(float(v))
        # a parameter asked for but not determined leaves solved_for; its bound (if one was
        # found) is the row's bound
        p = b.get("parameter")
        if p in ("E", "t", "r") and row.get(_param(p)[0]) is None:
            if isinstance(b.get("value"), (int, float)):
                self.bounds.setdefault(p, (b.get("side"), []))[1].append(float(b["value"]))
            else:
                self.no_bound[p] = self.no_bound.get(p, 0) + 1

    @staticmethod
    def _spread(vals: list[float], p: str) -> str:
        """``median 14.8 kPa, IQR [a, b]`` (the IQR from 4 values on), in the median's unit."""
        import statistics

        med = statistics.median(vals)
        _, scale, unit = _param(p, med)  # the quartiles in the median's unit
        text = f"median {med * scale:.4g} {unit}"
        if len(vals) >= 4:
            q1, _, q3 = statistics.quantiles(vals, n=4, method="inclusive")
            text += f", IQR [{q1 * scale:.4g}, {q3 * scale:.4g}]"
        return text

    def lines(self) -> list[str]:
        out = [f"{self.n} curves: {self.n - self.n_err} fitted ({self.n_poor} flagged poor), "
               f"{self.n_err} failed"]
        for p in dict.fromkeys([*self.values, *self.bounds, *self.no_bound]):
            vals = self.values.get(p, [])
            if vals:
                out.append(f"  {p}: {self._spread(vals, p)} over {_curves(len(vals))}")
            if p in self.bounds:
                side, bvals = self.bounds[p]
                word = "upper" if side == "upper" else "lower"
                out.append(f"  {p} not determined on {_curves(len(bvals))}: {word} bounds, "
                           f"{self._spread(bvals, p)}")
            if self.no_bound.get(p):
                out.append(f"  {p} not determined on {_curves(self.no_bound[p])}, "
                           "no bound found")
        return out


def _curves(n: int) -> str:
    return f"{n} curve" if n == 1 else f"{n} curves"


class _StdoutClosed(Exception):
    """The reader of stdout went away (``| head``) and no --out file needs the batch."""


class _Stdout:
    """click.echo to stdout until its reader closes the pipe; then silence. With --out the
    batch goes on and writes the file (stdout was a view of it), else it stops."""

    def __init__(self, keep_going: bool):
        self.keep_going, self.closed = keep_going, False

    def echo(self, text: str, nl: bool = True) -> None:
        if self.closed:
            return
        try:
            click.echo(text, nl=nl)
            sys.stdout.flush()
        except BrokenPipeError:
            self.closed = True
            # Python's recipe: stdout to /dev/null, so that the flush at exit cannot raise
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            if not self.keep_going:
                raise _StdoutClosed from None


def _print_rows(results, as_json: bool, spool, quiet: bool = False
                ) -> tuple[int, int, bool, str | None, bool]:
    """Print each row as it comes (JSON list, a block per curve, or for more than BLOCK_MAX
    curves a line per curve and a closing summary; --quiet: then the summary only), spool it;
    return the counts (rows, errors, whether every row is a load/settings error, the first
    error) and whether the rows were printed."""
    only_input_errors, first_error = True, None
    tally = _Tally()
    held: list[dict] = []  # the first rows, until we know whether this is a batch
    out = _Stdout(keep_going=spool is not None)
    batch = False

    def show(row):
        if as_json:
            out.echo(("[" if tally.n == 1 else ", ") + json.dumps(row, allow_nan=False),
                     nl=False)
        elif batch:
            if not quiet:
                out.echo(_one_line(row))
        else:
            for line in _summary(row):
                out.echo(line)

    for res in results:
        row = res.row
        if spool is not None:
            spool.add(row)
        tally.add(row)
        if row.get("error"):
            first_error = first_error or row["error"]
        if row.get("error_stage") not in ("load", "settings"):
            only_input_errors = False
        if batch or as_json:
            show(row)
            continue
        held.append(row)
        if len(held) > BLOCK_MAX:
            batch = True
            for r in held:
                show(r)
            held = []
    if not (len(held) == 1 and held[0].get("error") and only_input_errors):
        # (one curve that could not be read: the closing error line says it, once)
        for r in held:
            show(r)
    if as_json:
        out.echo("[]" if tally.n == 0 else "]")
    elif batch:
        for line in tally.lines():
            out.echo(line)
    return tally.n, tally.n_err, only_input_errors, first_error, not (batch and quiet)
