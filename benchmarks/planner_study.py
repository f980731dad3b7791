"""Measure the error models of the planner (afmfit.scene): the constants TRUNC_C0, TRUNC_CT,
MESH_C, AREA_C, FEM_FLOOR, and check the analytic shortcuts it takes.

Parts (select with --parts, default all):
  a  far-wall truncation: |F(D)/F(1e6) - 1| at delta/r = 0.05, 0.25, 0.5 for
     D in {100, 300, 1e3, 1e4}, tau in {0, 0.1, 1, 10, 100}; fit err ~ c0 (1 + ct tau) r / D
  b  mesh: max error vs Sneddon (t = 0) over the planner's MESH_LEVELS; fit err ~ c g^p
  c  area linearisation: exact vs linear surface, same mesh, nu = 0.5 and 0.3,
     tau in {0.1, 0.5, 2, 10}, against (tension share) x delta/r, share = 1 - F_sneddon/F
  d  first-order small-tau model reference.tension_first_order_force vs the FEM,
     tau in {1e-4, 1e-3, 1e-2}, delta/r in [0.01, 0.5]: residual and its share^2 scaling
  e  reference.membrane_halfspace_rel_error vs the actual error of
     reference.membrane_halfspace_force against the FEM, tau in {10, 100, 1000}, D = 1e4 tau

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/planner_study.py \
        --outdir benchmarks/results

Dimensionless throughout (r = 1, E* = 1, tau = t/(r E*), force in E* r^2). Frictionless contact.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time

import numpy as np

from afmfit import reference as ref
from afmfit.fem.solve import IndentationModel, SolverSettings
from afmfit.scene import MESH_LEVELS

OUT = {}          # part -> list of row dicts (CSV)
FEM_ERR_E = 1e-4  # FEM error of the drum at level 4 (benchmarks/accuracy_vs_time.py)
PASTE = {}        # constant -> (value, comment)


def settings(level: int, d_min: float, **kw) -> SolverSettings:
    """The planner's settings for a mesh level and shallowest depth d_min (units of r)."""
    g_s, g_b = MESH_LEVELS[level]
    base = dict(grading=g_s, bulk_grading=g_b, h_min=0.5 * g_s * math.sqrt(d_min), D=1e4)
    base.update(kw)
    return SolverSettings(**base)


def banner(text):
    print("\n" + "=" * 100 + "\n" + text + "\n" + "=" * 100, flush=True)


# ------------------------------------------------------------------------------------------
def part_a(level: int):
    banner(f"(a) far-wall truncation (mesh level {level}, linear surface, frictionless)")
    deltas = np.array([0.05, 0.25, 0.5])
    taus = (0.0, 0.1, 1.0, 10.0, 100.0)
    # D = 100 * 2^k: the graded mesh near the contact is then identical for every D, so the
    # force change is the truncation alone (other D would mix in mesh noise ~ the mesh error)
    Ds = (100.0, 400.0, 1600.0, 12800.0)
    D_ref, D_noise = 100.0 * 2**14, 100.0 * 2**15
    rows = []
    cs = {}
    for nu in (0.5, 0.3):
        F = {}
        for D in (*Ds, D_ref, D_noise):
            t0 = time.perf_counter()
            m = IndentationModel(settings(level, 0.05, nu=nu, D=D))
            for tau in taus:
                F[D, tau] = m.sweep(tau, deltas).force
        for tau in taus:  # Richardson for err ~ 1/D: the D -> inf force
            F["inf", tau] = 2 * F[D_noise, tau] - F[D_ref, tau]
            print(f"  nu = {nu}, D = {D:g}: {time.perf_counter() - t0:.1f} s", flush=True)
        print(f"\n  nu = {nu}: signed F(D)/F(inf) - 1 at delta/r = 0.05 / 0.25 / 0.5 "
              f"(F(inf) = 2 F({D_noise:g}) - F({D_ref:g})); c = max|err| * D/r")
        print(f"  {'tau':>6} {'D':>7} {'d=0.05':>11} {'d=0.25':>11} {'d=0.5':>11} {'c':>8}")
        for tau in taus:
            noise = np.abs(F[D_ref, tau] / F["inf", tau] - 1.0).max()
            for D in Ds:
                e = F[D, tau] / F["inf", tau] - 1.0
                c = float(np.abs(e).max() * D)
                rows.append(dict(nu=nu, tau=tau, D=D, err_005=e[0], err_025=e[1], err_05=e[2],
                                 c=c, trunc_at_Dref=noise))
                print(f"  {tau:>6g} {D:>7g} {e[0]:>11.3e} {e[1]:>11.3e} {e[2]:>11.3e} {c:>8.3f}")
            print(f"  {tau:>6g} {'D_ref':>7} |F({D_ref:g})/F(inf)-1| = {noise:.1e}")
            # c(tau): from the D where the error is well above the noise and the wall is far
            # from the elastocapillary length (D >= 10 (1 + tau)): the 1/D regime
            good = [r for r in rows if r["nu"] == nu and r["tau"] == tau
                    and r["D"] >= 10 * (1 + tau) and r["c"] / r["D"] > 3 * noise]
            cs[nu, tau] = max((r["c"] for r in good), default=float("nan"))
    # fit c(tau) = c0 (1 + ct tau), relative least squares, nu = 0.5 and 0.3 together
    tt, cc = [], []
    for (_, tau), c in cs.items():
        if np.isfinite(c):
            tt.append(tau)
            cc.append(c)
    tt, cc = np.array(tt), np.array(cc)
    A = np.column_stack([np.ones_like(tt), tt]) / cc[:, None]
    sol, *_ = np.linalg.lstsq(A, np.ones_like(cc), rcond=None)
    c0, c1 = sol
    ct = c1 / c0
    # envelope: smallest scale factor making c0 (1 + ct tau) >= every measured c
    k = float(np.max(cc / (c0 * (1 + ct * tt))))
    print("\n  c(tau) = max |err| D/r over D >= 10 (1 + tau) (1/D regime):")
    for (nu, tau), c in cs.items():
        print(f"    nu = {nu}, tau = {tau:>5g}: c = {c:.3f}   fit {c0 * (1 + ct * tau):.3f}")
    print(f"  least squares (relative): c0 = {c0:.3f}, ct = {ct:.3f}; envelope factor {k:.2f}")
    PASTE["TRUNC_C0"] = (round(float(c0 * max(k, 1.0)), 3),
                         f"fit {c0:.3f} x envelope factor {max(k, 1.0):.2f}")
    PASTE["TRUNC_CT"] = (round(float(ct), 3), "relative least squares over nu = 0.5, 0.3")
    OUT["a_truncation"] = rows
    return rows, cs, (c0 * max(k, 1.0), ct)


# ------------------------------------------------------------------------------------------
def part_b(levels, D: float):
    banner(f"(b) mesh: max |F/F_Sneddon - 1| over 50 depths delta/r in [0.001, 0.5], t = 0, "
           f"D = {D:g}; tau = 1 self-convergence against the finest level")
    deltas = np.geomspace(0.001, 0.5, 50)
    F_sn = ref.sneddon_force(deltas, 1.0, 1.0)
    rows = []
    f_tau1 = {}
    for nu in (0.5, 0.3):
        for lv in levels:
            t0 = time.perf_counter()
            m = IndentationModel(settings(lv, 0.001, nu=nu, D=D))
            e = np.abs(m.sweep(0.0, deltas).force / F_sn - 1.0)
            if nu == 0.5:
                f_tau1[lv] = m.sweep(1.0, deltas).force
            g_s, g_b = MESH_LEVELS[lv]
            rows.append(dict(nu=nu, level=lv, grading=g_s, bulk_grading=g_b,
                             err=float(e.max()), at=float(deltas[np.argmax(e)]),
                             err_shallow=float(e[deltas < 0.01].max()),
                             err_deep=float(e[deltas >= 0.01].max()),
                             time_s=time.perf_counter() - t0))
            r = rows[-1]
            print(f"  nu = {nu} level {lv} g = {g_s:<5g} g_b = {g_b:<4g} err = {r['err']:.3e} "
                  f"at d/r = {r['at']:.3g} (d<0.01: {r['err_shallow']:.2e}, d>=0.01: "
                  f"{r['err_deep']:.2e})  {r['time_s']:.1f} s", flush=True)
    # bulk grading check: does the bulk limit? (same surface grading, bulk halved)
    print("\n  bulk-grading check (nu = 0.5): same surface grading, bulk grading halved "
          "(not below g_s)")
    bulk_rows = []
    for lv in levels:
        g_s, g_b = MESH_LEVELS[lv]
        gb2 = max(g_s, 0.5 * g_b)
        if gb2 >= g_b or g_s < 0.07:
            continue
        m = IndentationModel(settings(lv, 0.001, nu=0.5, D=D, bulk_grading=gb2))
        e = float(np.abs(m.sweep(0.0, deltas).force / F_sn - 1.0).max())
        base = next(r["err"] for r in rows if r["nu"] == 0.5 and r["level"] == lv)
        bulk_rows.append(dict(level=lv, grading=g_s, bulk_grading=gb2, err=e, err_base=base))
        print(f"    level {lv}: g_b {g_b:g} -> {gb2:g}: err {base:.3e} -> {e:.3e} "
              f"(elements {m.surface.n_elements})", flush=True)
    # tau = 1 self-convergence
    fin = max(f_tau1)
    print(f"\n  tau = 1, nu = 0.5: max |F/F_level{fin} - 1| (self-convergence)")
    for lv in sorted(f_tau1):
        if lv != fin:
            e1 = float(np.abs(f_tau1[lv] / f_tau1[fin] - 1).max())
            print(f"    level {lv}: {e1:.3e}")
            next(r for r in rows if r["nu"] == 0.5 and r["level"] == lv)["err_tau1_self"] = e1
    # fits
    print()
    fit = {}
    for nu in (0.5, 0.3):
        rr = [r for r in rows if r["nu"] == nu]
        g = np.array([r["grading"] for r in rr])
        e = np.array([r["err"] for r in rr])
        p, lc = np.polyfit(np.log(g), np.log(e), 1)
        c2 = float(np.max(e / g ** 2))
        fit[nu] = (math.exp(lc), p, c2, float(e.min()))
        print(f"  nu = {nu}: err ~ {math.exp(lc):.3g} g^{p:.2f}; with p = 2 the envelope "
              f"max(err/g^2) = {c2:.3g}; finest-level error {e.min():.2e}")
    floor = max(fit[0.5][3], fit[0.3][3])
    # MESH_C for the planner's c g^2, as an envelope over the levels above the floor
    c2s = [r["err"] / r["grading"] ** 2 for r in rows if r["err"] > 2 * floor]
    mesh_c = max(c2s) if c2s else max(fit[0.5][2], fit[0.3][2])
    PASTE["MESH_C"] = (round(float(mesh_c), 4),
                       "envelope of err/g^2 over nu = 0.5, 0.3, levels with err > 2 FEM_FLOOR")
    PASTE["FEM_FLOOR"] = (float(f"{floor:.2g}"), "finest-level Sneddon error (both nu)")
    errs = tuple(float(f"{max(r['err'] for r in rows if r['level'] == lv):.2g}")
                 for lv in levels)
    PASTE["MESH_ERR (per level, optional)"] = (errs, "measured max error of each level, "
                                               "max over nu = 0.5, 0.3")
    OUT["b_mesh"] = rows
    OUT["b_bulk"] = bulk_rows
    return rows, fit


# ------------------------------------------------------------------------------------------
def part_c(level: int):
    banner(f"(c) area linearisation: F_exact/F_linear - 1 (same mesh, level {level}, D = 1e4)")
    deltas = np.geomspace(0.01, 0.5, 20)
    F_sn = ref.sneddon_force(deltas, 1.0, 1.0)
    taus = (0.1, 0.5, 2.0, 10.0)
    rows = []
    for nu in (0.5, 0.3):
        ml = IndentationModel(settings(level, 0.01, nu=nu, surface="linear"))
        me = IndentationModel(settings(level, 0.01, nu=nu, surface="exact"))
        for tau in taus:
            t0 = time.perf_counter()
            fl = ml.sweep(tau, deltas).force
            re = me.sweep(tau, deltas)
            fe = re.force
            diff = fe / fl - 1.0
            share = 1.0 - F_sn / fe
            x = share * deltas
            ratio = diff / x
            for i, d in enumerate(deltas):
                rows.append(dict(nu=nu, tau=tau, delta=d, diff=diff[i], share=share[i],
                                 share_x_delta=x[i], ratio=ratio[i],
                                 converged=bool(re.converged)))
            print(f"  nu = {nu} tau = {tau:>4g}: diff at d/r = 0.01/0.1/0.5: "
                  f"{diff[0]:+.2e} / {np.interp(0.1, deltas, diff):+.2e} / {diff[-1]:+.2e}; "
                  f"diff/(share d/r) in [{ratio.min():.3f}, {ratio.max():.3f}]; "
                  f"share {share.min():.2f}..{share.max():.2f}; "
                  f"{'converged' if re.converged else 'NOT converged'}; "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)
    ratio = np.array([r["ratio"] for r in rows])
    x = np.array([r["share_x_delta"] for r in rows])
    d = np.array([r["diff"] for r in rows])
    c_ls = float(np.sum(x * d) / np.sum(x * x))
    c_env = float(np.max(np.abs(ratio)))
    dl = np.array([r["delta"] for r in rows])
    s1 = np.minimum(ref.tension_share_first_order(dl, 1.0, np.array([r["tau"] for r in rows])),
                    1.0)
    c_plan = float(np.max(np.abs(d) / (s1 * dl)))
    c_cap = float(np.max(np.abs(d) / dl))
    print(f"  as the planner evaluates it (share = min(first-order bound, 1)): envelope "
          f"max|diff|/(share_1 delta/r) = {c_plan:.3f}; cap max|diff|/(delta/r) = {c_cap:.3f}")
    print(f"\n  sign: exact area {'stiffer' if np.all(d > 0) else 'softer / mixed'} than the "
          "linearised area")
    print(f"  fit diff ~ AREA_C share delta/r: least squares {c_ls:.3f}, envelope "
          f"max|ratio| = {c_env:.3f}")
    PASTE["AREA_C"] = (round(max(c_env, c_plan), 3),
                       f"envelope, FEM share {c_env:.3f} / first-order share {c_plan:.3f} "
                       f"(least squares {c_ls:.3f}, signed: exact area lowers F)")
    OUT["c_area"] = rows
    return rows, c_ls, c_env


# ------------------------------------------------------------------------------------------
def part_d(level: int):
    banner(f"(d) first-order small-tau model vs FEM (linear surface, nu = 0.5, level {level}, "
           "D = 1e4)")
    deltas = np.geomspace(0.01, 0.5, 25)
    m = IndentationModel(settings(level, 0.01))
    F0 = m.sweep(0.0, deltas).force
    c0 = ref.TENSION_C0
    rows = []
    for tau in (1e-4, 1e-3, 1e-2):
        Ft = m.sweep(tau, deltas).force
        s1 = ref.tension_share_first_order(deltas, 1.0, tau)
        s_fem = 1.0 - F0 / Ft
        e_full = ref.tension_first_order_force(deltas, 1.0, 1.0, tau) / Ft - 1.0
        e_t = (F0 + 2 * np.pi * c0 * tau * deltas) / Ft - 1.0
        for i, dd in enumerate(deltas):
            rows.append(dict(tau=tau, delta=dd, share_first_order=s1[i], share_fem=s_fem[i],
                             err_full=e_full[i], err_tension=e_t[i]))
        print(f"  tau = {tau:g}: share(first order) {s1.min():.2e}..{s1.max():.2e}, "
              f"share(FEM) {s_fem.min():.2e}..{s_fem.max():.2e}; "
              f"first-order share >= FEM share: {bool(np.all(s1 >= s_fem))}")
        print(f"      |tension_first_order_force/F_FEM - 1| max {np.abs(e_full).max():.2e} "
              f"(Hertz paraboloid vs sphere: -delta/10 at depth); tension part only "
              f"[(F_FEM(0) + 2 pi c0 t delta)/F_FEM - 1] max {np.abs(e_t).max():.2e}")
    s1 = np.array([r["share_first_order"] for r in rows])
    dd = np.array([r["delta"] for r in rows])
    et = np.array([r["err_tension"] for r in rows])
    # fit e_t = c2 s1^2 + c1 s1 delta (second order in tau + the sphere's correction)
    A = np.column_stack([s1 ** 2, s1 * dd])
    w = 1.0 / np.maximum(np.abs(et), 1e-7)
    (c2, c1), *_ = np.linalg.lstsq(A * w[:, None], et * w, rcond=None)
    resid = et - A @ np.array([c2, c1])
    print(f"\n  fit of the tension-part residual: e = {c2:.3f} share^2 + {c1:.3f} share "
          f"delta/r (max misfit {np.abs(resid).max():.1e})")
    (c2o,), *_ = np.linalg.lstsq((s1 ** 2)[:, None] * w[:, None], et * w, rcond=None)
    print(f"  share^2 alone: e = {c2o:.3f} share^2 (max misfit "
          f"{np.abs(et - c2o * s1 ** 2).max():.1e})")
    # scaling check at fixed depth: ratio of residuals for tau x10
    for dq in (0.01, 0.1, 0.5):
        i = int(np.argmin(np.abs(deltas - dq)))
        e3 = [et[j * deltas.size + i] for j in range(3)]
        print(f"  delta/r = {deltas[i]:.3g}: tension-part residual at tau = 1e-4/1e-3/1e-2: "
              f"{e3[0]:+.2e} / {e3[1]:+.2e} / {e3[2]:+.2e}  (x10 tau: x{e3[2] / e3[1]:.1f}; "
              "share^2 would give x100)")
    OUT["d_first_order"] = rows
    return rows, (c2, c1, c2o)


# ------------------------------------------------------------------------------------------
def part_e(level: int, nu: float = 0.5):
    banner(f"(e) membrane asymptote on a half-space vs FEM (exact surface, nu = {nu}, level "
           f"{level}, D = 1e4 tau)")
    deltas = np.geomspace(0.01, 0.5, 15)
    rows = []
    for tau in (10.0, 100.0, 1000.0):
        t0 = time.perf_counter()
        m = IndentationModel(settings(level, 0.01, nu=nu, surface="exact", D=1e4 * tau))
        res = m.sweep(tau, deltas)
        fm = ref.membrane_halfspace_force(deltas, 1.0, 1.0, tau)
        err = fm / res.force - 1.0
        est = ref.membrane_halfspace_rel_error(deltas, 1.0, 1.0, tau)
        for i, dd in enumerate(deltas):
            rows.append(dict(nu=nu, tau=tau, delta=dd, err_signed=err[i], estimate=est[i],
                             converged=bool(res.converged)))
        cons = bool(np.all(est >= np.abs(err)))
        cons_f = bool(np.all(est + FEM_ERR_E >= np.abs(err)))
        print(f"  tau = {tau:>5g}: actual (F_membrane/F_FEM - 1) {err.min():+.2e}..{err.max():+.2e}"
              f"; estimate {est.min():.2e}..{est.max():.2e}; estimate >= |actual| everywhere: "
              f"{cons} (allowing the FEM's own ~{FEM_ERR_E:.0e}: {cons_f}); "
              f"max |actual|/estimate {np.max(np.abs(err) / est):.2f}; "
              f"{'converged' if res.converged else 'NOT converged'}; "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        for dq in (0.01, 0.1, 0.5):
            i = int(np.argmin(np.abs(deltas - dq)))
            print(f"      delta/r = {deltas[i]:.3g}: actual {err[i]:+.3e}, estimate {est[i]:.3e}")
    OUT["e_membrane"] = rows
    return rows


# ------------------------------------------------------------------------------------------
def plot(path, res):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(2, 3, figsize=(15, 9))
    if "a" in res:
        rows, cs, (c0, ct) = res["a"]
        ax = axs[0, 0]
        for nu, mk in ((0.5, "o"), (0.3, "s")):
            for tau in sorted({r["tau"] for r in rows}):
                rr = [r for r in rows if r["nu"] == nu and r["tau"] == tau]
                ax.loglog([r["D"] for r in rr],
                          [max(abs(r["err_005"]), abs(r["err_025"]), abs(r["err_05"]))
                           for r in rr], mk + "-", ms=4, label=f"nu={nu}, tau={tau:g}")
        ax.set_xlabel("D / r")
        ax.set_ylabel("max |F(D)/F(inf) - 1|")
        ax.set_title(f"(a) truncation; fit c0 = {c0:.2f}, ct = {ct:.2f}")
        ax.legend(fontsize=6, ncol=2)
    if "b" in res:
        rows, fit = res["b"]
        ax = axs[0, 1]
        for nu, mk in ((0.5, "o"), (0.3, "s")):
            rr = [r for r in rows if r["nu"] == nu]
            g = np.array([r["grading"] for r in rr])
            ax.loglog(g, [r["err"] for r in rr], mk + "-", label=f"nu = {nu}")
            c, p, _, _ = fit[nu]
            ax.loglog(g, c * g ** p, "k:", lw=0.8)
        rr = [r for r in rows if "err_tau1_self" in r]
        if rr:
            ax.loglog([r["grading"] for r in rr], [r["err_tau1_self"] for r in rr], "^--",
                      label="tau = 1 vs finest (nu = 0.5)")
        ax.set_xlabel("surface grading g")
        ax.set_ylabel("max relative error vs Sneddon")
        ax.set_title("(b) mesh levels")
        ax.legend(fontsize=8)
    if "c" in res:
        rows, c_ls, c_env = res["c"]
        ax = axs[0, 2]
        for nu, mk in ((0.5, "o"), (0.3, "s")):
            for tau in sorted({r["tau"] for r in rows}):
                rr = [r for r in rows if r["nu"] == nu and r["tau"] == tau]
                ax.loglog([r["share_x_delta"] for r in rr], [abs(r["diff"]) for r in rr],
                          mk, ms=3, label=f"nu={nu}, tau={tau:g}")
        xx = np.geomspace(1e-3, 0.5, 10)
        ax.loglog(xx, c_env * xx, "k--", lw=0.8, label=f"{c_env:.3f} x")
        ax.set_xlabel("share x delta / r")
        ax.set_ylabel("|F_exact / F_linear - 1|")
        ax.set_title("(c) area linearisation")
        ax.legend(fontsize=6, ncol=2)
    if "d" in res:
        rows, (c2, c1, c2o) = res["d"]
        ax = axs[1, 0]
        for tau in sorted({r["tau"] for r in rows}):
            rr = [r for r in rows if r["tau"] == tau]
            ax.loglog([r["share_first_order"] for r in rr], [abs(r["err_tension"]) for r in rr],
                      "o", ms=3, label=f"tau = {tau:g} (tension part)")
            ax.loglog([r["share_first_order"] for r in rr], [abs(r["err_full"]) for r in rr],
                      "x", ms=3, label=f"tau = {tau:g} (full, Hertz)")
        xx = np.geomspace(1e-3, 0.3, 10)
        ax.loglog(xx, abs(c2o) * xx ** 2, "k--", lw=0.8, label=f"{abs(c2o):.2f} share^2")
        ax.set_xlabel("first-order share (6/pi) tau sqrt(r/delta)")
        ax.set_ylabel("|residual|")
        ax.set_title("(d) first-order tension model")
        ax.legend(fontsize=6)
    if "e" in res:
        rows = res["e"]
        ax = axs[1, 1]
        for tau in sorted({r["tau"] for r in rows}):
            rr = [r for r in rows if r["tau"] == tau]
            (ln,) = ax.loglog([r["delta"] for r in rr], [abs(r["err_signed"]) for r in rr], "o-",
                              ms=3, label=f"tau = {tau:g}: |actual|")
            ax.loglog([r["delta"] for r in rr], [r["estimate"] for r in rr], "--",
                      color=ln.get_color(), label=f"tau = {tau:g}: estimate")
        ax.set_xlabel("delta / r")
        ax.set_ylabel("relative error of membrane_halfspace_force")
        ax.set_title("(e) membrane asymptote")
        ax.legend(fontsize=6)
    axs[1, 2].axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="abcde")
    ap.add_argument("--outdir", default=None, help="write planner_study_*.csv and .png here")
    ap.add_argument("--trunc-level", type=int, default=3)
    ap.add_argument("--mesh-levels", default=",".join(str(i) for i in range(len(MESH_LEVELS))))
    ap.add_argument("--mesh-D", type=float, default=1e4 * 2**7)
    ap.add_argument("--area-level", type=int, default=3)
    ap.add_argument("--fo-level", type=int, default=4)
    ap.add_argument("--membrane-level", type=int, default=4)
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    print(f"solver settings, e.g. level 3 at delta_min = 0.01 (working tree at run time): "
          f"{settings(3, 0.01).as_dict()}")
    res = {}
    if "a" in args.parts:
        res["a"] = part_a(args.trunc_level)
    if "b" in args.parts:
        res["b"] = part_b([int(s) for s in args.mesh_levels.split(",")], args.mesh_D)
    if "c" in args.parts:
        res["c"] = part_c(args.area_level)
    if "d" in args.parts:
        res["d"] = part_d(args.fo_level)
    if "e" in args.parts:
        res["e"] = part_e(args.membrane_level)

    banner("constants for afmfit/scene.py (measured above)")
    print("# Measured error models (benchmarks/planner_study.py)")
    for k, (v, why) in PASTE.items():
        print(f"{k} = {v!r}    # {why}")
    print(f"\ntotal {time.perf_counter() - t_start:.0f} s")
    if args.outdir:
        os.makedirs(args.outdir, exist_ok=True)
        for name, rows in OUT.items():
            if rows:
                p = os.path.join(args.outdir, f"planner_study_{name}.csv")
                keys = list(dict.fromkeys(k for r in rows for k in r))
                with open(p, "w", newline="") as fh:
                    w = csv.DictWriter(fh, fieldnames=keys)
                    w.writeheader()
                    w.writerows(rows)
                print(f"wrote {p}")
        plot(os.path.join(args.outdir, "planner_study.png"), res)


if __name__ == "__main__":
    main()
