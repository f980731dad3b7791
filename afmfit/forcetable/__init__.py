"""The force table: F / F_Sneddon as a function of (tau, delta/r), per nu and contact condition.

Schema (HDF5, version 1; docs/table.md has the full description):

    /                      attrs: schema = "afmfit-force-table", schema_version = 1,
                           afmfit_version, created, command_line, build_wall_time_s,
                           content_hash (sha256 of every array), accuracy (measured, relative),
                           model (what the numbers are), tau_min, tau_max, delta_min, delta_max
    /tau                   (n_tau,)   tau = t / (r E*), log-spaced
    /delta_over_r          (n_delta,) delta / r, log-spaced
    /slices/<name>/log_ratio   (n_tau, n_delta) ln(F / F_Sneddon(delta, r, E*))
                    attrs: nu, contact, settings (JSON: solver settings and plan per slice),
                           check_max_error (mid-cell interpolation vs direct solves),
                           sneddon_edge_error (t = 0 edge vs Sneddon), build_s
    /adhesive/<name>/...   optional: the adhesive contact functions of each frictionless
                           group (afmfit.forcetable.adhesive; not in content_hash, own hash)

Interpolation is a bicubic spline of ln(F/F_Sneddon) against (ln tau, ln delta/r): smooth, with
derivatives, vectorised. Below tau_min the t = 0 limit plus its first-order correction
in tau (taken from the table's first column) is used where its second-order remainder is within
the table's accuracy; above tau_max the membrane asymptote where its error estimate is. Every
other request outside the grid is an OutOfRangeError naming the range.

Reading never imports scikit-fem; h5py is imported only to read or write a file.
"""

from __future__ import annotations

import bisect
import hashlib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import OutOfRangeError, TableError
from ..tip import UNIT_SPHERE
from .analytic import (
    _HERMITE,
    _horner,
    _horner_value,
    _membrane_log_ratio_grad,
    not_a_knot_slopes,
    sneddon_log_ratio,
)

#: the tip shape the table is computed for, in units of r (its ``tip`` attribute)
TIP = UNIT_SPHERE

SCHEMA = "afmfit-force-table"
SCHEMA_VERSION = 1
DEFAULT_TABLE_NAME = "afmfit_default_table.h5"
#: second-order coefficient of the small-tau expansion: |R - (1 + tau S1)| ~ C2 share^2
#: (benchmarks/planner_study.py, part d)
SECOND_ORDER_C2 = 0.3


def _hertz_unit(x, scale):
    """The tip's small-depth force scale C x^n (sphere: (4/3) x^1.5; scale E* r^2, x delta/r)."""
    return TIP.unit_small_depth_force(x, scale)


def _force_and_parts(delta, x, S, Sx, L, Lt, Ld, r, E, E_star, t, wrt):
    """(F, dF/ddelta, {p: dF/dp}) from Sneddon's ratio (S, dS/d ln x) and the table's
    (ln R, d ln R/d ln tau, d ln R/d ln x) at x = delta/r: the last step of
    :meth:`ForceTable.force_grad`, shared with :mod:`afmfit.forcetable.stacked` (r, E, E*,
    t scalars or one per depth; the same operations either way)."""
    F = _hertz_unit(x, E_star * r * r) * np.exp(S + L)
    Lx = 1.5 + Sx + Ld
    parts = {}
    for p in wrt:
        if p == "E":
            parts[p] = F / E * (1.0 - Lt)
        elif p == "t":
            tt = np.asarray(t, dtype=float)
            with np.errstate(divide="ignore", invalid="ignore"):
                parts[p] = np.where(tt > 0, F * Lt / tt, np.nan)
        elif p == "r":
            parts[p] = F / r * (2.0 - Lx - Lt)
        else:
            raise OutOfRangeError(f"force_grad: no derivative with respect to {p!r}")
    return F, F * Lx / delta, parts


def default_table_path() -> Path:
    """The force table ``fit`` and ``simulate --model table`` use when none is given.

    Returns
    -------
    Path
        ``$AFMFIT_TABLE`` when set, else the table shipped inside the package
        (``afmfit/data/afmfit_default_table.h5``, found through :mod:`importlib.resources`, so
        wheel, sdist and editable installs find the same file; ``precomputed/`` in the
        repository links to it).
    """
    env = os.environ.get("AFMFIT_TABLE")
    if env:
        return Path(env)
    from importlib.resources import files

    return Path(str(files("afmfit") / "data" / DEFAULT_TABLE_NAME))


def slice_name(nu: float, contact: str) -> str:
    return f"nu={nu:.6g},{contact}"


def content_hash(tau, delta, slices: dict) -> str:
    h = hashlib.sha256()
    for arr in (tau, delta):
        h.update(np.ascontiguousarray(arr, dtype="<f8").tobytes())
    for name in sorted(slices):
        h.update(name.encode())
        h.update(np.ascontiguousarray(slices[name], dtype="<f8").tobytes())
    return h.hexdigest()


@dataclass
class TableSlice:
    nu: float
    contact: str
    log_ratio: np.ndarray
    attrs: dict = field(default_factory=dict)
    _spline: object = None
    _cells: object = None       # bicubic coefficients per grid cell (see ForceTable._cells)
    _cells16: object = None     # the same, by coefficient (ForceTable._cells_by_coefficient)


class ForceTable:
    """A loaded force table (see module docstring). SI units at the interface."""

    def __init__(self, path, tau, delta, slices: dict, attrs: dict):
        self.path = str(path)
        self.tau = np.asarray(tau, dtype=float)
        self.delta = np.asarray(delta, dtype=float)
        self.slices = slices
        self.attrs = attrs
        self.content_hash = attrs.get("content_hash", "")
        self.accuracy = float(attrs.get("accuracy", np.nan))
        self._lt = np.log(self.tau)
        self._lt_list = self._lt.tolist()
        self._ld = np.log(self.delta)
        self._dY = np.diff(self._ld)  # the delta cells' widths in ln(delta/r)
        self._slices_cache: dict = {}
        self._slopes = None     # (D_tau, D_delta) of not_a_knot_slopes, for the cells

    @classmethod
    def default(cls) -> ForceTable:
        """The default table: ``$AFMFIT_TABLE``, else the one shipped inside the package.

        Returns
        -------
        ForceTable
            Loaded and validated (cached).

        Raises
        ------
        TableError
            A missing, truncated, corrupted, foreign or newer-schema file.
        """
        return load_table(None)

    @classmethod
    def load(cls, path) -> ForceTable:
        """The table in the HDF5 file `path` (see :func:`load_table`)."""
        return load_table(path)

    # ---- lookup -------------------------------------------------------------------------
    def contacts(self) -> list:
        return sorted({s.contact for s in self.slices.values()})

    def _slices_for(self, nu: float, contact: str) -> list[tuple[TableSlice, float]]:
        """Slices and weights for (nu, contact): linear in nu between stored slices.

        A slice stored with attrs['nu_independent'] (frictionless, linear tension: nu enters
        only through E*) serves every nu.
        """
        key = (float(nu), contact)
        hit = self._slices_cache.get(key)
        if hit is not None:
            return hit
        out = self._slices_for_uncached(float(nu), contact)
        self._slices_cache[key] = out
        return out

    def _slices_for_uncached(self, nu: float, contact: str) -> list[tuple[TableSlice, float]]:
        cands = [s for s in self.slices.values() if s.contact == contact]
        if not cands:
            raise OutOfRangeError(f"the table {self.path} has no {contact!r} contact; it has "
                                  f"{', '.join(self.contacts())}")
        indep = [s for s in cands if s.attrs.get("nu_independent")]
        if indep:
            return [(indep[0], 1.0)]
        nus = np.array(sorted(s.nu for s in cands))
        by_nu = {s.nu: s for s in cands}
        if nu < nus[0] - 1e-12 or nu > nus[-1] + 1e-12:
            raise OutOfRangeError(f"nu = {nu:g} is outside the table's {contact} range "
                                  f"[{nus[0]:g}, {nus[-1]:g}] ({self.path})")
        j = int(np.clip(np.searchsorted(nus, nu), 1, len(nus) - 1)) if len(nus) > 1 else 0
        if len(nus) == 1 or abs(nu - nus[j]) < 1e-12:
            return [(by_nu[nus[j]], 1.0)]
        lo, hi = nus[j - 1], nus[j]
        w = (nu - lo) / (hi - lo)
        return [(by_nu[lo], 1.0 - w), (by_nu[hi], w)]

    def _spline(self, sl: TableSlice):
        """FITPACK's interpolating bicubic spline of a slice: the reference the cells are
        checked against (tests, benchmarks/table_speed.py); fitting never calls it."""
        if sl._spline is None:
            from scipy.interpolate import RectBivariateSpline

            sl._spline = RectBivariateSpline(self._lt, self._ld, sl.log_ratio, kx=3, ky=3)
        return sl._spline

    def _cells(self, sl: TableSlice) -> np.ndarray:
        """Bicubic coefficients of the spline on every grid cell, (n_tau-1, n_delta-1, 4, 4).

        Each grid cell lies inside one polynomial piece of the interpolating bicubic spline
        (not-a-knot, as FITPACK's), so the bicubic Hermite interpolant of its corner values and
        derivatives (f, f_tau, f_delta, f_tau_delta, in the logarithms; the derivatives from
        :func:`not_a_knot_slopes`, numpy only) *is* the spline there (tests/test_forcetable.py:
        to 1e-10 of ``RectBivariateSpline``). Evaluating it costs a few array operations per
        point instead of a FITPACK call, and reading a table never imports scipy.
        """
        if sl._cells is None:
            if self._slopes is None:
                self._slopes = (not_a_knot_slopes(self._lt), not_a_knot_slopes(self._ld))
            Dx, Dy = self._slopes
            X, Y = self._lt, self._ld
            hx = np.diff(X)[:, None]
            hy = np.diff(Y)[None, :]
            f = sl.log_ratio
            fx = Dx @ f
            fy, fxy = f @ Dy.T, fx @ Dy.T
            F = np.empty((X.size - 1, Y.size - 1, 4, 4))
            for a, (ia, sa) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
                for b, (jb, sb) in enumerate(((0, 0), (1, 0), (0, 1), (1, 1))):
                    src = (f, fy, fx, fxy)[2 * sa + sb]
                    val = src[ia:ia + X.size - 1, jb:jb + Y.size - 1]
                    F[:, :, a, b] = val * (hx if sa else 1.0) * (hy if sb else 1.0)
            sl._cells = np.einsum("ab,ijbc,dc->ijad", _HERMITE, F, _HERMITE)
        return sl._cells

    def _cells_by_coefficient(self, sl: TableSlice) -> np.ndarray:
        """:meth:`_cells` as (16, n_cells), coefficient c_ab in row 4a + b: gathering a
        column per point leaves each coefficient a contiguous vector (long ufunc loops)."""
        if sl._cells16 is None:
            sl._cells16 = np.ascontiguousarray(self._cells(sl).reshape(-1, 16).T)
        return sl._cells16

    def _cell_grad(self, sl, lt, ld, mixed: bool = False):
        """(ln R, d/d ln tau, d/d ln delta) at points (lt, ld) inside the tau range, from the
        cell polynomials (each point its own cell); below delta_min linear in ln delta.
        `mixed`: also d²/d ln tau d ln delta (the extension below tau_min needs it).

        Each point's 16 coefficients are gathered in one ``take`` and summed by Horner's
        rule, in s (tau) then u (delta), instead of power matrices and einsum over (n, 4)
        rows (ten stacked curves' force and gradient 430 instead of 616 µs,
        benchmarks/table_speed.py); the same polynomials, so equal to rounding."""
        X, Y = self._lt, self._ld
        i = np.minimum(np.maximum(np.searchsorted(X, lt) - 1, 0), X.size - 2)
        ldc = np.minimum(np.maximum(ld, Y[0]), Y[-1])
        j = np.minimum(np.maximum(np.searchsorted(Y, ldc) - 1, 0), Y.size - 2)
        hx = X[i + 1] - X[i]
        hy = Y[j + 1] - Y[j]
        s = (lt - X[i]) / hx
        u = (ldc - Y[j]) / hy
        # (16, n): coefficient c_ab of each point's cell in row 4a + b
        A = self._cells_by_coefficient(sl).take(i * (Y.size - 1) + j, axis=1)
        # the u-polynomial's coefficients at s and their d/d ln tau, (4, n) each
        SA = ((A[12:16] * s + A[8:12]) * s + A[4:8]) * s + A[0:4]
        dSA = ((3.0 * A[12:16] * s + 2.0 * A[8:12]) * s + A[4:8]) / hx
        L, Lu = _horner(SA, u)
        Lt, Ltu = _horner(dSA, u)
        Ld = Lu / hy
        below = ld < Y[0]
        if below.any():
            ext = ld[below] - Y[0]
            L[below] += Ld[below] * ext
            Lt[below] += Ltu[below] / hy[below] * ext
        if mixed:
            return L, Lt, Ld, Ltu / hy
        return L, Lt, Ld

    def _tau_cell(self, tau: float):
        """(i, powers of s, their d/d ln tau) of one tau inside the grid: its cell i in ln
        tau and s, its position there in [0, 1]."""
        lt = math.log(tau)
        X = self._lt
        # bisect_left on the grid's floats is searchsorted's index (side "left") without
        # numpy's dispatch for one value (the fits evaluate the table tens of times a curve)
        i = min(max(bisect.bisect_left(self._lt_list, lt) - 1, 0), X.size - 2)
        hx = X[i + 1] - X[i]
        sx = (lt - X[i]) / hx
        return (i, np.array([1.0, sx, sx * sx, sx * sx * sx]),
                np.array([0.0, 1.0, 2.0 * sx, 3.0 * sx * sx]) / hx)

    def _delta_cells(self, d):
        """(ln delta, cell j, its width, the position u in it, below delta_min) of each
        depth delta/r in `d` (clamped to the grid; below it the caller extends linearly)."""
        Y = self._ld
        ld = np.log(d)
        ldc = np.minimum(np.maximum(ld, Y[0]), Y[-1])  # np.clip, without its wrapper's cost
        j = np.minimum(np.maximum(Y.searchsorted(ldc) - 1, 0), Y.size - 2)
        hy = self._dY.take(j)  # Y[j + 1] - Y[j]
        return ld, j, hy, (ldc - Y.take(j)) / hy, ld < Y[0]

    def _scalar_tau_grad(self, d, tau: float, nu: float, contact: str, need_lt: bool,
                         need_ld: bool = True):
        """(ln R, d ln R/d ln tau or None, d ln R/d ln delta or None) for one tau inside the
        grid (ln R by the same operations whichever derivatives are asked for)."""
        if d.ndim != 1:
            out = self._scalar_tau_grad(d.reshape(-1), tau, nu, contact, need_lt, need_ld)
            return tuple(None if a is None else a.reshape(d.shape) for a in out)
        Y = self._ld
        i, pw, dpw = self._tau_cell(tau)
        ld, j, hy, u, below = self._delta_cells(d)
        slices = self._slices_for(nu, contact)
        if len(slices) == 1 and slices[0][1] == 1.0:  # one slice (frictionless): no sums
            A = self._cells(slices[0][0])[i]             # (n_delta-1, 4, 4)
            C = (pw @ A).T                               # coefficients in u per delta cell
            if need_ld:
                L, dv = _horner(C.take(j, axis=1), u)
                Ld = dv / hy
            else:  # ln R alone (the force): _horner's value without its derivative
                L, Ld = _horner_value(C.take(j, axis=1), u), None
            Lt = None
            if need_lt:
                Ct = (dpw @ A).T
                Lt = _horner_value(Ct.take(j, axis=1), u)
            if below.any():
                ext = ld[below] - Y[0]
                h0 = Y[1] - Y[0]
                L[below] += (C[1, 0] / h0) * ext
                if need_lt:
                    Lt[below] += (Ct[1, 0] / h0) * ext
            return L, Lt, Ld
        L = np.zeros(d.shape)
        Ld = np.zeros(d.shape)
        Lt = np.zeros(d.shape) if need_lt else None
        for sl, w in slices:
            A = self._cells(sl)[i]                       # (n_delta-1, 4, 4)
            C = (pw @ A).T                               # coefficients in u per delta cell
            v, dv = _horner(C.take(j, axis=1), u)
            L += w * v
            Ld += w * dv / hy
            if need_lt:
                Ct = (dpw @ A).T
                Lt += w * _horner_value(Ct.take(j, axis=1), u)
            if below.any():
                ext = ld[below] - Y[0]
                h0 = Y[1] - Y[0]
                L[below] += w * (C[1, 0] / h0) * ext
                if need_lt:
                    Lt[below] += w * (Ct[1, 0] / h0) * ext
        return L, Lt, Ld

    def _checked_depths(self, delta_over_r):
        d = np.asarray(delta_over_r, dtype=float)
        if d.size and d.max() > self.delta[-1] * (1 + 1e-9):
            self._checked(d, 0.0)
        return d

    def _checked(self, delta_over_r, tau):
        d = np.asarray(delta_over_r, dtype=float)
        t = np.asarray(tau, dtype=float)
        d, t = np.broadcast_arrays(d, t)
        if d.size and d.max() > self.delta[-1] * (1 + 1e-9):
            raise OutOfRangeError(f"delta/r up to {d.max():.3g} is beyond the table's "
                                  f"delta/r <= {self.delta[-1]:.3g} ({self.path}); fit a "
                                  "shallower range (--range) or build a deeper table")
        if t.size and not (t.min() >= 0 and np.isfinite(t.max())):
            raise OutOfRangeError("tau must be finite and >= 0")
        return d, t

    def log_ratio(self, delta_over_r, tau, nu: float = 0.5, contact: str = "frictionless"):
        """ln(F / F_Sneddon) at (delta/r, tau); arrays broadcast. Outside the grid see module
        docstring."""
        if np.ndim(tau) == 0 and self.tau[0] <= tau <= self.tau[-1]:
            d = self._checked_depths(delta_over_r)
            return self._scalar_tau_grad(d, float(tau), nu, contact, False, False)[0]
        d, t = self._checked(delta_over_r, tau)
        out = np.zeros(d.shape)
        for sl, w in self._slices_for(nu, contact):
            out += w * self._slice_log_ratio(sl, d, t)
        return out

    def log_ratio_grad(self, delta_over_r, tau, nu: float = 0.5,
                       contact: str = "frictionless"):
        """(ln R, d ln R/d ln tau, d ln R/d ln(delta/r)), R = F/F_Sneddon; arrays broadcast.

        On the grid, and on its linear extension below delta_min, the derivatives are the
        spline's own (exact for the interpolant); below tau_min those of the first-order
        extension (:meth:`_first_order`), above tau_max the membrane asymptote's (analytic).
        d ln R/d ln tau is 0 at tau = 0.
        """
        if np.ndim(tau) == 0 and self.tau[0] <= tau <= self.tau[-1]:
            d = self._checked_depths(delta_over_r)
            return self._scalar_tau_grad(d, float(tau), nu, contact, True)
        d, t = self._checked(delta_over_r, tau)
        L, Lt, Ld = np.zeros(d.shape), np.zeros(d.shape), np.zeros(d.shape)
        for sl, w in self._slices_for(nu, contact):
            a, b, c = self._slice_grad(sl, d, t)
            L += w * a
            Lt += w * b
            Ld += w * c
        return L, Lt, Ld

    def _slice_grad(self, sl, d, t):
        L, Lt, Ld = np.empty(d.shape), np.zeros(d.shape), np.empty(d.shape)
        inside = (t >= self.tau[0]) & (t <= self.tau[-1])
        if np.any(inside):
            # on the grid, and below delta_min its linear extension in ln delta (as in
            # _slice_log_ratio): the cell polynomials at each point's own tau
            a, b, c = self._cell_grad(sl, np.log(t[inside]), np.log(d[inside]))
            L[inside], Lt[inside], Ld[inside] = a, b, c
        high = t > self.tau[-1]
        if np.any(high):  # the membrane asymptote: analytic derivatives, one solve
            L[high], Lt[high], Ld[high] = self._membrane(d[high], t[high])
        low = ~inside & ~high  # tau < tau_min (_checked: tau is finite and >= 0)
        if np.any(low):
            L[low], Lt[low], Ld[low] = self._first_order(sl, d[low], t[low], grad=True)
        return L, Lt, Ld

    def _first_order(self, sl, d, t, grad: bool = False):
        """Below tau_min: the t = 0 limit and its first-order term in tau
        (:func:`~afmfit.forcetable.small_tau.first_order`)."""
        from .small_tau import first_order

        return first_order(self, sl, d, t, grad)

    def _slice_log_ratio(self, sl, d, t):
        out = np.empty(d.shape)
        inside = (t >= self.tau[0]) & (t <= self.tau[-1])
        if np.any(inside):
            # on the grid, and below delta_min ln R extended linearly in ln delta (power law)
            out[inside] = self._cell_grad(sl, np.log(t[inside]),
                                          np.log(np.maximum(d[inside], 1e-300)))[0]
        low = t < self.tau[0]
        if np.any(low):  # first-order in tau: R = 1 + tau S1(delta), S1 from the first column
            out[low] = self._first_order(sl, d[low], t[low])
        high = t > self.tau[-1]
        if np.any(high):
            out[high] = self._membrane(d[high], t[high])[0]
        return out

    def _membrane(self, dd, tt):
        """Above tau_max: (ln R, d ln R/d ln tau, d ln R/d ln delta) of the membrane
        asymptote, or OutOfRangeError where its error estimate exceeds the accuracy."""
        L, Lt, Ld, err = _membrane_log_ratio_grad(dd, tt)
        if np.any(~(err <= max(self.accuracy, 1e-3))):
            raise OutOfRangeError(
                f"tau = {tt.max():.3g} is above the table's tau_max = {self.tau[-1]:.3g} "
                "and the membrane asymptote is not accurate enough there; the table covers "
                f"tau in [{self.tau[0]:.3g}, {self.tau[-1]:.3g}] ({self.path})")
        return L, Lt, Ld

    def force(self, delta, r, E, t, nu: float = 0.5, contact: str = "frictionless"):
        """Indentation force (N) at depth delta (m) for tip radius r (m), Young's modulus E
        (Pa), surface tension t (N/m), Poisson's ratio nu; F = 0 for delta <= 0.

        F = F_Hertz(delta) exp(S(delta/r) + ln R), S = ln(F_Sneddon/F_Hertz) from
        :func:`sneddon_log_ratio` (a spline, 1e-10 of the exact Sneddon force).
        """
        delta = np.asarray(delta, dtype=float)
        E_star = E / (1.0 - nu * nu)
        tau = t / (r * E_star)
        pos = delta > 0
        if pos.all():
            x = delta / r
            return _hertz_unit(x, E_star * r * r) * np.exp(
                sneddon_log_ratio(x)[0] + self.log_ratio(x, tau, nu, contact))
        out = np.zeros(delta.shape)
        if np.any(pos):
            x = delta[pos] / r
            out[pos] = _hertz_unit(x, E_star * r * r) * np.exp(
                sneddon_log_ratio(x)[0] + self.log_ratio(x, tau, nu, contact))
        return out

    def force_grad(self, delta, r, E, t, nu: float = 0.5, contact: str = "frictionless",
                   wrt=("E",)):
        """F [N] and its derivatives at depths delta > 0 [m] (see :meth:`force`).

        Returns ``(F, dF/ddelta [N/m], {p: dF/dp})`` for p in `wrt` (a subset of E, t, r;
        SI). With x = delta/r, tau = t/(r E*) and ln F = ln E* + 2 ln r + ln Phi_S(x) + ln R:
        d ln F/d ln E = 1 − L_tau, d ln F/d ln t = L_tau, d ln F/d ln r = 2 − L_x − L_tau,
        where L_tau = d ln R/d ln tau and L_x = d ln F/d ln x = 3/2 + dS/d ln x + d ln R/d ln x.
        """
        delta = np.asarray(delta, dtype=float)
        if not np.all(delta > 0):
            raise OutOfRangeError("force_grad needs depths delta > 0")
        E_star = E / (1.0 - nu * nu)
        tau = t / (r * E_star)
        x = delta / r
        S, Sx = sneddon_log_ratio(x)
        L, Lt, Ld = self.log_ratio_grad(x, tau, nu, contact)
        return _force_and_parts(delta, x, S, Sx, L, Lt, Ld, r, E, E_star, t, wrt)

    def describe(self) -> str:
        return (f"{self.path} (sha256 {self.content_hash[:12]}, tau in [{self.tau[0]:.3g}, "
                f"{self.tau[-1]:.3g}], delta/r in [{self.delta[0]:.3g}, {self.delta[-1]:.3g}], "
                f"accuracy {self.accuracy:.2g})")


#: force_grad takes arrays of E, t, r (one per depth): fitting's batched re-fits use that
ForceTable.force_grad.array_params = True

_CACHE: dict = {}


def load_table(path=None) -> ForceTable:
    """Read and validate a force table (cached by path and modification time).

    Parameters
    ----------
    path : path, optional
        The HDF5 file; default the shipped table (:func:`default_table_path`).

    Returns
    -------
    ForceTable

    Raises
    ------
    TableError
        One line for anything wrong: missing file, not a table, a newer schema, a table for
        another tip, inconsistent arrays or a content hash that does not match.
    """
    p = Path(path) if path is not None else default_table_path()
    key = (str(p.resolve()) if p.exists() else str(p), p.stat().st_mtime if p.exists() else 0)
    if key in _CACHE:
        return _CACHE[key]
    if not p.exists():
        raise TableError(f"no force table at {p}: build one with 'afmfit build-table --out {p}'"
                         " or pass --table PATH")
    try:
        import h5py

        with h5py.File(p, "r") as f:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            if attrs.get("schema") != SCHEMA:
                raise TableError(f"{p} is not an afmfit force table (no '{SCHEMA}' schema "
                                 "attribute)")
            tip = str(attrs.get("tip", TIP.name))  # tables without the attribute: the sphere
            if tip != TIP.name:
                raise TableError(f"{p} is a force table for a '{tip}' tip; this afmfit reads "
                                 f"'{TIP.name}' tables only")
            ver = int(attrs.get("schema_version", -1))
            if ver > SCHEMA_VERSION:
                raise TableError(f"{p} has table schema {ver}, newer than this afmfit "
                                 f"({__version__}) reads ({SCHEMA_VERSION}): upgrade afmfit")
            if ver < 1:
                raise TableError(f"{p} has an invalid schema version {ver}")
            tau = f["tau"][()]
            delta = f["delta_over_r"][()]
            slices = {}
            for name, g in f["slices"].items():
                a = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in g.attrs.items()}
                lr = g["log_ratio"][()]
                slices[name] = TableSlice(nu=float(a["nu"]), contact=str(a["contact"]),
                                          log_ratio=lr, attrs=a)
    except TableError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise TableError(f"cannot read the force table {p}: it is truncated or corrupted "
                         f"({type(exc).__name__}: {str(exc)[:120]}); rebuild it with "
                         "'afmfit build-table'") from None
    _validate(p, tau, delta, slices, attrs)
    tab = ForceTable(p, tau, delta, slices, attrs)
    _CACHE[key] = tab
    return tab


def _validate(p, tau, delta, slices, attrs):
    def bad(msg):
        raise TableError(f"the force table {p} is corrupted: {msg}; rebuild it with "
                         "'afmfit build-table'")

    if tau.ndim != 1 or delta.ndim != 1 or tau.size < 4 or delta.size < 4:
        bad("its axes are malformed")
    if np.any(np.diff(tau) <= 0) or np.any(np.diff(delta) <= 0) or tau[0] <= 0 or delta[0] <= 0:
        bad("its axes are not increasing and positive")
    if not slices:
        bad("it holds no slice")
    for name, s in slices.items():
        if s.log_ratio.shape != (tau.size, delta.size) or not np.all(np.isfinite(s.log_ratio)):
            bad(f"slice {name} has the wrong shape or non-finite values")
    h = content_hash(tau, delta, {n: s.log_ratio for n, s in slices.items()})
    if h != attrs.get("content_hash"):
        bad("its content hash does not match its data")
