"""Adhesive force models of the retract curve: JKR on the exact sphere, and with surface tension.

With linearised tension the contact held at radius a is linear in the depth, F = K(a) δ − b(a),
and the Griffith condition gives both branches of the adhesive curve in closed form,
``δ(a) = δ1(a) − sqrt(4π a w / K'(a))``, ``F(a) = K(a) δ(a) − b(a)`` (docs/method/
solver-and-table.md, "Adhesive contact"); everything is dimensionless in r and E* (K in E* r,
b and F in E* r², w̃ = w/(E* r), τ = t/(r E*)). The contact functions come from a provider
(:class:`AdhesiveCurves`): :class:`JKRSphereCurves` here (τ = 0, analytic: K = 2a), the
adhesive force table (``afmfit.forcetable.adhesive.load_adhesive``) with tension.

The instrument follows the equilibrium branch under cantilever control (stiffness k) until the
jump-off, where the base position Z = δ + F/k has its minimum over a (stability
dF/da + k dδ/da > 0); beyond it the tip is free, F = 0. So the force models here give, at a
measured indentation δ [m], the force on the stable branch where δ ≥ δ(a_jump), else 0: they
break the "zero force out of contact" of the contact laws (``adhesive = True``). On the stable
branch δ(a) is monotone; it is inverted on a geometric a grid (interpolation, then Newton
steps kept inside the grid cell), all points at once. Derivatives are analytic by the chain
rule at fixed δ (∂F/∂p|δ = ∂F/∂p|a − (dF/dδ) ∂δ/∂p|a); the jump-off depth is held (its
derivative is a Dirac at one point). See docs/method/fitting-engine.md ("Adhesive fits").
SI units at the interface: δ, r in m, E in Pa, t in N/m, w in J/m², k in N/m, F in N.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from afmfit.errors import InputError

__all__ = ["AdhesiveCurves", "JKRSphereCurves", "AdhesiveModel", "jkr_model",
           "jkr_tension_model", "adhesive_provider", "start_w", "ADHESIVE_MODELS"]

#: the contact radii (units of r) of the analytic provider: the sphere's own range, short of
#: a = r where δ1 diverges
JKR_A_RANGE = (1e-5, 0.95)
#: points of the a grid on which δ(a) is inverted and the jump-off found
N_GRID = 400
#: evaluations of the Newton inversion after the interpolation (the steps keep a in its grid
#: cell; the last evaluation's residual is taken up to first order: F + dF/dδ (δ − δ(a)))
N_NEWTON = 4
#: relative step in a of the central differences of δ1' and K'' when a provider lacks them
A_STEP = 1e-5
#: the registry names of the adhesive models
ADHESIVE_MODELS = ("jkr", "jkr_tension")


class AdhesiveCurves(Protocol):
    """What the adhesive models need of a provider of contact functions (dimensionless).

    Attributes
    ----------
    nu : float
        Poisson's ratio the functions were computed for (τ = 0 does not depend on it).
    tau_range : tuple of float
        (τ_min, τ_max) served.
    """

    nu: float
    tau_range: tuple[float, float]

    def a_range(self, tau: float) -> tuple[float, float]:
        """(a_min, a_max) resolved at τ, units of r."""

    def contact(self, tau: float, a) -> dict:
        """At contact radii `a` [r]: K [E* r], dK_da [E*], b [E* r²], delta1 [r], F1 [E* r²],
        dK_dtau, ddK_da_dtau, ddelta1_dtau, dF1_dtau; optionally d2K_da2, ddelta1_da and
        dF1_da (else central differences in a)."""


class JKRSphereCurves:
    """The exact sphere at τ = 0 (Sneddon's profile, flat-punch stiffness K = 2a).

    δ1 = (a/2) ln((1+a)/(1−a)), F1 = ½(a²+1) ln((1+a)/(1−a)) − a (units r, E* r²),
    b = K δ1 − F1; [Maugis] ch. 5 (afmfit.reference_adhesion). The τ-derivatives are not
    available (NaN): only τ = 0 is served.
    """

    tau_range = (0.0, 0.0)

    def __init__(self, nu: float = 0.5):
        self.nu = float(nu)

    def a_range(self, tau: float) -> tuple[float, float]:
        if tau != 0:
            raise InputError(f"the analytic JKR curves have no surface tension (τ = {tau:g}); "
                             "the adhesive force table serves τ > 0")
        return JKR_A_RANGE

    def contact(self, tau: float, a) -> dict:
        a = np.asarray(a, dtype=float)
        L = np.log1p(a) - np.log1p(-a)
        d1 = 0.5 * a * L
        F1 = 0.5 * (a * a + 1.0) * L - a
        K = 2.0 * a
        d1p = 0.5 * L + a / (1 - a * a)
        nan = np.full(a.shape, np.nan)
        return {"K": K, "dK_da": np.full(a.shape, 2.0), "b": K * d1 - F1, "delta1": d1,
                "F1": F1, "d2K_da2": np.zeros(a.shape), "ddelta1_da": d1p, "dF1_da": K * d1p,
                "dK_dtau": nan, "ddK_da_dtau": nan, "ddelta1_dtau": nan, "dF1_dtau": nan}


def _a_derivatives(provider, tau, a, c) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(δ1'(a), K''(a), F1'(a)): the provider's (``ddelta1_da``, ``d2K_da2``, ``dF1_da``), else
    central differences with relative step A_STEP (kept in the resolved range), so that they
    are the derivatives of the provider's own functions."""
    if all(k in c for k in ("ddelta1_da", "d2K_da2", "dF1_da")):
        return np.asarray(c["ddelta1_da"]), np.asarray(c["d2K_da2"]), np.asarray(c["dF1_da"])
    lo, hi = provider.a_range(tau)
    ap = np.minimum(a * (1 + A_STEP), hi)
    am = np.maximum(a * (1 - A_STEP), lo)
    cp, cm = provider.contact(tau, ap), provider.contact(tau, am)
    h = ap - am
    return ((cp["delta1"] - cm["delta1"]) / h, (cp["dK_da"] - cm["dK_da"]) / h,
            (cp["F1"] - cm["F1"]) / h)


def _branch(provider, tau: float, a, wt: float) -> dict[str, np.ndarray]:
    """The adhesive curve at contact radii `a` (dimensionless): D = δ/r = δ1 − s,
    F = F1 − K s (s = sqrt(4π a w̃/K')), their a-derivatives and the contact functions."""
    a = np.asarray(a, dtype=float)
    c = provider.contact(tau, a)
    K, Kp, d1 = c["K"], c["dK_da"], c["delta1"]
    d1p, Kpp, F1p = _a_derivatives(provider, tau, a, c)
    s = np.sqrt(4.0 * np.pi * a * wt / Kp)
    s_a = s * (0.5 / a - 0.5 * Kpp / Kp)
    return {"a": a, "D": d1 - s, "F": c["F1"] - K * s, "D_a": d1p - s_a,
            "F_a": F1p - Kp * s - K * s_a, "s": s, "c": c}


def _jump(provider, tau: float, wt: float, kt: float):
    """The cantilever's jump-off: the minimum over a of Z = D + F/k̃ (k̃ = k/(E* r); inf:
    displacement control), the lower end of the range if Z has no interior minimum there.

    Returns (a_jump, D_jump, F_jump, grid, D_grid): the grid of the stable branch from a_jump
    to the largest resolved radius and D on it (non-decreasing), for the inversion."""
    lo, hi = provider.a_range(tau)
    grid = np.geomspace(lo, hi, N_GRID)
    g = _branch(provider, tau, grid, wt)
    Z = g["D"] + (g["F"] / kt if np.isfinite(kt) else 0.0)
    i = int(np.argmin(Z))
    if 0 < i < grid.size - 1:
        # vertex of the parabola through the grid minimum and its neighbours, in log a
        x = np.log(grid[i - 1:i + 2])
        z = Z[i - 1:i + 2]
        den = z[0] - 2 * z[1] + z[2]
        a_j = float(np.exp(x[1] + 0.5 * (x[1] - x[0]) * (z[0] - z[2]) / den)) if den > 0 \
            else float(grid[i])
        a_j = min(max(a_j, grid[i - 1]), grid[i + 1])
    else:
        a_j = float(grid[i])
    gj = _branch(provider, tau, np.array([a_j]), wt)
    keep = grid > a_j
    ag = np.r_[a_j, grid[keep]]
    Dg = np.maximum.accumulate(np.r_[gj["D"], g["D"][keep]])
    return a_j, float(gj["D"][0]), float(gj["F"][0]), ag, Dg


def _polish(fn, a0: float, step: float, lo: float, hi: float) -> float:
    """The minimum of fn(log a) within one grid step of `a0` (bounded scalar search)."""
    from scipy.optimize import minimize_scalar

    if not lo * step < a0 < hi / step:
        return a0
    res = minimize_scalar(fn, bounds=(math.log(a0 / step), math.log(a0 * step)),
                          method="bounded", options={"xatol": 1e-10})
    return float(math.exp(res.x))


class AdhesiveModel:
    """A force model of the retract curve with adhesion w (JKR-type, short range).

    Parameters (SI): r [m], E [Pa], t [N/m], w [J/m²], nu, k [N/m] (the cantilever's; None or
    inf: displacement control). Force [N] at every indentation δ [m]: on the stable branch
    down to the jump-off, 0 beyond it. ``provider()`` gives the contact functions.
    """

    adhesive = True
    array_params = False
    units: Mapping[str, str] = {}
    bounds: Mapping[str, tuple[float, float]] = {}
    example: Mapping[str, Any] = {}

    def __init__(self, name: str, params, fit_params, provider, example):
        self.name = name
        self.params = tuple(params)
        self.fit_params = tuple(fit_params)
        units = {"r": "m", "E": "Pa", "t": "N/m", "w": "J/m^2", "nu": "1", "k": "N/m"}
        self.units = {k: units[k] for k in self.params}
        bounds = {"E": (1e-3, 1e12), "t": (1e-9, 10.0), "w": (1e-8, 10.0)}
        self.bounds = {k: bounds[k] for k in self.fit_params}
        self._provider = provider
        self.example = dict(example)
        self._cache: dict = {}

    @property
    def __name__(self) -> str:
        return self.name

    def __repr__(self) -> str:
        return f"<adhesive force model {self.name!r}>"

    def provider(self, nu: float = 0.5) -> AdhesiveCurves:
        """The contact functions for Poisson's ratio `nu` (cached)."""
        key = round(float(nu), 12)
        if key not in self._cache:
            self._cache[key] = self._provider(float(nu))
        return self._cache[key]

    def for_table(self, path) -> AdhesiveModel:
        """This model with its contact functions from the adhesive table at `path` (None:
        the default table; a ForceTable: its file); one model per path, cached."""
        path = getattr(path, "path", path)
        if path is None or self._provider is not _table_provider:
            return self
        key = (self.name, str(path))
        if key not in _BY_TABLE:
            _BY_TABLE[key] = AdhesiveModel(self.name, self.params, self.fit_params,
                                           lambda nu: _table_provider(nu, path), self.example)
        return _BY_TABLE[key]

    def available(self) -> str | None:
        """None when the model can be evaluated, else why not (one line)."""
        try:
            self.provider(0.5)
        except InputError as exc:
            return str(exc)
        return None

    def __call__(self, delta, *args, **params):
        return self.force(delta, *args, **params)

    def _scales(self, r, E, t, w, nu, k):
        if "t" not in self.params and np.any(np.asarray(t) != 0):
            raise InputError(f"the {self.name} model has no surface tension (t = {t:g} N/m "
                             "given); use jkr_tension")
        Es = float(E) / (1.0 - float(nu) ** 2)
        lr = Es * float(r)
        kt = math.inf if k is None or not np.isfinite(k) else float(k) / lr
        tau = float(t) / lr
        lo, hi = self.provider(nu).tau_range
        if not lo * (1 - 1e-9) <= tau <= hi * (1 + 1e-9) + 1e-15:
            raise InputError(f"the {self.name} model serves τ = t/(r E*) in [{lo:g}, {hi:g}]; "
                             f"got τ = {tau:.4g} (t = {float(t):.3g} N/m)")
        return Es, tau, float(w) / lr, kt

    def jump_off(self, r, E, w, t=0.0, nu=0.5, k=None) -> tuple[float, float]:
        """Where the tip jumps off: the minimum over a of the base position Z = δ + F/k.

        Parameters
        ----------
        r, E, w, t, nu : float
            Tip radius [m], Young's modulus [Pa], work of adhesion [J/m²], surface tension
            [N/m], Poisson's ratio.
        k : float, optional
            Cantilever stiffness [N/m]; None: displacement control.

        Returns
        -------
        (float, float)
            Force [N] and indentation [m] at the jump.
        """
        Es, tau, wt, kt = self._scales(r, E, t, w, nu, k)
        prov = self.provider(nu)
        a_j = _jump(prov, tau, wt, kt)[0]
        lo, hi = prov.a_range(tau)
        step = (hi / lo) ** (1.0 / (N_GRID - 1))

        def Z(la):
            g = _branch(prov, tau, np.array([math.exp(la)]), wt)
            return float(g["D"][0] + (g["F"][0] / kt if np.isfinite(kt) else 0.0))

        a = _polish(Z, a_j, step, lo, hi)
        g = _branch(prov, tau, np.array([a]), wt)
        return float(g["F"][0]) * Es * r * r, float(g["D"][0]) * r

    def pull_off(self, r, E, w, t=0.0, nu=0.5, k=None) -> tuple[float, float]:
        """The pull-off the retract shows: the most negative force on the stable branch.

        The force-control pull-off when the jump comes after it (a stiff cantilever), else
        the force at the jump.

        Parameters
        ----------
        r, E, w, t, nu : float
            As in :meth:`jump_off` (SI).
        k : float, optional
            Cantilever stiffness [N/m]; None: displacement control.

        Returns
        -------
        (float, float)
            Force [N] and indentation [m] of the pull-off.
        """
        Es, tau, wt, kt = self._scales(r, E, t, w, nu, k)
        prov = self.provider(nu)
        a_j = _jump(prov, tau, wt, kt)[0]
        hi = prov.a_range(tau)[1]
        grid = np.geomspace(a_j, hi, N_GRID)
        i = int(np.argmin(_branch(prov, tau, grid, wt)["F"]))
        if i == 0:  # the force still falls at the jump: the jump is the pull-off
            return self.jump_off(r, E, w, t=t, nu=nu, k=k)
        step = (hi / a_j) ** (1.0 / (N_GRID - 1))

        def F(la):
            return float(_branch(prov, tau, np.array([math.exp(la)]), wt)["F"][0])

        a = _polish(F, float(grid[i]), step, a_j, hi)
        g = _branch(prov, tau, np.array([a]), wt)
        return float(g["F"][0]) * Es * r * r, float(g["D"][0]) * r

    def depth_range(self, r, E, w, t=0.0, nu=0.5) -> float:
        """Deepest indentation [m] the provider resolves (δ at its largest contact radius)."""
        Es, tau, wt, _ = self._scales(r, E, t, w, nu, None)
        prov = self.provider(nu)
        return float(_branch(prov, tau, np.array([prov.a_range(tau)[1]]), wt)["D"][0]) * r

    def force(self, delta, *args, **params) -> np.ndarray:
        """Force [N] at every indentation `delta` [m] (0 beyond the jump-off)."""
        if args:
            params = {**dict(zip(self.params, args, strict=False)), **params}
        F, _, _ = self._evaluate(delta, (), **params)
        return F if np.ndim(delta) else float(F)

    def grad(self, delta, wrt=("E",), **params):
        """(F [N], dF/dδ [N/m], {p: ∂F/∂p at fixed δ}) at every `delta` [m]."""
        bad = [p for p in wrt if p not in self.fit_params]
        if bad:
            raise InputError(f"the {self.name} model has no derivative with respect to "
                             f"{', '.join(bad)}")
        return self._evaluate(delta, tuple(wrt), **params)

    def _evaluate(self, delta, wrt, r, E, w=0.0, t=0.0, nu=0.5, k=None):
        d = np.asarray(delta, dtype=float)
        shape = d.shape
        x = d.ravel() / r
        Es, tau, wt, kt = self._scales(r, E, t, w, nu, k)
        prov = self.provider(nu)
        a_j, D_j, _, grid, Dg = _jump(prov, tau, wt, kt)
        F = np.zeros(x.size)
        Fd = np.zeros(x.size)
        parts = {p: np.zeros(x.size) for p in wrt}
        on = x >= D_j
        if np.any(on):
            xo = x[on]
            j = np.clip(np.searchsorted(Dg, xo), 1, grid.size - 1)
            a_lo, a_hi = grid[j - 1], grid[j]
            span = np.maximum(Dg[j] - Dg[j - 1], 1e-300)
            a = a_lo + (a_hi - a_lo) * np.clip((xo - Dg[j - 1]) / span, 0.0, 1.0)
            for it in range(N_NEWTON):
                g = _branch(prov, tau, a, wt)
                if it == N_NEWTON - 1:
                    break
                step = (g["D"] - xo) / np.where(g["D_a"] > 0, g["D_a"], np.inf)
                a = np.clip(a - step, a_lo, a_hi)
            with np.errstate(divide="ignore", invalid="ignore"):
                Fx = np.where(g["D_a"] > 0, g["F_a"] / g["D_a"], 0.0)
            # beyond the resolved range (x > D(a_max)): continued with the last slope
            Fo = g["F"] + Fx * (xo - g["D"])
            scale = Es * r * r
            F[on] = Fo * scale
            Fd[on] = Fx * Es * r
            G_w = G_tau = None
            if ("w" in wrt or "E" in wrt) and wt > 0:
                D_w = -0.5 * g["s"] / wt
                G_w = (g["c"]["K"] - Fx) * D_w           # ∂F/∂w̃ at fixed x
            if ("t" in wrt or "E" in wrt) and tau > 0:
                c, s = g["c"], g["s"]
                q = s * c["ddK_da_dtau"] / (2.0 * c["dK_da"])
                D_tau = c["ddelta1_dtau"] + q
                F_tau = c["dF1_dtau"] - c["dK_dtau"] * s + c["K"] * q
                G_tau = F_tau - Fx * D_tau               # ∂F/∂τ at fixed x
            for p in wrt:
                if p == "w":
                    parts[p][on] = r * G_w if G_w is not None else np.inf
                elif p == "t":
                    if G_tau is None:
                        raise InputError(f"the {self.name} model needs τ > 0 to differentiate "
                                         "with respect to t (fit t in log space)")
                    parts[p][on] = r * G_tau
                elif p == "E":
                    # E* ∝ E at fixed x; τ and w̃ ∝ 1/E*
                    extra = (wt * G_w if G_w is not None else 0.0) + \
                            (tau * G_tau if G_tau is not None else 0.0)
                    parts[p][on] = (Fo - extra) * scale / float(E)
        out = (F.reshape(shape), Fd.reshape(shape), {p: v.reshape(shape) for p, v in parts.items()})
        return out


def _jkr_provider(nu: float) -> AdhesiveCurves:
    return JKRSphereCurves(nu)


def _table_provider(nu: float, path=None) -> AdhesiveCurves:
    try:
        from afmfit.forcetable.adhesive import load_adhesive
    except ImportError:
        raise InputError("the jkr_tension model needs the adhesive force table "
                         "(afmfit.forcetable.adhesive), which this install lacks; give --t 0 "
                         "to fit JKR (no tension)") from None
    return load_adhesive(path, nu=nu)


#: the adhesive models of other tables than the default (:meth:`AdhesiveModel.for_table`)
_BY_TABLE: dict = {}


def adhesive_provider(model, nu: float = 0.5) -> AdhesiveCurves:
    """The contact functions of adhesive model `model` at Poisson's ratio `nu`.

    Parameters
    ----------
    model : AdhesiveModel
    nu : float

    Returns
    -------
    AdhesiveCurves

    Raises
    ------
    InputError
        The provider cannot be loaded (e.g. no adhesive table).
    """
    return model.provider(nu)


def start_w(pull_off_N: float | None, r: float, omega_large: bool = False) -> float | None:
    """Start value of w from the measured pull-off (JKR inverted).

    JKR: |F_pull| = 1.5 π w r at small ω (elastic), π w r at large ω (tension-dominated,
    Hui et al. 2015).

    Parameters
    ----------
    pull_off_N : float or None
        The measured pull-off force [N] (negative).
    r : float
        Tip radius [m].
    omega_large : bool
        Use the tension-dominated π w r.

    Returns
    -------
    float or None
        w [J/m²]; None without a pull-off (None or ≥ 0).
    """
    if pull_off_N is None or not pull_off_N < 0:
        return None
    return abs(float(pull_off_N)) / ((1.0 if omega_large else 1.5) * math.pi * float(r))


jkr_model = AdhesiveModel("jkr", ("r", "E", "w", "nu", "k", "t"), ("E", "w"), _jkr_provider,
                          {"r": 2e-6, "E": 5e3, "w": 1e-3, "nu": 0.5})
jkr_tension_model = AdhesiveModel("jkr_tension", ("r", "E", "t", "w", "nu", "k"),
                                  ("E", "t", "w"), _table_provider,
                                  {"r": 2e-6, "E": 5e3, "t": 2e-3, "w": 1e-3, "nu": 0.5})
