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
    the last bit: ln R is computed problem by problem at its own scalar tau, as a single
    call does; the rest is elementwise, in one call's worth of array operations.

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
    L, Lt, Ld = np.empty(x.shape), np.empty(x.shape), np.empty(x.shape)
    a = 0
    for k, n in enumerate(sizes.tolist()):
        if n:
            L[a:a + n], Lt[a:a + n], Ld[a:a + n] = table.log_ratio_grad(
                x[a:a + n], float(tau_k[k]), nu, contact)
        a += n
    return _force_and_parts(delta, x, S, Sx, L, Lt, Ld, r_p, E_p, E_star_p,
                            np.repeat(t_k, sizes), wrt)
