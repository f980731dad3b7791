"""The force table's force and gradient for the stacked depths of several problems.

:func:`force_grad_stacked` is :meth:`afmfit.forcetable.ForceTable.force_grad` of K problems
(each its own r, E, t) in one call, the same numbers to the last bit: what lets the
warm-started fits of many curves share their model calls (:mod:`afmfit.fitting.stacking`).
"""

from __future__ import annotations

import numpy as np

from ..errors import OutOfRangeError
from . import _force_and_parts
from .analytic import _horner, _horner_value, sneddon_log_ratio

__all__ = ["force_grad_stacked"]


def force_grad_stacked(table, delta, sizes, r, E, t, nu: float = 0.5,
                       contact: str = "frictionless", wrt=("E",)):
    """``table.force_grad`` of K problems whose depths [m] are stacked (`sizes` points
    each), each with its own r [m], E [Pa], t [N/m] (arrays of K, or one value for all).

    The same numbers as K calls of :meth:`~afmfit.forcetable.ForceTable.force_grad`, to
    the last bit: ln R at each problem's own scalar tau, as a single call has it (the
    problems inside the tau grid together, :func:`_scalar_tau_grad_stacked`;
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
    inside = (sizes > 0) & (tau_k >= table.tau[0]) & (tau_k <= table.tau[-1])
    if inside.all() and sizes.size:
        table._checked_depths(x)
        return _scalar_tau_grad_stacked(table, x, sizes, tau_k, nu, contact)
    L, Lt, Ld = np.empty(x.shape), np.empty(x.shape), np.empty(x.shape)
    if inside.any():
        pts = np.repeat(inside, sizes)
        xin = x[pts]
        table._checked_depths(xin)
        L[pts], Lt[pts], Ld[pts] = _scalar_tau_grad_stacked(
            table, xin, sizes[inside], tau_k[inside], nu, contact)
    out = ~inside & (sizes > 0)
    if out.any():  # outside the tau grid the extensions are elementwise: all in one call
        pts = np.repeat(out, sizes)
        L[pts], Lt[pts], Ld[pts] = table.log_ratio_grad(
            x[pts], np.repeat(tau_k[out], sizes[out]), nu, contact)
    return L, Lt, Ld


def _scalar_tau_grad_stacked(table, d, sizes, taus, nu: float, contact: str):
    """:meth:`ForceTable._scalar_tau_grad` (with d ln R/d ln tau) of K problems whose depths `d`
    are stacked (`sizes` points each), each at its own scalar tau inside the grid.

    The same numbers to the last bit: each problem's tau-cell coefficients are its own
    single call's (the same matmul of the same arrays); the per-point part (cell lookup,
    Horner sums, the extension below delta_min) is elementwise, so it is done once for
    all the points instead of once per problem."""
    Y = table._ld
    nc = Y.size - 1
    sizes = [int(n) for n in sizes]
    ld, j, hy, u, below = table._delta_cells(d)
    any_below = bool(below.any())
    # each point's column in the problems' side-by-side coefficient arrays
    jj = j + np.repeat(np.arange(len(sizes)) * nc, sizes)
    # each problem's tau cell and powers, as its single call has them
    cells = [table._tau_cell(float(tau)) for tau in taus]
    slices = table._slices_for(nu, contact)
    h0 = Y[1] - Y[0]

    def coefficients(sl):
        C = np.empty((4, len(sizes) * nc))
        Ct = np.empty((4, len(sizes) * nc))
        for k, (i, pw, dpw) in enumerate(cells):
            A = table._cells(sl)[i]
            C[:, k * nc:(k + 1) * nc] = (pw @ A).T
            Ct[:, k * nc:(k + 1) * nc] = (dpw @ A).T
        return C, Ct

    def extension(C, w=None):
        # C[1, 0] of each point's problem (its first delta cell), over h0, times the
        # distance below delta_min: grouped as the single call groups it
        c = C[1].take(first) / h0
        return (c if w is None else w * c) * ext

    if any_below:
        ext = ld[below] - Y[0]
        first = np.repeat(np.arange(len(sizes)) * nc, sizes)[below]
    if len(slices) == 1 and slices[0][1] == 1.0:  # one slice (frictionless): no sums
        C, Ct = coefficients(slices[0][0])
        L, dv = _horner(C.take(jj, axis=1), u)
        Ld = dv / hy
        Lt = _horner_value(Ct.take(jj, axis=1), u)
        if any_below:
            L[below] += extension(C)
            Lt[below] += extension(Ct)
        return L, Lt, Ld
    L = np.zeros(d.shape)
    Ld = np.zeros(d.shape)
    Lt = np.zeros(d.shape)
    for sl, w in slices:
        C, Ct = coefficients(sl)
        v, dv = _horner(C.take(jj, axis=1), u)
        L += w * v
        Ld += w * dv / hy
        Lt += w * _horner_value(Ct.take(jj, axis=1), u)
        if any_below:
            L[below] += extension(C, w)
            Lt[below] += extension(Ct, w)
    return L, Lt, Ld
