"""One least-squares problem: residuals of a force model on a curve in scaled parameters θ.

θ_i = log(value) for log parameters, value/scale otherwise; the contact point, when free, is
last: θ = (z0 − zref)/L. Bounds of θ come from the caller's SI bounds intersected with
:data:`PHYSICAL_BOUNDS`, so no fit, re-fit or profile can overflow.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from afmfit.errors import AfmfitError

from . import engine
from .engine import _NonFinite, central_jacobian
from .models import ContactModel, as_force_model

#: parameters fitted as logarithms unless `log_params` says otherwise
POSITIVE_PARAMS = frozenset({"E", "E_star", "t", "r"})
#: physical bounds (SI) of every fitted parameter, intersected with any other bound: no fit,
#: re-fit or profile can leave them, so no exp/division can overflow. E: from a foam to
#: diamond; t: zero to ten times water's; r: an atom to a millimetre colloid; the lower
#: end of t in log space (1e-9 N/m) is far below any measurable tension (t = 0 itself is
#: tested by batch's likelihood-ratio step)
PHYSICAL_BOUNDS = {"E": (1e-3, 1e12), "E_star": (1e-3, 4e12), "t": (1e-9, 10.0),
                   "r": (1e-10, 1e-3)}
_LOG_PHYSICAL = {k: (math.log(lo), math.log(hi)) for k, (lo, hi) in PHYSICAL_BOUNDS.items()}


class _Problem:
    """Residuals of `model` on (z, f) in a scaled parameter vector θ.

    θ_i = log(value) for log parameters, value/scale otherwise; the contact point, when
    free, is last: θ = (z0 − zref)/L.
    """

    def __init__(self, z, f, model, names, log, scales, fixed, contact, zref, L, w):
        self.z, self.f = z, f
        self.model = as_force_model(model)
        self.names, self.log, self.scales = list(names), list(log), list(scales)
        self.fixed = dict(fixed)
        self.contact = contact  # None: free, else held value
        self.zref, self.L, self.w = zref, L, w
        self.nfev = 0
        self.grad = self.model.grad  # None: no analytic gradient (central differences)
        self._cache = None
        # a law that acts only in contact (ContactModel's own force/grad): zero force and
        # derivatives at δ <= 0, so the normal equations need the model only in contact
        self.contact_only = self.grad is not None and is_contact_law(self.model)
        self._fw2 = (np.asarray(f, dtype=float) / w) ** 2
        self._rest: dict[int, float] = {}  # points in contact -> (F/σ)² of the others
        self._log_limits = [_LOG_PHYSICAL.get(n) if lg else None
                            for n, lg in zip(self.names, self.log, strict=True)]

    @property
    def contact_free(self) -> bool:
        return self.contact is None

    def rest_cost(self, in_contact: np.ndarray, n: int) -> float:
        """Σ (F/σ)² over the points out of contact, where `in_contact` (z < z0) holds `n`
        points. Those are always the `n` lowest z (ties all in or all out), so `n` names the
        set: the sum is computed once per `n`, by the same operations as each time before."""
        got = self._rest.get(n)
        if got is None:
            got = self._rest[n] = float(self._fw2[~in_contact].sum())
        return got

    @property
    def size(self) -> int:
        return len(self.names) + (1 if self.contact_free else 0)

    def to_theta(self, values: Mapping[str, float], z0: float | None) -> np.ndarray:
        th = [
            math.log(values[n]) if lg else values[n] / s
            for n, lg, s in zip(self.names, self.log, self.scales, strict=True)
        ]
        if self.contact_free:
            th.append((z0 - self.zref) / self.L)
        return np.array(th, dtype=float)

    def from_theta(self, theta) -> tuple[dict[str, float], float]:
        th = theta.tolist() if isinstance(theta, np.ndarray) else [float(v) for v in theta]
        vals = {}
        # th ends with the contact point when it is free: zip stops before it
        for n, lg, s, lim, v in zip(self.names, self.log, self.scales, self._log_limits, th,
                                    strict=False):
            if lg:
                # an unbounded solver (Levenberg-Marquardt) may step anywhere: clipped to the
                # physical range, so exp cannot overflow (its result is rejected if outside)
                if lim is not None:
                    v = min(max(v, lim[0]), lim[1])
                vals[n] = math.exp(min(max(v, -700.0), 700.0))
            else:
                vals[n] = v * s
        z0 = self.zref + self.L * th[-1] if self.contact_free else self.contact
        return vals, float(z0)

    def predict(self, values: Mapping[str, float], z0: float, z=None) -> np.ndarray:
        z = self.z if z is None else z
        with np.errstate(all="ignore"):
            try:
                out = np.asarray(self.model.force(z0 - z, **values, **self.fixed), dtype=float)
            except AfmfitError as exc:  # e.g. a table's OutOfRangeError
                raise _NonFinite(str(exc)) from None
        self.nfev += 1
        return out

    def resid(self, theta) -> np.ndarray:
        if self.grad is not None:
            return self._with_jac(theta)[0]
        vals, z0 = self.from_theta(theta)
        r = (self.predict(vals, z0) - self.f) / self.w
        if not np.all(np.isfinite(r)):
            bad = {k: f"{v:.4g}" for k, v in vals.items()}
            raise _NonFinite(f"the model returned non-finite forces at {bad}, z0 = {z0:.4g} m")
        return r

    def jac(self, theta) -> np.ndarray:
        """∂resid/∂θ (n × size): analytic when the model has a gradient, else central
        differences."""
        if self.grad is None:
            return central_jacobian(self.resid, theta, np.full(theta.size, -np.inf),
                                     np.full(theta.size, np.inf))
        return self._with_jac(theta)[1]

    def _with_jac(self, theta):
        """(resid, jac) from one call of the model's gradient; the last one is cached, since
        the optimiser asks for the Jacobian where it has just evaluated the residuals."""
        theta = np.asarray(theta, dtype=float)
        key = theta.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1], self._cache[2]
        vals, z0 = self.from_theta(theta)
        with np.errstate(all="ignore"):
            try:
                pred, Fd, parts = self.grad(z0 - self.z, wrt=tuple(self.names), **vals,
                                            **self.fixed)
            except AfmfitError as exc:
                raise _NonFinite(str(exc)) from None
        J = np.zeros((self.z.size, self.size))
        for i, (n, lg, sc) in enumerate(zip(self.names, self.log, self.scales, strict=True)):
            J[:, i] = parts[n] * (vals[n] if lg else sc)
        if self.contact_free:
            J[:, -1] = Fd * self.L
        self.nfev += 1
        r = (pred - self.f) / self.w
        J /= self.w
        if not (np.isfinite(r).all() and np.isfinite(J).all()):
            bad = {k: f"{v:.4g}" for k, v in vals.items()}
            raise _NonFinite(f"the model returned non-finite forces or derivatives at {bad}, "
                             f"z0 = {z0:.4g} m")
        self._cache = (key, r, J)
        return r, J

    def normal(self, theta) -> tuple[float, np.ndarray, np.ndarray]:
        """(rᵀr, g = Jᵀr, H = JᵀJ) at θ, what a Gauss–Newton step needs.

        For a contact law (:attr:`contact_only`) the model is evaluated on the points in
        contact only: the others add their constant (F/σ)² to rᵀr and nothing to g and H
        (the same sums, without the zero rows). Raises :class:`_NonFinite` as :meth:`resid`.
        """
        if not self.contact_only:
            r, J = self._with_jac(theta)
            return float(r @ r), J.T @ r, J.T @ J
        vals, z0 = self.from_theta(theta)
        m = self.z < z0  # δ = z0 − z > 0
        dl = z0 - self.z[m]
        p = self.size
        if not dl.size:  # nothing in contact: a flat cost (a singular step, as before)
            return float(np.sum(self._fw2)), np.zeros(p), np.zeros((p, p))
        with np.errstate(all="ignore"):
            try:
                pred, Fd, parts = self.model.contact_grad(dl, tuple(self.names), **vals,
                                                          **self.fixed)
            except AfmfitError as exc:
                raise _NonFinite(str(exc)) from None
        J = np.empty((dl.size, p))
        for i, (n, lg, sc) in enumerate(zip(self.names, self.log, self.scales, strict=True)):
            J[:, i] = parts[n] * (vals[n] if lg else sc)
        if self.contact_free:
            J[:, -1] = Fd * self.L
        self.nfev += 1
        r = (pred - self.f[m]) / self.w
        J /= self.w
        rr, H = float(r @ r), J.T @ J
        # a NaN or inf in r or in a column of J makes rᵀr or that column's JᵀJ diagonal so
        # (one check of p + 1 numbers instead of two passes over the points)
        if not (math.isfinite(rr) and np.isfinite(H.diagonal()).all()):
            bad = {k: f"{v:.4g}" for k, v in vals.items()}
            raise _NonFinite(f"the model returned non-finite forces or derivatives at {bad}, "
                             f"z0 = {z0:.4g} m")
        return rr + self.rest_cost(m, dl.size), J.T @ r, H

    def cost(self, theta) -> float:
        r = self.resid(theta)
        return 0.5 * float(r @ r)

    def solve(self, theta0, lb, ub, hold=(), max_nfev=None, tol=1e-10):
        """Minimise over the components not in `hold`: :func:`engine.solve`."""
        return engine.solve(self, theta0, lb, ub, hold=hold, max_nfev=max_nfev, tol=tol)

    def solve_steps(self, theta0, lb, ub, hold=(), max_nfev=None, tol=1e-10):
        """:meth:`solve` as steps (:func:`engine.solve_steps`)."""
        return engine.solve_steps(self, theta0, lb, ub, hold=hold, max_nfev=max_nfev,
                                  tol=tol)


def share_key(model, names, logs, fixed, *extra):
    """A hashable key under which problems can share one batch of the engine: the same
    model, parameters, scaling kinds and fixed values (and `extra`); None when a fixed
    value is not hashable (such a problem is solved alone)."""
    try:
        key = (model, tuple(names), tuple(bool(x) for x in logs),
               tuple(sorted(fixed.items())), *extra)
        hash(key)
    except TypeError:
        return None
    return key


def is_contact_law(model) -> bool:
    """Whether `model` gives zero force and derivatives out of contact through
    :class:`ContactModel`'s own ``force``/``grad`` (then only the contact part needs it)."""
    return isinstance(model, ContactModel) and type(model).grad is ContactModel.grad and \
        type(model).force is ContactModel.force


def _final_jacobian(prob: _Problem, theta, lb, ub) -> np.ndarray:
    """The Jacobian at the optimum for the interval: analytic when the model has a
    gradient, else (or where that is not finite) central differences."""
    if prob.grad is not None:
        try:
            return prob.jac(theta)
        except _NonFinite:
            pass
    return central_jacobian(prob.resid, theta, lb, ub)


def _safe_exp(x: float) -> float:
    """exp(x), inf instead of OverflowError (a huge interval of an undetermined parameter)."""
    return math.exp(x) if x < 709.0 else math.inf


def _to_si(prob: _Problem, i: int, th: float, se_th: float, lo_th: float, hi_th: float):
    """(se, (low, high)) in SI for component i of θ."""
    th, se_th, lo_th, hi_th = (float(v) for v in (th, se_th, lo_th, hi_th))
    if i < len(prob.names):
        if prob.log[i]:
            v = _safe_exp(th)
            return v * se_th, (_safe_exp(lo_th), _safe_exp(hi_th))
        s = prob.scales[i]
        lo, hi = sorted((lo_th * s, hi_th * s))
        return abs(s) * se_th, (lo, hi)
    return prob.L * se_th, (prob.zref + prob.L * lo_th, prob.zref + prob.L * hi_th)


def _bounds(prob: _Problem, values0, bounds, z) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of θ: `bounds` (SI) or a factor 10⁶ around the start for log parameters,
    always intersected with :data:`PHYSICAL_BOUNDS`; the contact point within the z range."""
    bounds = dict(bounds or {})
    lb, ub = [], []
    for name, lg, s in zip(prob.names, prob.log, prob.scales, strict=True):
        v = values0[name]
        phys = PHYSICAL_BOUNDS.get(name) or prob.model.bounds.get(name, (-np.inf, np.inf))
        if name in bounds:
            lo, hi = (float(b) for b in bounds[name])
        elif lg:
            lo, hi = v * 1e-6, v * 1e6
        else:
            lo, hi = -np.inf, np.inf
        lo, hi = max(lo, phys[0]), min(hi, phys[1])
        if not lo < hi:  # a start outside the physical range: the physical range
            lo, hi = phys
        if lg:
            lo = math.log(lo) if lo > 0 else -np.inf
            hi = math.log(hi) if np.isfinite(hi) else np.inf
        else:
            lo, hi = lo / s, hi / s
            if s < 0:
                lo, hi = hi, lo
        lb.append(lo)
        ub.append(hi)
    if prob.contact_free:
        z = np.asarray(z)
        lb.append((float(z.min()) - prob.zref) / prob.L)
        ub.append((float(z.max()) - prob.zref) / prob.L)
    return np.array(lb, dtype=float), np.array(ub, dtype=float)


def _si_bounds(prob: _Problem, lb, ub) -> dict[str, tuple[float, float]]:
    """The parameter bounds of θ back in SI (what re-fits started from this fit reuse)."""
    out = {}
    for i, (name, lg, s) in enumerate(zip(prob.names, prob.log, prob.scales, strict=True)):
        if lg:
            out[name] = (_safe_exp(lb[i]) if np.isfinite(lb[i]) else 0.0,
                         _safe_exp(ub[i]) if np.isfinite(ub[i]) else math.inf)
        else:
            out[name] = tuple(sorted((float(lb[i]) * s, float(ub[i]) * s)))
    return out

