"""Assembly, one sparse factorisation, and the compliance of the top surface.

The bulk is linear, so every nonlinearity (unilateral contact, surface tension) lives on the
top-surface unknowns. We factorise the full system once and solve it for a unit load on each
surface degree of freedom; the result is the surface compliance matrix C (surface displacement
per unit surface nodal force). At nu = 0.5 the mixed system stays regular (the traction-free top
fixes the pressure) while C itself is singular (an incompressible box cannot change the volume
under its surface): nothing downstream inverts C.

Surface unknowns are ordered [u_rho at nodes 1..n-1, w at nodes 0..n-1], w = -u_z the downward
displacement (the axis node has u_rho = 0 by symmetry). The node at rho = D is fixed and left out.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu


@dataclass
class SurfaceCompliance:
    """Condensed top-surface problem of one mesh, one nu (dimensionless units, see fem/__init__).

    Attributes
    ----------
    rho : ndarray, shape (n,)
        Surface node radii (units of r), sorted, P2 nodes (vertex, mid, vertex, ...).
    C : ndarray, shape (2n - 1, 2n - 1)
        Compliance (surface displacement per unit surface nodal force, units of 1/(E* r)),
        radial block first; NaN in the radial rows and columns when they were not computed.
    n_dofs : int
        Unknowns of the full system.
    n_elements : int
        Triangles of the mesh.
    mixed : bool
        Taylor-Hood u-p formulation.
    timings : dict
        Seconds spent assembling, factorising and condensing.
    """

    rho: np.ndarray
    C: np.ndarray
    n_dofs: int
    n_elements: int
    mixed: bool
    timings: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.rho.size

    @property
    def iw(self) -> np.ndarray:
        """Indices of the normal (w) unknowns in the surface vector."""
        return np.arange(self.n - 1, 2 * self.n - 1)

    @property
    def ir(self) -> np.ndarray:
        """Indices of the radial unknowns (nodes 1..n-1) in the surface vector."""
        return np.arange(0, self.n - 1)

    @property
    def C_ww(self) -> np.ndarray:
        iw = self.iw
        return self.C[np.ix_(iw, iw)]


def lame(nu: float) -> tuple[float, float]:
    """Lamé parameters of the material with E* = 1.

    Parameters
    ----------
    nu : float
        Poisson's ratio, < 0.5 or 0.5 (incompressible).

    Returns
    -------
    mu, lam : float
        Shear modulus and Lamé's first parameter (units of E*); lam = inf at nu = 0.5.
    """
    E = 1.0 - nu * nu
    mu = E / (2.0 * (1.0 + nu))
    lam = np.inf if nu >= 0.5 else E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
    return mu, lam


def surface_compliance(mesh, nu: float, mixed: bool, radial: bool = True) -> SurfaceCompliance:
    """Assemble, factorise once, and condense onto the top surface (z = 0).

    Parameters
    ----------
    mesh : skfem.MeshTri
        The half-space box (units of r): axis at rho = 0, top at z = 0.
    nu : float
        Poisson's ratio.
    mixed : bool
        Taylor-Hood P2/P1 u-p formulation (required near nu = 0.5); otherwise P2 displacement.
    radial : bool
        Also compute the radial rows/columns (needed for bonded contact and exact area).

    Returns
    -------
    SurfaceCompliance

    Raises
    ------
    ValueError
        nu = 0.5 without the mixed formulation.
    """
    from skfem import Basis, ElementTriP1, ElementTriP2, ElementVector, asm

    from .forms import deviatoric_part, divergence_coupling, pressure_mass, volumetric_part

    t0 = time.perf_counter()
    mu, lam = lame(nu)
    if not mixed and not np.isfinite(lam):
        raise ValueError("nu = 0.5 needs the mixed formulation")
    ub = Basis(mesh, ElementVector(ElementTriP2()), intorder=4)
    A = asm(deviatoric_part, ub, mu=mu)
    if mixed:
        pb = Basis(mesh, ElementTriP1(), intorder=4)
        B = asm(divergence_coupling, ub, pb)
        if np.isfinite(lam):
            Mp = asm(pressure_mass, pb) / lam
        else:
            Mp = sp.csr_matrix((pb.N, pb.N))
        K = sp.bmat([[A, B.T], [B, -Mp]], format="csc")
    else:
        K = (A + asm(volumetric_part, ub, lam=lam)).tocsc()
    t1 = time.perf_counter()

    x = ub.doflocs
    D = mesh.p[0].max()
    H = -mesh.p[1].min()
    tol = 1e-12 * D
    top = ub.get_dofs(lambda p: np.abs(p[1]) < tol)
    s_r = np.concatenate([top.nodal["u^1"], top.facet["u^1"]])
    s_z = np.concatenate([top.nodal["u^2"], top.facet["u^2"]])
    order = np.argsort(x[0, s_z])
    s_r, s_z = s_r[np.argsort(x[0, s_r])], s_z[order]
    rho_all = x[0, s_z]
    keep = rho_all < D - tol
    s_r, s_z, rho = s_r[keep], s_z[keep], rho_all[keep]
    s_r = s_r[1:]  # axis: u_rho = 0

    fixed = np.zeros(K.shape[0], dtype=bool)
    comp = np.arange(ub.N) % 2  # skfem interleaves vector components
    fixed[: ub.N] |= (np.abs(x[0]) < tol) & (comp == 0)
    fixed[: ub.N] |= np.abs(x[0] - D) < tol
    fixed[: ub.N] |= np.abs(x[1] + H) < tol
    free = np.nonzero(~fixed)[0]
    pos = -np.ones(K.shape[0], dtype=int)
    pos[free] = np.arange(free.size)

    Kf = K[free][:, free].tocsc()
    lu = splu(Kf, permc_spec="COLAMD")
    t2 = time.perf_counter()

    surf = np.concatenate([s_r, s_z]) if radial else s_z
    sign = np.concatenate([np.ones(s_r.size), -np.ones(s_z.size)]) if radial else -np.ones(s_z.size)
    rows = pos[surf]
    if np.any(rows < 0):
        raise RuntimeError("a surface unknown is constrained")  # pragma: no cover
    P = np.zeros((free.size, rows.size))
    P[rows, np.arange(rows.size)] = sign
    X = lu.solve(P)
    C = sign[:, None] * X[rows, :]
    C = 0.5 * (C + C.T)
    t3 = time.perf_counter()
    if not radial:  # pad so that the layout is always [radial, normal]
        m = 2 * rho.size - 1
        Cfull = np.full((m, m), np.nan)
        iw = np.arange(rho.size - 1, m)
        Cfull[np.ix_(iw, iw)] = C
        C = Cfull
    timings = {"assembly_s": t1 - t0, "factorisation_s": t2 - t1, "condensation_s": t3 - t2}
    return SurfaceCompliance(rho=rho, C=C, n_dofs=int(free.size),
                             n_elements=int(mesh.nelements), mixed=mixed, timings=timings)
