"""Unilateral contact of a rigid sphere on the condensed surface problem.

Linearised surface tension (`follow_linear_path`): for a fixed set of constrained unknowns the
whole problem is linear in the depth delta, so the exact solution is followed as a path: from
one active-set change ("event": a node touches, or its contact force falls to zero) to the
next, every event located exactly. No penalty parameter, no stepping error, and the bonded
(no-slip) condition freezes a node's radial displacement at its exact value on entering.

Exact surface area: :mod:`afmfit.fem.exact_area`.

Gap: the sphere surface is z = -delta + g(rho), g(rho) = 1 - sqrt(1 - rho^2) (units of r), the
exact sphere, not the paraboloid; only nodes with rho < 1 can touch (for rho >= 1 the gap is
undefined, and the validity flag of the result says so).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ..tip import UNIT_SPHERE, Tip


@dataclass
class LinearPath:
    """The exact discrete F(delta) of the linear model: piecewise linear between events.

    On segment i (delta_lo[i] <= delta <= delta_hi[i]) the force is slope[i]*delta + offset[i]
    and n_active[i] nodes touch. Energy (frictionless): Pi = 1/2 sum f_i w_i (Clapeyron).
    """

    delta_lo: np.ndarray
    delta_hi: np.ndarray
    slope: np.ndarray
    offset: np.ndarray
    energy_quad: np.ndarray      # Pi = e2 delta^2 + e1 delta + e0 on each segment
    energy_lin: np.ndarray
    energy_const: np.ndarray
    n_active: np.ndarray
    contact_radius: np.ndarray   # outermost touching node radius on each segment
    events: int
    notes: list = field(default_factory=list)

    def segment(self, delta):
        d = np.asarray(delta, dtype=float)
        i = np.searchsorted(self.delta_hi, d, side="left")
        return np.clip(i, 0, self.delta_hi.size - 1)

    def force(self, delta):
        """Raw discrete force (exact solution of the discrete problem)."""
        i = self.segment(delta)
        return self.slope[i] * delta + self.offset[i]

    def energy(self, delta):
        i = self.segment(delta)
        d = np.asarray(delta, dtype=float)
        return self.energy_quad[i] * d * d + self.energy_lin[i] * d + self.energy_const[i]

    def force_smooth(self, delta):
        """Force through the mid-points of the segments (see `smooth_points`), interpolated."""
        from scipy.interpolate import PchipInterpolator

        dm, fm = self.smooth_points()
        d = np.asarray(delta, dtype=float)
        x = np.log(dm)
        y = np.log(fm)
        interp = PchipInterpolator(x, y, extrapolate=True)
        out = np.exp(interp(np.log(np.maximum(d, dm[0] * 1e-12))))
        return np.where(d > 0, out, 0.0)

    def smooth_points(self):
        """(delta, F) at the middle of each active-set segment.

        With a fixed set of touching nodes the force is linear in delta: each segment is (close
        to) a tangent of the smooth force curve, touching it near the segment's middle. The raw
        piecewise-linear force lies below the smooth curve by up to ~1.5 (da/a)^2 at the kinks;
        the mid-points remove that contact-discretisation error to leading order.
        """
        mid = 0.5 * (self.delta_lo + self.delta_hi)
        ok = (self.delta_hi > self.delta_lo) & (mid > 0)
        mid = mid[ok]
        f = self.slope[ok] * mid + self.offset[ok]
        keep = f > 0
        return mid[keep], f[keep]


def follow_linear_path(G: np.ndarray, rho: np.ndarray, delta_max: float, bonded: bool,
                       n_radial: int = 0, max_events: int = 100000,
                       tip: Tip = UNIT_SPHERE) -> LinearPath:
    """Follow the exact solution of the linear contact problem from delta = 0 to delta_max.

    G: surface compliance including the linearised tension, u = G f. For frictionless contact
    G acts on the normal unknowns only (n x n). For bonded contact G is ordered
    [radial (nodes 1..n-1), normal (nodes 0..n-1)], n_radial = n - 1.
    """
    n = rho.size
    g = tip.unit_gap(rho)
    cand = np.nonzero(np.isfinite(g))[0]
    iw = n_radial + np.arange(n)              # normal unknowns
    active = np.zeros(n, dtype=bool)
    stuck_val = np.full(n, np.nan)             # frozen radial displacement of stuck nodes
    active[0] = True
    delta = 0.0
    segs = []
    events = 0
    notes = []
    while delta < delta_max and events < max_events:
        idx_a = np.nonzero(active)[0]
        st = idx_a[idx_a > 0] if bonded else None
        x, y, ux, uy = _affine_solution(G, iw[idx_a], st, -g[idx_a],
                                        stuck_val[st] if bonded else None)
        fw_x, fw_y = x[: idx_a.size], y[: idx_a.size]
        # events: inactive candidates touching, active nodes releasing
        ina = cand[~active[cand]]
        # gap(delta) = w + g - delta >= 0 (no penetration) = g0 - delta*gs: closes where gs > 0
        gs = 1.0 - ux[iw[ina]]
        g0 = g[ina] + uy[iw[ina]]
        with np.errstate(divide="ignore", invalid="ignore"):
            d_touch = np.where(gs > 0, g0 / gs, np.inf)
            d_touch = np.where(d_touch > delta * (1 - 1e-14), d_touch, np.inf)
            d_rel = np.where(fw_x < 0, -fw_y / fw_x, np.inf)
            d_rel = np.where(d_rel > delta * (1 + 1e-12), d_rel, np.inf)
        d_rel[0] = np.inf if idx_a.size == 1 else d_rel[0]
        nxt_t = d_touch.min() if d_touch.size else np.inf
        nxt_r = d_rel.min() if d_rel.size else np.inf
        nxt = min(nxt_t, nxt_r, delta_max)
        F_slope, F_off = fw_x.sum(), fw_y.sum()
        # energy 1/2 f.w over normal unknowns (frictionless: the total potential energy)
        wa_x, wa_y = 1.0, -g[idx_a]
        e2 = 0.5 * np.sum(fw_x * wa_x)
        e1 = 0.5 * np.sum(fw_x * wa_y + fw_y * wa_x)
        e0 = 0.5 * np.sum(fw_y * wa_y)
        segs.append((delta, nxt, F_slope, F_off, e2, e1, e0, idx_a.size, rho[idx_a].max()))
        if nxt >= delta_max:
            break
        delta = nxt
        events += 1
        if nxt_t <= nxt_r:
            new = ina[d_touch <= nxt_t * (1 + 1e-12)]
            active[new] = True
            if bonded:
                ur_now = delta * ux[: n_radial] + uy[: n_radial]
                for j in new:
                    if j > 0:
                        stuck_val[j] = ur_now[j - 1]
        else:
            gone = idx_a[d_rel <= nxt_r * (1 + 1e-12)]
            active[gone] = False
            stuck_val[gone] = np.nan
        if not active[cand].any() or (active[cand].all() and nxt_t <= nxt_r and ina.size == 0):
            notes.append("every candidate node touches: contact radius reached rho = r")
    if events >= max_events:
        notes.append("event limit reached")  # pragma: no cover
    a = np.array(segs, dtype=float)
    return LinearPath(delta_lo=a[:, 0], delta_hi=a[:, 1], slope=a[:, 2], offset=a[:, 3],
                      energy_quad=a[:, 4], energy_lin=a[:, 5], energy_const=a[:, 6],
                      n_active=a[:, 7].astype(int), contact_radius=a[:, 8], events=events,
                      notes=notes)


def _affine_solution(G, S_w, st, c_w, c_r):
    """Contact forces f_S = delta x + y on the constrained set and u = delta ux + uy.

    Targets: w = delta + c_w on the touching normal unknowns S_w, and (bonded) u_r = c_r on
    the radial unknowns st - 1 of the stuck nodes.
    """
    S = S_w if st is None else np.concatenate([S_w, st - 1])
    GSS = G[np.ix_(S, S)]
    e = np.zeros(S.size)
    e[: S_w.size] = 1.0
    c0 = np.zeros(S.size)
    c0[: S_w.size] = c_w
    if st is not None:
        c0[S_w.size:] = c_r
    try:
        cho = sla.cho_factor(GSS)
        x = sla.cho_solve(cho, e)
        y = sla.cho_solve(cho, c0)
    except np.linalg.LinAlgError:
        lu = sla.lu_factor(GSS)
        x = sla.lu_solve(lu, e)
        y = sla.lu_solve(lu, c0)
    return x, y, G[:, S] @ x, G[:, S] @ y


def tension_compliance(C: np.ndarray, L: np.ndarray, tau: float, iw: np.ndarray) -> np.ndarray:
    """G = (I + C T)^-1 C with T = tau L on the normal unknowns iw (never inverts C).

    C may be singular (nu = 0.5); I + C T is regular because C and T are positive semi-definite.
    """
    if tau == 0.0:
        return C.copy()
    m = C.shape[0]
    A = np.eye(m)
    A[:, iw] += tau * (C[:, iw] @ L)
    G = np.linalg.solve(A, C)
    return 0.5 * (G + G.T)
