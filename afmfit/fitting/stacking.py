"""The warm-started fits of many curves as one batch of the Gauss–Newton engine.

:func:`solve_fit_requests` takes the :class:`~afmfit.fitting.engine.FitRequest` s that fits
written as steps hand over (:func:`afmfit.fitting.many.fit_many`) and solves those that share
a policy together: one :func:`~afmfit.fitting.engine.gauss_newton` over their problems (each
its own box of θ), the normal equations of each problem from its own points and parameters.
A problem's steps, acceptance and stopping depend on its own row only, so each answer is the
one ``request.solve()`` gives alone, to the last bit (tests/test_batched_fits.py); a batch
that fails anywhere (a singular matrix) is solved request by request.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from afmfit.errors import AfmfitError

from .engine import FitRequest, _NonFinite, gauss_newton, single_policy
from .problem import share_key
from .steps import answer

__all__ = ["solve_fit_requests"]

#: the most fits solved as one batch
MAX_BATCH_FITS = 64


def solve_fit_requests(requests: list[FitRequest]) -> list[Any]:
    """For each request what ``request.solve()`` returns (θ or None), or the exception it
    raises; those with the same tolerance, iteration limit and number of parameters solved
    as one batch.

    Parameters
    ----------
    requests : list of FitRequest

    Returns
    -------
    list
    """
    out: list[Any] = [None] * len(requests)
    groups: dict[tuple, list[int]] = {}
    for i, rq in enumerate(requests):
        # the same policy; and the same model call where the problems can share one
        key = (float(rq.tol), int(rq.max_iter), int(np.size(rq.theta0)),
               _share_key(rq.prob))
        groups.setdefault(key, []).append(i)
    for idx in groups.values():
        for lo in range(0, len(idx), MAX_BATCH_FITS):
            part = idx[lo:lo + MAX_BATCH_FITS]
            if len(part) == 1:
                out[part[0]] = answer(requests[part[0]])
                continue
            for i, got in zip(part, _solve_together([requests[i] for i in part]),
                              strict=True):
                out[i] = got
    return out


def _one_by_one(probs, p: int):
    """evaluate(th, act) of the engine: each problem's :meth:`_Problem.normal`, as
    :func:`~afmfit.fitting.engine.gauss_newton_one` evaluates it alone."""
    def evaluate(th, act):
        rows = np.flatnonzero(act)
        cost = np.empty(rows.size)
        g = np.empty((rows.size, p))
        H = np.empty((rows.size, p, p))
        for j, k in enumerate(rows):
            try:
                cost[j], g[j], H[j] = probs[k].normal(th[j])
            except _NonFinite:  # as gauss_newton_one's own evaluation
                cost[j], g[j], H[j] = math.inf, np.nan, np.nan
        return cost, g, H
    return evaluate


def _share_key(prob):
    """Problems with equal keys can share one model call: a contact law's normal equations,
    the same model, parameters, scaling kinds, contact freedom and fixed values, but for
    those the model takes per problem (:attr:`ContactModel.stacked_fixed`: which of them are
    held is part of the key, their values are not)."""
    if not prob.contact_only:
        return None
    per = _per_problem(prob)
    fixed = {k: v for k, v in prob.fixed.items() if k not in per}
    return share_key(prob.model, prob.names, prob.log, fixed, prob.contact_free, per)


def _per_problem(prob) -> tuple[str, ...]:
    """The held parameters of `prob` its model's stacked call takes per problem."""
    return tuple(k for k in getattr(prob.model, "stacked_fixed", ()) if k in prob.fixed)


def _stacked(probs, p: int):
    """evaluate(th, act) of the engine with one model call for all the problems
    (:meth:`ContactModel.stacked_grad`), each problem's sums by the same BLAS calls as
    :meth:`_Problem.normal` on its own rows: the same numbers, to the last bit. A call the
    model cannot stack, or that raises, is evaluated problem by problem."""
    alone = _one_by_one(probs, p)
    first = probs[0]
    model, names, contact_free = first.model, list(first.names), first.contact_free
    per = _per_problem(first)  # held per problem: into the call's per-problem values
    shared_fixed = {k: v for k, v in first.fixed.items() if k not in per}
    held = {k: np.array([float(pr.fixed[k]) for pr in probs]) for k in per}
    logs = np.array(first.log, dtype=bool)
    scales = np.array([pr.scales for pr in probs], dtype=float)

    def evaluate(th, act):
        rows = np.flatnonzero(act)
        vals, z0s, masks, dls = [], [], [], []
        for j, k in enumerate(rows):
            v, z0 = probs[k].from_theta(th[j])
            m = probs[k].z < z0  # δ = z0 − z > 0
            vals.append([v[n] for n in names])
            z0s.append(z0)
            masks.append(m)
            dls.append(z0 - probs[k].z[m])
        sizes = np.array([d.size for d in dls], dtype=np.intp)
        V = np.array(vals, dtype=float).reshape(rows.size, len(names))
        dl = np.concatenate(dls) if dls else np.zeros(0)
        if dl.size:
            try:
                with np.errstate(all="ignore"):
                    got = model.stacked_grad(
                        dl, sizes, names, {**{n: V[:, i] for i, n in enumerate(names)},
                                           **{k: v[rows] for k, v in held.items()}},
                        shared_fixed)
            except AfmfitError:
                got = None
            if got is None:
                return alone(th, act)
            pred, Fd, parts = got
        cost = np.empty(rows.size)
        g = np.zeros((rows.size, p))
        H = np.zeros((rows.size, p, p))
        if dl.size:
            # the factors of _Problem.normal: the value (log parameters) or the scale
            fac = np.repeat(np.where(logs, V, scales[rows]), sizes, axis=0)
            J = np.empty((dl.size, p))
            for i, n in enumerate(names):
                J[:, i] = parts[n] * fac[:, i]
            if contact_free:
                J[:, -1] = Fd * np.repeat([probs[k].L for k in rows], sizes)
            w = np.repeat([probs[k].w for k in rows], sizes)
            f = np.concatenate([probs[k].f[m] for k, m in zip(rows, masks, strict=True)])
            r = (pred - f) / w
            J /= w[:, None]
        a = 0
        for j, k in enumerate(rows):
            pr, n = probs[k], int(sizes[j])
            if not n:  # nothing in contact: a flat cost (as _Problem.normal)
                cost[j] = float(np.sum(pr._fw2))
                continue
            pr.nfev += 1
            rk, Jk = r[a:a + n], J[a:a + n]
            a += n
            rr, Hk = float(rk @ rk), Jk.T @ Jk
            if not (math.isfinite(rr) and np.isfinite(Hk.diagonal()).all()):
                cost[j], g[j], H[j] = math.inf, np.nan, np.nan
                continue
            cost[j] = rr + pr.rest_cost(masks[j], n)
            g[j], H[j] = Jk.T @ rk, Hk
        return cost, g, H
    return evaluate


def _solve_together(reqs: list[FitRequest]) -> list[Any]:
    """The requests (same policy) as one batch; each alone should the batch fail."""
    p = int(np.size(reqs[0].theta0))
    probs = [rq.prob for rq in reqs]
    keys = [_share_key(pr) for pr in probs]
    shared = keys[0] is not None and all(k == keys[0] for k in keys[1:])
    evaluate = _stacked(probs, p) if shared else _one_by_one(probs, p)

    theta0 = np.array([np.asarray(rq.theta0, dtype=float) for rq in reqs])
    lb = np.array([np.broadcast_to(rq.lb, (p,)) for rq in reqs], dtype=float)
    ub = np.array([np.broadcast_to(rq.ub, (p,)) for rq in reqs], dtype=float)
    try:
        th, done = gauss_newton(evaluate, theta0, lb, ub, single_policy(reqs[0].tol,
                                                                        reqs[0].max_iter))
    except Exception:  # noqa: BLE001 - a singular matrix anywhere, or any failure: each
        return [answer(rq) for rq in reqs]  # alone, so one curve's never costs the others
    return [th[j].copy() if done[j] else None for j in range(len(reqs))]
