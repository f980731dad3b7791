"""Scenes and the planner: the cheapest model that meets the wanted accuracy, and why.

A :class:`Scene` is the physical situation (tip, material, surface tension, contact, depths,
wanted accuracy, optionally a finite sample); :func:`plan` picks the exact Sneddon sphere, the
membrane asymptote or the FEM with only the physics needed, recording every choice in
`Plan.reasons` (the rules: docs/method/solver-and-table.md, "The planner"). Nothing here
imports scikit-fem. SI units at this level; the FEM is dimensionless (afmfit.fem).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from . import reference as ref
from .tip import Sphere, Tip

# Measured error models: benchmarks/planner_study.py (results in benchmarks/results/)
#: far-wall truncation: relative force error ~ TRUNC_C0 (1 + TRUNC_CT tau) r / D (envelope of
#: the fit over tau in [0, 100], nu = 0.3 and 0.5, delta/r <= 0.5; the error falls as 1/D)
TRUNC_C0 = 1.706
TRUNC_CT = 0.729
#: mesh levels: (surface grading, bulk grading); discretisation error ~ MESH_C * grading^2
#: (envelope; the fitted order is 1.4-1.8)
MESH_LEVELS = ((0.4, 0.8), (0.28, 0.8), (0.2, 0.8), (0.14, 0.7), (0.1, 0.5), (0.07, 0.5),
               (0.05, 0.4))
MESH_C = 0.0435
#: linearising the area: relative force change <= AREA_C * (tension share) * delta / r
#: (envelope over tau in [0.1, 10]; the exact area always lowers the force)
AREA_C = 0.133
#: the first-order tension share is not an upper bound: the FEM share is 0.80-1.17 times it
SHARE_SAFETY = 1.25
#: floor of the FEM error from other sources (finest level against Sneddon), relative
FEM_FLOOR = 8.6e-5


@dataclass(frozen=True)
class Scene:
    """The physical situation, SI units.

    r: tip radius (m); E: Young's modulus (Pa); nu: Poisson's ratio; t: surface tension (N/m);
    contact: 'frictionless' or 'bonded'; delta_max / delta_min: depth range (m); accuracy:
    wanted relative accuracy of the force; sample_radius / sample_thickness: a finite sample
    (m; None = half-space); surface: 'auto', 'linear' or 'exact' surface area.
    """

    r: float
    E: float
    nu: float = 0.5
    t: float = 0.0
    contact: str = "frictionless"
    delta_max: float | None = None
    delta_min: float | None = None
    accuracy: float = 1e-3
    sample_radius: float | None = None
    sample_thickness: float | None = None
    surface: str = "auto"

    def __post_init__(self):
        from .errors import InputError

        checks = [(self.r > 0, "the tip radius r must be > 0 (m)"),
                  (self.E > 0, "Young's modulus E must be > 0 (Pa)"),
                  (-1 < self.nu <= 0.5, "Poisson's ratio nu must be in (-1, 0.5]"),
                  (self.t >= 0, "the surface tension t must be >= 0 (N/m)"),
                  (self.contact in ("frictionless", "bonded"),
                   "contact must be 'frictionless' or 'bonded'"),
                  (0 < self.accuracy < 1, "the accuracy is relative and must be in (0, 1)"),
                  (self.surface in ("auto", "linear", "exact"),
                   "surface must be 'auto', 'linear' or 'exact'")]
        for ok, msg in checks:
            if not ok or any(isinstance(v, float) and not math.isfinite(v)
                             for v in (self.r, self.E, self.nu, self.t)):
                raise InputError(msg if not ok else "r, E, nu and t must be finite numbers")

    @property
    def tip(self) -> Tip:
        """The indenter: a sphere of radius r (its length scale makes tau and depths)."""
        return Sphere(self.r)

    @property
    def E_star(self) -> float:
        return ref.reduced_modulus(self.E, self.nu)

    @property
    def tau(self) -> float:
        """Surface stiffness t / (r E*)."""
        return self.t / (self.tip.length_m * self.E_star)

    @property
    def elastocapillary_length(self) -> float:
        """t / E* (m)."""
        return self.t / self.E_star

    def depths(self, n: int = 50) -> np.ndarray:
        dmax = self.delta_max if self.delta_max is not None else 0.25 * self.tip.length_m
        dmin = self.delta_min if self.delta_min is not None else dmax / n
        return np.linspace(dmin, dmax, n)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(E_star_Pa=self.E_star, tau=self.tau)
        return d


@dataclass
class Plan:
    """What to simulate and why. settings: dict of afmfit.fem.solve.SolverSettings fields."""

    model: str
    reasons: list = field(default_factory=list)
    error_estimate: float = float("nan")
    settings: dict | None = None

    def to_dict(self) -> dict:
        return {"model": self.model, "reasons": list(self.reasons),
                "error_estimate": self.error_estimate, "settings": self.settings}


def tension_share_bound(scene: Scene, deltas) -> np.ndarray:
    """Bound of the tension's share of the force at each depth: its first-order value
    (6/pi) tau sqrt(r/delta) times SHARE_SAFETY (measured: the true share is 0.8-1.17 times
    the first-order one)."""
    d = np.asarray(deltas, dtype=float)
    return SHARE_SAFETY * ref.tension_share_first_order(d, scene.r, scene.tau)


def plan(scene: Scene, deltas=None, model: str = "auto") -> Plan:
    """Choose the cheapest model meeting ``scene.accuracy`` at the depths `deltas`.

    Parameters
    ----------
    scene : Scene
    deltas : array_like, optional
        Depths (m); default ``scene.depths()``.
    model : {"auto", "analytic", "fem"}
        ``"analytic"`` or ``"fem"`` restricts the choice.

    Returns
    -------
    Plan
        ``sneddon``, ``membrane`` or ``fem`` (with solver settings), its error estimate and
        the reasons for every choice.

    Raises
    ------
    InputError
        An unknown model, no positive depth, or no analytic model meeting the accuracy when
        ``"analytic"`` is asked.
    """
    from .errors import InputError

    if model not in ("auto", "analytic", "fem"):
        raise InputError(f"--model must be auto, analytic, fem or table, not {model!r}")
    d = np.asarray(scene.depths() if deltas is None else deltas, dtype=float)
    d_pos = d[d > 0]
    if d_pos.size == 0:
        raise InputError("give at least one depth > 0")
    acc = scene.accuracy
    tau = scene.tau
    reasons = []
    finite = scene.sample_radius is not None or scene.sample_thickness is not None
    bonded_matters = scene.contact == "bonded" and scene.nu < 0.5

    # 1. Sneddon: t = 0, or the tension's share below the accuracy at the shallowest depth
    share = tension_share_bound(scene, d_pos)
    sneddon_ok = not finite and not bonded_matters and share.max() <= acc
    if sneddon_ok or (model == "analytic" and share.max() <= 0.5):
        reasons.append(
            f"tau = {tau:.3g}: the tension's share of the force is at most {share.max():.2g} "
            f"(first-order bound (6/pi) tau sqrt(r/delta) at delta/r = {d_pos.min() / scene.r:.3g})"
            f", {'below' if share.max() <= acc else 'ABOVE'} the accuracy {acc:g}: "
            "exact Sneddon sphere, no FEM")
        if model == "fem":
            reasons.append("FEM forced by --model fem")
        else:
            return Plan("sneddon", reasons, float(share.max()))
    elif model != "fem":
        if finite:
            reasons.append("a finite sample: no analytic half-space solution applies")
        elif bonded_matters:
            reasons.append(f"bonded contact at nu = {scene.nu:g} < 0.5: Sneddon is frictionless "
                           "and the no-slip correction is of order percent")
        else:
            reasons.append(f"tau = {tau:.3g}: the tension's share reaches {share.max():.2g} at "
                           f"delta/r = {d_pos.min() / scene.r:.3g}, above the accuracy {acc:g}: "
                           "Sneddon is not enough")

    # 2. membrane-dominated asymptote on a half-space
    if not finite and tau > 0 and model != "fem":
        err = ref.membrane_halfspace_rel_error(d_pos, scene.r, scene.E_star, scene.t)
        if np.all(np.isfinite(err)) and err.max() <= acc:
            d_eff = ref.membrane_effective_radius(scene.t, scene.E_star)
            reasons.append(f"tau = {tau:.3g}: membrane-dominated; the drum of effective radius "
                           f"4 exp(-gamma) t/E* = {d_eff:.3g} m has an estimated error "
                           f"{err.max():.2g} <= {acc:g}: analytic, no FEM")
            return Plan("membrane", reasons, float(err.max()))
        emax = float(np.nanmax(err)) if np.any(np.isfinite(err)) else float("inf")
        reasons.append(f"membrane asymptote error estimate {emax:.2g} > {acc:g}: not used")
    if model == "analytic":
        raise InputError("no analytic model meets this scene's accuracy "
                         f"(tau = {tau:.3g}); use --model fem or auto")

    # 3. FEM with only the physics needed
    settings, fem_r, err = fem_reasons(scene, d_pos, share)
    return Plan("fem", reasons + fem_r, err, settings)


def area_linearisation_error(scene: Scene, d_pos: np.ndarray, share=None) -> float:
    """The relative force change of linearising the surface area (the force table's and the
    linear FEM's model), at most over the depths `d_pos` [m]: per depth AREA_C x the
    tension's share (capped at 1, :func:`tension_share_bound` unless given) x delta/r."""
    if not scene.tau > 0 or not np.size(d_pos):
        return 0.0
    if share is None:
        share = tension_share_bound(scene, d_pos)
    return float(np.max(AREA_C * np.minimum(share, 1.0) * np.asarray(d_pos) / scene.r))


def fem_reasons(scene: Scene, d_pos: np.ndarray, share: np.ndarray):
    """(settings dict, reasons, error estimate) of the FEM for this scene."""
    acc = scene.accuracy
    tau = scene.tau
    r = scene.r
    reasons = []
    budget = acc / 3.0          # split between truncation, mesh and surface linearisation
    mixed = scene.nu > 0.45
    reasons.append(f"nu = {scene.nu:g}: " + ("mixed u-p (Taylor-Hood P2/P1) elements, "
                                             "locking-free up to nu = 0.5" if mixed else
                                             "P2 displacement elements (no locking at this nu)"))
    if scene.sample_radius is not None or scene.sample_thickness is not None:
        D = (scene.sample_radius or 1e4 * r) / r
        H = (scene.sample_thickness or scene.sample_radius or 1e4 * r) / r
        trunc = 0.0
        reasons.append(f"finite sample: D/r = {D:.4g}, H/r = {H:.4g} (u = 0 at its far faces)")
    else:
        D = TRUNC_C0 * (1.0 + TRUNC_CT * tau) / budget
        D = float(min(max(D, 100.0), 1e9))
        H = D
        trunc = TRUNC_C0 * (1.0 + TRUNC_CT * tau) / D
        reasons.append(f"half-space truncated at D/r = H/r = {D:.3g}: far-wall error "
                       f"~{TRUNC_C0}(1 + {TRUNC_CT} tau) r/D = {trunc:.2g} (tau = {tau:.3g}; "
                       f"the tension reaches ~t/E* = {tau:.3g} r)")
    level = len(MESH_LEVELS) - 1
    for i, (g_s, _) in enumerate(MESH_LEVELS):
        if MESH_C * g_s ** 2 <= budget:
            level = i
            break
    g_s, g_b = MESH_LEVELS[level]
    mesh_err = max(MESH_C * g_s ** 2, FEM_FLOOR)
    h_min = 0.5 * g_s * math.sqrt(d_pos.min() / r)
    reasons.append(f"mesh level {level}: element size {g_s:g} x distance at the surface "
                   f"({g_b:g} in the bulk), smallest {h_min:.2g} r; error ~{MESH_C} x {g_s:g}^2 "
                   f"= {mesh_err:.2g}")
    area_err = area_linearisation_error(scene, d_pos, share)
    if scene.surface == "auto":
        surface = "exact" if (area_err > budget and tau > 0) else "linear"
        reasons.append(
            f"surface area {'exact (Newton)' if surface == 'exact' else 'linearised'}: "
            f"linearising it changes the force by ~{AREA_C} x share x delta/r = {area_err:.2g}"
            f" {'>' if surface == 'exact' else '<='} {budget:.2g}" if tau > 0 else
            "surface area: no tension, nothing to model")
    else:
        surface = scene.surface
        reasons.append(f"surface area {surface} as asked (linearisation effect ~{area_err:.2g})")
    if surface == "exact" and scene.contact == "bonded":
        reasons.append("exact area with bonded contact: supported, path-dependent stepping")
    settings = dict(nu=scene.nu, contact=scene.contact, surface=surface, D=D, H=H,
                    grading=g_s, bulk_grading=g_b, h_min=h_min, refine=0)
    err = trunc + mesh_err + (area_err if surface == "linear" else 0.0)
    return settings, reasons, err
