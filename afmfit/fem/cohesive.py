"""Maugis-Dugdale cohesive zone: adhesion of finite range, frictionless, linearised tension.

Dimensionless as afmfit.fem (lengths in r, stresses in E*, w in E* r). Outside the contact the
surfaces attract with the constant stress sigma0 while their gap h is below h0 = w/sigma0
(the Dugdale law, interface energy phi(h) = -sigma0 (h0 - h) for h <= h0, -w in contact).
Maugis' parameter lambda = 2 sigma0 (1/(pi w K^2))^(1/3), K = 4/3 (units E* = r = 1):
lambda -> inf is JKR, lambda -> 0 DMT.

At fixed contact radius (the vertex node sets of afmfit.fem.adhesion tied to the sphere) and
depth, the problem is linear but for the zone's outer radius c, where h(c) = h0 (a scalar root;
the zone's load is integrated exactly over [a, c] on the P2 surface, c inside an element).
This gives Pi_k(delta) = U_el + tension + interface energy, and F_k = dPi_k/ddelta (the tied
reactions minus sigma0 times the zone area). The equilibrium in a, dPi/da|delta = 0 (no stress
singularity at the contact edge: Maugis' condition), is solved on adjacent sets as in
afmfit.fem.adhesion_exact: the JKR part of Pi smooth (K'(a) s^2/2 - 2 pi a w), the cohesive
remainder differenced over the pair. Validated at t = 0 against Maugis (1992),
afmfit.reference_adhesion.maugis_dugdale_from_a.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from .adhesion import AdhesiveContact
from .adhesion_exact import ExactAdhesiveContact, NoStateError
from .surface import element_nodes

_GX, _GW = np.polynomial.legendre.leggauss(5)


def _shape(xi):
    xi = np.asarray(xi, dtype=float)
    return np.stack([2 * (xi - 0.5) * (xi - 1), -4 * xi * (xi - 1), 2 * xi * (xi - 0.5)], -1)


def dugdale_stress(lam: float, w: float) -> float:
    """sigma0 of Maugis' lambda at work of adhesion w (units E*, r = 1, K = 4/3)."""
    return 0.5 * lam * np.cbrt(np.pi * w * (4.0 / 3.0) ** 2)


class CohesiveContact(ExactAdhesiveContact):
    """Adhesive curve of one mesh, one tau, w and sigma0 with a Dugdale cohesive zone.

    Build with `CohesiveContact.from_model(model, tau, w, sigma0)`; the same interface as
    ExactAdhesiveContact (curve, pull_off, the pair arrays); `zone_pairs` is the zone's outer
    radius c at each pair (units of r). Where the zone is narrower than the set radii resolve
    (large lambda on a coarse mesh) the sets fall back on JKR's edge; pairs whose equilibrium
    has a closed edge are dropped with a note. Frictionless, linearised tension (tau >= 0;
    validated at tau = 0).
    """

    def __init__(self, lin: AdhesiveContact, model, w: float, sigma0: float):
        if not (np.isfinite(w) and w > 0 and np.isfinite(sigma0) and sigma0 > 0):
            raise ValueError("the work of adhesion w and the Dugdale stress must be > 0")
        self.lin, self.w, self.tau = lin, float(w), lin.tau
        self.sigma0, self.h0 = float(sigma0), float(w / sigma0)
        s = lin.sets
        keep = np.nonzero(s.a >= lin.a_nodes[0])[0]
        self.n_tied = 2 * keep + 1
        self.K, self.b, self.c = s.K[keep], s.b[keep], s.c[keep]
        self.a_sets = np.exp(lin._la(np.log(self.K)))
        self.G = model._tension_compliance(lin.tau) if lin.tau > 0 else model.surface.C_ww
        self.rho = rho = model.surface.rho
        self.gap = model.settings.tip.unit_gap(rho)
        r = np.append(rho, model.settings.D)
        self._nodes = element_nodes(r.size)
        self._x = r[self._nodes]
        if not np.allclose(self._x[:, 1], 0.5 * (self._x[:, 0] + self._x[:, 2]), rtol=1e-9):
            raise ValueError("the cohesive zone needs straight P2 surface elements")
        self._cho: dict[int, tuple] = {}
        self.max_slope, self.penetration = 0.0, 0.0
        self.notes: list[str] = []
        self._c_last: dict[int, float] = {}
        self._solve_pairs()
        self.newton_iterations = 0
        self.zone_pairs = np.array([0.5 * (self._zone_edge(j, d) + self._zone_edge(j + 1, d))
                                    for j, d in zip(np.searchsorted(
                                        0.5 * (self.a_sets[:-1] + self.a_sets[1:]),
                                        self.a_pairs), self.delta_pairs, strict=True)])
        self._interpolants()

    @classmethod
    def from_model(cls, model, tau: float, w: float, sigma0: float, a_max: float = 0.5,
                   a_min: float | None = None, knot_stride: int = 3):
        """From an IndentationModel (frictionless) at tau, w and the Dugdale stress sigma0."""
        return cls(AdhesiveContact.from_model(model, tau, a_max, a_min, knot_stride), model, w,
                   sigma0)

    def area_rate(self, a):
        """d(pi a^2)/da: the interface energy -w is counted on the projected contact disc."""
        return 2.0 * np.pi * a

    def _solve_pairs(self) -> None:
        """Equilibrium in a on adjacent sets: dF/da|delta = 0 (Maugis: no edge singularity).

        The interface energy is continuous across the contact edge (-w in contact, -sigma0
        (h0 - h) -> -w as h -> 0 in the zone), so dPi/da|delta is the elastic release rate
        alone, ~K_I^2 >= 0, and equilibrium is its double root K_I = 0: the minimum over delta,
        where its delta-derivative, dF/da|delta, vanishes. On the pair (the JKR part smooth, the
        remainder differenced): (F^R_k+1 - F^R_k)/(a_k+1 - a_k) + K'(a) s = 0, by brentq in
        delta from Maugis' paraboloid depth.
        """
        from scipy.optimize import brentq

        lin = self.lin
        a = self.a_sets
        am = 0.5 * (a[:-1] + a[1:])
        da = np.diff(a)
        dK, d1 = lin.dK(am), lin.delta1(am)
        guess = self.start_depth(am)
        npair = am.size
        d_ex, F_ex, U_ex = (np.full(npair, np.nan) for _ in range(3))
        cache: dict = {}

        def ev(j, d):
            """(h, dh/ddelta) of pair j at d: dPi/da|delta and dF/da|delta."""
            if (j, d) not in cache:
                R0, FR0 = self.remainder(j, d)
                closed = self._closed
                R1, FR1 = self.remainder(j + 1, d)
                cache[(j, d)] = (R0, FR0, R1, FR1, closed or self._closed)
            R0, FR0, R1, FR1, _ = cache[(j, d)]
            sj = d - d1[j]
            return ((R1 - R0) / da[j] + 0.5 * dK[j] * sj * sj - self.w * 2 * np.pi * am[j],
                    (FR1 - FR0) / da[j] + dK[j] * sj)

        for j in range(npair):
            step = 0.05 * max(abs(guess[j]), 1e-3 * am[j])
            try:
                lo, hi = guess[j] - step, guess[j] + step
                for _ in range(40):
                    g_lo = ev(j, lo)[1]
                    try:
                        g_hi = ev(j, hi)[1]
                    except NoStateError:      # too deep: no zone edge; come back up
                        hi = 0.5 * (hi + max(lo, guess[j]))
                        continue
                    if g_lo < 0 < g_hi:
                        break
                    if g_lo >= 0:
                        lo -= step
                    else:
                        hi += step
                    step *= 1.5
                else:
                    raise NoStateError("no bracket")
                d = brentq(lambda x, j=j: ev(j, x)[1], lo, hi, xtol=1e-13, rtol=1e-12)
                if ev(j, d)[0] < -1e-2 * self.w * 2 * np.pi * am[j]:
                    # the zone is not resolved (it carries less than w): the JKR-like
                    # lower root of dPi/da = 0
                    lo = d - step
                    while ev(j, lo)[0] < 0:
                        lo -= step
                    d = brentq(lambda x, j=j: ev(j, x)[0], lo, d, xtol=1e-13, rtol=1e-12)
            except NoStateError:
                self.notes.append(f"no cohesive equilibrium found at a = {am[j]:.3g} r")
                continue
            R0, FR0, R1, FR1, closed = cache[(j, d)]
            if closed:
                self.notes.append(f"the cohesive edge is closed at the equilibrium found at "
                                  f"a = {am[j]:.3g} r: dropped")
                continue
            d_ex[j] = d
            F_ex[j] = float(lin.force(am[j], d)) + 0.5 * (FR0 + FR1)
            U_ex[j] = float(lin.energy(am[j], d)) + 0.5 * (R0 + R1)
        ok = np.isfinite(d_ex)
        self.a_pairs = am[ok]
        self.delta_pairs, self.force_pairs, self.energy_pairs = d_ex[ok], F_ex[ok], U_ex[ok]
        self.lin_delta_pairs, self.lin_force_pairs = lin.curve(self.a_pairs, self.w)

    def start_depth(self, am):
        """Maugis' paraboloid depth at the mid-radii (a start close to the sphere's answer)."""
        from ..reference_adhesion import maugis_dugdale_from_a

        return maugis_dugdale_from_a(am, 1.0, 1.0, self.w, self.sigma0)[1]

    def _load(self, lo: float, hi: float) -> np.ndarray:
        """q_i = integral over [lo, hi] of N_i 2 pi rho d rho (unit traction), all nodes."""
        e0 = int(np.searchsorted(self._x[:, 2], lo))
        e1 = int(np.searchsorted(self._x[:, 0], hi)) + 1
        x0, x2 = self._x[:, 0], self._x[:, 2]
        a, b = np.maximum(x0, lo), np.minimum(x2, hi)
        e = np.arange(e0, min(e1, x0.size))
        e = e[b[e] > a[e]]
        q = np.zeros(self.rho.size + 1)
        if e.size:
            rq = 0.5 * (a[e, None] + b[e, None]) + 0.5 * (b - a)[e, None] * _GX
            wq = 0.5 * (b - a)[e, None] * _GW * 2.0 * np.pi * rq
            N = _shape((rq - x0[e, None]) / (x2 - x0)[e, None])          # (ne, nq, 3)
            np.add.at(q, self._nodes[e], np.einsum("eq,eqa->ea", wq, N))
        return q[:-1]

    def _value(self, wv: np.ndarray, x: float) -> float:
        """w at radius x by the P2 interpolation."""
        e = int(np.clip(np.searchsorted(self._x[:, 2], x), 0, self._x.shape[0] - 1))
        x0, x2 = self._x[e, 0], self._x[e, 2]
        ww = np.append(wv, 0.0)[self._nodes[e]]
        return float(_shape((x - x0) / (x2 - x0)) @ ww)

    def _state(self, j: int, d: float, c: float):
        """(w, tied forces, load q) of set j at depth d with the zone [a_j, c]."""
        k = int(self.n_tied[j])
        if k not in self._cho:
            self._cho[k] = sla.cho_factor(self.G[:k, :k])
        q = self._load(self.a_sets[j], c)
        nz = np.nonzero(q)[0]
        Gp = -self.sigma0 * (self.G[:, nz] @ q[nz])
        fS = sla.cho_solve(self._cho[k], d - self.gap[:k] - Gp[:k])
        return Gp + self.G[:, :k] @ fS, fS, q

    def _gap_at(self, j, d, c):
        wv = self._state(j, d, c)[0]
        return 1.0 - np.sqrt(1.0 - c * c) - d + self._value(wv, c)

    def _zone_edge(self, j: int, d: float) -> float:
        """Outer radius c of the zone: the first root of h(c) = h0 beyond a_j.

        h(c) - h0 starts at -h0 (the gap closes at the contact edge), rises with the opening
        outside the contact, and falls again where a wide zone pulls the surface back: the
        first sign change on a geometric scan of c - a_j, then brentq.
        """
        from scipy.optimize import brentq

        a = self.a_sets[j]
        f = lambda c: self._gap_at(j, d, c) - self.h0  # noqa: E731
        self._closed = False
        c0 = self._c_last.get(j)
        if c0 is not None and c0 > a:    # near the last edge of this set: a local bracket
            lo, hi = a + 0.8 * (c0 - a), min(a + 1.25 * (c0 - a), 0.995)
            if f(lo) < 0 < f(hi):
                c = brentq(f, lo, hi, xtol=1e-14, rtol=1e-12)
                self._c_last[j] = c
                return c
        c = self._zone_scan(j, d, f, a)
        if c > a:
            self._c_last[j] = c
        return c

    def _zone_scan(self, j, d, f, a):
        from scipy.optimize import brentq

        if f(a) >= 0:     # the gap at the set's radius already exceeds h0: no zone resolved
            return a
        c_prev = a
        for x in np.geomspace(1e-7, 4.0, 60):
            c = min(a * (1.0 + x), 0.995)
            if f(c) > 0:
                return brentq(f, c_prev, c, xtol=1e-14, rtol=1e-12)
            c_prev = c
            if c >= 0.995:
                break
        # the gap never reaches h0: the edge is closed at this depth (a compressive edge a
        # zone cannot open); no zone, the JKR state of the set (flagged: not an equilibrium)
        self._closed = True
        return a

    def remainder(self, j: int, d: float) -> tuple[float, float]:
        """(R, F^R): Pi_k - (U_lin,k - w pi a_k^2) and F_k - (K_k d - b_k) of set j at d."""
        c = self._zone_edge(j, d)
        wv, fS, q = self._state(j, d, c)
        a = self.a_sets[j]
        k = fS.size
        f = -self.sigma0 * q
        f[:k] += fS
        Az = np.pi * (c * c - a * a)
        int_g = Az - 2.0 * np.pi / 3.0 * ((1 - a * a) ** 1.5 - (1 - c * c) ** 1.5)
        Pi = (0.5 * f @ wv - self.w * np.pi * a * a - self.sigma0 * self.h0 * Az
              + self.sigma0 * (q @ wv + int_g - d * Az))
        F = fS.sum() - self.sigma0 * Az
        return (Pi - (0.5 * self.K[j] * d * d - self.b[j] * d + self.c[j])
                + self.w * np.pi * a * a, F - (self.K[j] * d - self.b[j]))
