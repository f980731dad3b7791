"""Reference solutions for adhesive spherical contact: JKR and the liquid-like limit.

Plain functions the adhesive FEM (:mod:`afmfit.fem.adhesion`) is tested against. SI units:
lengths in m, forces in N, moduli in Pa, surface tension in N/m, work of adhesion w in J/m^2
(short-range, on the contact area). Notation as in :mod:`afmfit.reference`.

References
----------
[JKR] K.L. Johnson, K. Kendall, A.D. Roberts, Proc. R. Soc. Lond. A 324 (1971) 301-313,
    adhesive contact of elastic spheres (paraboloid).
[Maugis] D. Maugis, Contact, Adhesion and Rupture of Elastic Solids (Springer 2000), ch. 5:
    JKR for the exact sphere (Sneddon's profile plus the flat-punch term).
[Hui] C.-Y. Hui, T. Liu, T. Salez, E. Raphael, A. Jagota, Proc. R. Soc. A 471 (2015)
    20140727, arXiv:1409.7360, adhesive contact with surface tension (the group omega).
[MD] D. Maugis, J. Colloid Interface Sci. 150 (1992) 243-269, the Dugdale cohesive zone
    (constant stress sigma0 over a separation h0 = w/sigma0) between the DMT and JKR limits;
    K.L. Johnson, J.A. Greenwood, J. Colloid Interface Sci. 192 (1997) 326-333 (the map).
[Tabor] D. Tabor, J. Colloid Interface Sci. 58 (1977) 2-13, mu = (r w^2/(E*^2 z0^3))^(1/3).
"""

from __future__ import annotations

import numpy as np

from .reference import sneddon_delta, sneddon_force_from_a

__all__ = [
    "jkr_force_from_a",
    "jkr_delta_from_a",
    "jkr_sphere_force_from_a",
    "jkr_sphere_delta_from_a",
    "jkr_pull_off_force",
    "jkr_pull_off_contact_radius",
    "jkr_sphere_pull_off",
    "liquid_adhesion_force_from_a",
    "liquid_pull_off_force",
    "hui_omega",
    "cap_area",
    "liquid_exact_adhesion_force_from_a",
    "maugis_parameter",
    "tabor_parameter",
    "maugis_dugdale_from_a",
    "maugis_dugdale_pull_off_force",
]


def _punch_term(a, E_star, w):
    """Force and depth of the adhesive flat punch at contact radius a: the JKR correction.

    The contact held at radius a is a flat punch of stiffness 2 E* a; the energy release rate
    of a force offset P is G = P^2/(8 pi E* a^3), so G = w gives ``P = sqrt(8 pi w E* a^3)``
    and the depth offset ``P/(2 E* a) = sqrt(2 pi w a/E*)``. [JKR], [Maugis]
    """
    a = np.asarray(a, dtype=float)
    return np.sqrt(8.0 * np.pi * w * E_star * a**3), np.sqrt(2.0 * np.pi * w * a / E_star)


def jkr_force_from_a(a, r, E_star, w):
    """JKR force [N] of a paraboloid of radius r [m] at contact radius a [m].

    ``F = 4 E* a^3/(3 r) - sqrt(8 pi w E* a^3)``; E_star [Pa], w work of adhesion [J/m^2].
    Both branches: a is the parameter (F(delta) is multivalued). w = 0 gives Hertz. [JKR]

    Parameters
    ----------
    a : array_like
        Contact radius [m].
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].

    Returns
    -------
    ndarray
        Force [N] (negative where adhesion pulls).
    """
    a = np.asarray(a, dtype=float)
    return 4.0 * E_star * a**3 / (3.0 * r) - _punch_term(a, E_star, w)[0]


def jkr_delta_from_a(a, r, E_star, w):
    """JKR indentation depth [m] of a paraboloid at contact radius a [m].

    ``delta = a^2/r - sqrt(2 pi w a/E*)`` (negative: the tip is above the undeformed
    surface). [JKR]

    Parameters
    ----------
    a : array_like
        Contact radius [m].
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].

    Returns
    -------
    ndarray
        Depth [m].
    """
    a = np.asarray(a, dtype=float)
    return a * a / r - _punch_term(a, E_star, w)[1]


def jkr_sphere_force_from_a(a, r, E_star, w):
    """JKR force [N] of the exact sphere at contact radius a [m], 0 <= a < r.

    ``F = E* [(a^2 + r^2)/2 ln((r+a)/(r-a)) - a r] - sqrt(8 pi w E* a^3)``: Sneddon's
    non-adhesive sphere plus the same flat-punch term as the paraboloid (linear elasticity,
    the punch stiffness 2 E* a does not depend on the indenter's shape). [Maugis] ch. 5

    Parameters
    ----------
    a : array_like
        Contact radius [m], 0 <= a < r.
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].

    Returns
    -------
    ndarray
        Force [N].
    """
    return sneddon_force_from_a(a, r, E_star) - _punch_term(a, E_star, w)[0]


def jkr_sphere_delta_from_a(a, r, E_star, w):
    """JKR depth [m] of the exact sphere: ``(a/2) ln((r+a)/(r-a)) - sqrt(2 pi w a/E*)``.

    [Maugis] ch. 5

    Parameters
    ----------
    a : array_like
        Contact radius [m], 0 <= a < r.
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].

    Returns
    -------
    ndarray
        Depth [m].
    """
    return sneddon_delta(a, r) - _punch_term(a, E_star, w)[1]


def jkr_pull_off_force(r, w, control="force"):
    """JKR pull-off force [N] of a paraboloid (negative: tensile).

    control='force': the minimum of F(a), ``-(3/2) pi w r``; control='displacement': the
    force at the fixed-grip instability d delta/da = 0, ``-(5/6) pi w r``. Independent of
    E*. [JKR]

    Parameters
    ----------
    r : float
        Tip radius [m].
    w : float
        Work of adhesion [J/m^2].
    control : {"force", "displacement"}
        What the instrument holds at pull-off.

    Returns
    -------
    float
        Pull-off force [N] (negative).

    Raises
    ------
    ValueError
        For another `control`.
    """
    if control == "force":
        return -1.5 * np.pi * w * r
    if control == "displacement":
        return -5.0 / 6.0 * np.pi * w * r
    raise ValueError("control must be 'force' or 'displacement'")


def jkr_pull_off_contact_radius(r, E_star, w, control="force"):
    """Contact radius [m] at the JKR pull-off of a paraboloid.

    dF/da = 0: ``a^3 = 9 pi w r^2/(8 E*)`` (force control); d delta/da = 0:
    ``a^3 = pi w r^2/(8 E*)`` (displacement control, 9^(-1/3) times smaller). [JKR]

    Parameters
    ----------
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].
    control : {"force", "displacement"}
        What the instrument holds at pull-off.

    Returns
    -------
    float
        Contact radius [m].

    Raises
    ------
    ValueError
        For another `control`.
    """
    c = {"force": 9.0, "displacement": 1.0}.get(control)
    if c is None:
        raise ValueError("control must be 'force' or 'displacement'")
    return np.cbrt(c * np.pi * w * r * r / (8.0 * E_star))


def jkr_sphere_pull_off(r, E_star, w, control="force"):
    """(pull-off force [N], contact radius [m]) of the JKR exact sphere.

    The minimum of :func:`jkr_sphere_force_from_a` (force control) or of
    :func:`jkr_sphere_delta_from_a` (displacement control, force returned at that a), found
    by bounded minimisation in a from the paraboloid's a (tends to it as a/r -> 0). [Maugis]

    Parameters
    ----------
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].
    control : {"force", "displacement"}
        What the instrument holds at pull-off.

    Returns
    -------
    force : float
        Pull-off force [N] (negative).
    a : float
        Contact radius there [m].

    Raises
    ------
    ValueError
        For another `control`.
    """
    from scipy import optimize

    a0 = float(jkr_pull_off_contact_radius(r, E_star, w, control))
    f = jkr_sphere_force_from_a if control == "force" else jkr_sphere_delta_from_a
    hi = min(4.0 * a0, 0.999 * r)
    res = optimize.minimize_scalar(lambda x: float(f(x * a0, r, E_star, w) / (w * r)),
                                   bounds=(0.05, hi / a0), method="bounded",
                                   options={"xatol": 1e-12})
    a = res.x * a0
    return float(jkr_sphere_force_from_a(a, r, E_star, w)), float(a)


def liquid_adhesion_force_from_a(a, r, t, w, sphere=False):
    """Tension-dominated (liquid-like) adhesive force [N] at contact radius a [m].

    ``F = 2 pi t a (a/r - sqrt(2 w/t))``, t the surface tension [N/m]: a membrane tied to
    the tip inside a, whose slope drops by sqrt(2 w/t) across the contact line (Young-Dupre,
    linearised: G = t (slope jump)^2/2 = w), for a << t/E* (the bulk's share negligible).
    sphere=True: the exact sphere's slope a/sqrt(r^2 - a^2) in place of a/r (still linearised
    tension). Pull-off :func:`liquid_pull_off_force`. [Hui] (their omega -> inf limit)

    Parameters
    ----------
    a : array_like
        Contact radius [m], < r.
    r : float
        Tip radius [m].
    t : float
        Surface tension [N/m], > 0.
    w : float
        Work of adhesion [J/m^2].
    sphere : bool
        The exact sphere's slope instead of the paraboloid's.

    Returns
    -------
    ndarray
        Force [N].
    """
    a = np.asarray(a, dtype=float)
    slope = a / np.sqrt(r * r - a * a) if sphere else a / r
    return 2.0 * np.pi * t * a * (slope - np.sqrt(2.0 * w / t))


def liquid_pull_off_force(r, w):
    """Pull-off force [N] of the liquid-like limit, ``-pi w r`` (at a = r sqrt(w/(2 t))). [Hui]

    Parameters
    ----------
    r : float
        Tip radius [m].
    w : float
        Work of adhesion [J/m^2].

    Returns
    -------
    float
        Pull-off force [N] (negative).
    """
    return -np.pi * w * r


def hui_omega(t, mu, r, w):
    """Hui et al.'s elastocapillary group ``omega = t (mu r)^(-2/3) (9 pi w/4)^(-1/3)`` [-].

    t surface tension [N/m], mu shear modulus [Pa] (incompressible: mu = E*/4), r [m],
    w [J/m^2]. omega -> 0: JKR (pull-off 1.5 pi w r); omega -> inf: liquid-like
    (pi w r). [Hui]

    Parameters
    ----------
    t : float
        Surface tension [N/m].
    mu : float
        Shear modulus [Pa].
    r : float
        Tip radius [m].
    w : float
        Work of adhesion [J/m^2].

    Returns
    -------
    float
        omega (dimensionless).
    """
    return t * (mu * r) ** (-2.0 / 3.0) * (9.0 * np.pi * w / 4.0) ** (-1.0 / 3.0)


def cap_area(a, r):
    """True contact area [m^2] of a sphere of radius r [m] at contact radius a [m].

    The spherical cap ``2 pi r^2 (1 - sqrt(1 - a^2/r^2))`` (written without cancellation);
    pi a^2 (1 + a^2/(4 r^2) + ...) for a << r. The exact-area adhesive mode releases w on it.

    Parameters
    ----------
    a : array_like
        Contact radius [m], 0 <= a <= r.
    r : float
        Tip radius [m].

    Returns
    -------
    ndarray
        Area [m^2].
    """
    a = np.asarray(a, dtype=float)
    return 2.0 * np.pi * a * a / (1.0 + np.sqrt(1.0 - (a / r) ** 2))


def liquid_exact_adhesion_force_from_a(a, r, t, w):
    """Tension-dominated adhesive force [N] with the exact surface area, at contact radius a.

    ``F = 2 pi t a sin(arcsin(a/r) - theta)``, ``cos theta = 1 - w/t``: a membrane of tension
    t tied to the sphere inside a leaves it at the angle theta below the sphere's tangent
    (Young-Dupre for a membrane, t (1 - cos theta) = w, the energy release of the contact
    line when t acts on the whole surface, contact included, and w on the cap), and the
    vertical force is the tension's component at the contact line. Its minimum over a is
    exactly ``-pi w r``, at ``a = r sin(theta/2) = r sqrt(w/(2 t))``, the same pull-off and
    radius as the linearised limit :func:`liquid_adhesion_force_from_a`; F(a) differs at
    order w/t. For a << t/E* (the bulk's share negligible) and w <= 2 t (beyond it the
    membrane wraps the sphere).

    Parameters
    ----------
    a : array_like
        Contact radius [m], < r.
    r : float
        Tip radius [m].
    t : float
        Surface tension [N/m], > 0.
    w : float
        Work of adhesion [J/m^2], 0 <= w <= 2 t.

    Returns
    -------
    ndarray
        Force [N].

    Raises
    ------
    ValueError
        For w > 2 t.
    """
    if not (0.0 <= w <= 2.0 * t):
        raise ValueError("the exact liquid-like limit needs 0 <= w <= 2 t")
    a = np.asarray(a, dtype=float)
    theta = np.arccos(1.0 - w / t)
    return 2.0 * np.pi * t * a * np.sin(np.arcsin(a / r) - theta)


def maugis_parameter(r, E_star, w, sigma0):
    """Maugis' transition parameter ``lambda = 2 sigma0 (r/(pi w K^2))^(1/3)``, K = 4 E*/3.

    sigma0 [Pa]: the Dugdale stress (constant adhesive stress up to the separation
    h0 = w/sigma0). lambda -> 0: DMT (pull-off 2 pi w r); lambda -> inf: JKR (1.5 pi w r).
    With sigma0 the Lennard-Jones maximum (h0 = 0.97 z0), lambda = 1.16 mu (Tabor). [MD]

    Parameters
    ----------
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].
    sigma0 : float
        Dugdale stress [Pa].

    Returns
    -------
    float
        lambda (dimensionless).
    """
    K = 4.0 * E_star / 3.0
    return 2.0 * sigma0 * np.cbrt(r / (np.pi * w * K * K))


def tabor_parameter(r, E_star, w, z0):
    """Tabor's parameter ``mu = (r w^2/(E*^2 z0^3))^(1/3)`` [-], z0 the equilibrium spacing
    [m]: the elastic neck height over the range of the surface forces. [Tabor]

    Parameters
    ----------
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].
    z0 : float
        Range of the surface forces (equilibrium spacing) [m].

    Returns
    -------
    float
        mu (dimensionless).
    """
    return np.cbrt(r * w * w / (E_star * E_star * z0**3))


def _md_m(A, lam):
    """m = c/a (c the outer radius of the cohesive zone) of Maugis' equation at A, lambda."""
    from scipy.optimize import brentq

    def lhs(u):   # u = sqrt(m^2 - 1)
        at = np.arctan(u)
        return (0.5 * lam * A * A * (u + (u * u - 1.0) * at)
                + 4.0 * lam * lam * A / 3.0 * (u * at - np.sqrt(1.0 + u * u) + 1.0) - 1.0)

    hi = 1.0
    while lhs(hi) < 0:
        hi *= 4.0
    u = brentq(lhs, 0.0, hi, xtol=1e-15, rtol=1e-14)
    return np.sqrt(1.0 + u * u), u


def maugis_dugdale_from_a(a, r, E_star, w, sigma0):
    """(force [N], depth [m]) of the Maugis-Dugdale sphere at contact radius a [m], t = 0.

    In Maugis' units (K = 4 E*/3, A = a (K/(pi w r^2))^(1/3), P = F/(pi w r),
    D = delta (K^2/(pi^2 w^2 r))^(1/3), m = c/a, u = sqrt(m^2 - 1)):
    lambda A^2/2 [u + (m^2 - 2) arctan u] + 4 lambda^2 A/3 [u arctan u - m + 1] = 1,
    P = A^3 - lambda A^2 [u + m^2 arctan u], D = A^2 - 4 lambda A u/3. Paraboloid, both
    branches (a the parameter). [MD]

    Parameters
    ----------
    a : array_like
        Contact radius [m], > 0.
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].
    sigma0 : float
        Dugdale stress [Pa].

    Returns
    -------
    force, delta : ndarray
        Force [N] and depth [m].
    """
    lam = maugis_parameter(r, E_star, w, sigma0)
    K = 4.0 * E_star / 3.0
    A = np.atleast_1d(np.asarray(a, dtype=float)) * np.cbrt(K / (np.pi * w * r * r))
    P = np.empty_like(A)
    D = np.empty_like(A)
    for i, x in enumerate(A):
        m, u = _md_m(x, lam)
        P[i] = x**3 - lam * x * x * (u + m * m * np.arctan(u))
        D[i] = x * x - 4.0 * lam * x * u / 3.0
    F = P * np.pi * w * r
    delta = D / np.cbrt(K * K / (np.pi**2 * w * w * r))
    shape = np.shape(a)
    return F.reshape(shape), delta.reshape(shape)


def maugis_dugdale_pull_off_force(r, E_star, w, sigma0):
    """Force-control pull-off [N] of the Maugis-Dugdale sphere (the minimum of F(a)).

    From -2 pi w r (DMT, lambda -> 0) to -1.5 pi w r (JKR, lambda -> inf). [MD]

    Parameters
    ----------
    r : float
        Tip radius [m].
    E_star : float
        Reduced modulus [Pa].
    w : float
        Work of adhesion [J/m^2].
    sigma0 : float
        Dugdale stress [Pa].

    Returns
    -------
    float
        Pull-off force [N] (negative).
    """
    from scipy.optimize import minimize_scalar

    scale = np.cbrt(np.pi * w * r * r / (4.0 * E_star / 3.0))     # a per unit of A
    A = np.geomspace(1e-3, 3.0, 300)
    F = maugis_dugdale_from_a(A * scale, r, E_star, w, sigma0)[0]
    i = int(np.argmin(F))
    lo, hi = A[max(i - 1, 0)], A[min(i + 1, A.size - 1)]
    res = minimize_scalar(lambda x: float(maugis_dugdale_from_a(x * scale, r, E_star, w,
                                                                sigma0)[0]),
                          bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
    return float(min(res.fun, F[i]))
