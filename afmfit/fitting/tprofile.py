"""The profile of t, E and the contact re-fitted at each t: the upper bound of a t the data
do not determine, and the profile-likelihood interval of one they barely determine.

Split from :mod:`afmfit.fitting.intervals` (the intervals of one fit); called by
:mod:`afmfit.fitting.tension`. Method: docs/method/pipeline.md (t identifiability).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from afmfit import reference
from afmfit.errors import AfmfitError

from .data import fit_window
from .steps import answer_alone


def rss_held(prepared, model, params, z0, window) -> tuple[float, int]:
    """RSS of `model` on the curve with the contact held at z0 (no free parameter).

    Parameters
    ----------
    prepared : Prepared
        The curve.
    model : ForceModel or callable
        Force model.
    params : dict
        All its parameters (SI).
    z0 : float
        Contact point [m].
    window : dict
        ``delta_max``, ``delta_min`` [m] (see :func:`fit_window`).

    Returns
    -------
    rss : float
        Residual sum of squares [N²].
    n : int
        Points in the window.
    """
    z, f = prepared.tip_position_m, prepared.force_N
    keep = fit_window(z, z0, window.get("delta_max"), window.get("delta_min"))
    d, f = z0 - z[keep], f[keep]
    pred = np.zeros_like(d)
    m = d > 0
    if np.any(m):
        pred[m] = model(d[m], **params)
    return float(np.sum((pred - f) ** 2)), int(d.size)


def profile_rss(prepared, model, fixed, free_E, onset_held, z0, window, E0,
                 e_bounds=None, accept_rss=None, n_ref=None, solution=None, start_E=None,
                 quick_only=False):
    """RSS [N²] of the fit with t fixed, a point of the profile of t.

    With `n_ref`, the RSS per point times `n_ref` (the main fit's points): a fit whose
    contact point moved has its own window (a depth cap, ``--range``'s ends are measured
    from the contact), and its plain sum, over more or fewer points, would not compare
    with the main fit's: a few points dropped change it by a few σ², the size of the
    threshold it is judged against.

    Parameters
    ----------
    prepared : Prepared
        The curve.
    model : ForceModel or callable
        Force model.
    fixed : dict
        Its fixed parameters, t among them.
    free_E : bool
        Re-fit E (from `E0`, within `e_bounds`, the main fit's), else E is in `fixed`.
    onset_held : bool
        Hold the contact at `z0`, else fit it (started at `z0`).
    z0 : float
        Contact point [m].
    window : dict
        ``delta_max``, ``delta_min`` [m].
    E0 : float
        Start of E [Pa].
    e_bounds : dict, optional
        ``{"E": (lo, hi)}`` [Pa].
    accept_rss : float, optional
        A quick fit, started at (`E0`, `z0`), at most this RSS [N²] on its first window
        skips the grid of starting contact points
        (:func:`~afmfit.fitting.modelfit.fit_model`); if it then ends above it (the window
        moved), the fit is made again with the grid. So a result at or below `accept_rss`
        is a fit that reaches it (the profile's minimum is no higher: the point is below a
        threshold `accept_rss`), and a result above it comes from the grid, as without.
    solution : dict, optional
        With E free, gets the fit's ``E`` [Pa] and ``at_floor`` (E ended on its lower
        bound, below the geometric middle of it and `E0`: :func:`e_at_t_bound`'s test).
    quick_only : bool
        The fit without its grid of starting contact points even above `accept_rss`
        (:func:`~afmfit.fitting.modelfit.fit_model`'s `quick_only`): a result above it is
        then a tentative "above", a result at or below it a verdict as without.
    start_E : float, optional
        E to start from [Pa] instead of `E0` (a neighbouring profile point's: E falls along
        the E–t valley); the contact still starts at `z0`: started from a neighbour's
        contact too, the fits of a profile with two basins (the qi-data curve 1, E on its
        floor in one) changed basin, its bound by 16 % and E's floor verdict with it.

    Returns
    -------
    float
    """
    return answer_alone(profile_rss_steps(prepared, model, fixed, free_E, onset_held, z0,
                                          window, E0, e_bounds, accept_rss, n_ref, solution,
                                          start_E, quick_only))


def profile_rss_steps(prepared, model, fixed, free_E, onset_held, z0, window, E0,
                      e_bounds=None, accept_rss=None, n_ref=None, solution=None,
                      start_E=None, quick_only=False):
    """:func:`profile_rss` as steps (:mod:`afmfit.fitting.steps`): yields its fits' solves,
    so that the profile fits of many curves are solved as batches
    (:func:`afmfit.fitting.many.fit_many`); returns the RSS."""
    from .modelfit import fit_model  # modelfit imports this module

    if window.get("delta_min"):
        prepared, window = _fixed_points(prepared, z0, window)
    if not free_E and onset_held:
        rss, n = rss_held(prepared, model, fixed, z0, window)
        return rss if n_ref is None or n == 0 else rss / n * n_ref
    kw = {"contact_point_m": z0} if onset_held else {"start_contact_m": z0}
    def fit(accept):
        return fit_model(prepared, model, {"E": start_E or E0} if free_E else {}, fixed,
                         n_grid=3, bounds=e_bounds if free_E else None, accept_rss=accept,
                         quick_only=quick_only, statistics=False, as_steps=True, **window,
                         **kw)

    def rss_of(got) -> float:
        n = n_ref if n_ref is not None else got.n_points
        return float(got.rms_N) ** 2 * n

    got = yield from fit(accept_rss)
    rss = rss_of(got)
    if got.accepted and rss > accept_rss:  # kept on its first window, above on its last
        got = yield from fit(None)
        rss = rss_of(got)
    if solution is not None and free_E:
        solution.update(_e_of(got, E0))
    return rss


def _e_of(got, E0: float) -> dict:
    """A profile fit's E [Pa] and whether it ended on its floor (the curve bounds E only from
    above): on its lower bound, and below the geometric middle of that bound and `E0`."""
    e = float(got.values["E"])
    floor = (got.bounds or {}).get("E", (0.0, math.inf))[0]
    return {"E": e, "at_floor": "E" in got.at_bound and e <= math.sqrt(floor * E0)}


def _fixed_points(prepared, z0, window):
    """(the segment cut to the main fit's points, the window without its shallow end): with
    ``--range``'s lower end, the window leaves out 0 < δ < delta_min below each fit's own
    contact point, so a profile fit that moves its contact moved that hole onto other points
    (the ones it fits worst: spot3 with 2 nm gave a profile point 2 % below the main fit's
    minimum, and a bound 12 times that of 0 nm). The profile's points are the main fit's."""

    z = prepared.tip_position_m
    keep = fit_window(z, z0, window.get("delta_max"), window.get("delta_min"))
    cut = dataclasses.replace(prepared, tip_position_m=z[keep], force_N=prepared.force_N[keep])
    return cut, {"delta_max": window.get("delta_max"), "delta_min": None}


#: every how many grid points the coarse pass of :func:`t_upper_bound` looks
BOUND_COARSE = 4


def t_upper_bound(prepared, model, base_fixed, *, free_E, E0, r, nu, onset_held, z0,
                   window, rss_min, thresh, e_bounds=None, failed=None, n_ref=None,
                   solutions=None):
    """Largest t with RSS_profile(t) − RSS_min ≤ `thresh`: the upper bound of an undetermined t.

    On a grid of 36 τ = t/(r E*) from 1e-4 to 1e3 (log spaced), the first point above the
    threshold, the crossing then found between it and the point before, to
    :data:`BOUND_LN_TOL` in ln t (:func:`_refined_crossing`). Found coarse
    to fine: every :data:`BOUND_COARSE`-th point up to the first one above, then the points
    between it and the last one below (the same first crossing as walking the whole grid
    wherever the profile does not cross and cross back between two coarse points; over the
    sample curves and tests/data 203 profile fits instead of 340, tests/test_fast_paths.py).
    A coarse point is first judged by its quick fit alone (``quick_only``): "below" is a
    verdict, "above" tentative; the grid of starting contacts confirms it only when no point
    between it and the last one below crosses (where one does, the coarse point's grid is
    not needed); a coarse point the grid puts below after all continues the walk.
    Keyword arguments as in :func:`profile_rss`; `base_fixed` without t. `failed`: a list
    that gets why, when a profile fit on the way failed. `solutions`: a dict that gets, by
    its t, each profile fit's E and whether it is on its floor (with E free): the one at the
    bound is the fit :func:`e_at_t_bound` would make there. Each profile fit starts E from
    the nearest one made (in ln t), the contact from `z0`.

    Returns
    -------
    float or None
        t [N/m], or None when no crossing is found or a profile fit on the way fails.
    """
    return answer_alone(t_upper_bound_steps(
        prepared, model, base_fixed, free_E=free_E, E0=E0, r=r, nu=nu, onset_held=onset_held,
        z0=z0, window=window, rss_min=rss_min, thresh=thresh, e_bounds=e_bounds,
        failed=failed, n_ref=n_ref, solutions=solutions))


def t_upper_bound_steps(prepared, model, base_fixed, *, free_E, E0, r, nu, onset_held, z0,
                        window, rss_min, thresh, e_bounds=None, failed=None, n_ref=None,
                        solutions=None):
    """:func:`t_upper_bound` as steps (:mod:`afmfit.fitting.steps`): yields its profile
    fits' solves, so that the bounds of many curves walk together and their fits are solved
    as batches (:func:`afmfit.fitting.many.fit_many`); returns the bound."""
    estar = float(reference.reduced_modulus(E0, nu))
    ts = [float(tau * r * estar) for tau in np.geomspace(1e-4, 1e3, 36)]
    gs: dict[int, float] = {}
    # each profile fit's E and whether it is on its floor, by t: E's start of the next one
    # (the nearest made: fewer steps than from the t = 0 fit's E) and, to the caller, the fit
    # at the bound
    fits: dict = {} if solutions is None else solutions

    errors: list[str] = []

    def g_at(t: float, quick_only: bool = False):  # the profile at t less the threshold;
        fixed = dict(base_fixed, t=t)                # AfmfitError. Steps
        if not free_E:
            fixed["E"] = E0
        got: dict = {}
        rss = yield from profile_rss_steps(prepared, model, fixed, free_E, onset_held, z0,
                                           window, E0, e_bounds, rss_min + thresh, n_ref,
                                           solution=got, start_E=_nearest_E(fits, t),
                                           quick_only=quick_only)
        if got:
            fits[t] = got
        return rss - rss_min - thresh

    tentative: dict[int, float] = {}  # quick fits alone above the threshold, by grid index

    def g(i: int, quick_only: bool = False):  # g_at on the grid, each point once. Steps
        if i in gs:
            return gs[i]
        if quick_only and i in tentative:
            return tentative[i]
        try:
            value = yield from g_at(ts[i], quick_only)
        except AfmfitError as exc:
            errors.append(f"the profile fit at t = {ts[i]:.3g} N/m failed ({exc})")
            raise
        if quick_only and value > 0:
            tentative[i] = value  # "above" until the grid of contacts agrees
        else:
            gs[i] = value  # a quick fit at or below the threshold is a verdict
        return value

    def none() -> None:
        if failed is not None and errors:
            failed.append(errors[-1])

    def crossing(i: int):  # steps
        if i == 0:
            return ts[0]
        lt = yield from _refined_crossing_steps(lambda lt: g_at(math.exp(lt)),
                                                math.log(ts[i - 1]), gs[i - 1],
                                                math.log(ts[i]), gs[i], BOUND_LN_TOL)
        return math.exp(lt)

    below = -1
    for c in sorted(set(range(0, len(ts), BOUND_COARSE)) | {len(ts) - 1}):
        try:
            if (yield from g(c, quick_only=True)) <= 0:
                below = c
                continue
            fails_here = False
        except AfmfitError:
            fails_here = True  # the walk would fail here, unless it crosses before
        for i in range(below + 1, c):  # the first crossing lies in (below, c]
            try:
                if (yield from g(i)) > 0:
                    return (yield from crossing(i))
            except AfmfitError:
                return none()
        if fails_here:
            return none()
        try:
            if (yield from g(c)) > 0:  # the grid of contacts agrees: c is above
                return (yield from crossing(c))
        except AfmfitError:
            return none()
        below = c  # below after all: the walk goes on
    return none()

def _nearest_E(fits: dict, t: float) -> float | None:
    """E [Pa] of the profile fit nearest to `t` in ln t (`fits`: t -> its E and at_floor),
    or None."""
    if not fits:
        return None
    return fits[min(fits, key=lambda s: abs(math.log(s / t)))]["E"]


#: the crossing of t's bound is found to this width in ln t (1 %: a bound's own sampling
#: spread is tens of %; until 2026-12-24 it was the chord of the grid step, too low)
BOUND_LN_TOL = 1e-2


def _refined_crossing(g, lo: float, g_lo: float, hi: float, g_hi: float,
                      tol: float = 1e-3) -> float:
    """The zero of `g` between `lo` (g_lo <= 0) and `hi` (g_hi > 0), lo < hi (ln t), to `tol`
    in it: regula falsi with the Illinois halving (the chord alone lands inside the crossing
    of a profile curved upward: t's bound too low). Returned: the bracket's outer side `hi`,
    for a bound the cautious end, and a point where `g` was evaluated (its fit is the one at
    the bound: :func:`t_upper_bound`'s `solutions`); a fit that fails on the way ends it
    there too. `g` a plain function; :func:`_refined_crossing_steps` takes one as steps."""
    def g_steps(x):  # g as steps that need no solve
        yield from ()
        return g(x)

    return answer_alone(_refined_crossing_steps(g_steps, lo, g_lo, hi, g_hi, tol))


def _refined_crossing_steps(g, lo: float, g_lo: float, hi: float, g_hi: float,
                            tol: float = 1e-3):
    """:func:`_refined_crossing` of `g` written as steps (``g(x)`` a generator returning the
    value): yields g's solves, returns the bound's ln t."""
    side = 0
    for _ in range(40):
        if hi - lo <= tol:
            break
        x = hi - g_hi * (hi - lo) / (g_hi - g_lo)
        # keep each step inside the bracket, off its ends by a little of its width
        x = min(max(x, lo + 1e-3 * (hi - lo)), hi - 1e-3 * (hi - lo))
        try:
            gx = yield from g(x)
        except AfmfitError:
            return hi
        if gx > 0:
            hi, g_hi = x, gx
            if side == 1:
                g_lo *= 0.5
            side = 1
        else:
            lo, g_lo = x, gx
            if side == -1:
                g_hi *= 0.5
            side = -1
    return hi

def e_at_t_bound(prepared, model, base_fixed, *, t_bound, E0, e_bounds, onset_held, z0,
                 window) -> tuple[float, bool] | None:
    """E of the fit at t's upper bound (E and, unless `onset_held`, the contact re-fitted): the
    lower end of E's interval for a row whose t the data do not determine.

    With t not determined, t ≤ `t_bound` at 95 %, and E and t trade along a valley, so the
    lowest E the data allow is about that of the best fit at the bound (to the share 1 − |ρ|
    of the half-width, ρ = corr(E, t), where the likelihood is quadratic). The E reported, the
    t = 0 fit's, has the interval of t = 0 alone, which held the true E of none of the curves
    at tau = 0.1 whose t was not determined (benchmarks/joint_coverage.py). (The exact lower
    end, the profile of E with t re-fitted, cost 5 fits of 33 ms on spot3 in a quick timing
    of a first version, not a repo benchmark, and came out higher
    than the t = 0 fit's robust one: its threshold assumes independent residuals.)

    Returns
    -------
    (float, bool) or None
        E [Pa] and whether it ended on its lower bound (the curve does not bound E from
        below); None when the fit fails.
    """
    from .modelfit import fit_model  # modelfit imports this module

    if window.get("delta_min"):
        prepared, window = _fixed_points(prepared, z0, window)
    kw = {"contact_point_m": z0} if onset_held else {"start_contact_m": z0}
    try:
        got = fit_model(prepared, model, {"E": E0}, dict(base_fixed, t=t_bound), n_grid=3,
                        bounds=e_bounds, statistics=False, **window, **kw)
    except AfmfitError:
        return None
    e = _e_of(got, E0)
    return e["E"], e["at_floor"]


#: grid points per decade of :func:`t_profile_interval`, and the width in ln t to which it
#: bisects each crossing (0.1 % in t)
PROFILE_STEPS = 8
PROFILE_LN_TOL = 1e-3


def t_profile_interval(prepared, model, base_fixed, *, t_hat, E0, onset_held, z0, window,
                       rss_min, thresh, t_max, e_bounds=None, n_ref=None, free_E=True,
                       steps=PROFILE_STEPS):
    """The 95 % profile-likelihood interval of a determined t (E re-fitted at each t): the
    interval where its Jacobian one is meaningless, in the membrane limit, where E runs to
    its lower bound and the linearisation spans the whole box.

    From `t_hat` outward on a grid of `steps` t per decade, each side up to its first
    point above the threshold (RSS_profile(t) − RSS_min > `thresh`), the crossing then
    bisected in ln t to :data:`PROFILE_LN_TOL`; the lower side ends at a
    `t_hat`·1e-7 floor, the upper one at `t_max` (the table's τ_max or the fit's bound).
    Keyword arguments as in :func:`profile_rss` (`n_ref`: RSS per point, see there);
    `base_fixed` without t.

    Returns
    -------
    (float or None, float or None)
        The lower and upper end [N/m]; None where no crossing was found before the floor
        or `t_max` (the caller keeps that end of its box), or a profile fit failed.
    """
    ratio = 10.0 ** (1.0 / steps)

    def g(t: float) -> float:
        return profile_rss(prepared, model, dict(base_fixed, t=t), free_E, onset_held, z0,
                           window, E0, e_bounds if free_E else None, rss_min + thresh,
                           n_ref) - rss_min - thresh

    def side(direction: int, limit: float) -> float | None:
        t_in = t_hat  # the profile's minimum: below the threshold
        while True:
            t = t_in * ratio ** direction
            if (direction > 0 and t > limit) or (direction < 0 and t < limit):
                return None
            try:
                above = g(t) > 0
            except AfmfitError:
                return None
            if above:
                return refine(t_in, t)
            t_in = t

    def refine(below: float, above: float) -> float:
        # bisection in ln t to PROFILE_LN_TOL: the chord of one grid step lands inside the
        # crossing of a profile curved like a parabola (6 times too narrow above a minimum
        # at the box's edge), and a window edge can make it jump
        lo, hi = math.log(below), math.log(above)
        while abs(hi - lo) > PROFILE_LN_TOL:
            mid = 0.5 * (lo + hi)
            try:
                inside = g(math.exp(mid)) <= 0
            except AfmfitError:
                break
            lo, hi = (mid, hi) if inside else (lo, mid)
        return float(math.exp(0.5 * (lo + hi)))

    return side(-1, t_hat * 1e-7), side(1, t_max)
