"""Round trip at scale: bias, scatter and interval coverage of E over many simulated curves.

    OMP_NUM_THREADS=1 python benchmarks/fit_coverage.py [--n 1000] [--jobs 2]
                                                         [--out benchmarks/results/fit_coverage.txt]

The curves are those of benchmarks/fit_speed.py (the sample_curves/pdms_sharp_tip.csv scene:
r = 50 nm, E = 130 kPa, tau = 0.5, k = 0.1 N/m, 3 pN noise, independent seeds). Each is fitted
as ``afmfit fit --r --t`` does (table model, E solved for, onset free, Jacobian interval).
Printed: the mean of E against the truth, the scatter of E against the reported standard
errors, the coverage of the 95 % intervals, and the residual noise in deep contact against the
baseline's with the prediction 1 + S/k (S = dF/d(delta), the contact stiffness): the deflection
noise enters the tip position z = h - d too, so the noise grows in contact, which is why the
intervals use a heteroscedasticity-consistent covariance (afmfit/fitting.py).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fit_speed  # noqa: E402  (the same simulated curves)

E_TRUE = fit_speed.E


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from afmfit import fitting
    from afmfit.batch import fit_paths
    from afmfit.curves import load_curves, prepare
    from afmfit.forcetable import load_table

    lines = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    with tempfile.TemporaryDirectory(prefix="afmfit_cov_") as tmp:
        t = fit_speed.make_sim(Path(tmp), args.n)
        files = sorted(str(p) for p in Path(tmp).glob("*.csv"))
        rows = fit_paths(files, r=fit_speed.R, t=t, jobs=args.jobs, progress=False,
                         sensitivity=False)
        bad = [r for r in rows if r["error"]]
        ok = [r for r in rows if not r["error"]]
        E = np.array([r["E_Pa"] for r in ok])
        se = np.array([r["se_E_Pa"] for r in ok])
        lo = np.array([r["interval_E_Pa"][0] for r in ok])
        hi = np.array([r["interval_E_Pa"][1] for r in ok])
        cover = float(np.mean((lo <= E_TRUE) & (E_TRUE <= hi)))
        n = E.size
        say(f"{n} simulated curves fitted ({len(bad)} errors); true E = {E_TRUE:.6g} Pa")
        say(f"mean E {E.mean():.6g} Pa: {100 * (E.mean() / E_TRUE - 1):+.3f} % "
            f"(± {100 * E.std(ddof=1) / np.sqrt(n) / E_TRUE:.3f} % standard error of the mean)")
        say(f"scatter of E / median reported se: {E.std(ddof=1) / np.median(se):.3f} "
            f"(1 for honest errors; its own uncertainty ~{1 / np.sqrt(2 * n):.3f})")
        say(f"coverage of the 95 % intervals: {100 * cover:.1f} % "
            f"(± {100 * np.sqrt(0.95 * 0.05 / n):.1f} % at a true 95 %)")

        # the noise in deep contact against the baseline's, on the first 200 curves
        tab = load_table()
        pre, deep, pred = [], [], []
        for f, row in zip(files[:200], rows[:200], strict=True):
            if row["error"]:
                continue
            p = prepare(load_curves(f)[0], "approach")
            d = row["contact_point_m"] - p.tip_position_m
            model = fitting.model_gradient(tab.force)
            F = np.zeros(d.size)
            S = np.zeros(d.size)
            pos = d > 0
            F[pos], S[pos], _ = model(d[pos], r=fit_speed.R, E=row["E_Pa"], t=t, nu=fit_speed.NU,
                                      contact="frictionless", wrt=())
            res = p.force_N - F
            far = d > 0.6 * d.max()
            pre.append(res[d < 0])
            deep.append(res[far])
            pred.append(1.0 + S[far] / fit_speed.K)
        ratio = np.concatenate(deep).std() / np.concatenate(pre).std()
        pr = np.concatenate(pred)
        say(f"residual noise in deep contact (delta > 0.6 delta_max) / baseline noise: "
            f"{ratio:.3f}; predicted 1 + S/k there: {pr.min():.3f}..{pr.max():.3f}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
