"""Noise correlated from point to point: do the intervals still hold the truth?

    OMP_NUM_THREADS=1 python benchmarks/correlated_noise.py [--n 200] [--rho 0 0.5 0.9 0.98]
                     [--jobs 2] [--out benchmarks/results/correlated_noise.txt]

Every real curve of tests/data has noise correlated from one point to the next: the lag-1
autocorrelation of its baseline residuals is 0.38–0.98 (the rows' ``residual_stats``; an
oversampled, low-pass filtered deflection signal, drift). Here the fit_speed.py scene
(sample_curves/pdms_sharp_tip.csv: r = 50 nm, E = 130 kPa, tau = 0.5, 400 points) gets AR(1)
noise of standard deviation 3 pN and lag-1 autocorrelation `--rho` on its force, `--n` seeds
each, and is fitted twice: for E with r and t given (``--r --t``), and for E and t (``--r``).

Printed per rho: the coverage of E's 95 % interval over the rows that report E (and of t's,
where t is determined), the scatter of E over its median reported standard error (1 for
honest errors), the median of the row's ``variance_inflation`` of E (the covariance's variance
over the independent-error one; (1 + rho)/(1 − rho) for AR(1) noise and a smooth Jacobian);
for the rows whose t is not determined, on their own, the coverage of E's interval and t's
bound at or above the true t; how many rows give E as a bound instead of a value; and the
scatter of the power law's b over its median reported standard error (a δ^b misfits the
table's force more than white noise moves it: below 1 there).

Against the code of another commit (results/correlated_noise_6ea4de9.txt: before the
prewhitened covariance), run a copy of this script and fit_speed.py from outside the tree::

    git worktree add /tmp/base 6ea4de9
    cp benchmarks/correlated_noise.py benchmarks/fit_speed.py /tmp
    cd /tmp && PYTHONPATH=/tmp/base python correlated_noise.py
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import fit_speed  # noqa: E402  (the scene)

R, E, NU = fit_speed.R, fit_speed.E, fit_speed.NU


def ar1(rng, m: int, rho: float) -> np.ndarray:
    """m samples of unit-variance AR(1) noise with lag-1 autocorrelation rho."""
    e = rng.standard_normal(m)
    x = np.empty(m)
    x[0] = e[0]
    s = np.sqrt(1.0 - rho * rho)
    for j in range(1, m):
        x[j] = rho * x[j - 1] + s * e[j]
    return x


def make_curves(outdir: Path, n: int, rho: float, seed0: int) -> float:
    """Write n curves of the scene with AR(1) force noise; returns t [N/m]."""
    model, t = fit_speed.scene()
    for i in range(n):
        df = fit_speed.scene_curve(model, seed0 + i, noise_N=0.0, retract=False)
        noise = fit_speed.NOISE * ar1(np.random.default_rng(seed0 + 10_000 + i), len(df), rho)
        df["force (N)"] = df["force (N)"] + noise
        fit_speed.write_scene_csv(df, outdir / f"c{i:04d}.csv")
    return t


def summarise(rows, t_true: float) -> dict:
    ok = [r for r in rows if not r["error"] and r["E_Pa"] is not None]
    out = {"n": len(ok), "of": len(rows)}
    if not ok:
        return out
    out["E_cover"] = np.mean([r["interval_E_Pa"][0] <= E <= r["interval_E_Pa"][1] for r in ok])
    out["scatter"] = np.std([r["E_Pa"] for r in ok]) / np.median([r["se_E_Pa"] for r in ok])
    bs = [(r["b"], r["se_b"]) for r in rows if not r["error"] and r.get("b") is not None
          and r.get("se_b")]
    out["b_scatter"] = (np.std([b for b, _ in bs]) / np.median([se for _, se in bs])
                        if len(bs) > 2 else np.nan)
    infl = [(r.get("variance_inflation") or {}).get("E") for r in ok]
    infl = [v for v in infl if v is not None]
    out["inflation"] = float(np.median(infl)) if infl else np.nan
    det = [r for r in rows if not r["error"] and "t" in (r["solved_for"] or [])
           and r["t_N_per_m"] is not None]
    out["t_det"] = len(det)
    out["t_cover"] = (np.mean([r["interval_t_N_per_m"][0] <= t_true <= r["interval_t_N_per_m"][1]
                               for r in det]) if det else np.nan)
    und = [r for r in rows if not r["error"] and (r.get("bound") or {}).get("parameter") == "t"]
    # the rows whose t is not determined, on their own (the pooled figures hide them)
    out["und_E"] = (np.mean([bool(r["interval_E_Pa"]) and r["interval_E_Pa"][0] <= E
                             <= r["interval_E_Pa"][1] for r in und if r["E_Pa"] is not None])
                    if any(r["E_Pa"] is not None for r in und) else np.nan)
    out["und_bound"] = (np.mean([((r.get("bound") or {}).get("value") or 0.0) >= t_true
                                 for r in und]) if und else np.nan)
    out["E_bound"] = sum(1 for r in rows if not r["error"] and r["E_Pa"] is None)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--rho", type=float, nargs="+", default=[0.0, 0.5, 0.9, 0.98])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from afmfit.batch import fit_paths

    lines = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    say(f"# correlated_noise.py --n {args.n} --rho {' '.join(f'{x:g}' for x in args.rho)}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    say(f"# r = {R:g} m, E = {E:g} Pa, tau = {fit_speed.TAU:g}, AR(1) force noise "
        f"{fit_speed.NOISE:g} N, {fit_speed.NPTS} points; 95 % intervals")
    say(f"{'rho':>5} {'fit':>8} {'rows':>9} {'E cover':>8} {'scatter/se':>10} "
        f"{'inflation E':>11} {'t det':>6} {'t cover':>8} {'E cover (t und.)':>16} "
        f"{'bound>=t':>8} {'E bounds':>8} {'b scatter/se':>12}")
    for rho in args.rho:
        with tempfile.TemporaryDirectory(prefix="afmfit_ar1_") as tmp:
            t_true = make_curves(Path(tmp), args.n, rho, seed0=70_000 + int(round(1000 * rho)))
            files = sorted(str(p) for p in Path(tmp).glob("*.csv"))
            for label, kw in (("r, t", {"r": R, "t": t_true}), ("r", {"r": R})):
                rows = fit_paths(files, jobs=args.jobs, progress=False, sensitivity=False,
                                 **kw)
                s = summarise(rows, t_true)

                def pct(x):
                    return "-" if x is None or np.isnan(x) else f"{100 * x:.1f} %"

                def num(x, f=".2f"):
                    return "-" if x is None or np.isnan(x) else format(x, f)

                say(f"{rho:5g} {label:>8} {s['n']:>4}/{s['of']:<4} {pct(s.get('E_cover')):>8} "
                    f"{num(s.get('scatter')):>10} {num(s.get('inflation'), '.3g'):>11} "
                    f"{s.get('t_det', 0) if label == 'r' else '-':>6} "
                    f"{pct(s.get('t_cover')) if label == 'r' else '-':>8} "
                    f"{pct(s.get('und_E')) if label == 'r' else '-':>16} "
                    f"{pct(s.get('und_bound')) if label == 'r' else '-':>8} "
                    f"{s.get('E_bound', 0):>8} {num(s.get('b_scatter')):>12}")
    say("(rows: with an E reported, of all; the others give E as a bound. A share's binomial "
        f"standard error at 95 % and n = {args.n}: {100 * np.sqrt(0.95 * 0.05 / args.n):.1f} %)")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
