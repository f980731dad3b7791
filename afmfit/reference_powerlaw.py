"""The seed's canonical power-law fit F = a delta^b ([Seed] eq. 2) and its b(tau) relation (eq. 3).

Re-exported by :mod:`afmfit.reference` (``reference.powerlaw_fit`` etc.). The fit is a
two-parameter Levenberg–Marquardt in numpy, so fitting a curve does not import
``scipy.optimize``. SI units.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np


# --------------------------------------------------------------------------------------
# canonical power-law fit, [Seed] eq. 2
# --------------------------------------------------------------------------------------
class PowerLawFit(NamedTuple):
    """Result of ``F = a delta^b``: a [N m^-b], b [-] and their standard errors."""

    a: float
    b: float
    se_a: float
    se_b: float


def _solve2(H, g):
    """x with H x = g for a 2 x 2 H (Cramer's rule: no LAPACK call, whose overhead is most of
    a small fit's cost); LinAlgError when H is singular or not finite."""
    det = H[0, 0] * H[1, 1] - H[0, 1] * H[1, 0]
    if not (det != 0.0 and math.isfinite(det)):
        raise np.linalg.LinAlgError("singular 2 x 2 system")
    return np.array([H[1, 1] * g[0] - H[0, 1] * g[1], H[0, 0] * g[1] - H[1, 0] * g[0]]) / det


def _levenberg_marquardt(resid, jac, p0, max_iter: int = 100):
    """Minimise ``|resid(p)|²`` over two parameters by Levenberg–Marquardt (Marquardt's
    diagonal scaling), then Gauss–Newton steps while they shrink: the optimum to rounding (the
    cost is flat to rounding there, so the last steps are judged by their size, not by it).

    Returns the parameters, or None when it does not converge (non-finite residuals, a
    singular normal matrix, `max_iter` steps): the caller then has a fallback.
    """
    p = np.asarray(p0, dtype=float)
    r = resid(p)
    cost = float(r @ r)
    lam = 1e-3
    try:
        for _ in range(max_iter):
            J = jac(p)
            g, H = J.T @ r, J.T @ J
            scale = np.diag([H[0, 0], H[1, 1]])
            while lam <= 1e16:
                step = _solve2(H + lam * scale, -g)
                r_new = resid(p + step)
                c_new = float(r_new @ r_new)
                if math.isfinite(c_new) and c_new <= cost:
                    break
                lam = max(10.0 * lam, 1e-12)
            else:               # no step lowers the cost: polish below
                break
            p, r, cost = p + step, r_new, c_new
            lam = lam * 0.1 if lam > 1e-12 else 0.0
            # a step this small leaves the optimum within rounding after the Gauss–Newton
            # polish (quadratic there); at the optimum itself the steps are rounding noise
            # that Levenberg–Marquardt would reject and retry up to lambda = 1e16
            if abs(step[0]) <= 1e-10 * abs(p[0]) and abs(step[1]) <= 1e-10 * abs(p[1]):
                break
        else:
            return None
        last = math.inf
        for _ in range(8):      # Gauss–Newton polish: stops when the steps stop shrinking
            J = jac(p)
            step = _solve2(J.T @ J, -(J.T @ r))
            size = max(abs(step[0] / p[0]), abs(step[1] / p[1]))
            r_new = resid(p + step)
            c_new = float(r_new @ r_new)
            if not (size < last and c_new <= cost * (1.0 + 1e-12)):
                break
            p, r, cost, last = p + step, r_new, c_new, size
            if size <= 1e-15:
                break
    except (np.linalg.LinAlgError, ZeroDivisionError, FloatingPointError):
        return None
    return p if np.all(np.isfinite(p)) else None


def _variable_projection(x, y, lx, b0, max_iter: int = 40):
    """(A, b) minimising ``|A x^b - y|²``: Newton's method in b alone on the projected cost
    ``|y|² - (x^b·y)²/(x^b·x^b)`` (A = x^b·y / x^b·x^b is linear least squares at each b;
    Golub & Pereyra's variable projection), from `b0`, until a step is below 1e-13 of b
    (Newton converges quadratically: the next one would be rounding). One power of x per
    step; the same optimum as :func:`_levenberg_marquardt` (a, b to 1e-9 and the RSS to
    1e-12 in tests/test_reference.py, on real curves too; within 4e-11 on the rows check).

    None when a step is not a Newton step towards a maximum of the projected fit (its second
    derivative not negative), b leaves [-50, 50] or the steps do not settle: the caller then
    runs :func:`_levenberg_marquardt`.
    """
    b = float(b0)
    lx2 = lx * lx
    for _ in range(max_iter):
        u = x ** b
        lu = u * lx
        N, D = float(u @ y), float(u @ u)        # x^b·y, x^b·x^b, and their b-derivatives
        N1, D1 = float(lu @ y), 2.0 * float(lu @ u)
        N2 = float((u * lx2) @ y)
        D2 = 2.0 * (float((u * lx2) @ u) + float(lu @ lu))
        if not (D > 0 and N > 0):
            return None
        # phi = N²/D, the part of |y|² the fit at b explains; its first two b-derivatives
        d1 = 2.0 * N * N1 / D - N * N * D1 / D ** 2
        d2 = (2.0 * N1 * N1 / D + 2.0 * N * N2 / D - 4.0 * N * N1 * D1 / D ** 2
              - N * N * D2 / D ** 2 + 2.0 * N * N * D1 * D1 / D ** 3)
        if not (d2 < 0 and math.isfinite(d1)):
            return None
        step = -d1 / d2
        step = max(-0.5, min(0.5, step))         # b is O(1): keep far starts in reach
        b += step
        if not -50.0 <= b <= 50.0:
            return None
        if abs(step) <= 1e-13 * max(abs(b), 1e-300):
            u = x ** b
            return np.array([float(u @ y) / float(u @ u), b])
    return None


def powerlaw_fit(delta, force) -> PowerLawFit:
    """Unweighted least-squares fit of ``F = a delta^b`` ([Seed] eq. 2) in linear space.

    Fitted in scaled variables (delta/max delta, F/max|F|) from a log-log initial guess, by
    variable projection (Newton in b, :func:`_variable_projection`), else Levenberg–Marquardt,
    to the optimum (``scipy.optimize.least_squares`` only when neither converges); standard
    errors from the Jacobian with residual variance RSS/(n-2) (as curve_fit).
    """
    delta = np.asarray(delta, dtype=float).ravel()
    force = np.asarray(force, dtype=float).ravel()
    if delta.size != force.size or delta.size < 3:
        raise ValueError("powerlaw_fit needs >= 3 (delta, force) pairs of equal length")
    d0 = np.max(delta)
    f0 = np.max(np.abs(force))
    x = delta / d0
    y = force / f0
    pos = (x > 0) & (y > 0)
    b_init, ln_a_init = np.polyfit(np.log(x[pos]), np.log(y[pos]), 1)
    lx = np.log(x)

    powers: list = [None, None]  # (b, x**b) of the last call: the fit asks the Jacobian
    # at the point whose residuals it has just computed

    def x_to(b):
        if powers[0] != b:
            powers[:] = [b, x ** b]
        return powers[1]

    def resid(p):
        return p[0] * x_to(p[1]) - y

    def jac(p):
        xb = x_to(p[1])
        return np.column_stack([xb, p[0] * xb * lx])

    p = _variable_projection(x, y, lx, b_init)
    if p is None:
        p = _levenberg_marquardt(resid, jac, [np.exp(ln_a_init), b_init])
    if p is None:
        from scipy import optimize

        p = optimize.least_squares(
            resid, [np.exp(ln_a_init), b_init], jac=jac, method="lm",
            xtol=1e-15, ftol=1e-15, gtol=1e-15,
        ).x
    A, b = p
    J = jac(p)
    dof = max(delta.size - 2, 1)
    s2 = float(np.sum(resid(p) ** 2)) / dof
    cov = s2 * np.linalg.inv(J.T @ J)
    # a = A f0 d0^-b: propagate the covariance of (A, b)
    a = A * f0 * d0 ** (-b)
    g = np.array([f0 * d0 ** (-b), -a * np.log(d0)])
    var_a = float(g @ cov @ g)
    return PowerLawFit(
        a=float(a), b=float(b), se_a=float(np.sqrt(max(var_a, 0.0))),
        se_b=float(np.sqrt(max(cov[1, 1], 0.0))),
    )


def powerlaw_refit(delta, force, b_start: float) -> tuple[float, float] | None:
    """(a, b) of :func:`powerlaw_fit` on data near those of a fit already made, by variable
    projection started from that fit's `b_start` (no log-log start, no errors): the same
    optimum, at a fraction of the cost. None when it does not converge from there (the caller
    then runs :func:`powerlaw_fit`)."""
    delta = np.asarray(delta, dtype=float).ravel()
    force = np.asarray(force, dtype=float).ravel()
    if delta.size != force.size or delta.size < 3:
        return None
    d0 = float(np.max(delta))
    f0 = float(np.max(np.abs(force)))
    if not (d0 > 0 and f0 > 0):
        return None
    x = delta / d0
    with np.errstate(divide="ignore", invalid="ignore"):
        p = _variable_projection(x, force / f0, np.log(x), b_start)
    if p is None:
        return None
    A, b = float(p[0]), float(p[1])
    return A * f0 * d0 ** (-b), b


def canonical_powerlaw(force_fn: Callable[[np.ndarray], np.ndarray], r, n=100) -> PowerLawFit:
    """The canonical fit of the seed: eq. 2 on ``delta = (r/4) k/n``, k = 1..n [Seed] sec. 3.1.

    force_fn maps an array of depths [m] to forces [N].
    """
    delta = 0.25 * r * np.arange(1, n + 1) / n
    return powerlaw_fit(delta, force_fn(delta))


# --------------------------------------------------------------------------------------
# seed eq. 3 (Boltzmann fit of b vs tau)
# --------------------------------------------------------------------------------------
SEED_EQ3 = {"tau0": 0.2, "span": 0.41, "b_min": 1.09, "power": 1.15}
"""Constants of [Seed] eq. 3: tau = tau0 {span/(b - b_min) - 1}^power."""


def seed_eq3_tau(b):
    """Surface stiffness modulus tau = t/(r E*) from the exponent b, [Seed] eq. 3 [-].

    ``tau ~ 0.2 {0.41/(b - 1.09) - 1}^1.15``. Real only for 1.09 < b <= 1.5 (b = 1.5 gives
    tau = 0, Hertz); NaN outside that range (no solution), no exception.
    """
    c = SEED_EQ3
    b = np.asarray(b, dtype=float)
    ok = (b > c["b_min"]) & (b <= c["b_min"] + c["span"])
    bb = np.where(ok, b, c["b_min"] + 0.5 * c["span"])
    base = np.maximum(c["span"] / (bb - c["b_min"]) - 1.0, 0.0)
    base = np.where(bb == c["b_min"] + c["span"], 0.0, base)  # exact Hertz end point
    return np.where(ok, c["tau0"] * base ** c["power"], np.nan)


def seed_eq3_b(tau):
    """Exponent b from tau, inverse of [Seed] eq. 3: ``1.09 + 0.41/(1 + (tau/0.2)^(1/1.15))``.

    Decreases from 1.5 (tau = 0) to 1.09 (tau -> inf); NaN for tau < 0.
    """
    c = SEED_EQ3
    tau = np.asarray(tau, dtype=float)
    with np.errstate(invalid="ignore"):
        return c["b_min"] + c["span"] / (1.0 + (tau / c["tau0"]) ** (1.0 / c["power"]))
