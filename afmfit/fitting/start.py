"""Start values of a fit: the global Hertz scan of the contact point, initial parameters, the
quick start and the grid of starting contact points."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from afmfit.errors import AfmfitError, InputError

from .data import _Data, _onset_guesses
from .engine import _PENALTY, GNPolicy, _NonFinite, gauss_newton
from .models import as_force_model
from .problem import _Problem, share_key

#: contact points per block of the scan (blocks keep its arrays in the cache)
_SCAN_BLOCK = 32


def _hertz_profile(z, f, z0s):
    """For each contact point in z0s: (RSS, c) of the best ``c·max(z0−z, 0)^1.5``.

    Evaluated in blocks of contact points, each on the points that block can reach
    (z < its largest z0; the others are out of contact for all of them and add only f²).
    """
    z, f, z0s = np.asarray(z, dtype=float), np.asarray(f, dtype=float), np.asarray(z0s)
    ff = float(np.dot(f, f))
    rss, c = np.empty(z0s.size), np.empty(z0s.size)
    order = z0s.argsort(kind="stable")
    with np.errstate(divide="ignore", invalid="ignore"):  # gf / gg where gg = 0 (not kept)
        for lo in range(0, z0s.size, _SCAN_BLOCK):
            idx = order[lo:lo + _SCAN_BLOCK]
            blk = z0s[idx]
            m = z < blk[-1]
            zm, fm = z[m], f[m]
            g = np.maximum(blk[:, None] - zm[None, :], 0.0)
            g *= np.sqrt(g)                                # δ^1.5 (faster than ** 1.5)
            gg = np.einsum("ij,ij->i", g, g)
            gf = g @ fm
            cb = np.where(gg > 0, gf / gg, 0.0)
            rss[idx] = ff - np.where(gg > 0, cb * gf, 0.0)
            c[idx] = cb
    return rss, c


def hertz_profile_dense(z, f, z0s):
    """:func:`_hertz_profile` on every point for every contact point: the reference it is
    checked against (tests/test_fast_paths.py, benchmarks/long_curves.py)."""
    g = np.maximum(z0s[:, None] - z[None, :], 0.0) ** 1.5
    gg = np.einsum("ij,ij->i", g, g)
    gf = g @ f
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(gg > 0, gf / gg, 0.0)
    return float(np.dot(f, f)) - np.where(gg > 0, c * gf, 0.0), c


def _hertz_scan(z, f, n1: int = 201, n2: int = 101, owner=None) -> tuple[float, float]:
    """Global scan of the contact point for Hertz: returns (z0, c), F ≈ c δ^1.5, c > 0.

    `owner`: the Prepared segment the data are from; its fits (Hertz, Sneddon, the main
    model: fit_curve scans the same curve for each) share the scan through its
    :meth:`~afmfit.curves.Prepared.cached`, which names z and f by their bytes. Each fit of
    a curve prepares its own segment, so copies of a curve are each scanned, as distinct
    curves are (the benchmarks' batches of copies time what distinct curves cost)."""
    if owner is None:
        return _hertz_scan_uncached(z, f, n1, n2)
    z, f = np.asarray(z, dtype=float), np.asarray(f, dtype=float)
    key = ("hertz_scan", n1, n2, z.shape, z.tobytes(), f.tobytes())
    return owner.cached(key, lambda: _hertz_scan_uncached(z, f, n1, n2))


#: the coarse pass of the scan runs on every k-th point of a longer curve, k = ⌈n /
#: SCAN_POINTS⌉ (its candidates high in the baseline reach every point: the cost was n × n1/2);
#: the fine pass, around the coarse best, on every point. 500 (2000 until 2026-12-22): the
#: same contact points on every file of the rows check (benchmarks/rows_unchanged.py) and on
#: the 2x2 map's curves, at half the cost for spot3 (benchmarks/long_curves.py --scan-only);
#: tests/test_fast_paths.py checks the fits against scans on every point
SCAN_POINTS = 500


def _hertz_scan_uncached(z, f, n1: int, n2: int) -> tuple[float, float]:
    lo, hi = float(np.min(z)), float(np.max(z))
    z0s = np.linspace(lo, hi, n1)
    k = -(-z.size // SCAN_POINTS)
    rss, c = _hertz_profile(z[::k], f[::k], z0s) if k > 1 else _hertz_profile(z, f, z0s)
    rss = np.where(c > 0, rss, np.inf)
    i = int(np.argmin(rss))
    step = (hi - lo) / (n1 - 1)
    z0s = np.linspace(max(lo, z0s[i] - 2 * step), min(hi, z0s[i] + 2 * step), n2)
    rss, c = _hertz_profile(z, f, z0s)
    rss = np.where(c > 0, rss, np.inf)
    i = int(np.argmin(rss))
    z0 = float(z0s[i])
    if 0 < i < n2 - 1 and np.all(np.isfinite(rss[i - 1:i + 2])):
        # vertex of the parabola through the grid minimum and its neighbours (the fits
        # started from it refine the contact point; kept only if it lowers the RSS)
        r0, r1, r2 = rss[i - 1], rss[i], rss[i + 1]
        den = r0 - 2.0 * r1 + r2
        if den > 0:
            zv = z0 + 0.5 * (z0s[1] - z0s[0]) * (r0 - r2) / den
            rv, cv = _hertz_profile(z, f, np.array([zv]))
            if cv[0] > 0 and rv[0] <= r1:
                return float(zv), float(cv[0])
    return z0, float(c[i])


#: depths of :func:`_noise_depth`, in units of the deepest one (made once: a constant)
_NOISE_DEPTHS = np.logspace(-6, 0, 241)
_NOISE_DEPTHS.flags.writeable = False


def _noise_depth(model, values: Mapping[str, Any], sigma: float, dmax: float) -> float:
    """Depth at which the model force first reaches σ (the noise width as a distance)."""
    dmax = max(float(dmax), 1e-15)
    d = dmax * _NOISE_DEPTHS
    with np.errstate(all="ignore"):
        F = np.asarray(as_force_model(model).force(d, **values), dtype=float)
    ok = np.isfinite(F)
    above = np.flatnonzero(ok & (F >= sigma))
    if above.size == 0:
        return dmax
    k = int(above[0])
    if k == 0:
        return float(d[0])
    # log-log interpolation between d[k-1] and d[k]
    f1, f2 = F[k - 1], F[k]
    if f1 > 0 and f2 > f1:
        w = (math.log(sigma) - math.log(f1)) / (math.log(f2) - math.log(f1))
        return float(math.exp(math.log(d[k - 1]) + w * (math.log(d[k]) - math.log(d[k - 1]))))
    return float(d[k])

def _initial_values(params, fixed, d: _Data, z0h: float, ch: float) -> dict[str, float]:
    """Initial values; None for E / E_star / t is replaced from the Hertz scan."""
    r = params.get("r", fixed.get("r"))
    nu = float(fixed.get("nu", params.get("nu", 0.5)) or 0.5)
    out = {}
    estar = None
    if r is not None and r and ch > 0:
        estar = 0.75 * ch / math.sqrt(float(r))
    for name, v in params.items():
        if v is not None:
            out[name] = float(v)
            continue
        if estar is None:
            raise InputError(
                f"{d.label}: no initial value for '{name}' and no tip radius to estimate one"
            )
        if name == "E":
            out[name] = estar * (1.0 - nu * nu)
        elif name == "E_star":
            out[name] = estar
        elif name == "t":
            out[name] = 0.05 * float(r) * estar
        else:
            raise InputError(f"{d.label}: give an initial value for parameter '{name}'")
    return out

#: a first fit whose reduced chi-square (residuals in units of the baseline noise) is below
#: this is consistent with the noise: the grid of starting contact points is skipped
QUICK_CHI2 = 1.5


def _quick_start(prob: _Problem, values0, z0, lb, ub, rss_hertz, accept_rss=None):
    """One full fit from the best single guess of the contact point: (θ, result, good,
    residual sum of squares [N²]), or None when it cannot be evaluated. Steps
    (:mod:`afmfit.fitting.steps`): yields its solves. `good` is True, False, or
    ``"accepted"`` when only `accept_rss` makes it good.

    "Good": consistent with the noise (reduced chi-square <= :data:`QUICK_CHI2`), or at
    least as good as the global Hertz optimum `rss_hertz` (scan over every contact point),
    or at most the caller's `accept_rss` [N²] (a profile point below its threshold).
    Otherwise the caller checks it against the grid of :func:`_start_steps`
    (:func:`grid_cannot_improve`) or falls back to that grid.
    """
    zlo, zhi = float(np.min(prob.z)), float(np.max(prob.z))
    if not zlo < z0 <= zhi:
        return None
    j = prob.size - 1
    try:
        th0 = np.clip(prob.to_theta(values0, z0), lb, ub)
        if prob.grad is None:  # finite differences: a cheap sub-fit first pays off
            th0, _, _ = prob.solve(th0, lb, ub, hold=(j,),
                                   max_nfev=20 * max(len(prob.names), 1), tol=1e-6)
        th, cost, res = yield from prob.solve_steps(th0, lb, ub)
    except (_NonFinite, ValueError, FloatingPointError, InputError):
        return None
    if not np.isfinite(cost) or cost >= 0.5 * _PENALTY ** 2:
        return None
    dof = max(prob.z.size - prob.size, 1)
    rss = 2.0 * cost * prob.w ** 2
    good = 2.0 * cost / dof <= QUICK_CHI2 or (
        rss_hertz is not None and rss <= rss_hertz * (1.0 + 1e-3))
    if not good and accept_rss is not None and rss <= accept_rss:
        good = "accepted"  # kept for the caller's bar alone
    return th, res, good, rss


def grid_cannot_improve(prob: _Problem, values0, cands, rss_quick: float) -> bool:
    """Whether no grid candidate starts below a fit of residual sum of squares `rss_quick`
    [N²], for a model proportional to one free amplitude (``model.amplitude``, e.g. E of
    Hertz and Sneddon) with the contact point free: at each candidate contact point the
    amplitude's sub-fit of the grid is linear least squares, solved here exactly. The grid
    ranks its candidates by that sub-fit and starts the full fit from the best one; when
    none is below `rss_quick` the quick fit stands. False for any other model.
    """
    amp = getattr(prob.model, "amplitude", None)
    if amp is None or list(prob.names) != [amp] or not prob.contact_free or not cands:
        return False
    unit = float(values0.get(amp) or 0.0)
    if not (unit > 0 and math.isfinite(unit) and math.isfinite(rss_quick)):
        return False
    z0s = np.asarray(cands, dtype=float)
    # only the points some candidate touches: at the others every candidate's force is 0
    # (most of a long curve's window is its baseline)
    reach = prob.z < z0s.max()
    z = prob.z[reach]
    try:
        with np.errstate(all="ignore"):
            g = np.asarray(prob.model.force(z0s[:, None] - z[None, :],
                                            **{amp: unit}, **prob.fixed), dtype=float)
    except (AfmfitError, ValueError, FloatingPointError):
        return False
    if g.shape != (z0s.size, z.size) or not np.all(np.isfinite(g)):
        return False
    f = prob.f
    gg = np.einsum("ij,ij->i", g, g)
    gf = g @ f[reach]
    # the best amplitude is gf/gg when positive, else 0 (a positive parameter)
    gain = np.where((gg > 0) & (gf > 0), gf * gf / np.where(gg > 0, gg, 1.0), 0.0)
    rss_best = float(np.dot(f, f) - gain.max())
    return rss_quick <= rss_best * (1.0 + 1e-9)


def grid_candidates(prob: _Problem, values0, z0h, d: _Data, n_grid: int, extra) -> list:
    """The starting contact points [m] of the grid: `n_grid` around `z0h` (several noise
    depths, at least a tenth of the indentation range either side), `extra` and the onset
    guesses, those inside the data."""
    dmax = max(z0h - float(np.min(prob.z)), 1e-12)
    try:
        dn = _noise_depth(prob.model, {**values0, **prob.fixed}, d.noise, dmax)
    except Exception:  # noqa: BLE001 - a start heuristic only
        dn = 0.05 * dmax
    half = max(5.0 * dn, 0.1 * dmax)
    cands = list(z0h + half * np.linspace(-1.0, 1.0, max(n_grid, 1)))
    if n_grid <= 1:
        cands = [z0h]
    cands += list(extra) + _onset_guesses(d)
    zlo, zhi = float(np.min(prob.z)), float(np.max(prob.z))
    return [float(c) for c in cands if zlo < c <= zhi]


def _start_steps(prob: _Problem, values0, z0h, lb, ub, d: _Data, n_grid: int, extra,
                 cands=None):
    """Robust start: grid of contact points (other parameters sub-fitted), best one.
    `cands`: the grid's contact points when the caller has them (:func:`grid_candidates`).
    Steps (:mod:`afmfit.fitting.steps`): yields the grid's sub-fits as a
    :class:`GridRequest`, so that the grids of many curves are solved as one batch
    (:func:`grids_many`)."""
    if not prob.contact_free:
        return np.clip(prob.to_theta(values0, None), lb, ub)
    if cands is None:
        cands = grid_candidates(prob, values0, z0h, d, n_grid, extra)
    best = (yield GridRequest(prob, values0, cands, lb, ub)) if cands else None
    if best is None:
        best = _grid_one_by_one(prob, values0, cands, lb, ub)
    if best is None:
        raise InputError(f"{d.label}: the model could not be evaluated at any starting point")
    return best


#: the held sub-fits of the grid, all candidates at once: steps of at most 2 in θ, at most
#: 20 accepted steps each, θ to 1e-6 (they only rank the candidates and start the full fit)
GRID_POLICY = GNPolicy(tol=1e-6, max_steps=20, max_passes=60, max_step=2.0,
                       stop_on_small_move=True, stall_factor=1e3)


def _grid_batched(prob: _Problem, values0, cands, lb, ub) -> np.ndarray | None:
    """The grid's sub-fits (contact held at each candidate, the other parameters fitted)
    in one batched Gauss–Newton: θ of the lowest cost, or None when the batch cannot be
    evaluated (the caller then fits the candidates one by one)."""
    if not _grid_batchable(prob):
        return None
    p = len(prob.names)
    try:
        stacked, th0, z0s = _grid_setup(prob, values0, cands, lb, ub)
        th, cost = _grid_fits(stacked, th0, lb[:p], ub[:p])
    except (_NonFinite, AfmfitError, np.linalg.LinAlgError, ValueError, FloatingPointError):
        return None
    return _grid_best(prob, th, cost, z0s)


def _grid_batchable(prob: _Problem) -> bool:
    """Whether the grid's sub-fits can run as one batch (an analytic gradient taking
    parameters per point, and a free parameter besides the contact)."""
    return prob.grad is not None and bool(getattr(prob.model, "array_params", False)) \
        and bool(prob.names)


def _grid_setup(prob: _Problem, values0, cands, lb, ub):
    """(stacked problems, starts, z0s) of the grid's held sub-fits, one per candidate."""
    from .refits import _Stacked  # refits imports the problem module, as this one does

    z0s = np.array(cands, dtype=float)
    stacked = _Stacked(prob.z, prob.f, prob.w, prob.model, prob.names,
                       np.array(prob.log, dtype=bool), np.array(prob.scales, dtype=float),
                       prob.fixed, z0s, [np.ones(prob.z.size, dtype=bool)] * z0s.size)
    return stacked, _grid_starts(prob, values0, cands, lb, ub), z0s


class GridRequest(NamedTuple):
    """A fit's grid of starting contact points (:func:`_grid_batched`'s arguments), as a fit
    written as steps hands it over: the grids of many curves are then solved as one batch
    (:func:`grids_many`)."""

    prob: _Problem
    values0: dict
    cands: list
    lb: np.ndarray
    ub: np.ndarray

    def solve(self) -> np.ndarray | None:
        """θ of the grid's best candidate, or None (as :func:`_grid_batched`), alone."""
        return _grid_batched(self.prob, self.values0, self.cands, self.lb, self.ub)


def _grid_plan(rq: GridRequest):
    """(share key, (stacked problems, starts, lower and upper bounds per row, z0s)) of a
    request's grid, for one batch with other curves' of the same key, or None when it is
    solved alone (no batched grid for its model, or a share key that is not hashable)."""
    prob, values0, cands, lb, ub = rq
    if not _grid_batchable(prob):
        return None
    p = len(prob.names)
    stacked, th0, z0s = _grid_setup(prob, values0, cands, lb, ub)
    shared = set(getattr(prob.model, "stacked_fixed", ()))
    key = share_key(prob.model, prob.names, prob.log,
                    {k: v for k, v in prob.fixed.items() if k not in shared},
                    tuple(sorted(shared & set(prob.fixed))), stacked.grad.__name__)
    if key is None:
        return None
    rows = (z0s.size, p)
    return key, (stacked, th0, np.broadcast_to(lb[:p], rows), np.broadcast_to(ub[:p], rows),
                 z0s)


def grids_many(requests: list[GridRequest]) -> list:
    """The grids of several curves' fits, those that can share a batch solved together.

    Parameters
    ----------
    requests : list of GridRequest

    Returns
    -------
    list
        For each request what ``request.solve()`` returns, to the last bit, or the exception
        it raises (:func:`~afmfit.fitting.steps.answer`): each candidate's sub-fit depends on
        its own row only (:func:`~afmfit.fitting.engine.gauss_newton`; a held t given per
        point is the same number as given once, tests/test_batched_fits.py). A batch that
        fails (a candidate the model cannot evaluate, anything else) is solved request by
        request, as alone.
    """
    with np.errstate(all="ignore"):  # as inside the fits' steps, where the grid ran before
        return _grids_many(requests)


def _grids_many(requests: list[GridRequest]) -> list:
    from .refits import _Stacked
    from .steps import answer

    if len(requests) == 1:
        return [answer(requests[0])]
    out: list = [None] * len(requests)
    groups: dict = {}
    for i, rq in enumerate(requests):
        try:
            got = _grid_plan(rq)
        except Exception:  # noqa: BLE001 - alone, where its own failure is handled
            got = None
        if got is None:
            out[i] = answer(rq)
        else:
            groups.setdefault(got[0], []).append((i, got[1]))
    for members in groups.values():
        if len(members) == 1:
            out[members[0][0]] = answer(requests[members[0][0]])
            continue
        try:
            stacked = _Stacked.concat([pl[0] for _, pl in members])
            th, cost = _grid_fits(stacked, *(np.concatenate([pl[j] for _, pl in members])
                                             for j in (1, 2, 3)))
        except Exception:  # noqa: BLE001 - each alone: one curve's never costs the others
            for i, _ in members:
                out[i] = answer(requests[i])
            continue
        lo = 0
        for i, (*_, z0s) in members:
            k = z0s.size
            out[i] = _grid_best(requests[i].prob, th[lo:lo + k], cost[lo:lo + k], z0s)
            lo += k
    return out


def _grid_best(prob: _Problem, th, cost, z0s) -> np.ndarray | None:
    """θ (with the contact) of the candidate of lowest cost, or None when none is finite."""
    cost = np.where(np.isfinite(cost), cost, np.inf)
    k = int(np.argmin(cost))
    if not np.isfinite(cost[k]):
        return None
    return np.append(th[k], (z0s[k] - prob.zref) / prob.L)


def _grid_starts(prob: _Problem, values0, cands, lb, ub) -> np.ndarray:
    """The grid's sub-fits' starts: the initial values at each candidate, inside the box."""
    p = len(prob.names)
    th0 = np.array([np.clip(prob.to_theta(values0, c), lb, ub)[:p] for c in cands])
    span = ub[:p] - lb[:p]
    pad = np.where(np.isfinite(span), 1e-9 * span, 1e-9)
    return np.clip(th0, lb[:p] + pad, ub[:p] - pad)


def _grid_fits(stacked, th0, lb, ub) -> tuple[np.ndarray, np.ndarray]:
    """The grid's held sub-fits in one batch: (θ, cost) of each candidate."""
    th, _done = gauss_newton(stacked, th0, lb, ub, GRID_POLICY)
    return th, stacked(th, np.ones(th.shape[0], dtype=bool))[0]


def _grid_one_by_one(prob: _Problem, values0, cands, lb, ub) -> np.ndarray | None:
    """The grid's sub-fits one candidate at a time (``least_squares`` with the contact
    held): θ of the lowest cost, or None when none could be evaluated."""
    best = None
    j = prob.size - 1
    nfev = 20 * max(len(prob.names), 1)
    for c in cands:
        th0 = prob.to_theta(values0, c)
        th0 = np.clip(th0, lb, ub)
        try:
            th, cost, _ = prob.solve(th0, lb, ub, hold=(j,), max_nfev=nfev, tol=1e-6)
        except (_NonFinite, ValueError, FloatingPointError, InputError):
            continue
        if best is None or cost < best[1]:
            best = (th, cost)
    return None if best is None else best[0]
