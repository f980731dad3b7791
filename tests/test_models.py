"""Force-model conformance: every registered model (and the force-table adapter) honours the
ForceModel protocol, and a model defined outside the package fits through fit_model.

Checks per model, at its declared example parameters: finite force for δ from −r/10 to r/4
(zero out of contact for the contact laws), the analytic derivatives against central
differences (relative step 1e-6, agreement to 1e-6 of the largest value: the truncation error
of the difference is ~1e-12 relative, rounding ~1e-10), declared units and bounds, and a
synthetic round trip (seeded noise of 1 % of the maximum force, 700 points): the fitted E
(and t) within 4 standard errors of the truth.
"""

import numpy as np
import pytest

from afmfit import fitting as F
from afmfit.errors import InputError
from afmfit.fitting import models as M

SIGMA_REL = 0.01
N_POINTS = 700


def _table_model_or_skip():
    from afmfit.forcetable import default_table_path, load_table

    if not default_table_path().exists():
        pytest.skip("no shipped table")
    return M.as_force_model(load_table().force)


def _model(name):
    if name == "table":
        return _table_model_or_skip()
    model = M.get_model(name)
    why = model.available() if hasattr(model, "available") else None
    if why:  # e.g. jkr_tension without the adhesive table
        pytest.skip(why)
    return model


MODELS = M.available_models() + ["table"]


def _depths(model):
    r = model.example.get("r", 1e-6)
    return np.linspace(-0.1 * r, 0.25 * r, 201)


def test_the_builtin_models_are_registered():
    assert {"hertz", "sneddon", "tension_first_order"} <= set(M.available_models())
    assert M.get_model("sneddon") is F.sneddon_model
    with pytest.raises(InputError, match="hertz"):
        M.get_model("no-such-model")


@pytest.mark.parametrize("name", MODELS)
def test_declared_units_bounds_and_example(name):
    model = _model(name)
    assert set(model.fit_params) <= set(model.params)
    assert set(model.units) == set(model.params)
    for p in model.fit_params:
        lo, hi = model.bounds[p]
        assert 0 <= lo < hi and model.units[p] in ("m", "Pa", "N/m", "J/m^2")
        assert lo < model.example[p] < hi
    assert set(model.example) <= set(model.params)


@pytest.mark.parametrize("name", MODELS)
def test_force_is_finite_and_zero_out_of_contact(name):
    model = _model(name)
    d = _depths(model)
    f = np.asarray(model.force(d, **model.example))
    assert f.shape == d.shape and np.all(np.isfinite(f))
    # an adhesive model pulls (F < 0) down to its jump-off depth and is free beyond it
    off = d < model.jump_off(**model.example)[1] if getattr(model, "adhesive", False) \
        else d <= 0
    assert np.all(f[off] == 0.0)
    if getattr(model, "adhesive", False):
        assert np.any(f[~off] < 0) and f[-1] > 0
    else:
        assert np.all(f[d > 0] > 0)
    F_, Fd, parts = model.grad(d, wrt=model.fit_params, **model.example)
    np.testing.assert_array_equal(F_, f)
    for arr in (Fd, *parts.values()):
        assert np.all(np.isfinite(arr)) and np.all(arr[off] == 0.0)


@pytest.mark.parametrize("name", MODELS)
def test_analytic_gradient_equals_central_differences(name):
    model = _model(name)
    ex = dict(model.example)
    d = _depths(model)
    d = d[d > 0.02 * d.max()]
    F_, Fd, parts = model.grad(d, wrt=model.fit_params, **ex)
    h = 1e-6 * d
    num = (model.force(d + h, **ex) - model.force(d - h, **ex)) / (2 * h)
    assert np.abs(Fd - num).max() <= 1e-6 * np.abs(num).max()
    for p in model.fit_params:
        hp = 1e-6 * ex[p]
        num = (model.force(d, **{**ex, p: ex[p] + hp}) -
               model.force(d, **{**ex, p: ex[p] - hp})) / (2 * hp)
        assert np.abs(parts[p] - num).max() <= 1e-6 * np.abs(num).max(), p


@pytest.mark.parametrize("name", MODELS)
def test_a_declared_amplitude_scales_the_force(name):
    """A model that declares ``amplitude`` (the start's exact grid check relies on it) has a
    force proportional to it at every depth: F(2 p) = 2 F(p) to rounding."""
    model = _model(name)
    amp = getattr(model, "amplitude", None)
    if amp is None:
        return
    assert amp in model.fit_params
    ex = dict(model.example)
    d = _depths(model)
    f1 = np.asarray(model.force(d, **ex))
    f2 = np.asarray(model.force(d, **{**ex, amp: 2.0 * ex[amp]}))
    np.testing.assert_allclose(f2, 2.0 * f1, rtol=1e-14, atol=0.0)


def test_the_table_declares_no_amplitude():
    """At fixed t, τ = t/(r E*) changes with E: the table force is not proportional to E."""
    model = _table_model_or_skip()
    assert getattr(model, "amplitude", None) is None
    ex = dict(model.example)
    d = _depths(model)
    d = d[d > 0]
    ratio = np.asarray(model.force(d, **{**ex, "E": 2 * ex["E"]})) / np.asarray(
        model.force(d, **ex))
    assert np.all(ratio < 1.99)


def _synthetic(model, params, seed):
    r = params.get("r", 1e-6)
    zc = 0.3 * r
    z = np.linspace(zc + 0.1 * r, zc - 0.25 * r, N_POINTS)
    f = np.asarray(model.force(zc - z, **params))
    sigma = SIGMA_REL * float(f.max())
    return z, f + np.random.default_rng(seed).normal(0.0, sigma, z.size), zc


@pytest.mark.parametrize("name", MODELS)
def test_synthetic_round_trip_recovers_the_parameters(name):
    model = _model(name)
    ex = dict(model.example)
    free = [p for p in ("E", "t") if p in model.fit_params]
    z, f, zc = _synthetic(model, ex, seed=21)
    start = {p: 1.5 * ex[p] for p in free}
    fixed = {k: v for k, v in ex.items() if k not in free}
    fit = F.fit_model((z, f), model, start, fixed)
    for p in free:
        assert abs(fit.values[p] - ex[p]) < 4 * fit.se[p], (p, fit.values[p], ex[p])
    assert abs(fit.contact_point_m - zc) < 4 * fit.se["contact_point_m"]


class ToyCone:
    """A force law written outside afmfit: Sneddon's cone, ``F = (2/π) E* tan(α) δ²``."""

    name = "toy_cone"
    params = ("E", "half_angle", "nu")
    fit_params = ("E",)
    units = {"E": "Pa", "half_angle": "rad", "nu": "1"}
    bounds = {"E": (1e-3, 1e12)}
    example = {"E": 2e4, "half_angle": 0.3, "nu": 0.5}
    array_params = False

    def force(self, delta, E, half_angle, nu=0.5):
        d = np.maximum(np.asarray(delta, dtype=float), 0.0)
        return 2.0 / np.pi * E / (1 - nu * nu) * np.tan(half_angle) * d * d

    def grad(self, delta, wrt=("E",), E=None, half_angle=None, nu=0.5):
        d = np.maximum(np.asarray(delta, dtype=float), 0.0)
        F_ = self.force(d, E, half_angle, nu)
        Fd = 2.0 * F_ / np.where(d > 0, d, 1.0)
        return F_, Fd, {p: F_ / E for p in wrt}


def test_a_model_registered_from_outside_fits_a_curve(monkeypatch):
    monkeypatch.setattr(M, "_REGISTRY", dict(M._REGISTRY))  # leave the registry as it was
    toy = M.register_model("toy_cone", ToyCone())
    assert "toy_cone" in M.available_models()
    ex = dict(toy.example)
    zc = 1e-6
    z = np.linspace(zc + 200e-9, zc - 500e-9, N_POINTS)
    f0 = toy.force(zc - z, **ex)
    f = f0 + np.random.default_rng(5).normal(0.0, SIGMA_REL * f0.max(), z.size)
    fit = F.fit_model((z, f), "toy_cone", {"E": 3e4}, {"half_angle": 0.3, "nu": 0.5})
    assert fit.message == "Gauss-Newton converged"  # its analytic gradient was used
    assert abs(fit.values["E"] - ex["E"]) < 4 * fit.se["E"]
    assert abs(fit.contact_point_m - zc) < 4 * fit.se["contact_point_m"]


def test_a_plain_callable_is_fitted_without_gradient():
    """A function ``fn(delta, **params)`` (no ForceModel) is wrapped without an analytic
    gradient: least_squares with central differences, the same optimum as the Hertz model's
    analytic path (to 1e-6 of E, far below its standard error)."""
    hertz = M.get_model("hertz")
    ex = dict(hertz.example)
    z, f, zc = _synthetic(hertz, ex, seed=8)
    fixed = {"r": ex["r"], "nu": ex["nu"]}
    plain = F.fit_model((z, f), lambda d, r, E, nu: hertz.force(d, r=r, E=E, nu=nu),
                        {"E": 1.5 * ex["E"]}, fixed)
    analytic = F.fit_model((z, f), hertz, {"E": 1.5 * ex["E"]}, fixed)
    assert M.as_force_model(lambda d: d).grad is None
    assert plain.message != "Gauss-Newton converged"
    assert plain.values["E"] == pytest.approx(analytic.values["E"], rel=1e-6)
    assert abs(plain.values["E"] - ex["E"]) < 4 * plain.se["E"]
