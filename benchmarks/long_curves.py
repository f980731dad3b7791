"""Cost of one curve's fit against its length (issue 11, "a faster fit for long curves").

    OMP_NUM_THREADS=1 python benchmarks/long_curves.py [--repeat 7] [--out FILE]

In one process, per curve, :func:`afmfit.batch.fit_one` (the whole row: Hertz, Sneddon, the
main fit, intervals, onset sensitivity, diagnostics) on

- tests/data/fmt-jpk-fd_spot3-0192.jpk-force (2000 points, 87 in contact) and
  sample_curves/pdms_sharp_tip.csv (400 points);
- the same synthetic scene (Sneddon, r = 5 um, 0.5 % noise) sampled with 400 and with 2000
  points, the longer one with a baseline ten times as long;

for three settings: t = 0 (Sneddon), t given (table, E found), r only (table, E and t found).
Each case twice in the same run: the fast paths (default) and the exhaustive ones they
replace (every point in the normal equations, the grid's sub-fits one by one, the dense
Hertz scan; the switches of tests/test_fast_paths.py), so their ratio is measured under the
same machine load. Best of `--repeat` rounds of a few fits; each fit prepares the curve
anew, so none reuses another's Hertz scan: each counts as a new curve (as in a force map).

``--scan-only``: the Hertz scan alone on the spot3 curve and on each curve of the 2x2 JPK map
(1627 to 12 030 points),
its coarse pass on every k-th point of a curve longer than ``start.SCAN_POINTS`` against on
every point (the baseline, ``SCAN_POINTS`` raised), and whether the two give the same contact
point.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))



@contextmanager
def exhaustive():
    """The fast paths switched off (as in tests/test_fast_paths.py)."""
    from afmfit.fitting import modelfit, problem, refits, start

    saved = (problem.is_contact_law, refits.is_contact_law, start._grid_batched,
             start.grids_many, start._hertz_profile, start.SCAN_POINTS,
             modelfit.grid_cannot_improve)
    problem.is_contact_law = refits.is_contact_law = lambda model: False
    start._grid_batched = lambda *a, **k: None
    start.grids_many = lambda requests: [None] * len(requests)  # several curves' too
    start._hertz_profile = start.hertz_profile_dense
    start.SCAN_POINTS = 10 ** 9
    modelfit.grid_cannot_improve = lambda *a, **k: False
    try:
        yield
    finally:
        (problem.is_contact_law, refits.is_contact_law, start._grid_batched,
         start.grids_many, start._hertz_profile, start.SCAN_POINTS,
         modelfit.grid_cannot_improve) = saved


def per_curve(curve, settings, n: int, repeat: int) -> float:
    """Best of `repeat` rounds of `n` fits: seconds per fit."""
    from afmfit import batch

    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            row = batch.fit_one(curve, settings)
            if row.get("error"):
                raise SystemExit(f"fit failed: {row['error']}")
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def synthetic(tmp: Path, n_points: int, baseline_factor: float):
    from conftest import write_synthetic_csv

    from afmfit import reference
    from afmfit.curves import load_curves

    r, E, nu, k = 5e-6, 20e3, 0.5, 0.05
    Es = float(reference.reduced_modulus(E, nu))
    dmax = 0.1 * r

    def law(d):
        return reference.sneddon_force(d, r, Es)

    f_max = float(law(np.array([dmax]))[0])
    p = write_synthetic_csv(tmp / f"synth_{n_points}.csv", law,
                            {"spring constant": k, "tip radius": r}, k=k, contact_m=1e-6,
                            approach_range_m=baseline_factor * dmax, delta_max_m=dmax,
                            n_points=n_points, noise_N=5e-3 * f_max, seed=5)
    return load_curves(str(p))[0], r


def scan_costs(repeat: int) -> list[str]:
    """ms of the Hertz scan of the spot3 curve and of each 2x2-map curve: the coarse pass
    decimated to ``start.SCAN_POINTS`` points (today), to 2000 (before 2026-12-22's third
    session) and on every point."""
    from afmfit.curves import load_curves, prepare
    from afmfit.fitting import start
    from afmfit.fitting.data import _data

    lines = [f"# long_curves.py --scan-only, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}"
             f", load average {os.getloadavg()[0]:.2f}; best of {repeat} x 5 scans; coarse "
             f"pass on {start.SCAN_POINTS} points (today), on 2000 (before), on all",
             f"{'curve':>12s} {'points':>7s} {'today ms':>9s} {'2000 ms':>8s} {'full ms':>8s} "
             f"{'full/today':>10s}  same contact point"]
    print("\n".join(lines), flush=True)
    data = ROOT / "tests" / "data"
    curves = [("spot3", c) for c in load_curves(str(data / "fmt-jpk-fd_spot3-0192.jpk-force"))]
    curves += [(f"map2x2 {c.index}", c) for c in load_curves(
        str(data / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"))]
    saved = start.SCAN_POINTS
    try:
        for name, c in curves:
            d = _data(prepare(c, "approach"))
            out = {}
            for label, pts in (("today", saved), ("2000", 2000), ("full", 10 ** 9)):
                start.SCAN_POINTS = pts
                best = float("inf")
                for _ in range(repeat):
                    t0 = time.perf_counter()
                    for _ in range(5):
                        got = start._hertz_scan_uncached(d.z, d.f, 201, 101)
                    best = min(best, (time.perf_counter() - t0) / 5)
                out[label] = (best, got)
            same = out["today"][1][0] == out["full"][1][0] == out["2000"][1][0]
            line = (f"{name:>12s} {d.z.size:7d} {1e3 * out['today'][0]:9.2f} "
                    f"{1e3 * out['2000'][0]:8.2f} {1e3 * out['full'][0]:8.2f} "
                    f"{out['full'][0] / out['today'][0]:10.1f}  {same}")
            lines.append(line)
            print(line, flush=True)
    finally:
        start.SCAN_POINTS = saved
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--out", default=None)
    ap.add_argument("--scan-only", action="store_true", help="only the Hertz scan on map curves")
    a = ap.parse_args(argv)
    if a.scan_only:
        lines = scan_costs(a.repeat)
        if a.out:
            Path(a.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
        return 0
    from afmfit.curves import load_curves
    from afmfit.fitting import FitSettings

    with tempfile.TemporaryDirectory() as tmp:
        curves = {
            "spot3 JPK (2000 pts)": (load_curves(str(
                ROOT / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"))[0], 10e-6),
            "pdms_sharp_tip.csv (400 pts)": (load_curves(str(
                ROOT / "sample_curves" / "pdms_sharp_tip.csv"))[0], 50e-9),
            "synthetic, 400 pts": synthetic(Path(tmp), 400, 1.0),
            "synthetic, 2000 pts, 10x baseline": synthetic(Path(tmp), 2000, 10.0),
        }
        lines = [f"# long_curves.py, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
                 f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start",
                 "# ms per curve, in-process batch.fit_one, best of "
                 f"{a.repeat}; fast = this code, exhaustive = the shortcuts switched off",
                 f"{'curve':36s} {'setting':13s} {'fast':>7s} {'exhaustive':>11s} "
                 f"{'ratio':>6s}"]
        print("\n".join(lines), flush=True)
        for name, (curve, r) in curves.items():
            t_given = 0.03 if r > 1e-6 else 4.333e-3
            for label, kw, n in (("t = 0", dict(r=r, t=0.0), 5),
                                 ("t given", dict(r=r, t=t_given), 3),
                                 ("r only", dict(r=r), 2)):
                settings = FitSettings(**kw).with_table()
                fast = per_curve(curve, settings, n, a.repeat)
                with exhaustive():
                    slow = per_curve(curve, settings, n, a.repeat)
                line = (f"{name:36s} {label:13s} {fast * 1e3:7.2f} {slow * 1e3:11.2f} "
                        f"{slow / fast:6.2f}")
                lines.append(line)
                print(line, flush=True)
    lines.append(f"# load average {os.getloadavg()[0]:.2f} at the end")
    print(lines[-1])
    if a.out:
        Path(a.out).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
