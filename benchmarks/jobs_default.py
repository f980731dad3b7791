"""When do worker processes pay off? ``afmfit fit DIR --jobs 1`` against ``--jobs 2`` (and the
default, ``--jobs auto``) as the batch grows, whole process, this machine.

    OMP_NUM_THREADS=1 python benchmarks/jobs_default.py [--sizes 2,4,8,16,32,64,128]
                      [--repeat 3] [--out benchmarks/results/jobs_default.txt]

Three batches, each in a fresh process per run, best of `--repeat` (the runs alternate between
the settings, so a slow spell of the shared VM hits all of them):

- simulated CSV files, one curve each (the sample_curves/pdms_sharp_tip.csv scene of
  benchmarks/fit_speed.py, table model, t given);
- copies of tests/data/fmt-jpk-fd_spot3-0192.jpk-force (Sneddon, t = 0, r = 10 um);
- one JPK force map of N curves (tests/data/fmt-jpk-fd_map2x2_extracted's curves repeated,
  as benchmarks/force_map.py builds it), whose curves are shared out in ranges.

The worker pool costs its start-up (forked workers: little) and its hand-over; the smallest
batch at which two workers beat one is where ``--jobs auto`` starts to use them
(``parallel.MIN_UNITS_PER_JOB``). The rows of every setting are compared (identical files).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fit_speed  # noqa: E402  (the simulated scene and the environment of the runs)

ROOT = Path(__file__).resolve().parents[1]
JPK = ROOT / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
MAP = ROOT / "tests" / "data" / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
SETTINGS = ("1", "2", "auto")


def run(target: Path, opts: list[str], jobs: str, out: Path) -> float:
    cmd = [fit_speed.AFMFIT, "fit", str(target), *opts, "--jobs", jobs, "--quiet",
           "--out", str(out)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=fit_speed.env1(), check=False)
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return wall


def batches(tmp: Path, n: int, sim_src: Path):
    """(name, target, options) of the three batches of `n` curves."""
    sim = tmp / f"sim{n}"
    sim.mkdir()
    for f in sorted(sim_src.glob("*.csv"))[:n]:
        os.link(f, sim / f.name)
    jpk = tmp / f"jpk{n}"
    jpk.mkdir()
    for i in range(n):
        os.link(JPK, jpk / f"s_{i:04d}.jpk-force")
    from afmfit.curves.jpk_maps import repeat_map

    fmap = repeat_map(MAP, tmp / f"map{n}.jpk-force-map", n)
    t = fit_speed.TAU * fit_speed.R * fit_speed.E / (1 - fit_speed.NU ** 2)
    return [("simulated CSV files", sim, ["--r", repr(fit_speed.R), "--t", repr(t)]),
            ("spot3 JPK copies", jpk, ["--r", "10e-6", "--t", "0"]),
            ("one force map", fmap, ["--r", "10e-6", "--t", "0"])]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", default="2,4,8,16,32,64,128")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    lines = [f"# {' '.join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])])}",
             f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, "
             f"load average {os.getloadavg()[0]:.2f} at start; best of {a.repeat} "
             "whole-process runs (s)"]

    def say(s: str) -> None:
        print(s, flush=True)
        lines.append(s)

    for s in lines:
        print(s)
    table: dict[str, list] = {}
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        sim_src = tmp / "sim_src"
        sim_src.mkdir()
        fit_speed.make_sim(sim_src, max(sizes))
        for n in sizes:
            for name, target, opts in batches(tmp, n, sim_src):
                best = {j: float("inf") for j in SETTINGS}
                outs = {j: tmp / f"out_{n}_{j}.csv" for j in SETTINGS}
                for _ in range(a.repeat):
                    for j in SETTINGS:
                        best[j] = min(best[j], run(target, opts, j, outs[j]))
                same = len({outs[j].read_bytes() for j in SETTINGS}) == 1
                table.setdefault(name, []).append((n, best, same))
    for name, rows in table.items():
        say(f"{name}:")
        say(f"  {'curves':>6} {'--jobs 1':>9} {'--jobs 2':>9} {'1/2':>6} {'auto':>9}  rows")
        for n, best, same in rows:
            say(f"  {n:>6} {best['1']:>9.3f} {best['2']:>9.3f} {best['1'] / best['2']:>6.2f} "
                f"{best['auto']:>9.3f}  {'identical' if same else 'DIFFER'}")
        # the smallest size from which on every size gains 5 % (beyond the VM's noise)
        wins = [best["1"] / best["2"] >= 1.05 for _, best, _ in rows]
        first = next((rows[i][0] for i in range(len(rows)) if all(wins[i:])), None)
        slower = [n for n, best, _ in rows if best["1"] / best["2"] < 0.95]
        good = sum(b["auto"] <= 1.05 * min(b["1"], b["2"]) for _, b, _ in rows)
        say(f"  two workers >= 5 % faster from {first if first else '-'} curves on; >= 5 % "
            f"slower at {', '.join(map(str, slower)) or 'no size'}; auto within 5 % of the "
            f"better of 1 and 2 at {good} of {len(rows)} sizes")
    if a.out:
        a.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
