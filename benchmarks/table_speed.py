"""Point evaluations per second of the force table (ForceTable.force and ForceTable.log_ratio).

Uses an existing table file (argument; default precomputed/afmfit_default_table.h5 if it
exists, else /tmp/tab1.h5), or builds a small one (--build-small, 11 x 25, level 0: about 10 s)
if none is found. Each case evaluates --n points (default 1e6) at once; the time is the best of
--repeat runs after one warm-up call (which builds the spline). Target: >= 1e6 points/s.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/table_speed.py

SI units for force (delta, r in m; E in Pa; t in N/m); log_ratio is dimensionless.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from afmfit.forcetable import load_table

TARGET = 1e6
DEFAULT = Path(__file__).resolve().parent.parent / "precomputed" / "afmfit_default_table.h5"
FALLBACK = Path("/tmp/tab1.h5")
#: (label, r [m], E [Pa], t [N/m], nu); tau = t / (r E*), E* = E / (1 - nu^2)
FORCE_SETS = (
    ("colloid 5 um, 1 kPa gel, t = 10 mN/m", 5e-6, 1e3, 0.010, 0.5),
    ("sharp 20 nm, 1 MPa, t = 30 mN/m", 20e-9, 1e6, 0.030, 0.5),
    ("1 um, 100 kPa, t = 50 mN/m, nu = 0.3", 1e-6, 1e5, 0.050, 0.3),
    ("1 um, 100 kPa, t = 0 (below tau_min: t = 0 + first order)", 1e-6, 1e5, 0.0, 0.5),
)


def best_time(fn, repeat: int) -> float:
    fn()                                    # warm-up: spline construction, caches
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("table", nargs="?", default=None, help="table file (HDF5)")
    ap.add_argument("--n", type=float, default=1e6, help="points per call")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="1e5 points, 2 repeats")
    ap.add_argument("--build-small", action="store_true",
                    help="build a small table (11 x 25, level-0 mesh) instead of loading one")
    args = ap.parse_args(argv)
    n = int(1e5 if args.quick else args.n)
    repeat = 2 if args.quick else args.repeat

    tmpdir = None
    if args.table:
        path = Path(args.table)
    elif not args.build_small and DEFAULT.exists():
        path = DEFAULT
    elif not args.build_small and FALLBACK.exists():
        path = FALLBACK
    else:
        from afmfit.forcetable.build import build_table

        tmpdir = tempfile.TemporaryDirectory()
        path = Path(tmpdir.name) / "small.h5"
        t0 = time.perf_counter()
        build_table(path, n_tau=11, n_delta=25, accuracy=3e-2, progress=False)
        print(f"built a small table in {time.perf_counter() - t0:.1f} s")
    tab = load_table(path)
    name, sl = next(iter(tab.slices.items()))
    print(f"table: {tab.describe()}")
    print(f"grid {tab.tau.size} tau x {tab.delta.size} delta; slices: {', '.join(tab.slices)}")
    contact = sl.contact
    nu_t = sl.nu
    print(f"{n:.0e} points per call, best of {repeat} after a warm-up; contact {contact}; "
          f"target >= {TARGET:.0e} points/s\n")

    rng = np.random.default_rng(0)
    rows = []

    # log_ratio: dimensionless inputs
    d = np.exp(rng.uniform(np.log(tab.delta[0]), np.log(tab.delta[-1]), n))
    t_vec = np.exp(rng.uniform(np.log(tab.tau[0]), np.log(tab.tau[-1]), n))
    for label, tau in (("log_ratio, scalar tau = 1", 1.0),
                       ("log_ratio, random tau per point (in the grid)", t_vec),
                       ("log_ratio, tau = 0 (first-order extension)", 0.0)):
        try:
            dt = best_time(lambda tau=tau: tab.log_ratio(d, tau, nu_t, contact), repeat)
            rows.append((label, n / dt, dt))
        except Exception as exc:  # noqa: BLE001 - report and go on
            rows.append((label, float("nan"), f"{type(exc).__name__}: {exc}"[:80]))

    # force: SI inputs, depths up to 0.5 r with ~1 % at delta <= 0 (F = 0)
    for label, r, E, t, nu in FORCE_SETS:
        delta = r * rng.uniform(-0.005, 0.5, n)
        try:
            dt = best_time(lambda delta=delta, r=r, E=E, t=t, nu=nu:
                           tab.force(delta, r, E, t, nu, contact), repeat)
            E_star = E / (1 - nu * nu)
            rows.append((f"force, {label} (tau = {t / (r * E_star):.3g})", n / dt, dt))
        except Exception as exc:  # noqa: BLE001 - report and go on (e.g. nu outside slices)
            rows.append((f"force, {label}", float("nan"), f"{type(exc).__name__}: {exc}"[:80]))

    # where the time goes in force(): the spline evaluation and the Sneddon prefactor
    r, E, t, nu = FORCE_SETS[0][1:]
    from afmfit import reference as ref

    spl = tab._spline(sl)
    lt, ld = np.full(n, np.log(1.0)), np.log(d)
    parts = [("  part: spline.ev alone (RectBivariateSpline, n points)",
              best_time(lambda: spl.ev(lt, ld), repeat)),
             ("  part: reference.sneddon_force alone",
              best_time(lambda: ref.sneddon_force(d * r, r, E), repeat))]
    for label, dt in parts:
        rows.append((label, n / dt, dt))

    w = max(len(r[0]) for r in rows)
    print(f"{'case':<{w}} {'points/s':>10} {'s/call':>8}  target")
    print("-" * (w + 28))
    for label, rate, dt in rows:
        if isinstance(dt, str):
            print(f"{label:<{w}} {'-':>10} {'-':>8}  n/a ({dt})")
            continue
        print(f"{label:<{w}} {rate:>10.3g} {dt:>8.3f}  {'PASS' if rate >= TARGET else 'FAIL'}")
    rates = [r[1] for r in rows if np.isfinite(r[1])]
    print(f"\nslowest {min(rates):.3g} points/s, fastest {max(rates):.3g} points/s: "
          f"{'PASS' if min(rates) >= TARGET else 'FAIL'} (target >= {TARGET:.0e} points/s)")
    fit_sized(tab, repeat)
    if tmpdir is not None:
        tmpdir.cleanup()


def fit_sized(tab, repeat: int, n_curve: int = 170, stack: int = 10) -> None:
    """force_grad at the size one fit evaluates (the contact part of the PDMS sample: 170
    points, one τ) against `stack` such curves in one call (τ per point, as the batched
    re-fits stack their problems): what one model call costs per curve, alone or stacked."""
    r, E, t = 50e-9, 1.3e5, 4e-3
    d = np.linspace(1e-3 * r, 0.3 * r, n_curve)
    rng = np.random.default_rng(1)
    scale = np.repeat(np.exp(rng.uniform(-0.5, 0.5, stack)), n_curve)  # E and t per curve
    ds = np.tile(d, stack)
    print(f"\nforce_grad (F, dF/ddelta, dF/dE, dF/dt) at fit sizes, best of {repeat} x 200 "
          "calls:")
    alone = best_time(lambda: [tab.force_grad(d, r, E, t, wrt=("E", "t")) for _ in range(200)],
                      repeat) / 200
    stacked = best_time(lambda: [tab.force_grad(ds, r, E * scale, t * scale ** 0.5,
                                                wrt=("E", "t")) for _ in range(200)],
                        repeat) / 200
    print(f"  one curve, {n_curve} points, one tau: {1e6 * alone:8.1f} us per call")
    print(f"  {stack} curves stacked, {stack * n_curve} points, tau per point: "
          f"{1e6 * stacked:8.1f} us per call = {1e6 * stacked / stack:.1f} us per curve "
          f"({alone * stack / stacked:.1f}x less per curve)")


if __name__ == "__main__":
    main()
