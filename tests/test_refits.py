"""The batched onset-held re-fits (the onset sensitivity) against slow reference solves.

The batched path fits E on a linear scale (E / E_main) and stops a re-fit when its next
Gauss–Newton step would lower rᵀr (noise units) by less than ``BATCH_POLICY.chi2_tol``; the
reference is ``fit_model`` with the contact held at each shifted onset (E and t in log space,
its own start and tolerances, one re-fit at a time). On the PDMS sample with r only (E and t
found) the −3σ re-fit trades E for t along their valley until E sits on its lower bound: both
must end on that same bound value, and the converged interior re-fits must agree.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import afmfit
from afmfit import fitting
from afmfit.curves import load_curves, prepare
from afmfit.fitting import diagnostics, engine
from afmfit.forcetable import load_table

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
SAMPLE = ROOT / "sample_curves" / "pdms_sharp_tip.csv"
R, NU = 50e-9, 0.5


@pytest.fixture(scope="module")
def pdms():
    """The r-only fit of the PDMS sample (E and t found, onset free, default shifts) and
    what its onset sensitivity was computed from."""
    tab = load_table()
    p = prepare(load_curves(str(SAMPLE))[0], "approach")
    dmax = float(tab.delta[-1]) * (1 - 1e-3) * R
    res = fitting.fit_curve(p, r=R, nu=NU, solve_for=["E", "t"], model=tab.force,
                            model_name="table", model_kwargs={"contact": "frictionless"},
                            onset="fit", delta_max=dmax)
    assert not res.error, res.error
    fixed = {"r": R, "nu": NU, "contact": "frictionless"}
    return tab, p, res, fixed, dmax


@pytest.fixture(scope="module")
def reference(pdms):
    """Onset sensitivity through fit_model at each shift (``n_grid`` forces that path)."""
    tab, p, res, fixed, dmax = pdms
    os_ = res.onset_sensitivity
    _, ref = diagnostics.onset_sensitivity(
        p, tab.force, {"E": res.E_Pa, "t": res.t_N_per_m}, fixed,
        contact_point_m=res.contact_point_m, shift_m=os_["unit_shift_m"],
        shifts=diagnostics.DEFAULT_SHIFTS, value_at_zero=res.E_Pa, delta_max=dmax,
        bounds=res.fit_bounds, n_grid=9)
    return ref


def test_refit_at_the_bound_ends_on_the_reference_bound(pdms, reference):
    """−3 noise widths: E runs to the lower bound of the main fit's box (1e-6 of its start,
    far below any E the data could ask for) in the batched re-fit and in the reference; the
    two are the same number."""
    res = pdms[2]
    fast = np.asarray(res.onset_sensitivity["value"])
    ref = reference
    e_lo = res.fit_bounds["E"][0]
    assert 0 < e_lo < 1e-5 * res.E_Pa
    assert ref[0] == pytest.approx(e_lo, rel=1e-12)
    assert fast[0] == pytest.approx(e_lo, rel=1e-12)
    # the shifts within the valley stay inside the box, in the reference too
    assert np.all(ref[1:] > 10 * e_lo) and np.all(fast[1:] > 10 * e_lo)


def test_converged_refits_agree_with_the_reference(pdms, reference):
    """The interior re-fits (−2σ … +3σ) equal the reference to 1e-4 relative (measured:
    4e-6 at −2σ, where E has fallen to a tenth of the main fit's, ≤ 1e-7 elsewhere), and
    E decreases monotonically as the onset moves towards the sample."""
    res = pdms[2]
    fast = np.asarray(res.onset_sensitivity["value"])
    ref = reference
    np.testing.assert_allclose(fast[1:], ref[1:], rtol=1e-4)
    assert fast[3] == res.E_Pa  # shift 0 is the main fit itself
    assert np.all(np.diff(fast) > 0)


def test_chi2_stop_is_within_its_stated_standard_errors():
    """A problem stopped by ``chi2_tol`` lies within sqrt(chi2_tol) standard errors (from
    JᵀJ, residuals in noise units) of the tight optimum: an exponential decay, two
    parameters (ln amplitude, rate), three noise seeds at once."""
    x = np.linspace(0.0, 4.0, 60)
    truth = np.array([math.log(2.0), 0.8])
    rng = np.random.default_rng(3)
    ys = [np.exp(truth[0] - truth[1] * x) + 0.01 * rng.standard_normal(x.size)
          for _ in range(3)]
    sigma = 0.01

    def evaluate(th, act):
        rows = np.flatnonzero(act)
        cost, g, H = [], [], []
        for th_k, k in zip(th, rows, strict=True):
            m = np.exp(th_k[0] - th_k[1] * x)
            r = (m - ys[k]) / sigma
            J = np.column_stack([m, -x * m]) / sigma
            cost.append(r @ r)
            g.append(J.T @ r)
            H.append(J.T @ J)
        return np.array(cost), np.array(g), np.array(H)

    th0 = np.tile(truth + np.array([0.3, -0.2]), (3, 1))
    lb, ub = np.array([-5.0, 0.0]), np.array([5.0, 5.0])
    tight, ok_t = engine.gauss_newton(evaluate, th0, lb, ub,
                                      engine.GNPolicy(tol=1e-14, max_passes=200))
    chi2_tol = 1e-4  # loose on purpose: the stop must happen before the tight one
    calls = []

    def counted(th, act):
        calls.append(1)
        return evaluate(th, act)

    loose, ok_l = engine.gauss_newton(counted, th0, lb, ub,
                                      engine.GNPolicy(tol=1e-14, max_passes=200,
                                                      chi2_tol=chi2_tol))
    assert ok_t.all() and ok_l.all()
    _, _, H = evaluate(tight, np.ones(3, dtype=bool))
    se = np.sqrt(np.array([np.diag(np.linalg.inv(h)) for h in H]))
    assert np.all(np.abs(loose - tight) <= math.sqrt(chi2_tol) * se)
    # and it did stop earlier than the θ tolerance alone would
    n_tight = []
    engine.gauss_newton(lambda th, act: (n_tight.append(1), evaluate(th, act))[1], th0, lb, ub,
                        engine.GNPolicy(tol=1e-14, max_passes=200))
    assert len(calls) < len(n_tight)


@pytest.mark.parametrize("name, r", [
    ("fmt-jpk-fd_spot3-0192.jpk-force", 10e-6),
    ("fmt-tab-fd_version_0.13.3.tab", 10e-6),
])
def test_real_files_give_finite_sensitivities(name, r):
    """Real instrument files, r only (E and t found): every curve's onset sensitivity is
    computed (no stage error), finite at every shift, with the main fit's E at shift 0."""
    rows = afmfit.fit(str(DATA / name), r=r).rows
    assert rows
    for row in rows:
        assert not row.get("error"), row.get("error")
        assert "sensitivity" not in (row.get("errors") or {}), row["errors"]
        os_ = row["onset_sensitivity"]
        v = np.asarray(os_["value"], dtype=float)
        assert v.size == len(diagnostics.DEFAULT_SHIFTS) and np.all(np.isfinite(v)), v
        assert v[list(diagnostics.DEFAULT_SHIFTS).index(0)] == row["E_Pa"] or \
            row.get("model") == "sneddon (t = 0)"


def test_the_sensitivity_is_of_the_fit_the_row_reports():
    """E and t deduced: the onset sensitivity waits for the test of t. Where t is determined
    (the PDMS sample) it is the joint fit's, as fit_curve makes it; where it is not (the spot3
    JPK curve with r = 10 um, E reported at t = 0) it is the Sneddon fit's, centred on its
    contact point, its value at shift 0 the reported E."""
    from afmfit import batch
    from afmfit.fitting import FitSettings, models, pipeline

    settings = FitSettings(r=R).with_table()
    row = batch.fit_one(load_curves(str(SAMPLE))[0], settings)
    assert row["model"] == "table" and row["t_N_per_m"] > 0
    p = prepare(load_curves(str(SAMPLE))[0], "approach")
    direct = pipeline.fit_curve(p, r=R, nu=NU, solve_for=["E", "t"], model=load_table().force,
                                model_name="table", model_kwargs={"contact": "frictionless"},
                                delta_max=0.5 * R * (1 - 1e-3))
    got, ref = row["onset_sensitivity"], direct.onset_sensitivity
    assert got["unit_shift_m"] == ref["unit_shift_m"]
    np.testing.assert_array_equal(got["value"], ref["value"])

    spot = load_curves(str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force"))[0]
    row = batch.fit_one(spot, FitSettings(r=10e-6).with_table())
    assert row["model"] == "sneddon (t = 0)"
    os_ = row["onset_sensitivity"]
    assert os_["parameter"] == "E"
    assert os_["value"][list(os_["shift_m"]).index(0.0)] == row["E_Pa"] == row["sneddon_E_Pa"]
    _, values = diagnostics.onset_sensitivity(
        prepare(spot, "approach"), models.sneddon_model, {"E": row["E_Pa"]},
        {"r": 10e-6, "nu": NU, "t": 0.0}, contact_point_m=row["sneddon_contact_point_m"],
        shift_m=os_["unit_shift_m"], value_at_zero=row["E_Pa"],
        delta_max=0.5 * 10e-6 * (1 - 1e-3))  # the table's depth, the window of the row
    np.testing.assert_allclose(os_["value"], values, rtol=1e-12)


@pytest.mark.parametrize("model_name", ["sneddon", "hertz"])
def test_amplitude_refits_in_closed_form_equal_the_gauss_newton_ones(monkeypatch, model_name):
    """A force proportional to its one free parameter (Hertz, Sneddon) is re-fitted in closed
    form: on the real spot3 JPK curve and the PDMS sample, at the default shifts and with a
    bound that clips some of them, equal to the batched Gauss–Newton re-fits (which reach the
    same parabola's minimum) to 1e-12 relative."""
    from afmfit.fitting import models, refits
    from afmfit.fitting.data import _data

    model = models.as_force_model(model_name)
    cases = [(DATA / "fmt-jpk-fd_spot3-0192.jpk-force", 10e-6), (SAMPLE, R)]
    for path, r in cases:
        p = prepare(load_curves(str(path))[0], "approach")
        fit = fitting.fit_model(p, model, {"E": None}, {"r": r, "nu": NU})
        d, E, z0 = _data(p), fit.values["E"], fit.contact_point_m
        shift = diagnostics.noise_shift_m(fit, model, d.noise)
        shifts = np.array([-3, -2, -1, 1, 2, 3]) * shift
        fixed = {"r": r, "nu": NU}
        closed = refits._held_refits_batched(d, model, {"E": E}, fixed, z0, shifts)
        # the same re-fits through the engine: the closed form switched off
        with monkeypatch.context() as m:
            m.setattr(model, "amplitude", None)
            gn = refits._held_refits_batched(d, model, {"E": E}, fixed, z0, shifts)
        assert closed.shape == gn.shape == (6, 1) and np.all(np.isfinite(closed))
        np.testing.assert_allclose(closed, gn, rtol=1e-12)
        # a bound inside the spread of the values clips them as the engine's box does
        lo = float(np.median(closed))
        bounds = {"E": (lo, 10 * lo)}
        closed_b = refits._held_refits_batched(d, model, {"E": E}, fixed, z0, shifts,
                                               bounds=bounds)
        with monkeypatch.context() as m:
            m.setattr(model, "amplitude", None)
            gn_b = refits._held_refits_batched(d, model, {"E": E}, fixed, z0, shifts,
                                               bounds=bounds)
        # (the box is the re-fits' θ box, E/E_main, back in SI: lo to rounding)
        on_lo = np.isclose(closed_b, lo, rtol=1e-15, atol=0)
        assert np.any(on_lo) and np.all(on_lo | (closed_b > lo))
        np.testing.assert_allclose(closed_b, gn_b, rtol=1e-12)
