"""Public entry point of the FEM: `IndentationModel` (one mesh, one nu, condensed once).

    model = get_model(SolverSettings(nu=0.5, contact="frictionless", surface="linear", D=1e4))
    result = model.sweep(tau=0.5, deltas=np.linspace(0.01, 0.5, 50))
    result.force        # F / (E* r^2) at each delta / r

All quantities are dimensionless (see afmfit.fem). Condensations are cached per settings, so a
table build or a tau sweep pays for the factorisation once.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np

from .contact import follow_linear_path, sphere_gap, tension_compliance
from .surface import tension_matrix

DEBUG = False
CONTACTS = ("frictionless", "bonded")
SURFACES = ("linear", "exact")


@dataclass(frozen=True)
class SolverSettings:
    """Everything that defines one discrete model (dimensionless, lengths in units of r).

    nu: Poisson's ratio; contact: 'frictionless' or 'bonded'; surface: 'linear' (linearised
    tension) or 'exact' (true area, Newton); D, H: radius and depth of the body (u = 0 there);
    grading / bulk_grading: element size over distance from the contact centre at the surface
    and straight below it; far_grading: at least this beyond 2 r from the centre; h_min:
    smallest element; refine: uniform refinements afterwards
    (nested meshes); mixed: Taylor-Hood u-p (None: chosen by nu).
    """

    nu: float = 0.5
    contact: str = "frictionless"
    surface: str = "linear"
    D: float = 1e4
    H: float | None = None
    grading: float = 0.1
    bulk_grading: float = 0.5
    far_grading: float | None = 0.3
    h_min: float = 1e-3
    refine: int = 0
    mixed: bool | None = None

    def __post_init__(self):
        if self.contact not in CONTACTS:
            raise ValueError(f"contact must be one of {CONTACTS}, not {self.contact!r}")
        if self.surface not in SURFACES:
            raise ValueError(f"surface must be one of {SURFACES}, not {self.surface!r}")
        if not (-1.0 < self.nu <= 0.5):
            raise ValueError(f"nu must be in (-1, 0.5], not {self.nu}")

    @property
    def use_mixed(self) -> bool:
        return bool(self.mixed) if self.mixed is not None else self.nu > 0.45

    @property
    def depth(self) -> float:
        return self.H if self.H is not None else self.D

    def as_dict(self) -> dict:
        d = asdict(self)
        d["H"] = self.depth
        d["mixed"] = self.use_mixed
        return d


@dataclass
class SweepResult:
    """F(delta) of one tau; arrays over the requested depths (units of r and E* r^2)."""

    delta: np.ndarray
    force: np.ndarray
    energy: np.ndarray
    contact_radius: np.ndarray
    tau: float
    settings: SolverSettings
    converged: bool = True
    warnings: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    path: object = None            # LinearPath for the linear model


class IndentationModel:
    """One mesh, one nu and contact condition: assembled, factorised and condensed once."""

    def __init__(self, settings: SolverSettings):
        from .condense import surface_compliance
        from .mesh import graded_mesh

        self.settings = s = settings
        t0 = time.perf_counter()
        mesh = graded_mesh(s.D, s.depth, s.h_min, s.grading, bulk_grading=s.bulk_grading,
                           far_grading=s.far_grading)
        if s.refine:
            mesh = mesh.refined(s.refine)
        t1 = time.perf_counter()
        need_radial = s.contact == "bonded"
        self.surface = surface_compliance(mesh, s.nu, s.use_mixed, radial=need_radial)
        self.L = tension_matrix(self.surface.rho, s.D)
        self.timings = {"mesh_s": t1 - t0, **self.surface.timings}
        self._G = {}

    @property
    def n_dofs(self) -> int:
        return self.surface.n_dofs

    def _tension_compliance(self, tau: float) -> np.ndarray:
        if tau not in self._G:
            sc = self.surface
            if self.settings.contact == "frictionless":
                C = sc.C_ww
                G = tension_compliance(C, self.L, tau, np.arange(sc.n))
            else:
                G = tension_compliance(sc.C, self.L, tau, sc.iw)
            if len(self._G) > 4:
                self._G.clear()
            self._G[tau] = G
        return self._G[tau]

    def sweep(self, tau: float, deltas) -> SweepResult:
        """Force at each depth delta/r for surface stiffness tau = t/(r E*)."""
        deltas = np.asarray(deltas, dtype=float)
        if np.any(deltas < 0) or not np.all(np.isfinite(deltas)):
            raise ValueError("depths must be finite and >= 0")
        if not np.isfinite(tau) or tau < 0:
            raise ValueError("tau must be finite and >= 0")
        if self.settings.surface == "linear":
            return self._sweep_linear(tau, deltas)
        return self._sweep_exact(tau, deltas)

    def _sweep_linear(self, tau, deltas):
        t0 = time.perf_counter()
        sc = self.surface
        G = self._tension_compliance(tau)
        t1 = time.perf_counter()
        bonded = self.settings.contact == "bonded"
        dmax = float(deltas.max()) if deltas.size else 0.0
        path = follow_linear_path(G, sc.rho, dmax * (1 + 1e-12) + 1e-300, bonded,
                                  n_radial=sc.n - 1 if bonded else 0)
        force = np.where(deltas > 0, path.force(deltas), 0.0)
        energy = np.where(deltas > 0, path.energy(deltas), 0.0)
        a = path.contact_radius[path.segment(deltas)]
        warnings = validity_warnings(deltas, a, path.notes)
        t2 = time.perf_counter()
        return SweepResult(delta=deltas, force=force, energy=energy, contact_radius=a, tau=tau,
                           settings=self.settings, warnings=warnings, path=path,
                           timings={"tension_operator_s": t1 - t0, "sweep_s": t2 - t1,
                                    "events": path.events})

    def _sweep_exact(self, tau, deltas):
        t0 = time.perf_counter()
        order = np.argsort(deltas)
        res = solve_exact_area(self.surface, tau, deltas[order], self.settings.D, self.L,
                               bonded=self.settings.contact == "bonded")
        force = np.empty_like(deltas)
        energy = np.empty_like(deltas)
        a = np.empty_like(deltas)
        force[order], energy[order], a[order] = res["force"], res["energy"], res["contact_radius"]
        warnings = validity_warnings(deltas, a, res["notes"])
        return SweepResult(delta=deltas, force=force, energy=energy, contact_radius=a, tau=tau,
                           settings=self.settings, converged=res["converged"], warnings=warnings,
                           timings={"sweep_s": time.perf_counter() - t0,
                                    "newton_iterations": res["iterations"]})


def validity_warnings(deltas, contact_radius, notes) -> list:
    w = list(dict.fromkeys(notes))
    if deltas.size and deltas.max() > 0.5:
        w.append(f"delta/r up to {deltas.max():.3g}: beyond ~0.5 the small-strain bulk is "
                 "outside its validity; no accuracy is claimed there")
    if contact_radius.size and np.nanmax(contact_radius) > 0.95:
        w.append("the contact radius approaches r: the spherical gap is undefined beyond it")
    return w


@lru_cache(maxsize=8)
def get_model(settings: SolverSettings) -> IndentationModel:
    """Cached IndentationModel for these settings."""
    return IndentationModel(settings)


def solve_exact_area(sc, tau: float, deltas: np.ndarray, D: float, L: np.ndarray,
                     bonded: bool = False, max_step: float = 0.02, tol: float = 1e-10,
                     max_iter: int = 50) -> dict:
    """Geometrically exact surface area (graph z = -w(rho)): Newton + primal-dual active set.

    Equations in compliance form (C never inverted): u = C (f - tau grad A(w)); touching nodes
    satisfy w_i = delta - g(rho_i) (vertical force, the linear-bulk contact), bonded nodes keep
    u_rho frozen at their value on entering. Continuation in delta (steps <= max_step, starting
    geometrically from a tiny depth), secant predictor, backtracking line search on the
    residual norm. Energy Pi = 1/2 f_el.u + tau (A - A0) with f_el the load on the bulk; the
    force F is the sum of the contact multipliers.
    """
    from .surface import graph_area

    n = sc.rho.size
    rho = sc.rho
    if bonded:
        C = sc.C
        iw = sc.iw
    else:
        C = sc.C_ww
        iw = np.arange(n)
    m = C.shape[0]
    nr = m - n
    # Precondition with the linearised surface: grad A(w) = L w + N(w), so
    # u = C (f - tau L w - tau N(w))  <=>  u = G (f - tau N(w)),  G = (I + tau C L)^-1 C.
    # G is well conditioned where C and tau L are not (tau >> 1, nu = 0.5); the Newton
    # Jacobian I + tau G (H - L) tends to the identity at small slopes.
    G = tension_compliance(C, L, tau, iw)
    c_max = np.abs(G).max()
    g = sphere_gap(rho)
    cand = np.nonzero(np.isfinite(g))[0]
    u = np.zeros(m)
    lam = np.zeros(n)
    mu = np.zeros(n)
    active = np.zeros(n, dtype=bool)
    active[0] = True
    stuck = np.full(n, np.nan)
    out_F, out_E, out_a = [], [], []
    iters_total = 0
    converged = True
    notes = []
    hist = []
    d_prev = 0.0

    def assemble(u, lam, mu, active, delta, jac):
        w = u[iw]
        exc, gA, HA = graph_area(rho, D, w)
        f = np.zeros(m)
        f[iw] = lam
        if bonded:
            f[:nr] = mu[1:]
        r1 = u - G @ (f - tau * gA_full(gA - L @ w))
        a_idx = np.nonzero(active)[0]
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

    def gA_full(gA):
        if not bonded:
            return gA
        out = np.zeros(m)
        out[iw] = gA
        return out

    for d_target in deltas:
        nsub = max(1, int(np.ceil((d_target - d_prev) / max_step)))
        steps = np.linspace(d_prev, d_target, nsub + 1)[1:]
        if d_prev == 0.0 and d_target > 0:
            start = min(d_target, max_step) * 0.1
            steps = np.unique(np.r_[np.geomspace(start, min(d_target, max_step), 4), steps])
        for delta in steps:
            if delta <= 0:
                continue
            if not hist and not bonded:  # start from the exact linear-surface solution
                u, lam, active = _linear_start(C, L, tau, rho, g, delta)
            elif len(hist) == 2 and hist[1][0] > hist[0][0]:
                (d1, u1, l1), (d2, u2, l2) = hist
                s_ = (delta - d2) / (d2 - d1)
                u = u2 + s_ * (u2 - u1)
                lam = np.where(active, l2 + s_ * (l2 - l1), 0.0)
            ok = False
            visited = set()
            for _ in range(max_iter):
                iters_total += 1
                res, a_idx, st, J = assemble(u, lam, mu, active, delta, True)
                r0 = np.linalg.norm(res)
                dx = np.linalg.solve(J, -res)
                step = 1.0
                for _ls in range(40):
                    u_t = u + step * dx[:m]
                    lam_t = lam.copy()
                    lam_t[a_idx] += step * dx[m: m + a_idx.size]
                    mu_t = mu.copy()
                    mu_t[st] += step * dx[m + a_idx.size:]
                    r_t = np.linalg.norm(assemble(u_t, lam_t, mu_t, active, delta, False)[0])
                    if r_t <= (1 - 1e-4 * step) * r0 or r0 < 1e-300:
                        break
                    step *= 0.5
                u, lam, mu = u_t, lam_t, mu_t
                w = u[iw]
                gap = w + g - delta                       # >= 0: no penetration
                new_active = np.zeros(n, dtype=bool)
                new_active[cand] = (lam - gap)[cand] > 0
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
                if bonded:
                    stuck[entering & (np.arange(n) > 0)] = u[np.nonzero(entering[1:])[0]]
                    stuck[~new_active] = np.nan
                lam[~new_active] = 0.0
                mu[~new_active] = 0.0
                changed = bool(np.any(new_active != active))
                active = new_active
                if DEBUG:  # pragma: no cover
                    print("newton", active.sum(), step, r0)
                umax = max(1e-300, np.abs(u).max())
                # converged: residual small against the displacements, or stagnating at the
                # round-off floor of C (f - tau grad A) (large tau) with the line search stuck
                wq = u[iw]
                floor = 1e-13 * c_max * (np.abs(lam).sum() + tau * np.abs(
                    graph_area(rho, D, wq)[1] - L @ wq).sum())
                if not changed and (r_t < tol * umax + floor
                                    or (step < 1e-3 and r0 < 1e3 * (tol * umax + floor))):
                    ok = True
                    break
            if not ok:
                converged = False
                notes.append(f"Newton did not converge at delta/r = {delta:.4g}")
            hist = (hist + [(delta, u.copy(), lam.copy())])[-2:]
        d_prev = d_target
        w = u[iw]
        exc, gA, _ = graph_area(rho, D, w)
        f_el = np.zeros(m)
        f_el[iw] = lam - tau * gA
        if bonded:
            f_el[:nr] = mu[1:]
        out_F.append(lam.sum())
        out_E.append(0.5 * f_el @ u + tau * exc)
        out_a.append(rho[active].max())
    return {"force": np.array(out_F), "energy": np.array(out_E),
            "contact_radius": np.array(out_a), "converged": converged, "notes": notes,
            "iterations": iters_total}


def _linear_start(C, L, tau, rho, g, delta):
    """Frictionless linear-surface solution at delta: (w, contact forces, active set)."""
    G = tension_compliance(C, L, tau, np.arange(rho.size))
    path = follow_linear_path(G, rho, delta * (1 + 1e-12), bonded=False)
    k = int(path.n_active[-1])
    S = np.arange(k)
    f = np.linalg.solve(G[np.ix_(S, S)], delta - g[S])
    lam = np.zeros(rho.size)
    lam[S] = f
    active = np.zeros(rho.size, dtype=bool)
    active[S] = True
    return G[:, S] @ f, lam, active
