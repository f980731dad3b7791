"""Shared synthetic force curves for the tests: model forces, noise, curve files, a toy table.

Helpers (import them: ``from conftest import in_contact``):

- :func:`sphere_model` — F(δ) of a rigid sphere at t = 0 (Hertz or Sneddon), SI units;
- :func:`in_contact` — a model's force at indentations δ, zero where δ <= 0;
- :func:`with_noise` — seeded Gaussian force noise;
- :func:`approach_curve` — (tip position z, force F) of a model with its contact at z_c;
- :func:`write_synthetic_csv` — a raw curve from :func:`afmfit.synthetic.synth_curve`
  written as a CSV file that ``load_curves`` reads.

Fixture: ``toy_table``, an in-memory ForceTable from the first-order tension expansion
(not accurate, but a valid table: for tests that need the interface, not the FEM).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import pytest

from afmfit import reference, synthetic


def sphere_model(law: str, r: float, E_star: float) -> Callable:
    """F(δ) in N of a rigid sphere of radius `r` (m) on a half-space of reduced modulus
    `E_star` (Pa), no tension: `law` ``"hertz"`` (paraboloid) or ``"sneddon"`` (sphere)."""
    force = {"hertz": reference.hertz_force, "sneddon": reference.sneddon_force}[law]

    def model(delta):
        return force(delta, r, E_star)

    model.__name__ = law
    return model


def in_contact(model: Callable, delta, **params) -> np.ndarray:
    """``model(δ, **params)`` where δ > 0, 0 elsewhere (out of contact the model is
    evaluated at 1e-12 m, so that it need not accept δ <= 0)."""
    delta = np.asarray(delta, dtype=float)
    touching = delta > 0
    return np.where(touching, model(np.where(touching, delta, 1e-12), **params), 0.0)


def with_noise(force, sigma: float, seed: int) -> np.ndarray:
    """`force` plus Gaussian noise of standard deviation `sigma` (N), seeded; unchanged
    when `sigma` is 0."""
    force = np.asarray(force, dtype=float)
    if not sigma:
        return force
    return force + np.random.default_rng(seed).normal(0.0, sigma, force.size)


def approach_curve(model: Callable, z, z_contact: float, *, sigma: float = 0.0,
                   seed: int = 0, **params) -> tuple[np.ndarray, np.ndarray]:
    """(z, F): the force of `model` at tip positions `z` (m), indentation δ = z_c − z,
    with seeded Gaussian noise `sigma` (N)."""
    z = np.asarray(z, dtype=float)
    return z, with_noise(in_contact(model, z_contact - z, **params), sigma, seed)


def write_synthetic_csv(path, model: Callable, meta: Mapping | None = None,
                        **synth_kwargs) -> Path:
    """Write ``synth_curve(model, **synth_kwargs)`` (cantilever equilibrium, noise, baseline)
    to `path` with the ``# key: value`` header lines `meta`; returns the path."""
    df = synthetic.synth_curve(model, **synth_kwargs)
    return synthetic.write_curve_csv(df, path, dict(meta or {}))


#: sample_curves/pdms_sharp_tip.csv's scene (sample_curves/make_samples.py; the one of
#: benchmarks/fit_speed.py): r [m], E [Pa], nu, k [N/m], noise [N], points, deepest δ/r
PDMS = {"r": 50e-9, "E": 130e3, "nu": 0.5, "k": 0.1, "noise": 3e-12, "n": 400, "dmax": 0.3}


def pdms_scene(tau: float):
    """(F(δ) [N], t [N/m]) of the PDMS scene at `tau`: the shipped table's force, extended
    beyond its deepest δ/r as δ^1.5 (the cantilever solver brackets beyond the depth)."""
    from afmfit.forcetable import load_table

    tab = load_table()
    r, E, nu = PDMS["r"], PDMS["E"], PDMS["nu"]
    t = tau * r * float(reference.reduced_modulus(E, nu))
    dm = float(tab.delta[-1]) * r

    def model(d):
        f = tab.force(np.minimum(d, dm), r, E, t, nu)
        return np.where(d > dm, f * (np.maximum(d, dm) / dm) ** 1.5, f)

    return model, t


def pdms_curve(model, seed, noise_N=PDMS["noise"], retract=True):
    """One curve of the PDMS scene (a synth_curve DataFrame; header metadata in attrs)."""
    r = PDMS["r"]
    return synthetic.synth_curve(model, k=PDMS["k"], contact_m=2 * r,
                                 approach_range_m=1.5 * PDMS["dmax"] * r,
                                 delta_max_m=PDMS["dmax"] * r, n_points=PDMS["n"],
                                 noise_N=noise_N, offset_N=5 * PDMS["noise"], seed=seed,
                                 retract=retract)


def write_pdms_csv(df, path) -> str:
    synthetic.write_curve_csv(df, path, {"tip radius": PDMS["r"], "poisson ratio": PDMS["nu"]})
    return str(path)


def make_toy_table():
    """A ForceTable on τ in [1e-4, 10], δ/r in [1e-3, 0.5] whose F/F_Sneddon is the
    first-order tension expansion (ν = 0.5, frictionless)."""
    from afmfit.forcetable import ForceTable, TableSlice, content_hash

    tau = np.geomspace(1e-4, 10.0, 16)
    delta = np.geomspace(1e-3, 0.5, 24)
    T, D = np.meshgrid(tau, delta, indexing="ij")
    lr = np.log1p(reference.tension_share_first_order(D, 1.0, T))
    name = "nu=0.5,frictionless"
    attrs = {"content_hash": content_hash(tau, delta, {name: lr}), "accuracy": 1e-3}
    sl = TableSlice(nu=0.5, contact="frictionless", log_ratio=lr,
                    attrs={"nu_independent": True})
    return ForceTable("toy-first-order-table", tau, delta, {name: sl}, attrs)


@pytest.fixture(scope="session")
def toy_table():
    """:func:`make_toy_table`, built once per session."""
    return make_toy_table()
