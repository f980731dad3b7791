"""afmfit against nanite (the baseline, run in the same script) on the same real JPK curves.

    python benchmarks/vs_nanite.py [--n 100] [--repeat 3] [--out benchmarks/results/vs_nanite.txt]

`--n` copies of tests/data/fmt-jpk-fd_spot3-0192.jpk-force in a temporary folder, each tool in
one whole process (start-up included), median of `--repeat` runs, interleaved:

- afmfit: ``afmfit fit FOLDER --r 10e-6 --t 0 --jobs 1 --quiet --out rows.csv`` (one
  process, as nanite's; Sneddon and Hertz E,
  the contact point fitted, its interval, the onset sensitivity, the default path);
- nanite 4.2.3's usual use (needs ``pip install nanite``; an optional benchmark dependency,
  never a runtime one): ``nanite.load_group`` per file, preprocessing ``compute_tip_position``,
  ``correct_force_offset``, ``correct_tip_offset``, the ``hertz_para`` model (R = 10 µm,
  ν = 0.5) fitted on the approach.

Printed: wall time, curves/s, the ratio afmfit/nanite in curves/s (target >= 10), and the
median Hertz E of each (the same paraboloid model; afmfit's preprocessing is its own, so the
two differ by the preprocessing, which tests/test_golden_jpk.py compares with JPK's own value).
Then the same on one copy, so that each tool's start-up (one curve's run minus a curve) and its
throughput after start-up ((N-curve run - one-curve run) / (N - 1)) are printed and compared
too, with the floor ``python -c "import numpy, scipy.optimize"`` for scale. Both tools run with
bytecode written (PYTHONDONTWRITEBYTECODE unset, one warm-up run each), as installed packages
have it.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SPOT3 = ROOT / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
R = 10e-6

NANITE = r"""
import json, sys, pathlib
import nanite
es = []
for p in sorted(pathlib.Path(sys.argv[1]).glob("*.jpk-force")):
    for idnt in nanite.load_group(p):
        idnt.apply_preprocessing(["compute_tip_position", "correct_force_offset",
                                  "correct_tip_offset"])
        params = idnt.get_initial_fit_parameters(model_key="hertz_para")
        params["R"].set(value=float(sys.argv[2]), vary=False)
        params["nu"].set(value=0.5, vary=False)
        idnt.fit_model(model_key="hertz_para", params_initial=params, x_axis="tip position",
                       y_axis="force", segment="approach")
        es.append(idnt.fit_properties["params_fitted"]["E"].value)
print(json.dumps(es))
"""


def _env() -> dict:
    env = dict(os.environ)
    for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[v] = "1"
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # an installed package has its bytecode
    return env


def run_floor() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import numpy, scipy.optimize"], check=True,
                   env=_env())
    return time.perf_counter() - t0


def run_afmfit(folder: Path, out: Path) -> tuple[float, list[float]]:
    t0 = time.perf_counter()
    # one process, as nanite runs (the CLI's default --jobs auto would use every CPU)
    subprocess.run([sys.executable, "-m", "afmfit", "fit", str(folder), "--r", str(R), "--t",
                    "0", "--jobs", "1", "--quiet", "--out", str(out)], check=True, env=_env(),
                   capture_output=True)
    wall = time.perf_counter() - t0
    with open(out, newline="", encoding="utf-8") as fh:
        es = [float(r["hertz_E_Pa"]) for r in csv.DictReader(fh) if r["hertz_E_Pa"]]
    return wall, es


def run_nanite(folder: Path) -> tuple[float, list[float]]:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", NANITE, str(folder), repr(R)], check=True,
                       env=_env(),
                       capture_output=True, text=True)
    return time.perf_counter() - t0, json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    try:
        import nanite
    except ImportError:
        print("nanite is not installed (pip install nanite): nothing to compare with")
        return 1
    lines = [f"# {' '.join([Path(sys.argv[0]).name, *(argv or sys.argv[1:])])}",
             f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {os.cpu_count()} cores, "
             f"load average {os.getloadavg()[0]:.2f} at start; nanite {nanite.__version__}",
             f"# {a.n} copies of {SPOT3.name}; median of {a.repeat} whole-process runs"]
    runners = {"afmfit": lambda f, tmp: run_afmfit(f, Path(tmp) / "rows.csv"),
               "nanite": lambda f, tmp: run_nanite(f)}
    with tempfile.TemporaryDirectory() as tmp:
        folder, one = Path(tmp) / "curves", Path(tmp) / "one"
        folder.mkdir()
        one.mkdir()
        for i in range(a.n):
            shutil.copy(SPOT3, folder / f"c{i:04d}.jpk-force")
        shutil.copy(SPOT3, one / "c0000.jpk-force")
        for k in runners:   # warm-up: bytecode written, files in the page cache
            runners[k](one, tmp)
        times = {"afmfit": [], "nanite": []}
        times_one = {"afmfit": [], "nanite": []}
        floor = []
        es = {}
        for _ in range(a.repeat):
            for k, run in runners.items():
                w, es[k] = run(folder, tmp)
                times[k].append(w)
                times_one[k].append(run(one, tmp)[0])
            floor.append(run_floor())
    rate = {k: a.n / statistics.median(v) for k, v in times.items()}
    lines.append(f"{'tool':>8} {'median (s)':>11} {'runs (s)':>24} {'curves/s':>9} "
                 f"{'median Hertz E (Pa)':>20}")
    for k in ("afmfit", "nanite"):
        runs = ", ".join(f"{x:.2f}" for x in times[k])
        lines.append(f"{k:>8} {statistics.median(times[k]):>11.2f} {runs:>24} {rate[k]:>9.1f} "
                     f"{statistics.median(es[k]):>20.6g}")
    lines.append(f"ratio afmfit/nanite (curves/s, whole process): "
                 f"{rate['afmfit'] / rate['nanite']:.2f} (target >= 10)")
    per = {k: (statistics.median(times[k]) - statistics.median(times_one[k])) / (a.n - 1)
           for k in times}
    lines.append(f"{'tool':>8} {'1 curve (s)':>12} {'start-up (s)':>13} {'ms/curve after':>15} "
                 f"{'curves/s after':>15}")
    for k in ("afmfit", "nanite"):
        one_s = statistics.median(times_one[k])
        lines.append(f"{k:>8} {one_s:>12.2f} {one_s - per[k]:>13.2f} {1e3 * per[k]:>15.2f} "
                     f"{1 / per[k]:>15.1f}")
    lines.append(f"ratio afmfit/nanite after start-up (in-process throughput): "
                 f"{per['nanite'] / per['afmfit']:.2f}; for scale python -c 'import numpy, "
                 f"scipy.optimize': {statistics.median(floor):.2f} s")
    print("\n".join(lines))
    if a.out:
        Path(a.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
