"""Curves fitted together give the rows they give alone, to the last bit (issue 11: batches
of curves in one vectorised fit).

:func:`afmfit.fitting.many.fit_many` runs each curve's fit as steps and solves the onset-held
re-fits of the curves waiting at their sensitivity as one batch of the Gauss–Newton engine.
A row must not depend on which other curves share its batch, so every check here is exact
(``==`` on the JSON of the rows, NaN included), on the sample curves and the real files of
tests/data, for the three kinds of fit that make re-fits (r only: E and t found; t given: E
found with the table; t = 0: Sneddon) — and each check first asserts that batches of several
curves were in fact solved, so it cannot pass by solving every curve alone.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from afmfit import batch
from afmfit.curves import load_curves
from afmfit.fitting import FitSettings, many, models, refits, row, stacking
from afmfit.fitting.engine import BATCH_POLICY, gauss_newton
from afmfit.forcetable import analytic

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
FILES = sorted((ROOT / "sample_curves").glob("*.csv")) + [
    DATA / "fmt-jpk-fd_spot3-0192.jpk-force",
    DATA / "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force",
    DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
    DATA / "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data",
    DATA / "fmt-tab-fd_version_0.13.3.tab",
]
SETTINGS = {
    "r only": dict(r=10e-6),
    "t given": dict(r=10e-6, t=0.03),
    "t = 0": dict(r=10e-6, t=0.0),
}


def _curves():
    return [c for f in FILES for c in load_curves(str(f))]


def _plain(rows):
    return [json.dumps(r, sort_keys=True, default=str) for r in rows]


@pytest.fixture
def batch_sizes(monkeypatch):
    """The number of curves in each batch of re-fits solved together."""
    sizes: list[int] = []
    real = refits._solve_plans

    def spy(plans):
        sizes.append(len(plans))
        return real(plans)

    monkeypatch.setattr(refits, "_solve_plans", spy)
    return sizes


class _Sizes(list):
    def __init__(self):
        super().__init__()
        self.errors: list[Exception] = []


@pytest.fixture
def stacked_fits(monkeypatch):
    """The number of problems of each model call shared by several curves' fits (and, in
    `.errors`, what a stacked batch raised other than a singular matrix)."""
    sizes = _Sizes()
    real = stacking._stacked

    def spy(probs, p):
        evaluate = real(probs, p)

        def counted(th, act):
            sizes.append(int(np.sum(act)))
            return evaluate(th, act)
        return counted

    monkeypatch.setattr(stacking, "_stacked", spy)
    real_gn = stacking.gauss_newton

    def gn(*a, **k):  # a batch may fail on a singular matrix, never on a bug of its own
        try:
            return real_gn(*a, **k)
        except np.linalg.LinAlgError:
            raise
        except Exception as exc:
            sizes.errors.append(exc)  # the batch falls back to each alone: rows hide it
            raise

    monkeypatch.setattr(stacking, "gauss_newton", gn)
    return sizes


@pytest.mark.parametrize("name", list(SETTINGS))
def test_curves_fitted_together_give_the_rows_they_give_alone(name, batch_sizes,
                                                              stacked_fits):
    settings = FitSettings(**SETTINGS[name]).with_table()
    curves = _curves()
    alone = [row.fit_one(c, settings) for c in curves]
    batch_sizes.clear()
    assert not stacked_fits  # a curve alone shares nothing
    # the sample curves and the real files mixed, in reverse order, in batches of BATCH_CURVES
    together = many.fit_many(curves[::-1], settings)[::-1]
    if name != "t = 0":  # Sneddon's held re-fits are in closed form: no Gauss–Newton batch
        assert max(batch_sizes) >= 4, batch_sizes
    # the Hertz, Sneddon and table fits of several curves shared model calls
    assert max(stacked_fits) >= 4, stacked_fits
    assert not stacked_fits.errors
    assert sum(r["error"] is None for r in alone) >= len(curves) - 3
    assert _plain(together) == _plain(alone)


def test_a_curve_in_a_batch_of_its_copies_keeps_its_row(batch_sizes):
    """The cheap case a force map is made of (benchmarks/fit_speed.py part 4)."""
    settings = FitSettings(r=50e-9).with_table()
    c = load_curves(str(ROOT / "sample_curves" / "pdms_sharp_tip.csv"))[0]
    alone = row.fit_one(c, settings)
    n = many.BATCH_CURVES + 4
    rows = many.fit_many([c] * n, settings)
    # a batch of BATCH_CURVES curves, one of 4
    assert sorted(batch_sizes)[-2:] == [4, many.BATCH_CURVES]
    assert _plain(rows) == _plain([alone] * n)


def _requests(settings):
    """The RefitRequests of the r-only fits of the sample curves and real files."""
    got = []
    real = refits.held_refits_many

    def spy(reqs):
        got.extend(reqs)
        return real(reqs)

    mp = pytest.MonkeyPatch()
    mp.setattr(refits, "held_refits_many", spy)
    try:
        many.fit_many(_curves(), settings)
    finally:
        mp.undo()
    return got


def _same(a, b):
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


def test_a_batch_that_fails_is_solved_curve_by_curve():
    """One curve whose model cannot be evaluated (NaN forces) makes the stacked batch raise;
    the others then get their own answers, and it gets what it gets alone (None)."""
    reqs = _requests(FitSettings(r=10e-6).with_table())
    assert len(reqs) >= 6
    bad = reqs[0]._replace(d=dataclasses.replace(reqs[0].d,
                                                 f=np.full_like(reqs[0].d.f, np.nan)))
    mixed = [reqs[1], bad, *reqs[2:]]
    assert bad.solve() is None
    got = refits.held_refits_many(mixed)
    assert got[1] is None
    assert all(_same(g, rq.solve()) for g, rq in zip(got, mixed, strict=True))
    assert sum(g is not None for g in got) >= len(mixed) - 2


def test_box_per_problem_equals_the_shared_box():
    """gauss_newton with the bounds given once or one row per problem: the same θ."""
    reqs = _requests(FitSettings(r=10e-6).with_table())
    plan = next(p for rq in reqs if (p := refits._refit_plan(
        rq.d, rq.model, rq.start, rq.fixed, rq.z0, rq.shifts_m, **rq.kw)[0]) is not None)
    th1, ok1 = gauss_newton(plan.stacked, plan.theta, plan.lb, plan.ub, BATCH_POLICY)
    rows_lb = np.broadcast_to(plan.lb, plan.theta.shape).copy()
    rows_ub = np.broadcast_to(plan.ub, plan.theta.shape).copy()
    th2, ok2 = gauss_newton(plan.stacked, plan.theta, rows_lb, rows_ub, BATCH_POLICY)
    assert np.array_equal(th1, th2) and np.array_equal(ok1, ok2)
    # a tighter box for one problem binds that problem only
    tight = rows_ub.copy()
    tight[0] = th1[0] - 0.1 * np.abs(th1[0]) - 1e-3
    th3, _ = gauss_newton(plan.stacked, plan.theta, rows_lb, tight, BATCH_POLICY)
    assert np.all(th3[0] <= tight[0])
    assert np.array_equal(th3[1:], th1[1:])


def test_membrane_contact_radius_of_a_point_does_not_depend_on_the_others():
    """The membrane asymptote's Newton solve stops point by point: a point's a is the same
    alone and among points that take longer (the re-fits of several curves share a call).
    The loop before stopped when every point had (the extra steps of a converged point are
    of order 1e-16, where exp(step) rounds to 1, so it met this too on these points); the
    freeze makes it hold by construction, and this pins it."""
    rng = np.random.default_rng(3)
    D = 10 ** rng.uniform(2, 5, 200)
    d = 10 ** rng.uniform(-4, -0.5, 200)
    together = analytic._membrane_drum_a(d, D)
    alone = np.array([analytic._membrane_drum_a(d[i:i + 1], D[i:i + 1])[0]
                      for i in range(d.size)])
    assert np.array_equal(together, alone)
    # and it solves the drum equation (reference: afmfit.reference.drum_delta)
    from afmfit import reference

    assert np.allclose(reference.drum_delta(together, 1.0, D), d, rtol=1e-12)


def test_files_fitted_in_groups_keep_their_rows_and_a_bad_file_its_own(tmp_path):
    """batch._work_files (a worker's task, a Dask chunk): the curves of small files fitted
    together, an unreadable file in the middle its error row, every row as alone."""
    src = ROOT / "sample_curves"
    paths = []
    for i, name in enumerate(["pdms_sharp_tip.csv", "soft_gel.csv", "noisy.csv"] * 7):
        p = tmp_path / f"c{i:02d}_{name}"
        p.write_bytes((src / name).read_bytes())
        paths.append(str(p))
    broken = tmp_path / "broken.csv"
    broken.write_text("this is not a force curve\n")
    paths.insert(5, str(broken))
    settings = FitSettings(r=10e-6).with_table()
    got = batch._work_files(paths, settings)
    assert len(got) == len(paths)
    assert got[5][0]["error_stage"] == "load" and "broken.csv" in got[5][0]["error"]
    for p, rows in zip(paths, got, strict=True):
        if p == str(broken):
            continue
        assert _plain(rows) == _plain([row.fit_one(c, settings) for c in load_curves(p)])


@pytest.mark.parametrize("kw", [dict(r=10e-6), dict(r=10e-6, t=0.0)])
def test_a_streamed_map_is_fitted_batch_by_batch_as_it_is_read(kw, monkeypatch):
    """A streamed map's curves are held BATCH_CURVES at a time (a constant, whatever the
    size of the map), fitted together, and the rows are those of the curves alone."""
    settings = FitSettings(**kw).with_table()
    four = load_curves(str(DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"))
    curves = four * (many.BATCH_CURVES // len(four) + 2)  # a batch and part of another
    held = []
    real = batch.fit_many

    def spy(cs, s):
        held.append(len(cs))
        return real(cs, s)

    monkeypatch.setattr(batch, "fit_many", spy)
    rows = batch._fit_stream("map", iter(curves), settings, 0, len(curves))
    assert held == [many.BATCH_CURVES, len(curves) - many.BATCH_CURVES]
    assert _plain(rows) == _plain([row.fit_one(c, settings) for c in curves])


def test_a_re_fit_that_raises_costs_only_its_own_curve_its_sensitivity(monkeypatch):
    """An exception the engine does not catch, while one curve's re-fits are set up, is that
    curve's sensitivity error (as when it is fitted alone); the other curves of the batch
    keep their rows."""
    settings = FitSettings(r=10e-6).with_table()
    curves = [c for f in FILES[:5] for c in load_curves(str(f))]
    victim = curves[2].label
    real = refits._refit_plan

    def faulty(d, *a, **k):
        if d.label == victim:
            raise RuntimeError("a bug in the re-fits' set-up")
        return real(d, *a, **k)

    monkeypatch.setattr(refits, "_refit_plan", faulty)
    together = many.fit_many(curves, settings)
    alone = [row.fit_one(c, settings) for c in curves]
    assert _plain(together) == _plain(alone)
    hit = together[2]
    assert hit["error"] is None and "sensitivity" in (hit["errors"] or {})
    assert "a bug in the re-fits" in hit["errors"]["sensitivity"]
    assert all("sensitivity" not in (r["errors"] or {}) for i, r in enumerate(together)
               if i != 2)


def _stack_of(fn_alone, problems):
    """(F, dF/dδ, parts) of `problems` ((δ, params) pairs) stacked, and alone, concatenated."""
    outs = [fn_alone(d, p) for d, p in problems]
    F = np.concatenate([o[0] for o in outs])
    Fd = np.concatenate([o[1] for o in outs])
    parts = {k: np.concatenate([o[2][k] for o in outs]) for k in outs[0][2]}
    return F, Fd, parts


@pytest.mark.parametrize("which", ["table", "table, bonded", "table, t held", "hertz",
                                   "sneddon", "hertz, r fixed", "sneddon, r fixed"])
def test_a_stacked_model_call_gives_each_problem_what_a_call_alone_gives(which):
    """ContactModel.stacked_grad against one contact_grad per problem, bitwise: the table at
    tau inside its grid, below it, above it (membrane asymptote) and at t = 0, at depths
    below its delta_min too, frictionless (one slice) and bonded at a nu between two slices
    (two, weighted), and with t held at each problem's own value (stacked_fixed: the profile
    fits of t's bound); Hertz and Sneddon (elementwise in E and r), with r fitted or fixed."""
    rng = np.random.default_rng(7)
    if which.endswith("r fixed"):
        model = models.get_model(which.split(",")[0])
        names, fixed = ["E"], {"nu": 0.45, "r": 2e-6}
        params = {"E": 10 ** rng.uniform(2, 6, 8)}
    elif which.startswith("table"):
        from afmfit.forcetable import load_table

        model = models.TableModel(load_table())
        names, fixed = ["E", "t"], ({"r": 1e-6, "nu": 0.42, "contact": "bonded"}
                                    if which.endswith("bonded") else
                                    {"r": 1e-6, "nu": 0.5, "contact": "frictionless"})
        if which.endswith("t held"):
            names = ["E"]
            assert model.stacked_fixed == ("t",)
        E = 10 ** rng.uniform(2, 6, 8)
        tau = np.array([3e-5, 1e-4, 0.01, 0.3, 5.0, 200.0, 3e3, 0.0])  # t = tau r E*
        t = tau * 1e-6 * E / 0.75
        params = {"E": E, "t": t}
    else:
        model = models.get_model(which)
        names, fixed = ["E", "r"], {"nu": 0.45}
        params = {"E": 10 ** rng.uniform(2, 6, 8), "r": 10 ** rng.uniform(-7, -5, 8)}
    sizes = rng.integers(0, 60, 8)
    depth = params.get("r", np.full(8, fixed.get("r", 1.0)))
    if which.startswith("table"):  # log-uniform: about a third of the points below
        # the table's delta_min (1e-3), on its linear extension in ln delta
        dls = [np.sort(10 ** rng.uniform(-4, math.log10(0.45), n))[::-1] * depth[k]
               for k, n in enumerate(sizes)]
        assert np.concatenate(dls).min() < model.table.delta[0] * 1e-6
    else:
        dls = [np.sort(rng.uniform(1e-4, 0.45, n))[::-1] * depth[k]
               for k, n in enumerate(sizes)]
    got = model.stacked_grad(np.concatenate(dls), sizes, names, params, fixed)
    assert got is not None
    want = _stack_of(lambda d, k: model.contact_grad(
        d, tuple(names), **{n: float(v[k]) for n, v in params.items()}, **fixed),
        [(d, k) for k, d in enumerate(dls)])
    assert set(got[2]) == set(names)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    for n in names:
        assert np.array_equal(got[2][n], want[2][n], equal_nan=True), n


def test_fits_that_cannot_share_a_model_call_are_solved_each_alone(monkeypatch):
    """A stacked call that raises (here: one curve's fit beyond the table's depth is asked
    for) is evaluated problem by problem: every answer is still the one alone."""
    from afmfit.fitting.engine import FitRequest

    settings = FitSettings(r=10e-6).with_table()
    reqs: list = []
    real = stacking.solve_fit_requests

    def spy(rs):
        reqs.extend(r for r in rs if isinstance(r, FitRequest))
        return real(rs)

    monkeypatch.setattr(stacking, "solve_fit_requests", spy)
    many.fit_many(_curves(), settings)
    monkeypatch.undo()
    table_reqs = [r for r in reqs if isinstance(r.prob.model, models.TableModel)]
    assert len(table_reqs) >= 6
    bad = table_reqs[0].prob
    huge = FitRequest(bad, table_reqs[0].theta0, table_reqs[0].lb, table_reqs[0].ub,
                      table_reqs[0].tol, table_reqs[0].max_iter)
    # a contact point far below the data: depths beyond the table for this problem only
    th = huge.theta0.copy()
    th[-1] = th[-1] + 50.0
    huge = huge._replace(theta0=th, ub=np.maximum(huge.ub, th + 1))
    mixed = [huge, *table_reqs[1:8]]
    alone = [rq.solve() for rq in mixed]
    assert alone[0] is None and sum(a is not None for a in alone) >= 4
    raised = []
    real_grad = models.TableModel.stacked_grad

    def recording(self, *a, **k):
        try:
            return real_grad(self, *a, **k)
        except Exception as exc:
            raised.append(exc)
            raise

    monkeypatch.setattr(models.TableModel, "stacked_grad", recording)
    got = stacking.solve_fit_requests(mixed)
    assert raised  # the stacked call failed, and the fits were evaluated one by one
    for a, b in zip(got, alone, strict=True):
        assert (a is None and b is None) or np.array_equal(a, b)


def test_curves_fitted_together_scan_each_curve_once(monkeypatch):
    """The global Hertz scan of a curve serves its Hertz, Sneddon and main fits even when the
    stages of a batch's curves interleave (fit_many): one scan per curve, copies included
    (no copy gets another's scan for free, so batches of copies time what distinct curves
    cost)."""
    from afmfit.fitting import start

    scanned: list[int] = []
    real = start._hertz_scan_uncached

    def spy(z, f, n1, n2):
        scanned.append(z.size)
        return real(z, f, n1, n2)

    monkeypatch.setattr(start, "_hertz_scan_uncached", spy)
    curves = [c for f in FILES[:3] for c in load_curves(str(f))]
    assert len(curves) >= 3
    rows = many.fit_many(curves, FitSettings(r=50e-9).with_table())
    assert all(not r.get("error") for r in rows)
    assert len(scanned) == len(curves)
    # copies of one curve (the benchmarks' batches) are scanned as distinct curves are
    scanned.clear()
    rows = many.fit_many([curves[0]] * 5, FitSettings(r=50e-9).with_table())
    assert all(not r.get("error") for r in rows)
    assert len(scanned) == 5


def test_onset_guesses_are_found_once_per_segment(monkeypatch):
    """The grid's starting contact points from the onset detectors are found once per
    prepared segment, whichever of its fits (Hertz, Sneddon, the table's with r only) needs
    them first (found again by each, the check fails on these files)."""
    from afmfit.fitting import data as fitdata

    found: list = []  # the segments themselves: alive, so no two share an id
    real = fitdata._onset_guesses_of

    def spy(prepared):
        found.append(prepared)
        return real(prepared)

    monkeypatch.setattr(fitdata, "_onset_guesses_of", spy)
    curves = [c for f in FILES for c in load_curves(str(f))]
    rows = many.fit_many(curves, FitSettings(r=10e-6).with_table())
    assert all(not r.get("error") for r in rows)
    assert found, "no fit needed the grid: the check would be empty"
    assert len({id(p) for p in found}) == len(found) <= len(curves)


def test_the_bounds_of_t_of_distinct_curves_share_their_profile_fits(monkeypatch):
    """r only on the real curves whose t is not determined (spot3, flipsign, the 2x2 map, the
    qi-data curves): the profile fits of their bounds of t walk together in fit_many, and a
    model call serves problems held at different t (each curve's own grid of t), yet every
    row is the one the curve gives alone, to the last bit."""
    paths = [DATA / "fmt-jpk-fd_spot3-0192.jpk-force",
             DATA / "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force",
             DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
             DATA / "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data"]
    curves = [c for p in paths for c in load_curves(str(p))]
    settings = FitSettings(r=10e-6, sensitivity=False).with_table()
    alone = [row.fit_one(c, settings) for c in curves]
    assert sum(r["bound"] is not None and r["bound"]["value"] is not None
               for r in alone) >= 6
    held_ts = []
    real = stacking._stacked

    def spy(probs, p):
        held_ts.append({pr.fixed["t"] for pr in probs if "t" in pr.fixed})
        return real(probs, p)

    monkeypatch.setattr(stacking, "_stacked", spy)
    together = many.fit_many(curves, settings)
    assert max(len(ts) for ts in held_ts) >= 4, held_ts
    assert _plain(together) == _plain(alone)


def test_the_grids_of_distinct_curves_are_one_batch_with_each_its_own_held_t(monkeypatch):
    """r only on real curves whose t is not determined: the grids of starting contact points
    of their fits (profile fits at each curve's own held t, and the joint fits) are solved as
    one batch of the engine in fit_many, and every row is the one the curve gives alone, to
    the last bit (a held t given per point is the same number as given once)."""
    from afmfit.fitting import start

    paths = [DATA / "fmt-jpk-fd_spot3-0192.jpk-force",
             DATA / "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force",
             DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"]
    curves = [c for p in paths for c in load_curves(str(p))]
    settings = FitSettings(r=10e-6, sensitivity=False).with_table()
    alone = [row.fit_one(c, settings) for c in curves]
    batches = []
    real = start._grid_fits

    def spy(stacked, th0, lb, ub):
        got = real(stacked, th0, lb, ub)  # recorded only once it returned: a batch that
        ts = stacked.point_fixed.get("t")  # failed (its grids then alone) does not count
        batches.append((np.unique(ts).size if ts is not None else 0, th0.shape[0]))
        return got

    monkeypatch.setattr(start, "_grid_fits", spy)
    sizes = []
    real_many = start.grids_many

    def many_spy(requests):
        sizes.extend(len(rq.cands) for rq in requests)
        return real_many(requests)

    monkeypatch.setattr(start, "grids_many", many_spy)
    together = many.fit_many(curves, settings)
    # several curves' grids in one engine call, held at different t
    assert max(k for _, k in batches) >= 2 * max(sizes), (batches, sizes)
    assert max(n for n, _ in batches) >= 3, batches
    assert _plain(together) == _plain(alone)


def test_stacked_problems_held_at_their_own_t_equal_each_alone():
    """refits._Stacked.concat with t held at a different value in each part: the cost,
    gradient and Gauss–Newton matrix of each problem are those of its part alone, bitwise."""
    from afmfit.fitting.models import TableModel
    from afmfit.forcetable import load_table

    model = TableModel(load_table())
    d = load_curves(str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force"))[0]
    from afmfit.curves import prepare

    p = prepare(d, "approach")
    z, f = p.tip_position_m, p.force_N
    z0s = np.max(z) - np.array([0.05, 0.1, 0.2]) * np.ptp(z)
    parts = [refits._Stacked(z, f, 1e-10, model, ["E"], np.array([True]), np.array([1.0]),
                             {"r": 10e-6, "nu": 0.5, "t": t}, z0s,
                             [np.ones(z.size, dtype=bool)] * 3) for t in (1e-5, 3e-4, 2e-3)]
    both = refits._Stacked.concat(parts)
    assert set(both.point_fixed) == {"t"} and "t" not in both.fixed
    th = np.log(np.array([[5e3], [2e4], [8e4]] * 3))
    act = np.ones(9, dtype=bool)
    act[4] = False  # a partial active set slices the per-point t with the points
    got = both(th[act], act)
    want = [part(th[3 * i:3 * i + 3], np.ones(3, dtype=bool)) for i, part in enumerate(parts)]
    want = [np.concatenate([w[j] for w in want])[act] for j in range(3)]
    for a, b in zip(got, want, strict=True):
        assert np.array_equal(a, b)
    def other(**held):
        return refits._Stacked(z, f, 1e-10, model, ["E"], np.array([True]), np.array([1.0]),
                               held, z0s, [np.ones(z.size, dtype=bool)] * 3)

    # r is not per problem, and a parameter only some parts hold: such parts cannot share,
    # in either order
    for bad in (other(r=5e-6, nu=0.5, t=1e-5), other(r=10e-6, t=1e-5),
                other(r=10e-6, nu=0.5, t=1e-5, contact="bonded")):
        for pair in ([parts[0], bad], [bad, parts[0]]):
            with pytest.raises(ValueError):
                refits._Stacked.concat(pair)


def test_a_batch_of_grids_that_fails_gives_each_curve_its_grid_alone(monkeypatch):
    """Every batched grid of several curves made to fail: each curve's grid is then solved
    alone, and the rows are those the curves give alone."""
    from afmfit.fitting import start

    paths = [DATA / "fmt-jpk-fd_spot3-0192.jpk-force",
             DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"]
    curves = [c for p in paths for c in load_curves(str(p))]
    settings = FitSettings(r=10e-6, sensitivity=False).with_table()
    alone = [row.fit_one(c, settings) for c in curves]
    real, failed = start._grid_fits, []

    def flaky(stacked, th0, lb, ub):
        if np.ndim(lb) == 2:  # a batch of several curves' grids (alone: one shared box)
            failed.append(th0.shape[0])
            raise np.linalg.LinAlgError("injected")
        return real(stacked, th0, lb, ub)

    monkeypatch.setattr(start, "_grid_fits", flaky)
    together = many.fit_many(curves, settings)
    assert failed
    assert _plain(together) == _plain(alone)
