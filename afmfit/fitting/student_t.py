"""Student-t quantiles in numpy: the t factor of the intervals without importing scipy.special.

``scipy.special`` costs more to import than one curve costs to fit (its array-API layer imports
``numpy.testing`` and ``unittest``), so a one-curve ``afmfit fit`` computes the quantile here.
Integer degrees of freedom (those of a fit): the exact finite series of the t distribution
function up to :data:`SERIES_MAX_DOF`, Newton on it; above, Hill's asymptotic expansion
(Abramowitz & Stegun 26.7.5) around the normal quantile, whose next term is below 1e-16 there.
tests/test_student_t.py checks both against ``scipy.special.stdtrit``.
"""

from __future__ import annotations

import functools
import math
from statistics import NormalDist

import numpy as np

#: largest degrees of freedom summed exactly (arrays of dof/2 terms); Hill's expansion above
SERIES_MAX_DOF = 4000


def _central(t: float, dof: int) -> tuple[float, float]:
    """(P(|T| <= t), its derivative 2 f(t)) for T ~ Student-t with integer `dof` >= 1.

    The finite series in theta = atan(t/sqrt(dof)) (A & S 26.7.3, 26.7.4): sums of positive
    terms, no cancellation.
    """
    theta = math.atan(t / math.sqrt(dof))
    s, c = math.sin(theta), math.cos(theta)
    c2 = c * c
    if dof % 2 == 0:
        k = np.arange(1, dof // 2)
        terms = np.cumprod(c2 * (2.0 * k - 1.0) / (2.0 * k))
        a = s * (1.0 + float(terms.sum()))
    elif dof == 1:
        a = 2.0 * theta / math.pi
    else:
        k = np.arange(1, (dof - 1) // 2)
        terms = np.cumprod(c2 * (2.0 * k) / (2.0 * k + 1.0))
        a = 2.0 / math.pi * (theta + s * c * (1.0 + float(terms.sum())))
    log_f = (math.lgamma(0.5 * (dof + 1)) - math.lgamma(0.5 * dof)
             - 0.5 * math.log(dof * math.pi) - 0.5 * (dof + 1) * math.log1p(t * t / dof))
    return a, 2.0 * math.exp(log_f)


def _hill(q: float, dof: int) -> float:
    """Upper quantile t(q) by Hill's expansion in 1/dof around the normal quantile z."""
    z = NormalDist().inv_cdf(q)
    z2 = z * z
    g1 = (z2 + 1.0) * z / 4.0
    g2 = ((5.0 * z2 + 16.0) * z2 + 3.0) * z / 96.0
    g3 = (((3.0 * z2 + 19.0) * z2 + 17.0) * z2 - 15.0) * z / 384.0
    g4 = ((((79.0 * z2 + 776.0) * z2 + 1482.0) * z2 - 1920.0) * z2 - 945.0) * z / 92160.0
    n = float(dof)
    return z + g1 / n + g2 / n ** 2 + g3 / n ** 3 + g4 / n ** 4


@functools.lru_cache(maxsize=256)
def t_quantile(dof: int, q: float) -> float:
    """The `q` quantile of Student's t with `dof` degrees of freedom.

    Parameters
    ----------
    dof : int
        Degrees of freedom, >= 1 (a fit's points minus its parameters).
    q : float
        Probability in (0, 1), e.g. 0.975 for a two-sided 95 % interval.

    Returns
    -------
    float
        t with P(T <= t) = q; within 5e-13 relative of ``scipy.special.stdtrit(dof, q)``
        for q <= 0.995, 3e-12 for q <= 0.9995, 3e-11 for q <= 0.99999 (the series sums
        P(|T| <= t), whose complement the far tail cancels).
    """
    dof = int(dof)
    if dof < 1 or not 0.0 < q < 1.0:
        raise ValueError(f"t quantile needs dof >= 1 and 0 < q < 1, got {dof}, {q}")
    if q < 0.5:
        return -t_quantile(dof, 1.0 - q)
    if q == 0.5:
        return 0.0
    if dof > SERIES_MAX_DOF:
        return _hill(q, dof)
    level = 2.0 * q - 1.0                       # P(|T| <= t)
    # Newton from Hill's value (from 1 for the heavy tails of dof <= 4), kept inside the
    # bracket [lo, hi] the iterates build up (the distribution function rises with t)
    t = _hill(q, dof) if dof > 4 else 1.0
    lo, hi = 0.0, math.inf
    for _ in range(200):
        a, da = _central(t, dof)
        if a < level:
            lo = t
        else:
            hi = t
        new = t + (level - a) / da if da > 0 else math.nan
        if not lo <= new <= hi:
            new = 0.5 * (lo + hi) if hi < math.inf else 2.0 * t
        if abs(new - t) <= 1e-8 * t:   # Newton converges quadratically: new is t to rounding
            return new
        t = new
    return t
