"""Noise correlated from point to point (every real curve's baseline: lag-1 autocorrelation
0.38–0.98 in tests/data): the covariance of a fit is the prewhitened long-run one
(:func:`afmfit.fitting.intervals.sandwich_covariance`), and t's likelihood ratio carries t's
variance inflation. benchmarks/correlated_noise.py runs the same on 200 curves per rho."""

import numpy as np
import pytest
from conftest import PDMS, pdms_curve, pdms_scene, write_pdms_csv

from afmfit import batch
from afmfit.fitting import intervals

R, E, TAU = PDMS["r"], PDMS["E"], 0.5


def _ar1(rng, m: int, rho: float) -> np.ndarray:
    e = rng.standard_normal(m)
    x = np.empty(m)
    x[0] = e[0]
    for j in range(1, m):
        x[j] = rho * x[j - 1] + np.sqrt(1.0 - rho * rho) * e[j]
    return x


def _curves(tmp_path, rho: float, n: int, seed0: int):
    """n curves of the PDMS scene with AR(1) force noise; (paths, t)."""
    model, t = pdms_scene(TAU)
    paths = []
    for i in range(n):
        df = pdms_curve(model, seed0 + i, noise_N=0.0, retract=False)
        df["force (N)"] = df["force (N)"] + PDMS["noise"] * _ar1(
            np.random.default_rng(seed0 + 1000 + i), len(df), rho)
        paths.append(write_pdms_csv(df, tmp_path / f"rho{rho:g}_{i:03d}.csv"))
    return paths, t


def test_intervals_hold_the_truth_under_correlated_noise(tmp_path):
    """AR(1) noise, rho = 0.9, 40 curves, E fitted with r and t given: with independent
    points assumed the interval held the true E of 30.5 % of 200 such curves (E scattered
    5.6 times its reported standard error); now of >= 80 % here (85.5 % of 200), and E's
    variance inflation is about (1 + rho)/(1 − rho) = 19, as AR(1) noise on a smooth
    Jacobian gives (median within 10–30: the lag-1 estimate from 400 points is ~0.88); the
    power law's standard errors are the sandwich's as well (fits._robust_errors)."""
    paths, t = _curves(tmp_path, 0.9, 40, seed0=300)
    rows = batch.fit_paths(paths, r=R, t=t, progress=False, sensitivity=False)
    assert all(r["error"] is None for r in rows)
    hits = sum(r["interval_E_Pa"][0] <= E <= r["interval_E_Pa"][1] for r in rows)
    infl = np.median([r["variance_inflation"]["E"] for r in rows])
    assert hits >= 32 and 10 < infl < 30, (hits, infl)
    # the power law's b too: its scatter over the curves was 2.63 times its reported
    # standard error (benchmarks/correlated_noise.py, 200 curves; 0.61 with white noise,
    # where a δ^b misfits the table's force more than the noise moves it); now 0.56
    b = np.array([r["b"] for r in rows])
    ratio = b.std() / np.median([r["se_b"] for r in rows])
    assert ratio < 1.2, ratio


def test_white_noise_keeps_the_heteroscedastic_covariance():
    """Residuals whose lag-1 autocorrelation lies within white noise's 95 % band (2/sqrt(n))
    get the HC1 covariance as before, bitwise; above it, the prewhitened one, continuous in
    the Jacobian and residuals it is given (no lag count from the data enters at rho -> 0)."""
    rng = np.random.default_rng(5)
    n = 400
    J = np.column_stack([np.linspace(0, 1, n) ** 1.5, np.ones(n)])
    r = rng.standard_normal(n)
    assert abs(intervals.lag1(r)) < 2 / np.sqrt(n)
    cov, _, infl = intervals.sandwich_covariance(J, r, n, n - 2)
    pinv = np.linalg.pinv(J.T @ J)
    hc1 = pinv @ ((J * (r * r)[:, None]).T @ J) @ pinv * (n / (n - 2))
    np.testing.assert_allclose(cov, hc1, rtol=1e-12)
    assert np.all(np.abs(infl - 1) < 0.3)
    # strongly correlated residuals: the variance grows about as (1 + rho)/(1 − rho)
    x = _ar1(rng, n, 0.8)
    cov_c, _, infl_c = intervals.sandwich_covariance(J, x, n, n - 2)
    assert 4 < infl_c[0] < 18 and np.all(np.diag(cov_c) > 0)


@pytest.mark.parametrize("rho", [0.5])
def test_t_is_tested_against_its_inflated_variance(tmp_path, rho):
    """r only under AR(1) noise: the row records t's variance inflation in its likelihood
    ratio (the threshold's σ² times it), > 1 for correlated noise."""
    paths, _ = _curves(tmp_path, rho, 3, seed0=900)
    rows = batch.fit_paths(paths, r=R, progress=False, sensitivity=False)
    for row in rows:
        assert row["error"] is None
        assert row["tension_lr"]["variance_inflation"] > 1.5


def test_the_power_law_carries_the_contact_points_error(tmp_path):
    """r only (E and t found, the contact fitted with them), white noise, 40 curves: the power
    law holds the contact at the fit's, so its b moved with the contact point's scatter,
    which its error left out: b scattered 1.58 times its reported standard error over 200
    curves (benchmarks/correlated_noise.py). With the contact's error propagated
    (fits._with_contact_error) it is below 1.1 (0.78 over those 200)."""
    paths, _ = _curves(tmp_path, 0.0, 40, seed0=500)
    rows = batch.fit_paths(paths, r=R, progress=False, sensitivity=False)
    assert all(r["error"] is None for r in rows)
    b = np.array([r["b"] for r in rows])
    ratio = b.std() / np.median([r["se_b"] for r in rows])
    assert ratio < 1.1, ratio
