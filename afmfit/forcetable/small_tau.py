"""The force table below its tau_min: the t = 0 limit plus the first-order term in tau.

R = F/F_Sneddon = R0(delta) + tau A(delta), at delta/r clamped to the grid's delta_min. R0 is
the t = 0 limit: Sneddon's (R0 = 1, A = (R(tau_min) − 1)/tau_min) where the table's t = 0
edge differs from Sneddon only by its error (frictionless, or nu = 0.5: the slice's
``edge_is_error``); for a bonded contact of nu < 0.5 it is a physical ratio of its own (1.7 %
at nu = 0.3), and R is the straight line in tau through the table's first two columns
(anchoring it at Sneddon's 1 faded the bonded contact into the frictionless one as tau → 0).
The second-order remainder, ~SECOND_ORDER_C2 (tau A/R0)², must stay within the table's
accuracy (benchmarks/planner_study.py, part d), else OutOfRangeError.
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
    ln_r0, _, ld_r0 = table._cell_grad(sl, np.full(d.size, table._lt[0]), np.log(dc))
    r0 = np.exp(ln_r0)
    tau0 = table.tau[0]
    sneddon_edge = edge_is_error(sl)
    if sneddon_edge:
        share = t * ((r0 - 1.0) / tau0)
    else:
        tau1 = table.tau[1]
        ln_r1, _, ld_r1 = table._cell_grad(sl, np.full(d.size, table._lt[1]), np.log(dc))
        r1 = np.exp(ln_r1)
        slope = (r1 - r0) / (tau1 - tau0)                  # A
        dslope = (r1 * ld_r1 - r0 * ld_r0) / (tau1 - tau0)  # dA/d ln delta
        base = r0 - tau0 * slope                           # R0
        share = t * slope / base
    bad = SECOND_ORDER_C2 * share ** 2 > table.accuracy
    if np.any(bad):
        raise OutOfRangeError(
            f"tau = {t[bad].max():.3g} is below the table's tau_min = "
            f"{table.tau[0]:.3g} where the first-order expansion is not within its "
            f"accuracy {table.accuracy:.2g} ({table.path})")
    if sneddon_edge:
        L = np.log1p(share)
        if not grad:
            return L
        Lt = share / (1.0 + share)
        # d share/d ln delta = t r0 (d ln r0/d ln delta) / tau_min
        Ld = np.where(d > table.delta[0], t * r0 * ld_r0 / tau0 / (1.0 + share), 0.0)
        return L, Lt, Ld
    R = base + t * slope
    L = np.log(R)
    if not grad:
        return L
    dbase = r0 * ld_r0 - tau0 * dslope
    return L, t * slope / R, np.where(d > table.delta[0], (dbase + t * dslope) / R, 0.0)
