"""Exact and asymptotic reference solutions for spherical indentation with surface tension.

These plain functions are what the FEM solver is tested against. SI units throughout:
lengths in m, forces in N, moduli in Pa, surface tension in N/m. All functions broadcast
over ``delta`` (indentation depth) or ``a`` (contact radius).

Notation: ``r`` tip radius, ``E_star = E/(1-nu^2)`` reduced modulus of the sample (rigid
tip), ``t`` surface tension, ``tau = t/(r E_star)`` surface stiffness modulus, ``D`` radius
of the pinned rim of a membrane ("drum").

References
----------
[Seed] The seed paper of this project (/work/shared/seed), sections 2.3, 5, Appendix A1.
[Sneddon] I.N. Sneddon, Int. J. Eng. Sci. 3 (1965) 47-57, rigid sphere, eq. for
    delta(a) and F(a).
[Johnson] K.L. Johnson, Contact Mechanics (CUP 1985), sec. 3.9 and 4.2 (surface profile
    outside a Hertz contact).

Adhesive contact (JKR, the liquid-like limit): :mod:`afmfit.reference_adhesion`; the seed's
power law (eq. 2) and its b(tau) relation (eq. 3): :mod:`afmfit.reference_powerlaw`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from .reference_powerlaw import (  # noqa: F401 - re-exported: reference.powerlaw_fit etc.
    SEED_EQ3,
    PowerLawFit,
    canonical_powerlaw,
    powerlaw_fit,
    powerlaw_refit,
    seed_eq3_b,
    seed_eq3_tau,
)

__all__ = [
    "reduced_modulus",
    "hertz_force",
    "sneddon_delta",
    "sneddon_force_from_a",
    "sneddon_contact_radius",
    "sneddon_force",
    "sneddon_force_grad",
    "drum_delta",
    "drum_force_from_a",
    "drum_contact_radius",
    "drum_force",
    "membrane_effective_radius",
    "membrane_halfspace_kernel",
    "membrane_halfspace_force",
    "membrane_halfspace_rel_error",
    "tension_c0",
    "tension_first_order_force",
    "tension_share_first_order",
    "PowerLawFit",
    "powerlaw_fit",
    "powerlaw_refit",
    "canonical_powerlaw",
    "SEED_EQ3",
    "seed_eq3_tau",
    "seed_eq3_b",
]

_EPS = np.finfo(float).eps


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def _newton_bracketed(
    f: Callable[[np.ndarray], np.ndarray],
    fprime: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    maxiter: int = 200,
) -> np.ndarray:
    """Vectorised Newton iteration safeguarded by bisection, for increasing f.

    Requires f(lo) <= 0 <= f(hi) elementwise. A Newton step leaving the current bracket
    is replaced by the bracket midpoint, so convergence is guaranteed.
    """
    lo = np.array(lo, dtype=float, copy=True)
    hi = np.array(hi, dtype=float, copy=True)
    x = np.clip(np.asarray(x0, dtype=float), lo, hi)
    for _ in range(maxiter):
        fx = f(x)
        lo = np.where(fx < 0, x, lo)
        hi = np.where(fx > 0, x, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = x - fx / fprime(x)
        inside = (xn > lo) & (xn < hi)
        xn = np.where(fx == 0, x, np.where(inside, xn, 0.5 * (lo + hi)))
        done = np.abs(xn - x) <= 2 * _EPS * np.abs(xn)
        x = xn
        if np.all(done | (hi - lo <= 2 * _EPS * np.abs(hi))):
            break
    return x


def _x_minus_sin(x: np.ndarray) -> np.ndarray:
    """x - sin(x) without cancellation at small x (Taylor series below x = 0.5)."""
    x = np.asarray(x, dtype=float)
    x2 = x * x
    # x^3/3! - x^5/5! + ... ; 9 terms suffice for |x| < 0.5 to machine precision
    series = np.zeros_like(x)
    term = x * x2 / 6.0
    for k in range(1, 10):
        series = series + term
        term = -term * x2 / ((2 * k + 2) * (2 * k + 3))
    return np.where(np.abs(x) < 0.5, series, x - np.sin(x))


# --------------------------------------------------------------------------------------
# elasticity basics
# --------------------------------------------------------------------------------------
def reduced_modulus(E, nu):
    """Reduced modulus of the sample for a rigid indenter, ``E* = E/(1-nu^2)`` [Pa].

    [Seed] eq. 1.
    """
    return np.asarray(E, dtype=float) / (1.0 - np.asarray(nu, dtype=float) ** 2)


def hertz_force(delta, r, E_star):
    """Hertz force of a paraboloid of tip radius r [N].

    ``F_H = 4/3 E* sqrt(r) delta^1.5``; delta [m], r [m], E_star [Pa]. [Seed] eq. 1.
    """
    delta = np.asarray(delta, dtype=float)
    return 4.0 / 3.0 * E_star * np.sqrt(r) * delta**1.5


# --------------------------------------------------------------------------------------
# Sneddon: rigid sphere (exact spherical gap) on a linear elastic half-space
# --------------------------------------------------------------------------------------
# series coefficients 4k/(4k^2-1), k = 1..29, of g(x) = sum_k c_k x^(2k+1)
_SNEDDON_G_COEF = tuple(4.0 * k / (4.0 * k * k - 1.0) for k in range(1, 30))


def _sneddon_g_series(x: np.ndarray) -> np.ndarray:
    """Series of g(x) = (1+x^2) artanh(x) - x, accurate to rounding for |x| <= 0.5.

    Horner in x^2 with 29 terms (0.25^28 ~ 1.4e-17 relative to the leading term).
    """
    x2 = x * x
    acc = np.full_like(x2, _SNEDDON_G_COEF[-1])
    for c in _SNEDDON_G_COEF[-2::-1]:
        acc *= x2
        acc += c
    return acc * x2 * x


def _sneddon_g(x: np.ndarray) -> np.ndarray:
    """g(x) = (1+x^2) artanh(x) - x, so that F = E* r^2 g(a/r).

    Series sum_{k>=1} 4k/(4k^2-1) x^(2k+1) for x < 0.5 (the closed form loses
    ~ -2 log10(x) digits by cancellation at small x).
    """
    x = np.asarray(x, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = (1.0 + x * x) * np.arctanh(x) - x
    return np.where(x < 0.5, _sneddon_g_series(x), closed)


def sneddon_delta(a, r):
    """Indentation depth of a rigid sphere at contact radius a [m].

    ``delta = (a/2) ln((r+a)/(r-a)) = a artanh(a/r)``, 0 <= a < r. [Sneddon]
    """
    a = np.asarray(a, dtype=float)
    with np.errstate(divide="ignore"):
        return a * np.arctanh(a / r)


def sneddon_force_from_a(a, r, E_star):
    """Force of a rigid sphere at contact radius a [N].

    ``F = (E*/2) [(a^2+r^2) ln((r+a)/(r-a)) - 2 a r] = E* [(a^2+r^2) artanh(a/r) - a r]``,
    evaluated by series at small a/r. Tends to Hertz ``4 E* a^3/(3 r)`` as a/r -> 0.
    [Sneddon]
    """
    a = np.asarray(a, dtype=float)
    return E_star * r**2 * _sneddon_g(a / r)


# inverse series u^2 = d + d^2/3 + 4 d^3/45 + 16 d^4/945 + 16 d^5/14175 - 64 d^6/93555 + ...
# of d = u tanh u = u^2 - u^4/3 + 2 u^6/15 - ... (reversion of the tanh series)
_SNEDDON_U2_COEF = (1.0, 1.0 / 3.0, 4.0 / 45.0, 16.0 / 945.0, 16.0 / 14175.0, -64.0 / 93555.0)
_SNEDDON_U_SWITCH = 2.0  # d below: inverse series guess; above: large-d asymptote


def _sneddon_u_bracketed(d: np.ndarray) -> np.ndarray:
    """Slow reference solve of u tanh(u) = d, d > 0: bracketed Newton from the lower bound.

    Bracket: u^2/(1+u) <= u tanh u <= min(u, u^2) gives
    max(sqrt(d), d) <= u <= sqrt(d) (sqrt(d) + sqrt(d+4))/2.
    """
    sd = np.sqrt(d)
    lo = np.maximum(sd, d)
    hi = 0.5 * sd * (sd + np.sqrt(d + 4.0))

    def f(u):
        return u * np.tanh(u) - d

    def fp(u):
        t = np.tanh(u)
        return t + u * (1.0 - t * t)

    return _newton_bracketed(f, fp, lo, lo, hi)


def _sneddon_u(d, newton_steps: int = 3):
    """Solve u tanh(u) = d for u = artanh(a/r) >= 0, d = delta/r (vectorised, fast).

    Initial guess: for d < 2 the inverse series
    ``u^2 = d (1 + d/3 + 4 d^2/45 + 16 d^3/945 + 16 d^4/14175 - 64 d^5/93555)``
    (a = sqrt(r delta) corrected by delta/r = x^2 (1 + x^2/3 + ...), x = a/r), for d >= 2
    the a -> r asymptote ``u = d (1 + 2 exp(-2d))`` (from u = d coth u); the guess is
    within 5e-3 (relative) of the root everywhere, worst at the switch d = 2. Then
    ``newton_steps`` Newton steps on ``f(u) = u tanh u - d`` (one tanh each), each clipped
    to the bracket ``max(sqrt(d), d) <= u <= (d + sqrt(d^2+4d))/2``; quadratic convergence
    takes 5e-3 -> ~1e-6 -> ~1e-13 -> rounding. A last Newton step is the check: points whose
    step is not at rounding level (none known, for d from 1e-300 to 1e300) are redone by
    the slow bracketed solver :func:`_sneddon_u_bracketed`. Relative accuracy ~2e-16.
    0 for d = 0, NaN for d < 0 or NaN; inf for d = inf.
    """
    d = np.asarray(d, dtype=float)
    pos = d > 0
    dd = np.where(pos & (d < np.inf), d, 1.0)  # placeholder for d <= 0, NaN, inf
    sd = np.sqrt(dd)
    lo = np.maximum(sd, dd)
    hi = 0.5 * sd * (sd + np.sqrt(dd + 4.0))
    c = _SNEDDON_U2_COEF
    ds = np.minimum(dd, _SNEDDON_U_SWITCH)
    poly = c[0] + ds * (c[1] + ds * (c[2] + ds * (c[3] + ds * (c[4] + ds * c[5]))))
    dl = np.maximum(dd, _SNEDDON_U_SWITCH)
    big = dl * (1.0 + 2.0 * np.exp(-2.0 * np.minimum(dl, 400.0)))
    u = np.where(dd < _SNEDDON_U_SWITCH, sd * np.sqrt(poly), big)
    for _ in range(newton_steps):
        t = np.tanh(u)
        u = u - (u * t - dd) / (t + u * (1.0 - t * t))
        u = np.minimum(np.maximum(u, lo), hi)
    t = np.tanh(u)
    un = u - (u * t - dd) / (t + u * (1.0 - t * t))
    bad = ~(np.abs(un - u) <= 8.0 * _EPS * un)
    if np.any(bad):
        un[bad] = _sneddon_u_bracketed(dd[bad])
    return np.where(pos, np.where(d < np.inf, un, np.inf), np.where(d == 0, 0.0, np.nan))


def sneddon_contact_radius(delta, r):
    """Contact radius a [m] of a rigid sphere at indentation depth delta [m].

    Inverts ``delta = a artanh(a/r)`` (monotone on 0 <= a < r, delta -> inf as a -> r)
    by a few safeguarded Newton steps on u = artanh(a/r) from a series/asymptotic initial
    guess (see ``_sneddon_u``); relative accuracy ~1e-15, some 1e6 points/s. NaN for
    delta < 0.
    [Sneddon]
    """
    return r * np.tanh(_sneddon_u(np.asarray(delta, dtype=float) / r))


def sneddon_force(delta, r, E_star):
    """Force [N] of a rigid sphere (exact spherical gap, frictionless) at depth delta [m].

    ``F = E* r^2 [(1 + x^2) artanh(x) - x]`` with x = a/r from :func:`sneddon_contact_radius`;
    evaluated through u = artanh(x), hence finite for any delta (F ~ E* r (2 delta - r) at
    large delta). Small delta: ``F = F_H (1 - delta/(10 r) + O(delta^2/r^2))``. [Sneddon]
    """
    delta = np.asarray(delta, dtype=float)
    u = _sneddon_u(delta / r)
    x = np.tanh(u)
    g_big = (1.0 + x * x) * u - x
    return E_star * r**2 * np.where(x < 0.5, _sneddon_g_series(x), g_big)


def sneddon_force_grad(delta, r, E_star):
    """(F [N], dF/ddelta [N/m]) of :func:`sneddon_force`; ``dF/ddelta = 2 E* a`` exactly
    (a the contact radius), as for any rigid axisymmetric punch on a half-space. [Sneddon]
    """
    delta = np.asarray(delta, dtype=float)
    u = _sneddon_u(delta / r)
    x = np.tanh(u)
    g_big = (1.0 + x * x) * u - x
    F = E_star * r**2 * np.where(x < 0.5, _sneddon_g_series(x), g_big)
    return F, 2.0 * E_star * r * x


# --------------------------------------------------------------------------------------
# Drum: membrane of constant tension t, pinned flat at radius D, no bulk
# --------------------------------------------------------------------------------------
def _drum_log_term(a, r, D):
    """arccosh(D/c) - arccosh(a/c), c = a^2/r, written without large-log cancellation."""
    x = a / r
    cd = a * x / D
    return np.log(D / a) + np.log((1.0 + np.sqrt(1.0 - cd * cd)) / (1.0 + np.sqrt(1.0 - x * x)))


def drum_delta(a, r, D):
    """Depth [m] of a sphere of radius r pushed into a drum of rim radius D at contact radius a.

    ``delta = r - sqrt(r^2-a^2) + c [arccosh(D/c) - arccosh(a/c)]``, c = a^2/r, which is
    [Seed] eq. a1.2b with the integral done in closed form:
    ``int_a^D (c/rho)/sqrt(1-(c/rho)^2) drho = c arccosh(rho/c) |_a^D``.
    Valid for 0 <= a <= min(r, D); NaN outside.
    """
    a = np.asarray(a, dtype=float)
    ok = (a >= 0) & (a <= np.minimum(r, D))
    aa = np.where(ok & (a > 0), a, 0.5 * np.minimum(r, D))
    h = aa * aa / (r + np.sqrt(r * r - aa * aa))  # r - sqrt(r^2 - a^2), stable
    out = h + aa * aa / r * _drum_log_term(aa, r, D)
    return np.where(ok, np.where(a > 0, out, 0.0), np.nan)


def _drum_ddelta_da(a, r, D):
    """d delta / d a = (2a/r) [L + 1/sqrt(1-x^2) - 1/sqrt(1-(c/D)^2)] >= 0 (x=a/r, c=a^2/r)."""
    x = a / r
    cd = a * x / D
    with np.errstate(divide="ignore"):
        return 2.0 * x * (
            _drum_log_term(a, r, D) + 1.0 / np.sqrt(1.0 - x * x) - 1.0 / np.sqrt(1.0 - cd * cd)
        )


def drum_force_from_a(a, r, t):
    """Drum force [N] at contact radius a [m]: ``F = 2 pi t a^2 / r`` ([Seed] eq. a1.2a)."""
    a = np.asarray(a, dtype=float)
    return 2.0 * np.pi * t * a * a / r


def drum_contact_radius(delta, r, D):
    """Contact radius a [m] of the drum at depth delta [m] (inverts :func:`drum_delta`).

    delta(a) is increasing on [0, min(r, D)]; depths beyond
    ``drum_delta(min(r, D), r, D)`` (membrane wrapping past the sphere's equator or
    reaching the rim) give NaN, as do negative depths. Bracketed Newton, ~1e-15 relative,
    except next to a = D when D < r, where d delta/da -> 0 and a is only fixed to ~sqrt(eps).
    Broadcasts over delta, r and D.
    """
    delta, r, D = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (delta, r, D)))
    amax = np.minimum(r, D)
    dmax = drum_delta(amax, r, D)
    ok = (delta > 0) & (delta <= dmax)
    dd = np.where(ok, delta, 0.5 * dmax)
    # initial guess from the small-a form delta ~ (a^2/r)(ln(D/a) + 1/2)
    a0 = np.sqrt(r * dd)
    for _ in range(3):
        lg = np.log(D / np.minimum(a0, amax)) + 0.5
        a0 = np.where(lg > 0.5, np.sqrt(r * dd / np.maximum(lg, 0.5)), a0)
    lo = np.zeros_like(dd)
    hi = amax.copy()

    def f(a):
        return drum_delta(a, r, D) - dd

    def fp(a):
        return _drum_ddelta_da(a, r, D)

    a = _newton_bracketed(f, fp, np.minimum(a0, amax), lo, hi)
    return np.where(ok, a, np.where(delta == 0, 0.0, np.nan))


def drum_force(delta, r, t, D):
    """Drum force [N] at depth delta [m]: ``F = 2 pi t a(delta)^2 / r`` with a from eq. a1.2b.

    Exact (large-deflection) solution of [Seed] Appendix A1 for a membrane of constant
    tension t [N/m] pinned flat at radius D [m]. Do not use the seed's eq. a1.3: as printed
    it has the wrong sign of ln(F/(2 pi t)), 6 in place of 2 pi and lacks the +1/2; the
    correct small-a form is ``delta ~ F/(2 pi t) [ln(D/a) + 1/2]``, a = sqrt(r F/(2 pi t)).
    """
    return drum_force_from_a(drum_contact_radius(delta, r, D), r, t)


# --------------------------------------------------------------------------------------
# membrane-dominated limit on an elastic half-space (tau = t/(r E*) >> 1)
# --------------------------------------------------------------------------------------
def membrane_effective_radius(t, E_star):
    """Effective drum radius [m] of a tensioned elastic half-space: ``4 exp(-gamma) t/E*``.

    From the point-force kernel (see :func:`membrane_halfspace_kernel`) at kappa rho << 1:
    ``(pi/2)[H0(z) - Y0(z)] = ln(2 exp(-gamma)/z) + z + O(z^2 ln z)``, z = kappa rho,
    kappa = E*/(2t), gamma Euler's constant.
    """
    return 4.0 * np.exp(-np.euler_gamma) * np.asarray(t, dtype=float) / E_star


def membrane_halfspace_kernel(rho, t, E_star):
    """Surface displacement per unit normal point force [m/N] of a tensioned half-space.

    Linearised surface equation in Hankel space ``p(k) = (E* k/2 + t k^2) w(k)`` gives
    ``w(rho)/F = 1/(2 pi t) int_0^inf J0(k rho)/(k + kappa) dk
    = 1/(2 pi t) (pi/2) [H0(kappa rho) - Y0(kappa rho)]``, kappa = E*/(2t) [1/m];
    H0 Struve, Y0 Bessel of the 2nd kind. Limits: ``1/(pi E* rho)`` (Boussinesq) for
    kappa rho >> 1, ``ln(D_eff/rho)/(2 pi t)`` (membrane) for kappa rho << 1.
    """
    rho = np.asarray(rho, dtype=float)
    z = E_star / (2.0 * t) * rho
    from scipy import special

    return (special.struve(0, z) - special.y0(z)) / (4.0 * t)


def membrane_halfspace_force(delta, r, E_star, t):
    """Force [N] at depth delta [m] in the membrane-dominated limit tau = t/(r E*) >> 1.

    The sphere sees a drum of effective rim radius ``D_eff = 4 exp(-gamma) t/E*``:
    ``F = drum_force(delta, r, t, D_eff)``. Error: :func:`membrane_halfspace_rel_error`.
    Taking D = t/E* without the constant 4 exp(-gamma) ~ 2.246 would leave a relative
    force error ~ ln(2.246)/[ln(D_eff/a) + 1/2], which decays only like 1/ln(tau) as
    tau -> inf, much slower than the ~ a E*/t of the model itself.
    """
    return drum_force(delta, r, t, membrane_effective_radius(t, E_star))


def membrane_halfspace_rel_error(delta, r, E_star, t):
    """Estimated relative error (magnitude) of :func:`membrane_halfspace_force` [-].

    The kernel's first neglected term, ``(pi/2)(H0-Y0)(z) - ln(2 e^-gamma/z) = z + ...``,
    is the bulk's own support of the load (it is what makes the real surface more
    compliant than the D_eff drum). By the envelope theorem on the complementary energy,
    with the drum pressure p0 = 2t/r uniform on the contact disc (mean distance between
    two points of a disc 128 a/(45 pi)), it shifts the force at fixed delta by
    ``dF/F = -(32/(9 pi)) kappa a / [ln(D_eff/a)]``, kappa = E*/(2t), a the drum contact
    radius. Returned: twice that magnitude (margin for the O((kappa a)^2 ln) terms and the
    geometric nonlinearity left out of the perturbation), i.e.
    ``(64/(9 pi)) kappa a / ln(D_eff/a)``; inf where a >= D_eff / e (regime left).
    The drum keeps the exact sphere/membrane geometry (as [Seed] A1 and a large-displacement
    FEM membrane do); the perturbation itself is linear (paraboloid, small slopes).
    This is an estimate, to be checked against the FEM by the solver's tests; the drum
    force is expected to be the larger one. Examples (r = 50 nm, delta = r/4): ~0.23 at
    tau ~ 0.9, ~0.05 at tau ~ 2.2, ~0.017 at tau ~ 4.5.
    """
    d_eff = membrane_effective_radius(t, E_star)
    a = drum_contact_radius(delta, r, d_eff)
    kappa = E_star / (2.0 * t)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.log(d_eff / a)
        est = 64.0 / (9.0 * np.pi) * kappa * a / lg
    return np.where(lg > 1.0, est, np.where(np.isnan(a), np.nan, np.inf))


# --------------------------------------------------------------------------------------
# first-order tension correction to Hertz (small tau)
# --------------------------------------------------------------------------------------
def _c0_integrand_theta(theta):
    """Integrand of the s > 1 part of c0 after s = 1/sin(theta).

    phi'(s) = (2/pi)[sqrt(s^2-1)/s - s arcsin(1/s)] = -(2/pi)(2 th - sin 2th)/(2 sin th);
    phi'^2 s ds = phi'^2 cos(th)/sin(th)^3 d th.
    """
    s = np.sin(theta)
    dphi = -(2.0 / np.pi) * _x_minus_sin(2.0 * theta) / (2.0 * s)
    return dphi * dphi * np.cos(theta) / s**3


@functools.lru_cache(maxsize=1)
def tension_c0() -> float:
    """Pure number ``c0 = int_0^inf phi'(s)^2 s ds`` of the Hertz surface profile [-].

    phi = w0 r/a^2 vs s = rho/a: ``1 - s^2/2`` inside (s<1), and outside [Johnson]
    ``(1/pi)[(2 - s^2) arcsin(1/s) + sqrt(s^2-1)]``. Inside part 1/4; outside by quadrature
    in theta = arcsin(1/s). (Equals 4/pi^2 by a Hankel-space Weber-Schafheitlin integral.)
    """
    from scipy import integrate

    outside, _ = integrate.quad(
        lambda th: float(_c0_integrand_theta(np.asarray(th))), 0.0, np.pi / 2,
        epsabs=0.0, epsrel=1e-13, limit=200,
    )
    return 0.25 + outside




def __getattr__(name):
    # TENSION_C0 is computed on first use (a quadrature), so importing this module stays cheap
    if name == "TENSION_C0":
        return tension_c0()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def tension_share_first_order(delta, r, tau):
    """First-order tension share ``dF/F_H = (3 pi c0/2) tau sqrt(r/delta)`` [-].

    Envelope theorem: dPi/dt at fixed delta = 1/2 int |grad w0|^2 dA = pi c0 delta^2 for
    the Hertz paraboloid (a^2 = r delta), so ``dF = 2 pi c0 t delta``; tau = t/(r E*).
    Paraboloid (Hertz) only; valid while the share is << 1.
    """
    delta = np.asarray(delta, dtype=float)
    return 1.5 * np.pi * tension_c0() * tau * np.sqrt(r / delta)


def tension_first_order_force(delta, r, E_star, t):
    """Hertz force with first-order tension correction [N].

    ``F = F_H (1 + (3 pi c0/2) tau sqrt(r/delta)) = F_H + 2 pi c0 t delta``, tau = t/(r E*);
    see :func:`tension_share_first_order`. Paraboloid only.
    """
    delta = np.asarray(delta, dtype=float)
    return hertz_force(delta, r, E_star) + 2.0 * np.pi * tension_c0() * t * delta
