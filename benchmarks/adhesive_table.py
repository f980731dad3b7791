"""Interpolation error of the force table's adhesive group against direct FEM solves.

The adhesive group (afmfit.forcetable.adhesive) stores K, K' = dK/da, delta_1 and F_1 per tau
of [0, *table tau] on n_a log-spaced contact radii a/r, and reads them back by a bicubic
spline in (ln(tau + tau_1), ln a). This script builds the frictionless group's mesh with the
shipped table's solver settings (or a planner level, --level), computes the rows exactly as
`build-table` does (afmfit.forcetable.adhesive_build.row), and for each n_a in --n-a measures,
against `AdhesiveContact` of the same model (the direct FEM, the reference here: the
interpolation error only; the solver's own error is benchmarks/adhesion_accuracy.py's):

- per quantity K, K', delta_1, F_1: max |table/direct - 1| over off-grid tau (every
  geometric midpoint of the tau grid, and tau_1/2, tau_1/5 between 0 and the first tau) x
  off-grid a (midpoints of the a grid), and separately on the grid taus (a-interpolation
  only);
- the adhesive curves: for w giving force-control pull-off radii near 0.03, 0.1 and 0.3 r at
  that tau (JKR + liquid-like estimate, afmfit.forcetable.adhesive_build.pull_off_pairs),
  F(a) and delta(a) for a up to 2.5x the pull-off radius, max error over |F_pull-off| and over
  |delta| at the pull-off scale (max |delta_direct| there), and the pull-off force under
  force and displacement control (relative);
- the bytes of the group in float64 (4 quantities + axes).

With --shipped it also evaluates the shipped table's adhesive group (load_adhesive) the same
way (its own n_a) and prints its recorded attributes.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/adhesive_table.py \
        --shipped > benchmarks/results/adhesive_table.txt

Dimensionless: r = 1, E* = 1, tau = t/(r E*), w in E* r. Wall times are of a shared machine.
"""

from __future__ import annotations

import argparse
import json
import time

import h5py
import numpy as np

from afmfit.fem.adhesion import AdhesiveContact
from afmfit.fem.solve import IndentationModel, SolverSettings
from afmfit.forcetable import default_table_path, load_table, slice_name
from afmfit.forcetable.adhesive import QUANTITIES, AdhesiveCurves, load_adhesive
from afmfit.forcetable.adhesive_build import A_MAX, pull_off_pairs, row
from afmfit.forcetable.build import group_settings
from afmfit.scene import MESH_LEVELS

NAME = slice_name(0.5, "frictionless")
A_TARGETS = (0.03, 0.1, 0.3)


def shipped_settings() -> dict:
    with h5py.File(default_table_path()) as f:
        return json.loads(f["slices"][NAME].attrs["settings"])["solver"]


def mids(x):
    lx = np.log(x)
    return np.exp(0.5 * (lx[1:] + lx[:-1]))


def errors(curves: AdhesiveCurves, contacts: dict, taus_off, taus_on) -> dict:
    """Max relative errors of the table `curves` against the direct contacts {tau: ac}."""
    a_mid = mids(curves.a)
    out = {f"{q}_{where}": 0.0 for q in QUANTITIES for where in ("off", "on")}
    out.update(curve_F=0.0, curve_delta=0.0, po_force=0.0, po_disp=0.0)
    for where, taus in (("off", taus_off), ("on", taus_on)):
        for tau in taus:
            ac = contacts[tau]
            direct = dict(zip(QUANTITIES, (ac.K(a_mid), ac.dK(a_mid), ac.delta1(a_mid),
                                           ac.force1(a_mid)), strict=True))
            tab = curves.contact(tau, a_mid)
            for q in QUANTITIES:
                e = float(np.abs(tab[q] / direct[q] - 1).max())
                out[f"{q}_{where}"] = max(out[f"{q}_{where}"], e)
            if where == "on":
                continue
            for w in pull_off_pairs(tau, A_TARGETS):
                try:
                    Fd, _, a_po = ac.pull_off(w, "force")
                    Fdd = ac.pull_off(w, "displacement")[0]
                except ValueError:
                    continue
                Ft = curves.pull_off(tau, w, "force")[0]
                Ftd = curves.pull_off(tau, w, "displacement")[0]
                out["po_force"] = max(out["po_force"], abs(Ft / Fd - 1))
                out["po_disp"] = max(out["po_disp"], abs(Ftd / Fdd - 1))
                a = np.geomspace(curves.a[0], min(curves.a[-1], 2.5 * a_po), 200)
                d_t, F_t = curves.curve(tau, a, w)
                d_d, F_d = ac.curve(a, w)
                out["curve_F"] = max(out["curve_F"], float(np.abs(F_t - F_d).max() / abs(Fd)))
                out["curve_delta"] = max(out["curve_delta"],
                                         float(np.abs(d_t - d_d).max() / np.abs(d_d).max()))
    return out


def limits(curves: AdhesiveCurves) -> None:
    """The table against the analytic limits (no FEM): JKR at tau = 0, liquid-like at large tau."""
    from afmfit import reference as ref
    from afmfit import reference_adhesion as refa

    a = np.geomspace(*curves.a_range(), 301)
    c = curves.contact(0.0, a)
    print("# tau = 0 vs the exact sphere (w = 0 functions), all a: "
          + ", ".join(f"{q} {np.abs(c[q] / v - 1).max():.1e}" for q, v in (
              ("K", 2 * a), ("dK_da", 2.0), ("delta1", ref.sneddon_delta(a, 1.0)),
              ("F1", ref.sneddon_force_from_a(a, 1.0, 1.0)))))
    w = 2e-4
    a = np.geomspace(curves.a[0], 0.1, 200)
    d, F = curves.curve(0.0, a, w)
    Fr, dr = refa.jkr_sphere_force_from_a(a, 1, 1, w), refa.jkr_sphere_delta_from_a(a, 1, 1, w)
    po = [curves.pull_off(0.0, w, k)[0] / refa.jkr_sphere_pull_off(1, 1, w, k)[0] - 1
          for k in ("force", "displacement")]
    eF = np.abs(F - Fr).max() / np.abs(Fr).max()
    ed = np.abs(d - dr).max() / np.abs(dr).max()
    print(f"# tau = 0, w = {w:g}, a <= 0.1 vs exact-sphere JKR: F {eF:.1e}, delta {ed:.1e}, "
          "pull-off force control "
          f"{po[0]:+.1e}, displacement control {po[1]:+.1e}")
    for tau in (30.0, 300.0):
        w = 2 * tau * 0.06**2
        a = np.geomspace(curves.a[0], 0.1, 200)
        F = curves.curve(tau, a, w)[1]
        Fl = refa.liquid_adhesion_force_from_a(a, 1, tau, w, sphere=True)
        P = curves.pull_off(tau, w)[0]
        Pl = refa.liquid_adhesion_force_from_a(np.geomspace(0.02, 0.2, 200001), 1, tau, w,
                                               sphere=True).min()
        print(f"# tau = {tau:g}, w = {w:.3g} vs the liquid-like limit (sphere slope), a <= 0.1: "
              f"F {np.abs(F - Fl).max() / np.abs(Fl).max():.1e}, pull-off {P / Pl - 1:+.1e} "
              f"(vs -pi w r {P / refa.liquid_pull_off_force(1, w) - 1:+.1e})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--level", type=int, default=None,
                    help="planner mesh level instead of the shipped table's settings")
    ap.add_argument("--n-a", type=int, nargs="+", default=[40, 80, 160, 320])
    ap.add_argument("--shipped", action="store_true")
    args = ap.parse_args(argv)

    tab = load_table()
    grid_tau = np.concatenate([[0.0], tab.tau])
    if args.level is None:
        settings, label = shipped_settings(), "the shipped table's frictionless settings"
    else:
        settings, _ = group_settings(0.5, "frictionless", float(tab.tau[-1]), 1e-3, 1e-3)
        settings.update(grading=MESH_LEVELS[args.level][0],
                        bulk_grading=MESH_LEVELS[args.level][1])
        label = f"planner level {args.level}"
    t0 = time.perf_counter()
    model = IndentationModel(SolverSettings(**settings))
    t_model = time.perf_counter() - t0
    taus_off = [0.2 * tab.tau[0], 0.5 * tab.tau[0], *mids(tab.tau)]
    contacts, t_rows = {}, 0.0
    for tau in [*grid_tau, *taus_off]:
        t1 = time.perf_counter()
        contacts[float(tau)] = AdhesiveContact.from_model(model, float(tau), a_max=A_MAX)
        if tau in grid_tau:
            t_rows += time.perf_counter() - t1
    lo = max(ac.a_range[0] for ac in contacts.values()) * 1.01
    hi = min(ac.a_range[1] for ac in contacts.values()) / 1.01
    print(f"# adhesive group vs direct AdhesiveContact ({label}: grading "
          f"{settings['grading']}, h_min {settings['h_min']:.3g}, D {settings['D']:.3g})")
    print(f"# model {t_model:.1f} s; {grid_tau.size} rows (tau = 0 and the table's "
          f"{tab.tau.size}) {t_rows:.1f} s of AdhesiveContact; a/r in [{lo:.4g}, {hi:.4g}]")
    print(f"# off-grid: {len(taus_off)} taus (geometric midpoints, tau_1/5, tau_1/2) x the a "
          "midpoints; on: the grid taus x the a midpoints")
    print(f"# curves: w for pull-off radii {A_TARGETS} r; F over |F_pull-off|, delta over "
          "max |delta| for a <= 2.5 a_pull-off")
    cols = [f"{q}_{w}" for w in ("off", "on") for q in QUANTITIES]
    cols += ["curve_F", "curve_delta", "po_force", "po_disp"]
    print(f"{'n_a':>5} {'kB':>6} " + " ".join(f"{c:>12}" for c in cols))
    for n_a in args.n_a:
        a = np.geomspace(lo, hi, n_a)
        rows = np.array([np.array([contacts[float(t)].K(a), contacts[float(t)].dK(a),
                                   contacts[float(t)].delta1(a), contacts[float(t)].force1(a)])
                         for t in grid_tau])
        # the build's own row function gives the same numbers
        assert np.array_equal(rows[3], row(model, float(grid_tau[3]), a))
        arrays = {q: rows[:, k, :] for k, q in enumerate(QUANTITIES)}
        curves = AdhesiveCurves(grid_tau, a, arrays)
        e = errors(curves, contacts, taus_off, [float(t) for t in grid_tau])
        kb = (4 * grid_tau.size * n_a + grid_tau.size + n_a) * 8 / 1024
        print(f"{n_a:5d} {kb:6.0f} " + " ".join(f"{e[c]:12.2e}" for c in cols))
    if args.shipped:
        try:
            curves = load_adhesive()
        except Exception as exc:  # noqa: BLE001 - a table without the group: say so
            print(f"# shipped table: {exc}")
            return
        e = errors(curves, contacts, taus_off, [float(t) for t in grid_tau])
        print(f"shipped n_a = {curves.a.size} (a/r in [{curves.a[0]:.4g}, {curves.a[-1]:.4g}]):"
              f"\n      " + " ".join(f"{e[c]:12.2e}" for c in cols))
        limits(curves)
        print("# shipped attributes: check_max_error "
              f"{curves.attrs['check_max_error']:.2e}, jkr_edge_error "
              f"{curves.attrs['jkr_edge_error']:.2e}; checks {curves.attrs['checks']}")


if __name__ == "__main__":
    main()
