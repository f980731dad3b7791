"""Exact surface area on the condensed surface problem: Newton with a primal-dual active set.

The surface is the graph z = -w(rho) with its true area A(w). Equations in compliance form
(C never inverted): u = C (f - tau grad A(w)); touching nodes satisfy w_i = delta - g(rho_i)
(vertical force, the linear-bulk contact; g the tip's gap), bonded nodes keep u_rho frozen at
their value on entering. Continuation in delta (steps <= max_step, starting geometrically from
a tiny depth), secant predictor, backtracking line search on the residual norm. Energy
Pi = 1/2 f_el.u + tau (A - A0) with f_el the load on the bulk; the force F is the sum of the
contact multipliers. Dimensionless (lengths in units of r, stresses in units of E*).
"""

from __future__ import annotations

import numpy as np

from ..tip import UNIT_SPHERE, Tip
from .contact import follow_linear_path, tension_compliance
from .surface import graph_area

DEBUG = False


class ExactAreaNewton:
    """The Newton state of one tau: displacements u, contact forces lam, radial forces mu,
    the active set and the frozen radial displacements of bonded nodes.

    Parameters
    ----------
    sc : SurfaceCompliance
        The condensed surface problem (:func:`afmfit.fem.condense.surface_compliance`).
    tau : float
        Surface stiffness t / (r E*).
    D : float
        Radius of the body (units of r).
    L : ndarray
        Linearised tension matrix (:func:`afmfit.fem.surface.tension_matrix`).
    bonded : bool
        No-slip contact (radial displacement frozen on touching).
    tol, max_iter : float, int
        Newton tolerance (relative to the largest displacement) and iterations per depth.
    tip : Tip
        The indenter, in units of its length scale (the unit sphere).
    """

    def __init__(self, sc, tau: float, D: float, L: np.ndarray, bonded: bool = False,
                 tol: float = 1e-10, max_iter: int = 50, tip: Tip = UNIT_SPHERE):
        self.rho = rho = sc.rho
        self.n = n = rho.size
        self.tau, self.D, self.L, self.bonded = tau, D, L, bonded
        self.tol, self.max_iter, self.tip = tol, max_iter, tip
        if bonded:
            self.C, self.iw = sc.C, sc.iw
        else:
            self.C, self.iw = sc.C_ww, np.arange(n)
        self.m = self.C.shape[0]
        self.nr = self.m - n
        # Precondition with the linearised surface: grad A(w) = L w + N(w), so
        # u = C (f - tau L w - tau N(w))  <=>  u = G (f - tau N(w)),  G = (I + tau C L)^-1 C.
        # G is well conditioned where C and tau L are not (tau >> 1, nu = 0.5); the Newton
        # Jacobian I + tau G (H - L) tends to the identity at small slopes.
        self.G = tension_compliance(self.C, L, tau, self.iw)
        self.c_max = np.abs(self.G).max()
        self.g = tip.unit_gap(rho)
        self.cand = np.nonzero(np.isfinite(self.g))[0]
        self.u = np.zeros(self.m)
        self.lam = np.zeros(n)
        self.mu = np.zeros(n)
        self.active = np.zeros(n, dtype=bool)
        self.active[0] = True
        self.stuck = np.full(n, np.nan)
        self.iterations = 0
        self.converged = True
        self.notes: list[str] = []

    # ------------------------------------------------------------------ residual, Jacobian
    def _gA_full(self, gA):
        if not self.bonded:
            return gA
        out = np.zeros(self.m)
        out[self.iw] = gA
        return out

    def assemble(self, u, lam, mu, delta, jac):
        """Residual (and Jacobian when `jac`) at (u, lam, mu) for the current active set."""
        iw, m, tau, L = self.iw, self.m, self.tau, self.L
        G, g, bonded, stuck = self.G, self.g, self.bonded, self.stuck
        w = u[iw]
        exc, gA, HA = graph_area(self.rho, self.D, w)
        f = np.zeros(m)
        f[iw] = lam
        if bonded:
            f[:self.nr] = mu[1:]
        r1 = u - G @ (f - tau * self._gA_full(gA - L @ w))
        a_idx = np.nonzero(self.active)[0]
        st = a_idx[(a_idx > 0) & np.isfinite(stuck[a_idx])] if bonded else a_idx[:0]
        r2 = w[a_idx] - (delta - g[a_idx])
        r3 = u[st - 1] - stuck[st] if bonded else np.zeros(0)
        res = np.concatenate([r1, r2, r3])
        if not jac:
            return res, a_idx, st
        J11 = np.eye(m)
        J11[:, iw] += tau * (G[:, iw] @ (HA.toarray() - L))
        k = a_idx.size + st.size
        J = np.zeros((m + k, m + k))
        J[:m, :m] = J11
        J[:m, m: m + a_idx.size] = -G[:, iw[a_idx]]
        if st.size:
            J[:m, m + a_idx.size:] = -G[:, st - 1]
        J[m + np.arange(a_idx.size), iw[a_idx]] = 1.0
        if st.size:
            J[m + a_idx.size + np.arange(st.size), st - 1] = 1.0
        return res, a_idx, st, J

    # ------------------------------------------------------------------ one Newton step
    def line_search(self, delta, dx, a_idx, st, r0):
        """Backtracking on the residual norm: (u, lam, mu, residual norm, step) accepted."""
        m = self.m
        step = 1.0
        for _ls in range(40):
            u_t = self.u + step * dx[:m]
            lam_t = self.lam.copy()
            lam_t[a_idx] += step * dx[m: m + a_idx.size]
            mu_t = self.mu.copy()
            mu_t[st] += step * dx[m + a_idx.size:]
            r_t = np.linalg.norm(self.assemble(u_t, lam_t, mu_t, delta, False)[0])
            if r_t <= (1 - 1e-4 * step) * r0 or r0 < 1e-300:
                break
            step *= 0.5
        return u_t, lam_t, mu_t, r_t, step

    def update_active_set(self, delta, visited: set) -> bool:
        """Primal-dual update of the active set (one node at a time when cycling); changed?"""
        n, g, active = self.n, self.g, self.active
        u, lam = self.u, self.lam
        gap = u[self.iw] + g - delta                      # >= 0: no penetration
        new_active = np.zeros(n, dtype=bool)
        new_active[self.cand] = (lam - gap)[self.cand] > 0
        new_active[0] = True
        key = new_active.tobytes()
        if key in visited and np.any(new_active != active):
            # cycling: change one node only, the worst violation
            new_active = active.copy()
            pen = np.where(~active & np.isfinite(g), gap, np.inf)
            neg = np.where(active, lam, np.inf)
            neg[0] = np.inf
            if pen.min() < -1e-14 and -pen.min() >= -neg.min():
                new_active[np.argmin(pen)] = True
            elif neg.min() < 0:
                new_active[np.argmin(neg)] = False
        visited.add(active.tobytes())
        entering = new_active & ~active
        if self.bonded:
            self.stuck[entering & (np.arange(n) > 0)] = u[np.nonzero(entering[1:])[0]]
            self.stuck[~new_active] = np.nan
        lam[~new_active] = 0.0
        self.mu[~new_active] = 0.0
        changed = bool(np.any(new_active != active))
        self.active = new_active
        return changed

    def _done(self, changed: bool, r_t: float, r0: float, step: float) -> bool:
        # converged: residual small against the displacements, or stagnating at the
        # round-off floor of C (f - tau grad A) (large tau) with the line search stuck
        u, tau, L = self.u, self.tau, self.L
        umax = max(1e-300, np.abs(u).max())
        wq = u[self.iw]
        floor = 1e-13 * self.c_max * (np.abs(self.lam).sum() + tau * np.abs(
            graph_area(self.rho, self.D, wq)[1] - L @ wq).sum())
        tol = self.tol
        return not changed and (r_t < tol * umax + floor
                                or (step < 1e-3 and r0 < 1e3 * (tol * umax + floor)))

    def solve_at(self, delta: float) -> bool:
        """Newton iterations at depth `delta` from the current state; converged?"""
        visited: set = set()
        for _ in range(self.max_iter):
            self.iterations += 1
            res, a_idx, st, J = self.assemble(self.u, self.lam, self.mu, delta, True)
            r0 = np.linalg.norm(res)
            dx = np.linalg.solve(J, -res)
            self.u, self.lam, self.mu, r_t, step = self.line_search(delta, dx, a_idx, st, r0)
            changed = self.update_active_set(delta, visited)
            if DEBUG:  # pragma: no cover
                print("newton", self.active.sum(), step, r0)
            if self._done(changed, r_t, r0, step):
                return True
        return False

    # ------------------------------------------------------------------ continuation
    def _predict(self, delta: float, hist: list) -> None:
        if not hist and not self.bonded:  # start from the exact linear-surface solution
            self.u, self.lam, self.active = _linear_start(self.C, self.L, self.tau, self.rho,
                                                          self.g, delta, self.tip)
        elif len(hist) == 2 and hist[1][0] > hist[0][0]:
            (d1, u1, l1), (d2, u2, l2) = hist
            s_ = (delta - d2) / (d2 - d1)
            self.u = u2 + s_ * (u2 - u1)
            self.lam = np.where(self.active, l2 + s_ * (l2 - l1), 0.0)

    def _outputs(self) -> tuple[float, float, float]:
        """(force, energy, contact radius) of the current state."""
        u, iw, tau = self.u, self.iw, self.tau
        exc, gA, _ = graph_area(self.rho, self.D, u[iw])
        f_el = np.zeros(self.m)
        f_el[iw] = self.lam - tau * gA
        if self.bonded:
            f_el[:self.nr] = self.mu[1:]
        return self.lam.sum(), 0.5 * f_el @ u + tau * exc, self.rho[self.active].max()

    def run(self, deltas: np.ndarray, max_step: float = 0.02) -> dict:
        """Continuation through the increasing depths `deltas`; the solve_exact_area dict."""
        out_F, out_E, out_a = [], [], []
        hist: list = []
        d_prev = 0.0
        for d_target in deltas:
            nsub = max(1, int(np.ceil((d_target - d_prev) / max_step)))
            steps = np.linspace(d_prev, d_target, nsub + 1)[1:]
            if d_prev == 0.0 and d_target > 0:
                start = min(d_target, max_step) * 0.1
                steps = np.unique(np.r_[np.geomspace(start, min(d_target, max_step), 4), steps])
            for delta in steps:
                if delta <= 0:
                    continue
                self._predict(delta, hist)
                if not self.solve_at(delta):
                    self.converged = False
                    self.notes.append(f"Newton did not converge at delta/r = {delta:.4g}")
                hist = (hist + [(delta, self.u.copy(), self.lam.copy())])[-2:]
            d_prev = d_target
            F, E, a = self._outputs()
            out_F.append(F)
            out_E.append(E)
            out_a.append(a)
        return {"force": np.array(out_F), "energy": np.array(out_E),
                "contact_radius": np.array(out_a), "converged": self.converged,
                "notes": self.notes, "iterations": self.iterations}


def solve_exact_area(sc, tau: float, deltas: np.ndarray, D: float, L: np.ndarray,
                     bonded: bool = False, max_step: float = 0.02, tol: float = 1e-10,
                     max_iter: int = 50, tip: Tip = UNIT_SPHERE) -> dict:
    """Force, energy and contact radius at increasing depths with the exact surface area.

    Parameters
    ----------
    sc : SurfaceCompliance
        The condensed surface problem.
    tau : float
        Surface stiffness t / (r E*).
    deltas : ndarray
        Increasing depths (units of r).
    D : float
        Radius of the body (units of r).
    L : ndarray
        Linearised tension matrix.
    bonded : bool
        No-slip contact.
    max_step, tol, max_iter : float, float, int
        Largest continuation step in delta, Newton tolerance, iterations per depth.
    tip : Tip
        The indenter in units of its length scale.

    Returns
    -------
    dict
        ``force`` (units of E* r²), ``energy`` (E* r³), ``contact_radius`` (r) per depth;
        ``converged``, ``notes`` (one line per depth that did not converge), ``iterations``.
    """
    return ExactAreaNewton(sc, tau, D, L, bonded, tol, max_iter, tip).run(deltas, max_step)


def _linear_start(C, L, tau, rho, g, delta, tip: Tip = UNIT_SPHERE):
    """Frictionless linear-surface solution at delta: (w, contact forces, active set)."""
    G = tension_compliance(C, L, tau, np.arange(rho.size))
    path = follow_linear_path(G, rho, delta * (1 + 1e-12), bonded=False, tip=tip)
    k = int(path.n_active[-1])
    S = np.arange(k)
    f = np.linalg.solve(G[np.ix_(S, S)], delta - g[S])
    lam = np.zeros(rho.size)
    lam[S] = f
    active = np.zeros(rho.size, dtype=bool)
    active[S] = True
    return G[:, S] @ f, lam, active
