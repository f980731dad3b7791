"""`simulate`: F(delta) for a scene, by the model the planner picks (or the one asked for).

Sits above the planner (afmfit.scene), the FEM (afmfit.fem) and the force table
(afmfit.forcetable), so that none of them imports another upward. SI units.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import reference as ref
from . import reference_adhesion as refa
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
        # adhesive curves reach delta < 0, where Hertz is undefined (no ratio)
        F_hertz = ref.hertz_force(np.maximum(self.delta_m, 0.0), r, self.scene.E_star)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(F_hertz > 0, self.force_N / F_hertz, np.nan)
        return {"scene": self.scene.to_dict(), "plan": self.plan.to_dict(),
                "delta_m": self.delta_m.tolist(), "delta_over_r": (self.delta_m / r).tolist(),
                "force_N": self.force_N.tolist(),
                "force_over_hertz": [None if not np.isfinite(x) else float(x) for x in ratio],
                "warnings": list(self.warnings), "timings": self.timings, **self.details}


def simulate(scene: Scene, deltas_m=None, model: str = "auto", table=None) -> Simulation:
    """Force at the depths `deltas_m` for the scene, by the planner's model or the one asked.

    Parameters
    ----------
    scene : Scene
    deltas_m : array_like, optional
        Depths (m); default ``scene.depths()``.
    model : {"auto", "analytic", "fem", "table"}
    table : path or ForceTable, optional
        The force table (model ``"table"`` only; default the shipped one).

    Returns
    -------
    Simulation
        Depths (m), forces (N), the plan with its reasons, warnings.

    Raises
    ------
    InputError
        No model meeting the accuracy for ``"analytic"``, bad depths or model name;
        OutOfRangeError / TableError from the table.
    """
    t0 = time.perf_counter()
    d = np.asarray(scene.depths() if deltas_m is None else deltas_m, dtype=float)
    if model == "table":
        from .forcetable import ForceTable, load_table
        from .scene import AREA_C, area_linearisation_error

        tab = table if isinstance(table, ForceTable) else load_table(table)
        F = tab.force(d, scene.r, scene.E, scene.t, scene.nu, scene.contact)
        # the table's accuracy is its interpolation's, of the linearised-area model; that
        # model's own error is the planner's estimate (0.56 % off the exact FEM at τ = 0.5,
        # δ/r = 0.2)
        area = area_linearisation_error(scene, d[d > 0])
        p = Plan("table", [f"force table {tab.path} (sha256 {tab.content_hash[:12]}), "
                           f"its measured accuracy {tab.accuracy:.2g} (interpolation)",
                           f"surface area linearised (the table's model): ~{AREA_C} x share "
                           f"x delta/r = {area:.2g} from the exact area"],
                 tab.accuracy + area)
        warnings = ([f"the table's model (linearised surface area) is ~{area:.2g} from the "
                     f"exact area here, above the accuracy {scene.accuracy:g}: model='auto' "
                     "plans the FEM with the exact area"] if area > scene.accuracy else [])
        return Simulation(scene, d, F, p, warnings, {"total_s": time.perf_counter() - t0})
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


#: measured error of the adhesive FEM per mesh level: max over F(a) and delta(a) of the error
#: against the exact-sphere JKR at t = 0, a/r <= 0.1 (benchmarks/adhesion_accuracy.py)
ADHESIVE_LEVEL_ERR = (4.1e-3, 2.2e-3, 1.4e-3, 1.1e-3, 4.0e-4)
#: linearising the tension changes the adhesive pull-off by up to LIN_ADH_C * w/t (envelope of
#: the exact-area vs linearised pull-offs, w/t in [0.01, 1], tau in [0.5, 30]; conservative at
#: small omega; the slope jump at the contact edge is ~sqrt(2 w/t));
#: benchmarks/adhesion_accuracy.py --exact
LIN_ADH_C = 0.3
#: range of the surface forces for the Tabor parameter (m): a typical equilibrium spacing
TABOR_Z0 = 0.3e-9
#: below this Tabor parameter the short-range (JKR-type) model misses the Maugis-Dugdale
#: pull-off by more than ~1 % (at mu = 3, lambda = 1.16 mu = 3.5: 1.512 pi w r, JKR 1.5)
TABOR_JKR_MIN = 3.0
#: the exact-area adhesive mode runs on mesh levels <= EXACT_ADH_MAX_LEVEL (level 4 costs
#: 20-110 s per curve); its pull-off's change against level 4 at tau = 0.5, w/t = 1, per
#: level (self-convergence; the linear part's error ADHESIVE_LEVEL_ERR adds)
EXACT_ADH_MAX_LEVEL = 3
EXACT_ADH_LEVEL_ERR = (2.0e-2, 9e-3, 9e-3, 1e-3)


def _check_adhesive_inputs(scene: Scene, w: float, k: float | None) -> None:
    from .errors import InputError

    if not (np.isfinite(w) and w > 0):
        raise InputError("--w (work of adhesion, J/m^2) must be a finite number > 0")
    if scene.contact != "frictionless":
        raise InputError("adhesion is modelled for frictionless contact only; use "
                         "--contact frictionless")
    if k is not None and not (np.isfinite(k) and k > 0):
        raise InputError("--k (cantilever stiffness, N/m) must be > 0")


def _adhesive_surface(scene: Scene, w: float) -> tuple[str, str]:
    """('linear' or 'exact', the reason): the adhesive mode for this scene."""
    budget = scene.accuracy / 3.0     # as afmfit.scene.fem_reasons
    if scene.t == 0:
        if scene.surface == "exact":
            return "exact", ("adhesive surface exact-area as asked: t = 0, nothing is "
                             "nonlinear; w is released on the cap area (JKR with "
                             "w/sqrt(1 - a^2/r^2))")
        return "linear", "adhesive surface: t = 0, nothing to linearise (JKR)"
    ratio = w / scene.t
    est = LIN_ADH_C * ratio
    why = (f"w/t = {ratio:.3g}: the slope jump at the contact edge is ~sqrt(2 w/t) = "
           f"{np.sqrt(2 * ratio):.3g}; linearising the tension changes the pull-off by "
           f"~{LIN_ADH_C} w/t = {est:.2g}")
    if scene.surface == "exact":
        return "exact", f"adhesive surface exact-area as asked ({why})"
    if scene.surface == "linear":
        return "linear", f"adhesive surface linearised as asked ({why})"
    if est > budget:
        return "exact", (f"adhesive surface exact-area (nonlinear solves at fixed contact "
                         f"radius): {why} > {budget:.2g}")
    return "linear", f"adhesive surface linearised: {why} <= {budget:.2g}"


def _adhesive_plan(scene: Scene, w: float, wd: float):
    """(solver settings, reasons, mesh level, a_min, a_max, surface, error) of the adhesive
    FEM (a in units of r)."""
    from .scene import MESH_LEVELS, fem_reasons, tension_share_bound

    r = scene.r
    a_disp = (np.pi * wd / 8.0) ** (1.0 / 3.0)       # JKR radii (units of r)
    a_force = 9.0 ** (1.0 / 3.0) * a_disp
    dmax = scene.delta_max if scene.delta_max is not None else 0.25 * r
    a_nat = float(ref.sneddon_contact_radius(dmax, r)) / r
    a_min = max(min(0.02, 0.5 * a_disp), 1e-4)
    a_max = min(0.9, max(1.1 * a_nat, 2.0 * a_force))
    d_pos = np.array([dmax])
    settings, reasons, _ = fem_reasons(scene, d_pos, tension_share_bound(scene, d_pos))
    level = [g for g, _ in MESH_LEVELS].index(settings["grading"])
    level = min(level, len(ADHESIVE_LEVEL_ERR) - 1)
    surface, why = _adhesive_surface(scene, w)
    capped = surface == "exact" and level > EXACT_ADH_MAX_LEVEL
    if surface == "exact":
        level = min(level, EXACT_ADH_MAX_LEVEL)
    g_s, g_b = MESH_LEVELS[level]
    settings.update(surface="linear", grading=g_s, bulk_grading=g_b, h_min=a_min / 10.0)
    reasons = [x for x in reasons if not x.startswith(("surface area", "mesh level"))]
    tension = "linearised tension" if surface == "linear" else "exact surface area"
    reasons.append(f"adhesion w = {w:.4g} J/m^2 (w/(E* r) = {wd:.3g}): JKR-type short range, "
                   f"frictionless, {tension}; the curve is parameterised by the contact "
                   f"radius a in [{a_min:.3g}, {a_max:.3g}] r (the FEM resolves a >= 10 h_min)")
    reasons.append(why)
    err = ADHESIVE_LEVEL_ERR[level]
    if surface == "exact":
        err += EXACT_ADH_LEVEL_ERR[level]
    elif scene.t > 0:
        err += LIN_ADH_C * w / scene.t
    reasons.append(f"mesh level {level}: grading {g_s:g} ({g_b:g} in the bulk), smallest "
                   f"{a_min / 10:.2g} r; measured error vs JKR at t = 0 "
                   f"{ADHESIVE_LEVEL_ERR[level]:.2g}"
                   + (f"; exact-area remainder vs level 4 {EXACT_ADH_LEVEL_ERR[level]:.2g}"
                      if surface == "exact" else "")
                   + (f" (exact-area mode capped at level {EXACT_ADH_MAX_LEVEL}: finer costs "
                      "minutes per curve)" if capped else ""))
    return settings, reasons, level, a_min, a_max, surface, err


def _adhesive_warnings(scene: Scene, w: float, omega: float, surface: str) -> list[str]:
    warnings = []
    if surface == "linear" and scene.t > 0 and w / scene.t > 0.1:
        warnings.append(f"w/t = {w / scene.t:.3g}: linearised tension needs w << t (the slope "
                        "jump at the contact line is ~sqrt(2 w/t)); the pull-off may be off by "
                        f"~{LIN_ADH_C * w / scene.t:.2g}: use --surface exact (or auto)")
    if surface == "exact" and scene.t > 0 and w > 2 * scene.t:
        warnings.append(f"w/t = {w / scene.t:.3g} > 2: a membrane of tension t would wrap the "
                        "tip (Young-Dupre has no contact angle); the graph surface of the "
                        "model cannot fold, the elastic bulk carries the rest near the edge, "
                        "and the edge zone is set by the mesh: no accuracy is claimed there")
    if 0 < omega < 1:
        warnings.append(f"omega = {omega:.3g} (Hui et al.): the tension's edge zone t/E* is "
                        "smaller than the contact-edge elements; the force at the "
                        "displacement-control jump (pull_off_displacement_N) drifted by 2-4 % "
                        "between mesh levels 2 and 6 for omega <= 0.3 and is not converged; "
                        "the force-control pull-off by <= 0.6 % "
                        "(benchmarks/adhesion_accuracy.py)")
    return warnings


def simulate_adhesive(scene: Scene, w: float, n: int = 200, k: float | None = None
                      ) -> Simulation:
    """Adhesive force curve (JKR-type, work of adhesion w in J/m^2) of a scene, both branches.

    The curve is parameterised by the contact radius a (n radii, geometric, from well below
    the displacement-control pull-off to beyond the natural radius at scene.delta_max); F(delta)
    is multivalued. Frictionless, linearised surface tension (afmfit.fem.adhesion). `branch`
    per point: 'stable' where d delta/da > 0 (reached under displacement control), 'unstable'
    otherwise. k: cantilever stiffness (N/m) for the jump-off force (optional).

    Parameters
    ----------
    scene : Scene
    w : float
        Work of adhesion (J/m^2), > 0.
    n : int
        Contact radii along the curve.
    k : float, optional
        Cantilever stiffness (N/m) for the jump-off force.

    Returns
    -------
    Simulation
        Its details carry pull_off_N (force control), pull_off_displacement_N (force at the
        jump under displacement control), contact_radius_m and branch per point, and the
        adhesion block.

    Raises
    ------
    InputError
        A bad w or k, bonded contact, or an adhesive curve the mesh does not resolve.
    """
    from .errors import InputError
    from .fem.adhesion import AdhesiveContact
    from .fem.solve import SolverSettings, get_model

    t0 = time.perf_counter()
    _check_adhesive_inputs(scene, w, k)
    r, Es = scene.r, scene.E_star
    wd = w / (Es * r)
    settings, reasons, level, a_min, a_max, surface, err = _adhesive_plan(scene, w, wd)
    mu = scene.E / (2.0 * (1.0 + scene.nu))
    omega = float(refa.hui_omega(scene.t, mu, r, w)) if scene.t > 0 else 0.0
    warnings = _adhesive_warnings(scene, w, omega, surface)
    mu_tabor = float(refa.tabor_parameter(r, Es, w, TABOR_Z0))
    lam = float(refa.maugis_parameter(r, Es, w, w / (0.97 * TABOR_Z0)))
    P_md = refa.maugis_dugdale_pull_off_force(r, Es, w, w / (0.97 * TABOR_Z0))
    reasons.append(f"Tabor parameter mu = {mu_tabor:.3g} (range z0 = {TABOR_Z0:.2g} m; Maugis "
                   f"lambda = 1.16 mu = {lam:.3g}): "
                   + ("short-range JKR-type adhesion applies" if mu_tabor >= TABOR_JKR_MIN
                      else "the adhesion's range matters (toward DMT)"))
    if mu_tabor < TABOR_JKR_MIN:
        warnings.append(f"Tabor parameter mu = {mu_tabor:.3g} < {TABOR_JKR_MIN:g} (z0 = "
                        f"{TABOR_Z0:.2g} m): the surface forces' range is not short against "
                        "the elastic neck; at t = 0 the Maugis-Dugdale pull-off is "
                        f"{-P_md / (np.pi * w * r):.3f} pi w r, not JKR's 1.5 "
                        "(maugis_pull_off_N); the model here is JKR-type")
    model = get_model(SolverSettings(**settings))
    extra = {}
    try:
        ac = AdhesiveContact.from_model(model, scene.tau, a_max=a_max, a_min=a_min)
        if surface == "exact":
            from .fem.adhesion_exact import ExactAdhesiveContact

            ex = ExactAdhesiveContact(ac, model, wd)
            a = np.geomspace(ex.a_range[0], ex.a_range[1], n)
            d, F = ex.curve(a)
            po, pd = ex.pull_off("force"), ex.pull_off("displacement")
            pk = ex.pull_off("spring", k / (Es * r)) if k is not None else None
            warnings += [f"exact-area adhesive mode: {x}" for x in ex.notes]
            if ex.penetration > 1e-9:
                warnings.append(f"the free surface penetrates the tip by up to "
                                f"{ex.penetration * r:.3g} m at fixed contact radius")
            extra = {"max_surface_slope": ex.max_slope,
                     "newton_iterations": ex.newton_iterations,
                     "linearised_pull_off_N": ac.pull_off(wd, "force")[0] * Es * r * r}
        else:
            a = np.geomspace(ac.a_range[0], ac.a_range[1], n)
            d, F = ac.curve(a, wd)
            po = ac.pull_off(wd, "force")
            pd = ac.pull_off(wd, "displacement")
            pk = ac.pull_off(wd, "spring", k / (Es * r)) if k is not None else None
    except ValueError as exc:
        raise InputError(f"adhesive curve: {exc}") from None
    slope = np.gradient(d, a)
    fS, lS = Es * r * r, r
    details = {
        "pull_off_N": po[0] * fS, "pull_off_displacement_N": pd[0] * fS,
        "contact_radius_m": (a * lS).tolist(),
        "branch": np.where(slope > 0, "stable", "unstable").tolist(),
        "adhesion": {"w_J_m2": w, "pull_off_delta_m": po[1] * lS,
                     "pull_off_contact_radius_m": po[2] * lS,
                     "pull_off_displacement_delta_m": pd[1] * lS,
                     "pull_off_displacement_contact_radius_m": pd[2] * lS,
                     "jump_off_N": None if pk is None else pk[0] * fS,
                     "jump_off_k_N_m": k,
                     "jkr_pull_off_N": float(refa.jkr_pull_off_force(r, w)),
                     "hui_omega": omega,
                     "tabor_mu": mu_tabor, "tabor_z0_m": TABOR_Z0, "maugis_lambda": lam,
                     "maugis_pull_off_N": P_md,
                     "surface": surface, **extra,
                     "model": "frictionless, linearised tension (afmfit.fem.adhesion)"
                     if surface == "linear" else "frictionless, exact surface area, w on the "
                     "cap area (afmfit.fem.adhesion_exact)"},
        "fem": {"n_dofs": model.n_dofs, "n_surface_nodes": int(model.surface.n)}}
    p = Plan("fem-adhesive", reasons, err, settings)
    return Simulation(scene, d * lS, F * fS, p, warnings,
                      {**model.timings, "total_s": time.perf_counter() - t0}, details)
