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

from ..tip import UNIT_SPHERE, Tip
from .contact import follow_linear_path, tension_compliance
from .exact_area import solve_exact_area
from .surface import tension_matrix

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
    def tip(self) -> Tip:
        """The indenter in units of r: the unit sphere (its gap is the contact's)."""
        return UNIT_SPHERE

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
                                  n_radial=sc.n - 1 if bonded else 0, tip=self.settings.tip)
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
                               bonded=self.settings.contact == "bonded", tip=self.settings.tip)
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
    """The IndentationModel of these settings, built once and cached (8 most recent).

    Parameters
    ----------
    settings : SolverSettings

    Returns
    -------
    IndentationModel
    """
    return IndentationModel(settings)
