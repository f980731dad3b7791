"""Fitting on seeded synthetic curves: known parameters recovered, intervals calibrated.

Synthetic curves are built directly as tip position z (from z_c + 200 nm down to z_c − r/4,
700 points, ~1 nm apart) and force F = model(z_c − z) (0 out of contact) plus Gaussian noise
σ = 20 pN. Stand-in models: Hertz, Sneddon (t = 0) and the first-order tension model
(Hertz + 2π c0 t δ, τ = 0.1). Tolerances come from the fit's own standard error: a correct
fit is within 4 σ_fit of the truth with probability 0.99994 (Gaussian), so a failure means a
bias, not bad luck.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import approach_curve

from afmfit import fitting as F
from afmfit import reference as R
from afmfit.curves import load_curves
from afmfit.errors import InputError
from afmfit.fitting import diagnostics, engine
from afmfit.fitting.data import _data
from afmfit.fitting.problem import _Problem

RADIUS = 2e-6  # m
E_TRUE = 5e3  # Pa
NU = 0.5
E_STAR = float(R.reduced_modulus(E_TRUE, NU))
T_TRUE = 0.1 * RADIUS * E_STAR  # τ = 0.1
Z_C = 0.3e-6  # contact point (tip position), m
SIGMA = 20e-12  # N
DEPTH = RADIUS / 4
N_POINTS = 700
FIXED = {"r": RADIUS, "nu": NU}


def tip_positions():
    return np.linspace(Z_C + 200e-9, Z_C - DEPTH, N_POINTS)


def synthetic(model, seed, sigma=SIGMA, **params):
    return approach_curve(model, tip_positions(), Z_C, sigma=sigma, seed=seed, **params)


def within(fit, name, truth, k=4.0):
    return abs(fit.values[name] - truth) < k * fit.se[name]


def test_import_does_not_load_heavy_modules():
    code = (
        "import afmfit.fitting, sys; "
        "bad = [m for m in ('skfem', 'matplotlib', 'h5py', 'scipy.optimize') "
        "if m in sys.modules]; assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_sneddon_fit_recovers_E_and_contact():
    z, f = synthetic(F.sneddon_model, seed=1, r=RADIUS, E=E_TRUE, nu=NU)
    fit = F.sneddon_E_Pa((z, f), RADIUS, NU)
    assert fit.names == ["E", "contact_point_m"] and fit.contact_free
    assert within(fit, "E", E_TRUE) and within(fit, "contact_point_m", Z_C)
    lo, hi = fit.intervals["E"]
    assert lo < fit.values["E"] < hi
    # residuals are the injected noise: sd of a sample sd of 700 points is σ/sqrt(1400) = 2.7 %
    assert fit.rms_N == pytest.approx(SIGMA, rel=0.1)
    assert fit.r2 > 0.99
    assert fit.corr.shape == (2, 2) and np.allclose(np.diag(fit.corr), 1.0)
    json.dumps(fit.to_dict(), allow_nan=False)


def test_a_fit_without_statistics_has_the_same_optimum_bitwise():
    """fit_model(statistics=False) (the pipeline's Hertz reference, t's profile points): the
    optimum, RSS, window and bounds of the full fit, to the last bit, on the real spot3 curve
    (Hertz) and with the force table at a fixed t with E on its box (a profile point); the
    covariance is not computed (NaN), never a made-up interval."""
    from afmfit.curves import prepare
    from afmfit.forcetable import load_table

    spot3 = Path(__file__).parent / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
    prepared = prepare(load_curves(str(spot3))[0], "approach")
    table = load_table()
    cases = [(F.hertz_model, {"E": None}, {"r": 10e-6, "nu": 0.5}, {}),
             (table.force, {"E": 2e4}, {"r": 10e-6, "nu": 0.5, "t": 0.05},
              {"bounds": {"E": (1.5e4, 1e6)}, "n_grid": 3})]
    for model, params, fixed, kw in cases:
        full = F.fit_model(prepared, model, params, fixed, **kw)
        light = F.fit_model(prepared, model, params, fixed, statistics=False, **kw)
        assert light.values == full.values and light.rms_N == full.rms_N
        assert (light.n_points, light.delta_max_m, light.bounds, light.at_bound) == \
            (full.n_points, full.delta_max_m, full.bounds, full.at_bound)
        assert all(np.isfinite(v) for v in full.se.values())
        assert all(math.isnan(v) for v in light.se.values())
        assert set(light.interval_method.values()) == {"not computed"}
    assert "E" in light.at_bound  # the table case is a profile point with E on its floor
    with pytest.raises(InputError, match="statistics"):
        F.fit_model(prepared, F.hertz_model, {"E": None}, {"r": 10e-6, "nu": 0.5},
                    interval="profile", statistics=False)


def test_hertz_fit_recovers_E_and_is_biased_on_a_sphere():
    z, f = synthetic(F.hertz_model, seed=2, r=RADIUS, E=E_TRUE, nu=NU)
    fit = F.hertz_E_Pa((z, f), RADIUS, NU)
    assert within(fit, "E", E_TRUE) and within(fit, "contact_point_m", Z_C)
    # on a Sneddon (sphere) curve the paraboloid needs a lower E: F_sneddon < F_hertz
    z, f = synthetic(F.sneddon_model, seed=2, r=RADIUS, E=E_TRUE, nu=NU)
    hz = F.hertz_E_Pa((z, f), RADIUS, NU)
    sn = F.sneddon_E_Pa((z, f), RADIUS, NU, start_contact_m=hz.contact_point_m)
    assert hz.values["E"] < sn.values["E"] - 4 * math.hypot(hz.se["E"], sn.se["E"])


def test_tension_model_recovers_E_t_and_contact():
    z, f = synthetic(F.tension_first_order_model, seed=3, r=RADIUS, E=E_TRUE, t=T_TRUE, nu=NU)
    fit = F.fit_model((z, f), F.tension_first_order_model, {"E": None, "t": None}, FIXED)
    for name, truth in (("E", E_TRUE), ("t", T_TRUE), ("contact_point_m", Z_C)):
        assert within(fit, name, truth), (name, fit.values[name], truth, fit.se[name])
    # more tension, less bulk for the same force: E and t anticorrelated
    assert fit.corr_of("E", "t") < -0.5
    assert fit.log_params == ("E", "t")


def test_jacobian_interval_coverage():
    """50 replicates (Hertz, E and contact free): the 95 % Wald interval covers the truth.

    With a true coverage of 0.95, P(fewer than 43 of 50) < 1 %. Measured (200 replicates,
    this set-up): 0.94 for E and for the contact point.
    """
    hits = {"E": 0, "contact_point_m": 0}
    n = 50
    for seed in range(n):
        z, f = synthetic(F.hertz_model, seed=100 + seed, r=RADIUS, E=E_TRUE, nu=NU)
        fit = F.fit_model((z, f), F.hertz_model, {"E": None}, FIXED, n_grid=3)
        for name, truth in (("E", E_TRUE), ("contact_point_m", Z_C)):
            lo, hi = fit.intervals[name]
            hits[name] += lo <= truth <= hi
        assert fit.interval_method["E"] == "jacobian"
    assert hits["E"] / n >= 0.85 and hits["contact_point_m"] / n >= 0.85, hits


def test_profile_interval_close_to_wald_and_covers():
    z, f = synthetic(F.tension_first_order_model, seed=4, r=RADIUS, E=E_TRUE, t=T_TRUE, nu=NU)
    kw = {"n_grid": 3}
    wald = F.fit_model((z, f), F.tension_first_order_model, {"E": None, "t": None}, FIXED, **kw)
    prof = F.fit_model(
        (z, f), F.tension_first_order_model, {"E": None, "t": None}, FIXED,
        interval="profile", profile_param="t", **kw,
    )
    assert prof.interval_method == {"t": "profile", "E": "jacobian", "contact_point_m": "jacobian"}
    lo, hi = prof.intervals["t"]
    wlo, whi = wald.intervals["t"]
    assert lo < prof.values["t"] < hi
    # the problem is nearly linear at this noise: profile and Wald limits agree to 10 % of width
    assert abs(lo - wlo) < 0.1 * (whi - wlo) and abs(hi - whi) < 0.1 * (whi - wlo)
    assert lo <= T_TRUE <= hi


def test_fixed_contact_and_depth_window():
    z, f = synthetic(F.hertz_model, seed=5, r=RADIUS, E=E_TRUE, nu=NU)
    fit = F.fit_model((z, f), F.hertz_model, {"E": None}, FIXED, contact_point_m=Z_C)
    assert fit.names == ["E"] and not fit.contact_free and fit.contact_point_m == Z_C
    assert within(fit, "E", E_TRUE)
    step = z[0] - z[1]
    win = F.fit_model((z, f), F.hertz_model, {"E": None}, FIXED, delta_max=DEPTH / 4)
    assert win.delta_max_m <= DEPTH / 4 + step
    assert within(win, "E", E_TRUE) and within(win, "contact_point_m", Z_C)
    assert win.n_points < fit.n_points


def test_powerlaw_matches_canonical_fit():
    z, f = synthetic(F.sneddon_model, seed=0, sigma=0.0, r=RADIUS, E=E_TRUE, nu=NU)
    pl, dmax = F.powerlaw((z, f), Z_C, r=RADIUS)
    canon = R.canonical_powerlaw(lambda d: R.sneddon_force(d, RADIUS, E_STAR), RADIUS)
    step = z[0] - z[1]
    assert DEPTH - step <= dmax <= DEPTH
    # same model on [0, r/4]: only the sampling differs (700 vs 100 points)
    assert pl.b == pytest.approx(canon.b, abs=1e-3)
    assert pl.a == pytest.approx(canon.a, rel=1e-2)


def test_onset_sensitivity_hertz():
    z, f = synthetic(F.hertz_model, seed=6, r=RADIUS, E=E_TRUE, nu=NU)
    shifts, values = F.onset_sensitivity(
        (z, f), F.hertz_model, {"E": None}, FIXED, contact_point_m=Z_C, shifts=(-2, -1, 0, 1, 2)
    )
    held = F.fit_model((z, f), F.hertz_model, {"E": None}, FIXED, contact_point_m=Z_C)
    assert shifts.shape == values.shape == (5,)
    assert shifts[2] == 0 and values[2] == pytest.approx(held.values["E"], rel=1e-6)
    # the default unit shift is the depth at which the force reaches the noise σ
    unit = shifts[3]
    assert F.hertz_model(unit, RADIUS, held.values["E"], NU) == pytest.approx(
        _data((z, f)).noise, rel=1e-3
    )
    # an earlier onset (positive shift) means deeper indentation for the same force: lower E
    assert np.all(np.diff(values) < 0)
    shifts2, _ = F.onset_sensitivity(
        (z, f), F.hertz_model, {"E": None}, FIXED, contact_point_m=Z_C, shift_m=5e-9,
        shifts=(-1, 1),
    )
    np.testing.assert_allclose(shifts2, [-5e-9, 5e-9])


def test_apparent_E_flat_for_hertz_decreasing_with_tension():
    z, f = synthetic(F.hertz_model, seed=0, sigma=0.0, r=RADIUS, E=E_TRUE, nu=NU)
    depth, e_app = F.apparent_E((z, f), Z_C, RADIUS, NU)
    assert depth.size == 20 and np.all(np.diff(depth) > 0)
    np.testing.assert_allclose(e_app, E_TRUE, rtol=1e-9)
    z, f = synthetic(
        F.tension_first_order_model, seed=0, sigma=0.0, r=RADIUS, E=E_TRUE, t=T_TRUE, nu=NU
    )
    depth, e_app = F.apparent_E((z, f), Z_C, RADIUS, NU)
    assert np.all(np.diff(e_app) < 0) and np.all(e_app > E_TRUE)


def _with_adhesion(well, pull_off, seed=7):
    z, f = synthetic(F.hertz_model, seed=seed, r=RADIUS, E=E_TRUE, nu=NU)
    # snap-in: a Gaussian well of depth `well` centred 10 nm before contact
    f_app = f - well * np.exp(-(((z - Z_C - 10e-9) / 5e-9) ** 2))
    zr, fr = synthetic(F.hertz_model, seed=seed + 1, r=RADIUS, E=E_TRUE, nu=NU)
    fr = fr - pull_off * np.exp(-(((zr - Z_C - 30e-9) / 10e-9) ** 2))
    return (z, f_app), (zr[::-1], fr[::-1])  # retract recorded near to far


def test_adhesion_check():
    fmax_true = float(F.hertz_model(DEPTH, RADIUS, E_TRUE, NU))
    app, ret = _with_adhesion(well=0.3e-9, pull_off=0.25 * fmax_true)
    out = F.adhesion_check(app, ret, contact_point_m=Z_C)
    assert out["snap_in_N"] == pytest.approx(np.min(app[1][app[0] > Z_C]))
    assert out["pull_off_N"] == pytest.approx(np.min(ret[1]))
    assert out["pull_off_fraction"] > 0.2 and "adhesion" in out["warning"]
    app, ret = _with_adhesion(well=0.0, pull_off=0.0)
    out = F.adhesion_check(app, ret)
    assert out["warning"] is None and out["pull_off_N"] > -6 * SIGMA
    assert F.adhesion_check(app)["pull_off_N"] is None


def test_seed_eq3_crosscheck():
    for b in (1.5, 1.6, 1.09, 1.0, float("nan")):
        chk = F.seed_eq3_crosscheck(b)
        assert math.isnan(chk.tau) and chk.message
    b = 1.3
    chk = F.seed_eq3_crosscheck(b)
    assert chk.tau == pytest.approx(float(R.seed_eq3_tau(b))) and chk.message is None
    b_sneddon = R.canonical_powerlaw(lambda d: R.sneddon_force(d, RADIUS, E_STAR), RADIUS).b
    chk = F.seed_eq3_crosscheck(b_sneddon)
    assert np.isfinite(chk.tau) and "not detectable" in chk.message


def test_powerlaw_verdict_against_the_physical_range():
    """b against (1, 1.5] on curves of known exponent: a Sneddon curve passes; δ^2 and δ^0.7
    curves are flagged above and below; a Sneddon curve buried in noise 10× its largest
    force is flagged as not determined."""
    z = tip_positions()
    f_depth = float(F.sneddon_model(np.array([DEPTH]), r=RADIUS, E=E_TRUE, nu=NU)[0])
    zs, fs = synthetic(F.sneddon_model, 5, r=RADIUS, E=E_TRUE, nu=NU)
    pl, _ = F.powerlaw((zs, fs), Z_C, r=RADIUS)
    assert diagnostics.powerlaw_verdict(pl.b, pl.se_b) == (None, None)
    for b_true, word in ((2.0, "above"), (0.7, "below")):
        c = f_depth / DEPTH ** b_true
        zb, fb = approach_curve(lambda d, c=c, b=b_true: c * d ** b, z, Z_C, sigma=SIGMA, seed=4)
        pl, _ = F.powerlaw((zb, fb), Z_C, r=RADIUS)
        assert within_abs(pl.b, b_true, 4 * pl.se_b)
        verdict = diagnostics.powerlaw_verdict(pl.b, pl.se_b)
        assert verdict.kind == word and f"lies {word} the range" in verdict.message
    zn, fn = synthetic(F.sneddon_model, 5, sigma=10 * f_depth, r=RADIUS, E=E_TRUE, nu=NU)
    pl, _ = F.powerlaw((zn, fn), Z_C, r=RADIUS)
    assert diagnostics.powerlaw_verdict(pl.b, pl.se_b).kind == "undetermined"
    verdict = diagnostics.powerlaw_verdict(float("nan"), 0.1)
    assert verdict.kind == "undetermined" and "not determined" in verdict.message


def within_abs(value, truth, tol):
    return abs(value - truth) <= tol


def test_powerlaw_verdict_on_real_curves_replaces_eq3s_word():
    """Real curves: the shipped noisy sample with a 50 nm radius (b = 309 ± 1e17 before this
    check existed) gets the not-determined warning instead of eq. 3's "use Hertz/Sneddon";
    the spot3 JPK curve, b ≈ 1.53 within its interval of 1.5, keeps eq. 3's message; every
    curve's warning agrees with its row's b and se_b."""
    from afmfit.fitting import FitSettings
    from afmfit.fitting.row import fit_one

    root = Path(__file__).resolve().parents[1]
    cases = [(root / "sample_curves" / "noisy.csv", dict(r=50e-9), "not determined"),
             (root / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force", dict(r=10e-6, t=0.0),
              None)]
    for path, kw, expect in cases:
        (curve,) = load_curves(str(path))
        row = fit_one(curve, FitSettings(**kw).with_table())
        verdict = diagnostics.powerlaw_verdict(row["b"], row["se_b"], held=list(kw)[1:])
        mine = [w for w in row["warnings"] if w.startswith("power law: b =")]
        eq3 = [w for w in row["warnings"] if w.startswith("eq. 3")]
        if expect is None:
            assert verdict.message is None and not mine and eq3
        else:  # not determined: no τ in the row either
            assert expect in verdict.message and mine == [verdict.message] and not eq3
            assert row["tau_eq3"] is None or math.isnan(row["tau_eq3"])


class _FakeTable:
    """Stand-in with the force table's signature: force(delta, r, E, t, nu, contact)."""

    def force(self, delta, r, E, t, nu, contact):
        assert contact == "frictionless"
        return F.tension_first_order_model(delta, r, E, t, nu)


def test_fit_curve_record_with_a_table_like_model():
    z, f = synthetic(F.tension_first_order_model, seed=8, r=RADIUS, E=E_TRUE, t=T_TRUE, nu=NU)
    table = _FakeTable()
    res = F.fit_curve(
        (z, f), r=RADIUS, nu=NU, solve_for=("E", "t"), model=table.force,
        model_kwargs={"contact": "frictionless"}, sensitivity_shifts=(-1, 0, 1),
    )
    d = res.to_dict()
    json.dumps(d, allow_nan=False)
    for key in (
        "solved_for", "r_m", "E_Pa", "t_N_per_m", "interval_E_Pa", "interval_t_N_per_m",
        "interval_r_m", "corr_E_t", "hertz_E_Pa", "sneddon_E_Pa", "a", "b", "se_a", "se_b",
        "tau", "contact_point_m", "rms_N", "r2", "warnings", "onset_sensitivity",
        "apparent_E", "adhesion", "error",
    ):
        assert key in d, key
    assert d["error"] is None and d["solved_for"] == ["E", "t"] and d["interval_r_m"] is None
    assert abs(res.E_Pa - E_TRUE) < 4 * res.se_E_Pa
    assert abs(res.t_N_per_m - T_TRUE) < 4 * res.se_t_N_per_m
    lo, hi = d["interval_t_N_per_m"]
    assert lo < res.t_N_per_m < hi
    assert res.tau == pytest.approx(res.t_N_per_m / (RADIUS * R.reduced_modulus(res.E_Pa, NU)))
    # tension makes the t = 0 models overestimate E
    assert res.hertz_E_Pa > res.E_Pa and res.sneddon_E_Pa > res.E_Pa
    assert len(d["onset_sensitivity"]["value"]) == 3
    assert d["onset_sensitivity"]["value"][1] == pytest.approx(res.E_Pa, rel=1e-6)
    assert len(d["apparent_E"]["depth_m"]) == len(d["apparent_E"]["E_app_Pa"])
    assert res.b < 1.45  # tension lowers the exponent below Sneddon's 1.48


def test_fit_curve_from_a_csv_curve_with_retract(tmp_path):
    z, f = synthetic(F.hertz_model, seed=9, r=RADIUS, E=E_TRUE, nu=NU)
    zz = np.concatenate([z, z[::-1]])
    ff = np.concatenate([f, f[::-1] - 0.3 * np.max(f) * np.exp(-(((z[::-1] - Z_C) / 2e-8) ** 2))])
    seg = ["approach"] * z.size + ["retract"] * z.size
    rows = "\n".join(
        f"{a * 1e9:.6f},{b * 1e12:.6f},{s}" for a, b, s in zip(zz, ff, seg, strict=True)
    )
    (tmp_path / "c.csv").write_text("tip position (nm),force (pN),segment\n" + rows + "\n")
    curve = load_curves(tmp_path / "c.csv")[0]
    res = F.fit_curve(curve, r=RADIUS, nu=NU, model=F.hertz_model, sensitivity_shifts=(0,))
    assert abs(res.E_Pa - E_TRUE) < 4 * res.se_E_Pa
    assert res.adhesion["pull_off_N"] < 0 and any("adhesion" in w for w in res.warnings)


def test_errors():
    z, f = synthetic(F.hertz_model, seed=10, r=RADIUS, E=E_TRUE, nu=NU)
    with pytest.raises(InputError, match="interval method"):
        F.fit_model((z, f), F.hertz_model, {"E": None}, FIXED, interval="bootstrap")
    with pytest.raises(InputError, match="force table"):
        F.fit_curve((z, f), r=RADIUS, solve_for=("E", "t"))
    with pytest.raises(InputError, match="both free and fixed"):
        F.fit_model((z, f), F.hertz_model, {"E": None, "r": RADIUS}, FIXED)
    rec = F.fit_curve((z, f), r=RADIUS, solve_for=("E", "t"), on_error="record")
    assert rec.error and rec.to_dict()["E_Pa"] is None
    with pytest.raises(InputError, match="no surface tension"):
        F.sneddon_model(1e-9, RADIUS, E_TRUE, NU, t=0.01)


# ---- analytic derivatives and the Gauss-Newton path --------------------------------------
def _problem(model, names, fixed, z, f, contact=None):
    d = _data((z, f))
    return _Problem(z, f, model, names, [True] * len(names), [1.0] * len(names), fixed,
                      contact, zref=Z_C, L=float(np.ptp(z)), w=d.noise)


def _table_or_skip():
    from afmfit.forcetable import default_table_path, load_table

    if not default_table_path().exists():
        pytest.skip("no shipped table")
    return load_table()


@pytest.mark.parametrize("which", ["hertz", "sneddon", "table"])
def test_analytic_jacobian_equals_central_differences(which):
    """The residual Jacobian from the models' gradients (E and the contact point, which
    makes points enter contact) against central differences, away from the optimum."""
    z, f = synthetic(F.sneddon_model, seed=11, r=RADIUS, E=E_TRUE, nu=NU)
    if which == "table":
        tab = _table_or_skip()
        model, fixed = tab.force, {"r": RADIUS, "nu": NU, "t": T_TRUE, "contact": "bonded"}
    else:
        model = F.hertz_model if which == "hertz" else F.sneddon_model
        fixed = dict(FIXED)
    prob = _problem(model, ["E"], fixed, z, f)
    assert prob.grad is not None
    theta = prob.to_theta({"E": 1.3 * E_TRUE}, Z_C + 3e-9)
    J = prob.jac(theta)
    prob_fd = _problem(model, ["E"], fixed, z, f)
    prob_fd.grad = None
    Jn = engine.central_jacobian(prob_fd.resid, theta, np.full(2, -np.inf), np.full(2, np.inf),
                             rel=1e-7)
    for k in range(2):
        assert np.abs(J[:, k] - Jn[:, k]).max() <= 1e-5 * np.abs(Jn[:, k]).max()


def test_gauss_newton_and_least_squares_agree(monkeypatch):
    """The fit with the Gauss-Newton path and with scipy's least_squares only (GN disabled)
    give the same optimum and interval (table model, E and the contact free)."""
    tab = _table_or_skip()
    fixed = {"r": RADIUS, "nu": NU, "t": T_TRUE, "contact": "frictionless"}
    z, f = synthetic(tab.force, seed=12, r=RADIUS, E=E_TRUE, t=T_TRUE, nu=NU,
                     contact="frictionless")
    gn = F.fit_model((z, f), tab.force, {"E": None}, fixed)
    monkeypatch.setattr(engine, "gauss_newton_one", lambda *a, **k: None)
    ls = F.fit_model((z, f), tab.force, {"E": None}, fixed)
    assert gn.message == "Gauss-Newton converged" and gn.message != ls.message
    assert gn.values["E"] == pytest.approx(ls.values["E"], rel=1e-6)
    assert gn.contact_point_m == pytest.approx(ls.contact_point_m, abs=1e-6 * DEPTH)
    assert gn.intervals["E"] == pytest.approx(ls.intervals["E"], rel=1e-5)
    assert within(gn, "E", E_TRUE)


def test_lean_onset_sensitivity_equals_full_refits():
    """The batched Gauss-Newton re-fits of onset_sensitivity give what fit_model with the
    contact held gives (n_grid forces the general path)."""
    tab = _table_or_skip()
    fixed = {"r": RADIUS, "nu": NU, "t": T_TRUE, "contact": "frictionless"}
    z, f = synthetic(tab.force, seed=13, r=RADIUS, E=E_TRUE, t=T_TRUE, nu=NU,
                     contact="frictionless")
    kw = dict(contact_point_m=Z_C, shift_m=2e-9, shifts=(-3, -2, -1, 0, 1, 2, 3))
    s1, lean = F.onset_sensitivity((z, f), tab.force, {"E": E_TRUE}, fixed, **kw)
    with pytest.MonkeyPatch.context() as mp:  # the table's gradient takes array
        mp.setattr(diagnostics, "_held_refit", None)  # parameters: one batched solve
        _, batched = F.onset_sensitivity((z, f), tab.force, {"E": E_TRUE}, fixed, **kw)
    np.testing.assert_array_equal(batched, lean)
    s2, full = F.onset_sensitivity((z, f), tab.force, {"E": E_TRUE}, fixed, n_grid=9, **kw)
    assert np.array_equal(s1, s2) and np.all(np.isfinite(lean))
    np.testing.assert_allclose(lean, full, rtol=1e-6)
    assert np.all(np.diff(lean) < 0)


@pytest.mark.parametrize("free", [("E", "t"), ("r",)])
def test_batched_onset_refits_with_other_free_parameters(free):
    """E and t together, or r alone: the batched re-fits equal one-at-a-time fit_model ones."""
    tab = _table_or_skip()
    truth = {"r": RADIUS, "E": E_TRUE, "t": T_TRUE}
    z, f = synthetic(tab.force, seed=14, r=RADIUS, E=E_TRUE, t=T_TRUE, nu=NU,
                     contact="frictionless")
    fixed = {k: v for k, v in truth.items() if k not in free}
    fixed.update(nu=NU, contact="frictionless")
    start = {k: truth[k] for k in free}
    kw = dict(contact_point_m=Z_C, shift_m=2e-9, shifts=(-2, -1, 1, 2))
    _, batched = F.onset_sensitivity((z, f), tab.force, start, fixed, **kw)
    _, full = F.onset_sensitivity((z, f), tab.force, start, fixed, n_grid=9, **kw)
    assert np.all(np.isfinite(batched))
    np.testing.assert_allclose(batched, full, rtol=1e-6)  # measured: ~1e-11
