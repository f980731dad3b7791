"""The adhesive contact functions stored in the force table: K, K', delta_1, F_1 of (tau, a/r).

With linearised tension the adhesive (JKR-type) contact held at contact radius a is linear in
delta, F = K(a) delta - b(a), and the Griffith condition gives both branches of any work of
adhesion w in closed form (docs/method/solver-and-table.md, "Adhesive contact"):

    delta(a) = delta_1(a) - sqrt(4 pi a w / K'(a)),   F(a) = F_1(a) - K(a) sqrt(4 pi a w / K'(a)),

so the table stores, per frictionless group and per tau, K, K' = dK/da, delta_1 and F_1 (the
non-adhesive solution at contact radius a; b = K delta_1 - F_1) on a grid of a/r. All
dimensionless: lengths in r, forces in E* r^2, K in E* r, K' in E*, tau = t/(r E*),
w = w_SI/(E* r).

Schema (inside the force table's HDF5 file, optional, schema version 1 unchanged):

    /adhesive/<nu=...,frictionless>/tau        (n_tau+1,) 0, then the table's /tau
                                   /a_over_r   (n_a,) contact radii a/r, log-spaced
                                   /K /dK_da /delta1 /F1   (n_tau+1, n_a)
        attrs: nu, contact, nu_independent, content_hash (sha256 of the six arrays),
               a_max (the node sets' limit), check_max_error, jkr_edge_error, checks (JSON),
               settings (JSON), build_s

Interpolation: a bicubic spline (interpolating, C2) of q = ln(K/2a), ln(K'/2), ln(delta_1/delta_S)
and ln(F_1/F_S) (delta_S, F_S: the exact sphere at t = 0, Sneddon; q = 0 is JKR) against
(s, u) = (ln(tau + tau_1), ln a), tau_1 the first positive grid tau: one spline covers
[0, tau_max] including tau = 0 with finite tau-derivatives there. Outside [0, tau_max] or the
a grid: OutOfRangeError naming the range. Interpolation errors against direct FEM solves are
measured by the build (``check_max_error``) and by benchmarks/adhesive_table.py.

Interface (what afmfit.fitting uses)::

    curves = load_adhesive(path=None, nu=0.5)      # AdhesiveCurves; InputError if absent
    curves.tau_range                               # (0, tau_max)
    curves.a_range(tau)                            # (a_lo, a_hi), the same for every tau
    c = curves.contact(tau, a)                     # dict of arrays, keys below
    curves.curve(tau, a, w)                        # (delta, F) of both branches
    curves.pull_off(tau, w, control)               # (F, delta, a) at the pull-off

``contact`` keys: K, dK_da, b, delta1, F1; their tau derivatives dK_dtau, ddK_da_dtau,
db_dtau, ddelta1_dtau, dF1_dtau; and a derivatives d2K_da2, db_da, ddelta1_da, dF1_da.

No scikit-fem here (afmfit.fitting imports this module); h5py only to read a file.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from .. import reference as ref
from ..errors import InputError, OutOfRangeError, TableError

#: the stored arrays, in the order of the content hash (after tau and a_over_r)
QUANTITIES = ("K", "dK_da", "delta1", "F1")
GROUP = "adhesive"


def adhesive_hash(tau, a, arrays: dict) -> str:
    """sha256 of tau, a_over_r and the QUANTITIES arrays (little-endian float64)."""
    h = hashlib.sha256()
    for arr in (tau, a, *(arrays[q] for q in QUANTITIES)):
        h.update(np.ascontiguousarray(arr, dtype="<f8").tobytes())
    return h.hexdigest()


def _sphere(a):
    """delta_S(a), F_S(a) and their logarithmic a-derivatives (exact sphere, t = 0, w = 0)."""
    d = ref.sneddon_delta(a, 1.0)
    F = ref.sneddon_force_from_a(a, 1.0, 1.0)
    # d delta_S/da = artanh(a) + a/(1 - a^2); dF_S/da = K_S delta_S' with K_S = 2a (envelope)
    dd = np.arctanh(a) + a / (1.0 - a * a)
    return d, F, a * dd / d, 2.0 * a * a * dd / F


class AdhesiveCurves:
    """Adhesive contact functions of one table group (one nu, frictionless), dimensionless.

    Parameters
    ----------
    tau : (n_tau+1,) array
        0, then increasing positive tau = t/(r E*).
    a : (n_a,) array
        Increasing contact radii a/r.
    arrays : dict
        K [E* r], dK_da [E*], delta1 [r], F1 [E* r^2], each (n_tau+1, n_a).
    nu : float
        Poisson's ratio these functions serve (frictionless groups serve every nu).
    attrs : dict, optional
        The group's attributes (accuracy, checks, settings).
    path : str
        The table file (for messages).
    """

    def __init__(self, tau, a, arrays: dict, nu: float = 0.5, attrs: dict | None = None,
                 path: str = ""):
        from scipy.interpolate import RectBivariateSpline

        self.tau = np.asarray(tau, dtype=float)
        self.a = np.asarray(a, dtype=float)
        self.nu = float(nu)
        self.attrs = dict(attrs or {})
        self.path = str(path)
        self.tau_range = (0.0, float(self.tau[-1]))
        self.accuracy = float(self.attrs.get("check_max_error", np.nan))
        self._tc = float(self.tau[1])
        s, u = np.log(self.tau + self._tc), np.log(self.a)
        dS, FS, _, _ = _sphere(self.a)
        q = {"K": np.log(arrays["K"] / (2.0 * self.a)), "dK_da": np.log(arrays["dK_da"] / 2.0),
             "delta1": np.log(arrays["delta1"] / dS), "F1": np.log(arrays["F1"] / FS)}
        self._spl = {k: RectBivariateSpline(s, u, v, kx=3, ky=3) for k, v in q.items()}

    def a_range(self, tau=None) -> tuple[float, float]:
        """Valid contact radii (units of r) at tau: the stored grid, the same for every tau."""
        return float(self.a[0]), float(self.a[-1])

    def _points(self, tau, a):
        t, a = np.broadcast_arrays(np.asarray(tau, dtype=float), np.asarray(a, dtype=float))
        if t.size and not (np.all(np.isfinite(t)) and t.min() >= 0
                           and t.max() <= self.tau[-1] * (1 + 1e-12)):
            raise OutOfRangeError(f"tau = t/(r E*) must be in [0, {self.tau[-1]:.3g}] for the "
                                  f"adhesive table ({self.path})")
        lo, hi = self.a_range()
        if a.size and not (a.min() >= lo * (1 - 1e-12) and a.max() <= hi * (1 + 1e-12)):
            raise OutOfRangeError(f"contact radius a/r outside the adhesive table's range "
                                  f"[{lo:.3g}, {hi:.3g}] ({self.path})")
        return t, np.clip(a, lo, hi)

    def _eval(self, name, s, u):
        spl = self._spl[name]
        return spl.ev(s, u), spl.ev(s, u, dx=1), spl.ev(s, u, dy=1)

    def contact(self, tau, a) -> dict[str, np.ndarray]:
        """The contact functions at contact radii `a` (units of r) and tau (broadcast).

        Returns
        -------
        dict of arrays
            K [E* r], dK_da [E*], b [E* r^2], delta1 [r], F1 [E* r^2] (the non-adhesive
            solution at a), their tau derivatives dK_dtau, ddK_da_dtau, db_dtau, ddelta1_dtau,
            dF1_dtau, and a derivatives d2K_da2, db_da, ddelta1_da, dF1_da; all of the
            interpolant itself (exact derivatives of what is returned).

        Raises
        ------
        OutOfRangeError
            tau outside [0, tau_max] or a outside :meth:`a_range`.
        """
        t, a = self._points(tau, a)
        shape = t.shape
        t, a = t.ravel(), a.ravel()
        s, u = np.log(t + self._tc), np.log(a)
        ds = 1.0 / (t + self._tc)                       # ds/dtau
        dS, FS, gd, gF = _sphere(a)
        qK, qK_s, qK_u = self._eval("K", s, u)
        qP, qP_s, qP_u = self._eval("dK_da", s, u)
        qd, qd_s, qd_u = self._eval("delta1", s, u)
        qF, qF_s, qF_u = self._eval("F1", s, u)
        K = 2.0 * a * np.exp(qK)
        Kp = 2.0 * np.exp(qP)
        d1 = dS * np.exp(qd)
        F1 = FS * np.exp(qF)
        out = {"K": K, "dK_da": Kp, "delta1": d1, "F1": F1, "b": K * d1 - F1,
               "dK_dtau": K * qK_s * ds, "ddK_da_dtau": Kp * qP_s * ds,
               "ddelta1_dtau": d1 * qd_s * ds, "dF1_dtau": F1 * qF_s * ds,
               "d2K_da2": Kp * qP_u / a, "ddelta1_da": d1 * (qd_u + gd) / a,
               "dF1_da": F1 * (qF_u + gF) / a}
        dK_da_of_K = K * (1.0 + qK_u) / a               # d/da of the interpolated K
        out["db_dtau"] = out["dK_dtau"] * d1 + K * out["ddelta1_dtau"] - out["dF1_dtau"]
        out["db_da"] = dK_da_of_K * d1 + K * out["ddelta1_da"] - out["dF1_da"]
        return {k: v.reshape(shape) for k, v in out.items()}

    def curve(self, tau, a, w: float):
        """(delta [r], F [E* r^2]) on the adhesive equilibrium at contact radii a, w in E* r.

        delta = delta_1 - sqrt(4 pi a w/K'), F = F_1 - K sqrt(4 pi a w/K'): both branches,
        a the parameter.
        """
        if not np.isfinite(w) or w < 0:
            raise OutOfRangeError("the work of adhesion w must be finite and >= 0")
        c = self.contact(tau, a)
        a = np.broadcast_to(np.asarray(a, dtype=float), c["K"].shape)
        s = np.sqrt(4.0 * np.pi * a * w / c["dK_da"])
        return c["delta1"] - s, c["F1"] - c["K"] * s

    def pull_off(self, tau: float, w: float, control: str = "force", k: float | None = None):
        """(force [E* r^2], depth [r], contact radius [r]) at the pull-off.

        control: 'force' (minimum of F(a)), 'displacement' (minimum of delta(a), the force
        there) or 'spring' (a cantilever of stiffness k [E* r]: minimum of delta + F/k).

        Raises
        ------
        OutOfRangeError
            The extremum is at an end of the stored contact radii.
        """
        from scipy.optimize import minimize_scalar

        if control not in ("force", "displacement", "spring"):
            raise OutOfRangeError("control must be 'force', 'displacement' or 'spring'")
        if control == "spring" and not (k is not None and np.isfinite(k) and k > 0):
            raise OutOfRangeError("control='spring' needs a cantilever stiffness k > 0")

        def objective(a):
            d, F = self.curve(tau, a, w)
            return F if control == "force" else d if control == "displacement" else d + F / k

        grid = np.geomspace(*self.a_range(), 400)
        i = int(np.argmin(objective(grid)))
        if i == 0 or i == grid.size - 1:
            raise OutOfRangeError(f"the {control}-control pull-off at tau = {tau:.3g}, "
                                  f"w = {w:.3g} E* r is outside the adhesive table's contact "
                                  f"radii [{grid[0]:.3g}, {grid[-1]:.3g}] r ({self.path})")
        res = minimize_scalar(lambda x: float(objective(np.exp(x))),
                              bounds=(np.log(grid[i - 1]), np.log(grid[i + 1])),
                              method="bounded", options={"xatol": 1e-10})
        a = float(np.exp(res.x))
        d, F = self.curve(tau, a, w)
        return float(F), float(d), a

    def describe(self) -> str:
        lo, hi = self.a_range()
        return (f"adhesive group of {self.path} (nu = {self.nu:g}, frictionless; tau in "
                f"[0, {self.tau[-1]:.3g}], a/r in [{lo:.3g}, {hi:.3g}], interpolation error "
                f"{self.accuracy:.2g})")


_CACHE: dict = {}


def load_adhesive(path=None, nu: float = 0.5) -> AdhesiveCurves:
    """The adhesive group of the table at `path` for Poisson's ratio `nu`.

    Parameters
    ----------
    path : path, optional
        The force table (HDF5); None: the shipped default, or ``$AFMFIT_TABLE``.
    nu : float
        Poisson's ratio; a frictionless group stored as nu-independent serves every nu.

    Returns
    -------
    AdhesiveCurves
        Validated (content hash) and cached by path, modification time and nu.

    Raises
    ------
    InputError
        The table has no adhesive group for that nu (one line: which table, which nu, how to
        build it).
    TableError
        A missing, foreign or corrupted file, or an adhesive group whose hash does not match.
    """
    from . import default_table_path, load_table

    p = Path(path) if path is not None else default_table_path()
    load_table(p)  # the file's own checks: missing, foreign, newer schema, corrupted
    key = (str(p.resolve()), p.stat().st_mtime, float(nu))
    if key in _CACHE:
        return _CACHE[key]
    import h5py

    try:
        with h5py.File(p, "r") as f:
            groups = f[GROUP] if GROUP in f else {}
            chosen = None
            for name in groups:
                g = groups[name]
                attrs = {k: (v.decode() if isinstance(v, bytes) else v)
                         for k, v in g.attrs.items()}
                if attrs.get("nu_independent") or abs(float(attrs["nu"]) - nu) < 1e-9:
                    chosen = (name, attrs, {k: g[k][()] for k in ("tau", "a_over_r",
                                                                  *QUANTITIES)})
                    break
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise TableError(f"cannot read the adhesive group of {p} ({type(exc).__name__}: "
                         f"{str(exc)[:120]}); rebuild it with 'afmfit build-table'") from None
    if chosen is None:
        raise InputError(f"the force table {p} has no adhesive group for nu = {nu:g} "
                         "(frictionless): build one with 'afmfit build-table --out FILE' "
                         "(it adds the adhesive group of every frictionless nu) and pass "
                         "--table FILE")
    name, attrs, data = chosen
    _validate(p, name, attrs, data)
    curves = AdhesiveCurves(data["tau"], data["a_over_r"], data, nu=nu, attrs=attrs,
                            path=str(p))
    _CACHE[key] = curves
    return curves


def _validate(p, name, attrs, data) -> None:
    def bad(msg):
        raise TableError(f"the adhesive group {name} of {p} is corrupted: {msg}; rebuild "
                         "the table with 'afmfit build-table'")

    tau, a = data["tau"], data["a_over_r"]
    if tau.ndim != 1 or a.ndim != 1 or tau.size < 5 or a.size < 4:
        bad("its axes are malformed")
    if tau[0] != 0 or np.any(np.diff(tau) <= 0) or np.any(np.diff(a) <= 0) or a[0] <= 0:
        bad("its axes are not increasing from tau = 0 and a > 0")
    for q in QUANTITIES:
        v = data[q]
        if v.shape != (tau.size, a.size) or not np.all(np.isfinite(v)) or np.any(v <= 0):
            bad(f"{q} has the wrong shape or non-positive values")
    if adhesive_hash(tau, a, data) != attrs.get("content_hash"):
        bad("its content hash does not match its data")


def checks_of(curves: AdhesiveCurves) -> dict:
    """The build's recorded checks of this group (JSON attribute ``checks``), or {}."""
    raw = curves.attrs.get("checks")
    return json.loads(raw) if raw else {}
