"""Accuracy versus wall time of the FEM over the planner's mesh levels (afmfit.scene.MESH_LEVELS).

For each level: a fresh IndentationModel (not the cached get_model) is built and timed (mesh,
assembly, factorisation, condensation) and one sweep of 50 depths is timed; the force is compared
with
- Sneddon (t = 0, nu = 0.5, frictionless, linear surface, D = 1e4), delta/r in [0.001, 0.5];
- the drum (reference.drum_force, rim D = 100; FEM with D = 100, nu = 0.3, exact surface,
  tau = 1e5), delta/r in [0.01, 0.5].
What limits the error is shown by re-running Sneddon with D = 1e4 * 2^7 = 1.28e6: scaling D by a
power of two leaves the graded mesh near the contact identical, so the force change is the
truncation alone and the error at D = 1.28e6 is the discretisation (a D = 1e5 mesh differs
near the contact, which would mix mesh noise into the comparison).

Run (single-threaded BLAS, as the timings in benchmarks/results were taken):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/accuracy_vs_time.py \
        --plot benchmarks/results/accuracy_vs_time.png --csv benchmarks/results/accuracy_vs_time.csv

All quantities dimensionless: r = 1, E* = 1, tau = t/(r E*), force in E* r^2.
"""

from __future__ import annotations

import argparse
import csv
import math
import time

import numpy as np

from afmfit import reference as ref
from afmfit.fem.solve import IndentationModel, SolverSettings
from afmfit.scene import MESH_LEVELS

N_DEPTHS = 50
SNEDDON_DEPTHS = np.geomspace(0.001, 0.5, N_DEPTHS)
DRUM_DEPTHS = np.geomspace(0.01, 0.5, N_DEPTHS)
DRUM_D = 100.0
DRUM_TAU = 1e5
TARGETS = ((5e-3, 2.0), (5e-4, 20.0))   # (max relative error, max total wall time in s)
D_BIG = 1e4 * 2**7  # same near-contact mesh as D = 1e4


def level_settings(level: int, **kw) -> SolverSettings:
    g_s, g_b = MESH_LEVELS[level]
    base = dict(grading=g_s, bulk_grading=g_b, h_min=0.5 * g_s * math.sqrt(0.001), D=1e4)
    base.update(kw)
    return SolverSettings(**base)


def timed_run(settings: SolverSettings, tau: float, deltas: np.ndarray) -> dict:
    """Build a fresh model, sweep once; timings and the result."""
    t0 = time.perf_counter()
    model = IndentationModel(settings)
    t1 = time.perf_counter()
    res = model.sweep(tau, deltas)
    t2 = time.perf_counter()
    tm = model.timings
    return {"model": model, "result": res, "mesh_s": tm["mesh_s"],
            "assembly_s": tm["assembly_s"], "factorisation_s": tm["factorisation_s"],
            "condensation_s": tm["condensation_s"], "sweep_s": t2 - t1, "total_s": t2 - t0}


def rel_err(f, f_ref):
    return np.abs(np.asarray(f) / np.asarray(f_ref) - 1.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default=",".join(str(i) for i in range(len(MESH_LEVELS))),
                    help="comma-separated mesh levels (indices into scene.MESH_LEVELS)")
    ap.add_argument("--plot", default=None, help="PNG: error vs total time (log-log)")
    ap.add_argument("--csv", default=None, help="write the table as CSV")
    ap.add_argument("--no-limit", action="store_true", help="skip the D = 1.28e6 limiter runs")
    args = ap.parse_args(argv)
    levels = [int(s) for s in args.levels.split(",") if s.strip()]

    F_sn = ref.sneddon_force(SNEDDON_DEPTHS, 1.0, 1.0)
    F_dr = ref.drum_force(DRUM_DEPTHS, 1.0, DRUM_TAU, DRUM_D)
    rows = []
    print("Sneddon: t = 0, nu = 0.5, frictionless, linear surface, D = 1e4, "
          f"{N_DEPTHS} depths delta/r in [0.001, 0.5] (geometric)")
    print(f"Drum:    tau = {DRUM_TAU:g}, nu = 0.3, exact surface, D = {DRUM_D:g}, "
          f"{N_DEPTHS} depths delta/r in [0.01, 0.5]; reference.drum_force(D = {DRUM_D:g})")
    print("h_min = 0.5 * grading * sqrt(0.001) (the planner's rule for delta_min = 0.001 r)")
    print(f"solver settings of level {levels[0]} (working tree at run time): "
          f"{level_settings(levels[0]).as_dict()}")
    print("times in s (fresh model each run, imports excluded); err = max |F/F_ref - 1|\n")
    hdr = (f"{'lvl':>3} {'g_s':>5} {'g_b':>4} {'elems':>6} {'DOFs':>6} {'surf':>5} "
           f"{'mesh':>6} {'asm':>6} {'fact':>6} {'cond':>7} {'sweep':>6} {'total':>7} "
           f"{'err_Sneddon':>11} {'@d/r':>6} | {'drum tot':>8} {'err_drum':>9} {'conv':>5}")
    print(hdr)
    print("-" * len(hdr))
    for lv in levels:
        g_s, g_b = MESH_LEVELS[lv]
        sn = timed_run(level_settings(lv), 0.0, SNEDDON_DEPTHS)
        e_sn = rel_err(sn["result"].force, F_sn)
        i_max = int(np.argmax(e_sn))
        dr = timed_run(level_settings(lv, D=DRUM_D, nu=0.3, surface="exact"), DRUM_TAU,
                       DRUM_DEPTHS)
        e_dr = rel_err(dr["result"].force, F_dr)
        m = sn["model"]
        row = dict(level=lv, grading=g_s, bulk_grading=g_b, elements=m.surface.n_elements,
                   dofs=m.n_dofs, surface_nodes=m.surface.n,
                   **{k: sn[k] for k in ("mesh_s", "assembly_s", "factorisation_s",
                                         "condensation_s", "sweep_s", "total_s")},
                   err_sneddon=float(e_sn.max()), err_sneddon_at=float(SNEDDON_DEPTHS[i_max]),
                   drum_total_s=dr["total_s"], drum_sweep_s=dr["sweep_s"],
                   err_drum=float(e_dr.max()), drum_converged=bool(dr["result"].converged),
                   drum_warnings=len(dr["result"].warnings))
        rows.append(row)
        print(f"{lv:>3} {g_s:>5.2f} {g_b:>4.1f} {row['elements']:>6} {row['dofs']:>6} "
              f"{row['surface_nodes']:>5} {row['mesh_s']:>6.3f} {row['assembly_s']:>6.3f} "
              f"{row['factorisation_s']:>6.3f} {row['condensation_s']:>7.3f} "
              f"{row['sweep_s']:>6.3f} {row['total_s']:>7.3f} {row['err_sneddon']:>11.3e} "
              f"{row['err_sneddon_at']:>6.3f} | {row['drum_total_s']:>8.3f} "
              f"{row['err_drum']:>9.3e} {'yes' if row['drum_converged'] else 'NO':>5}",
              flush=True)
        if not args.no_limit:  # truncation vs discretisation at this level
            big = IndentationModel(level_settings(lv, D=D_BIG)).sweep(0.0, SNEDDON_DEPTHS).force
            row["err_sneddon_Dbig"] = float(rel_err(big, F_sn).max())
            row["trunc_D1e4"] = float(rel_err(sn["result"].force, big).max())
    if any(not r["drum_converged"] for r in rows):
        print("\nconv = NO: solve_exact_area reported 'Newton did not converge' at some "
              "continuation steps (SweepResult.converged False); the forces are still "
              "within err_drum of the drum.")

    # the volume constraint of an incompressible box
    lv0 = levels[0]
    f05 = IndentationModel(level_settings(lv0, D=DRUM_D, nu=0.5, surface="exact")).sweep(
        DRUM_TAU, DRUM_DEPTHS).force
    e05 = float(rel_err(f05, F_dr).max())
    print(f"\nNote: at nu = 0.5 (same drum run, level {lv0}) the error against the drum is "
          f"{e05:.3g}: with fixed walls an incompressible box cannot change the volume under "
          "its surface, so the membrane must bulge up elsewhere and the drum limit is NOT "
          "reached. The drum comparison therefore uses nu = 0.3.")

    # convergence order
    g = np.array([r["grading"] for r in rows])
    if len(rows) >= 2:
        e = np.array([r["err_sneddon"] for r in rows])
        p, lc = np.polyfit(np.log(g), np.log(e), 1)
        print(f"\nconvergence of the Sneddon error vs grading (log-log fit over levels "
              f"{levels}): err ~ {math.exp(lc):.3g} * g^{p:.2f}")
        if "err_sneddon_Dbig" in rows[0]:
            e5 = np.array([r["err_sneddon_Dbig"] for r in rows])
            p5, lc5 = np.polyfit(np.log(g), np.log(e5), 1)
            print(f"  same with D = {D_BIG:.3g} (truncation removed): err ~ {math.exp(lc5):.3g} * "
                  f"g^{p5:.2f}")
        ed = np.array([r["err_drum"] for r in rows])
        pd, lcd = np.polyfit(np.log(g), np.log(ed), 1)
        print(f"  drum: err ~ {math.exp(lcd):.3g} * g^{pd:.2f}")

    # what limits the error
    if "err_sneddon_Dbig" in rows[0]:
        print(f"\nwhat limits the Sneddon error (D = 1e4 vs {D_BIG:.3g}, same mesh near the "
              "contact):")
        print(f"{'lvl':>3} {'err D=1e4':>10} {'err D=big':>10} {'|F1e4/Fbig-1|':>14}  limiter")
        for r in rows:
            tr, disc = r["trunc_D1e4"], r["err_sneddon_Dbig"]
            lim = "discretisation" if disc > 2 * tr else (
                "truncation" if tr > 2 * disc else "both")
            print(f"{r['level']:>3} {r['err_sneddon']:>10.3e} {disc:>10.3e} {tr:>14.3e}  {lim}")
        print("the drum error: the bulk's own share of the force is ~ a/tau ~ 1e-5 here, so "
              "err_drum is the membrane's discretisation")

    # targets
    print("\ntargets (whole timed work: mesh + assembly + factorisation + condensation + sweep):")
    for name, ek, tk in (("Sneddon", "err_sneddon", "total_s"),
                         ("drum", "err_drum", "drum_total_s")):
        for emax, tmax in TARGETS:
            ok = [r for r in rows if r[ek] <= emax and r[tk] <= tmax]
            if ok:
                b = min(ok, key=lambda r: r[tk])
                print(f"  {name:8s} err <= {emax:.2%} in <= {tmax:g} s: PASS (level "
                      f"{b['level']}: {b[ek]:.2e} in {b[tk]:.2f} s)")
            else:
                print(f"  {name:8s} err <= {emax:.2%} in <= {tmax:g} s: FAIL")

    if args.csv:
        keys = list(rows[0].keys())
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(rows)
        print(f"\nwrote {args.csv}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6.4, 4.6))
        ts = [r["total_s"] for r in rows]
        ax.loglog(ts, [r["err_sneddon"] for r in rows], "o-", label="Sneddon (t = 0, nu = 0.5)")
        ax.loglog([r["drum_total_s"] for r in rows], [r["err_drum"] for r in rows], "s-",
                  label=f"drum (tau = {DRUM_TAU:g}, nu = 0.3, D = {DRUM_D:g})")
        for r in rows:
            ax.annotate(str(r["level"]), (r["total_s"], r["err_sneddon"]),
                        textcoords="offset points", xytext=(4, 4), fontsize=8)
        for emax, tmax in TARGETS:
            ax.plot([tmax], [emax], "k*", ms=10)
            ax.axhline(emax, color="0.7", lw=0.7, ls="--")
            ax.axvline(tmax, color="0.7", lw=0.7, ls="--")
        ax.set_xlabel("total wall time [s] (mesh + condensation + one 50-depth sweep)")
        ax.set_ylabel("max relative force error")
        ax.set_title("FEM accuracy vs time over scene.MESH_LEVELS (stars: targets)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=130)
        print(f"wrote {args.plot}")
    return rows


if __name__ == "__main__":
    main()
