"""E and t found together where the data barely see t: E's interval when t is not
determined, t's bound, and t's interval when t = 0 is only just rejected.

The scene is sample_curves/pdms_sharp_tip.csv's (r = 50 nm, E = 130 kPa, k = 0.1 N/m, 3 pN
noise, 400 points to delta/r = 0.3) with small tensions, its force the shipped table's: the
statistics are measured, not the table's error. benchmarks/joint_coverage.py runs the same on
300 curves per tau.
"""

import math

import pytest
from conftest import PDMS, pdms_curve, pdms_scene, write_pdms_csv

from afmfit import batch
from afmfit.fitting import tprofile

R, E = PDMS["r"], PDMS["E"]


def _curves(tmp_path, tau: float, n: int, seed0: int) -> tuple[list[str], float]:
    """n curves of the scene at tau (seeds seed0...); (their paths, the true t [N/m])."""
    model, t = pdms_scene(tau)
    paths = [write_pdms_csv(pdms_curve(model, seed0 + i),
                            tmp_path / f"tau{tau:g}_{i:03d}.csv") for i in range(n)]
    return paths, t


def _assert_a_crossing(call) -> None:
    """t's bound from a recorded t_upper_bound call ((args, kwargs, bound)) is a crossing of
    t's profile (E and the contact re-fitted), to BOUND_LN_TOL in ln t."""
    (prepared, model, base), k, ub = call

    def g(t):
        return tprofile.profile_rss(prepared, model, dict(base, t=t), True, k["onset_held"],
                                     k["z0"], k["window"], k["E0"], k["e_bounds"], None,
                                     k["n_ref"]) - k["rss_min"] - k["thresh"]

    step = math.exp(tprofile.BOUND_LN_TOL)
    assert g(ub / step) <= 0 < g(ub * step), ub


def _spy_steps(real, calls, name):
    """`real` (a function written as steps: the row's fit calls t_upper_bound_steps), each
    call's (args, kwargs, result) recorded in `calls[name]` (a dict) or appended (a list)."""
    def spy(*a, **k):
        got = yield from real(*a, **k)
        if isinstance(calls, dict):
            calls[name] = (a, k, got)
        else:
            calls.append((a, k, got))
        return got
    return spy


def _holds(iv, x) -> bool:
    return iv is not None and iv[0] <= x <= iv[1]


def test_E_of_an_undetermined_t_has_an_interval_that_allows_the_tension(tmp_path):
    """tau = 0.03, r only: the likelihood ratio does not reject t = 0 and E is reported at
    t = 0 (7.5 % above the true E on average). Its interval was the t = 0 fit's, which held
    the true E of none of 270 such curves. Now its lower end is the E of the fit at t's
    bound (E and t trade along a valley: a tension up to the bound fits within the
    threshold, with that E), the upper end the t = 0 fit's; and t's bound is a crossing of
    t's profile, to BOUND_LN_TOL (it was the chord of a 0.46 step in ln t, inside a
    profile curved upward: too low). The fit at the bound is the bound's own last profile
    fit, not made again: its E is e_at_t_bound's there."""
    (path,), t_true = _curves(tmp_path, 0.03, 1, seed0=0)
    calls = {}
    real_e = tprofile.e_at_t_bound

    def spy_e(*a, **k):
        got = real_e(*a, **k)
        calls["e_at_t_bound"] = (a, k, got)
        return got

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tprofile, "e_at_t_bound", spy_e)
        mp.setattr(tprofile, "t_upper_bound_steps",
                   _spy_steps(tprofile.t_upper_bound_steps, calls, "t_upper_bound"))
        row = batch.fit_paths([path], r=R, progress=False, sensitivity=False)[0]
    assert "e_at_t_bound" not in calls  # the bound's profile fit is the fit at the bound
    assert row["error"] is None and row["t_N_per_m"] is None
    assert row["bound"]["parameter"] == "t" and row["model"] == "sneddon (t = 0)"
    lo, hi = row["interval_E_Pa"]
    sn_lo, sn_hi = row["sneddon_interval_E_Pa"]
    assert hi == sn_hi and lo < sn_lo
    assert lo <= E <= hi and not sn_lo <= E <= sn_hi  # the t = 0 interval alone misses it
    assert row["interval_method"]["E"] == "t = 0 fit; lower end: t up to its bound"

    # t's bound: the profile of t (E and the contact re-fitted) crosses its threshold there
    (prepared, model, base), k, ub = calls["t_upper_bound"]
    assert ub == row["bound"]["value"] and ub >= t_true
    _assert_a_crossing(calls["t_upper_bound"])

    # the lower end is the E of that fit at the bound, on a grid of 9 starting contacts too
    from afmfit.fitting.modelfit import fit_model

    e_lo, floor = tprofile.e_at_t_bound(prepared, model, base, t_bound=ub, E0=row["E_Pa"],
                                         e_bounds=k["e_bounds"], onset_held=k["onset_held"],
                                         z0=k["z0"], window=k["window"])
    # the lower end: the lowest of the E at t's bound and the lower end of the fit with t
    # free (tension._e_interval_with_t)
    assert lo <= e_lo and not floor
    assert lo == e_lo or any("the lower end of the fit with t free" in w
                             for w in row["warnings"])
    again = fit_model(prepared, model, {"E": row["E_Pa"]}, dict(base, t=ub), n_grid=9,
                      bounds=k["e_bounds"], start_contact_m=k["z0"], **k["window"])
    assert again.values["E"] == pytest.approx(e_lo, rel=1e-6)
    assert again.rms_N ** 2 * k["n_ref"] == pytest.approx(k["rss_min"] + k["thresh"],
                                                          rel=1e-2)


@pytest.mark.parametrize("tau,seed0", [(0.03, 100), (0.1, 200)])
def test_reported_intervals_hold_the_truth_where_t_is_barely_seen(tmp_path, tau, seed0):
    """40 curves each at tau = 0.03 and 0.1, r only: the interval reported for E holds the
    true E in >= 85 % of them (the t = 0 fit's interval held it in 8 % and 61 % of 300
    curves), and what is reported for t (its interval where t is determined, [0, bound]
    where not) holds the true t in >= 85 % (a determined t rejecting t = 0 by less than
    PROFILE_LR gets the profile-likelihood interval: the linearised one held 68 % of those
    with a ratio of 10-25 at tau = 0.1). At 95 % the chance of fewer than 34 of 40 is 1.4 %;
    the seeds are fixed."""
    paths, t_true = _curves(tmp_path, tau, 40, seed0)
    rows = batch.fit_paths(paths, r=R, progress=False, sensitivity=False)
    assert all(r["error"] is None for r in rows)
    e_hits = sum(_holds(r["interval_E_Pa"], E) for r in rows)
    t_hits = sum(_holds(r["interval_t_N_per_m"], t_true) if r["t_N_per_m"] is not None
                 else (r["bound"]["value"] or 0.0) >= t_true for r in rows)
    assert e_hits >= 34 and t_hits >= 34, (e_hits, t_hits)
    marginal = [r for r in rows if r["t_N_per_m"] is not None
                and r["tension_lr"]["delta_rss_over_s2"] < 100.0]
    assert all(r["interval_method"]["t"] == "profile" for r in marginal)


DATA = __import__("pathlib").Path(__file__).parent / "data"


def test_real_curves_with_t_not_determined():
    """Real files, r = 10 um only, t not determined:

    - spot3: t's bound is a crossing of its profile (the chord had it 3.9 % lower, 6.60e-5
      against 6.86e-5 N/m, before t's ratio carried the residuals' correlation); E's
      interval runs from the E of the fit at the bound, below the t = 0 fit's lower end,
      to the t = 0 fit's upper end;
    - the qi-data curve 0 (a curve the model does not describe, R² 0.42): at t's bound the
      fit runs E to its lower bound, so the curve does not bound E from below: the interval
      starts at 0, and the row says so.
    """
    calls = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tprofile, "t_upper_bound_steps",
                   _spy_steps(tprofile.t_upper_bound_steps, calls, "t_upper_bound"))
        spot = batch.fit_paths([str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force")], r=10e-6,
                               progress=False)[0]
    assert spot["t_N_per_m"] is None and spot["bound"]["value"] == calls[0][2]
    _assert_a_crossing(calls[0])
    lo, hi = spot["interval_E_Pa"]
    assert hi == spot["sneddon_interval_E_Pa"][1] and lo < spot["sneddon_interval_E_Pa"][0]
    assert spot["interval_method"] == {"E": "t = 0 fit; lower end: t up to its bound"}

    qi = batch.fit_paths([str(DATA / "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data")],
                         r=10e-6, progress=False)[0]
    assert qi["t_N_per_m"] is None and qi["bound"]["parameter"] == "t"
    lo, hi = qi["interval_E_Pa"]
    assert lo == 0.0 and hi == qi["sneddon_interval_E_Pa"][1] and lo < qi["E_Pa"] < hi
    assert any("the curve bounds E only from above" in w for w in qi["warnings"])
