"""The seed's Table 1, side by side with afmfit's force table (issue 4).

    OMP_NUM_THREADS=1 python benchmarks/seed_table1.py [--table PATH] [--n 200]
                                                       [--out benchmarks/results/seed_table1.txt]

For each row of [Seed] Table 1 (r, E, t known; a, b of the power law F = a·δ^b fitted on
0 < δ < r/4; the seed's deductions r|E,t, E|t,r and t|E,r), the power-law curve is rebuilt on
`--n` points δ_i = i·(r/4)/(n + 1), i = 1..n (SI: a in N·m^-b), and the third parameter is
deduced from the other two with afmfit's force table (default table, ν = 0.5, frictionless):
unweighted least squares of ``table.force(δ, r, E, t, ν, contact)`` against a·δ^b over those
δ, the contact point fixed at δ = 0 (the curve is already an indentation curve).

How: a direct :func:`scipy.optimize.least_squares` on the one unknown, in log space (one
parameter, no contact point, no baseline noise: :func:`afmfit.fitting.fit_model` would add a
free or held contact and a noise scale that mean nothing here), started from the best point of
a log grid (a factor 10^±3 around the seed's known value) so that the minimum is global.
When r is deduced, the δ range stays the row's 0 < δ < r_seed/4; the table covers δ/r ≤ its
deepest value, so r cannot go below δ_max / (δ/r)_max (reported as a bound if it ends there).

This is a comparison to publish, not a pass/fail test: see the note printed at the end.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from afmfit import reference
from afmfit.errors import AfmfitError
from afmfit.forcetable import load_table

ROOT = Path(__file__).resolve().parent.parent
NU = 0.5
CONTACT = "frictionless"
#: [Seed] Table 1: r (nm), E (MPa), t (N/m), a (N m^-b), b, deduced r|E,t (nm), E|t,r (MPa),
#: t|E,r (N/m)
SEED_TABLE1 = (
    (128, 1.7, 0.022, 3.05e3, 1.39, 155, 3.7, 0.019),
    (128, 0.2, 0.022, 127.0, 1.37, 993, 2.7, 0.003),
    (128, 0.2, 0.022, 11.7, 1.22, 180, 0.49, 0.016),
    (74, 0.2, 0.022, 8.5, 1.22, 173, 0.81, 0.010),
    (64, 0.2, 0.022, 0.98, 1.15, 53, 0.29, 0.027),
    (46, 0.13, 0.022, 6.0, 1.19, 177, 0.89, 0.006),
)

NOTE = (
    "Differences: the seed's (a, b) are power-law fits to AFM curves (its figure 13: 'for these "
    "experiments, the triplet is known'), and its deduced columns come from its own FEM "
    "(Cast3M, the surface tension as a pre-stressed membrane, with geometric nonlinearity); its "
    "a, b are rounded (b to 2 digits). afmfit's table is linear bulk elasticity plus the "
    "linearised surface tension (exact Sneddon sphere at t = 0, frictionless, nu = 0.5). So the "
    "ratios measure model and data differences, not an error of either. Rows 2 and 3 share "
    "(r, E, t) but have different (a, b), so at most one of them can match any single model. "
    "Most of the gap is in the force level: at the seed's own (r, E, t) afmfit's table gives "
    "{lo:.2g}-{hi:.2g} x the seed's power-law force (above; rounding b by +-0.005 changes d^b by "
    "only ~+-9 % at d ~ 10-30 nm in m), so the measured curves are stiffer than linear bulk "
    "elasticity plus linearised tension, as the seed itself says ('the discrepancy that clearly "
    "appears indicat[es] that it should be completed', naming adhesion and the onset); the "
    "deduced parameter then moves far (most for r and t, whose effect on the force is weakest), "
    "and the seed's own deductions also miss its known values (e.g. E|t,r = 3.7 vs 1.7 MPa, "
    "r|E,t = 993 vs 128 nm)."
)


def powerlaw_curve(r_m: float, a: float, b: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    delta = (0.25 * r_m) * np.arange(1, n + 1) / (n + 1)
    return delta, a * delta ** b


def deduce(tab, which: str, delta, F, known: dict) -> tuple[float, float, str]:
    """(value, relative RMS misfit, note) of `which` ('r', 'E' or 't') by least squares."""
    from scipy.optimize import least_squares

    x_seed = known[which]
    fscale = float(np.sqrt(np.mean(F ** 2)))
    lo = math.log(x_seed) - 3 * math.log(10)
    hi = math.log(x_seed) + 3 * math.log(10)
    note = ""
    if which == "r":  # the table's depth range: delta/r <= its deepest value
        rmin = float(np.max(delta)) / float(tab.delta[-1]) * (1 + 1e-6)
        lo = max(lo, math.log(rmin))

    def resid(x):
        p = dict(known)
        p[which] = math.exp(float(np.ravel(x)[0]))
        try:
            model = tab.force(delta, p["r"], p["E"], p["t"], NU, CONTACT)
        except AfmfitError:
            return np.full(delta.size, 1e6)
        return (model - F) / fscale

    grid = np.linspace(lo, hi, 121)
    costs = [float(np.sum(resid(g) ** 2)) for g in grid]
    x0 = float(grid[int(np.argmin(costs))])
    res = least_squares(resid, [x0], bounds=([lo], [hi]), method="trf", x_scale=1.0,
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)
    x = float(res.x[0])
    if abs(x - lo) < 1e-6:
        note = "at the lower bound"
    elif abs(x - hi) < 1e-6:
        note = "at the upper bound"
    rms = float(np.sqrt(np.mean(res.fun ** 2)))
    return math.exp(x), rms, note


def run(table=None, n: int = 200) -> list[str]:
    tab = load_table(table)
    lines = [
        "The seed's Table 1 vs afmfit's force table (power-law curves F = a d^b on "
        f"0 < d < r/4, {n} points; nu = {NU}, {CONTACT}; contact fixed at d = 0)",
        f"table: {tab.describe()}",
        "deduction: scipy.optimize.least_squares on table.force, unweighted on F, one unknown "
        "in log space, started from a log grid",
        "",
        f"{'row':>3} {'r nm':>5} {'E MPa':>6} {'t N/m':>6} {'a':>8} {'b':>5} {'tau':>6} |"
        f" {'r|E,t nm':>18} {'E|t,r MPa':>18} {'t|E,r N/m':>21}",
        f"{'':>3} {'':>5} {'':>6} {'':>6} {'':>8} {'':>5} {'':>6} |"
        f" {'seed  afmfit  ratio':>18} {'seed  afmfit  ratio':>18} {'seed  afmfit  ratio':>21}",
    ]
    misfits = []
    notes = []
    for i, (r_nm, E_mpa, t, a, b, r_s, E_s, t_s) in enumerate(SEED_TABLE1, 1):
        r, E = r_nm * 1e-9, E_mpa * 1e6
        tau = t / (r * float(reference.reduced_modulus(E, NU)))
        delta, F = powerlaw_curve(r, a, b, n)
        known = {"r": r, "E": E, "t": t}
        out = {}
        for which in ("r", "E", "t"):
            v, rms, note = deduce(tab, which, delta, F, known)
            out[which] = v
            misfits.append(rms)
            if note:
                notes.append(f"row {i}: {which} {note}")
            out[which + "_rms"] = rms
        rv, Ev, tv = out["r"] * 1e9, out["E"] / 1e6, out["t"]
        lines.append(
            f"{i:>3} {r_nm:>5g} {E_mpa:>6g} {t:>6g} {a:>8.3g} {b:>5.2f} {tau:>6.3f} |"
            f" {r_s:>5g} {rv:>6.3g} {rv / r_s:>5.2f}"
            f" {E_s:>5g} {Ev:>6.3g} {Ev / E_s:>5.2f}"
            f" {t_s:>6g} {tv:>7.3g} {tv / t_s:>6.2f}"
        )
        out_rms = "  ".join(f"{w}: {100 * out[w + '_rms']:.1f} %" for w in ("r", "E", "t"))
        lines.append(f"{'':>3} relative RMS misfit of the afmfit fit to the power law: {out_rms}")
    lines.append("")
    lines.append("Also for reference: the force of afmfit's table at the seed's (r, E, t) "
                 "against the seed's power law, ratio at d = r/8 and d = r/4:")
    ratios = []
    for i, (r_nm, E_mpa, t, a, b, *_rest) in enumerate(SEED_TABLE1, 1):
        r, E = r_nm * 1e-9, E_mpa * 1e6
        d = np.array([r / 8, r / 4])
        ratio = tab.force(d, r, E, t, NU, CONTACT) / (a * d ** b)
        ratios += list(ratio)
        lines.append(f"  row {i}: table / power law = {ratio[0]:.3g} (r/8), {ratio[1]:.3g} (r/4)")
    if notes:
        lines.append("")
        lines.append("bounds: " + "; ".join(notes) + " (the table's depth range or the grid "
                     "of 10^+-3 around the seed's value)")
    lines.append("")
    lines.append(NOTE.format(lo=min(ratios), hi=max(ratios)))
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", default=None, help="force table (default: the shipped one)")
    ap.add_argument("--n", type=int, default=200, help="points of each power-law curve (>= 100)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "seed_table1.txt"))
    args = ap.parse_args(argv)
    if args.n < 100:
        ap.error("--n must be >= 100")
    lines = run(args.table, args.n)
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"(written to {args.out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
