"""Fitting force curves: power law, Hertz/Sneddon E, a generic model with a free contact point.

This is the non-CLI core of ``afmfit fit``. SI units throughout (m, N, Pa, N/m).

Curves
    Every function takes a :class:`~afmfit.curves.Prepared` segment, a
    :class:`~afmfit.curves.Curve` (prepared with the defaults), or a pair of arrays
    ``(z, F)``: tip position (m, decreasing toward the sample) and baseline-corrected force
    (N, positive in contact). The indentation is ``δ = z0 − z`` for a contact point z0.

Models
    A model is any vectorised callable ``model(delta, **params) -> F`` (δ in m, F in N)
    evaluated only where δ > 0; the non-contact part of the curve is fitted as zero force (the
    baseline was removed by preprocessing). The adapters :func:`hertz_model`,
    :func:`sneddon_model` and :func:`tension_first_order_model` share the call signature of
    the force table, ``force(delta, r, E, t, nu, ...)``, so that
    ``fit_model(p, table.force, {"E": None, "t": None}, fixed={"r": r, "nu": nu,
    "contact": ...})`` plugs a table in; extra keyword arguments of the model go in `fixed`.

:func:`fit_model`
    ``scipy.optimize.least_squares`` (trust-region reflective, bounds) on the free parameters
    and, unless held, the contact point. Positive parameters (E, E_star, t, r by default) are
    fitted as logarithms. Start: a global grid scan of the contact point under Hertz (closed
    form in E* at each z0), then a short grid of contact points around it with the other
    parameters sub-fitted, then the full fit. Residuals are unweighted (divided by one
    constant, the baseline noise); their variance is estimated as ``s² = RSS/(n − p)``.

Intervals (``level``, default 95 %)
    ``'jacobian'``: Wald interval in the fitted (log) parameter space,
    ``θ̂ ± t_{n−p} · se(θ̂)`` with the heteroscedasticity-consistent (HC1, sandwich)
    covariance ``(JᵀJ)⁻¹ Jᵀ diag(r²) J (JᵀJ)⁻¹ · n/(n−p)`` (the noise grows in contact, see
    fit_model), J the analytic Jacobian at the optimum (central differences for models
    without a gradient), mapped back by ``exp`` for log parameters (hence asymmetric in SI and never
    below zero). ``'profile'``: profile-likelihood interval of one parameter (the others,
    contact point included, re-optimised at each trial value): the set where
    ``RSS(θ_j) − RSS_min ≤ t²_{n−p} s²`` (equal to the Wald interval for a linear model);
    slower (tens of sub-fits).

Everything else (:func:`onset_sensitivity`, :func:`apparent_E`, :func:`adhesion_check`,
:func:`seed_eq3_crosscheck`) and the summary record :class:`FitResult` produced by
:func:`fit_curve` are described in their docstrings.

Heavy modules (scipy, :mod:`afmfit.reference`) are imported inside the functions, so that
importing this module stays fast; it never imports scikit-fem, matplotlib or h5py.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from afmfit.curves import Curve, NoContactError, Prepared, contact_point, prepare
from afmfit.curves.preprocess import Baseline, fit_baseline
from afmfit.errors import AfmfitError, InputError

__all__ = [
    "POSITIVE_PARAMS",
    "INTERVAL_METHODS",
    "ModelFit",
    "Eq3Check",
    "hertz_model",
    "sneddon_model",
    "tension_first_order_model",
    "powerlaw",
    "hertz_E_Pa",
    "sneddon_E_Pa",
    "fit_model",
    "fit_window",
    "noise_shift_m",
    "onset_sensitivity",
    "apparent_E",
    "adhesion_check",
    "seed_eq3_crosscheck",
]

#: parameters fitted as logarithms unless `log_params` says otherwise
POSITIVE_PARAMS = frozenset({"E", "E_star", "t", "r"})
INTERVAL_METHODS = ("jacobian", "profile")
#: pull-off force, as a fraction of the maximum indentation force, above which we warn
ADHESION_WARN_FRACTION = 0.10
#: default multiples of the unit shift in :func:`onset_sensitivity`
DEFAULT_SHIFTS = (-3, -2, -1, 0, 1, 2, 3)
#: physical bounds (SI) of every fitted parameter, intersected with any other bound: no fit,
#: re-fit or profile can leave them, so no exp/division can overflow. E: from a foam to
#: diamond; t: zero to ten times water's; r: an atom to a millimetre colloid; the lower
#: end of t in log space (1e-9 N/m) is far below any measurable tension (t = 0 itself is
#: tested by batch's likelihood-ratio step)
PHYSICAL_BOUNDS = {"E": (1e-3, 1e12), "E_star": (1e-3, 4e12), "t": (1e-9, 10.0),
                   "r": (1e-10, 1e-3)}
_LOG_PHYSICAL = {k: (math.log(lo), math.log(hi)) for k, (lo, hi) in PHYSICAL_BOUNDS.items()}

ModelFn = Callable[..., np.ndarray]
CurveLike = Prepared | Curve | Sequence[np.ndarray]


# --------------------------------------------------------------------------------------
# model adapters (signature of the force table: force(delta, r, E, t, nu, ...))
# --------------------------------------------------------------------------------------
def _no_tension(name: str, t: float) -> None:
    if t != 0:
        raise InputError(
            f"the {name} model has no surface tension (t = {t:g} N/m given); use a force "
            "table (or t = 0)"
        )


def hertz_model(delta, r, E, nu=0.5, t=0.0):
    """Hertz force of a paraboloid [N], ``4/3 E* sqrt(r) δ^1.5``, E* = E/(1−ν²); t must be 0."""
    from afmfit import reference

    _no_tension("Hertz", t)
    return reference.hertz_force(delta, r, reference.reduced_modulus(E, nu))


def sneddon_model(delta, r, E, nu=0.5, t=0.0):
    """Sneddon force of a rigid sphere (exact spherical gap) [N]; t must be 0.

    Evaluated as F_Hertz exp(S(δ/r)) with :func:`afmfit.forcetable.sneddon_log_ratio` (within
    4e-10 of :func:`afmfit.reference.sneddon_force`, three times faster); 0 for δ <= 0.
    """
    return _sneddon_fast(delta, r, E, nu, t)[0]


def _sneddon_fast(delta, r, E, nu, t):
    from afmfit import reference
    from afmfit.forcetable import sneddon_log_ratio

    _no_tension("Sneddon", t)
    d = np.asarray(delta, dtype=float)
    x = np.maximum(d, 0.0) / r
    pos = x > 0
    E_star = reference.reduced_modulus(E, nu)
    S, Sx = sneddon_log_ratio(np.where(pos, x, 1.0))
    F = np.where(pos, 4.0 / 3.0 * E_star * r * r * x * np.sqrt(x) * np.exp(S), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        Fd = np.where(pos, F * (1.5 + Sx) / np.where(pos, d, 1.0), 0.0)
    return F, Fd


def _hertz_grad(delta, r, E, nu=0.5, t=0.0, wrt=("E",)):
    """(F, dF/dδ, {p: ∂F/∂p}) of :func:`hertz_model` at δ > 0 (p in E, r)."""
    F = hertz_model(delta, r, E, nu, t)
    parts = {}
    for p in wrt:
        if p == "E":
            parts[p] = F / E
        elif p == "r":
            parts[p] = 0.5 * F / r
        else:
            raise InputError(f"the Hertz model has no derivative with respect to '{p}'")
    return F, 1.5 * F / delta, parts


def _sneddon_grad(delta, r, E, nu=0.5, t=0.0, wrt=("E",)):
    """(F, dF/dδ, {p: ∂F/∂p}) of :func:`sneddon_model` at δ > 0 (p in E, r); F = E* r²
    g(δ/r) gives ∂F/∂r = 2F/r − (δ/r) dF/dδ (dF/dδ = 2 E* a, here from the same spline)."""
    F, Fd = _sneddon_fast(delta, r, E, nu, t)
    parts = {}
    for p in wrt:
        if p == "E":
            parts[p] = F / E
        elif p == "r":
            parts[p] = 2.0 * F / r - delta / r * Fd
        else:
            raise InputError(f"the Sneddon model has no derivative with respect to '{p}'")
    return F, Fd, parts


hertz_model.grad = _hertz_grad
sneddon_model.grad = _sneddon_grad
_hertz_grad.array_params = _sneddon_grad.array_params = True  # E, r may be arrays


def model_gradient(model: ModelFn):
    """The analytic derivatives of `model`, or None (then finite differences are used).

    A model may carry ``grad(delta, wrt=(names...), **params) -> (F, dF/dδ, {p: ∂F/∂p})``
    (SI, at δ > 0) as an attribute; a bound ``ForceTable.force`` uses the table's
    ``force_grad``.
    """
    g = getattr(model, "grad", None)
    if g is not None:
        return g
    owner = getattr(model, "__self__", None)
    if owner is not None and getattr(model, "__name__", "") == "force":
        return getattr(owner, "force_grad", None)
    return None


def tension_first_order_model(delta, r, E, t, nu=0.5):
    """Hertz force with the first-order (small τ) tension term ``+ 2π c0 t δ`` [N].

    A stand-in for the force table with surface tension (valid only while τ√(r/δ) << 1).
    """
    from afmfit import reference

    return reference.tension_first_order_force(delta, r, reference.reduced_modulus(E, nu), t)


# --------------------------------------------------------------------------------------
# curve access
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Data:
    label: str
    z: np.ndarray  # far to near (decreasing)
    f: np.ndarray
    noise: float  # baseline noise σ [N], > 0
    prepared: Prepared


def _prepared_from_arrays(z, f, label: str = "arrays", segment: str = "approach") -> Prepared:
    z = np.asarray(z, dtype=float).ravel()
    f = np.asarray(f, dtype=float).ravel()
    if z.size != f.size:
        raise InputError(f"{label}: z has {z.size} points but F has {f.size}")
    if z.size < 5:
        raise InputError(f"{label}: {z.size} points; need at least 5")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(f))):
        raise InputError(f"{label}: non-finite tip position or force values")
    if z[0] < z[-1]:  # make it far to near
        z, f = z[::-1].copy(), f[::-1].copy()
    base = fit_baseline(z, f, tilt=False)  # only for the noise; nothing subtracted
    return Prepared(
        label=label,
        segment=segment,
        tip_position_m=z,
        force_N=f,
        baseline=Baseline(0.0, 0.0, base.noise_N, base.n_points),
        force_flipped=False,
        height_flipped=False,
        processed=False,
    )


def _as_prepared(data: CurveLike, segment: str = "approach") -> Prepared:
    if isinstance(data, Prepared):
        return data
    if isinstance(data, Curve):
        return prepare(data, segment)
    if isinstance(data, Sequence | tuple) and len(data) == 2:
        return _prepared_from_arrays(data[0], data[1], segment=segment)
    raise InputError(
        "a curve must be a Prepared segment, a Curve, or a pair of arrays (z, F); got "
        f"{type(data).__name__}"
    )


def _data(data: CurveLike) -> _Data:
    p = _as_prepared(data)
    z, f = p.tip_position_m, p.force_N
    order_ok = z.size < 2 or z[0] >= z[-1]
    if not order_ok:
        z, f = z[::-1], f[::-1]
    noise = float(p.noise_N)
    if not noise > 0:
        from afmfit.curves.preprocess import robust_noise

        noise = robust_noise(f)
    if not noise > 0:
        noise = 1e-6 * float(np.max(np.abs(f))) if f.size and np.any(f) else 1e-30
    return _Data(p.label, z, f, noise, p)


def _retract_of(data: CurveLike) -> Prepared | None:
    if isinstance(data, Curve) and data.retract is not None and len(data.retract) > 0:
        return prepare(data, "retract")
    return None


def _onset_guesses(d: _Data) -> list[float]:
    out = []
    for method in ("rov", "baseline"):
        try:
            out.append(contact_point(d.prepared, method).contact_m)
        except (NoContactError, InputError):
            continue
    return out


# --------------------------------------------------------------------------------------
# Hertz contact-point scan (closed form in E* at fixed z0)
# --------------------------------------------------------------------------------------
def _hertz_profile(z, f, z0s):
    """For each contact point in z0s: (RSS, c) of the best ``c·max(z0−z, 0)^1.5``."""
    g = np.maximum(z0s[:, None] - z[None, :], 0.0)
    g *= np.sqrt(g)                                    # δ^1.5 (faster than ** 1.5)
    gg = np.einsum("ij,ij->i", g, g)
    gf = g @ f
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(gg > 0, gf / gg, 0.0)
    rss = float(np.dot(f, f)) - np.where(gg > 0, c * gf, 0.0)
    return rss, c


#: one-entry cache of :func:`_hertz_scan` (fit_curve scans the same curve for Hertz,
#: Sneddon and the main model): (z, f, n1, n2, result)
_SCAN_CACHE: list = []


def _hertz_scan(z, f, n1: int = 201, n2: int = 101) -> tuple[float, float]:
    """Global scan of the contact point for Hertz: returns (z0, c), F ≈ c δ^1.5, c > 0."""
    if _SCAN_CACHE:
        cz, cf, c1, c2, out = _SCAN_CACHE[0]
        if (c1, c2) == (n1, n2) and cz.shape == z.shape and cf.shape == f.shape and \
                np.array_equal(cz, z) and np.array_equal(cf, f):
            return out
    out = _hertz_scan_uncached(z, f, n1, n2)
    _SCAN_CACHE[:] = [(np.array(z, copy=True), np.array(f, copy=True), n1, n2, out)]
    return out


def _hertz_scan_uncached(z, f, n1: int, n2: int) -> tuple[float, float]:
    lo, hi = float(np.min(z)), float(np.max(z))
    z0s = np.linspace(lo, hi, n1)
    rss, c = _hertz_profile(z, f, z0s)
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


def _noise_depth(model: ModelFn, values: Mapping[str, Any], sigma: float, dmax: float) -> float:
    """Depth at which the model force first reaches σ (the noise width as a distance)."""
    dmax = max(float(dmax), 1e-15)
    d = dmax * np.logspace(-6, 0, 241)
    with np.errstate(all="ignore"):
        F = np.asarray(model(d, **values), dtype=float)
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


# --------------------------------------------------------------------------------------
# the generic fit
# --------------------------------------------------------------------------------------
@dataclass
class ModelFit:
    """Result of :func:`fit_model`. SI values; `contact_point_m` is the tip position z0.

    `names` lists the free model parameters, then ``"contact_point_m"`` when the contact
    point was free; `corr` is their correlation matrix (in that order, fitted space; the
    correlation is the same in SI to first order). `intervals` maps each name to
    ``(low, high)``; `interval_method` says how each was obtained.
    """

    names: list[str]
    values: dict[str, float]
    se: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    interval_method: dict[str, str]
    level: float
    corr: np.ndarray
    fixed: dict[str, Any]
    contact_point_m: float
    contact_free: bool
    rms_N: float
    r2: float
    sigma_N: float  # residual standard deviation sqrt(RSS/(n-p))
    n_points: int
    dof: int
    delta_max_m: float  # deepest fitted indentation
    success: bool
    message: str
    nfev: int
    warnings: list[str] = field(default_factory=list)
    log_params: tuple[str, ...] = ()
    #: SI bounds of the free model parameters (re-fits from this fit stay within them)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: free parameters that ended on a bound (not a minimum inside the range)
    at_bound: list[str] = field(default_factory=list)
    #: why the profile interval was not computed (the Jacobian one is kept), else None
    interval_error: str | None = None

    @property
    def params(self) -> dict[str, Any]:
        """Model keyword arguments at the optimum (free and fixed, without the contact)."""
        out = dict(self.fixed)
        out.update({k: v for k, v in self.values.items() if k != "contact_point_m"})
        return out

    def corr_of(self, a: str, b: str) -> float:
        if a not in self.names or b not in self.names:
            return float("nan")
        return float(self.corr[self.names.index(a), self.names.index(b)])

    def to_dict(self) -> dict[str, Any]:
        return _jsonable(
            {
                "names": self.names,
                "values": self.values,
                "se": self.se,
                "intervals": {k: list(v) for k, v in self.intervals.items()},
                "interval_method": self.interval_method,
                "level": self.level,
                "corr": self.corr,
                "fixed": {k: v for k, v in self.fixed.items() if _is_plain(v)},
                "contact_point_m": self.contact_point_m,
                "contact_free": self.contact_free,
                "rms_N": self.rms_N,
                "r2": self.r2,
                "sigma_N": self.sigma_N,
                "n_points": self.n_points,
                "dof": self.dof,
                "delta_max_m": self.delta_max_m,
                "success": self.success,
                "message": self.message,
                "warnings": self.warnings,
            }
        )


class _Problem:
    """Residuals of `model` on (z, f) in a scaled parameter vector θ.

    θ_i = log(value) for log parameters, value/scale otherwise; the contact point, when
    free, is last: θ = (z0 − zref)/L.
    """

    def __init__(self, z, f, model, names, log, scales, fixed, contact, zref, L, w):
        self.z, self.f, self.model = z, f, model
        self.names, self.log, self.scales = list(names), list(log), list(scales)
        self.fixed = dict(fixed)
        self.contact = contact  # None: free, else held value
        self.zref, self.L, self.w = zref, L, w
        self.nfev = 0
        self.grad = model_gradient(model)
        self._cache = None

    @property
    def contact_free(self) -> bool:
        return self.contact is None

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
        vals = {}
        for i, (n, lg, s) in enumerate(zip(self.names, self.log, self.scales, strict=True)):
            # an unbounded solver (Levenberg-Marquardt) may step anywhere: clipped to the
            # physical range, so exp cannot overflow (its result is rejected if outside)
            v = float(theta[i])
            lim = _LOG_PHYSICAL.get(n) if lg else None
            if lim is not None:
                v = min(max(v, lim[0]), lim[1])
            vals[n] = math.exp(min(max(v, -700.0), 700.0)) if lg else v * s
        z0 = self.zref + self.L * theta[-1] if self.contact_free else self.contact
        return vals, float(z0)

    def predict(self, values: Mapping[str, float], z0: float, z=None) -> np.ndarray:
        z = self.z if z is None else z
        delta = z0 - z
        out = np.zeros_like(z)
        m = delta > 0
        if np.any(m):
            with np.errstate(all="ignore"):
                try:
                    F = np.asarray(self.model(delta[m], **values, **self.fixed), dtype=float)
                except AfmfitError as exc:  # e.g. a table's OutOfRangeError
                    raise _NonFinite(str(exc)) from None
            if F.shape != (int(m.sum()),):
                F = np.broadcast_to(F, (int(m.sum()),))
            out[m] = F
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
            return _central_jacobian(self.resid, theta, np.full(theta.size, -np.inf),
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
        delta = z0 - self.z
        m = delta > 0
        pred = np.zeros(self.z.size)
        J = np.zeros((self.z.size, self.size))
        if m.any():
            with np.errstate(all="ignore"):
                try:
                    F, Fd, parts = self.grad(delta[m], wrt=tuple(self.names), **vals,
                                             **self.fixed)
                except AfmfitError as exc:
                    raise _NonFinite(str(exc)) from None
            pred[m] = F
            for i, (n, lg, sc) in enumerate(zip(self.names, self.log, self.scales,
                                                strict=True)):
                J[m, i] = parts[n] * (vals[n] if lg else sc)
            if self.contact_free:
                J[m, -1] = Fd * self.L
        self.nfev += 1
        r = (pred - self.f) / self.w
        J /= self.w
        if not (np.isfinite(r).all() and np.isfinite(J).all()):
            bad = {k: f"{v:.4g}" for k, v in vals.items()}
            raise _NonFinite(f"the model returned non-finite forces or derivatives at {bad}, "
                             f"z0 = {z0:.4g} m")
        self._cache = (key, r, J)
        return r, J

    def cost(self, theta) -> float:
        r = self.resid(theta)
        return 0.5 * float(r @ r)

    def solve(self, theta0, lb, ub, hold=(), max_nfev=None, tol=1e-10):
        """Minimise over the components not in `hold`; returns (θ, cost, result|None)."""
        from scipy.optimize import least_squares

        theta0 = np.asarray(theta0, dtype=float)
        free = np.array([i not in hold for i in range(theta0.size)])
        if not np.any(free):
            return theta0.copy(), self.cost(theta0), None
        span = ub - lb
        pad = np.where(np.isfinite(span), 1e-9 * span, 1e-9)
        x0 = np.clip(theta0, lb + pad, ub - pad)
        if self.grad is not None and not hold:
            # analytic gradient: Gauss-Newton first (one model call per iteration), the
            # MINPACK/TRF solvers below only when it cannot make progress
            # θ to 1e-7 (E to 1e-7 relative, the contact to 1e-7 of the z range): far below
            # the statistical errors; the contact point makes convergence only linear
            th = _gauss_newton(self, x0, lb, ub, tol=max(tol, 1e-7), max_iter=60)
            if th is not None:
                r = self.resid(th)
                return th, 0.5 * float(r @ r), _Solved(True, "Gauss-Newton converged")

        n_res = self.z.size

        def fun(x):
            th = x0.copy()
            th[free] = x
            try:
                return self.resid(th)
            except (_NonFinite, AfmfitError):
                # outside the model's range (e.g. a table's tau or delta/r): a huge, flat
                # residual makes the trust region reject the step instead of aborting
                return np.full(n_res, _PENALTY)

        jac: Any = "2-point"
        if self.grad is not None:
            def jac(x):
                th = x0.copy()
                th[free] = x
                try:
                    return self.jac(th)[:, free]
                except (_NonFinite, AfmfitError):
                    return np.zeros((n_res, int(free.sum())))

        res = None
        if self.grad is not None:
            # Levenberg-Marquardt (MINPACK) first: a third of the overhead of the
            # trust-region reflective method; kept only if it ends inside the bounds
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
        th = x0.copy()
        th[free] = res.x
        return th, float(res.cost), res


class _Solved(NamedTuple):
    """What fit_model reads of a least_squares result, for the Gauss-Newton path."""

    success: bool
    message: str


#: largest Gauss-Newton step of the re-fits in θ (log parameters: e-folds)
_MAX_STEP = 2.0
#: residual returned for parameter values outside the model's range (see _Problem.solve)
_PENALTY = 1e8


class _NonFinite(AfmfitError):
    """The model returned NaN/inf: outside its range or a bad parameter value."""


def _central_jacobian(fun, theta, lb, ub, rel=1e-5):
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


def _final_jacobian(prob: _Problem, theta, lb, ub) -> np.ndarray:
    """The Jacobian at the optimum for the interval: analytic when the model has a
    gradient, else (or where that is not finite) central differences."""
    if prob.grad is not None:
        try:
            return prob.jac(theta)
        except _NonFinite:
            pass
    return _central_jacobian(prob.resid, theta, lb, ub)


def _tq(dof: int, level: float) -> float:
    """Two-sided Student-t quantile for `level` with `dof` degrees of freedom."""
    from scipy.special import stdtrit

    return float(stdtrit(max(dof, 1), 0.5 + 0.5 * level))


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


def fit_model(
    data: CurveLike,
    model: ModelFn,
    params: Mapping[str, float | None],
    fixed: Mapping[str, Any] | None = None,
    *,
    contact_point_m: float | None = None,
    delta_max: float | None = None,
    delta_min: float | None = None,
    precontact_m: float | None = None,
    log_params: Sequence[str] | None = None,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    interval: str = "jacobian",
    profile_param: str | None = None,
    level: float = 0.95,
    n_grid: int = 9,
    start_contact_m: float | None = None,
) -> ModelFit:
    """Least-squares fit of ``F = model(z0 − z, **params, **fixed)`` (0 where z ≥ z0).

    `params`: the free model parameters and their initial values (None: estimated from a
    Hertz fit for ``E``, ``E_star``, ``t``); `fixed`: further keyword arguments of the model
    (e.g. ``r``, ``nu``, a table's ``contact``). `contact_point_m`: hold the contact point
    there (default: free, fitted). `delta_max`: fit only points with δ ≤ delta_max, and
    `delta_min`: leave out the contact points with 0 < δ < delta_min (the non-contact part
    stays) — both with respect to the fitted contact, iterated until the selection is stable;
    `precontact_m`: keep only this length of the non-contact part (default: all of it).
    `log_params`: names fitted as logarithms (default: those in :data:`POSITIVE_PARAMS`).
    `bounds`: SI bounds per parameter (default: a factor 10⁶ around the start for log
    parameters, unbounded otherwise; the contact point within the z range).
    `interval`: ``'jacobian'`` or ``'profile'`` (the latter for `profile_param`, default the
    first free parameter; the others get Jacobian intervals). `start_contact_m`: a first
    guess of the contact point added to the automatic ones.
    """
    if interval not in INTERVAL_METHODS:
        raise InputError(
            f"unknown interval method '{interval}': choose one of {', '.join(INTERVAL_METHODS)}"
        )
    if not 0 < level < 1:
        raise InputError(f"interval level must be between 0 and 1, got {level}")
    fixed = dict(fixed or {})
    names = list(params)
    overlap = set(names) & set(fixed)
    if overlap:
        raise InputError(f"parameters both free and fixed: {sorted(overlap)}")
    if not names and contact_point_m is not None:
        raise InputError("nothing to fit: no free parameter and the contact point is held")
    d = _data(data)
    z_all, f_all = d.z, d.f
    log_set = set(POSITIVE_PARAMS if log_params is None else log_params)

    # starting contact point and amplitude from a global Hertz scan (not needed when the
    # contact is held and every initial value is given, e.g. the onset-sensitivity re-fits)
    if contact_point_m is None or any(params[n] is None for n in names):
        z0h, ch = _hertz_scan(z_all, f_all)
    else:
        z0h, ch = float(contact_point_m), 0.0
    values0 = _initial_values(params, fixed, d, z0h, ch)
    for n in names:
        if n in log_set and not values0[n] > 0:
            raise InputError(f"initial value of '{n}' must be > 0 (fitted in log space)")
    z0_start = float(contact_point_m) if contact_point_m is not None else z0h

    def select(z0):
        keep = fit_window(z_all, z0, delta_max, delta_min)
        if precontact_m is not None:
            keep &= (z_all - z0) <= precontact_m
        return keep

    warnings: list[str] = []
    keep = select(z0_start)
    prev: tuple[dict[str, float], float] | None = None
    for _iteration in range(4):
        z, f = z_all[keep], f_all[keep]
        if z.size < 3 + len(names):
            raise InputError(
                f"{d.label}: {z.size} points in the fit window; need more (increase delta_max)"
            )
        prob = _Problem(
            z, f, model, names, [n in log_set for n in names],
            [1.0 if n in log_set else (abs(values0[n]) or 1.0) for n in names],
            fixed, None if contact_point_m is None else float(contact_point_m),
            zref=z0_start, L=max(float(np.ptp(z)), 1e-12), w=d.noise,
        )
        lb, ub = _bounds(prob, values0, bounds, z)
        if prev is None:
            extra = [start_contact_m] if start_contact_m is not None else []
            quick = None
            if prob.contact_free and n_grid > 1:
                # Hertz at the scan's contact point, on this window: the bar for "good"
                rss_h = float(_hertz_profile(z, f, np.array([z0h]))[0][0])
                quick = _quick_start(prob, values0, extra[0] if extra else z0_start, lb, ub,
                                     rss_h)
            if quick is None:
                theta = _start(prob, values0, z0_start, lb, ub, d, n_grid, extra)
        else:
            quick = None
            theta = np.clip(prob.to_theta(*prev), lb, ub)
        if quick is not None:  # the quick start is already the full fit on this window
            theta, res = quick
        else:
            try:
                theta, _cost, res = prob.solve(theta, lb, ub)
            except _NonFinite as exc:
                raise InputError(f"{d.label}: {exc}") from None
        prev = prob.from_theta(theta)
        new_keep = select(prev[1])
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
        z0_start = prev[1]

    vals, z0 = prob.from_theta(theta)
    n = prob.z.size
    p = prob.size
    dof = max(n - p, 1)
    try:
        rfit = prob.resid(theta)
    except _NonFinite as exc:
        raise InputError(f"{d.label}: the fit ended outside the model's range: {exc}") from None
    rss_scaled = float(rfit @ rfit)
    s2 = rss_scaled / dof
    J = _final_jacobian(prob, theta, lb, ub)
    with np.errstate(all="ignore"):
        JTJ = J.T @ J
    if not np.all(np.isfinite(JTJ)):
        # never hand NaN/inf to LAPACK (it prints to stderr): no interval from this J
        cond, pinv = np.inf, np.full(JTJ.shape, np.nan)
        J = np.where(np.isfinite(J), J, 0.0)
    else:
        try:  # one SVD for the condition number and the pseudo-inverse
            U, sv, Vt = np.linalg.svd(JTJ)
            cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
            keep = sv > 1e-15 * sv[0]
            pinv = (Vt[keep].T / sv[keep]) @ U[:, keep].T
        except np.linalg.LinAlgError:
            cond, pinv = np.inf, np.full(JTJ.shape, np.nan)
    if not np.isfinite(cond) or cond > 1e14:
        warnings.append(
            "the parameters are not all determined by this curve (singular Jacobian): "
            "intervals are unreliable; fix a parameter or fit a deeper curve"
        )
    # heteroscedasticity-consistent (HC1, "sandwich") covariance: in contact the residual
    # noise is (1 + S/k) x the baseline's, S = dF/dδ, because the deflection noise enters the
    # tip position z = h - d too (measured: 1.17 x at the deep end of the PDMS sample scene,
    # 1 + S/k = 1.16-1.18); one s² for all points made E's interval ~10 % too narrow
    meat = (J * (rfit * rfit)[:, None]).T @ J
    cov = pinv @ meat @ pinv * (n / dof)
    se_th = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(se_th, se_th)
    corr = np.where(np.isfinite(corr), corr, np.nan)
    q = _tq(dof, level)

    all_names = names + (["contact_point_m"] if prob.contact_free else [])
    values = dict(vals)
    if prob.contact_free:
        values["contact_point_m"] = z0
    se: dict[str, float] = {}
    intervals: dict[str, tuple[float, float]] = {}
    methods: dict[str, str] = {}
    at_bound: list[str] = []
    for i, name in enumerate(all_names):
        lo_th, hi_th = theta[i] - q * se_th[i], theta[i] + q * se_th[i]
        se[name], intervals[name] = _to_si(prob, i, theta[i], se_th[i], lo_th, hi_th)
        if i < len(names):  # an interval never extends beyond the parameter's bounds
            b_lo, b_hi = _to_si(prob, i, 0.0, 0.0, lb[i], ub[i])[1]
            intervals[name] = (max(intervals[name][0], b_lo), min(intervals[name][1], b_hi))
        methods[name] = "jacobian"
        if np.isclose(theta[i], lb[i], rtol=0, atol=1e-6 * max(1, abs(lb[i]))) or np.isclose(
            theta[i], ub[i], rtol=0, atol=1e-6 * max(1, abs(ub[i]))
        ):
            warnings.append(f"'{name}' ended on its bound ({values[name]:.4g}): not a minimum")
            at_bound.append(name)

    interval_error = None
    if interval == "profile" and all_names:
        target = profile_param or (names[0] if names else "contact_point_m")
        if target not in all_names:
            raise InputError(f"cannot profile '{target}': free parameters are {all_names}")
        j = all_names.index(target)
        try:
            with np.errstate(all="ignore"):
                lo_th, hi_th, notes = _profile_interval(prob, theta, j, lb, ub, rss_scaled,
                                                        q * q * s2, max(se_th[j], 1e-6))
        except (_NonFinite, AfmfitError, ArithmeticError, ValueError) as exc:
            interval_error = (f"profile interval of {target} not computed "
                              f"({stage_message(exc)}); the Jacobian interval is kept")
            warnings.append(interval_error)
        else:
            warnings.extend(notes)
            _, intervals[target] = _to_si(prob, j, theta[j], se_th[j], lo_th, hi_th)
            methods[target] = "profile"

    resid_si = rfit * prob.w  # = prediction - data, N
    rss = float(resid_si @ resid_si)
    tss = float(np.sum((prob.f - np.mean(prob.f)) ** 2))
    dmax_fit = float(np.max(z0 - prob.z)) if n else 0.0
    success = bool(res.success) if res is not None else True
    return ModelFit(
        names=all_names,
        values={k: float(v) for k, v in values.items()},
        se=se,
        intervals=intervals,
        interval_method=methods,
        level=level,
        corr=corr,
        fixed=fixed,
        contact_point_m=float(z0),
        contact_free=prob.contact_free,
        rms_N=math.sqrt(rss / n),
        r2=1.0 - rss / tss if tss > 0 else float("nan"),
        sigma_N=math.sqrt(rss / dof),
        n_points=n,
        dof=dof,
        delta_max_m=dmax_fit,
        success=success,
        message=str(res.message) if res is not None else "no free parameter",
        nfev=prob.nfev,
        warnings=warnings,
        log_params=tuple(n for n in names if n in log_set),
        bounds=_si_bounds(prob, lb, ub),
        at_bound=at_bound,
        interval_error=interval_error,
    )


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
        phys = PHYSICAL_BOUNDS.get(name, (-np.inf, np.inf))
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
        lb.append((float(np.min(z)) - prob.zref) / prob.L)
        ub.append((float(np.max(z)) - prob.zref) / prob.L)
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


#: a first fit whose reduced chi-square (residuals in units of the baseline noise) is below
#: this is consistent with the noise: the grid of starting contact points is skipped
QUICK_CHI2 = 1.5


def _quick_start(prob: _Problem, values0, z0, lb, ub, rss_hertz):
    """One full fit from the best single guess of the contact point: (θ, result), or None
    unless good.

    "Good": consistent with the noise (reduced chi-square <= :data:`QUICK_CHI2`), or at
    least as good as the global Hertz optimum `rss_hertz` (scan over every contact point).
    Otherwise the caller falls back to the grid of :func:`_start`.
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
        th, cost, res = prob.solve(th0, lb, ub)
    except (_NonFinite, ValueError, FloatingPointError, InputError):
        return None
    if not np.isfinite(cost) or cost >= 0.5 * _PENALTY ** 2:
        return None
    dof = max(prob.z.size - prob.size, 1)
    if 2.0 * cost / dof <= QUICK_CHI2:
        return th, res
    if rss_hertz is not None and 2.0 * cost * prob.w ** 2 <= rss_hertz * (1.0 + 1e-3):
        return th, res
    return None


def _start(prob: _Problem, values0, z0h, lb, ub, d: _Data, n_grid: int, extra) -> np.ndarray:
    """Robust start: grid of contact points (other parameters sub-fitted), best one."""
    if not prob.contact_free:
        return np.clip(prob.to_theta(values0, None), lb, ub)
    # grid half-width: several noise depths, at least a tenth of the indentation range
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
    best = None
    j = prob.size - 1
    nfev = 20 * max(len(prob.names), 1)
    for c in cands:
        if not zlo < c <= zhi:
            continue
        th0 = prob.to_theta(values0, c)
        th0 = np.clip(th0, lb, ub)
        try:
            th, cost, _ = prob.solve(th0, lb, ub, hold=(j,), max_nfev=nfev, tol=1e-6)
        except (_NonFinite, ValueError, FloatingPointError, InputError):
            continue
        if best is None or cost < best[1]:
            best = (th, cost)
    if best is None:
        raise InputError(f"{d.label}: the model could not be evaluated at any starting point")
    return best[0]


def _profile_interval(prob, theta, j, lb, ub, rss_min, thresh, h0, max_expand=12):
    """Profile-likelihood limits of θ_j: where RSS_prof(θ_j) − RSS_min = thresh (scaled)."""
    from scipy.optimize import brentq

    notes: list[str] = []
    cache = {"theta": theta.copy()}

    def g(v):
        th0 = cache["theta"].copy()
        th0[j] = v
        th, cost, _ = prob.solve(th0, lb, ub, hold=(j,), tol=1e-9)
        cache["theta"] = th
        return 2.0 * cost - rss_min - thresh

    limits = []
    for sign in (-1.0, 1.0):
        cache["theta"] = theta.copy()
        a, h = theta[j], h0
        b = None
        for _ in range(max_expand):
            v = theta[j] + sign * h
            if v <= lb[j] or v >= ub[j]:
                v = lb[j] if sign < 0 else ub[j]
                if g(v) < 0:
                    notes.append("profile interval reaches the parameter bound")
                    limits.append(v)
                    b = None
                    break
                b = v
                break
            if g(v) > 0:
                b = v
                break
            a = v
            h *= 2.0
        else:
            notes.append("profile interval: no crossing found; open-ended")
            limits.append(theta[j] + sign * h)
            continue
        if b is None:
            continue
        cache["theta"] = theta.copy()
        lo_, hi_ = sorted((a, b))
        root = brentq(g, lo_, hi_, xtol=1e-4 * h0, rtol=1e-10) if lo_ != hi_ else lo_
        limits.append(root)
    return min(limits), max(limits), notes


# --------------------------------------------------------------------------------------
# convenience fits
# --------------------------------------------------------------------------------------
def powerlaw(data: CurveLike, contact_point_m: float, *, r: float | None = None,
             delta_max: float | None = None):
    """Power law ``F = a δ^b`` on 0 < δ ≤ δ_max (default r/4), unweighted on F.

    Returns (:class:`afmfit.reference.PowerLawFit`, deepest δ used [m]).
    """
    from afmfit import reference

    if delta_max is None:
        if r is None:
            raise InputError("power law: give delta_max or the tip radius r (δ_max = r/4)")
        delta_max = 0.25 * float(r)
    d = _data(data)
    delta = contact_point_m - d.z
    m = (delta > 0) & (delta <= delta_max)
    if int(m.sum()) < 3:
        raise InputError(
            f"{d.label}: only {int(m.sum())} points with 0 < δ ≤ {delta_max:.3g} m for the power "
            "law; need at least 3"
        )
    if int(np.sum(m & (d.f > 0))) < 3:
        raise InputError(f"{d.label}: fewer than 3 points with a positive force in 0 < δ ≤ "
                         f"{delta_max:.3g} m for the power law")
    return reference.powerlaw_fit(delta[m], d.f[m]), float(np.max(delta[m]))


def hertz_E_Pa(data: CurveLike, r: float, nu: float = 0.5, **kw) -> ModelFit:
    """Hertz (paraboloid) fit of E, contact point free unless `contact_point_m` is given.

    ``F = 4/3 E/(1−ν²) sqrt(r) δ^1.5`` — what nanite / JPK DP report. `kw` go to
    :func:`fit_model`.
    """
    return fit_model(data, hertz_model, {"E": None}, {"r": r, "nu": nu}, **kw)


def sneddon_E_Pa(data: CurveLike, r: float, nu: float = 0.5, start_E: float | None = None,
                 **kw) -> ModelFit:
    """Sneddon (exact rigid sphere) fit of E, contact point free unless given; `start_E`: a
    first guess of E (default: from the Hertz scan)."""
    return fit_model(data, sneddon_model, {"E": start_E}, {"r": r, "nu": nu}, **kw)


def _matched_E(model, fixed, E0: float, f_ref: float, depth: float, steps: int = 2) -> float:
    """E at which ``model(depth, E=E, **fixed)`` equals `f_ref` (a start value): `steps`
    fixed-point steps E <- E f_ref/F(E), the first exact for a force proportional to E, the
    next ones closing in when tension makes it sub-linear. E0 if that fails."""
    E = float(E0)
    if not (depth > 0 and f_ref > 0 and E > 0):
        return E0
    try:
        for _ in range(steps):
            with np.errstate(all="ignore"):
                f = float(np.asarray(model(np.array([depth]), E=E, **fixed))[0])
            if not (f > 0 and math.isfinite(f)):
                return E0
            E *= f_ref / f
    except AfmfitError:
        return E0
    return E if E > 0 and math.isfinite(E) else E0


def noise_shift_m(fit: ModelFit, model: ModelFn, noise_N: float) -> float:
    """The baseline noise width as a distance: depth at which the fitted force reaches σ."""
    return _noise_depth(model, fit.params, noise_N, max(fit.delta_max_m, 1e-12))


def onset_sensitivity(
    data: CurveLike,
    model: ModelFn,
    params: Mapping[str, float | None],
    fixed: Mapping[str, Any] | None = None,
    *,
    contact_point_m: float,
    parameter: str | None = None,
    shift_m: float | None = None,
    shifts: Sequence[float] = DEFAULT_SHIFTS,
    value_at_zero: float | None = None,
    **kw,
) -> tuple[np.ndarray, np.ndarray]:
    """Re-fit `parameter` with the onset held at ``contact_point_m + k·shift_m`` (seed fig. 12).

    `shifts`: the multiples k. `shift_m`: the unit shift (default: the baseline noise width
    as a distance, :func:`noise_shift_m`, from a fit at `contact_point_m`). A positive shift
    moves the contact away from the sample (earlier onset, deeper indentation). The other
    free parameters are re-fitted at each onset. `value_at_zero`: the value at shift 0 when
    already known (the fit at `contact_point_m` with the onset free), used instead of a
    re-fit. Returns (shift_m, value) arrays; NaN where a fit failed.
    """
    parameter = parameter or next(iter(params))
    if parameter not in params:
        raise InputError(f"onset sensitivity: '{parameter}' is not a free parameter")
    start = dict(params)
    if shift_m is None:
        base = fit_model(data, model, params, fixed, contact_point_m=contact_point_m, **kw)
        shift_m = noise_shift_m(base, model, _data(data).noise)
        start = {k: base.values[k] for k in params}
    ks = np.asarray(shifts, dtype=float)
    out = np.full(ks.size, np.nan)
    lean = set(kw) <= {"delta_max", "delta_min", "log_params", "bounds"} and all(
        v is not None for v in start.values())
    d = _data(data) if lean else None
    todo = [i for i in range(ks.size) if not (ks[i] == 0 and value_at_zero is not None)]
    pre_solved: dict[float, dict[str, float]] = {}
    if lean and todo and getattr(model_gradient(model), "array_params", False):
        got = _held_refits_batched(d, model, start, fixed or {}, contact_point_m,
                                   ks[todo] * shift_m, **kw)
        if got is not None:
            out[todo] = got[:, list(start).index(parameter)]
            if value_at_zero is not None:
                out[ks == 0] = float(value_at_zero)
            if np.all(np.isfinite(out)):
                return ks * shift_m, out
            # the ones the batch left: one at a time below, keeping the batch's others
            for j, i in enumerate(todo):
                if np.all(np.isfinite(got[j])) and ks[i] != 0:
                    pre_solved[float(ks[i])] = dict(zip(start, got[j], strict=True))
    # one at a time, from the unshifted onset outwards, each started from its neighbour
    order = sorted(range(ks.size), key=lambda i: (abs(ks[i]), ks[i]))
    solved: dict[float, dict[str, float]] = {0.0: dict(start), **pre_solved}
    for i in order:
        k = float(ks[i])
        if k == 0 and value_at_zero is not None:
            out[i] = float(value_at_zero)
            continue
        if k in pre_solved:
            out[i] = pre_solved[k][parameter]
            continue
        near = min(solved, key=lambda q: (abs(q - k), -abs(q)))
        guess = dict(solved[near])
        back = near - math.copysign(1.0, k) if near != 0 else None
        if back is not None and back in solved and lean:
            # linear extrapolation from the two solved neighbours (log values in log space)
            for n in start:
                a, b = solved[near][n], solved[back][n]
                guess[n] = (a * a / b if n in _log_set(kw) and a > 0 and b > 0
                            else 2 * a - b)
        try:
            if lean:
                vals = _held_refit(d, model, guess, fixed or {},
                                   contact_point_m + k * shift_m, **kw)
            else:
                vals = fit_model(data, model, start, fixed,
                                 contact_point_m=contact_point_m + k * shift_m, **kw).values
        except AfmfitError:
            continue
        solved[k] = {n: vals[n] for n in start}
        out[i] = vals[parameter]
    return ks * shift_m, out


def fit_window(z, z0, delta_max=None, delta_min=None) -> np.ndarray:
    """The points fitted for contact point z0: δ = z0 − z ≤ `delta_max` (all if None), and
    not 0 < δ < `delta_min` (the non-contact part always stays). Boolean mask."""
    dd = z0 - np.asarray(z)
    keep = np.ones(dd.size, dtype=bool) if delta_max is None else dd <= delta_max
    if delta_min:
        keep &= ~((dd > 0) & (dd < delta_min))
    return keep


def _held_refits_batched(d: _Data, model, start, fixed, z0, shifts_m, delta_max=None,
                         delta_min=None, log_params=None, bounds=None, tol=1e-6,
                         max_iter=30) -> np.ndarray | None:
    """The onset-held re-fits at z0 + shifts_m, all at once: SI values (K, p), or None.

    Gauss-Newton with per-problem step halving on the stacked problems, one model-gradient
    call for all of them per iteration (the model's gradient must take array parameters,
    ``grad.array_params``); started from the linear response dθ/dz0 of the fit at z0.
    Same windows, bounds and tolerance as :func:`_held_refit` (tests: equal to 1e-6). None
    when any problem cannot make progress: the caller re-fits one at a time.
    """
    grad = model_gradient(model)
    log_set = set(POSITIVE_PARAMS if log_params is None else log_params)
    names = list(start)
    p = len(names)
    logs = np.array([n in log_set for n in names])
    scales = np.array([1.0 if lg else (abs(start[n]) or 1.0) for n, lg in zip(
        names, logs, strict=True)])
    z0s = z0 + np.asarray(shifts_m, dtype=float)

    keeps = [fit_window(d.z, zc, delta_max, delta_min) for zc in z0s]
    sizes = np.array([int(k.sum()) for k in keeps])
    if np.any(sizes < 3 + p):
        return None
    seg = np.repeat(np.arange(z0s.size), sizes)
    zc = np.concatenate([d.z[k] for k in keeps])
    fc = np.concatenate([d.f[k] for k in keeps])
    dl = z0s[seg] - zc
    m = dl > 0
    L = max(float(np.ptp(d.z)), 1e-12)
    keep0 = fit_window(d.z, z0, delta_max, delta_min)
    prob0 = _Problem(d.z[keep0], d.f[keep0], model, names, list(logs), list(scales),
                     fixed, None, zref=float(z0), L=L, w=d.noise)
    lb, ub = _bounds(prob0, start, bounds, prob0.z)
    lb, ub = lb[:p], ub[:p]
    th0 = prob0.to_theta(start, float(z0))

    def evaluate(th, act):
        """(cost, g = Jᵀr, H = JᵀJ) of the problems in `act` (bool, K) at their θ rows."""
        pts = act[seg]                                       # the points of those problems
        ma = m[pts]
        v = np.where(logs, np.exp(th[act]), th[act] * scales)  # (K_act, p) SI values
        va = v[np.cumsum(act)[seg[pts]] - 1][ma]
        with np.errstate(all="ignore"):
            F, _, parts = grad(dl[pts][ma], wrt=tuple(names),
                               **{n: va[:, i] for i, n in enumerate(names)}, **fixed)
        n_pts = int(pts.sum())
        pred = np.zeros(n_pts)
        pred[ma] = F
        r = (pred - fc[pts]) / d.noise
        J = np.zeros((n_pts, p))
        for i, n in enumerate(names):
            J[ma, i] = parts[n] * (va[:, i] if logs[i] else scales[i]) / d.noise
        if not (np.isfinite(r).all() and np.isfinite(J).all()):
            raise _NonFinite("non-finite model values in the batched re-fits")
        offs = np.concatenate([[0], np.cumsum(sizes[act])[:-1]])
        cost = np.add.reduceat(r * r, offs)
        g = np.add.reduceat(J * r[:, None], offs, axis=0)
        H = np.add.reduceat(J[:, :, None] * J[:, None, :], offs, axis=0)
        return cost, g, H

    def gn_step(g, H, th):
        # projected Gauss-Newton: a component on its bound whose descent direction leaves
        # the box is frozen (so a re-fit that runs to a bound converges there)
        frozen = ((th <= lb + 1e-12) & (g > 0)) | ((th >= ub - 1e-12) & (g < 0))
        if np.any(frozen):
            H = H.copy()
            g = np.where(frozen, 0.0, g)
            fr = frozen[:, :, None] | frozen[:, None, :]
            H[fr] = 0.0
            idx = np.arange(p)
            H[:, idx, idx] = np.where(frozen, 1.0, H[:, idx, idx])
        st = np.linalg.solve(H, -g[..., None])[..., 0]
        # a trust radius of MAX_STEP in θ (e-folds of a log parameter): a re-fit running
        # to a bound walks there in a few accepted steps instead of many halvings
        big = np.abs(st).max(axis=1, keepdims=True)
        return st * np.minimum(1.0, _MAX_STEP / np.maximum(big, 1e-300))

    try:
        # start: the linear response of the free parameters to the contact point at z0
        J0 = prob0.jac(th0)
        if not np.all(np.isfinite(J0)):
            return None
        slope = np.linalg.lstsq(J0[:, :p], -J0[:, p], rcond=None)[0] / L
        th = np.clip(th0[:p][None, :] + np.outer(z0s - z0, slope), lb, ub)
        cost, g, H = evaluate(th, np.ones(z0s.size, dtype=bool))
        step = gn_step(g, H, th)
        lam = np.ones(z0s.size)
        done = np.zeros(z0s.size, dtype=bool)
        failed = np.zeros(z0s.size, dtype=bool)
        for _ in range(max_iter):
            small = ~done & ~failed & (np.abs(step).max(axis=1) <= tol)
            th[small] = np.clip(th[small] + step[small], lb, ub)
            done |= small
            if (done | failed).all():
                break
            act = ~done & ~failed
            trial = th.copy()
            # along the step only as far as the box allows (clipping would turn it)
            trial[act] = np.clip(th[act] + (lam[act] * _feasible(th[act], step[act], lb, ub))[
                :, None] * step[act], lb, ub)
            ct, gt, Ht = np.full(z0s.size, np.inf), np.zeros_like(g), np.zeros_like(H)
            ct[act], gt[act], Ht[act] = evaluate(trial, act)  # the unfinished ones only
            acc = act & (ct <= cost * (1.0 + 1e-12))
            # no better point within tol of the current one: converged (at a bound)
            stuck = act & ~acc & (np.abs(lam[:, None] * step).max(axis=1) <= tol)
            done |= stuck
            th[acc], cost[acc], g[acc], H[acc] = trial[acc], ct[acc], gt[acc], Ht[acc]
            lam[acc] = 1.0
            if np.any(acc):
                step[acc] = gn_step(g[acc], H[acc], th[acc])
            lam[act & ~acc & ~stuck] *= 0.5
            failed |= act & (lam < 1e-3)
    except (_NonFinite, AfmfitError, np.linalg.LinAlgError):
        return None
    out = np.where(logs, np.exp(np.clip(th, -700.0, 700.0)), th * scales)
    out[~done] = np.nan  # not converged: the caller re-fits these one at a time
    return out


def _feasible(th, step, lb, ub):
    """Per row, the largest fraction (<= 1) of `step` that keeps θ inside [lb, ub];
    components already on a bound (frozen by the projected step) do not limit it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        room = np.where(step < 0, (lb - th) / step, np.where(step > 0, (ub - th) / step,
                                                             np.inf))
    room = np.where(room > 1e-12, room, np.inf)
    return np.minimum(1.0, room.min(axis=1))


def _log_set(kw) -> set:
    lp = kw.get("log_params")
    return set(POSITIVE_PARAMS if lp is None else lp)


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
    theta = _gauss_newton(prob, theta0, lb, ub, tol=1e-6) if prob.grad is not None else None
    if theta is None:
        try:
            theta, _, _ = prob.solve(theta0, lb, ub, tol=1e-8)
        except _NonFinite as exc:
            raise InputError(f"{d.label}: {exc}") from None
    return prob.from_theta(theta)[0]


def _gauss_newton(prob: _Problem, theta0, lb, ub, tol: float = 1e-8, max_iter: int = 25):
    """Gauss-Newton with step halving for a warm-started problem with few parameters.

    One model-and-gradient evaluation per iteration (``least_squares`` evaluates the model
    and its Jacobian separately and, started this close, spends most of its time in set-up:
    ~4x slower for the onset-sensitivity re-fits, benchmarks/fit_speed.py). Stops when the
    Gauss-Newton step changes no component of θ by more than `tol` (that last step is taken
    without evaluating the model again); returns None when it cannot make progress
    (the caller then falls back to ``least_squares``).
    """
    th = np.asarray(theta0, dtype=float)
    try:
        r, J = prob._with_jac(th)
    except _NonFinite:
        return None
    cost = float(r @ r)
    for _ in range(max_iter):
        g, H = J.T @ r, J.T @ J
        # projected: a component on its bound whose descent direction leaves the box is
        # frozen, so a fit that runs to a bound converges there instead of failing
        frozen = ((th <= lb + 1e-12) & (g > 0)) | ((th >= ub - 1e-12) & (g < 0))
        if np.any(frozen):
            g = np.where(frozen, 0.0, g)
            H = np.where(frozen[:, None] | frozen[None, :], 0.0, H) + np.diag(
                frozen.astype(float))
        if not (np.all(np.isfinite(H)) and np.all(np.isfinite(g))):
            return None
        try:
            step = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:
            return None
        if float(np.max(np.abs(step))) <= tol:  # converged (quadratically): take it as is
            return np.minimum(np.maximum(th + step, lb), ub)
        lam = 1.0
        # along the step only as far as the box allows (clipping would turn it)
        alpha = float(_feasible(th[None, :], step[None, :], lb, ub)[0])
        while True:
            tn = np.minimum(np.maximum(th + lam * alpha * step, lb), ub)
            try:
                rn, Jn = prob._with_jac(tn)
                cn = float(rn @ rn)
            except _NonFinite:
                cn = math.inf
            if cn <= cost * (1.0 + 1e-12):
                break
            if float(np.max(np.abs(lam * step))) <= tol:  # no better point within tol
                return th
            lam *= 0.5
            if lam < 1e-3:
                return th if float(np.max(np.abs(step))) <= 1e3 * tol else None
        done = float(np.max(np.abs(tn - th))) <= tol
        th, r, J, cost = tn, rn, Jn, cn
        if done:
            return th
    return None


def apparent_E(
    data: CurveLike,
    contact_point_m: float,
    r: float,
    nu: float = 0.5,
    *,
    depths_m: Sequence[float] | None = None,
    n: int = 20,
    min_points: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """Apparent Hertz E against depth: E fitted on 0 < δ ≤ δ_max, contact held, for growing δ_max.

    Closed-form least squares on F = c δ^1.5, E = 3 c (1−ν²) / (4 sqrt r). Default depths:
    `n` geometrically spaced values from the depth that holds `min_points` contact points to
    the deepest indentation. A depth-dependent E (decreasing with depth) is the signature of
    surface tension (or of a wrong contact point). Returns (depth_m, E_app_Pa).
    """
    d = _data(data)
    delta = contact_point_m - d.z
    m = delta > 0
    dd, ff = delta[m], d.f[m]
    if dd.size < min_points:
        raise InputError(f"{d.label}: {dd.size} points in contact; need {min_points}")
    order = np.argsort(dd)
    dd, ff = dd[order], ff[order]
    if depths_m is None:
        lo, hi = dd[min_points - 1], dd[-1]
        depths = np.geomspace(lo, hi, n) if hi > lo else np.array([hi])
    else:
        depths = np.asarray(depths_m, dtype=float)
    g = dd**1.5
    cg2 = np.concatenate(([0.0], np.cumsum(g * g)))
    cgf = np.concatenate(([0.0], np.cumsum(g * ff)))
    k = np.searchsorted(dd, depths * (1 + 1e-12), side="right")
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(k > 0, cgf[k] / cg2[k], np.nan)
    E = 0.75 * c * (1.0 - nu * nu) / math.sqrt(r)
    return depths, E


def adhesion_check(
    data: CurveLike,
    retract: CurveLike | None = None,
    *,
    contact_point_m: float | None = None,
    warn_fraction: float = ADHESION_WARN_FRACTION,
) -> dict[str, Any]:
    """Snap-in and pull-off forces; a warning when pull-off is not small against max force.

    Snap-in: the most negative approach force before contact (z > contact point, or before
    the force starts its final rise when no contact is given); pull-off: the most negative
    force of the retract segment (a Curve's own retract when `retract` is None). Both ≤ 0
    (0: none). The warning is set when |pull-off| > `warn_fraction` × the maximum approach
    force: the fitted models have no tip–sample adhesion.
    """
    d = _data(data)
    fmax = float(np.max(d.f))
    if contact_point_m is not None:
        pre = d.z > contact_point_m
    else:
        imax = int(np.argmax(d.f))
        pre = np.arange(d.f.size) < imax
    snap = float(min(0.0, np.min(d.f[pre]))) if np.any(pre) else 0.0
    ret = retract if retract is not None else _retract_of(data)
    pull = None
    if ret is not None:
        rp = _as_prepared(ret, "retract") if not isinstance(ret, Prepared) else ret
        pull = float(min(0.0, np.min(rp.force_N)))
    ratio = abs(pull) / fmax if (pull is not None and fmax > 0) else None
    warning = None
    # a pull-off within the noise (5 σ of the baseline) is noise, not adhesion
    if ratio is not None and ratio > warn_fraction and abs(pull) > 5.0 * d.noise:
        warning = (
            f"adhesion: pull-off force {pull:.3g} N is {100 * ratio:.0f} % of the maximum "
            f"indentation force {fmax:.3g} N (> {100 * warn_fraction:.0f} %); the model has no "
            "tip-sample adhesion, so E and t are biased"
        )
    return {
        "snap_in_N": snap,
        "pull_off_N": pull,
        "max_force_N": fmax,
        "pull_off_fraction": ratio,
        "noise_N": d.noise,
        "warning": warning,
    }


class Eq3Check(NamedTuple):
    """τ from [Seed] eq. 3 (NaN outside its range) and an explanation when not usable."""

    tau: float
    message: str | None


_SNEDDON_B: list[float] = []


def _sneddon_b() -> float:
    """b of the canonical power-law fit of a pure Sneddon curve (≈ 1.49), cached."""
    if not _SNEDDON_B:
        from afmfit import reference

        _SNEDDON_B.append(reference.canonical_powerlaw(
            lambda dl: reference.sneddon_force(dl, 1.0, 1.0), 1.0).b)
    return _SNEDDON_B[0]


def seed_eq3_crosscheck(b: float, se_b: float | None = None) -> Eq3Check:
    """The seed's eq. 3 estimate ``τ = 0.2 {0.41/(b − 1.09) − 1}^1.15``, guarded.

    NaN with a message for b ≥ 1.5 or b ≤ 1.09 (outside the formula). Eq. 3 is a Boltzmann
    fit of b(τ) whose τ = 0 end is the Hertz b = 1.5; a pure Sneddon curve already gives
    b ≈ 1.49 on [0, r/4], so a b within ~2 se_b (or 0.005) of that value gets τ but with the
    message that tension is not detectable by eq. 3.
    """
    from afmfit import reference

    b = float(b)
    if not np.isfinite(b):
        return Eq3Check(float("nan"), "eq. 3: b is not finite")
    lo = reference.SEED_EQ3["b_min"]
    hi = lo + reference.SEED_EQ3["span"]
    if b >= hi:
        return Eq3Check(float("nan"), f"eq. 3 needs b < {hi:g} (got b = {b:.4f}): no tension "
                        "detectable, use Hertz/Sneddon")
    if b <= lo:
        return Eq3Check(float("nan"), f"eq. 3 needs b > {lo:g} (got b = {b:.4f}): outside the "
                        "range of the seed's fit")
    tau = float(reference.seed_eq3_tau(b))
    bs = _sneddon_b()
    tol = max(2.0 * se_b, 0.005) if se_b is not None and np.isfinite(se_b) else 0.005
    if b >= bs - tol:
        return Eq3Check(tau, f"b = {b:.4f} is within {tol:.3g} of the pure Sneddon value "
                        f"{bs:.4f}: tension not detectable by eq. 3 (τ = {tau:.3g} is an upper "
                        "estimate of geometry, not tension)")
    return Eq3Check(tau, None)


# used above, defined with the stages of a curve (result.py, stages.py)
from afmfit.fitting.result import _is_plain, _jsonable  # noqa: E402
from afmfit.fitting.stages import stage_message  # noqa: E402
