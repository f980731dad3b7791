"""The force table below its tau_min: the t = 0 limit plus the terms in tau that join the grid.

R = F/F_Sneddon(delta, tau) at delta/r clamped to the grid's delta_min, for tau < tau_min,
joins the grid's cell polynomials at tau_min in value and in slope dR/dtau (C1: a kink there
put a fit's tension on the seam, at tau = tau_min, on a real curve). Its t = 0 limit R0:

- Sneddon's, R0 = 1, where the table's t = 0 edge differs from Sneddon only by its error
  (frictionless, or nu = 0.5: the slice's ``edge_is_error``): the straight line from
  R(0) = 1 to the grid's R(tau_min) (slope s), bent to the grid's slope m at tau_min by
  (m − s) tau_min x²(x − 1), x = tau/tau_min, a term flat at tau = 0. The straight line alone
  had a slope up to 45 % off the grid's at tau_min (the grid's error there, up to 1.5e-4 in R
  at delta/r = 0.45, the table's t = 0 error too, divided by tau_min); the bend keeps R
  increasing in tau (its slope ≥ s − |m − s|/3 > 0).
- for a bonded contact of nu < 0.5 a physical ratio of its own (1.7 % at nu = 0.3): the
  straight line R = R(tau_min) + (tau − tau_min) dR/dtau, the grid's tangent at tau_min
  (anchoring it at Sneddon's 1 faded the bonded contact into the frictionless one as
  tau → 0).

The second-order remainder, ~SECOND_ORDER_C2 (tau A/R0)² with A = dR/dtau at 0, must stay
within the table's accuracy (benchmarks/planner_study.py, part d), else OutOfRangeError.
"""

from __future__ import annotations

import numpy as np

from ..errors import OutOfRangeError


def edge_is_error(sl) -> bool:
    """Whether a slice's t = 0 edge differs from Sneddon only by the table's error (its
    ``edge_is_error`` attribute; tables without it: frictionless, or nu = 0.5)."""
    flag = sl.attrs.get("edge_is_error")
    if flag is None:
        return sl.contact == "frictionless" or sl.nu >= 0.5
    return bool(flag)


def first_order(table, sl, d, t, grad: bool = False):
    """ln R below tau_min (module docstring) at depths `d` = delta/r and tensions `t` = tau.

    Parameters
    ----------
    table : ForceTable
    sl : TableSlice
        The slice (nu, contact).
    d, t : ndarray
        delta/r and tau (< tau_min), same shape, 1-D.
    grad : bool
        Also the derivatives.

    Returns
    -------
    ndarray, or (ln R, d ln R/d ln tau, d ln R/d ln delta) with `grad` (0 in ln delta below
    delta_min, where ln R is constant)

    Raises
    ------
    OutOfRangeError
        Where the second-order term exceeds the table's accuracy.
    """
    from . import SECOND_ORDER_C2  # the package imports this module lazily

    dc = np.clip(d, table.delta[0], None)
    tau0 = table.tau[0]
    ln_r0, lt0, ld0, ltd0 = table._cell_grad(sl, np.full(d.size, table._lt[0]), np.log(dc),
                                             mixed=True)
    r0 = np.exp(ln_r0)                                # R at tau_min
    m = r0 * lt0 / tau0                               # dR/dtau at tau_min
    # their derivatives in ln delta
    dr0 = r0 * ld0
    dm = r0 * (ld0 * lt0 + ltd0) / tau0
    sneddon_edge = edge_is_error(sl)
    if sneddon_edge:
        # R = 1 + s tau + (m − s) tau_min x²(x − 1), x = tau/tau_min: the secant from Sneddon's
        # R(0) = 1 to R(tau_min) = r0 (slope s), bent to the grid's slope m at tau_min by a
        # term flat at 0 (a quadratic from R(0) = 1 had its slope 2s − m at 0: it doubled the
        # grid's error in the depth shape of the small tensions, and the E–t fit of spot3
        # zig-zagged through it, 134 model calls against 23)
        s = (r0 - 1.0) / tau0
        ds = dr0 / tau0
        x = t / tau0
        bend = x * x * (x - 1.0) * tau0
        base, share = 1.0, t * s
        extra = t * s + (m - s) * bend                     # R − 1
        R = 1.0 + extra
        dR_dt = s + (m - s) * (3.0 * x * x - 2.0 * x)
        dR_dd = t * ds + (dm - ds) * bend
    else:
        # the tangent at tau_min: R = r0 + m (tau − tau_min)
        base = r0 - m * tau0
        share = t * m / base
        R = r0 + m * (t - tau0)
        dR_dt = m
        dR_dd = dr0 + dm * (t - tau0)
    bad = SECOND_ORDER_C2 * share ** 2 > table.accuracy
    if np.any(bad):
        raise OutOfRangeError(
            f"tau = {t[bad].max():.3g} is below the table's tau_min = "
            f"{table.tau[0]:.3g} where the first-order expansion is not within its "
            f"accuracy {table.accuracy:.2g} ({table.path})")
    # R − 1 is summed on its own: its log1p is accurate to rounding relative to it
    L = np.log1p(extra) if sneddon_edge else np.log(R)
    if not grad:
        return L
    return L, t * dR_dt / R, np.where(d > table.delta[0], dR_dd / R, 0.0)
