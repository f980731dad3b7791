"""What accuracy of the force table costs in build time (frictionless, nu = 0.5).

For grid densities n_tau x n_delta (tau log-spaced in [1e-4, 1e3], delta/r log-spaced in
[1e-3, 0.5]) and mesh levels of scene.MESH_LEVELS (D and h_min by the planner's rules for
tau_max = 1e3, delta_min = 1e-3, accuracy 1e-3), it measures

- build time: one fresh IndentationModel per level (mesh, assembly, factorisation,
  condensation) plus one model.sweep per grid tau. A sweep follows the linear path once up to
  delta/r = 0.5 and evaluates it at the requested depths, so one sweep with the 100 grid depths
  serves the coarser delta grids too; their build time replaces the 100-depth evaluation time
  by their own (both measured). The time is what build_table spends per group, minus its file
  writing and its checks (one real build_table call is timed as well, see below);
- interpolation error: at every mid-cell point (tau and delta half-way, in logs, between grid
  points) the table's value (afmfit.forcetable.ForceTable.log_ratio, the bicubic spline of
  ln(F/F_Sneddon) in (ln tau, ln delta/r)) against a direct solve with the same model:
  max |F_table / F_direct - 1|;
- solver error: at the same mid-cell points the direct solve against a reference (level
  --ref-level, D = 4 x the planner's D, i.e. the same graded mesh pattern with the far wall
  4x further), and at tau = 0 against Sneddon (the table is extended below tau_min from its
  first column): max |F_direct / F_ref - 1|;
- total: interpolation + solver (a bound), and the directly measured max |F_table / F_ref - 1|.

Then one real `build_table` call (default 43 x 100 grid, the planner's level, to a temporary
file) is timed and its total error is measured against the same reference.

Target: one frictionless table (>= 40 tau x 100 delta) with interpolation + solver error
<= 0.3 % built in <= 30 s.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/table_accuracy.py \
        --plot benchmarks/results/table_accuracy.png --csv benchmarks/results/table_accuracy.csv

All quantities dimensionless: r = 1, E* = 1, tau = t/(r E*), force in E* r^2.
"""

from __future__ import annotations

import argparse
import csv
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from afmfit import reference as ref
from afmfit.fem.solve import IndentationModel, SolverSettings
from afmfit.forcetable import ForceTable, TableSlice, slice_name
from afmfit.forcetable.build import build_table, group_settings
from afmfit.scene import MESH_LEVELS

TAU_MIN, TAU_MAX = 1e-4, 1e3
DELTA_MIN, DELTA_MAX = 1e-3, 0.5
ACCURACY = 1e-3                      # what the planner is asked for (build_table's default)
TARGET_ERR, TARGET_S, TARGET_NTAU, TARGET_NDELTA = 3e-3, 30.0, 40, 100
NAME = slice_name(0.5, "frictionless")


def grid(lo, hi, n):
    return np.geomspace(lo, hi, n)


def mids(x):
    lx = np.log(x)
    return np.exp(0.5 * (lx[1:] + lx[:-1]))


def key(tau: float) -> float:
    return float(f"{tau:.12e}")


class Runner:
    """One model; one timed sweep per tau (cached), evaluated at any depths from its path."""

    def __init__(self, settings: SolverSettings, d_sweep: np.ndarray):
        t0 = time.perf_counter()
        self.model = IndentationModel(settings)
        self.build_s = time.perf_counter() - t0
        self.settings = settings
        self.d_sweep = d_sweep
        self._cache = {}

    def sweep(self, tau: float):
        k = key(tau)
        if k not in self._cache:
            t0 = time.perf_counter()
            res = self.model.sweep(float(tau), self.d_sweep)
            dt = time.perf_counter() - t0
            if not np.all(res.force > 0):
                raise RuntimeError(f"non-positive force at tau = {tau:g}")
            self._cache[k] = (res, dt)
        return self._cache[k]

    def force(self, tau: float, deltas: np.ndarray) -> np.ndarray:
        res, _ = self.sweep(tau)
        return res.path.force(np.asarray(deltas, dtype=float))

    def forces(self, taus, deltas) -> np.ndarray:
        return np.array([self.force(t, deltas) for t in taus])

    def sweep_time(self, tau: float) -> float:
        return self.sweep(tau)[1]


def eval_time(runner: Runner, tau: float, deltas: np.ndarray, reps: int = 5) -> float:
    """Time of evaluating a followed path at `deltas` (what sweep does after following it)."""
    res, _ = runner.sweep(tau)
    best = math.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        res.path.force(deltas)
        res.path.energy(deltas)
        res.path.contact_radius[res.path.segment(deltas)]
        best = min(best, time.perf_counter() - t0)
    return best


def make_table(taus, deltas, log_ratio) -> ForceTable:
    sl = TableSlice(nu=0.5, contact="frictionless", log_ratio=log_ratio,
                    attrs={"nu_independent": True})
    return ForceTable("<benchmark grid>", taus, deltas, {NAME: sl}, {"accuracy": ACCURACY})


def level_settings(level: int, base: dict, D: float | None = None) -> SolverSettings:
    g_s, g_b = MESH_LEVELS[level]
    s = {**base, "grading": g_s, "bulk_grading": g_b,
         "h_min": 0.5 * g_s * math.sqrt(DELTA_MIN / 1.0)}
    if D is not None:
        s["D"] = s["H"] = D
    return SolverSettings(**s)


def errors_vs(tab: ForceTable, run: Runner, refr: Runner, t_mid, d_mid):
    """(interp, solver at mid-cells, measured total) max relative errors of F."""
    F_sn = ref.sneddon_force(d_mid, 1.0, 1.0)
    F_tab = F_sn[None, :] * np.exp(tab.log_ratio(d_mid[None, :], t_mid[:, None]))
    F_dir = run.forces(t_mid, d_mid)
    F_ref = refr.forces(t_mid, d_mid)
    return (float(np.abs(F_tab / F_dir - 1).max()), float(np.abs(F_dir / F_ref - 1).max()),
            float(np.abs(F_tab / F_ref - 1).max()))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", default=None, help="comma-separated mesh levels "
                    "(default 2,4,5; --quick: 2,4)")
    ap.add_argument("--n-tau", default=None, help="default 11,22,43 (--quick: 11,22)")
    ap.add_argument("--n-delta", default=None, help="default 25,50,100 (--quick: 25,50)")
    ap.add_argument("--ref-level", type=int, default=len(MESH_LEVELS) - 1)
    ap.add_argument("--quick", action="store_true",
                    help="fewer levels and grids, no real build_table call (~1-2 min)")
    ap.add_argument("--no-build", action="store_true", help="skip the real build_table call")
    ap.add_argument("--plot", default=None, help="PNG: total error vs build time")
    ap.add_argument("--csv", default=None, help="write the table as CSV")
    args = ap.parse_args(argv)
    levels = [int(s) for s in (args.levels or ("2,4" if args.quick else "2,4,5")).split(",")]
    n_taus = [int(s) for s in (args.n_tau or ("11,22" if args.quick else "11,22,43")).split(",")]
    n_deltas = [int(s) for s in (args.n_delta or ("25,50" if args.quick else "25,50,100"))
                .split(",")]
    do_build = not (args.quick or args.no_build)
    t_start = time.perf_counter()

    base, reasons = group_settings(0.5, "frictionless", TAU_MAX, DELTA_MIN, ACCURACY)
    plan_level = [g for g, _ in MESH_LEVELS].index(base["grading"])
    D_ref = 4.0 * base["D"]
    d_sweep = grid(DELTA_MIN, DELTA_MAX, max(n_deltas))
    print("frictionless, nu = 0.5, linear surface; tau in [1e-4, 1e3], delta/r in [1e-3, 0.5] "
          "(both log-spaced)")
    print(f"planner (build_table defaults, accuracy {ACCURACY:g}): level {plan_level}, "
          f"D = {base['D']:.4g}; " + "; ".join(reasons[1:3]))
    print(f"every level: the planner's D = {base['D']:.4g}, h_min = 0.5 g_s sqrt(1e-3); "
          f"reference: level {args.ref_level}, D = 4 x {base['D']:.4g} = {D_ref:.4g}")

    refr = Runner(level_settings(args.ref_level, base, D_ref), d_sweep)
    F_sn100 = ref.sneddon_force(d_sweep, 1.0, 1.0)
    ref_edge = float(np.abs(refr.force(0.0, d_sweep) / F_sn100 - 1).max())
    print(f"reference model: {refr.model.n_dofs} DOFs, built in {refr.build_s:.2f} s; its own "
          f"error at tau = 0 vs Sneddon: {ref_edge:.2e} (the floor of the solver-error "
          "measurement)")

    rows = []
    runners = {}
    for lev in levels:
        run = Runner(level_settings(lev, base), d_sweep)
        runners[lev] = run
        edge = float(np.abs(run.force(0.0, d_sweep) / F_sn100 - 1).max())
        for nt in n_taus:
            taus = grid(TAU_MIN, TAU_MAX, nt)
            t_mid = mids(taus)
            sweeps_full = sum(run.sweep_time(t) for t in taus)
            e_full = np.mean([eval_time(run, t, d_sweep) for t in taus[:: max(1, nt // 4)]])
            for nd in n_deltas:
                deltas = grid(DELTA_MIN, DELTA_MAX, nd)
                d_mid = mids(deltas)
                e_nd = np.mean([eval_time(run, t, deltas) for t in taus[:: max(1, nt // 4)]])
                sweeps_s = sweeps_full + nt * (e_nd - e_full)
                lr = np.log(run.forces(taus, deltas)
                            / ref.sneddon_force(deltas, 1.0, 1.0)[None, :])
                tab = make_table(taus, deltas, lr)
                interp, solver_mid, measured = errors_vs(tab, run, refr, t_mid, d_mid)
                solver = max(solver_mid, edge)
                rows.append({"level": lev, "g_s": MESH_LEVELS[lev][0], "n_tau": nt,
                             "n_delta": nd, "dofs": run.model.n_dofs,
                             "model_s": run.build_s,
                             "condensation_s": run.model.timings["condensation_s"],
                             "sweeps_s": sweeps_s, "build_s": run.build_s + sweeps_s,
                             "interp_err": interp, "solver_err_mid": solver_mid,
                             "edge_err": edge, "solver_err": solver,
                             "total_err": interp + solver,
                             "total_measured": max(measured, edge)})
        print(f"  level {lev} done ({time.perf_counter() - t_start:.0f} s so far)", flush=True)

    hdr = (f"{'lvl':>3} {'g_s':>5} {'n_tau':>5} {'n_dlt':>5} {'DOFs':>6} {'model_s':>7} "
           f"{'sweep_s':>7} {'build_s':>7} {'interp':>9} {'solver':>9} {'(t=0)':>9} "
           f"{'total':>9} {'measured':>9}")
    print("\ntimes in s (fresh model per level; sweep_s = the n_tau grid sweeps); errors = max "
          "relative error of F\ninterp: table vs direct solve at mid-cells, same model; solver: "
          "direct vs reference at mid-cells and at tau = 0 vs Sneddon ((t=0) column);\n"
          "total = interp + solver; measured = max |F_table/F_ref - 1| at mid-cells (and t = 0)")
    print(hdr)
    print("-" * len(hdr))
    for r in rows:
        print(f"{r['level']:>3} {r['g_s']:>5.2f} {r['n_tau']:>5} {r['n_delta']:>5} "
              f"{r['dofs']:>6} {r['model_s']:>7.2f} {r['sweeps_s']:>7.2f} {r['build_s']:>7.2f} "
              f"{r['interp_err']:>9.2e} {r['solver_err']:>9.2e} {r['edge_err']:>9.2e} "
              f"{r['total_err']:>9.2e} {r['total_measured']:>9.2e}")

    # where the interpolation error sits (densest grid of the finest level)
    lev = max(levels)
    run = runners[lev]
    for nt in (min(n_taus), max(n_taus)):
        nd = max(n_deltas)
        taus, deltas = grid(TAU_MIN, TAU_MAX, nt), grid(DELTA_MIN, DELTA_MAX, nd)
        lr = np.log(run.forces(taus, deltas) / ref.sneddon_force(deltas, 1.0, 1.0)[None, :])
        tab = make_table(taus, deltas, lr)
        t_mid, d_mid = mids(taus), mids(deltas)
        F_sn = ref.sneddon_force(d_mid, 1.0, 1.0)
        e = np.abs(F_sn[None, :] * np.exp(tab.log_ratio(d_mid[None, :], t_mid[:, None]))
                   / run.forces(t_mid, d_mid) - 1)
        i, j = np.unravel_index(np.argmax(e), e.shape)
        dec = np.floor(np.log10(t_mid)).astype(int)
        per_dec = ", ".join(f"1e{k}: {e[dec == k].max():.1e}" for k in np.unique(dec))
        print(f"\nlevel {lev}, {nt} x {nd}: interpolation error largest at tau = {t_mid[i]:.3g},"
              f" delta/r = {d_mid[j]:.3g} ({e[i, j]:.2e}); max per decade of tau: {per_dec}")

    build = None
    if do_build:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "table.h5"
            t0 = time.perf_counter()
            build_table(out, progress=False, command_line="benchmarks/table_accuracy.py")
            wall = time.perf_counter() - t0
            from afmfit.forcetable import load_table

            tab = load_table(out)
        sl = tab.slices[NAME]
        taus, deltas = tab.tau, tab.delta
        t_mid, d_mid = mids(taus), mids(deltas)
        F_sn = ref.sneddon_force(d_mid, 1.0, 1.0)
        F_tab = F_sn[None, :] * np.exp(tab.log_ratio(d_mid[None, :], t_mid[:, None]))
        F_ref = refr.forces(t_mid, d_mid)
        measured = float(np.abs(F_tab / F_ref - 1).max())
        edge_meas = float(np.abs(np.exp(tab.log_ratio(d_sweep, 0.0)) * F_sn100
                                 / refr.force(0.0, d_sweep) - 1).max())
        same = None
        if plan_level in runners and 43 in n_taus and 100 in n_deltas:
            run = runners[plan_level]
            lr = np.log(run.forces(taus, deltas) / ref.sneddon_force(deltas, 1.0, 1.0)[None, :])
            same = float(np.abs(lr - sl.log_ratio).max())
            interp = float(np.abs(F_tab / run.forces(t_mid, d_mid) - 1).max())
            solver = max(float(np.abs(run.forces(t_mid, d_mid) / F_ref - 1).max()),
                         float(np.abs(run.force(0.0, d_sweep) / F_sn100 - 1).max()))
        else:
            interp = solver = float("nan")
        build = {"wall_s": wall, "attr_wall_s": float(tab.attrs["build_wall_time_s"]),
                 "slice_s": float(sl.attrs["build_s"]), "accuracy": tab.accuracy,
                 "check": float(sl.attrs["check_max_error"]),
                 "edge": float(sl.attrs["sneddon_edge_error"]), "measured": measured,
                 "edge_measured": edge_meas, "interp": interp, "solver": solver, "same": same}
        print(f"\nreal build_table(43 x 100, planner level {plan_level}, D = {base['D']:.4g}): "
              f"{wall:.1f} s wall ({build['slice_s']:.1f} s in the group worker for the model, 43 "
              "sweeps and its mid-cell and t = 0 checks; the rest is mostly its nu = 0.3 "
              "check model)")
        print(f"  its own attrs: accuracy {build['accuracy']:.2e} (check_max_error "
              f"{build['check']:.2e}, sneddon_edge_error {build['edge']:.2e})")
        print(f"  against the reference: interp {interp:.2e} + solver {solver:.2e} = "
              f"{interp + solver:.2e}; measured |F_table/F_ref - 1| at all 42 x 99 mid-cells "
              f"{measured:.2e}, at tau = 0 (first-order extension) {edge_meas:.2e}")
        if same is not None:
            print(f"  its log_ratio equals this script's level-{plan_level} 43 x 100 grid to "
                  f"{same:.1e}")

    print("\ntarget: a frictionless table with >= 40 tau x 100 delta, interpolation + solver "
          f"error <= {TARGET_ERR:.1%}, in <= {TARGET_S:g} s")
    cands = [r for r in rows if r["n_tau"] >= TARGET_NTAU and r["n_delta"] >= TARGET_NDELTA]
    ok = [r for r in cands if r["total_err"] <= TARGET_ERR and r["build_s"] <= TARGET_S]
    if not cands:
        print("  grid sweep: no >= 40 x 100 grid in this run (--quick?)")
    for r in cands:
        verdict = "PASS" if r in ok else "FAIL"
        print(f"  grid sweep, level {r['level']}, {r['n_tau']} x {r['n_delta']}: {verdict} "
              f"({r['total_err']:.2e} in {r['build_s']:.1f} s)")
    if build is not None:
        tot = build["interp"] + build["solver"]
        verdict = "PASS" if tot <= TARGET_ERR and build["wall_s"] <= TARGET_S else "FAIL"
        print(f"  real build_table, 43 x 100, level {plan_level}: {verdict} ({tot:.2e} in "
              f"{build['wall_s']:.1f} s wall; measured total {build['measured']:.2e})")
    any_ok = [r for r in rows if r["total_err"] <= TARGET_ERR and r["build_s"] <= TARGET_S]
    if any_ok:
        best = min(any_ok, key=lambda r: r["build_s"])
        print(f"  cheapest grid meeting the error and time (any density): level {best['level']},"
              f" {best['n_tau']} x {best['n_delta']}: {best['total_err']:.2e} in "
              f"{best['build_s']:.1f} s")
    print(f"\n(whole run {time.perf_counter() - t_start:.0f} s)")

    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
        print(f"wrote {args.csv}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7.0, 5.0))
        markers = {nt: m for nt, m in zip(sorted(n_taus), "os^Dv", strict=False)}
        sizes = {nd: s for nd, s in zip(sorted(n_deltas), (25, 50, 90, 130), strict=False)}
        colors = plt.cm.viridis(np.linspace(0, 0.85, len(levels)))
        for lev, c in zip(levels, colors, strict=True):
            for r in (r for r in rows if r["level"] == lev):
                ax.scatter(r["build_s"], r["total_err"], color=c, marker=markers[r["n_tau"]],
                           s=sizes[r["n_delta"]], alpha=0.85, edgecolor="k", linewidth=0.4)
            ax.scatter([], [], color=c, marker="o", label=f"level {lev} (g_s = "
                       f"{MESH_LEVELS[lev][0]:g})")
        for nt, m in markers.items():
            ax.scatter([], [], color="w", edgecolor="k", marker=m, label=f"n_tau = {nt}")
        ax.scatter([], [], color="w", edgecolor="w", label="size: n_delta "
                   + "/".join(str(n) for n in sorted(n_deltas)))
        if build is not None:
            ax.plot([build["wall_s"]], [build["interp"] + build["solver"]], "r*", ms=14,
                    label="real build_table 43 x 100")
        ax.axhline(TARGET_ERR, color="r", ls="--", lw=0.8)
        ax.axvline(TARGET_S, color="r", ls="--", lw=0.8)
        ax.text(TARGET_S, TARGET_ERR, " target", color="r", va="bottom", fontsize=8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("build time (s): model + grid sweeps")
        ax.set_ylabel("max rel. error of F: interpolation + solver")
        ax.set_title("force table, frictionless, nu = 0.5: accuracy vs build time")
        ax.legend(fontsize=7, loc="best")
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=130)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
