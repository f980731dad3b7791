"""The onset-held re-fits of a fit (the onset sensitivity): one at a time, or all shifts of
a curve at once through the batched Gauss–Newton engine."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from afmfit.errors import AfmfitError, InputError

from .data import _Data, fit_window
from .engine import BATCH_POLICY, _NonFinite, gauss_newton, gauss_newton_one
from .models import as_force_model
from .problem import POSITIVE_PARAMS, _bounds, _Problem, is_contact_law, share_key

#: log parameters re-fitted on a linear scale by :func:`_held_refits_batched`
LINEAR_REFIT = frozenset({"E", "E_star"})


def _log_set(kw) -> set:
    lp = kw.get("log_params")
    return set(POSITIVE_PARAMS if lp is None else lp)


class _Stacked:
    """The K problems with the contact held at z0s, stacked point by point: one
    model-gradient call for all of them per evaluation (parameters given per point).

    `z`, `f` (m, N) and the masks `keeps` (one per problem) select each problem's points;
    residuals are in units of `noise` (N). For a contact law only the points in contact are
    stacked: the others add a constant (F/σ)² to each problem's cost and nothing else.
    :meth:`concat` stacks the problems of several curves (each its noise and scales, and its
    own values of the model's :attr:`~afmfit.fitting.models.ContactModel.stacked_fixed`
    held parameters, given per point) into one; every row is computed from its own points
    and parameters alone.
    """

    def __init__(self, z, f, noise, model, names, logs, scales, fixed, z0s, keeps):
        self.model, self.names, self.logs = model, names, logs
        self.fixed = fixed
        self.point_fixed: dict[str, np.ndarray] = {}  # held values per point (concat)
        self.K = z0s.size
        contact = is_contact_law(model)
        self.rest = np.zeros(self.K)  # cost of the points left out (out of contact)
        sel = []
        for k, keep in enumerate(keeps):
            if contact:
                inside = keep & (z < z0s[k])
                out = keep & ~inside
                self.rest[k] = float(((f[out] / noise) ** 2).sum())
                keep = inside
            sel.append(keep.nonzero()[0])
        self.sizes = np.array([s.size for s in sel])
        idx = np.concatenate(sel)
        self.fc = f[idx]
        self.dl = np.concatenate([z0s[k] - z[s] for k, s in enumerate(sel)])
        # per problem: the scales of θ and the noise; per point: the noise
        self.scale_rows = np.broadcast_to(np.asarray(scales, dtype=float),
                                          (self.K, len(names)))
        self.noise_rows = np.full(self.K, float(noise))
        self.grad = model.contact_grad if contact else model.grad
        self._index()

    def _index(self) -> None:
        self.off = np.concatenate(([0], np.cumsum(self.sizes)))  # problem k: off[k]:off[k+1]
        self.noise_pts = np.repeat(self.noise_rows, self.sizes)  # each point its problem's
        self._loc_all = np.repeat(np.arange(self.K), self.sizes)  # the problem of each point
        self._iu = np.triu_indices(len(self.names))  # H's upper triangle, after cost and g

    @classmethod
    def concat(cls, parts: list[_Stacked]) -> _Stacked:
        """The problems of `parts` (same model, parameters, log flags and fixed values, but
        for the model's ``stacked_fixed`` ones, which may differ) as one batch, in order."""
        new = object.__new__(cls)
        first = parts[0]
        new.model, new.names, new.logs = first.model, first.names, first.logs
        new.grad = first.grad
        new.K = sum(p.K for p in parts)
        for name in ("rest", "sizes", "fc", "dl", "noise_rows"):
            setattr(new, name, np.concatenate([getattr(p, name) for p in parts]))
        new.scale_rows = np.concatenate([p.scale_rows for p in parts])
        per_problem = set(getattr(first.model, "stacked_fixed", ()))
        keys = set(first.fixed) | set(first.point_fixed)
        if any(set(p.fixed) | set(p.point_fixed) != keys for p in parts):
            raise ValueError("the problems hold different parameters")
        new.fixed, new.point_fixed = {}, {}
        for key in keys:
            if key not in first.point_fixed and all(
                    key in p.fixed and p.fixed[key] == first.fixed[key] for p in parts):
                new.fixed[key] = first.fixed[key]
            elif key in per_problem:
                new.point_fixed[key] = np.concatenate([p._point_values(key) for p in parts])
            else:
                raise ValueError(f"the problems hold '{key}' at different values")
        new._index()
        return new

    def _point_values(self, key: str) -> np.ndarray:
        """The held value `key` at each stacked point."""
        if key in self.point_fixed:
            return self.point_fixed[key]
        return np.full(self.dl.size, float(self.fixed[key]))

    def __call__(self, th, act):
        """(cost, g = Jᵀr, H = JᵀJ) of the problems in `act` (bool, K) at their θ rows."""
        rows = np.flatnonzero(act)
        n_act, p, names = rows.size, len(self.names), self.names
        if n_act == self.K:  # all problems: the stacked points as they are
            L, first, loc, dl, fc = self.sizes, self.off[:-1], self._loc_all, self.dl, self.fc
            noise_pts, scales, noise = self.noise_pts, self.scale_rows, self.noise_rows
            held = self.point_fixed
        else:
            L = self.sizes[rows]
            first = np.cumsum(L) - L                          # each row's first point
            loc = np.repeat(np.arange(n_act), L)              # the row of each point
            pts = np.arange(loc.size) + np.repeat(self.off[rows] - first, L)
            dl, fc, noise_pts = self.dl[pts], self.fc[pts], self.noise_pts[pts]
            scales, noise = self.scale_rows[rows], self.noise_rows[rows]
            held = {k: a[pts] for k, a in self.point_fixed.items()}
        n_pts = loc.size
        iu, ju = self._iu
        with np.errstate(all="ignore"):
            v = np.where(self.logs, np.exp(th), th * scales)  # (n_act, p) SI values
            # ∂r/∂θ_i = ∂F/∂p_i · (p_i for a log parameter, else its scale) / σ
            fac = np.where(self.logs, v, scales) / noise[:, None]
            M = np.empty((n_pts, 1 + p + iu.size))  # per point: r, J, packed J_i J_j
            if n_pts:
                va = v[loc]
                try:
                    pred, _, parts = self.grad(dl, tuple(names),
                                               **{n: va[:, i] for i, n in enumerate(names)},
                                               **self.fixed, **held)
                except AfmfitError as exc:
                    raise _NonFinite(str(exc)) from None
                r = M[:, 0]
                np.subtract(pred, fc, out=r)
                r /= noise_pts
                fl = fac[loc]
                J = M[:, 1:1 + p]
                for i, n in enumerate(names):
                    np.multiply(parts[n], fl[:, i], out=J[:, i])
                M[:, 1 + p:] = J[:, iu] * J[:, ju]
                J *= r[:, None]
                r *= r
            # per-row sums of [r², Jᵀr, packed JᵀJ] in one pass (rows with no point in
            # contact sum to zero; reduceat would return their neighbour's first point)
            sums = np.zeros((n_act, M.shape[1]))
            nz = L > 0
            if n_pts:
                sums[nz] = np.add.reduceat(M, first[nz], axis=0)
        if not np.isfinite(sums).all():  # a non-finite r or J makes its row's sums so
            raise _NonFinite("non-finite model values in the batched re-fits")
        cost = sums[:, 0] + self.rest[rows]
        g = sums[:, 1:1 + p]
        H = np.empty((n_act, p, p))
        H[:, iu, ju] = sums[:, 1 + p:]
        H[:, ju, iu] = sums[:, 1 + p:]
        return cost, g, H


def _held_refits_batched(d: _Data, model, start, fixed, z0, shifts_m, delta_max=None,
                         delta_min=None, log_params=None, bounds=None) -> np.ndarray | None:
    """The onset-held re-fits at z0 + shifts_m, all at once: SI values (K, p), or None.

    :func:`engine.gauss_newton` on the stacked problems (:data:`engine.BATCH_POLICY`), the
    model's gradient taking one parameter value per point (``array_params``); started from
    the linear response dθ/dz0 of the fit at z0; a force proportional to its one free
    parameter (Hertz, Sneddon) in closed form instead. Same windows and bounds as
    :func:`_held_refit` (tests: equal to 1e-6). None when any problem cannot make progress:
    the caller re-fits one at a time; NaN rows for those that did not converge.
    """
    plan, value = _refit_plan(d, model, start, fixed, z0, shifts_m, delta_max, delta_min,
                              log_params, bounds)
    return value if plan is None else _solve_plans([plan])[0]


class RefitRequest(NamedTuple):
    """A curve's onset-held re-fits, as :func:`_held_refits_batched` takes them: what a
    curve's fit, run as steps, hands over so that the re-fits of many curves are solved as
    one batch (:func:`held_refits_many`)."""

    d: _Data
    model: Any
    start: dict
    fixed: dict
    z0: float
    shifts_m: np.ndarray
    kw: dict

    def solve(self) -> np.ndarray | None:
        """The re-fits of this curve alone."""
        return _held_refits_batched(self.d, self.model, self.start, self.fixed, self.z0,
                                    self.shifts_m, **self.kw)


class _Plan(NamedTuple):
    """The Gauss–Newton part of a curve's batched re-fits: its stacked problems, starts,
    boxes (one row per problem) and the scaling back to SI."""

    stacked: _Stacked
    theta: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    logs: np.ndarray
    scales: np.ndarray

    def key(self):
        """Plans with equal keys can share one batch: the same model (and gradient),
        parameters, scaling kinds and fixed values (hashable; None when a fixed value is
        not)."""
        st = self.stacked
        return share_key(st.model, st.names, st.logs, st.fixed, st.grad.__name__)

    def values(self, th, done) -> np.ndarray:
        out = np.where(self.logs, np.exp(np.clip(th, -700.0, 700.0)), th * self.scales)
        out[~done] = np.nan  # not converged: the caller re-fits these one at a time
        return out


def _refit_plan(d: _Data, model, start, fixed, z0, shifts_m, delta_max=None, delta_min=None,
                log_params=None, bounds=None) -> tuple[_Plan | None, np.ndarray | None]:
    """(the Gauss–Newton plan, None), or (None, the answer) when none is needed: the
    closed-form re-fits of an amplitude, or None when the batch cannot be set up."""
    model = as_force_model(model)
    log_set = set(POSITIVE_PARAMS if log_params is None else log_params)
    names = list(start)
    p = len(names)
    # E on a linear scale (E / E_main): the force is linear in E at t = 0, and a re-fit that
    # trades E for t along their valley reaches E's lower bound in one step, where in ln E it
    # walks there e-fold by e-fold; t (and r) stay logarithmic
    logs = np.array([n in log_set and n not in LINEAR_REFIT for n in names])
    scales = np.array([1.0 if lg else (abs(start[n]) or 1.0) for n, lg in zip(
        names, logs, strict=True)])
    z0s = z0 + np.asarray(shifts_m, dtype=float)
    keeps = [fit_window(d.z, zc, delta_max, delta_min) for zc in z0s]
    if any(int(k.sum()) < 3 + p for k in keeps):
        return None, None
    L = max(float(np.ptp(d.z)), 1e-12)
    keep0 = fit_window(d.z, z0, delta_max, delta_min)
    prob0 = _Problem(d.z[keep0], d.f[keep0], model, names, list(logs), list(scales),
                     fixed, None, zref=float(z0), L=L, w=d.noise)
    lb, ub = _bounds(prob0, start, bounds, prob0.z)
    lb, ub = lb[:p], ub[:p]
    if names == [getattr(model, "amplitude", None)] and is_contact_law(model) and not logs[0]:
        # the box of θ back in SI as the re-fits' own θ · scale
        return None, _amplitude_refits(d, model, start, fixed, z0s, keeps,
                                       (lb[0] * scales[0], ub[0] * scales[0]))
    th0 = prob0.to_theta(start, float(z0))
    try:
        # start: the linear response of the free parameters to the contact point at z0
        J0 = prob0.jac(th0)
        if not np.all(np.isfinite(J0)):
            return None, None
        slope = np.linalg.lstsq(J0[:, :p], -J0[:, p], rcond=None)[0] / L
        th = np.clip(th0[:p][None, :] + np.outer(z0s - z0, slope), lb, ub)
        stacked = _Stacked(d.z, d.f, d.noise, model, names, logs, scales, fixed, z0s, keeps)
    except (_NonFinite, AfmfitError, np.linalg.LinAlgError):
        return None, None
    return _Plan(stacked, th, lb, ub, logs, scales), None


def _solve_plans(plans: list[_Plan]) -> list[np.ndarray | None]:
    """Each plan's SI values (K_i, p) (NaN rows: not converged), or None where its batch
    failed. Several plans are solved as one batch (the boxes one row per problem); if that
    batch fails (a singular matrix, a model error anywhere in it), each alone, so a plan's
    answer never depends on the others (each row of the batch is computed from its own
    points and parameters: the same θ to the last bit, tests/test_batched_fits.py)."""
    if len(plans) > 1:
        stacked = _Stacked.concat([pl.stacked for pl in plans])
        th = np.concatenate([pl.theta for pl in plans])
        lb = np.concatenate([np.broadcast_to(pl.lb, pl.theta.shape) for pl in plans])
        ub = np.concatenate([np.broadcast_to(pl.ub, pl.theta.shape) for pl in plans])
        try:
            th, done = gauss_newton(stacked, th, lb, ub, BATCH_POLICY)
        except (_NonFinite, AfmfitError, np.linalg.LinAlgError):
            return [_solve_plans([pl])[0] for pl in plans]
        out, i = [], 0
        for pl in plans:
            k = pl.theta.shape[0]
            out.append(pl.values(th[i:i + k], done[i:i + k]))
            i += k
        return out
    pl = plans[0]
    try:
        th, done = gauss_newton(pl.stacked, pl.theta, pl.lb, pl.ub, BATCH_POLICY)
    except (_NonFinite, AfmfitError, np.linalg.LinAlgError):
        return [None]
    return [pl.values(th, done)]


def _solve_guarded(plans: list[_Plan]) -> list:
    """:func:`_solve_plans`; should the batch raise what the engine does not catch, each
    plan alone, its exception its answer (one curve's failure stays its own)."""
    try:
        return _solve_plans(plans)
    except Exception as exc:  # noqa: BLE001 - one plan's failure must not cost the others
        if len(plans) == 1:
            return [exc]  # handed back to its curve's stage
        return [got for pl in plans for got in _solve_guarded([pl])]


#: about the most problems solved as one batch by :func:`held_refits_many`: a bound on one
#: batch's arrays (the rows do not depend on it)
MAX_BATCH_PROBLEMS = 256


def held_refits_many(requests: list[RefitRequest]) -> list[np.ndarray | None]:
    """The re-fits of several curves, those that can share a batch solved together.

    Parameters
    ----------
    requests : list of RefitRequest

    Returns
    -------
    list
        For each request what ``request.solve()`` returns, to the last bit (each problem's
        iterations depend on its own row only; a batch that fails is solved curve by curve),
        or the exception it raises (:func:`answer`).
    """
    out: list[Any] = [None] * len(requests)
    groups: dict[Any, list[tuple[int, _Plan]]] = {}
    for i, rq in enumerate(requests):
        try:
            plan, value = _refit_plan(rq.d, rq.model, rq.start, rq.fixed, rq.z0,
                                      rq.shifts_m, **rq.kw)
        except Exception as exc:  # noqa: BLE001 - as solving it alone would raise
            out[i] = exc
            continue
        if plan is None:
            out[i] = value
            continue
        key = plan.key()
        groups.setdefault(key if key is not None else ("alone", i), []).append((i, plan))
    for members in groups.values():
        # the plans of a group usually have the same number of shifts
        per = max(1, MAX_BATCH_PROBLEMS // members[0][1].theta.shape[0])
        for lo in range(0, len(members), per):
            chunk = members[lo:lo + per]
            for (j, _), got in zip(chunk, _solve_guarded([pl for _, pl in chunk]),
                                   strict=True):
                out[j] = got
    return out


def _amplitude_refits(d: _Data, model, start, fixed, z0s, keeps,
                      box: tuple[float, float]) -> np.ndarray | None:
    """The held re-fits of a force proportional to its one free parameter (Hertz, Sneddon:
    F = A·u(δ)), in closed form: A_k = A·Σ f u / Σ u² over each window, the optimum the
    Gauss–Newton re-fits reach in one step (equal to rounding, tests/test_refits.py), clipped
    to their `box` (SI; the cost is a parabola in A). (K, 1) SI values (NaN where a window
    has no point in contact), or None when the model cannot be evaluated."""
    name = next(iter(start))
    A = float(start[name])
    off = [0]
    dls, fs = [], []
    for zc, keep in zip(z0s, keeps, strict=True):
        inside = keep & (d.z < zc)  # out of contact u = 0: nothing to either sum
        dls.append(zc - d.z[inside])
        fs.append(d.f[inside])
        off.append(off[-1] + int(inside.sum()))
    dl, f = np.concatenate(dls), np.concatenate(fs)
    with np.errstate(all="ignore"):
        try:
            u = np.asarray(model.contact_force(dl, **{name: A}, **fixed), dtype=float)
        except AfmfitError:
            return None
    sizes = np.diff(off)
    sums = np.zeros((z0s.size, 2))
    nz = sizes > 0
    if dl.size:
        sums[nz] = np.add.reduceat(np.column_stack([f * u, u * u]), np.array(off[:-1])[nz],
                                   axis=0)
    with np.errstate(all="ignore"):
        out = A * sums[:, 0] / sums[:, 1]
    out = np.where(np.isfinite(out), np.clip(out, box[0], box[1]), np.nan)
    return out[:, None]


def _held_refit(d: _Data, model, start, fixed, z0, delta_max=None, delta_min=None,
                log_params=None, bounds=None) -> dict[str, float]:
    """The free parameters re-fitted with the contact held at z0: what
    ``fit_model(..., contact_point_m=z0).values`` returns, without its intervals."""
    log_set = set(POSITIVE_PARAMS if log_params is None else log_params)
    names = list(start)
    keep = fit_window(d.z, z0, delta_max, delta_min)
    z, f = d.z[keep], d.f[keep]
    if z.size < 3 + len(names):
        raise InputError(f"{d.label}: {z.size} points in the fit window")
    prob = _Problem(z, f, model, names, [n in log_set for n in names],
                    [1.0 if n in log_set else (abs(start[n]) or 1.0) for n in names],
                    fixed, float(z0), zref=float(z0), L=max(float(np.ptp(z)), 1e-12),
                    w=d.noise)
    lb, ub = _bounds(prob, start, bounds, z)
    theta0 = np.clip(prob.to_theta(start, None), lb, ub)
    # tol 1e-6 in the log parameters: the shifted values are shown to a few digits
    theta = gauss_newton_one(prob, theta0, lb, ub, tol=1e-6) if prob.grad is not None \
        else None
    if theta is None:
        try:
            theta, _, _ = prob.solve(theta0, lb, ub, tol=1e-8)
        except _NonFinite as exc:
            raise InputError(f"{d.label}: {exc}") from None
    return prob.from_theta(theta)[0]
