"""Weak forms of axisymmetric linear elasticity in (rho, z), weighted by 2*pi*rho.

With the 2*pi*rho weight the discrete nodal forces are total ring forces (units of E* r^2), so
the indenter force is simply the sum of the contact nodal forces.

Strain of an axisymmetric displacement (u_rho, u_z):
    e_rr = d u_rho/d rho, e_zz = d u_z/dz, e_tt = u_rho/rho, e_rz = (d u_rho/dz + d u_z/d rho)/2.
"""

from __future__ import annotations

import numpy as np
from skfem import BilinearForm


def _strain(u, rho):
    err = u.grad[0][0]
    ezz = u.grad[1][1]
    ett = u[0] / rho
    erz = 0.5 * (u.grad[0][1] + u.grad[1][0])
    return err, ezz, ett, erz


def _div(u, rho):
    return u.grad[0][0] + u.grad[1][1] + u[0] / rho


@BilinearForm
def deviatoric_part(u, v, w):
    """Shear part of the stiffness, 2 mu e(u):e(v) 2 pi rho.

    Parameters
    ----------
    u, v : skfem DiscreteField
        Trial and test displacements (vector, components rho and z).
    w : skfem FormExtraParams
        ``w.mu``: the shear modulus (units of E*); ``w.x``: the quadrature points.

    Returns
    -------
    ndarray
        The integrand at the quadrature points.
    """
    rho = w.x[0]
    a = _strain(u, rho)
    b = _strain(v, rho)
    return 2.0 * w.mu * (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + 2.0 * a[3] * b[3]) \
        * 2.0 * np.pi * rho


@BilinearForm
def volumetric_part(u, v, w):
    """Volumetric part of the stiffness, lambda div(u) div(v) 2 pi rho (pure displacement).

    Parameters
    ----------
    u, v : skfem DiscreteField
        Trial and test displacements.
    w : skfem FormExtraParams
        ``w.lam``: Lamé's first parameter (units of E*); ``w.x``: the quadrature points.

    Returns
    -------
    ndarray
        The integrand at the quadrature points.
    """
    rho = w.x[0]
    return w.lam * _div(u, rho) * _div(v, rho) * 2.0 * np.pi * rho


@BilinearForm
def divergence_coupling(u, q, w):
    """Pressure–displacement coupling q div(u) 2 pi rho of the mixed formulation.

    Parameters
    ----------
    u : skfem DiscreteField
        Trial displacement (vector P2).
    q : skfem DiscreteField
        Test pressure (scalar P1).
    w : skfem FormExtraParams
        ``w.x``: the quadrature points.

    Returns
    -------
    ndarray
        The integrand at the quadrature points.
    """
    rho = w.x[0]
    return q * _div(u, rho) * 2.0 * np.pi * rho


@BilinearForm
def pressure_mass(p, q, w):
    """Pressure mass p q 2 pi rho (scaled by 1/lambda in the mixed system).

    Parameters
    ----------
    p, q : skfem DiscreteField
        Trial and test pressures (scalar P1).
    w : skfem FormExtraParams
        ``w.x``: the quadrature points.

    Returns
    -------
    ndarray
        The integrand at the quadrature points.
    """
    return p * q * 2.0 * np.pi * w.x[0]
