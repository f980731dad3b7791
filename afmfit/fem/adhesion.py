"""Adhesive (JKR-type) frictionless contact with linearised surface tension.

Dimensionless as the rest of afmfit.fem: lengths in r, forces in E* r^2, tau = t/(r E*), and
the work of adhesion as w = w_SI/(E* r). Holding the contact radius a fixed makes the problem
linear in delta, F = K(a) delta - b(a); the Griffith condition then gives both branches in
closed form, delta(a) = delta_1(a) - sqrt(4 pi a w / K'(a)). Derivation, the discrete contact
radius, smoothing and validity: docs/method/solver-and-table.md ("Adhesive contact").
Frictionless, linearised tension (w << t) only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla


@dataclass
class ContactSets:
    """K, b, c of the nested node sets S_k = {0..k-1} of one tau (dimensionless).

    Only the sets whose outermost node is an element vertex are kept.

    a: radius of each set (punch-equivalent, see the module docstring); K, b, c: F = K delta -
    b and U = K delta^2/2 - b delta + c with the set tied to the sphere; rho_edge: radius of
    the outermost tied node; tau: surface stiffness t/(r E*).
    """

    a: np.ndarray
    K: np.ndarray
    b: np.ndarray
    c: np.ndarray
    rho_edge: np.ndarray
    tau: float


def _cumulative(G: np.ndarray, g: np.ndarray):
    Lc = np.linalg.cholesky(G)
    y = sla.solve_triangular(Lc, np.ones(g.size), lower=True)
    z = sla.solve_triangular(Lc, g, lower=True)
    return np.cumsum(y * y), np.cumsum(y * z), 0.5 * np.cumsum(z * z)


def contact_sets(model, tau: float, a_max: float = 0.5) -> ContactSets:
    """The nested node sets of `model` (an IndentationModel) up to rho = a_max (units of r).

    Frictionless only. Costs one Cholesky factorisation of the leading block of the tension
    compliance (and one of C at tau = 0 for the radii).
    """
    if model.settings.contact != "frictionless":
        raise ValueError("the adhesive model is frictionless only (bonded contact is "
                         "history-dependent and not implemented)")
    if not (0.0 < a_max < 1.0):
        raise ValueError("a_max must be in (0, 1) (units of r)")
    rho = model.surface.rho
    N = int(np.searchsorted(rho, a_max, side="right"))
    g = model.settings.tip.unit_gap(rho[:N])
    K0, _, _ = _cumulative(model.surface.C_ww[:N, :N], g)
    if tau == 0.0:
        K, b, c = _cumulative(model.surface.C_ww[:N, :N], g)
    else:
        K, b, c = _cumulative(model._tension_compliance(tau)[:N, :N], g)
    # sets ending at an element vertex only (even node index): a set ending at a P2 mid-side
    # node ties half an element, and its b alternates by ~3e-4 against the vertex sets
    v = np.arange(0, N, 2)
    theta = K0[v] / K[v]           # elastic share of the stiffness: 1 at tau = 0, -> 0 (membrane)
    a = rho[v] ** (1.0 - theta) * (0.5 * K0[v]) ** theta
    return ContactSets(a=a, K=K[v], b=b[v], c=c[v], rho_edge=rho[v].copy(), tau=float(tau))


class AdhesiveContact:
    """Adhesive curve functions of one mesh and one tau, parameterised by the contact radius.

    Build with `AdhesiveContact.from_model(model, tau)`. All in units of r, E* r^2, and w in
    E* r. Valid for a in [a_min, a_max] (`a_range`): below a_min the contact spans too few
    nodes (default 10 h_min: 2 or more elements at the mesh's finest size).
    """

    def __init__(self, sets: ContactSets, a_min: float, knot_stride: int = 3):
        from scipy.interpolate import make_lsq_spline

        keep = sets.a >= a_min
        n = int(keep.sum())
        if n < 4 * knot_stride:
            raise ValueError(f"fewer than {4 * knot_stride} node sets between a_min and a_max: "
                             "refine the mesh")
        self.sets = sets
        self.tau = sets.tau
        self.a_nodes = sets.a[keep]
        # The parameter is x = log K: K and b of a set are exact, so delta_1 = db/dK and
        # F_1 = K delta_1 - b need no radius at all; only the area A(K) = pi a(K)^2 of the
        # adhesive term does. Least-squares cubic splines (a knot every `knot_stride` sets for
        # b and c, every `stride_a` sets for a) average the mesh-pattern jitter of the set
        # radii (period ~3 sets), which an interpolating spline would pass on to K' and move
        # the flat minimum of delta(a) (the displacement-control jump); at tau = 0, a = K/2
        # is reproduced exactly.
        x = np.log(sets.K[keep])
        stride_a = max(knot_stride, min(8, n // 5))

        def fit(y, stride):
            t = np.r_[[x[0]] * 4, x[stride:-stride:stride], [x[-1]] * 4]
            return make_lsq_spline(x, np.log(y[keep]), t, k=3)

        self._la = fit(sets.a, stride_a)
        self._lb, self._lc = fit(sets.b, knot_stride), fit(sets.c, knot_stride)
        self._xg = np.linspace(x[0], x[-1], 4001)
        self._lag = self._la(self._xg)
        if not np.all(np.diff(self._lag) > 0):
            raise ValueError("the contact radius is not monotone in the stiffness: refine "
                             "the mesh")  # pragma: no cover
        self.a_range = (float(np.exp(self._lag[0])), float(np.exp(self._lag[-1])))

    @classmethod
    def from_model(cls, model, tau: float, a_max: float = 0.5, a_min: float | None = None,
                   knot_stride: int = 3):
        """From an IndentationModel (frictionless; its mesh and nu) at tau = t/(r E*)."""
        if a_min is None:
            a_min = 10.0 * model.settings.h_min
        return cls(contact_sets(model, tau, a_max), a_min, knot_stride)

    def _check(self, a):
        return check_radius(a, self.a_range)

    def _x(self, a):
        """log K at contact radius a: the inverse of the monotone spline log a(log K)."""
        la = np.log(self._check(a))
        x = np.interp(la, self._lag, self._xg)
        for _ in range(2):  # Newton polish of the interpolated inverse
            x = x - (self._la(x) - la) / self._la(x, 1)
        return x

    def K(self, a):
        """Stiffness dF/ddelta of the contact held at radius a [E* r]."""
        return np.exp(self._x(a))

    def dK(self, a):
        """dK/da [E*]."""
        x = self._x(a)
        return np.exp(x) / (np.asarray(a, dtype=float) * self._la(x, 1))

    def b(self, a):
        return np.exp(self._lb(self._x(a)))

    def db(self, a):
        x = self._x(a)
        return np.exp(self._lb(x)) * self._lb(x, 1) / (np.asarray(a, dtype=float)
                                                       * self._la(x, 1))

    def c(self, a):
        return np.exp(self._lc(self._x(a)))

    def delta1(self, a):
        """Depth at which a is the natural (non-adhesive) contact radius: b'/K' [r]."""
        return self.db(a) / self.dK(a)

    def force1(self, a):
        """Non-adhesive force at contact radius a: K delta_1 - b [E* r^2]."""
        return self.K(a) * self.delta1(a) - self.b(a)

    def curve(self, a, w: float):
        """(delta, F) on the adhesive equilibrium G(a, delta) = w, both branches (a the parameter).

        delta = delta_1 - sqrt(4 pi a w/K'), F = K delta - b; w = w_SI/(E* r) >= 0.
        """
        if not np.isfinite(w) or w < 0:
            raise ValueError("the work of adhesion w must be finite and >= 0")
        a = self._check(a)
        d = self.delta1(a) - np.sqrt(4.0 * np.pi * a * w / self.dK(a))
        return d, self.K(a) * d - self.b(a)

    def force(self, a, delta):
        """Force of the contact held at radius a and depth delta: K delta - b."""
        return self.K(a) * np.asarray(delta, dtype=float) - self.b(a)

    def energy(self, a, delta):
        """Stored energy U(a, delta) = K delta^2/2 - b delta + c (elastic + tension) [E* r^3]."""
        d = np.asarray(delta, dtype=float)
        return 0.5 * self.K(a) * d * d - self.b(a) * d + self.c(a)

    def release_rate(self, a, delta):
        """Energy release rate G = (1/(2 pi a)) dU/da|delta = K' s^2/(4 pi a) [E* r].

        s = delta - delta_1(a).
        """
        a = self._check(a)
        s = np.asarray(delta, dtype=float) - self.delta1(a)
        return self.dK(a) * s * s / (4.0 * np.pi * a)

    def pull_off(self, w: float, control: str = "force", k: float | None = None):
        """(force, depth, contact radius) at the pull-off (dimensionless).

        control='force': the minimum of F(a); 'displacement': the fixed-grip instability, the
        minimum of delta(a), and the force there; 'spring': a cantilever of stiffness k
        (units E* r) driven at its base Z = delta + F/k jumps off at the minimum of Z(a),
        where dF/da + k d delta/da = 0 (k -> inf: displacement, k -> 0: force control).
        Raises ValueError when the extremum is at an end of the resolved range (refine the
        mesh or change a_max).
        """
        return branch_pull_off(lambda a: self.curve(a, w), self.a_range, control, k)

    def discrete_curve(self, w: float):
        """Griffith condition on the node sets themselves: (a, delta, F_k, F_k+1).

        Between sets k and k+1 (A_k = pi a_k^2), U_{k+1} - U_k = dK (delta - delta*)^2/2 = w dA
        at delta = delta* - sqrt(2 w dA/dK); a is the mid radius, F_k and F_k+1 the forces of
        the two sets there (their mean is the discrete curve's force). Within `a_range`.
        """
        s = self.sets
        k = np.nonzero((s.a[:-1] >= self.a_range[0]) & (s.a[1:] <= self.a_range[1]))[0]
        dK = s.K[k + 1] - s.K[k]
        d_star = (s.b[k + 1] - s.b[k]) / dK
        dA = np.pi * (s.a[k + 1] ** 2 - s.a[k] ** 2)
        d = d_star - np.sqrt(2.0 * w * dA / dK)
        return (0.5 * (s.a[k] + s.a[k + 1]), d, s.K[k] * d - s.b[k],
                s.K[k + 1] * d - s.b[k + 1])


def check_radius(a, a_range) -> np.ndarray:
    """Contact radii `a` [r] as an array; ValueError outside the resolved `a_range`."""
    a = np.asarray(a, dtype=float)
    lo, hi = a_range
    if np.any((a < lo * (1 - 1e-12)) | (a > hi * (1 + 1e-12))):
        raise ValueError(f"contact radius outside the resolved range [{lo:.3g}, {hi:.3g}] r")
    return a


def branch_pull_off(curve, a_range, control: str = "force", k: float | None = None):
    """(force, depth, contact radius) at the pull-off of an adhesive `curve` (dimensionless).

    Parameters
    ----------
    curve : callable
        a -> (delta, F) at contact radii a [r], both branches.
    a_range : (float, float)
        The resolved contact radii [r].
    control : {"force", "displacement", "spring"}
        The minimum of F(a), of delta(a), or of the cantilever base Z = delta + F/k.
    k : float, optional
        Cantilever stiffness [E* r], for ``control="spring"``.

    Raises
    ------
    ValueError
        A bad `control` or `k`, or the extremum at an end of `a_range` (refine the mesh or
        change a_max).
    """
    from scipy.optimize import minimize_scalar

    if control not in ("force", "displacement", "spring"):
        raise ValueError("control must be 'force', 'displacement' or 'spring'")
    if control == "spring" and not (k is not None and np.isfinite(k) and k > 0):
        raise ValueError("control='spring' needs a cantilever stiffness k > 0")

    def objective(a):
        d, F = curve(a)
        return F if control == "force" else d if control == "displacement" else d + F / k

    grid = np.geomspace(*a_range, 400)
    i = int(np.argmin(objective(grid)))
    if i == 0 or i == grid.size - 1:
        raise ValueError(f"the {control}-control pull-off is outside the resolved contact "
                         f"radii [{a_range[0]:.3g}, {a_range[1]:.3g}] r")
    lo, hi = np.log(grid[i - 1]), np.log(grid[i + 1])
    res = minimize_scalar(lambda x: float(objective(np.exp(x))), bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-10})
    a = float(np.exp(res.x))
    d, F = curve(a)
    return float(F), float(d), a
