"""Write the simulated sample curves of sample_curves/ (known truth in each file's header).

    python sample_curves/make_samples.py [--table PATH]

Each curve is a raw force-distance sweep (``height (m)``, ``force (N)``, ``segment``) made by
:func:`afmfit.synthetic.synth_curve` with the force table (surface tension included) as the
force model, seeded, so the files are reproducible. The true parameters are written as
``# true ...`` header lines and listed in README.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from afmfit import reference, synthetic
from afmfit.forcetable import load_table

HERE = Path(__file__).resolve().parent

#: name: (r m, E Pa, tau, k N/m, noise N, delta_max/r, tilt N/m, points, note)
SAMPLES = {
    "pdms_sharp_tip.csv": (50e-9, 0.13e6, 0.5, 0.1, 3e-12, 0.3, 0.0, 400,
                           "sharp tip on PDMS, tau = 0.5 (the seed's AFM case)"),
    "colloid_cell.csv": (5e-6, 1e3, 0.015, 0.01, 20e-12, 0.2, 0.0, 400,
                         "colloidal probe on a cell-like material, tau small"),
    "soft_gel.csv": (2e-6, 500.0, 20.0, 0.01, 20e-12, 0.3, 0.0, 400,
                     "soft gel, tension-dominated (tau = 20)"),
    "noisy.csv": (1e-6, 5e3, 1.0, 0.2, 150e-12, 0.25, 0.0, 400,
                  "noisy curve (noise ~ 5 % of the maximum force), tau = 1"),
    "tilted_baseline.csv": (2e-6, 10e3, 0.375, 0.05, 30e-12, 0.25, 1e-3, 400,
                            "tilted baseline (1 nN per um of height), tau = 0.375"),
}
NU = 0.5


def make(table=None, outdir: Path = HERE) -> dict[str, dict]:
    tab = load_table(table)
    truth = {}
    for i, (name, (r, E, tau, k, noise, dmax, tilt, n, note)) in enumerate(SAMPLES.items()):
        t = tau * r * float(reference.reduced_modulus(E, NU))

        def model(d, r=r, E=E, t=t):
            # beyond the table's depth (only probed by the equilibrium solver's bracket,
            # never at a sampled point) continue as a monotone power law
            d = np.asarray(d, dtype=float)
            dm = float(tab.delta[-1]) * r
            f = tab.force(np.minimum(d, dm), r, E, t, NU)
            return np.where(d > dm, f * (np.maximum(d, dm) / dm) ** 1.5, f)

        df = synthetic.synth_curve(model, k=k, contact_m=2 * r, approach_range_m=1.5 * dmax * r,
                                   delta_max_m=dmax * r, n_points=n, noise_N=noise,
                                   tilt_N_per_m=tilt, offset_N=5 * noise, seed=100 + i)
        synthetic.write_curve_csv(df, outdir / name, {
            "tip radius": r, "poisson ratio": NU, "true E": (E, "Pa"),
            "true t": (t, "N/m"), "true tau": tau, "note": note,
            "made by": "sample_curves/make_samples.py"})
        truth[name] = dict(r=r, E=E, t=t, tau=tau, k=k, noise=noise, delta_max=dmax * r,
                           tilt=tilt, note=note)
    return truth


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--table", default=None, help="force table (default: the shipped one)")
    args = ap.parse_args()
    for name, tr in make(args.table).items():
        print(f"{name}: r = {tr['r']:.4g} m, E = {tr['E']:.4g} Pa, t = {tr['t']:.4g} N/m, "
              f"tau = {tr['tau']:g}, k = {tr['k']:g} N/m, noise = {tr['noise']:.3g} N, "
              f"delta_max = {tr['delta_max']:.3g} m, tilt = {tr['tilt']:g} N/m")
