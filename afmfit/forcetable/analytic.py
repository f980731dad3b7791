"""The force table's analytic parts: Sneddon's log ratio, the membrane edge, Hermite cubics
and the slopes of the not-a-knot cubic interpolant.

:func:`sneddon_log_ratio` is S = ln(F_Sneddon / F_Hertz) (the table stores ln(F/F_Sneddon), so
the force is F_Hertz exp(S + table)); :func:`_membrane_log_ratio_grad` is the membrane-dominated
asymptote used above the table's tau range, with its gradients. Units of r and E* r^2.
"""

from __future__ import annotations

import math

import numpy as np

from .. import reference as ref

#: cubic Hermite basis: p(s) = [1, s, s^2, s^3] . HERMITE . [p0, p1, h p0', h p1'], s in [0, 1]
_HERMITE = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0],
                     [-3.0, 3.0, -2.0, -1.0], [2.0, -2.0, 1.0, 1.0]])


def not_a_knot_slopes(x) -> np.ndarray:
    """Slopes at the nodes of the not-a-knot cubic interpolant on the nodes `x`, as a matrix.

    The interpolating cubic spline with interior knots ``x[2:-2]`` (FITPACK's choice for an
    interpolating ``RectBivariateSpline``, i.e. not-a-knot ends) has slopes ``m = D @ y`` at
    the nodes for values ``y``. On a grid the tensor-product spline's derivatives are then
    ``D_x @ f``, ``f @ D_y.T`` and ``D_x @ f @ D_y.T`` (the table's cells, no FITPACK call).

    Parameters
    ----------
    x : ndarray, shape (n,)
        Increasing nodes, n >= 4.

    Returns
    -------
    D : ndarray, shape (n, n)
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    h = np.diff(x)
    i = np.arange(1, n - 1)
    S = np.zeros((n - 1, n))                       # divided differences s = S @ y
    S[np.arange(n - 1), np.arange(n - 1)] = -1.0 / h
    S[np.arange(n - 1), np.arange(1, n)] = 1.0 / h
    # the tridiagonal system A m = B y: sub-diagonal lo, diagonal di, super-diagonal up
    lo, di, up = np.zeros(n), np.zeros(n), np.zeros(n)
    B = np.zeros((n, n))
    # C2 continuity at the interior nodes
    lo[i], di[i], up[i] = h[1:], 2.0 * (h[:-1] + h[1:]), h[:-1]
    B[i] = 3.0 * (h[1:, None] * S[:-1] + h[:-1, None] * S[1:])
    # not-a-knot: C3 at the second and the second-to-last node
    d = x[2] - x[0]
    di[0], up[0] = h[1], d
    B[0] = ((h[0] + 2.0 * d) * h[1] * S[0] + h[0] ** 2 * S[1]) / d
    d = x[-1] - x[-3]
    di[-1], lo[-1] = h[-2], d
    B[-1] = (h[-1] ** 2 * S[-2] + (2.0 * d + h[-1]) * h[-2] * S[-1]) / d
    # Thomas' algorithm, row by row: no LAPACK call (a first multi-threaded BLAS call costs
    # 0.1 s on a loaded machine, more than the whole fit of a curve)
    for k in range(1, n):
        w = lo[k] / di[k - 1]
        di[k] -= w * up[k - 1]
        B[k] -= w * B[k - 1]
    B[-1] /= di[-1]
    for k in range(n - 2, -1, -1):
        B[k] -= up[k] * B[k + 1]
        B[k] /= di[k]
    return B


def _horner(c, u):
    """(p, dp/du) of p = c0 + c1 u + c2 u^2 + c3 u^3, c of shape (4, n) (gather the
    coefficients with ``take(..., axis=1)`` of a (4, m) array: each row contiguous, so every
    operation is one long loop; rows of an (n, 4) gather are 3x slower)."""
    c0, c1, c2, c3 = c
    return ((c3 * u + c2) * u + c1) * u + c0, (3.0 * c3 * u + 2.0 * c2) * u + c1


def _horner_value(c, u):
    """p of :func:`_horner` alone."""
    c0, c1, c2, c3 = c
    return ((c3 * u + c2) * u + c1) * u + c0


#: nodes of the Sneddon-ratio interpolant in ln(delta/r): uniform over [1e-6, 1]
_SNEDDON_X = (1e-6, 1.0, 721)
#: S = -x/10 - C2 x^2 + O(x^3) at small x: F_S/F_H = 1 - x/10 - x^2/840 + ..., so
#: C2 = 1/200 + 1/840 = 13/2100 (matches the exact force to 1e-6 relative in C2 at x = 1e-4)
_SNEDDON_C2 = 13.0 / 2100.0
_SNEDDON_POLY: list = []


def _sneddon_poly():
    if not _SNEDDON_POLY:
        lx = np.linspace(math.log(_SNEDDON_X[0]), math.log(_SNEDDON_X[1]), _SNEDDON_X[2])
        x = np.exp(lx)
        F, dF = ref.sneddon_force_grad(x, 1.0, 1.0)
        S = np.log(F / ref.hertz_force(x, 1.0, 1.0))
        Sx = x * dF / F - 1.5                      # dS/d ln x, exact
        h = lx[1] - lx[0]
        nodes = np.stack([S[:-1], S[1:], h * Sx[:-1], h * Sx[1:]], axis=1)
        _SNEDDON_POLY.append((lx[0], h, np.ascontiguousarray((nodes @ _HERMITE.T).T)))
    return _SNEDDON_POLY[0]


def sneddon_log_ratio(x):
    """(S, dS/d ln x) with S = ln(F_Sneddon/F_Hertz) at x = delta/r > 0.

    Piecewise cubic Hermite in ln x from exact values and slopes on 721 uniform nodes over
    [1e-6, 1] (max error 4e-10, tests/test_forcetable.py); the two-term expansion
    S = -x/10 - (13/2100) x^2 below (error O(x^3)); exact :func:`afmfit.reference.sneddon_force`
    above (beyond any table). Some 5x faster than the exact inversion delta -> a.
    """
    lx0, h, coef = _sneddon_poly()
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        S, Sx = sneddon_log_ratio(x.reshape(-1))
        return S.reshape(x.shape), Sx.reshape(x.shape)
    lx = np.log(x)
    q = (lx - lx0) / h
    j = np.minimum(np.maximum(q, 0.0).astype(np.intp), coef.shape[1] - 1)
    S, dS = _horner(coef.take(j, axis=1), q - j)
    Sx = dS / h
    lo = x < _SNEDDON_X[0]
    if lo.any():
        xl = x[lo]
        S[lo] = -0.1 * xl - _SNEDDON_C2 * xl * xl
        Sx[lo] = -0.1 * xl - 2.0 * _SNEDDON_C2 * xl * xl
    hi = x > _SNEDDON_X[1]
    if hi.any():
        xh = x[hi]
        F, dF = ref.sneddon_force_grad(xh, 1.0, 1.0)
        S[hi] = np.log(F / ref.hertz_force(xh, 1.0, 1.0))
        Sx[hi] = xh * dF / F - 1.5
    return S, Sx


def _drum_delta_and_slope(a, D):
    """(delta, d delta/d a) of the unit sphere (r = 1) on a drum of rim radius D at contact
    radius a (:func:`afmfit.reference.drum_delta`, inlined for the Newton loop)."""
    a2 = a * a
    s1 = np.sqrt(1.0 - a2)
    cd = a2 / D
    s2 = np.sqrt(1.0 - cd * cd)
    lg = np.log(D / a) + np.log((1.0 + s2) / (1.0 + s1))
    return a2 / (1.0 + s1) + a2 * lg, 2.0 * a * (lg + 1.0 / s1 - 1.0 / s2)


def _membrane_drum_a(d, D, iters: int = 40):
    """Contact radius a of the unit sphere (r = 1) on a drum of rim radius D at depth d:
    Newton on ln a for every point at once, steps limited to a factor e and a kept inside
    (0, min(1, D)); stops after a step below 1e-8 relative (Newton's error after it is of
    order its square, at rounding; three or four iterations where the asymptote is used,
    a < D/e). Same equation as
    :func:`afmfit.reference.drum_contact_radius`."""
    d = np.asarray(d, dtype=float)
    D = np.asarray(D, dtype=float)
    top = (1.0 - 1e-12) * np.minimum(1.0, D)
    # start: small-a form d ~ a^2 (ln(D/a) + 1/2), two fixed-point steps
    a = np.minimum(np.sqrt(d), 0.5 * top)
    with np.errstate(all="ignore"):
        for _ in range(2):
            lg = np.log(D / a) + 0.5
            a = np.where(lg > 0.5, np.minimum(np.sqrt(d / np.maximum(lg, 0.5)), 0.99 * top), a)
        # each point stops after its own step below 1e-8: its a then depends on its own
        # (d, D) alone, not on how long the other points of the call take (the re-fits of
        # several curves share one call, afmfit.fitting.refits.held_refits_many)
        live = np.ones(a.shape, dtype=bool)
        for _ in range(iters):
            g, slope = _drum_delta_and_slope(a, D)
            step = np.clip(-(g - d) / (slope * a), -1.0, 1.0)
            step = np.where(live & np.isfinite(step), step, 0.0)
            a = np.minimum(a * np.exp(step), top)
            live &= np.abs(step) > 1e-8
            if not live.any():
                break
    return a


def _membrane_log_ratio_grad(d, tau):
    """(ln R, d ln R/d ln tau, d ln R/d ln d, relative error) of the membrane asymptote
    (r = E* = 1), R = F_membrane/F_Sneddon: one contact-radius solve for all four, the
    derivatives by implicit differentiation of delta(a, D) = d with D = 4 e^-gamma tau."""
    d = np.asarray(d, dtype=float)
    tau = np.asarray(tau, dtype=float)
    D = ref.membrane_effective_radius(tau, 1.0)
    a = _membrane_drum_a(d, D)
    with np.errstate(all="ignore"):
        F = 2.0 * np.pi * tau * a * a
        # ln F_Sneddon = ln F_Hertz + S(d), d ln F_Sneddon/d ln d = 3/2 + dS/d ln d: the
        # spline of S (4e-10) instead of the exact inversion, a third of this function's time
        S, Sx = sneddon_log_ratio(d)
        L = np.log(F / ref.hertz_force(d, 1.0, 1.0)) - S
        da = ref._drum_ddelta_da(a, 1.0, D)          # d delta / d a
        cd = a * a / D
        sq = np.sqrt(1.0 - cd * cd)
        dD = a * a * (1.0 + cd * cd / (sq * (1.0 + sq)))  # D d delta / d D
        dlna_dlntau = -dD / (a * da)
        Lt = 1.0 + 2.0 * dlna_dlntau
        Ld = 2.0 * d / (a * da) - (1.5 + Sx)
        lg = np.log(D / a)
        err = np.where(lg > 1.0, 64.0 / (9.0 * np.pi) / (2.0 * tau) * a / lg, np.inf)
    return L, Lt, Ld, err
