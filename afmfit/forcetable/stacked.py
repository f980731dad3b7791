"""The force table's force and gradient for the stacked depths of several problems.

:func:`force_grad_stacked` is :meth:`afmfit.forcetable.ForceTable.force_grad` of K problems
(each its own r, E, t) in one call, the same numbers to the last bit: what lets the
warm-started fits of many curves share their model calls (:mod:`afmfit.fitting.stacking`).
"""

from __future__ import annotations

import numpy as np

from ..errors import OutOfRangeError
from . import _force_and_parts
from .analytic import sneddon_log_ratio

__all__ = ["force_grad_stacked"]


def force_grad_stacked(table, delta, sizes, r, E, t, nu: float = 0.5,
                       contact: str = "frictionless", wrt=("E",)):
    """``table.force_grad`` of K problems whose depths [m] are stacked (`sizes` points
    each), each with its own r [m], E [Pa], t [N/m] (arrays of K, or one value for all).

    The same numbers as K calls of :meth:`~afmfit.forcetable.ForceTable.force_grad`, to
    the last bit: ln R at each problem's own scalar tau, as a single call has it (the
    problems inside the tau grid together, :meth:`ForceTable._scalar_tau_grad_stacked`;
    any other one alone); the rest is elementwise, in one call's worth of array operations.

    Returns
    -------
    F, dF/ddelta, parts
        As :meth:`~afmfit.forcetable.ForceTable.force_grad`, for the stacked depths.
    """
    delta = np.asarray(delta, dtype=float)
    if not np.all(delta > 0):
        raise OutOfRangeError("force_grad needs depths delta > 0")
    sizes = np.asarray(sizes, dtype=np.intp)
    r_k, E_k, t_k = (np.broadcast_to(np.asarray(v, dtype=float), sizes.shape)
                     for v in (r, E, t))
    E_star_k = E_k / (1.0 - nu * nu)
    tau_k = t_k / (r_k * E_star_k)
    r_p, E_p, E_star_p = (np.repeat(v, sizes) for v in (r_k, E_k, E_star_k))
    x = delta / r_p
    S, Sx = sneddon_log_ratio(x)
    L, Lt, Ld = _log_ratio_grad(table, x, sizes, tau_k, nu, contact)
    return _force_and_parts(delta, x, S, Sx, L, Lt, Ld, r_p, E_p, E_star_p,
                            np.repeat(t_k, sizes), wrt)


def _log_ratio_grad(table, x, sizes, tau_k, nu, contact):
    """(ln R, d/d ln tau, d/d ln(delta/r)) of the stacked problems, each at its tau."""
    L, Lt, Ld = np.empty(x.shape), np.empty(x.shape), np.empty(x.shape)
    starts = np.concatenate(([0], np.cumsum(sizes)))
    inside = (sizes > 0) & (tau_k >= table.tau[0]) & (tau_k <= table.tau[-1])
    if inside.all() and sizes.size:
        table._checked_depths(x)
        return table._scalar_tau_grad_stacked(x, sizes, tau_k, nu, contact)
    if inside.any():
        pts = np.repeat(inside, sizes)
        xin = x[pts]
        table._checked_depths(xin)
        L[pts], Lt[pts], Ld[pts] = table._scalar_tau_grad_stacked(
            xin, sizes[inside], tau_k[inside], nu, contact)
    for k in np.flatnonzero(~inside & (sizes > 0)).tolist():
        a, b = int(starts[k]), int(starts[k + 1])
        L[a:b], Lt[a:b], Ld[a:b] = table.log_ratio_grad(x[a:b], float(tau_k[k]), nu,
                                                        contact)
    return L, Lt, Ld
