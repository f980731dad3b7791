"""What ``afmfit fit --out FILE`` costs its main process a row, beside the fitting.

    OMP_NUM_THREADS=1 python benchmarks/output_cost.py [--rows 400] [--repeat 5] [--out FILE]

The main process writes every finished row twice while the batch runs (the journal,
``FILE.journal``, JSON lines to resume from; the spool, ``FILE.rows.tmp``, the rows in order
for the CSV) and the CSV at the end. With ``--jobs 1`` (the nanite comparison) that is the
curve's own process; with workers, it shares the CPUs with them. Timed per row, best of
`--repeat`, on real rows (spot3, the 2x2 map's curves and the sample curves, fitted once with
``--r 10e-6``, repeated to `--rows`):

- the journal's record of a unit (:meth:`afmfit.journal.Journal.record`, one row a unit, as for
  single-curve files), for scale: unchanged;
- the spool and the CSV as ``afmfit fit`` writes them (:class:`afmfit.cli.fit._Spool`: rows
  pickled, the columns kept as they come, read back once);
- the baseline, the same in the same run as it was until 2026-12-24: rows as JSON lines, read
  back twice (once for the columns), ``json.dumps`` of every nested value.

The two CSV files are compared byte for byte.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def real_rows(n: int) -> list[dict]:
    from afmfit.curves import load_curves
    from afmfit.fitting import FitSettings, many

    files = [ROOT / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force",
             ROOT / "tests" / "data" / "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
             *sorted((ROOT / "sample_curves").glob("*.csv"))]
    settings = FitSettings(r=10e-6).with_table()
    rows = [row for f in files for row in many.fit_many(load_curves(str(f)), settings)]
    return [dict(rows[i % len(rows)]) for i in range(n)]


def baseline_csv(rows: list[dict], out: Path) -> None:
    """The spool and CSV until 2026-12-24: JSON lines, read twice, json.dumps per value."""
    import csv

    from afmfit.atomic import atomic_path
    from afmfit.fitting.schema import columns

    spool = Path(str(out) + ".rows.tmp")
    with open(spool, "w", encoding="utf-8") as fh:
        for row in rows:
            fh.write(json.dumps(row, allow_nan=False) + "\n")

    def again():
        with open(spool, encoding="utf-8") as fh:
            for line in fh:
                yield json.loads(line)

    def value(v):
        if v is None:
            return ""
        if isinstance(v, (dict, list)):
            return json.dumps(v, allow_nan=False)
        return v

    keys = columns(again())
    with atomic_path(out) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for row in again():
            w.writerow([value(row.get(k)) for k in keys])
    spool.unlink()


def current_csv(rows: list[dict], out: Path) -> None:
    """The spool and CSV of ``afmfit fit --out`` today."""
    from afmfit.cli.fit import _Spool
    from afmfit.fitting.schema import write_csv

    spool = _Spool(out)
    for row in rows:
        spool.add(row)
    spool.finish()
    write_csv(spool.rows(), out, columns=spool.columns)
    spool.remove()


def journal(rows: list[dict], out: Path) -> None:
    from afmfit.journal import Journal

    j = Journal(Path(str(out) + ".journal"), {"settings": {}, "paths": [],
                                              "afmfit_version": "bench"}, resume=False)
    for i, row in enumerate(rows):
        j.record(f"file{i}", [row])
    j.remove()


def best(fn, rows, out, repeat) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(rows, out)
        times.append(time.perf_counter() - t0)
    return min(times) / len(rows) * 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=400)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "output_cost.txt"))
    args = ap.parse_args(argv)
    lines: list[str] = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    rows = real_rows(args.rows)
    say(f"# output_cost.py --rows {args.rows} --repeat {args.repeat}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
        f"{os.getloadavg()[0]:.2f}; ms a row, best of {args.repeat}")
    with tempfile.TemporaryDirectory(prefix="afmfit_out_") as tmp:
        tmp = Path(tmp)
        t_j = best(journal, rows, tmp / "j.csv", args.repeat)
        t_base = best(baseline_csv, rows, tmp / "base.csv", args.repeat)
        t_now = best(current_csv, rows, tmp / "now.csv", args.repeat)
        same = (tmp / "base.csv").read_bytes() == (tmp / "now.csv").read_bytes()
    say(f"   journal record (one row a unit)                 {t_j:6.3f} ms")
    say(f"   spool + CSV, JSON lines read twice (baseline)   {t_base:6.3f} ms")
    say(f"   spool + CSV, afmfit fit --out today             {t_now:6.3f} ms   "
        f"{t_base / t_now:.2f}x faster")
    say(f"   the two CSV files {'identical' if same else 'DIFFER'}")
    if args.out:
        Path(args.out).write_text("\n".join(lines) + "\n")
        print(f"(written to {args.out})")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
