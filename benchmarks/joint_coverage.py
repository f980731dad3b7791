"""E and t found together (``afmfit fit --r``): how often t is determined, and whether the
reported intervals and bounds hold the truth, over many simulated curves per tau.

    OMP_NUM_THREADS=1 python benchmarks/joint_coverage.py [--n 300] [--tau 0 0.01 0.1 0.5 3 30]
                     [--jobs 2] [--out benchmarks/results/joint_coverage.txt]

Against the code of another commit (results/joint_coverage_3289a06.txt: before the changes
of 2026-12-24 to t's bound, E's interval and t's profile intervals), run a copy of this
script and fit_speed.py from outside the tree with that commit checked out::

    git worktree add /tmp/base 3289a06
    cp benchmarks/joint_coverage.py benchmarks/fit_speed.py /tmp
    cd /tmp && PYTHONPATH=/tmp/base python joint_coverage.py --n 300 --tau ...

The scene is benchmarks/fit_speed.py's (sample_curves/pdms_sharp_tip.csv: r = 50 nm,
E = 130 kPa, k = 0.1 N/m, 3 pN noise, 400 points to delta/r = 0.3), with t = tau r E* for each
`--tau` and `--n` independent noise seeds; the force is the shipped table's (the model the
fit uses, so what is measured is the statistics, not the table's error). Each curve is fitted
as ``afmfit fit FILE --r 50e-9`` does (E and t, onset free, the t test against t = 0), without
the onset sensitivity (it changes no value measured here).

Printed per tau (95 % level throughout):

- t determined: the share of curves whose likelihood ratio rejects t = 0. At tau = 0 that is
  the test's false-positive rate: t >= 0 puts t = 0 on the edge of the parameter space, so
  the ratio is 0 for half the curves and chi-square(1) for the others, and the 3.84 threshold
  rejects about 2.5 %;
- of those, t's interval holding the true t, and the median of t / t_true;
- of the others, the upper bound of t at or above the true t;
- of all, what is reported for t holding the true t: its interval where t is determined,
  [0, bound] where not (the coverage of the procedure: the two shares before are each
  conditional on the verdict, which selects curves by their noise);
- E's interval holding the true E (E reported at the joint fit, or at t = 0 when t is not
  determined), and the median of E / E_true.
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


def make_curves(outdir: Path, n: int, tau: float, seed0: int) -> float:
    """Write n curves of the scene at `tau`; returns t [N/m]."""
    model, t = fit_speed.scene(tau)
    for i in range(n):
        fit_speed.write_scene_csv(fit_speed.scene_curve(model, seed0 + i),
                                  outdir / f"sim_{i:04d}.csv")
    return t


def summarise(rows, t_true: float) -> dict:
    """The shares and medians of the module docstring for one tau's rows."""
    ok = [r for r in rows if not r["error"]]
    det = [r for r in ok if r["t_N_per_m"] is not None]
    und = [r for r in ok if r["t_N_per_m"] is None]

    def holds(iv, x):
        return iv is not None and iv[0] <= x <= iv[1]

    out = {"n": len(ok), "errors": len(rows) - len(ok), "determined": len(det) / max(len(ok), 1)}
    out["t_cover"] = (np.mean([holds(r["interval_t_N_per_m"], t_true) for r in det])
                      if det else np.nan)
    out["t_ratio"] = (np.median([r["t_N_per_m"] / t_true for r in det])
                      if det and t_true > 0 else np.nan)
    bounds = [r["bound"]["value"] for r in und
              if r.get("bound") and r["bound"].get("parameter") == "t"]
    out["bound_holds"] = (np.mean([b is not None and b >= t_true for b in bounds])
                          if bounds else np.nan)
    out["t_all"] = np.mean(
        [holds(r["interval_t_N_per_m"], t_true) if r["t_N_per_m"] is not None else
         bool(r.get("bound") and (r["bound"].get("value") or 0.0) >= t_true) for r in ok])
    withE = [r for r in ok if r["E_Pa"] is not None]
    out["E_cover"] = np.mean([holds(r["interval_E_Pa"], E) for r in withE]) if withE else np.nan
    out["E_ratio"] = np.median([r["E_Pa"] / E for r in withE]) if withE else np.nan
    out["E_cover_und"] = (np.mean([holds(r["interval_E_Pa"], E) for r in und
                                   if r["E_Pa"] is not None]) if und else np.nan)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--tau", type=float, nargs="+", default=[0.0, 0.01, 0.1, 0.5, 3.0, 30.0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from afmfit.batch import fit_paths

    lines = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    say(f"# joint_coverage.py --n {args.n} --tau {' '.join(f'{x:g}' for x in args.tau)}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    say(f"# r = {R:g} m, E = {E:g} Pa, nu = {NU:g}, noise {fit_speed.NOISE:g} N, "
        f"{fit_speed.NPTS} points to delta/r = {fit_speed.DMAX:g}; fitted with r only; 95 %")
    head = (f"{'tau':>6} {'n':>4} {'err':>3} {'t det':>6} {'t cover':>8} {'t/t0':>6} "
            f"{'bound>=t':>8} {'t all':>6} {'E cover':>8} {'E cover (t und.)':>16} "
            f"{'E/E0':>7}")
    say(head)
    for tau in args.tau:
        with tempfile.TemporaryDirectory(prefix="afmfit_joint_") as tmp:
            # each tau its own seeds, whichever others are run with it
            seed0 = 50_000 + 7919 * int(round(1000 * tau))
            t_true = make_curves(Path(tmp), args.n, tau, seed0=seed0)
            files = sorted(str(p) for p in Path(tmp).glob("*.csv"))
            rows = fit_paths(files, r=R, jobs=args.jobs, progress=False, sensitivity=False)
        s = summarise(rows, t_true)

        def pct(x):
            return "-" if np.isnan(x) else f"{100 * x:.1f} %"

        def num(x, w):
            return "-".rjust(w) if np.isnan(x) else f"{x:{w}.3f}"

        say(f"{tau:6g} {s['n']:4d} {s['errors']:3d} {pct(s['determined']):>6} "
            f"{pct(s['t_cover']):>8} {num(s['t_ratio'], 6)} {pct(s['bound_holds']):>8} "
            f"{pct(s['t_all']):>6} {pct(s['E_cover']):>8} {pct(s['E_cover_und']):>16} "
            f"{num(s['E_ratio'], 7)}")
    say(f"(a share's binomial standard error at 95 % and n = {args.n}: "
        f"{100 * np.sqrt(0.95 * 0.05 / args.n):.1f} %)")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
