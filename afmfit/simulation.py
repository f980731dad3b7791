"""`simulate`: F(delta) for a scene, by the model the planner picks (or the one asked for).

Sits above the planner (afmfit.scene), the FEM (afmfit.fem) and the force table
(afmfit.table), so that none of them imports another upward. SI units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import reference as ref
from .scene import Plan, Scene, plan


@dataclass
class Simulation:
    """Result of `simulate`: depths (m), forces (N), the plan and what happened."""

    scene: Scene
    delta_m: np.ndarray
    force_N: np.ndarray
    plan: Plan
    warnings: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        r = self.scene.r
        F_hertz = ref.hertz_force(self.delta_m, r, self.scene.E_star)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(F_hertz > 0, self.force_N / F_hertz, np.nan)
        return {"scene": self.scene.to_dict(), "plan": self.plan.to_dict(),
                "delta_m": self.delta_m.tolist(), "delta_over_r": (self.delta_m / r).tolist(),
                "force_N": self.force_N.tolist(),
                "force_over_hertz": [None if not np.isfinite(x) else float(x) for x in ratio],
                "warnings": list(self.warnings), "timings": self.timings, **self.details}


def simulate(scene: Scene, deltas_m=None, model: str = "auto", table=None) -> Simulation:
    """Force at the depths deltas_m (m) for the scene; model 'auto', 'analytic', 'fem', 'table'.

    table: a path or a loaded afmfit.table.ForceTable (model 'table' only).
    """
    t0 = time.perf_counter()
    d = np.asarray(scene.depths() if deltas_m is None else deltas_m, dtype=float)
    if model == "table":
        from .table import ForceTable, load_table

        tab = table if isinstance(table, ForceTable) else load_table(table)
        F = tab.force(d, scene.r, scene.E, scene.t, scene.nu, scene.contact)
        p = Plan("table", [f"force table {tab.path} (sha256 {tab.content_hash[:12]}), "
                           f"its measured accuracy {tab.accuracy:.2g}"], tab.accuracy)
        return Simulation(scene, d, F, p, [], {"total_s": time.perf_counter() - t0})
    p = plan(scene, d, model=model)
    warnings = []
    if np.any(d / scene.r > 0.5):
        warnings.append(f"delta/r up to {d.max() / scene.r:.3g}: beyond ~0.5 the small-strain "
                        "model is outside its validity; no accuracy is claimed there")
    if p.model == "sneddon":
        F = ref.sneddon_force(d, scene.r, scene.E_star)
        return Simulation(scene, d, F, p, warnings, {"total_s": time.perf_counter() - t0})
    if p.model == "membrane":
        F = ref.membrane_halfspace_force(d, scene.r, scene.E_star, scene.t)
        return Simulation(scene, d, F, p, warnings, {"total_s": time.perf_counter() - t0})
    from .fem.solve import SolverSettings, get_model

    settings = SolverSettings(**p.settings)
    m = get_model(settings)
    res = m.sweep(scene.tau, d / scene.r)
    F = res.force * scene.E_star * scene.r ** 2
    warnings += [w for w in res.warnings if w not in warnings]
    if not res.converged:
        warnings.append("the FEM did not converge at every depth; see the plan")
    timings = {**m.timings, **res.timings, "total_s": time.perf_counter() - t0}
    details = {"fem": {"n_dofs": m.n_dofs, "n_surface_nodes": int(m.surface.n),
                       "n_elements": int(m.surface.n_elements), "converged": res.converged,
                       "contact_radius_m": (res.contact_radius * scene.r).tolist()}}
    return Simulation(scene, d, F, p, warnings, timings, details)
