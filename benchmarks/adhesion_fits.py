"""Adhesive retract fits (``afmfit fit --adhesion``): a synthetic round trip and the real curves.

    OMP_NUM_THREADS=1 python benchmarks/adhesion_fits.py [--n 200] [--tension-n 10]
                                       [--out benchmarks/results/adhesion_fits.txt]

1. Round trip at t = 0: retracts of the exact-sphere JKR model (r = 2 µm, E = 5 kPa, ν = 0.5,
   a 0.05 N/m cantilever, the points the jump leaves out removed, Gaussian noise of 1 % of the
   force range, independent seeds) at three w/(E* r), fitted back with E and w free and the
   contact point free (started 20 nm off): the bias of E and w (mean relative error, with
   its standard error), the scatter against the reported standard errors, the coverage of
   the 95 % intervals, the model's pull-off against the truth, and the time per fit against
   a Sneddon fit of the same curve (the baseline, same run).
2. With tension (``--tension-n`` > 0; needs scikit-fem): the same at τ = 0.05, w/(E* r) =
   0.003 with E, t, w free, the contact functions from the adhesive FEM at six τ joined by a
   cubic spline in τ (tests/test_fit_adhesion.py's stand-in for the adhesive table), fitted
   back by the shipped table's jkr_tension (when the table has its adhesive group) and by the
   stand-in itself.
3. The real curves of ../shared/data/real-afm/ (those that carry their calibration) fitted
   with and without adhesion, side by side: r = 10 µm (the files do not record it; as
   tests/test_real_files.py), t = 0 (jkr), and t deduced when the adhesive table is
   installed (jkr_tension).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "real-afm"
R, E, NU, K = 2e-6, 5e3, 0.5, 0.05
E_STAR = E / (1 - NU**2)
ZC = 1e-6


def synthetic(model, params, seed, n=1500, deep=0.3):
    """A retract of `model` under the cantilever K: (z, F)."""
    Fj, dj = model.jump_off(**params, k=K)
    d = np.linspace(deep * R, dj - 0.3 * R, n)
    d = d[~((d < dj) & (d > dj - abs(Fj) / K))]
    F = model.force(d, **params, k=K)
    rng = np.random.default_rng(seed)
    return ZC - d, F + rng.normal(0.0, 0.01 * float(np.ptp(F)), d.size)


def _stats(vals, ses, los, his, true):
    vals, ses = np.asarray(vals), np.asarray(ses)
    rel = vals / true - 1
    cover = float(np.mean((np.asarray(los) <= true) & (true <= np.asarray(his))))
    return (f"bias {100 * rel.mean():+.3f} % ± {100 * rel.std(ddof=1) / math.sqrt(rel.size):.3f}"
            f"   scatter/SE {vals.std(ddof=1) / ses.mean():.3f}   coverage {100 * cover:.1f} %")


def round_trip(say, n: int) -> None:
    from afmfit.fitting import adhesive as A
    from afmfit.fitting import adhesive_fit, modelfit

    say(f"1. round trip at t = 0 (jkr), {n} seeds per scene; r = 2 µm, E = 5 kPa, k = 0.05 N/m,"
        " noise 1 % of the force range")
    for wd in (0.003, 0.015, 0.05):
        w = wd * E_STAR * R
        ex = dict(r=R, E=E, w=w, nu=NU)
        po_true = A.jkr_model.pull_off(**ex, k=K)[0]
        got = {"E": ([], [], [], []), "w": ([], [], [], [])}
        po, t_adh, t_sn, fails = [], 0.0, 0.0, 0
        for seed in range(n):
            z, f = synthetic(A.jkr_model, ex, seed)
            t0 = time.perf_counter()
            try:
                out = adhesive_fit.fit_adhesive((z, f), r=R, nu=NU, E=1.3 * E, k=K,
                                                contact_start_m=ZC + 20e-9)
            except Exception as exc:  # noqa: BLE001 - counted and shown
                fails += 1
                say(f"   seed {seed}: {exc}")
                continue
            t_adh += time.perf_counter() - t0
            t0 = time.perf_counter()
            modelfit.fit_model((z, f), "sneddon", {"E": 1.3 * E}, {"r": R, "nu": NU},
                               start_contact_m=ZC + 20e-9)
            t_sn += time.perf_counter() - t0
            if out["adhesion_bound"] is not None:
                fails += 1
                continue
            for p, key in (("E", "adhesion_E_Pa"), ("w", "w_J_per_m2")):
                lo, hi = out["interval_" + key]
                for lst, v in zip(got[p], (out[key], (hi - lo) / (2 * 1.96), lo, hi),
                                  strict=True):
                    lst.append(v)
            po.append(out["pull_off_model_N"] / po_true - 1)
        m = n - fails
        say(f"   w/(E* r) = {wd:g} (w = {w:.3g} J/m^2, pull-off {po_true:.3g} N): {m} of {n} "
            f"fitted with w determined")
        say(f"     E: {_stats(*got['E'], E)}")
        say(f"     w: {_stats(*got['w'], w)}")
        say(f"     model pull-off vs truth: mean {100 * np.mean(po):+.3f} %, max |.| "
            f"{100 * np.max(np.abs(po)):.2f} %")
        say(f"     time per fit {1e3 * t_adh / max(m, 1):.1f} ms = "
            f"{t_adh / max(t_sn, 1e-12):.1f} x a Sneddon fit of the same curve")


def tension_trip(say, n: int) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_fit_adhesion import FEMCurves  # the stand-in for the adhesive table

    from afmfit.fem.adhesion import AdhesiveContact
    from afmfit.fem.solve import SolverSettings, get_model
    from afmfit.fitting import adhesive as A
    from afmfit.fitting import adhesive_fit

    fem = get_model(SolverSettings(nu=0.5, grading=0.2, bulk_grading=0.8, h_min=3e-3, D=1e4))
    prov = FEMCurves([AdhesiveContact.from_model(fem, t) for t in (0.0, 0.03, 0.06, 0.1, 0.15,
                                                                    0.2)])
    table_model = A.jkr_tension_model
    stand_in = A.AdhesiveModel("jkr_tension", table_model.params, table_model.fit_params,
                               lambda nu: prov, table_model.example)
    if table_model.available() is None:
        # the shipped table fits curves drawn from the direct FEM (another mesh): the round
        # trip of what users run, the table's interpolation and mesh included
        _tension_seeds(say, A, adhesive_fit, n, stand_in, "the shipped table's jkr_tension")
    A.jkr_tension_model = stand_in
    try:
        _tension_seeds(say, A, adhesive_fit, n, stand_in, "the FEM stand-in itself")
    finally:
        A.jkr_tension_model = table_model


def _tension_seeds(say, A, adhesive_fit, n: int, synth_model, fitted_by: str) -> None:
    t, w = 0.05 * R * E_STAR, 0.003 * E_STAR * R
    ex = dict(r=R, E=E, t=t, w=w, nu=NU)
    say(f"2. round trip with tension: curves from the adhesive FEM (6 τ, coarse mesh), fitted "
        f"by {fitted_by}: τ = 0.05, w/(E* r) = 0.003, {n} seeds, E, t, w free")
    got = {k: ([], [], [], []) for k in ("E", "t", "w")}
    corr, elapsed, bounds = [], 0.0, 0
    for seed in range(n):
        z, f = synthetic(synth_model, ex, seed, deep=0.2)
        t0 = time.perf_counter()
        out = adhesive_fit.fit_adhesive((z, f), r=R, nu=NU, E=1.2 * E, t=1.5 * t, t_free=True,
                                        k=K, contact_start_m=ZC + 10e-9)
        elapsed += time.perf_counter() - t0
        if out["adhesion_bound"] is not None:
            bounds += 1
            continue
        for p, key in (("E", "adhesion_E_Pa"), ("t", "adhesion_t_N_per_m"),
                       ("w", "w_J_per_m2")):
            lo, hi = out["interval_" + key]
            for lst, v in zip(got[p], (out[key], (hi - lo) / (2 * 1.96), lo, hi),
                              strict=True):
                lst.append(v)
        corr.append((out["corr_E_w"], out["corr_t_w"], out["adhesion_corr_E_t"]))
    say(f"   {n - bounds} of {n} with t and w determined; {elapsed / n:.2f} s per fit")
    for p, true in (("E", E), ("t", t), ("w", w)):
        if got[p][0]:
            say(f"     {p}: {_stats(*got[p], true)}")
    if corr:
        c = np.mean(np.array(corr, dtype=float), axis=0)
        say(f"     mean corr(E, w) = {c[0]:.3f}, corr(t, w) = {c[1]:.3f}, corr(E, t) = {c[2]:.3f}")


def _fmt(v, scale=1.0, unit=""):
    return "-" if v is None else f"{v * scale:.4g}{unit}"


def real_files(say) -> None:
    import afmfit
    from afmfit.fitting import adhesive as A

    say("3. real curves (r = 10 µm assumed), without adhesion (approach, Sneddon/table) and with"
        " it (retract)")
    files = sorted(p for p in REAL.glob("*") if p.suffix in (".jpk-force", ".jpk-force-map",
                                                                ".tab", ".ibw"))
    variants = [("t = 0", dict(t=0.0))]
    if A.jkr_tension_model.available() is None:
        variants.append(("t free", {}))
    else:
        say(f"   (t free not run: {A.jkr_tension_model.available()})")
    say(f"   {'file':<44} {'':>6} {'E app':>9} {'R2 app':>7} {'E adh':>9} {'t adh':>8} "
        f"{'w (mJ/m^2) [95 %]':>28} {'R2 adh':>7} {'pull-off model/meas (nN)':>26}  quality / "
        "bound")
    for path in files:
        for name, kw in variants:
            t0 = time.perf_counter()
            rows = afmfit.fit(str(path), r=10e-6, adhesion=True, sensitivity=False, **kw).rows
            dt = time.perf_counter() - t0
            for row in rows:
                label = path.name[:40] + (f"#{row['curve']}" if row.get("curve") else "")
                if row.get("error"):
                    say(f"   {label:<44} {name:>6} ERROR {row['error'][:80]}")
                    continue
                iv = row.get("interval_w_J_per_m2")
                w = _fmt(row.get("w_J_per_m2"), 1e3) + (
                    f" [{iv[0] * 1e3:.3g}, {iv[1] * 1e3:.3g}]" if iv else "")
                b = row.get("adhesion_bound")
                if b:
                    sc = 1e3 if b["parameter"] == "w" else 1.0
                    w = f"{b['parameter']} <= {_fmt(b.get('value'), sc)}"
                err = (row.get("errors") or {}).get("adhesive")
                tail = row.get("quality") or ""
                if err:
                    tail += f"; adhesive: {err[:60]}"
                say(f"   {label:<44} {name:>6} {_fmt(row.get('E_Pa'), 1e-3, ' k'):>9} "
                    f"{_fmt(row.get('r2')):>7} {_fmt(row.get('adhesion_E_Pa'), 1e-3, ' k'):>9} "
                    f"{_fmt(row.get('adhesion_t_N_per_m')):>8} {w:>28} "
                    f"{_fmt(row.get('adhesion_r2')):>7} "
                    f"{_fmt(row.get('pull_off_model_N'), 1e9):>12}/"
                    f"{_fmt(row.get('pull_off_measured_N'), 1e9):<12}  {tail} ({dt:.1f} s)")
    say("   (E in Pa x 1e3; the approach E is Sneddon's at t = 0 or the table's; the afm-"
        "workshop CSV and the NT-MDT text file need --k/--invols and are left out)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200, help="seeds per t = 0 scene")
    ap.add_argument("--tension-n", type=int, default=10, help="seeds with tension (0: skip)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    lines = []

    def say(s=""):
        print(s, flush=True)
        lines.append(s)

    import os

    say(f"load average at start: {os.getloadavg()[0]:.2f} (timings under load: ratios only)")
    round_trip(say, args.n)
    if args.tension_n > 0:
        try:
            import skfem  # noqa: F401
        except ImportError:
            say("2. with tension: skipped (scikit-fem not installed)")
        else:
            tension_trip(say, args.tension_n)
    real_files(say)
    if args.out:
        args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
