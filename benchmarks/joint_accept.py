"""Does the joint E–t fit need its grid of starting contact points when its quick fit reaches
the Sneddon fit's residual? Fits with r only (E and t together) with and without
``pipeline.JOINT_ACCEPT``, in one process, on curves that a sphere does not describe.

    OMP_NUM_THREADS=1 python benchmarks/joint_accept.py [--out benchmarks/results/joint_accept.txt]

The curves: the force table's sphere (r = 1 µm, E = 10 kPa, ν = 0.5) at τ = 0, 0.1, 1 and 10,
stiffened with depth by a factor 1 + m·sqrt(δ/0.3r) (m = 0.1, 0.3, 1: a tip that is not a
sphere), 0.5 % noise, 6 seeds each: 72 curves whose misfit keeps the quick fits from being
"good" by their χ², the case where the grid runs. Printed: the time per curve of each
setting (the second pass warm), the grids run, the curves whose path changed and how many of
them had t determined, and the largest relative change of E, t, the contact point, the RSS
and t's bound between the two settings. The real files are checked by
``benchmarks/rows_unchanged.py`` (``rows_2026-12-22_joint.json``).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

R, E, NU, K = 1e-6, 10e3, 0.5, 0.05
KEYS = ("E_Pa", "t_N_per_m", "contact_point_m", "rms_N")


def _curves(folder: Path) -> list:
    from afmfit import reference, synthetic
    from afmfit.curves import load_curves
    from afmfit.forcetable import load_table

    tab = load_table()
    dm = float(tab.delta[-1]) * R
    out = []
    for tau in (0.0, 0.1, 1.0, 10.0):
        t = tau * R * float(reference.reduced_modulus(E, NU))
        for mis in (0.1, 0.3, 1.0):
            def model(d, t=t, mis=mis):
                d = np.asarray(d, dtype=float)
                f = tab.force(np.minimum(d, dm), R, E, t, NU)
                f = np.where(d > dm, f * (np.maximum(d, dm) / dm) ** 1.5, f)
                return f * (1.0 + mis * np.sqrt(d / (0.3 * R)))

            fmax = float(model(np.array([0.3 * R]))[0])
            for seed in range(6):
                path = folder / f"tau{tau}_m{mis}_s{seed}.csv"
                df = synthetic.synth_curve(model, k=K, contact_m=2 * R, approach_range_m=0.6 * R,
                                           delta_max_m=0.3 * R, n_points=600,
                                           noise_N=0.005 * fmax, offset_N=0.01 * fmax,
                                           seed=seed)
                synthetic.write_curve_csv(df, path, {"tip radius": R, "poisson ratio": NU})
                out.append(load_curves(str(path))[0])
    return out


def _rel(a, b) -> float:
    if a is None or b is None:
        return 0.0 if a is b else float("inf")
    return abs(a - b) / max(abs(a), 1e-300)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    from afmfit.fitting import FitSettings, pipeline, start
    from afmfit.fitting.row import fit_one

    curves = _curves(Path(tempfile.mkdtemp(prefix="afmfit_joint_")))
    settings = FitSettings(r=R).with_table()
    real_grid, grids = start._grid_batched, [0]

    def counted(*args, **kw):
        grids[0] += 1
        return real_grid(*args, **kw)

    start._grid_batched = counted
    rows, per, wall = {}, {}, {}
    try:
        for flag in (False, True, False, True):  # the second pass of each is timed
            pipeline.JOINT_ACCEPT = flag
            n0, t0, counts, got = grids[0], time.perf_counter(), [], []
            for c in curves:
                g0 = grids[0]
                got.append(fit_one(c, settings))
                counts.append(grids[0] - g0)
            wall[flag] = (time.perf_counter() - t0) / len(curves)
            rows[flag], per[flag] = got, counts
            per[(flag, "total")] = grids[0] - n0
    finally:
        pipeline.JOINT_ACCEPT = True
        start._grid_batched = real_grid
    changed = [i for i, (x, y) in enumerate(zip(per[False], per[True], strict=True)) if x != y]
    determined = [i for i in changed if rows[False][i].get("t_N_per_m") is not None]
    worst = {k: max(_rel(x.get(k), y.get(k)) for x, y in zip(rows[False], rows[True], strict=True))
             for k in KEYS}
    worst["bound"] = max(_rel((x.get("bound") or {}).get("value"),
                              (y.get("bound") or {}).get("value"))
                         for x, y in zip(rows[False], rows[True], strict=True))
    lines = [f"# joint_accept.py, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
             f"{len(curves)} curves (r only), fit_one in one process",
             f"JOINT_ACCEPT off: {1e3 * wall[False]:.1f} ms a curve, "
             f"{per[(False, 'total')]} grids",
             f"JOINT_ACCEPT on:  {1e3 * wall[True]:.1f} ms a curve, "
             f"{per[(True, 'total')]} grids",
             f"curves whose path changed: {len(changed)}, of which t determined: "
             f"{len(determined)}; t determined in "
             f"{sum(r.get('t_N_per_m') is not None for r in rows[False])} of {len(curves)}",
             "largest relative change: " + ", ".join(f"{k} {v:.2g}" for k, v in worst.items())]
    text = "\n".join(lines)
    print(text)
    if a.out:
        a.out.write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
