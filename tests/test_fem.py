"""The FEM solver against exact solutions (issue: the surface-tension contact solver).

Every tolerance is a maximum over the stated depths. Dimensionless units: r = 1, E* = 1,
tau = t/(r E*), forces in E* r^2 (see afmfit.fem).
"""

import warnings

import numpy as np
import pytest

from afmfit import reference as ref
from afmfit.fem.solve import SolverSettings, get_model

# the planner's level 4 mesh: 0.1 x distance at the surface, 0.5 in the bulk
FINE = dict(grading=0.1, bulk_grading=0.5, h_min=0.5 * 0.1 * np.sqrt(1e-3), D=1e4)
COARSE = dict(grading=0.2, bulk_grading=0.8, h_min=3e-3, D=1e4)


def sweep(tau, deltas, **kw):
    return get_model(SolverSettings(**kw)).sweep(tau, np.asarray(deltas, dtype=float))


@pytest.mark.parametrize("nu", [0.3, 0.49999, 0.5])
def test_sneddon_t0(nu):
    """1. t = 0: FEM vs Sneddon <= 0.1 % over delta/r in [0.001, 0.5], frictionless."""
    d = np.geomspace(1e-3, 0.5, 120)
    res = sweep(0.0, d, nu=nu, **FINE)
    err = np.abs(res.force / ref.sneddon_force(d, 1.0, 1.0) - 1)
    assert err.max() <= 1e-3, f"max error {err.max():.2e} at nu = {nu}"
    assert res.settings.use_mixed == (nu > 0.45)


@pytest.mark.parametrize("D", [100.0, 300.0])
def test_drum_limit(D):
    """2. tau = 1e5, bulk kept, exact surface: FEM vs the drum <= 1 % for delta/r in [0.01, 0.5].

    nu = 0.3: at nu = 0.5 an incompressible body with fixed walls cannot change the volume
    under its surface, so its pressure never drops out and the drum is not its limit.
    """
    d = np.linspace(0.01, 0.5, 25)
    res = sweep(1e5, d, nu=0.3, surface="exact", **{**COARSE, "D": D})
    assert res.converged
    err = np.abs(res.force / ref.drum_force(d, 1.0, 1e5, D) - 1)
    assert err.max() <= 1e-2, f"max error {err.max():.2e}"


def seed_case(surface):
    E, nu, t, r = 1e6, 0.42, 0.03, 50e-9
    tau = t / (r * ref.reduced_modulus(E, nu))
    d = np.r_[0.25 * np.arange(1, 51) / 50]  # 50 uniform depths in (0, r/4], 0.125 among them
    res = sweep(tau, d, nu=nu, surface=surface, **COARSE)
    return tau, d, res


@pytest.mark.parametrize("surface", ["linear", "exact"])
def test_seed_case(surface):
    """3. The seed's case (tau ~ 0.49): F/F_Hertz(0.125) in [2.8, 3.1], b in [1.17, 1.25]."""
    tau, d, res = seed_case(surface)
    assert abs(tau - 0.494) < 1e-3
    ratio = res.force[24] / ref.hertz_force(d[24], 1.0, 1.0)
    assert d[24] == 0.125
    assert 2.8 <= ratio <= 3.1, ratio
    fit = ref.powerlaw_fit(d, res.force)
    E_star = ref.reduced_modulus(1e6, 0.42)
    print(f"seed case, {surface} surface: F/F_Hertz(0.125) = {ratio:.3f}, b = {fit.b:.4f}, "
          f"a = {fit.a * E_star * (50e-9) ** (2 - fit.b):.3g} N m^-b (seed: ~3, 1.2, 3.7)")
    assert 1.17 <= fit.b <= 1.25, fit.b


def test_bonded_exact_area():
    """Bonded contact with the exact surface area: converged, within 5 % of frictionless."""
    d = np.linspace(0.01, 0.3, 15)
    bo = sweep(0.5, d, nu=0.3, surface="exact", contact="bonded", **COARSE)
    fr = sweep(0.5, d, nu=0.3, surface="exact", contact="frictionless", **COARSE)
    diff = np.abs(bo.force / fr.force - 1).max()
    print(f"exact area, nu = 0.3, tau = 0.5: bonded vs frictionless differ by {diff:.3g}")
    assert bo.converged and fr.converged and 0 < diff <= 0.05


def test_b_of_tau_against_seed_eq3():
    """4. b(tau) within +-0.06 of the seed's eq. 3 for tau in [0.01, 10], nu = 0.5."""
    d = 0.25 * np.arange(1, 101) / 100
    devs = []
    for tau in np.geomspace(0.01, 10, 7):
        res = sweep(tau, d, nu=0.5, **COARSE)
        b = ref.powerlaw_fit(d, res.force).b
        devs.append(b - ref.seed_eq3_b(tau))
    devs = np.array(devs)
    print("largest deviation of b from eq. 3:", np.abs(devs).max())
    assert np.abs(devs).max() <= 0.06, devs


@pytest.mark.parametrize("nu", [0.3, 0.42, 0.5])
def test_bonded_vs_frictionless(nu):
    """5. nu = 0.5: identical to solver tolerance; nu = 0.3, 0.42: within 5 %."""
    d = np.linspace(0.01, 0.5, 50)
    for tau in (0.0, 0.5):
        fr = sweep(tau, d, nu=nu, contact="frictionless", **COARSE)
        bo = sweep(tau, d, nu=nu, contact="bonded", **COARSE)
        diff = np.abs(bo.force / fr.force - 1).max()
        print(f"nu = {nu}, tau = {tau}: bonded vs frictionless differ by {diff:.3g}")
        if nu == 0.5:
            assert diff < 2e-3  # the finite box and discretisation only
        else:
            assert 1e-4 < diff <= 0.05


def test_bonded_nu05_matches_to_solver_tolerance_on_large_domain():
    """At nu = 0.5 the no-slip condition changes nothing in linear theory; the residue
    shrinks with the domain (radial surface displacement of the finite box)."""
    d = np.linspace(0.01, 0.5, 30)
    diffs = []
    for D in (1e2, 1e4):
        kw = {**COARSE, "D": D}
        fr = sweep(0.0, d, nu=0.5, contact="frictionless", **kw)
        bo = sweep(0.0, d, nu=0.5, contact="bonded", **kw)
        diffs.append(np.abs(bo.force / fr.force - 1).max())
    assert diffs[1] <= diffs[0] and diffs[1] < 1e-3


def test_convergence_nested_meshes():
    """6. Three nested meshes (uniform refinement): the max error over 200 depths falls with
    a fitted order >= 1 (observed order printed)."""
    d = np.geomspace(2e-3, 0.5, 200)
    errs, hs = [], []
    for k in range(3):
        s = dict(grading=0.4, bulk_grading=0.8, h_min=0.02, D=1e4, refine=k)
        res = sweep(0.0, d, nu=0.3, **s)
        errs.append(np.abs(res.force / ref.sneddon_force(d, 1.0, 1.0) - 1).max())
        hs.append(0.5 ** k)
    order = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    print("errors", errs, "observed order", order)
    assert errs[0] > errs[1] > errs[2]
    assert order >= 1.0


def test_energy_consistency_linear():
    """F = dPi/ddelta and integral F ddelta = Pi to ~1e-4 (frictionless, linear surface)."""
    for tau in (0.0, 1.0):
        d = np.linspace(0.0, 0.4, 4001)
        res = sweep(tau, d, nu=0.3, **COARSE)
        dPi = np.gradient(res.energy, d)
        inner = slice(5, -5)
        assert np.abs(dPi[inner] - res.force[inner]).max() <= 1e-4 * res.force.max()
        integral = np.concatenate([[0], np.cumsum(0.5 * (res.force[1:] + res.force[:-1])
                                                  * np.diff(d))])
        assert np.abs(integral - res.energy).max() <= 1e-4 * res.energy.max()


def test_energy_consistency_exact():
    """Same check for the exact surface area (Newton): central differences of Pi at a few
    depths, and the trapezoidal integral of F on a fine grid."""
    eps = 1e-4
    centres = np.array([0.1, 0.2, 0.3])
    d = np.sort(np.r_[centres - eps, centres + eps, np.linspace(0.0, 0.3, 121)[1:]])
    res = sweep(2.0, d, nu=0.3, surface="exact", **COARSE)
    assert res.converged
    for c in centres:
        lo, hi = np.argmin(abs(d - c + eps)), np.argmin(abs(d - c - eps))
        dPi = (res.energy[hi] - res.energy[lo]) / (d[hi] - d[lo])
        F = 0.5 * (res.force[hi] + res.force[lo])
        assert abs(dPi / F - 1) <= 1e-4, (c, dPi, F)
    F = np.r_[0.0, res.force]
    dd = np.r_[0.0, d]
    integral = np.cumsum(0.5 * (F[1:] + F[:-1]) * np.diff(dd))
    big = d >= 0.05
    assert np.abs(integral[big] / res.energy[big] - 1).max() <= 1e-3  # trapezoid O(h^2)


@pytest.mark.parametrize("nu", [0.5, 0.49999])
@pytest.mark.parametrize("tau", [1e-4, 1e3])
def test_hard_cases(nu, tau):
    """7. Finite, positive, monotone, converged, no warnings: nu -> 0.5, tau 1e-4 and 1e3
    (D chosen by the planner), delta/r down to 1e-4."""
    from afmfit.scene import Scene, plan

    scene = Scene(r=1.0, E=1.0 - nu * nu, nu=nu, t=tau, delta_min=1e-4, delta_max=0.5)
    d = np.geomspace(1e-4, 0.5, 40)
    p = plan(scene, d, model="fem")
    s = dict(p.settings)
    s.update(grading=0.2, bulk_grading=0.8, surface="linear")  # coarse and linear: fast
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = sweep(tau, d, **s)
    F = res.force
    assert res.converged and np.all(np.isfinite(F)) and np.all(F > 0)
    assert np.all(np.diff(F) > 0)
    assert res.path.events < 10 * res.path.n_active.max() + 10  # no active-set cycling
    if tau == 1e3:
        assert s["D"] > 1e5


def test_hard_case_exact_surface_large_tau():
    """The exact surface at tau = 1e3 on the planner's huge domain: converged and monotone."""
    from afmfit.scene import Scene, plan

    scene = Scene(r=1.0, E=0.75, nu=0.5, t=1e3, delta_max=0.5)
    d = np.linspace(0.02, 0.5, 13)
    p = plan(scene, d, model="fem")
    assert p.settings["surface"] == "exact" and p.settings["D"] > 1e5
    s = {**p.settings, "grading": 0.3, "bulk_grading": 0.8}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = sweep(1e3, d, **s)
    assert res.converged and np.all(np.diff(res.force) > 0)
    # membrane-dominated: close to the half-space membrane asymptote (its own error ~1/ln)
    approx = ref.membrane_halfspace_force(d, 1.0, 1.0, 1e3)
    assert np.all(np.abs(res.force / approx - 1) < 0.1)


def test_deep_indentation_warns():
    """delta/r = 1.0 is outside small strain: finite, with a validity warning."""
    res = sweep(0.5, [0.5, 1.0], nu=0.3, **COARSE)
    assert np.all(np.isfinite(res.force)) and res.force[1] > res.force[0]
    assert any("validity" in w for w in res.warnings)
