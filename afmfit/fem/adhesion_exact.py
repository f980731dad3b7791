"""Adhesive (JKR-type) frictionless contact with the exact surface area.

Dimensionless as afmfit.fem: lengths in r, forces in E* r^2, tau = t/(r E*), w = w_SI/(E* r).
Pi = U_el + tau (A - A0) - w A_c - F delta, with A the true (graph) area of the whole top
surface, contact included, and A_c the true contact area, the spherical cap
2 pi (1 - sqrt(1 - a^2)) (the projected disc pi a^2 in the linearised mode).

At fixed contact radius (the nested vertex node sets of afmfit.fem.adhesion tied to the sphere,
tensile forces allowed) the exact-area problem is solved by Newton (the active set of
afmfit.fem.exact_area held fixed), giving U_k(delta) and F_k(delta) = dU_k/ddelta exactly (the
sum of the tied-node forces). The Griffith condition is applied to adjacent sets:
U_{k+1}(delta) - U_k(delta) = w (A_c,k+1 - A_c,k), solved for delta by Newton (its derivative
is F_{k+1} - F_k), with the set radii of the linearised mode (the same smoothed a(K)). The same
condition on the linearised energies of the same sets (closed form) gives the linearised
discrete curve; the exact-area curve is the smooth linearised curve of
afmfit.fem.adhesion.AdhesiveContact plus the difference of the two discrete curves, so that the
mesh-pattern jitter of the discrete sets cancels and w/t -> 0 returns the linearised mode.
Derivation and validity: docs/method/solver-and-table.md ("Adhesive contact", exact area).
"""

from __future__ import annotations

import numpy as np

from .adhesion import AdhesiveContact, branch_pull_off, check_radius
from .exact_area import ExactAreaNewton
from .surface import _DN, _N, _WQ, element_nodes


class NoStateError(ValueError):
    """No state of a node set at this depth (a remainder cannot be evaluated there)."""


def cap_area(a):
    """True contact area of the unit sphere at contact radius a: 2 pi (1 - sqrt(1 - a^2))."""
    a = np.asarray(a, dtype=float)
    return 2.0 * np.pi * a * a / (1.0 + np.sqrt(1.0 - a * a))


class TiedSetNewton(ExactAreaNewton):
    """Exact-area Newton (frictionless) with the set of tied nodes held fixed.

    Contact forces of any sign. The surface area, its gradient and its Hessian are those of
    :func:`afmfit.fem.surface.graph_area`, with the element geometry computed once and the
    Hessian kept dense and banded (a P2 node couples to its neighbours two nodes away at most),
    so that the Jacobian's tau G (H - L) costs 5 n^2, not n^3.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        if self.bonded:
            raise ValueError("the tied-set solver is frictionless only")
        r = np.append(self.rho, self.D)
        self._nodes = nodes = element_nodes(r.size)
        x = r[nodes]
        self._jac = x @ _DN
        self._wgt = 2 * np.pi * (x @ _N) * _WQ * self._jac
        self._ia = np.broadcast_to(nodes[:, :, None], (nodes.shape[0], 3, 3)).ravel()
        self._ib = np.broadcast_to(nodes[:, None, :], (nodes.shape[0], 3, 3)).ravel()
        self._band = [(np.arange(max(0, -d), self.n - max(0, d)), d) for d in range(-2, 3)]

    def tie(self, k: int) -> None:
        """Tie nodes 0..k-1 to the sphere."""
        self.active[:] = False
        self.active[:k] = True
        self.lam[k:] = 0.0

    def update_active_set(self, delta, visited) -> bool:
        return False

    def area(self, w: np.ndarray, hessian: bool):
        """(A - A0, gradient, dense Hessian or None) of the graph z = -w, as graph_area."""
        ww = np.append(w, 0.0)
        slope = (ww[self._nodes] @ _DN) / self._jac
        q = np.sqrt(1.0 + slope * slope)
        wgt = self._wgt
        excess = float(np.sum(wgt * slope * slope / (q + 1.0)))
        ge = np.einsum("aq,eq->ea", _DN, wgt * slope / q / self._jac)
        g = np.bincount(self._nodes.ravel(), ge.ravel(), minlength=ww.size)[:-1]
        if not hessian:
            return excess, g, None
        he = np.einsum("aq,bq,eq->eab", _DN, _DN, wgt / q**3 / self._jac**2)
        H = np.zeros((ww.size, ww.size))
        np.add.at(H, (self._ia, self._ib), he.ravel())
        return excess, g, H[:-1, :-1]

    def assemble(self, u, lam, mu, delta, jac):
        tau, L, G = self.tau, self.L, self.G
        exc, gA, H = self.area(u, jac)
        a_idx = np.nonzero(self.active)[0]
        f = np.zeros(self.n)
        f[a_idx] = lam[a_idx]
        r1 = u - G @ (f - tau * (gA - L @ u))
        res = np.concatenate([r1, u[a_idx] - (delta - self.g[a_idx])])
        st = a_idx[:0]
        if not jac:
            return res, a_idx, st
        M = H - L
        GM = np.zeros((self.n, self.n))
        for i, d in self._band:
            GM[:, i + d] += G[:, i] * M[i, i + d]
        m, k = self.n, a_idx.size
        J = np.zeros((m + k, m + k))
        J[:m, :m] = tau * GM
        J[np.arange(m), np.arange(m)] += 1.0
        J[:m, m:] = -G[:, a_idx]
        J[m + np.arange(k), a_idx] = 1.0
        return res, a_idx, st, J

    def _done(self, changed: bool, r_t: float, r0: float, step: float) -> bool:
        # as ExactAreaNewton._done: the residual against the displacements, or stagnation at
        # the round-off floor of C (f - tau grad A) with the line search stuck
        u, tau = self.u, self.tau
        umax = max(1e-300, np.abs(u).max())
        floor = 1e-13 * self.c_max * (np.abs(self.lam).sum() + tau * np.abs(
            self.area(u, False)[1] - self.L @ u).sum())
        tol = self.tol
        return not changed and (r_t < tol * umax + floor
                                or (step < 1e-3 and r0 < 1e3 * (tol * umax + floor)))

    def outputs(self) -> tuple[float, float]:
        """(force, stored energy U = U_el + tau (A - A0)) of the current state."""
        exc, gA, _ = self.area(self.u, False)
        f_el = self.lam - self.tau * gA
        return float(self.lam.sum()), float(0.5 * f_el @ self.u + self.tau * exc)


class ExactAdhesiveContact:
    """Adhesive curve of one mesh, one tau and one w with the exact surface area.

    Build with `ExactAdhesiveContact.from_model(model, tau, w)`. Units of r, E* r^2, w in E* r.
    The curve is known at the mid-radii of adjacent node sets in [a_min, a_max] (`a_pairs`);
    `curve` adds the difference to the linearised mode, interpolated (cubic in log a), to the
    linearised mode's smooth curve.

    Parameters
    ----------
    lin : AdhesiveContact
        The linearised mode of the mesh and tau (its node sets and smoothed radii are used).
    model : IndentationModel
        The frictionless model `lin` was built from.
    w : float
        Work of adhesion w_SI/(E* r), > 0.
    tol, max_iter : float, int
        Newton tolerance and iterations of each fixed-set solve.

    Attributes
    ----------
    lin : AdhesiveContact
        The linearised mode on the same mesh and tau.
    a_pairs, delta_pairs, force_pairs, energy_pairs : ndarray
        The exact-area discrete curve (contact radius, depth, force, stored energy U) at the
        set pairs.
    lin_delta_pairs, lin_force_pairs : ndarray
        The linearised mode's curve at the same radii.
    notes : list of str
        Fixed-set or Griffith iterations that did not converge.
    newton_iterations : int
        Newton iterations spent (all fixed-set solves).
    max_slope : float
        Largest |dw/drho| of the surface over the solved states.
    penetration : float
        Largest penetration of a free node into the sphere (units of r; 0: none).
    """

    def __init__(self, lin: AdhesiveContact, model, w: float, tol: float = 1e-11,
                 max_iter: int = 60):
        if not (np.isfinite(w) and w > 0):
            raise ValueError("the work of adhesion w must be finite and > 0")
        self.lin, self.w, self.tau = lin, float(w), lin.tau
        s = lin.sets
        keep = np.nonzero(s.a >= lin.a_nodes[0])[0]
        # vertex set j ties nodes 0..2j (contact_sets keeps every second node set)
        self.n_tied = 2 * keep + 1
        self.K, self.b, self.c = s.K[keep], s.b[keep], s.c[keep]
        self.a_sets = np.exp(lin._la(np.log(self.K)))        # the smoothed set radii
        self.newton = TiedSetNewton(model.surface, lin.tau, model.settings.D, model.L,
                                    bonded=False, tol=tol, max_iter=max_iter,
                                    tip=model.settings.tip)
        self._state: dict[int, list] = {}     # tied count -> last two (delta, u, lam)
        self.max_slope = 0.0
        self.penetration = 0.0
        self.notes: list[str] = []
        self._solve_pairs()
        self.newton_iterations = self.newton.iterations
        self._interpolants()

    @classmethod
    def from_model(cls, model, tau: float, w: float, a_max: float = 0.5,
                   a_min: float | None = None, knot_stride: int = 3):
        """From an IndentationModel (frictionless) at tau = t/(r E*) and w = w_SI/(E* r)."""
        return cls(AdhesiveContact.from_model(model, tau, a_max, a_min, knot_stride), model, w)

    # ------------------------------------------------------------------ fixed-set solves
    def solve_set(self, j: int, delta: float) -> tuple[float, float]:
        """(U, F) of vertex set j held at depth delta: energy [E* r^3] and force [E* r^2]."""
        nt = self.newton
        k = int(self.n_tied[j])
        hist = self._state.get(k)
        if hist is not None and len(hist) == 2 and hist[1][0] != hist[0][0]:
            # secant predictor in delta from this set's last two states
            (d0, u0, l0), (d1, u1, l1) = hist
            q = (delta - d1) / (d1 - d0)
            nt.u, nt.lam = u1 + q * (u1 - u0), l1 + q * (l1 - l0)
        elif hist is not None:
            nt.u, nt.lam = hist[-1][1].copy(), hist[-1][2].copy()
        elif self._state:   # the nearest solved set at its last depth, the new nodes' forces 0
            near = min(self._state, key=lambda q: abs(q - k))
            nt.u, nt.lam = self._state[near][-1][1].copy(), self._state[near][-1][2].copy()
        else:
            nt.u = np.zeros(nt.m)
            nt.lam = np.zeros(nt.n)
        nt.tie(k)
        if not nt.solve_at(delta):
            msg = f"exact-area Newton did not converge at a = {self.a_sets[j]:.3g} r"
            if msg not in self.notes:
                self.notes.append(msg)
        self._state[k] = ((hist or [])[-1:] + [(delta, nt.u.copy(), nt.lam.copy())])
        F, U = nt.outputs()
        wv = nt.u[nt.iw]
        slope = np.abs(np.diff(np.append(wv, 0.0)) / np.diff(np.append(nt.rho, nt.D)))
        self.max_slope = max(self.max_slope, float(slope.max()))
        free = np.arange(k, nt.n)
        free = free[np.isfinite(nt.g[free])]
        if free.size:
            self.penetration = max(self.penetration,
                                   float(-(wv[free] + nt.g[free] - delta).min()))
        return U, F

    def area_rate(self, a):
        """dA_c/da of the area w is released on: the cap, 2 pi a/sqrt(1 - a^2)."""
        return 2.0 * np.pi * a / np.sqrt(1.0 - a * a)

    def start_depth(self, am):
        """Starting depths of the pair iterations at the mid-radii am, or None (the
        linearised offset shifted as the previous pair's answer)."""
        return None

    def remainder(self, j: int, d: float) -> tuple[float, float]:
        """(R, F^R): energy and force of set j at depth d minus their linearised values."""
        U, F = self.solve_set(j, d)
        return (U - (0.5 * self.K[j] * d * d - self.b[j] * d + self.c[j]),
                F - (self.K[j] * d - self.b[j]))

    def _solve_pairs(self) -> None:
        """The Griffith condition between adjacent sets, with the linear part taken smooth.

        U_ex,k(delta) = U_lin,k(delta) + R_k(delta): the linear part's a-derivative is the
        linearised mode's K'(a) s^2/2 (s = delta - delta_1(a)), the remainder's the difference
        of R over the pair: h(delta) = (R_k+1 - R_k)/(a_k+1 - a_k) + K' s^2/2 - w A_c'(a) = 0
        at the mid-radius a, dh/ddelta = (F^R_k+1 - F^R_k)/(a_k+1 - a_k) + K' s, F^R the
        remainder of the force. R = 0 at tau = 0: the linearised mode with w A_c'/(2 pi a).
        """
        lin, w = self.lin, self.w
        a = self.a_sets
        am = 0.5 * (a[:-1] + a[1:])
        da = np.diff(a)
        dK, d1 = lin.dK(am), lin.delta1(am)
        dAc = self.area_rate(am)
        npair = am.size
        d_ex, F_ex, U_ex = (np.empty(npair) for _ in range(3))
        remainder = self.remainder
        s_lin = np.sqrt(2.0 * w * dAc / dK)      # the linear offset with the cap area
        guess = self.start_depth(am)
        for j in range(npair):
            if guess is not None:
                d = guess[j]
            else:
                d = d1[j] - s_lin[j] if j == 0 else d_ex[j - 1] + (
                    (d1[j] - s_lin[j]) - (d1[j - 1] - s_lin[j - 1]))
            ok = False
            for _ in range(40):
                try:
                    (R0, FR0), (R1, FR1) = remainder(j, d), remainder(j + 1, d)
                except NoStateError:      # too deep for a state to exist: pull the tip up
                    d -= s_lin[j]
                    continue
                sj = d - d1[j]
                h = (R1 - R0) / da[j] + 0.5 * dK[j] * sj * sj - w * dAc[j]
                hp = (FR1 - FR0) / da[j] + dK[j] * sj
                if hp < 0:
                    dn = d - h / hp
                elif guess is not None and hp > 0:   # a good start: plain Newton, damped
                    dn = d - float(np.clip(h / hp, -s_lin[j], s_lin[j]))
                else:
                    dn = d - s_lin[j]
                if abs(dn - d) <= 1e-10 * max(1.0, abs(d)) or abs(h) <= 1e-10 * w * dAc[j]:
                    ok = True
                    break
                d = dn
            if not ok:
                self.notes.append(f"Griffith iteration did not converge at a = {am[j]:.3g} r")
            d_ex[j] = d
            F_ex[j] = float(lin.force(am[j], d)) + 0.5 * (FR0 + FR1)
            U_ex[j] = float(lin.energy(am[j], d)) + 0.5 * (R0 + R1)
        self.a_pairs = am
        self.delta_pairs, self.force_pairs, self.energy_pairs = d_ex, F_ex, U_ex
        self.lin_delta_pairs, self.lin_force_pairs = lin.curve(am, w)

    def _interpolants(self) -> None:
        from scipy.interpolate import CubicSpline

        x = np.log(self.a_pairs)
        self._dd = CubicSpline(x, self.delta_pairs - self.lin_delta_pairs)
        self._dF = CubicSpline(x, self.force_pairs - self.lin_force_pairs)
        self.a_range = (float(self.a_pairs[0]), float(self.a_pairs[-1]))

    def _check(self, a):
        return check_radius(a, self.a_range)

    def curve(self, a):
        """(delta, F) on the exact-area adhesive equilibrium at contact radii a (both branches)."""
        a = self._check(a)
        d, F = self.lin.curve(a, self.w)
        x = np.log(a)
        return d + self._dd(x), F + self._dF(x)

    def pull_off(self, control: str = "force", k: float | None = None):
        """(force, depth, contact radius) at the pull-off; as AdhesiveContact.pull_off."""
        return branch_pull_off(self.curve, self.a_range, control, k)
