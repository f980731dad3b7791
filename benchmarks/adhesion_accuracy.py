"""Accuracy versus wall time of the adhesive FEM contact (afmfit.fem.adhesion), per mesh level.

For each of the planner's mesh levels (afmfit.scene.MESH_LEVELS; h_min = 1.5e-3 r fixed, so
that every level resolves the same contact radii a >= 10 h_min), nu = 0.5, D = 1e4:
- a fresh IndentationModel is built and timed (mesh, assembly, factorisation, condensation),
  then the adhesive functions of one tau (`AdhesiveContact.from_model`, timed) and one curve
  of 200 contact radii plus both pull-offs (timed);
- errors at tau = 0 against the exact-sphere JKR (reference_adhesion.jkr_sphere_*), w = 2e-4 E* r,
  a/r in [a_min, 0.1]: F(a) and delta(a) (max error over max |.|), the pull-off force under
  force and under displacement control (relative);
- the discrete Griffith check [U_{k+1} - U_k]/(A_{k+1} - A_k)/w - 1 on the node sets, a/r <= 0.1,
  w = 1e-3, at tau = 0 and tau = 0.5;
- the liquid-like limit at tau = 30 (w = 2 tau 0.06^2): F(a) against
  reference_adhesion.liquid_adhesion_force_from_a(sphere=True), a/r <= 0.1, and the pull-off against
  -pi w r, at nu = 0.5 and 0.3;
- at tau = 0.5, w = 4e-3 (no reference): the pull-offs per level (self-convergence).
Then, on levels 2, 4 and 6, the pull-off magnitude P/(pi w r) against Hui et al.'s omega
(mu = E*/4), w chosen per omega so that the pull-off radius stays ~0.08 r, with the force at
the displacement-control jump (sensitive: it sits at the flat minimum of delta(a); for small
omega the edge zone t/E* is below the element size, see the level-to-level drift),
and, on level 2, the collapse on omega: at fixed omega, P/(pi w r) for pull-off radii 0.05,
0.08, 0.12 r (Hui et al.: omega alone).

With --exact, the exact-area adhesive mode (afmfit.fem.adhesion_exact) instead, per level:
- tau = 30, w/t = 0.5 (liquid-like): the pull-off against the exact membrane limit -pi w r at
  a = r sqrt(w/(2t)) (reference_adhesion.liquid_exact_adhesion_force_from_a), and the
  linearised mode's pull-off (the linearisation error);
- tau = 0.5 at w/t = 0.1 and 1 (no reference): P/(pi w r) under force and displacement
  control per level, the change against the finest level, exact/linearised, wall time and
  Newton iterations;
- PDMS-like scenes (E = 1 MPa, nu = 0.5, t = 20 mN/m; r = 1 um: tau = 0.015, r = 10 um:
  tau = 0.0015) at w/t = 0.1, 1 and 3: P/(pi w r) of the exact-area and the linearised modes,
  Hui's omega, the pull-off radius and the largest surface slope, on two levels.

With --cohesive, the Maugis-Dugdale cohesive-zone FEM (afmfit.fem.cohesive) at t = 0 against
Maugis (1992): the force-control pull-off per lambda (w = 1e-4 E* r) on the given levels
(h_min = 1.5e-3 r), the zone's outer radius at the pull-off, the dropped pairs and the time.

Run (single-threaded BLAS, as the results in benchmarks/results were taken):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/adhesion_accuracy.py \
        --levels 0 1 2 3 4 5 > benchmarks/results/adhesion_accuracy.txt
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/adhesion_accuracy.py \
        --exact --levels 0 1 2 3 > benchmarks/results/adhesion_exact_accuracy.txt
    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/adhesion_accuracy.py \
        --cohesive --levels 2 4 > benchmarks/results/adhesion_cohesive_accuracy.txt

Dimensionless: r = 1, E* = 1, tau = t/(r E*), w in E* r, forces in E* r^2. Wall times are of a
shared 2-core machine and vary with its load.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import brentq

from afmfit import reference_adhesion as refa
from afmfit.fem.adhesion import AdhesiveContact
from afmfit.fem.solve import IndentationModel, SolverSettings
from afmfit.scene import MESH_LEVELS

H_MIN = 1.5e-3
W_JKR = 2e-4
W_GRIFFITH = 1e-3
TAU_LIQ = 30.0
W_LIQ = 2 * TAU_LIQ * 0.06**2
W_MID = 4e-3     # at tau = 0.5 (omega ~ 4): no reference, self-convergence over the levels


def settings(level: int, nu: float = 0.5) -> SolverSettings:
    g_s, g_b = MESH_LEVELS[level]
    return SolverSettings(nu=nu, grading=g_s, bulk_grading=g_b, h_min=H_MIN, D=1e4)


def griffith(ac: AdhesiveContact, w: float, a_max: float = 0.1) -> float:
    s = ac.sets
    k = np.nonzero((s.a[:-1] >= ac.a_range[0]) & (s.a[1:] <= a_max))[0]
    d, _ = ac.curve(0.5 * (s.a[k] + s.a[k + 1]), w)
    dU = (0.5 * (s.K[k + 1] - s.K[k]) * d * d - (s.b[k + 1] - s.b[k]) * d
          + (s.c[k + 1] - s.c[k]))
    return float(np.abs(dU / (np.pi * (s.a[k + 1] ** 2 - s.a[k] ** 2)) / w - 1).max())


def liquid(ac: AdhesiveContact) -> tuple[float, float]:
    a = np.geomspace(ac.a_range[0], 0.1, 100)
    F = ac.curve(a, W_LIQ)[1]
    Fl = refa.liquid_adhesion_force_from_a(a, 1, TAU_LIQ, W_LIQ, sphere=True)
    return (float(np.abs(F - Fl).max() / np.abs(Fl).max()),
            abs(ac.pull_off(W_LIQ)[0] / refa.liquid_pull_off_force(1, W_LIQ) - 1))


def run_level(level: int) -> dict:
    t0 = time.perf_counter()
    model = IndentationModel(settings(level))
    t1 = time.perf_counter()
    ac = AdhesiveContact.from_model(model, 0.0)
    t2 = time.perf_counter()
    a = np.geomspace(ac.a_range[0], 0.1, 200)
    d, F = ac.curve(a, W_JKR)
    po = {c: ac.pull_off(W_JKR, c) for c in ("force", "displacement")}
    t3 = time.perf_counter()
    Fr = refa.jkr_sphere_force_from_a(a, 1, 1, W_JKR)
    dr = refa.jkr_sphere_delta_from_a(a, 1, 1, W_JKR)
    out = {"level": level, "grading": MESH_LEVELS[level][0], "n_dofs": model.n_dofs,
           "model_s": t1 - t0, "adhesive_s": t2 - t1, "curve_s": t3 - t2,
           "err_F": float(np.abs(F - Fr).max() / np.abs(Fr).max()),
           "err_delta": float(np.abs(d - dr).max() / np.abs(dr).max())}
    for c in ("force", "displacement"):
        out["err_po_" + c] = abs(po[c][0] / refa.jkr_sphere_pull_off(1, 1, W_JKR, c)[0] - 1)
    out["griffith_t0"] = griffith(ac, W_GRIFFITH)
    out["griffith_t05"] = griffith(AdhesiveContact.from_model(model, 0.5), W_GRIFFITH)
    out["liq_F"], out["liq_po"] = liquid(AdhesiveContact.from_model(model, TAU_LIQ))
    ac5 = AdhesiveContact.from_model(model, 0.5)
    out["po_t05"] = -ac5.pull_off(W_MID, "force")[0] / (np.pi * W_MID)
    out["pd_t05"] = -ac5.pull_off(W_MID, "displacement")[0] / (np.pi * W_MID)
    return out


def omega_case(om: float, a_target: float) -> tuple[float, float]:
    """(w, tau) at Hui's omega (mu = E*/4) with the pull-off radius ~a_target."""
    def radius(lw):
        w = np.exp(lw)
        tau = om * (9 * np.pi * w / 4) ** (1 / 3) / 4 ** (2 / 3)
        a_j, a_l = (9 * np.pi * w / 8) ** (1 / 3), np.sqrt(w / (2 * tau))
        return (a_j**-2 + a_l**-2) ** -0.5 - a_target
    w = float(np.exp(brentq(radius, np.log(1e-8), np.log(1e3))))
    return w, om * (9 * np.pi * w / 4) ** (1 / 3) / 4 ** (2 / 3)


def omega_collapse(model) -> list[tuple]:
    """P/(pi w r) at fixed omega for pull-off radii 0.05, 0.08, 0.12 r (Hui: omega alone)."""
    rows = []
    for om in (0.1, 0.3, 1.0, 3.0, 10.0):
        P = []
        for a_t in (0.05, 0.08, 0.12):
            w, tau = omega_case(om, a_t)
            P.append(-AdhesiveContact.from_model(model, tau).pull_off(w)[0] / (np.pi * w))
        rows.append((om, *P, max(P) / min(P) - 1))
    return rows


def omega_curve(models: dict) -> list[tuple]:
    """Per omega: tau, w, w/t, then per level P/(pi w r) (force control), a/r, and the force
    at the displacement-control jump P_disp/(pi w r)."""
    rows = []
    for om in (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0):
        w, tau = omega_case(om, 0.08)
        vals = []
        for model in models.values():
            ac = AdhesiveContact.from_model(model, tau)
            F, _, a = ac.pull_off(w, "force")
            Fd = ac.pull_off(w, "displacement")[0]
            vals += [-F / (np.pi * w), a, -Fd / (np.pi * w)]
        rows.append((om, tau, w, w / tau, *vals))
    return rows


EXACT_CASES = (("liquid", 30.0, 15.0, 0.75), ("w/t=0.1", 0.5, 0.05, 0.5),
               ("w/t=1", 0.5, 0.5, 0.9))
PDMS = dict(E=1e6, nu=0.5, t=0.02)


def exact_level(level: int) -> dict:
    from afmfit.fem.adhesion_exact import ExactAdhesiveContact

    t0 = time.perf_counter()
    model = IndentationModel(settings(level))
    out = {"level": level, "n": model.surface.n, "model_s": time.perf_counter() - t0}
    for name, tau, w, a_max in EXACT_CASES:
        t1 = time.perf_counter()
        ex = ExactAdhesiveContact.from_model(model, tau, w, a_max=a_max)
        F, _, a = ex.pull_off("force")
        Fd = ex.pull_off("displacement")[0]
        out[name] = {"P": -F / (np.pi * w), "Pd": -Fd / (np.pi * w), "a": a,
                     "lin": -ex.lin.pull_off(w)[0] / (np.pi * w),
                     "s": time.perf_counter() - t1, "it": ex.newton_iterations,
                     "slope": ex.max_slope, "notes": len(ex.notes)}
    return out


def pdms_rows(levels) -> list[tuple]:
    from afmfit.fem.adhesion_exact import ExactAdhesiveContact
    from afmfit.reference import reduced_modulus

    Es = reduced_modulus(PDMS["E"], PDMS["nu"])
    models = {lv: IndentationModel(settings(lv)) for lv in levels}
    rows = []
    for r in (1e-6, 1e-5):
        tau = PDMS["t"] / (r * Es)
        for wt in (0.1, 1.0, 3.0):
            w = wt * tau
            om = refa.hui_omega(tau, 0.25, 1.0, w)
            a_j = (9 * np.pi * w / 8) ** (1 / 3)
            for lv, model in models.items():
                t1 = time.perf_counter()
                ex = ExactAdhesiveContact.from_model(model, tau, w, a_max=min(0.9, 2 * a_j))
                F, _, a = ex.pull_off("force")
                rows.append((r, tau, wt, om, lv, -F / (np.pi * w), a,
                             -ex.lin.pull_off(w)[0] / (np.pi * w), ex.max_slope,
                             time.perf_counter() - t1))
    return rows


def main_exact(levels) -> None:
    print("# exact-area adhesive mode: accuracy vs wall time (nu = 0.5, D = 1e4, "
          f"h_min = {H_MIN:g} r)")
    print("# liquid: tau = 30, w/t = 0.5, reference P/(pi w r) = 1 at a = 0.5 r; "
          "w/t = 0.1 and 1 at tau = 0.5: no reference")
    rows = [exact_level(lv) for lv in levels]
    last = rows[-1]
    print("level    n  model_s | liquid: P       err      a/r     lin      s     it | "
          "w/t=0.1: P     dP      Pd      ex/lin  s   | w/t=1: P      dP      Pd      "
          "ex/lin  slope  s     it")
    for o in rows:
        q, m, h = o["liquid"], o["w/t=0.1"], o["w/t=1"]
        print(f"{o['level']:5d} {o['n']:4d} {o['model_s']:7.2f} | {q['P']:13.5f} "
              f"{q['P'] - 1:8.1e} {q['a']:7.4f} {q['lin']:7.4f} {q['s']:6.2f} {q['it']:5d} | "
              f"{m['P']:10.5f} {m['P'] / last['w/t=0.1']['P'] - 1:8.1e} {m['Pd']:7.4f} "
              f"{m['P'] / m['lin']:7.4f} {m['s']:5.2f} | {h['P']:8.5f} "
              f"{h['P'] / last['w/t=1']['P'] - 1:8.1e} {h['Pd']:7.4f} {h['P'] / h['lin']:7.4f} "
              f"{h['slope']:6.1f} {h['s']:5.2f} {h['it']:5d}", flush=True)
    print("\n# PDMS-like: E = 1 MPa, nu = 0.5, t = 20 mN/m; pull-off P/(pi w r), exact-area vs "
          "linearised (JKR 1.5, liquid-like 1)")
    print("r_m      tau      w/t  omega   level  P_exact  a/r     P_lin    ex/lin  "
          "max_slope  s")
    for r, tau, wt, om, lv, P, a, Pl, sl, sec in pdms_rows(sorted({levels[-1], 2})):
        print(f"{r:7.0e} {tau:8.4f} {wt:4.1f} {om:7.3f} {lv:5d} {P:9.4f} {a:7.4f} {Pl:8.4f} "
              f"{P / Pl:7.4f} {sl:9.2f} {sec:6.2f}", flush=True)


def main_cohesive(levels) -> None:
    from afmfit.fem.cohesive import CohesiveContact, dugdale_stress

    w = 1e-4
    print(f"# Maugis-Dugdale cohesive-zone FEM at t = 0, w = {w:g} E* r, nu = 0.5, "
          f"h_min = {H_MIN:g} r: force-control pull-off P/(pi w r) vs Maugis (1992)")
    print("lambda  Maugis   " + "  ".join(f"P(L{lv})    err      c/a   drop  s    "
                                         for lv in levels))
    models = {lv: IndentationModel(settings(lv)) for lv in levels}
    for lam in (0.1, 0.3, 0.5, 1.0, 2.0, 3.0, 10.0, 100.0):
        s0 = dugdale_stress(lam, w)
        P_ref = -refa.maugis_dugdale_pull_off_force(1, 1, w, s0) / (np.pi * w)
        cells = []
        for model in models.values():
            t0 = time.perf_counter()
            try:
                cc = CohesiveContact.from_model(model, 0.0, w, s0, a_max=0.25)
                F, _, a = cc.pull_off()
                P = -F / (np.pi * w)
                c = float(np.interp(a, cc.a_pairs, cc.zone_pairs)) / a
                cells.append(f"{P:8.4f} {P / P_ref - 1:+8.1e} {c:6.3f} {len(cc.notes):4d} "
                             f"{time.perf_counter() - t0:5.1f}")
            except ValueError as exc:
                cells.append(f"failed: {str(exc)[:40]}")
        print(f"{lam:6.3g} {P_ref:8.4f}  " + "  ".join(cells), flush=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--omega-level", type=int, default=2)
    p.add_argument("--exact", action="store_true",
                   help="the exact-area adhesive mode's study instead")
    p.add_argument("--cohesive", action="store_true",
                   help="the Maugis-Dugdale cohesive-zone FEM's study instead")
    args = p.parse_args()
    if args.cohesive:
        main_cohesive(args.levels)
        return
    if args.exact:
        main_exact(args.levels)
        return
    print("# adhesive FEM contact: accuracy vs wall time (nu = 0.5, D = 1e4, h_min = 1.5e-3 r)")
    print(f"# JKR at tau = 0, w = {W_JKR:g} E* r, a/r <= 0.1; Griffith w = {W_GRIFFITH:g}; "
          f"liquid tau = {TAU_LIQ:g}, w = {W_LIQ:g}")
    hdr = ("level grading  dofs  model_s adh_s curve_s  err_F    err_delta po_force  po_disp  "
           "griff_t0 griff_t.5 liq_F    liq_po")
    print(hdr)
    rows = []
    for lv in args.levels:
        o = run_level(lv)
        rows.append(o)
        print(f"{o['level']:5d} {o['grading']:7.2f} {o['n_dofs']:6d} {o['model_s']:7.2f} "
              f"{o['adhesive_s']:5.2f} {o['curve_s']:7.3f}  {o['err_F']:.2e} {o['err_delta']:.2e}"
              f"  {o['err_po_force']:.2e} {o['err_po_displacement']:.2e} {o['griffith_t0']:.2e}"
              f" {o['griffith_t05']:.2e} {o['liq_F']:.2e} {o['liq_po']:.2e}", flush=True)
    print(f"\n# tau = 0.5, w = {W_MID:g} (no reference): P/(pi w r) per level, change vs level "
          f"{rows[-1]['level']}")
    print("level  force_ctl  change     disp_ctl   change")
    for o in rows:
        print(f"{o['level']:5d} {o['po_t05']:10.5f} {o['po_t05'] / rows[-1]['po_t05'] - 1:9.2e} "
              f"{o['pd_t05']:10.5f} {o['pd_t05'] / rows[-1]['pd_t05'] - 1:9.2e}")
    m3 = IndentationModel(settings(0, nu=0.3))
    lf, lp = liquid(AdhesiveContact.from_model(m3, TAU_LIQ))
    m3 = IndentationModel(settings(2, nu=0.3))
    lf2, lp2 = liquid(AdhesiveContact.from_model(m3, TAU_LIQ))
    print(f"# liquid limit at nu = 0.3: level 0 F {lf:.2e} pull-off {lp:.2e}; "
          f"level 2 F {lf2:.2e} pull-off {lp2:.2e}")
    levels = sorted({args.omega_level, 4, 6})
    models = {lv: IndentationModel(settings(lv)) for lv in levels}
    print(f"\n# pull-off vs Hui et al.'s omega (levels {levels}; mu = E*/4); limits 1.5 (JKR, "
          "omega -> 0) and 1 (liquid-like, omega -> inf);\n# per level: P/(pi w r), a/r, "
          "P_disp/(pi w r)")
    print("omega     tau        w          w/t      " + "  ".join(
        f"P(L{lv})   a/r    Pdisp(L{lv})" for lv in levels))
    for row in omega_curve(models):
        om, tau, w, wt = row[:4]
        cells = "  ".join(f"{row[4 + 3 * i]:7.4f} {row[5 + 3 * i]:6.4f} {row[6 + 3 * i]:9.4f}"
                          for i in range(len(levels)))
        print(f"{om:8.3g} {tau:10.3g} {w:10.3g} {wt:9.3g}  {cells}")
    model = models[args.omega_level]
    print("\n# collapse on omega: P/(pi w r) at pull-off radii 0.05, 0.08, 0.12 r "
          "(w over a factor ~14)")
    print("omega    a=0.05   a=0.08   a=0.12   spread")
    for om, p1, p2, p3, sp in omega_collapse(model):
        print(f"{om:6.3g} {p1:8.4f} {p2:8.4f} {p3:8.4f} {sp:8.2e}")


if __name__ == "__main__":
    main()
