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

Interpolation is a bicubic spline of ln(F/F_Sneddon) against (ln tau, ln delta/r): smooth, with
derivatives, vectorised. Below tau_min the t = 0 limit plus its first-order correction
in tau (taken from the table's first column) is used where its second-order remainder is within
the table's accuracy; above tau_max the membrane asymptote where its error estimate is. Every
other request outside the grid is an OutOfRangeError naming the range.

Reading never imports scikit-fem; h5py is imported only to read or write a file.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from . import reference as ref
from .errors import OutOfRangeError, TableError

SCHEMA = "afmfit-force-table"
SCHEMA_VERSION = 1
DEFAULT_TABLE_NAME = "afmfit_default_table.h5"
#: second-order coefficient of the small-tau expansion: |R - (1 + tau S1)| ~ C2 share^2
#: (benchmarks/planner_study.py, part d)
SECOND_ORDER_C2 = 0.3


def default_table_path() -> Path:
    """$AFMFIT_TABLE, else precomputed/afmfit_default_table.h5 beside the package."""
    env = os.environ.get("AFMFIT_TABLE")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parent
    for cand in (here / "precomputed" / DEFAULT_TABLE_NAME,
                 here.parent / "precomputed" / DEFAULT_TABLE_NAME):
        if cand.exists():
            return cand
    return here.parent / "precomputed" / DEFAULT_TABLE_NAME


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
        self._ld = np.log(self.delta)

    # ---- lookup -------------------------------------------------------------------------
    def contacts(self) -> list:
        return sorted({s.contact for s in self.slices.values()})

    def _slices_for(self, nu: float, contact: str) -> list[tuple[TableSlice, float]]:
        """Slices and weights for (nu, contact): linear in nu between stored slices.

        A slice stored with attrs['nu_independent'] (frictionless, linear tension: nu enters
        only through E*) serves every nu.
        """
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
        if sl._spline is None:
            from scipy.interpolate import RectBivariateSpline

            sl._spline = RectBivariateSpline(self._lt, self._ld, sl.log_ratio, kx=3, ky=3)
        return sl._spline

    def log_ratio(self, delta_over_r, tau, nu: float = 0.5, contact: str = "frictionless"):
        """ln(F / F_Sneddon) at (delta/r, tau); arrays broadcast. Outside the grid see module
        docstring."""
        d = np.asarray(delta_over_r, dtype=float)
        t = np.asarray(tau, dtype=float)
        d, t = np.broadcast_arrays(d, t)
        if np.any(d > self.delta[-1] * (1 + 1e-9)):
            raise OutOfRangeError(f"delta/r up to {d.max():.3g} is beyond the table's "
                                  f"delta/r <= {self.delta[-1]:.3g} ({self.path}); fit a "
                                  "shallower range (--range) or build a deeper table")
        if np.any(t < 0) or not np.all(np.isfinite(t)):
            raise OutOfRangeError("tau must be finite and >= 0")
        out = np.zeros(d.shape)
        for sl, w in self._slices_for(nu, contact):
            out += w * self._slice_log_ratio(sl, d, t)
        return out

    def _slice_log_ratio(self, sl, d, t):
        spl = self._spline(sl)
        out = np.empty(d.shape)
        ld = np.log(np.clip(d, self.delta[0], None))
        inside = (t >= self.tau[0]) & (t <= self.tau[-1])
        if np.any(inside):
            out[inside] = spl.ev(np.log(t[inside]), ld[inside])
        low = t < self.tau[0]
        if np.any(low):
            # first-order in tau: R = 1 + tau S1(delta), S1 from the first column
            r0 = np.exp(spl.ev(np.full(low.sum(), self._lt[0]), ld[low]))
            s1 = (r0 - 1.0) / self.tau[0]
            share = t[low] * s1
            bad = SECOND_ORDER_C2 * share ** 2 > self.accuracy
            if np.any(bad):
                raise OutOfRangeError(
                    f"tau = {t[low][bad].max():.3g} is below the table's tau_min = "
                    f"{self.tau[0]:.3g} where the first-order expansion is not within its "
                    f"accuracy {self.accuracy:.2g} ({self.path})")
            out[low] = np.log1p(share)
        high = t > self.tau[-1]
        if np.any(high):
            dd, tt = d[high], t[high]
            err = ref.membrane_halfspace_rel_error(dd, 1.0, 1.0, tt)
            if np.any(~(err <= max(self.accuracy, 1e-3))):
                raise OutOfRangeError(
                    f"tau = {tt.max():.3g} is above the table's tau_max = {self.tau[-1]:.3g} "
                    "and the membrane asymptote is not accurate enough there; the table covers "
                    f"tau in [{self.tau[0]:.3g}, {self.tau[-1]:.3g}] ({self.path})")
            out[high] = np.log(ref.membrane_halfspace_force(dd, 1.0, 1.0, tt)
                               / ref.sneddon_force(dd, 1.0, 1.0))
        below = d < self.delta[0]
        if np.any(below & inside):
            # below the shallowest depth: extend ln R linearly in ln delta (power law)
            b_in = below & inside
            lt = np.log(t[b_in])
            slope = spl.ev(lt, np.full(b_in.sum(), self._ld[0]), dy=1)
            out[b_in] += slope * (np.log(np.maximum(d[b_in], 1e-300)) - self._ld[0])
        return out

    def force(self, delta, r, E, t, nu: float = 0.5, contact: str = "frictionless"):
        """Indentation force (N) at depth delta (m) for tip radius r (m), Young's modulus E
        (Pa), surface tension t (N/m), Poisson's ratio nu; F = 0 for delta <= 0."""
        delta = np.asarray(delta, dtype=float)
        E_star = ref.reduced_modulus(E, nu)
        tau = t / (r * E_star)
        pos = delta > 0
        out = np.zeros(delta.shape)
        if np.any(pos):
            dr = delta[pos] / r
            out[pos] = ref.sneddon_force(delta[pos], r, E_star) * np.exp(
                self.log_ratio(dr, tau, nu, contact))
        return out

    def describe(self) -> str:
        return (f"{self.path} (sha256 {self.content_hash[:12]}, tau in [{self.tau[0]:.3g}, "
                f"{self.tau[-1]:.3g}], delta/r in [{self.delta[0]:.3g}, {self.delta[-1]:.3g}], "
                f"accuracy {self.accuracy:.2g})")


_CACHE: dict = {}


def load_table(path=None) -> ForceTable:
    """Read and validate a table; one clear TableError for anything wrong (cached by path)."""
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
