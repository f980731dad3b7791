"""The bounded least-squares engine: one projected Gauss–Newton loop for a batch of problems.

The same loop solves one curve's fit (K = 1) and the K onset-held re-fits of a curve at once;
two :class:`GNPolicy` presets keep the stopping rules each had (see
docs/method/fitting-engine.md). ``scipy.optimize.least_squares`` (Levenberg–Marquardt, then
trust-region reflective) takes over when Gauss–Newton cannot make progress or the model has
no analytic gradient; scipy is imported only then.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from afmfit.errors import AfmfitError

from .steps import answer_alone

#: largest Gauss-Newton step of the batched re-fits in θ (log parameters: e-folds)
_MAX_STEP = 4.0
#: residual returned for parameter values outside the model's range (see :func:`solve`)
_PENALTY = 1e8


class _NonFinite(AfmfitError):
    """The model returned NaN/inf: outside its range or a bad parameter value."""


class _Solved(NamedTuple):
    """What fit_model reads of a least_squares result, for the Gauss-Newton path."""

    success: bool
    message: str


@dataclass(frozen=True)
class GNPolicy:
    """Stopping rules of :func:`gauss_newton`.

    `tol`: a step changing no component of θ by more than this ends a problem (taken without
    evaluating the model again). `max_steps`: accepted steps per problem before it fails;
    `max_passes`: trial rounds of the whole batch (None: unlimited). `max_step`: trust radius
    in θ (None: none). `stop_on_small_move`: an accepted move of at most `tol` also ends a
    problem. `stall_factor`: when the step halving reaches λ < 1e-3, a problem whose full step
    is within ``stall_factor · tol`` counts as converged, else as failed. `chi2_tol`: a full
    (uncapped, feasible) step whose predicted decrease of the cost rᵀr is at most this also
    ends a problem, taken without a model call (residuals in noise units: the step is then
    within sqrt(chi2_tol) standard errors of the optimum in every parameter).
    """

    tol: float
    max_steps: int | None = None
    max_passes: int | None = None
    max_step: float | None = None
    stop_on_small_move: bool = False
    stall_factor: float = 0.0
    chi2_tol: float | None = None


#: trust radius of one fit's Gauss-Newton steps in θ (log parameters: e-folds; the contact
#: point: the z range). The E–t–contact valley of a tension fit sends the first full steps
#: several e-folds past the optimum, each costing halvings. Over every fit of the sample
#: curves and tests/data the cap costs 1.22 times the single fits' model calls
#: (benchmarks/fit_speed.py, part 5), yet it was the fastest in wall time of the caps tried
#: (against none and larger ones; one-off timings of 2026-12-24, not a repo benchmark)
SINGLE_MAX_STEP = 1.0


def single_policy(tol: float, max_iter: int) -> GNPolicy:
    """One warm-started fit: at most `max_iter` accepted steps of at most
    :data:`SINGLE_MAX_STEP`; a stall with a full step of at most 1e4 `tol` ends it.

    A stall (no decrease along the step down to 1/1024 of it) puts the minimum along the
    step within ~1e-3 of it: with the full step <= 1e4 tol (1e-3 in θ for tol = 1e-7), within
    ~1e-6 of θ. Such stalls are those at a data point entering contact (rᵀr is C¹ there but
    its curvature jumps, so the Gauss–Newton model overshoots): over fit_speed's 1000
    simulated curves and tests/data's JPK files (r = 10 µm), the 3 stalls between 1e3 and
    1e4 tol (a one-off count) all ended below the cost of least_squares from the same start
    (tests/test_fast_paths.py checks one).
    """
    return GNPolicy(tol=tol, max_steps=max_iter, max_step=SINGLE_MAX_STEP,
                    stop_on_small_move=True, stall_factor=1e4)


#: the batched onset-held re-fits: 30 trial rounds, steps of at most _MAX_STEP in θ (a
#: re-fit running to a bound walks there in a few accepted steps instead of many halvings);
#: a problem also ends when its full step would lower rᵀr (noise units) by at most 1e-6,
#: i.e. every parameter is within 1e-3 standard errors of its optimum (the re-fits are a
#: diagnostic, shown to a few digits)
BATCH_POLICY = GNPolicy(tol=1e-6, max_passes=30, max_step=_MAX_STEP, chi2_tol=1e-6)

#: (cost, g = Jᵀr, H = JᵀJ) of the problems selected by a boolean mask, at their θ rows
Evaluate = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def _feasible(th, step, lb, ub):
    """Per row, the largest fraction (<= 1) of `step` that keeps θ inside [lb, ub];
    components already on a bound (frozen by the projected step) do not limit it."""
    room = np.full(step.shape, np.inf)
    np.divide(lb - th, step, out=room, where=step < 0)
    np.divide(ub - th, step, out=room, where=step > 0)
    room = np.where(room > 1e-12, room, np.inf)
    return np.minimum(1.0, room.min(axis=1))


def _gn_step(g, H, th, lb, ub, max_step):
    """Projected Gauss-Newton steps (K, p) and whether each is the full (uncapped) step: a
    component on its bound whose descent direction leaves the box is frozen, so a fit that
    runs to a bound converges there."""
    frozen = ((th <= lb + 1e-12) & (g > 0)) | ((th >= ub - 1e-12) & (g < 0))
    if np.any(frozen):
        H = H.copy()
        g = np.where(frozen, 0.0, g)
        fr = frozen[:, :, None] | frozen[:, None, :]
        H[fr] = 0.0
        idx = np.arange(th.shape[1])
        H[:, idx, idx] = np.where(frozen, 1.0, H[:, idx, idx])
    st = np.linalg.solve(H, -g[..., None])[..., 0]
    full = np.ones(st.shape[0], dtype=bool)
    if max_step is not None:
        big = np.abs(st).max(axis=1)
        full = big <= max_step
        st = st * np.minimum(1.0, max_step / np.maximum(big, 1e-300))[:, None]
    return st, full


def _finite_rows(g, H) -> np.ndarray:
    return np.isfinite(g).all(axis=1) & np.isfinite(H).all(axis=(1, 2))


def gauss_newton(evaluate: Evaluate, theta0, lb, ub, policy: GNPolicy):
    """Minimise K least-squares problems of p parameters each within the box [lb, ub].

    Parameters
    ----------
    evaluate : callable
        ``evaluate(theta, active) -> (cost, g, H)`` for the problems selected by the boolean
        mask `active` (K,), at `theta` (one row per active problem, in order): cost ``rᵀr``
        (inf where the model cannot be evaluated), gradient ``Jᵀr`` and Gauss-Newton matrix
        ``JᵀJ``, one row per active problem.
    theta0 : ndarray, shape (K, p)
        Starting points (scaled parameters).
    lb, ub : ndarray, shape (p,) or (K, p)
        Bounds of θ, shared by the K problems or one row each (the re-fits of several
        curves at once: :func:`afmfit.fitting.refits.held_refits_many`).
    policy : GNPolicy
        Stopping rules.

    Returns
    -------
    theta : ndarray, shape (K, p)
    converged : ndarray of bool, shape (K,)

    Notes
    -----
    Each problem's steps, acceptance and stopping depend on its own row only (the passes
    are counted from the common start), so a problem ends at the same θ, to the last bit,
    whichever other problems share the batch, provided `evaluate` computes each row from
    that row alone.

    Raises
    ------
    numpy.linalg.LinAlgError
        If a Gauss-Newton matrix is singular (the caller falls back).
    """
    th = np.array(theta0, dtype=float)
    K = th.shape[0]
    per_row = np.ndim(lb) == 2  # one box per problem: index it with the problems
    cost, g, H = evaluate(th, np.ones(K, dtype=bool))
    live = np.isfinite(cost) & _finite_rows(g, H)  # neither converged nor failed
    done = np.zeros(K, dtype=bool)
    step = np.zeros_like(th)
    alpha = np.ones(K)  # fraction of the step the box allows (clipping would turn it)
    pred = np.full(K, np.inf)  # predicted decrease of the cost by a full step, else inf
    # the step was capped by the trust radius or shortened by the box: a small move along it
    # is not convergence (a flat, ill-determined component capped the others to nothing)
    limited = np.zeros(K, dtype=bool)
    _new_steps(np.flatnonzero(live), step, alpha, pred, g, H, th, lb, ub, policy.max_step,
               limited, per_row)
    lam = np.ones(K)  # step fraction, halved on each rejection (powers of 2: exact)
    n_acc = np.zeros(K, dtype=int)
    tol = policy.tol
    passes = 0
    while live.any() and (policy.max_passes is None or passes < policy.max_passes):
        passes += 1
        smax = np.abs(step).max(axis=1)
        small = live & (smax <= tol)  # converged: the last step taken without a model call
        if policy.chi2_tol is not None:
            small |= live & (pred <= policy.chi2_tol)
        if small.any():
            th[small] = np.clip(th[small] + step[small], *_box(lb, ub, small, per_row))
            done |= small
            live &= ~small
        a = np.flatnonzero(live)
        if not a.size:
            break
        tr = np.clip(th[a] + (lam[a] * alpha[a])[:, None] * step[a], *_box(lb, ub, a, per_row))
        ca, ga, Ha = evaluate(tr, live)
        # every live problem at once (each row its own; the order of rows changes nothing)
        acc = ca <= cost[a] * (1.0 + 1e-12)
        ka, ja = a[acc], np.flatnonzero(acc)
        moved = np.abs(tr[ja] - th[ka]).max(axis=1)
        th[ka], cost[ka], g[ka], H[ka], lam[ka] = tr[ja], ca[ja], ga[ja], Ha[ja], 1.0
        n_acc[ka] += 1
        stop = (moved <= tol) & ~limited[ka] if policy.stop_on_small_move else \
            np.zeros(ka.size, dtype=bool)
        ended = ~stop & ~_finite_rows(ga[ja], Ha[ja])
        if policy.max_steps is not None:
            ended |= ~stop & (n_acc[ka] >= policy.max_steps)
        done[ka[stop]] = True
        live[ka[stop | ended]] = False
        upd = ka[~stop & ~ended]
        kr = a[~acc]
        conv = lam[kr] * smax[kr] <= tol  # no better point within tol: converged (at a bound)
        done[kr[conv]] = True
        live[kr[conv]] = False
        kh = kr[~conv]
        lam[kh] *= 0.5
        stalled = kh[lam[kh] < 1e-3]
        if stalled.size:
            done[stalled] = bool(policy.stall_factor) & (
                smax[stalled] <= policy.stall_factor * tol)
            live[stalled] = False
        _new_steps(upd, step, alpha, pred, g, H, th, lb, ub, policy.max_step, limited,
                   per_row)
    return th, done


def _box(lb, ub, sel, per_row: bool):
    """The bounds of the problems `sel` (a mask or indices): their rows, or the shared box."""
    return (lb[sel], ub[sel]) if per_row else (lb, ub)


def _new_steps(idx, step, alpha, pred, g, H, th, lb, ub, max_step, limited,
               per_row: bool = False) -> None:
    """Gauss-Newton steps, their feasible fractions, for full steps the predicted decrease
    of the cost, and whether each step is limited (capped or shortened by the box), for the
    problems `idx` (in place)."""
    if idx.size:
        lb, ub = _box(lb, ub, idx, per_row)
        st, full = _gn_step(g[idx], H[idx], th[idx], lb, ub, max_step)
        step[idx] = st
        alpha[idx] = a = _feasible(th[idx], st, lb, ub)
        # rᵀr − |r + J s|² = −2 gᵀs − sᵀHs (frozen components have s = 0)
        dec = -2.0 * np.einsum("kp,kp->k", g[idx], st) - np.einsum("kp,kpq,kq->k", st,
                                                                    H[idx], st)
        pred[idx] = np.where(full & (a >= 1.0), dec, np.inf)
        limited[idx] = ~full | (a < 1.0)


def _gn_step_one(g, H, th, lb, ub, max_step):
    """:func:`_gn_step` of one problem (1-D `g`, `th`): the same operations on the same
    values, without the batch axis."""
    frozen = ((th <= lb + 1e-12) & (g > 0)) | ((th >= ub - 1e-12) & (g < 0))
    if frozen.any():
        H = H.copy()
        g = np.where(frozen, 0.0, g)
        H[frozen[:, None] | frozen[None, :]] = 0.0
        idx = np.arange(th.size)
        H[idx, idx] = np.where(frozen, 1.0, H[idx, idx])
    st = np.linalg.solve(H[None], -g[None, :, None])[0, :, 0]
    if max_step is None:
        return st, True
    big = float(np.abs(st).max())
    return st * min(1.0, max_step / max(big, 1e-300)), big <= max_step


def _feasible_one(th, step, lb, ub) -> float:
    """:func:`_feasible` of one problem."""
    room = np.full(step.shape, np.inf)
    np.divide(lb - th, step, out=room, where=step < 0)
    np.divide(ub - th, step, out=room, where=step > 0)
    room = np.where(room > 1e-12, room, np.inf)
    return min(1.0, float(room.min()))


def gauss_newton_single(normal, theta0, lb, ub, policy: GNPolicy):
    """:func:`gauss_newton` for one problem (K = 1), without the batch bookkeeping.

    Same steps, acceptance and stopping rules, in the same floating-point operations, so the
    same θ to the last bit (tests/test_fast_paths.py); without the batch axis's masks and
    index arrays, which were most of a warm-started fit's cost. The predicted decrease
    (`chi2_tol`) is not supported: the batched re-fits, which use it, stay on
    :func:`gauss_newton`.

    Parameters
    ----------
    normal : callable
        ``normal(theta) -> (cost, g, H)`` (``cost = inf`` or non-finite g, H where the model
        cannot be evaluated).
    theta0, lb, ub : ndarray, shape (p,)
    policy : GNPolicy
        With ``chi2_tol = None``.

    Returns
    -------
    theta : ndarray, shape (p,)
    converged : bool

    Raises
    ------
    numpy.linalg.LinAlgError
        If a Gauss-Newton matrix is singular.
    """
    if policy.chi2_tol is not None:
        raise ValueError("gauss_newton_single: chi2_tol needs gauss_newton")
    th = np.array(theta0, dtype=float)
    cost, g, H = normal(th)
    if not (math.isfinite(cost) and np.isfinite(g).all() and np.isfinite(H).all()):
        return th, False
    tol, max_step = policy.tol, policy.max_step
    step, full = _gn_step_one(g, H, th, lb, ub, max_step)
    alpha = _feasible_one(th, step, lb, ub)
    limited = not full or alpha < 1.0
    lam, n_acc, passes = 1.0, 0, 0
    while policy.max_passes is None or passes < policy.max_passes:
        passes += 1
        smax = float(np.abs(step).max())
        if smax <= tol:  # converged: the last step taken without a model call
            return np.clip(th + step, lb, ub), True
        tr = np.clip(th + (lam * alpha) * step, lb, ub)
        ca, ga, Ha = normal(tr)
        if ca <= cost * (1.0 + 1e-12):  # accepted
            moved = float(np.abs(tr - th).max())
            th, cost, g, H, lam = tr, ca, ga, Ha, 1.0
            n_acc += 1
            if policy.stop_on_small_move and moved <= tol and not limited:
                return th, True
            if not (np.isfinite(ga).all() and np.isfinite(Ha).all()) or (
                    policy.max_steps is not None and n_acc >= policy.max_steps):
                return th, False
            step, full = _gn_step_one(g, H, th, lb, ub, max_step)
            alpha = _feasible_one(th, step, lb, ub)
            limited = not full or alpha < 1.0
        elif lam * smax <= tol:  # no better point within tol: converged (at a bound)
            return th, True
        else:
            lam *= 0.5
            if lam < 1e-3:  # stalled
                return th, bool(policy.stall_factor and smax <= policy.stall_factor * tol)
    return th, False


def gauss_newton_one(prob, theta0, lb, ub, tol: float = 1e-8, max_iter: int = 25):
    """:func:`gauss_newton_single` on one warm-started problem with an analytic gradient.

    One model-and-gradient evaluation per iteration (``least_squares`` evaluates the model
    and its Jacobian separately and, started this close, spends most of its time in set-up).
    Returns θ, or None when it cannot make progress (the caller then uses :func:`solve`'s
    ``least_squares``).
    """
    p = len(theta0)

    def normal(th):
        try:
            return prob.normal(th)
        except _NonFinite:
            return math.inf, np.full(p, np.nan), np.full((p, p), np.nan)

    try:
        th, ok = gauss_newton_single(normal, np.asarray(theta0, dtype=float), lb, ub,
                                     single_policy(tol, max_iter))
    except np.linalg.LinAlgError:
        return None
    return th if ok else None


def central_jacobian(fun, theta, lb, ub, rel=1e-5):
    """Central-difference Jacobian of `fun` at `theta`, the steps kept within [lb, ub]."""
    n = theta.size
    cols = []
    for i in range(n):
        h = rel * max(1.0, abs(theta[i]))
        up = min(theta[i] + h, ub[i])
        dn = max(theta[i] - h, lb[i])
        tu, td = theta.copy(), theta.copy()
        tu[i], td[i] = up, dn
        cols.append((fun(tu) - fun(td)) / (up - dn))
    return np.column_stack(cols)


def _evaluable(prob, theta) -> bool:
    """Whether `prob`'s residuals can be computed at θ (what :func:`_least_squares`'s
    residual function replaces by the penalty when not)."""
    try:
        prob.resid(theta)
    except (_NonFinite, AfmfitError):
        return False
    return True


def _least_squares(prob, x0, free, lb, ub, max_nfev, tol):
    """scipy's least_squares on the free components: LM first (with a gradient), else TRF."""
    from scipy.optimize import least_squares

    n_res = prob.z.size

    def fun(x):
        th = x0.copy()
        th[free] = x
        try:
            return prob.resid(th)
        except (_NonFinite, AfmfitError):
            # outside the model's range (e.g. a table's tau or delta/r): a huge, flat
            # residual makes the trust region reject the step instead of aborting
            return np.full(n_res, _PENALTY)

    jac: Any = "2-point"
    if prob.grad is not None:
        def jac(x):
            th = x0.copy()
            th[free] = x
            try:
                return prob.jac(th)[:, free]
            except (_NonFinite, AfmfitError):
                return np.zeros((n_res, int(free.sum())))

    res = None
    if prob.grad is not None:
        # Levenberg-Marquardt (MINPACK) first: a third of the overhead of the trust-region
        # reflective method; kept only if it ends inside the bounds
        try:
            res = least_squares(fun, x0[free], method="lm", jac=jac, x_scale=1.0,
                                xtol=tol, ftol=tol, gtol=tol,
                                max_nfev=None if max_nfev is None else 2 * max_nfev)
        except ValueError:
            res = None
        if res is not None and not (np.all(res.x >= lb[free]) and np.all(res.x <= ub[free])
                                    and res.cost < 0.5 * _PENALTY ** 2 * 1e-3):
            res = None
    if res is None:
        res = least_squares(
            fun, x0[free], bounds=(lb[free], ub[free]), method="trf", jac=jac,
            x_scale=1.0, xtol=tol, ftol=tol, gtol=tol, max_nfev=max_nfev,
        )
    return res


class FitRequest(NamedTuple):
    """One warm-started Gauss–Newton fit (:func:`gauss_newton_one`'s arguments), as a fit
    written as steps hands it over (:func:`solve_steps`): the fits of many curves are then
    solved as one batch (:func:`afmfit.fitting.stacking.solve_fit_requests`)."""

    prob: Any
    theta0: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    tol: float
    max_iter: int

    def solve(self):
        """θ, or None (as :func:`gauss_newton_one`), of this fit alone."""
        return gauss_newton_one(self.prob, self.theta0, self.lb, self.ub, tol=self.tol,
                                max_iter=self.max_iter)


def solve(prob, theta0, lb, ub, hold=(), max_nfev=None, tol=1e-10):
    """Minimise `prob`'s residuals over the components of θ not in `hold`, within [lb, ub].

    Parameters
    ----------
    prob : afmfit.fitting.problem._Problem
        Residuals and Jacobian in the scaled parameters θ.
    theta0 : ndarray
        Start (moved inside the bounds by 1e-9 of their span).
    lb, ub : ndarray
        Bounds of θ.
    hold : sequence of int
        Components held at their start values.
    max_nfev : int, optional
        Evaluation budget of ``least_squares``.
    tol : float
        Tolerance (``xtol = ftol = gtol``; Gauss-Newton uses max(tol, 1e-7) in θ).

    Returns
    -------
    tuple
        ``(theta, cost, result)``: cost ``½ rᵀr``; `result` has ``success`` and ``message``
        (None when nothing was free).
    """
    return answer_alone(solve_steps(prob, theta0, lb, ub, hold, max_nfev, tol))


def solve_steps(prob, theta0, lb, ub, hold=(), max_nfev=None, tol=1e-10):
    """:func:`solve` as steps (:mod:`afmfit.fitting.steps`): yields its Gauss–Newton fit as
    a :class:`FitRequest`, returns ``(theta, cost, result)``."""
    theta0 = np.asarray(theta0, dtype=float)
    free = np.array([i not in hold for i in range(theta0.size)])
    if not free.any():
        return theta0.copy(), prob.cost(theta0), None
    span = ub - lb
    pad = np.where(np.isfinite(span), 1e-9 * span, 1e-9)
    x0 = np.minimum(np.maximum(theta0, lb + pad), ub - pad)  # np.clip without its wrapper
    if prob.grad is not None and not hold:
        # analytic gradient: Gauss-Newton first (one model call per iteration); θ to 1e-7
        # (E to 1e-7 relative, the contact to 1e-7 of the z range) is far below the
        # statistical errors; the contact point makes convergence only linear
        th = yield FitRequest(prob, x0, lb, ub, max(tol, 1e-7), 60)
        if th is not None:
            r = prob.resid(th)
            return th, 0.5 * float(r @ r), _Solved(True, "Gauss-Newton converged")
    if not _evaluable(prob, x0):
        # least_squares stops at once where the model cannot be evaluated (its residuals
        # there are the flat _PENALTY, its Jacobian zero: 'gtol'), at x0 and that cost; the
        # grids of real curves start many of their sub-fits so
        return x0.copy(), 0.5 * prob.z.size * _PENALTY ** 2, _Solved(
            False, "the model cannot be evaluated at the start")
    res = _least_squares(prob, x0, free, lb, ub, max_nfev, tol)
    th = x0.copy()
    th[free] = res.x
    return th, float(res.cost), res
