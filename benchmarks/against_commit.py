"""Per-curve fit time of this working tree against the code of a named commit, in one run.

    python benchmarks/against_commit.py [--commit 9a157db] [--rounds 4] [--repeat 20]
                                        [--batch 1000] [--batch-only]
                                        [--out benchmarks/results/against_commit.txt]

The baseline is the commit's own code, checked out into a temporary ``git worktree``; both
run in child processes (``PYTHONPATH`` set to either tree, one BLAS thread), alternating
baseline and working tree `--rounds` times so that the VM's fast and slow states fall on both.
Each child times :func:`afmfit.batch.fit_one` in one process (no start-up, the curve loaded
once): the best of 9 loops of `--repeat` fits, after 5 warm-up fits, each fit scanning the
curve as a new one (a baseline with the global scan cache of before 2026-12-22's third
session has it emptied first). Printed per case: the best over the rounds of each tree, and
their ratio. The cases are the targets' curves:

- the PDMS sample, r only (E and t found), defaults (issue 10, item 7);
- the PDMS sample, r and t given (the table model, E solved for: the 1000 simulated curves of
  issue 11 are this scene);
- the real spot3 JPK curve, r = 10 µm, t = 0 (Sneddon; the nanite comparison);
- the same with r only, a user's first run: E and t together, t not determined, so its upper
  bound from the profile of t;
- a force map's first run: the curves of tests/data/fmt-jpk-fd_map2x2_extracted (4 copies of
  each, 16 curves) with r only, fitted together (:func:`afmfit.fitting.many.fit_many`, as the
  batch and its workers fit a map's curves: fits and re-fits of 16 curves solved as
  batches); ms per curve;
- a folder of single curves' first run: 16 copies of spot3, r only, fitted together (each
  copy prepared and scanned as a new curve);
- the same three scenes with 64 curves (the map's curves 16 times, 64 copies of spot3 with r
  only and at t = 0): more curves than one batch of ``fit_many`` holds (``BATCH_CURVES``), so
  these show what the batch size changes.

With ``--batch N``, also whole ``afmfit fit DIR --r --t --jobs 2 --json --quiet`` processes
of both trees, alternating `--rounds` times after a warm-up each, on N simulated CSV curves
(``benchmarks/fit_speed.py``'s scene: issue 11's 1000-curve target at N = 1000), start-up,
workers and process-level settings (``afmfit.heap``) included; the best wall time of each,
the median CPU time (user + system) of the process and its workers, which the VM's
states move less, and the median of the rounds' wall-time ratios (each round runs the two
back to back). ``--batch-only`` runs only these, so the baseline may be older than the
in-process cases' API: ``--commit 5159cb4 --batch 1000 --batch-only`` is the code whose
190 curves/s issue 11 quotes ("today 190"; its target of 500 is 2.63 times that), the ratio
independent of the VM's state (``benchmarks/results/against_issue11_start.txt``).

The rows themselves are compared by ``benchmarks/rows_unchanged.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CASES = [
    ("PDMS sample, r only (E and t found)", "sample_curves/pdms_sharp_tip.csv",
     {"r": 50e-9}),
    ("PDMS sample, r and t given (table model)", "sample_curves/pdms_sharp_tip.csv",
     {"r": 50e-9, "t": 4.333e-3}),
    ("JPK spot3, r = 10 um, t = 0 (Sneddon)", "tests/data/fmt-jpk-fd_spot3-0192.jpk-force",
     {"r": 10e-6, "t": 0.0}),
    ("JPK spot3, r = 10 um only (E, and t's bound)", "tests/data/fmt-jpk-fd_spot3-0192.jpk-force",
     {"r": 10e-6}),
    ("2x2 map x 4, r only, fit together (fit_many)",
     "tests/data/fmt-jpk-fd_map2x2_extracted.jpk-force-map", {"r": 10e-6}, 4),
    ("JPK spot3 x 16, r only, fit together (fit_many)",
     "tests/data/fmt-jpk-fd_spot3-0192.jpk-force", {"r": 10e-6}, 16),
    ("2x2 map x 16 (64 curves), r only, fit_many",
     "tests/data/fmt-jpk-fd_map2x2_extracted.jpk-force-map", {"r": 10e-6}, 16),
    ("JPK spot3 x 64, r only, fit_many",
     "tests/data/fmt-jpk-fd_spot3-0192.jpk-force", {"r": 10e-6}, 64),
    ("JPK spot3 x 64, t = 0 (Sneddon), fit_many",
     "tests/data/fmt-jpk-fd_spot3-0192.jpk-force", {"r": 10e-6, "t": 0.0}, 64),
]

CHILD = r"""
import json, sys, time
import afmfit
from afmfit import batch
from afmfit.fitting import start
from afmfit.fitting.settings import FitSettings
cases, repeat = json.loads(sys.argv[1]), int(sys.argv[2])
# code before 2026-12-22's third session kept the last Hertz scan in a global cache, so a
# curve fitted again skipped it: emptied before each fit, every fit scans, as a new curve does
scans = getattr(start, "_SCAN_CACHE", None)
def fit(curve, settings):
    if scans is not None:
        scans.clear()
    return batch.fit_one(curve, settings)
out = []
for path, kw, copies in cases:
    settings = FitSettings(**kw)
    if copies:  # the file's curves, `copies` times, fitted together (ms per curve)
        from afmfit.fitting import many
        curves = batch.load_file(path)[0] * copies
        settings = settings.with_table()
        many.fit_many(curves, settings)
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            many.fit_many(curves, settings)
            best = min(best, (time.perf_counter() - t0) / len(curves))
        out.append(best)
        continue
    curve = batch.load_file(path)[0][0]
    for _ in range(5):
        fit(curve, settings)
    best = float("inf")
    for _ in range(9):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fit(curve, settings)
        best = min(best, (time.perf_counter() - t0) / repeat)
    out.append(best)
print(json.dumps([afmfit.__file__, out]))
"""


def _batches(args, base: Path, tmp: Path) -> dict[str, list[tuple[float, float]]]:
    """(wall, CPU) times of `args.rounds` whole batches of each tree, alternating (one
    warm-up each), on `args.batch` curves of fit_speed.py's scene."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import fit_speed

    folder = tmp / "sim"
    folder.mkdir()
    t = fit_speed.make_sim(folder, args.batch)
    out: dict[str, list[tuple[float, float]]] = {"base": [], "tree": []}
    for tree in (base, ROOT):
        _batch(tree, folder, fit_speed.R, t, 2)
    for _ in range(args.rounds):
        out["base"].append(_batch(base, folder, fit_speed.R, t, 2))
        out["tree"].append(_batch(ROOT, folder, fit_speed.R, t, 2))
    return out


def _child(tree: Path, repeat: int) -> list[float]:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1",
               OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cases = [(str(ROOT / c[1]), c[2], c[3] if len(c) > 3 else 0) for c in CASES]
    # run outside ROOT: the child's sys.path starts with its working directory
    got = subprocess.run([sys.executable, "-c", CHILD, json.dumps(cases), str(repeat)],
                         env=env, capture_output=True, text=True, check=True,
                         cwd=tempfile.gettempdir())
    where, times = json.loads(got.stdout.strip().splitlines()[-1])
    if not Path(where).resolve().is_relative_to(tree.resolve()):
        raise RuntimeError(f"the child imported {where}, not the code of {tree}")
    return times


#: a whole ``afmfit fit`` process of the tree on PYTHONPATH (it names the afmfit it imported)
BATCH = ("import sys, afmfit; sys.stderr.write('afmfit at ' + afmfit.__file__ + '\\n'); "
         "from afmfit.cli import main; sys.argv[0] = 'afmfit'; main()")


def _batch(tree: Path, folder: Path, r: float, t: float, jobs: int) -> tuple[float, float]:
    """(wall time, CPU time of the process and its workers) [s] of one ``afmfit fit FOLDER
    --r --t --jobs --json --quiet`` process of `tree`'s code (start-up included;
    fit_speed.py's counted run, with bytecode as installed)."""
    import fit_speed

    run = fit_speed.counted_run(
        [sys.executable, "-c", BATCH, "fit", str(folder), "--r", repr(r), "--t", repr(t),
         "--jobs", str(jobs), "--json", "--quiet"],
        {"PYTHONPATH": str(tree)}, cwd=tempfile.gettempdir())
    err = run.result.stderr
    where = err.split("afmfit at ", 1)[1].splitlines()[0] if "afmfit at " in err else ""
    if not Path(where).resolve().is_relative_to(tree.resolve()):
        raise RuntimeError(f"the batch of {tree} imported {where!r}: {err[-500:]}")
    return run.wall, run.cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--commit", default="9a157db", help="the baseline (default: main at the "
                    "start of the 2026-12-22 speed work)")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--out", help="also write the table to this file")
    ap.add_argument("--batch", type=int, default=0, metavar="N",
                    help="also time whole `afmfit fit` processes (--jobs 2) of both trees on "
                    "N simulated CSV curves (benchmarks/fit_speed.py's, e.g. 1000), "
                    "alternating, best of --rounds")
    ap.add_argument("--batch-only", action="store_true",
                    help="only the --batch runs (a baseline older than the in-process "
                    "cases' API, e.g. 5159cb4, the code of issue 11's 190 curves/s)")
    args = ap.parse_args(argv)
    if args.batch_only and not args.batch:
        ap.error("--batch-only needs --batch N")
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "afmfit"],
                           capture_output=True, text=True, check=True).stdout.strip()
    lines = [f"# against_commit.py --commit {args.commit} --rounds {args.rounds} --repeat "
             f"{args.repeat}" + (f" --batch {args.batch}" if args.batch else "")
             + (" --batch-only" if args.batch_only else ""),
             f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, working tree "
             f"{head}{' (modified)' if dirty else ''}, load average "
             f"{os.getloadavg()[0]:.2f} at start; " + (
                 "whole processes only" if args.batch_only else
                 "fit_one in one process, ms per curve, best of every round (the cases "
                 "fitted together: fit_many, ms per curve)")]
    with tempfile.TemporaryDirectory(prefix="afmfit_base_") as tmp:
        base = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base),
                        args.commit], check=True)
        try:
            runs: dict[str, list[list[float]]] = {"base": [], "tree": []}
            for _ in range(0 if args.batch_only else args.rounds):
                runs["base"].append(_child(base, args.repeat))
                runs["tree"].append(_child(ROOT, args.repeat))
            batches = _batches(args, base, Path(tmp)) if args.batch else None
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(base)], check=False)
    lines.append(f"{'case':54s} {args.commit:>10s} {head:>10s}  ratio")
    for i, (label, *_) in enumerate(CASES if runs["tree"] else ()):
        b = min(r[i] for r in runs["base"]) * 1e3
        t = min(r[i] for r in runs["tree"]) * 1e3
        lines.append(f"{label:54s} {b:10.2f} {t:10.2f}  {b / t:.2f}x faster")
    if batches is not None:
        walls = {k: [w for w, _ in v] for k, v in batches.items()}
        cpus = {k: sorted(c for _, c in v)[len(v) // 2] for k, v in batches.items()}
        b, t = min(walls["base"]), min(walls["tree"])
        label = f"{args.batch} simulated CSVs, whole process, --jobs 2 (s)"
        lines.append(f"{label:54s} {b:10.2f} {t:10.2f}  {b / t:.2f}x faster "
                     f"({args.batch / b:.1f} -> {args.batch / t:.1f} curves/s; every run: "
                     f"{', '.join(f'{x:.2f}' for x in walls['base'])} and "
                     f"{', '.join(f'{x:.2f}' for x in walls['tree'])} s)")
        label = "  the same, median CPU time of process and workers (s)"
        lines.append(f"{label:54s} {cpus['base']:10.2f} {cpus['tree']:10.2f}  "
                     f"{cpus['base'] / cpus['tree']:.2f}x less")
        # each round runs the two back to back: their ratio is the least moved by the VM's
        # state changing between rounds
        paired = sorted(b / t for b, t in zip(walls["base"], walls["tree"], strict=True))
        label = "  the same, median of the rounds' wall-time ratios"
        lines.append(f"{label:54s} {'':10s} {'':10s}  {paired[len(paired) // 2]:.2f}x faster "
                     f"(every round: {', '.join(f'{x:.2f}' for x in paired)})")
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
