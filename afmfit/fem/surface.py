"""Surface-tension energy t * (area of the deformed top surface), on the P2 surface nodes.

The top surface is a chain of quadratic (P2) elements: nodes (2e, 2e+1, 2e+2) for element e.
Two levels of the same energy:
- linearised: (t/2) * integral of |d w / d rho|^2 2 pi rho d rho, the exact second-order expansion
  of t * area for a constant tension (the in-plane terms reduce to boundary terms that vanish at
  the fixed wall); matrix `tension_matrix`;
- exact: the true area of the deformed surface z = -w(rho), integral of 2 pi rho sqrt(1 + w'^2),
  `graph_area`. The radial displacement of the small-strain bulk is left out of the area: its
  first-order contribution is a boundary term that vanishes at the fixed wall, and keeping it
  would give the surface a zero-energy tangential mode (a constant-tension membrane does not
  resist sliding along itself). This is exactly the membrane of the seed's appendix A1 (the
  drum), which it reproduces. `area_energy` (the area with the radial displacement, for
  reference) is kept for tests and studies.
All integrate with 3-point Gauss per element.
"""

from __future__ import annotations

import numpy as np

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(3)
_XI = 0.5 * (_GAUSS_X + 1.0)       # on [0, 1]
_WQ = 0.5 * _GAUSS_W
# P2 shape functions on [0, 1] with nodes at 0, 1/2, 1, and their derivatives; shape (3, nq)
_N = np.array([2 * (_XI - 0.5) * (_XI - 1), -4 * _XI * (_XI - 1), 2 * _XI * (_XI - 0.5)])
_DN = np.array([4 * _XI - 3, -8 * _XI + 4, 4 * _XI - 1])


def element_nodes(n: int) -> np.ndarray:
    """Node indices of the surface P2 elements.

    Parameters
    ----------
    n : int
        Number of surface nodes (odd).

    Returns
    -------
    ndarray of int, shape (ne, 3)
        Nodes (2e, 2e+1, 2e+2) of element e.

    Raises
    ------
    ValueError
        For an even `n`.
    """
    if n % 2 != 1:
        raise ValueError("a P2 surface chain has an odd number of nodes")
    e = np.arange((n - 1) // 2)
    return np.stack([2 * e, 2 * e + 1, 2 * e + 2], axis=1)


def tension_matrix(rho: np.ndarray, rho_end: float) -> np.ndarray:
    """L with (1/2) w^T L w = (1/2) * integral |w'|^2 2 pi rho d rho (the linearised area).

    Parameters
    ----------
    rho : ndarray, shape (n,)
        Surface node radii (units of r), without the fixed end node.
    rho_end : float
        Radius of the fixed end node, where w = 0 (appended internally so that the last
        element is complete).

    Returns
    -------
    ndarray, shape (n, n)
        Dense matrix L (multiply by t to get the tension stiffness).
    """
    r = np.append(rho, rho_end)
    nodes = element_nodes(r.size)
    n = r.size
    L = np.zeros((n, n))
    x = r[nodes]                               # (ne, 3)
    jac = x @ _DN                              # d rho / d xi at quadrature points, (ne, nq)
    rq = x @ _N                                # rho at quadrature points
    wgt = 2 * np.pi * rq * _WQ / jac           # (ne, nq)
    ke = np.einsum("aq,bq,eq->eab", _DN, _DN, wgt)
    for a in range(3):
        for b in range(3):
            np.add.at(L, (nodes[:, a], nodes[:, b]), ke[:, a, b])
    return L[:-1, :-1]


def area_energy(rho: np.ndarray, rho_end: float, u_r: np.ndarray, w: np.ndarray,
                hessian: bool = True):
    """Exact area A of the deformed surface, its gradient and Hessian in (u_r, w).

    Parameters
    ----------
    rho : ndarray, shape (n,)
        Surface node radii (units of r), without the fixed end node.
    rho_end : float
        Radius of the fixed end node.
    u_r, w : ndarray, shape (n,)
        Radial and downward displacement at every surface node (u_r[0] = 0 on the axis).
    hessian : bool
        Also compute the Hessian.

    Returns
    -------
    A : float
        The area (units of r²).
    grad : ndarray, shape (2n,)
        dA in the unknowns ordered [u_r (n), w (n)].
    hess : scipy.sparse.csr_matrix, shape (2n, 2n), or None
        The Hessian, None when `hessian` is false.
    """
    R = np.append(rho + u_r, rho_end)
    Z = np.append(-w, 0.0)
    n = R.size
    nodes = element_nodes(n)
    Re, Ze = R[nodes], Z[nodes]                         # (ne, 3)
    Rq = Re @ _N                                        # (ne, nq)
    Rx = Re @ _DN
    Zx = Ze @ _DN
    s = np.sqrt(Rx * Rx + Zx * Zx)
    A = 2 * np.pi * np.sum(Rq * s * _WQ)
    # dA/dR_a = 2pi sum_q w_q [N_a s + Rq Rx/s dN_a]; dA/dZ_a = 2pi sum_q w_q Rq Zx/s dN_a
    c = 2 * np.pi * _WQ
    gR = np.einsum("aq,eq->ea", _N, c * s) + np.einsum("aq,eq->ea", _DN, c * Rq * Rx / s)
    gZ = np.einsum("aq,eq->ea", _DN, c * Rq * Zx / s)
    g = np.zeros(2 * n)
    np.add.at(g, nodes, gR)
    np.add.at(g, n + nodes, gZ)
    g[n:] = g[n:]
    keep = np.r_[np.arange(n - 1), n + np.arange(n - 1)]
    sign = np.r_[np.ones(n - 1), -np.ones(n - 1)]
    g = g[keep] * sign
    if not hessian:
        return A, g, None
    import scipy.sparse as sp

    # second derivatives
    s3 = s ** 3
    hRR = (np.einsum("aq,bq,eq->eab", _N, _DN, c * Rx / s)
           + np.einsum("aq,bq,eq->eab", _DN, _N, c * Rx / s)
           + np.einsum("aq,bq,eq->eab", _DN, _DN, c * Rq * Zx * Zx / s3))
    hRZ = (np.einsum("aq,bq,eq->eab", _N, _DN, c * Zx / s)
           - np.einsum("aq,bq,eq->eab", _DN, _DN, c * Rq * Rx * Zx / s3))
    hZZ = np.einsum("aq,bq,eq->eab", _DN, _DN, c * Rq * Rx * Rx / s3)
    ia = np.broadcast_to(nodes[:, :, None], hRR.shape)
    ib = np.broadcast_to(nodes[:, None, :], hRR.shape)
    rows = np.concatenate([ia.ravel(), ia.ravel(), n + ib.ravel(), n + ia.ravel()])
    cols = np.concatenate([ib.ravel(), n + ib.ravel(), ia.ravel(), n + ib.ravel()])
    vals = np.concatenate([hRR.ravel(), hRZ.ravel(), hRZ.ravel(), hZZ.ravel()])
    Hm = sp.csr_matrix((vals, (rows, cols)), shape=(2 * n, 2 * n))
    # drop the fixed end node; the Z sign flip (Z = -w) flips the R-Z terms
    D = sp.diags(sign)
    Hm = (D @ Hm[keep][:, keep] @ D).tocsr()
    return A, g, Hm


def graph_area(rho: np.ndarray, rho_end: float, w: np.ndarray):
    """Area excess A - A0 of the surface z = -w(rho), its gradient and Hessian in w.

    A = integral of 2 pi rho sqrt(1 + w'^2) d rho over the top surface (w = 0 at rho_end).

    Parameters
    ----------
    rho : ndarray, shape (n,)
        Surface node radii (units of r), without the fixed end node.
    rho_end : float
        Radius of the fixed end node.
    w : ndarray, shape (n,)
        Downward displacement of the surface nodes.

    Returns
    -------
    excess : float
        A - A0 (units of r²), computed without cancellation.
    grad : ndarray, shape (n,)
    hess : scipy.sparse.csr_matrix, shape (n, n)
    """
    import scipy.sparse as sp

    r = np.append(rho, rho_end)
    ww = np.append(w, 0.0)
    nodes = element_nodes(r.size)
    x = r[nodes]
    jac = x @ _DN                              # d rho / d xi
    rq = x @ _N
    slope = (ww[nodes] @ _DN) / jac            # w' at quadrature points
    q = np.sqrt(1.0 + slope * slope)
    wgt = 2 * np.pi * rq * _WQ * jac           # d(area0) per quadrature point
    excess = np.sum(wgt * slope * slope / (q + 1.0))   # sqrt(1+s^2) - 1, without cancellation
    ge = np.einsum("aq,eq->ea", _DN, wgt * slope / q / jac)
    g = np.zeros(r.size)
    np.add.at(g, nodes, ge)
    he = np.einsum("aq,bq,eq->eab", _DN, _DN, wgt / (q ** 3) / (jac * jac))
    ia = np.broadcast_to(nodes[:, :, None], he.shape).ravel()
    ib = np.broadcast_to(nodes[:, None, :], he.shape).ravel()
    H = sp.csr_matrix((he.ravel(), (ia, ib)), shape=(r.size, r.size))
    return excess, g[:-1], H[:-1][:, :-1]
