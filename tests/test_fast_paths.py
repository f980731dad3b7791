"""The fast paths of the fit against the exhaustive ones they replace (issue 11, long curves).

Three shortcuts make a long curve (mostly baseline) cost about what a short one does:

- the normal equations (Gauss–Newton, the batched re-fits) of a contact law evaluate the
  model on the points in contact only (the others add a constant to the cost);
- the grid of starting contact points sub-fits all its candidates in one batched
  Gauss–Newton instead of one ``least_squares`` each;
- the Hertz scan of the contact point works in blocks, each on the points it can reach;
- a quick fit of a model proportional to one amplitude (Hertz, Sneddon) that no grid
  candidate beats (each candidate's amplitude sub-fit solved exactly) skips the grid;
- the coarse pass of the Hertz scan runs on every k-th point of a curve longer than
  ``start.SCAN_POINTS`` (the fine pass on every point).

Each is exact in exact arithmetic or stops within the same tolerance, so every row must agree
with the exhaustive path (the shortcuts switched off here: all points, one-by-one grid, the
dense scan) to 1e-4 relative, on real files (the spot3 JPK curve, a QI curve, a force map)
and on long synthetic curves, for Sneddon/Hertz (t = 0), the table with t given and the
table with E and t found.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import pdms_curve, pdms_scene, write_pdms_csv

from afmfit import batch
from afmfit.curves import load_curves
from afmfit.fitting import FitSettings, modelfit, problem, refits, start

DATA = Path(__file__).parent / "data"
#: the issue's tolerance for these shortcuts
RTOL = 1e-4
NUMBERS = ("E_Pa", "t_N_per_m", "hertz_E_Pa", "sneddon_E_Pa", "se_E_Pa", "se_t_N_per_m",
           "rms_N", "r2", "a", "b", "tau")
INTERVALS = ("interval_E_Pa", "interval_t_N_per_m", "sneddon_interval_E_Pa")



def _exhaustive(monkeypatch) -> None:
    monkeypatch.setattr(problem, "is_contact_law", lambda model: False)
    monkeypatch.setattr(refits, "is_contact_law", lambda model: False)
    monkeypatch.setattr(start, "_grid_batched", lambda *a, **k: None)
    # and the grids of several curves not batched either: each alone, one by one
    monkeypatch.setattr(start, "grids_many", lambda requests: [None] * len(requests))
    monkeypatch.setattr(start, "_hertz_profile", start.hertz_profile_dense)
    monkeypatch.setattr(modelfit, "grid_cannot_improve", lambda *a, **k: False)
    monkeypatch.setattr(start, "SCAN_POINTS", 10 ** 9)


def _rows(curves, settings):
    return [batch.fit_one(c, settings) for c in curves]


def _close(a, b, what):
    if a is None or b is None:
        assert a is None and b is None, what
        return
    assert np.isclose(a, b, rtol=RTOL, atol=0.0), f"{what}: {a!r} vs {b!r}"


def _agree(fast, ref, label):
    assert not fast.get("error") and not ref.get("error"), (label, fast.get("error"))
    for k in NUMBERS:
        _close(fast.get(k), ref.get(k), f"{label} {k}")
    for k in INTERVALS:
        a, b = fast.get(k), ref.get(k)
        assert (a is None) == (b is None), f"{label} {k}"
        for x, y in zip(a or [], b or [], strict=True):
            _close(x, y, f"{label} {k}")
    # the contact point to 1e-4 relative and within 1e-3 of its standard error
    _close(fast["contact_point_m"], ref["contact_point_m"], f"{label} contact")
    assert abs(fast["contact_point_m"] - ref["contact_point_m"]) <= \
        1e-3 * ref["se_contact_point_m"], label
    assert fast["n_points"] == ref["n_points"], label
    assert fast["solved_for"] == ref["solved_for"], label
    assert fast["quality"] == ref["quality"], label
    _close((fast.get("bound") or {}).get("value"), (ref.get("bound") or {}).get("value"),
           f"{label} bound")
    sa, sb = fast.get("onset_sensitivity"), ref.get("onset_sensitivity")
    assert (sa is None) == (sb is None), label
    if sa:
        for x, y in zip(sa["value"], sb["value"], strict=True):
            _close(x, y, f"{label} onset sensitivity")


def _compare(monkeypatch, curves, settings, label):
    fast = _rows(curves, settings)
    with monkeypatch.context() as m:
        _exhaustive(m)
        ref = _rows(curves, settings)
    for i, (a, b) in enumerate(zip(fast, ref, strict=True)):
        _agree(a, b, f"{label}[{i}]")


REAL = {
    "spot3": ("fmt-jpk-fd_spot3-0192.jpk-force", None),
    "qi": ("fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data", 2),
    "map": ("fmt-jpk-fd_map2x2_extracted.jpk-force-map", None),
}
SETTINGS = {
    "sneddon": dict(r=10e-6, t=0.0),
    "table_t_given": dict(r=10e-6, t=0.03),
    "table_E_t": dict(r=10e-6),
}


@pytest.mark.parametrize("setting", sorted(SETTINGS))
@pytest.mark.parametrize("name", sorted(REAL))
def test_real_files_agree_with_the_exhaustive_path(monkeypatch, name, setting):
    path, n = REAL[name]
    curves = load_curves(str(DATA / path))[:n]
    _compare(monkeypatch, curves, FitSettings(**SETTINGS[setting]).with_table(),
             f"{name}/{setting}")


@pytest.fixture(scope="module")
def long_curves(tmp_path_factory):
    """Two 2000-point synthetic curves, 90 % baseline: Sneddon (t = 0) and the table at
    tau = 0.5 (the PDMS scene's tension), 0.5 % noise of the deepest force."""
    from conftest import write_synthetic_csv

    from afmfit import reference
    from afmfit.forcetable import load_table

    r, E, nu, k = 5e-6, 20e3, 0.5, 0.05
    Es = float(reference.reduced_modulus(E, nu))
    tab = load_table()
    laws = {"sneddon": lambda d: reference.sneddon_force(d, r, Es),
            "tension": lambda d: tab.force(d, r, E, 0.5 * r * Es, nu)}
    out = {}
    for name, law in laws.items():
        dmax = 0.1 * r
        f_max = float(law(np.array([dmax]))[0])
        p = write_synthetic_csv(tmp_path_factory.mktemp(name) / f"{name}.csv", law,
                                {"spring constant": k, "tip radius": r}, k=k,
                                contact_m=1e-6, approach_range_m=9 * dmax, delta_max_m=dmax,
                                n_points=2000, noise_N=5e-3 * f_max, seed=11)
        out[name] = (load_curves(str(p)), 0.5 * r * Es)
    return out


@pytest.mark.parametrize("law", ["sneddon", "tension"])
def test_long_synthetic_curves_agree_with_the_exhaustive_path(monkeypatch, long_curves, law):
    curves, t_true = long_curves[law]
    for setting in ({"r": 5e-6, "t": 0.0}, {"r": 5e-6, "t": t_true}, {"r": 5e-6}):
        _compare(monkeypatch, curves, FitSettings(**setting).with_table(),
                 f"{law}/{sorted(setting)}")


def test_blocked_hertz_scan_equals_the_dense_one():
    """The blocked scan is the dense formula summed over fewer zeros: equal to rounding."""
    rng = np.random.default_rng(3)
    z = np.linspace(2e-6, 0.0, 2000) + rng.normal(0, 1e-10, 2000)
    f = np.where(z < 4e-7, 3.0 * np.maximum(4e-7 - z, 0) ** 1.5, 0.0) + rng.normal(0, 1e-3,
                                                                                   2000)
    z0s = np.linspace(z.min(), z.max(), 201)
    rss, c = start._hertz_profile(z, f, z0s)
    rss_d, c_d = start.hertz_profile_dense(z, f, z0s)
    # c = Σ g·f / Σ g² sums terms of both signs (baseline noise): rounding is relative to
    # Σ g·|f| / Σ g², not to c, which passes through zero between contact points
    g = np.maximum(z0s[:, None] - z[None, :], 0.0) ** 1.5
    gg = np.einsum("ij,ij->i", g, g)
    with np.errstate(divide="ignore", invalid="ignore"):
        c_scale = np.where(gg > 0, (g @ np.abs(f)) / gg, 0.0)
    assert np.all(np.abs(c - c_d) <= 1e-12 * c_scale)
    assert np.allclose(rss, rss_d, rtol=1e-12, atol=1e-12 * float(np.dot(f, f)))


def test_the_exact_grid_check_of_an_amplitude_model(monkeypatch):
    """Sneddon on the spot3 curve (its quick fit is 0.1 % above the Hertz optimum, so not
    "good"): no candidate's exact E sub-fit is below it, so the grid is skipped; a quick fit
    just above the best candidate's sub-fit would fail the check. The best candidate's exact
    sub-fit is the grid's own batched one to 1e-9."""
    from afmfit.curves import prepare
    from afmfit.fitting import fits
    from afmfit.fitting.models import sneddon_model

    d = prepare(load_curves(str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force"))[0], "approach")
    seen = {}
    real = modelfit.grid_cannot_improve

    def spy(prob, values0, cands, rss_quick):
        out = real(prob, values0, cands, rss_quick)
        seen.update(prob=prob, values0=values0, cands=cands, rss=rss_quick, out=out)
        return out

    monkeypatch.setattr(modelfit, "grid_cannot_improve", spy)
    monkeypatch.setattr(modelfit, "_start_steps", lambda *a, **k: pytest.fail("grid was run"))
    fits.sneddon_E_Pa(d, 10e-6, 0.5)
    assert seen["out"] is True
    prob, values0, cands = seen["prob"], seen["values0"], seen["cands"]
    # the best candidate's exact profile, against the grid's batched E sub-fits
    g = sneddon_model.force(np.array(cands)[:, None] - prob.z[None, :], r=10e-6,
                            E=values0["E"], nu=0.5)
    gain = (g @ prob.f) ** 2 / np.einsum("ij,ij->i", g, g)
    rss_best = float(prob.f @ prob.f - gain.max())
    assert seen["rss"] <= rss_best
    assert not real(prob, values0, cands, rss_best * (1 + 1e-6))
    th = start._grid_batched(prob, values0, cands, *problem._bounds(prob, values0, None,
                                                                      prob.z))
    rss_grid = 2.0 * prob.cost(th) * prob.w ** 2
    assert rss_grid == pytest.approx(rss_best, rel=1e-9)


SAMPLES = sorted((Path(__file__).parent.parent / "sample_curves").glob("*.csv"))


@pytest.mark.parametrize("setting", [{"r": 10e-6}, {"r": 10e-6, "E": 100e3}],
                         ids=["r", "r+E"])
def test_the_step_cap_never_makes_a_fit_worse(monkeypatch, setting):
    """One fit's Gauss-Newton steps capped at engine.SINGLE_MAX_STEP against uncapped steps,
    on the sample curves with r = 10 um (wrong for most: fits that run to a bound, where a
    capped step along a flat direction once ended a fit early at 100x the residual): the
    residual RMS never higher (1e-6), and E and t within 1e-4 where the fit is interior."""
    from afmfit.fitting import engine

    settings = FitSettings(**setting).with_table()
    curves = [load_curves(str(p))[0] for p in SAMPLES]
    capped = _rows(curves, settings)
    monkeypatch.setattr(engine, "SINGLE_MAX_STEP", None)
    free = _rows(curves, settings)
    for c, a, b in zip(curves, capped, free, strict=True):
        assert a["rms_N"] <= b["rms_N"] * (1 + 1e-6), (c.label, a["rms_N"], b["rms_N"])
        if not a["at_bound"] and not b["at_bound"]:
            for k in ("E_Pa", "t_N_per_m"):
                if b.get(k):
                    assert a[k] == pytest.approx(b[k], rel=1e-4), (c.label, k)


def _fit_every_file(*settings_kw) -> None:
    """Fit every curve of the sample curves and tests/data with each of the settings."""
    paths = SAMPLES + sorted(p for p in DATA.iterdir()
                             if not p.name.startswith(("LICENSE", "README")))
    for kw in settings_kw:
        settings = FitSettings(**kw).with_table()
        for p in paths:
            curves, _ = batch.load_file(str(p))
            for c in curves:
                batch.fit_one(c, settings)


def _t_bound_walk(prepared, model, base_fixed, *, free_E, E0, r, nu, onset_held, z0, window,
                  rss_min, thresh, e_bounds=None, accept=True, failed=None, n_ref=None,
                  solutions=None):
    """The upper bound of t by walking the whole τ grid (the reference of the coarse-to-fine
    search): the first grid point above the threshold, interpolated in ln t. `accept`: a
    profile fit below the threshold skips its grid of contact points, as t_upper_bound's
    (False: every profile fit runs it). `solutions` is ignored (the caller's, for the real one)."""
    import math

    from afmfit import reference
    from afmfit.errors import AfmfitError
    from afmfit.fitting import tprofile

    estar = float(reference.reduced_modulus(E0, nu))
    prev_t, prev_g = 0.0, None
    for tau in np.geomspace(1e-4, 1e3, 36):
        t = float(tau * r * estar)
        fixed = dict(base_fixed, t=t)
        if not free_E:
            fixed["E"] = E0
        try:
            g = tprofile.profile_rss(prepared, model, fixed, free_E, onset_held, z0, window,
                                      E0, e_bounds, rss_min + thresh if accept else None,
                                      n_ref) - rss_min - thresh
        except AfmfitError:
            return None
        if g > 0:
            if prev_g is None:
                return t

            def g_at(lt):  # the crossing refined as t_upper_bound refines it
                fx = dict(base_fixed, t=math.exp(lt))
                if not free_E:
                    fx["E"] = E0
                return tprofile.profile_rss(prepared, model, fx, free_E, onset_held, z0,
                                             window, E0, e_bounds,
                                             rss_min + thresh if accept else None,
                                             n_ref) - rss_min - thresh

            return math.exp(tprofile._refined_crossing(g_at, math.log(prev_t), prev_g,
                                                        math.log(t), g,
                                                        tprofile.BOUND_LN_TOL))
        prev_t, prev_g = t, g
    return None


def test_the_coarse_to_fine_bound_of_t_equals_the_walk(monkeypatch):
    """Every upper bound of an undetermined t on the sample curves and tests/data (r only and
    r + E, r = 10 um) equals the whole-grid walk's, to 1e-9 (bitwise until each profile fit
    started E from the nearest one made, a different neighbour in the two orders: the same
    optimum to the solver's tolerance, 1.8e-14 apart at most when written), with fewer
    profile fits on the grid (203 against 340 when written; at most two thirds asserted; the
    fits that refine the crossing, the same for both, not counted). The profile fits below the
    threshold skip their grid of starting contact points (reaching the threshold is all the
    verdict "below" needs):
    the bounds are within 1e-9 of those of a walk whose every fit runs it (2.3e-13 apart
    at most when written)."""
    from afmfit.fitting import tprofile

    # the row's fit calls the steps (t_upper_bound_steps, profile_rss_steps,
    # _refined_crossing_steps); the reference walks the plain functions, which run them
    real = tprofile.t_upper_bound_steps
    fits = {"coarse": 0, "walk": 0, "gridded": 0}
    which = [None]
    real_rss = tprofile.profile_rss_steps

    def counted_rss(*a, **k):
        if which[0] in fits and not refining[0]:  # not the profile fits of t's interval
            fits[which[0]] += 1                   # (tension._t_profile), nor the crossing's
        return (yield from real_rss(*a, **k))

    refining = [False]
    real_refine = tprofile._refined_crossing_steps

    def refine(*a, **k):
        refining[0] = True
        try:
            return (yield from real_refine(*a, **k))
        finally:
            refining[0] = False

    compared = []

    def both(*a, **k):  # batch.fit_one: one curve at a time, so `which` is this curve's
        which[0] = "walk"
        ref = _t_bound_walk(*a, **k)
        which[0] = "gridded"
        full = _t_bound_walk(*a, **k, accept=False)
        which[0] = "coarse"
        got = yield from real(*a, **k)
        which[0] = None
        compared.append((got, ref, full))
        return got

    grids = {"coarse": 0, "walk": 0, "gridded": 0}
    real_start = modelfit._start_steps

    def counted_start(*a, **k):
        if which[0] in grids:
            grids[which[0]] += 1
        return (yield from real_start(*a, **k))

    monkeypatch.setattr(tprofile, "profile_rss_steps", counted_rss)
    monkeypatch.setattr(tprofile, "_refined_crossing_steps", refine)
    monkeypatch.setattr(tprofile, "t_upper_bound_steps", both)
    monkeypatch.setattr(modelfit, "_start_steps", counted_start)
    _fit_every_file({"r": 10e-6}, {"r": 10e-6, "E": 100e3})
    assert len(compared) >= 10 and any(g is not None for g, _, _ in compared)
    for got, ref, full in compared:
        assert (got is None) == (ref is None) == (full is None)
        if got is not None:
            assert got == pytest.approx(ref, rel=1e-9, abs=0)
        if got is not None:
            assert got == pytest.approx(full, rel=1e-9, abs=0)
    assert 3 * fits["coarse"] <= 2 * fits["walk"], fits
    # the fits below the threshold skip the grid: fewer grids than fits, and than the walk
    # whose every fit runs it
    assert grids["walk"] < fits["walk"] and grids["walk"] < grids["gridded"], grids


def test_the_single_problem_engine_equals_the_batched_one_bitwise(monkeypatch):
    """Every one-problem Gauss–Newton fit made while fitting the sample curves and tests/data
    (r only, r = 10 um; and t = 0) ends where the batched engine at K = 1 ends, to the last
    bit, converged or not, or both find the same singular matrix: the single path is the same
    algorithm without the batch bookkeeping (engine.gauss_newton_single)."""
    from afmfit.fitting import engine

    real = engine.gauss_newton_single
    seen = {"fits": 0, "bound": 0, "failed": 0}

    def both(normal, theta0, lb, ub, policy):
        def evaluate(th, act):
            c, g, H = normal(th[0])
            return np.array([c]), g[None], H[None]

        try:
            ref = engine.gauss_newton(evaluate, np.asarray(theta0, float)[None], lb, ub,
                                      policy)
        except np.linalg.LinAlgError:
            ref = None
        try:
            got = real(normal, theta0, lb, ub, policy)
        except np.linalg.LinAlgError:
            assert ref is None
            raise
        assert ref is not None
        assert np.array_equal(got[0], ref[0][0]) and got[1] == bool(ref[1][0])
        seen["fits"] += 1
        seen["bound"] += bool(np.any((got[0] <= lb) | (got[0] >= ub)))
        seen["failed"] += not got[1]
        return got

    monkeypatch.setattr(engine, "gauss_newton_single", both)
    _fit_every_file({"r": 10e-6}, {"r": 10e-6, "t": 0.0})
    # the comparison saw fits that ran to a bound and fits that did not converge
    assert seen["fits"] > 200 and seen["bound"] > 0 and seen["failed"] > 0, seen


def test_median_equals_numpys_bitwise():
    """curves.robust.median against np.median, bit for bit: odd and even sizes, ties, ±inf,
    NaN and signed zeros; and on every array the preprocessing takes medians of (the
    point-to-point steps of z and F, F itself) in every tests/data file."""
    import math

    from afmfit.curves.robust import median

    def same(a):  # the same bits: -0.0 and +0.0 differ, NaN equals NaN
        ref = np.float64(np.median(a)).tobytes()
        got = median(a.copy()), median(a.copy(), overwrite=True)
        return all(np.float64(g).tobytes() == ref or (math.isnan(g) and math.isnan(
            np.median(a))) for g in got)

    rng = np.random.default_rng(7)
    cases = 0
    for n in [*range(1, 40), 399, 400, 2000, 2001]:
        for kind in range(6):
            a = rng.normal(size=n) * 10.0 ** rng.integers(-12, 3)
            if kind == 1:
                a = np.round(a, 1)  # ties
            elif kind == 2:
                a[rng.integers(n)] = np.inf
                a[rng.integers(n)] = -np.inf
            elif kind == 3:
                a[rng.integers(n)] = np.nan
            elif kind == 4:
                a = np.abs(np.diff(np.cumsum(a))) if n > 1 else a
            elif kind == 5:  # signed zeros around the middle
                a = rng.choice([-0.0, 0.0, -1.0, 1.0], size=n)
            assert same(a), (n, kind)
            cases += 1
    real = 0
    for path in sorted(DATA.iterdir()):
        try:
            curves = load_curves(str(path))
        except Exception:  # noqa: BLE001 - not a curve file (the licence, a corrupt sample)
            continue
        for c in curves[:4]:
            for seg in (c.approach, c.retract):
                if seg is None or len(seg) < 3:
                    continue
                for col in ("height_m", "tip_position_m", "force_N"):
                    v = getattr(seg, col)
                    if v is None:
                        continue
                    for a in (v, np.abs(np.diff(v))):
                        assert same(a), (path.name, col)
                        real += 1
    assert cases > 200 and real > 50


def test_a_bound_not_found_says_whether_a_profile_fit_failed(monkeypatch):
    """spot3 with r only: t is not determined and its upper bound is found; when the profile
    fits fail (a model error, monkeypatched), the row has no bound value and its warning
    says which fit failed and why, instead of "not found within the table"."""
    from afmfit.errors import InputError
    from afmfit.fitting import tprofile

    curve = load_curves(str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force"))[0]
    settings = FitSettings(r=10e-6, sensitivity=False).with_table()
    row = batch.fit_one(curve, settings)
    assert row["bound"]["value"] > 0 and any("t ≤" in w for w in row["warnings"])
    real = tprofile.profile_rss_steps

    def failing(prepared, model, fixed, *a, **k):
        if fixed.get("t", 0.0) > 0:
            raise InputError("the model could not be evaluated")
        return (yield from real(prepared, model, fixed, *a, **k))

    monkeypatch.setattr(tprofile, "profile_rss_steps", failing)
    row = batch.fit_one(curve, settings)
    assert row["bound"]["value"] is None
    said = [w for w in row["warnings"] if "no upper bound" in w]
    assert len(said) == 1 and "the profile fit at t = " in said[0]
    assert "could not be evaluated" in said[0] and "within the table" not in said[0]


def test_the_joint_fit_skips_its_grid_when_it_reaches_the_sneddon_optimum(monkeypatch):
    """r only on the real JPK curves (t not determined on each): with the joint E–t fit kept
    when its quick fit reaches the Sneddon fit's RSS (pipeline.JOINT_ACCEPT), fewer grids of
    starting contact points run, and E, t's bound and the contact point are those of the
    fits that run the grid (1e-9, the bound to its crossing's BOUND_LN_TOL;
    benchmarks/joint_accept.py compares curves a sphere does not describe)."""
    from afmfit.fitting import pipeline, tprofile

    paths = [DATA / "fmt-jpk-fd_spot3-0192.jpk-force",
             DATA / "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force"]
    curves = [c for p in paths for c in load_curves(str(p))]
    settings = FitSettings(r=10e-6, sensitivity=False).with_table()
    grids = [0]
    real = start._grid_batched

    def counted(*a, **k):
        grids[0] += 1
        return real(*a, **k)

    monkeypatch.setattr(start, "_grid_batched", counted)
    runs = {}
    for flag in (False, True):
        monkeypatch.setattr(pipeline, "JOINT_ACCEPT", flag)
        grids[0] = 0
        runs[flag] = ([batch.fit_one(c, settings) for c in curves], grids[0])
    (off, n_off), (on, n_on) = runs[False], runs[True]
    assert n_on < n_off, (n_on, n_off)
    for a, b in zip(off, on, strict=True):
        assert a["error"] is None and b["error"] is None
        # t's bound to the width its crossing is found to: the thresholds of the two runs,
        # 1e-10 apart, can end the regula falsi in neighbouring brackets (3e-9 apart on the
        # flipsign curve once the threshold carried t's variance inflation)
        assert abs(math.log(a["bound"]["value"] / b["bound"]["value"])) \
            <= tprofile.BOUND_LN_TOL
        assert b["E_Pa"] == pytest.approx(a["E_Pa"], rel=1e-9)
        assert b["contact_point_m"] == pytest.approx(a["contact_point_m"], rel=1e-9)


def test_with_a_shallow_range_end_no_profile_point_falls_below_the_main_fit(monkeypatch):
    """--range 2nm:0.25r on spot3 (real): the window leaves out 0 < δ < 2 nm below each
    fit's own contact point, so a profile fit of t's bound that moved its contact moved the
    hole onto the points it fitted worst, and came out 2 % below the main fit's minimum,
    which it cannot be (it is the same fit with t held): the bound was 12 times that of
    --range 0:0.25r, with E and the points the same. The profile's points are now the main
    fit's: every profile point is at or above the minimum, and the two bounds agree."""
    from afmfit.fitting import tprofile

    real_bound, real_rss = tprofile.t_upper_bound_steps, tprofile.profile_rss_steps
    seen = []

    def bound(*a, **k):
        seen.append(("min", k["rss_min"]))
        return (yield from real_bound(*a, **k))

    def rss(*a, **k):
        v = yield from real_rss(*a, **k)
        seen.append(("point", v))
        return v

    monkeypatch.setattr(tprofile, "t_upper_bound_steps", bound)
    monkeypatch.setattr(tprofile, "profile_rss_steps", rss)
    spot = str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force")
    rows = {}
    for rg in ("0:0.25r", "2nm:0.25r"):
        seen.clear()
        rows[rg] = batch.fit_paths([spot], r=10e-6, fit_range=rg, progress=False)[0]
        (rss_min,) = [v for kind, v in seen if kind == "min"]
        points = [v for kind, v in seen if kind == "point"]
        assert len(points) >= 3 and min(points) >= rss_min * (1 - 1e-9), rg
    a, b = (rows[rg]["bound"]["value"] for rg in ("0:0.25r", "2nm:0.25r"))
    assert rows["0:0.25r"]["n_points"] == rows["2nm:0.25r"]["n_points"]
    assert b == pytest.approx(a, rel=1e-9)


def _fake_profile(monkeypatch, t_cross: float, wrong_quick: set, calls: list):
    """profile_rss_steps replaced by the profile g = ln(t / t_cross) (RSS less the threshold, in
    units of it), except that the quick fit alone (`quick_only`) reads "above" at the t in
    `wrong_quick` (a local optimum the grid of contacts would beat); each call recorded."""
    from afmfit.fitting import tprofile

    def fake(prepared, model, fixed, free_E, onset_held, z0, window, E0, e_bounds=None,
             accept_rss=None, n_ref=None, solution=None, start_E=None, quick_only=False):
        yield from ()  # steps, as profile_rss_steps: this profile needs no solve
        t = fixed["t"]
        calls.append((t, quick_only))
        g = math.log(t / t_cross)
        if quick_only and any(math.isclose(t, w, rel_tol=1e-12) for w in wrong_quick):
            g = abs(g) + 1.0
        if solution is not None:
            solution.update(E=E0, at_floor=False)
        return 1.0 + g  # rss_min 0, thresh 1

    monkeypatch.setattr(tprofile, "profile_rss_steps", fake)


def test_the_bound_walk_trusts_a_quick_fit_only_where_it_can():
    """t's bound judges a coarse grid point by its quick fit alone first: "below" is final,
    "above" is confirmed with the grid of starting contacts only when no point between it and
    the last one below crosses. On a synthetic profile, (a) a crossing between coarse points
    costs no grid at the coarse point above it, (b) a crossing at a coarse point gets its
    grid, and (c) a coarse point the quick fit alone wrongly puts above, which the grid puts
    below, does not stop the walk: every bound is the crossing of the profile, to
    BOUND_LN_TOL, as the whole-grid walk finds it."""
    from afmfit.fitting import tprofile

    r, nu, E0 = 10e-6, 0.5, 1e4
    estar = E0 / (1 - nu ** 2)
    ts = [float(tau * r * estar) for tau in np.geomspace(1e-4, 1e3, 36)]
    kw = dict(free_E=True, E0=E0, r=r, nu=nu, onset_held=False, z0=0.0, window={},
              rss_min=0.0, thresh=1.0)
    cases = [(math.sqrt(ts[9] * ts[10]), set(), "fine"),        # crosses between 9 and 10
             (math.sqrt(ts[11] * ts[12]), set(), "coarse"),     # crosses between 11 and 12
             (math.sqrt(ts[21] * ts[22]), {ts[12]}, "wrong")]   # 12 wrongly above alone
    for t_cross, wrong, kind in cases:
        calls: list = []
        with pytest.MonkeyPatch.context() as mp:
            _fake_profile(mp, t_cross, wrong, calls)
            ub = tprofile.t_upper_bound(None, None, {}, **kw)
        assert abs(math.log(ub / t_cross)) <= tprofile.BOUND_LN_TOL, (kind, ub, t_cross)
        assert ub >= t_cross  # the bracket's upper side
        gridded_at_12 = any(math.isclose(t, ts[12], rel_tol=1e-12) and not q for t, q in calls)
        assert gridded_at_12 == (kind != "fine"), kind


def test_a_fit_stalled_where_a_point_enters_contact_ends_there(monkeypatch, tmp_path):
    """Seed 1853 of the PDMS scene at τ = 0.5 (benchmarks/fit_speed.py's 1000 simulated
    curves, conftest's helpers; t given, E and the contact found): its quick fit's
    Gauss–Newton steps swing the contact point across one data point (rᵀr is C¹ there, but
    its curvature jumps as the point enters contact, so the Gauss–Newton model overshoots)
    and the step halving stalls with a full step between 1e-4 and 1e-3 in θ. Such a stall
    ends the fit (engine.single_policy's stall_factor) instead of handing it to
    least_squares: no least_squares call, and the stalled θ's cost is at most least_squares'
    from the same start (which stops at the kink by its xtol); the fit still finds E."""
    import dataclasses

    from afmfit.fitting import engine

    model, t = pdms_scene(0.5)
    curve = load_curves(write_pdms_csv(pdms_curve(model, 1853), tmp_path / "sim_1853.csv"))[0]
    real_one, real_single = engine.gauss_newton_one, engine.gauss_newton_single
    stalled, lsq_calls = [], []

    def one(prob, theta0, lb, ub, tol=1e-8, max_iter=25):
        got = real_one(prob, theta0, lb, ub, tol=tol, max_iter=max_iter)
        p = len(theta0)

        def normal(th):
            try:
                return prob.normal(th)
            except engine._NonFinite:
                return math.inf, np.full(p, np.nan), np.full((p, p), np.nan)

        # the stall tolerance before this change (full step <= 1e3 tol) would have failed it
        old = dataclasses.replace(engine.single_policy(tol, max_iter), stall_factor=1e3)
        _, ok_before = real_single(normal, np.asarray(theta0, dtype=float), lb, ub, old)
        if got is not None and not ok_before:
            stalled.append((prob, np.asarray(theta0, dtype=float), lb, ub, got))
        return got

    def no_lsq(*a, **k):
        lsq_calls.append(a)
        return real_lsq(*a, **k)

    real_lsq = engine._least_squares
    monkeypatch.setattr(engine, "gauss_newton_one", one)
    monkeypatch.setattr(engine, "_least_squares", no_lsq)
    row = batch.fit_one(curve, FitSettings(r=50e-9, t=t).with_table())
    assert stalled, "the curve no longer stalls: the test does not exercise the rule"
    assert not lsq_calls
    for prob, theta0, lb, ub, th in stalled:
        span = ub - lb
        x0 = np.clip(theta0, lb + 1e-9 * span, ub - 1e-9 * span)  # as solve_steps starts it
        res = real_lsq(prob, x0, np.ones(theta0.size, dtype=bool), lb, ub, None, 1e-10)
        assert prob.cost(th) <= float(res.cost) * (1 + 1e-12)
    lo, hi = row["interval_E_Pa"]
    assert lo <= 0.13e6 <= hi, row["E_Pa"]


def test_a_start_the_model_cannot_evaluate_skips_least_squares(monkeypatch):
    """The grid's sub-fits of the Chiaro curve (r = 10 um only) start dozens of times where the
    table cannot be evaluated. least_squares stops at such a start at once (flat penalty
    residuals, zero Jacobian), so engine.solve_steps returns it without calling it: the row
    is the one with least_squares called there, to the last bit, and least_squares is
    called only from starts it can evaluate."""
    from afmfit.fitting import engine

    curve = batch.load_file(str(DATA / "fmt-chiaro-txt_AEBP1_Indentation_002.txt"))[0][0]
    settings = FitSettings(r=10e-6).with_table()
    real_lsq, evaluable = engine._least_squares, engine._evaluable
    starts = {"evaluable": 0, "not": 0}

    def counted(prob, x0, *a):
        starts["evaluable" if evaluable(prob, x0) else "not"] += 1
        return real_lsq(prob, x0, *a)

    monkeypatch.setattr(engine, "_least_squares", counted)
    row = batch.fit_one(curve, settings)
    assert starts["not"] == 0 and starts["evaluable"] > 0, starts
    monkeypatch.setattr(engine, "_evaluable", lambda prob, theta: True)  # as before
    old = batch.fit_one(curve, settings)
    assert starts["not"] >= 20, starts
    assert json.dumps(row, sort_keys=True, default=str) == json.dumps(old, sort_keys=True,
                                                                         default=str)
