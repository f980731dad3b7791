"""Adhesion with the exact surface area (issue 14): afmfit.fem.adhesion_exact and its planner.

FEM in its units (r = 1, E* = 1, w in E* r, tau = t/(r E*)); references in SI with r = E* = 1.
Coarse meshes (the planner's levels 0 and 2); the longer studies and the measured values are in
benchmarks/adhesion_accuracy.py (exact-area section).
"""

import numpy as np
import pytest

from afmfit import reference_adhesion as RA
from afmfit.fem.adhesion_exact import ExactAdhesiveContact, cap_area
from afmfit.fem.solve import SolverSettings, get_model

LEVEL2 = dict(grading=0.2, bulk_grading=0.8, h_min=3e-3, D=1e4)   # as tests/test_adhesion.py
LEVEL0 = dict(LEVEL2, grading=0.4)


def exact(tau, w, a_max=0.5, **mesh):
    return ExactAdhesiveContact.from_model(
        get_model(SolverSettings(nu=0.5, **(mesh or LEVEL2))), tau, w, a_max=a_max)


# ---------------------------------------------------------------- references
def test_cap_area():
    """The cap 2 pi r^2 (1 - sqrt(1 - a^2/r^2)): r = a gives the hemisphere, a << r pi a^2
    (1 + a^2/(4 r^2)); the FEM's dimensionless cap_area is the same function at r = 1."""
    r = 2e-6
    assert RA.cap_area(r, r) == pytest.approx(2 * np.pi * r * r, rel=1e-14)
    a = np.array([1e-4, 1e-3, 1e-2]) * r
    np.testing.assert_allclose(RA.cap_area(a, r), np.pi * a * a * (1 + (a / r) ** 2 / 4),
                               rtol=1e-6)
    x = np.linspace(0.0, 0.99, 7)
    np.testing.assert_allclose(cap_area(x), 2 * np.pi * (1 - np.sqrt(1 - x * x)), atol=1e-15)


@pytest.mark.parametrize("wt", [0.05, 0.5, 1.0, 1.9])
def test_liquid_exact_pull_off_is_minus_pi_w_r(wt):
    """The exact-area membrane limit: the minimum of F(a) is -pi w r at a = r sqrt(w/(2t)),
    for any w <= 2t (scan over a); F -> the linearised limit at small a and w/t."""
    r, t = 1.0, 1.0
    w = wt * t
    a = np.linspace(1e-4, 0.999, 200001) * r
    F = RA.liquid_exact_adhesion_force_from_a(a, r, t, w)
    i = int(np.argmin(F))
    assert F[i] == pytest.approx(-np.pi * w * r, rel=1e-8)
    assert a[i] == pytest.approx(r * np.sqrt(w / (2 * t)), abs=2e-5)
    small = np.array([1e-3, 3e-3])
    lin = RA.liquid_adhesion_force_from_a(small, r, t, 1e-6)
    ex = RA.liquid_exact_adhesion_force_from_a(small, r, t, 1e-6)
    np.testing.assert_allclose(ex, lin, rtol=2e-3)
    with pytest.raises(ValueError, match="2 t"):
        RA.liquid_exact_adhesion_force_from_a(a, r, t, 2.5 * t)


def _sigma0(lam, r=1.0, E_star=1.0, w=1e-3):
    """The Dugdale stress of Maugis' lambda (K = 4 E*/3)."""
    return lam / (2.0 * np.cbrt(r / (np.pi * w * (4 * E_star / 3) ** 2)))


def test_maugis_dugdale_limits():
    """Maugis (1992): the force-control pull-off falls monotonically from DMT's 2 pi w r
    (lambda -> 0) to JKR's 1.5 pi w r (lambda -> inf), within 1e-3 at lambda = 1e-3 and 1e3;
    at lambda = 1e3 the curve F(a), delta(a) is JKR (paraboloid) and at lambda = 1e-6 it is
    DMT (F = 4 E* a^3/(3r) - 2 pi w r, delta = a^2/r) within 1 % of max |.| (the depth's
    cohesive-zone term falls as sqrt(lambda) only: 2 % of a^2/r at lambda = 1e-3)."""
    r, Es, w = 1.0, 1.0, 1e-3
    lams = (1e-3, 0.1, 0.5, 1.0, 2.0, 10.0, 1e3)
    P = [-RA.maugis_dugdale_pull_off_force(r, Es, w, _sigma0(x)) / (np.pi * w * r)
         for x in lams]
    assert np.all(np.diff(P) < 0), P
    assert P[0] == pytest.approx(2.0, abs=1e-3) and P[-1] == pytest.approx(1.5, abs=1e-3)
    assert RA.maugis_parameter(r, Es, w, _sigma0(0.7)) == pytest.approx(0.7, rel=1e-12)
    a = np.geomspace(0.02, 0.2, 15)
    F, d = RA.maugis_dugdale_from_a(a, r, Es, w, _sigma0(1e3))
    Fj, dj = RA.jkr_force_from_a(a, r, Es, w), RA.jkr_delta_from_a(a, r, Es, w)
    assert np.abs(F - Fj).max() <= 1e-2 * np.abs(Fj).max()
    assert np.abs(d - dj).max() <= 1e-2 * np.abs(dj).max()
    F, d = RA.maugis_dugdale_from_a(a, r, Es, w, _sigma0(1e-6))
    Fd = 4 * Es * a**3 / (3 * r) - 2 * np.pi * w * r
    assert np.abs(F - Fd).max() <= 1e-2 * np.abs(Fd).max()
    assert np.abs(d - a * a / r).max() <= 1e-2 * (a * a / r).max()


def test_tabor_and_maugis_parameters():
    """Tabor's mu and Maugis' lambda: with the Lennard-Jones stress sigma0 = w/(0.97 z0),
    lambda = 1.16 mu (2/0.97 (3/4)^(2/3) pi^(-1/3))."""
    r, Es, w, z0 = 20e-9, 1e9, 0.05, 0.3e-9
    mu = RA.tabor_parameter(r, Es, w, z0)
    assert mu == pytest.approx((r * w * w / (Es * Es * z0**3)) ** (1 / 3), rel=1e-14)
    lam = RA.maugis_parameter(r, Es, w, w / (0.97 * z0))
    assert lam / mu == pytest.approx(2 / 0.97 * 0.75 ** (2 / 3) / np.pi ** (1 / 3), rel=1e-12)
    assert lam / mu == pytest.approx(1.16, abs=5e-3)


# ---------------------------------------------------------------- the exact-area FEM
def test_exact_t0_is_jkr_with_w_on_the_cap():
    """tau = 0: nothing is nonlinear (the remainder U_exact - U_linear of every solved state
    is round-off), and with w released on the cap A_c the Griffith condition is JKR with
    w dA_c/d(pi a^2) = w/sqrt(1 - a^2): F(a), delta(a) within 1 % (of max |.|) of the exact-
    sphere JKR at that w for a/r <= 0.1 (measured 6e-4, 1e-3 on level 2: the linearised mode's
    accuracy), and the force-control pull-off within 1 % of JKR (the cap's O(a^2/2) = 0.4 %
    at a = 0.09 r)."""
    w = 2e-4
    ex = exact(0.0, w)
    a = np.geomspace(ex.a_range[0], 0.1, 60)
    d, F = ex.curve(a)
    w_eff = w / np.sqrt(1 - a * a)
    Fr = RA.jkr_sphere_force_from_a(a, 1, 1, w_eff)
    dr = RA.jkr_sphere_delta_from_a(a, 1, 1, w_eff)
    assert np.abs(F - Fr).max() <= 1e-2 * np.abs(Fr).max()
    assert np.abs(d - dr).max() <= 1e-2 * np.abs(dr).max()
    assert ex.pull_off()[0] / RA.jkr_sphere_pull_off(1, 1, w)[0] == pytest.approx(1, abs=1e-2)
    # the remainder at tau = 0 (linear problem): exact Newton energies = the closed forms
    for j in (0, 10, 20):
        U, Fj = ex.solve_set(j, 0.02)
        assert U == pytest.approx(0.5 * ex.K[j] * 4e-4 - ex.b[j] * 0.02 + ex.c[j], rel=1e-10)
        assert Fj == pytest.approx(ex.K[j] * 0.02 - ex.b[j], rel=1e-10)


def test_exact_small_w_over_t_is_the_linearised_mode():
    """tau = 0.5, w/t = 0.01: the pull-offs (force and displacement control) of the exact-area
    and linearised modes differ by less than the linearisation error, estimated as the
    area's relative change s^2/4 at the contact edge, s^2 = a^2 + 2 w/t (the sphere's slope
    and the slope jump; measured 2.6e-3 against the bound 8e-3), and F(a) for a/r <= 0.15
    likewise, against the force scale F_1(a) (the non-adhesive force at that contact radius;
    measured up to 0.77 of the bound)."""
    tau, w = 0.5, 5e-3
    ex = exact(tau, w)
    for control in ("force", "displacement"):
        F, _, a = ex.pull_off(control)
        F_lin = ex.lin.pull_off(w, control)[0]
        bound = (a * a + 2 * w / tau) / 4
        assert abs(F / F_lin - 1) <= bound, (control, F / F_lin - 1, bound)
    a = np.geomspace(ex.a_range[0], 0.15, 50)
    F = ex.curve(a)[1]
    F_lin = ex.lin.curve(a, w)[1]
    assert np.all(np.abs(F - F_lin) <= (a * a + 2 * w / tau) / 4 * np.abs(ex.lin.force1(a)))


def test_exact_liquid_limit():
    """tau = 30 (a << t/E*), w/t = 0.2: the exact-area mode gives the exact membrane limit,
    F(a) within 1 % of max |F| of 2 pi t a sin(arcsin a - theta), cos theta = 1 - w/t, the
    pull-off within 1 % of -pi w r at a within 1 % of r sqrt(w/(2t)) (measured 3e-3, 2.6e-3,
    1e-3 on level 2); the linearised mode misses that pull-off by 4 %."""
    tau = 30.0
    w = 0.2 * tau
    ex = exact(tau, w, a_max=0.6)
    a = ex.a_pairs
    Fr = RA.liquid_exact_adhesion_force_from_a(a, 1, tau, w)
    assert np.abs(ex.force_pairs - Fr).max() <= 1e-2 * np.abs(Fr).max()
    F, _, a_po = ex.pull_off()
    assert F / RA.liquid_pull_off_force(1, w) == pytest.approx(1, abs=1e-2)
    assert a_po == pytest.approx(np.sqrt(w / (2 * tau)), rel=1e-2)
    assert abs(ex.lin.pull_off(w)[0] / RA.liquid_pull_off_force(1, w) - 1) > 3e-2
    assert ex.notes == [] and ex.penetration == 0.0


def griffith_exact(ex):
    """[U(a_k+1, delta) - U(a_k, delta)]/(A_c,k+1 - A_c,k)/w - 1 with the exact-area energies
    of the node sets, delta the curve's depth at the pair, a/r <= 0.25 (beyond, the mesh's far
    grading sets the spacing on every level)."""
    out = []
    A = cap_area(ex.a_sets)
    for j in np.nonzero(ex.a_pairs <= 0.25)[0]:
        d = ex.delta_pairs[j]
        U1, U0 = ex.solve_set(j + 1, d)[0], ex.solve_set(j, d)[0]
        out.append((U1 - U0) / (A[j + 1] - A[j]) / ex.w - 1)
    return np.abs(out).max()


def test_exact_discrete_energy_differences_converge():
    """tau = 0.5, w/t = 0.1: the curve satisfies the discrete Griffith condition on the exact
    energies of the node sets, within 1 % on level 2 and at least 2x better than on level 0
    (measured 4.2e-3 and 1.1e-3). The residual is the linear part's: adjacent vertex sets tie
    two nodes at once, an O(da^2) energy the smooth K'(a) s^2/2 does not carry; the nonlinear
    remainder enters the condition as its exact difference over the pair."""
    g2 = griffith_exact(exact(0.5, 0.05))
    g0 = griffith_exact(exact(0.5, 0.05, **LEVEL0))
    assert g2 <= 1e-2 and g2 <= g0 / 2, (g0, g2)


def path_work_error(ex):
    """max |Pi(a) - Pi(a_0) - integral of F d delta| over the path / max |Pi - Pi(a_0)|,
    Pi = U - w A_c, the integral by the trapezoid rule over the pairs."""
    Pi = ex.energy_pairs - ex.w * cap_area(ex.a_pairs)
    d, F = ex.delta_pairs, ex.force_pairs
    W = np.r_[0.0, np.cumsum(0.5 * (F[1:] + F[:-1]) * np.diff(d))]
    return np.abs(Pi - Pi[0] - W).max() / np.abs(Pi - Pi[0]).max()


def test_exact_force_is_dPi_ddelta_and_converges():
    """tau = 0.5, w/t = 1 (slopes beyond the linearisation, up to ~20 at the contact edge):
    along the equilibrium path F = dPi/ddelta, Pi = U - w A_c: the work of F matches the
    change of Pi within 2 % on level 2 and at least 2x better than on level 0 (the trapezoid
    rule over the pairs; measured 4.7e-2 and 1.4e-2). The force-control pull-off changes by
    less than 2 % from level 0 to level 2 (measured 1.1 %; levels 0-3 in
    benchmarks/adhesion_accuracy.py) while the linearised mode's is 15 % lower."""
    tau, w = 0.5, 0.5
    ex = exact(tau, w, a_max=0.9)
    ex0 = exact(tau, w, a_max=0.9, **LEVEL0)
    e2, e0 = path_work_error(ex), path_work_error(ex0)
    assert e2 <= 2e-2 and e2 <= e0 / 2, (e0, e2)
    P2, P0 = ex.pull_off()[0], ex0.pull_off()[0]
    assert P2 / P0 == pytest.approx(1, abs=2e-2)
    assert ex.lin.pull_off(w)[0] / P2 < 0.85
    assert ex.notes == [] and ex.penetration == 0.0


# ---------------------------------------------------------------- the planner and simulate --w
def _simulate_json(*args):
    import json

    from click.testing import CliRunner

    from afmfit.cli import main

    res = CliRunner().invoke(main, ["simulate", "--r", "1e-6", "--E", "1e6", "--t", "0.02",
                                    "--n", "20", "--accuracy", "0.1", "--json", *args])
    assert res.exit_code == 0, res.output
    return json.loads(res.output)


def test_planner_picks_the_adhesive_surface_from_w_over_t():
    """PDMS-like (E = 1 MPa, t = 20 mN/m, r = 1 um, tau = 0.015): w/t = 1 -> the exact-area
    mode, with the slope jump sqrt(2 w/t) and the linearisation estimate 0.3 w/t in the
    reasons; w/t = 0.05 -> the linearised mode (0.015 below the budget accuracy/3); asking
    --surface exact gives the exact-area mode there too, whose pull-off then differs from
    the linearised one by less than the planner's estimate."""
    ex = _simulate_json("--w", "0.02")
    assert ex["adhesion"]["surface"] == "exact"
    assert any("exact-area" in x and "sqrt(2 w/t) = 1.41" in x for x in ex["plan"]["reasons"])
    assert ex["pull_off_N"] < ex["pull_off_displacement_N"] < 0
    lin = _simulate_json("--w", "0.001")
    assert lin["adhesion"]["surface"] == "linear"
    assert any("linearised: w/t = 0.05" in x for x in lin["plan"]["reasons"])
    ex2 = _simulate_json("--w", "0.001", "--surface", "exact")
    assert ex2["adhesion"]["surface"] == "exact"
    assert abs(ex2["pull_off_N"] / lin["pull_off_N"] - 1) <= 0.3 * 0.05
    assert ex2["adhesion"]["linearised_pull_off_N"] == pytest.approx(lin["pull_off_N"],
                                                                    rel=1e-9)


def test_simulate_reports_tabor_and_maugis():
    """simulate --w reports Tabor's mu (z0 = 0.3 nm) and Maugis' lambda = 1.16 mu with the
    Maugis-Dugdale pull-off at t = 0; a stiff, small contact (mu ~ 1) is flagged (its pull-off
    between JKR's 1.5 and DMT's 2 pi w r), a soft one (PDMS, r = 1 um, w = 1 mJ/m^2: mu = 28)
    is not."""
    from afmfit.reference import reduced_modulus
    from afmfit.simulation import TABOR_JKR_MIN, TABOR_Z0

    soft_out = _simulate_json("--w", "0.001")
    soft = soft_out["adhesion"]
    assert not any("Tabor parameter" in x for x in soft_out["warnings"])
    Es = reduced_modulus(1e6, 0.5)
    assert soft["tabor_mu"] == pytest.approx(RA.tabor_parameter(1e-6, Es, 1e-3, TABOR_Z0))
    assert soft["tabor_mu"] >= TABOR_JKR_MIN
    assert soft["maugis_pull_off_N"] / RA.jkr_pull_off_force(1e-6, 1e-3) == pytest.approx(
        1, abs=1e-3)
    import json

    from click.testing import CliRunner

    from afmfit.cli import main

    res = CliRunner().invoke(main, ["simulate", "--r", "20e-9", "--E", "1e9", "--w", "0.05",
                                    "--n", "20", "--accuracy", "0.1", "--json"])
    out = json.loads(res.output)
    ad = out["adhesion"]
    assert 0.5 < ad["tabor_mu"] < 2 and ad["maugis_lambda"] == pytest.approx(
        1.16 * ad["tabor_mu"], rel=5e-3)
    P = -ad["maugis_pull_off_N"] / (np.pi * 0.05 * 20e-9)
    assert 1.55 < P < 2.0
    assert any("Tabor parameter" in x for x in out["warnings"])


# ---------------------------------------------------------------- Maugis-Dugdale cohesive zone
def test_cohesive_zone_fem_is_maugis_at_t0():
    """The cohesive-zone FEM (afmfit.fem.cohesive) at t = 0 against Maugis (1992), w = 1e-4
    E* r (pull-off radii <= 0.07 r, where the sphere is the paraboloid to ~0.5 %): at
    lambda = 1 the force-control pull-off within 2 % (measured 0.9 % on level 2, 2.1 % on
    level 0) and the zone's outer radius c/a within 2 % of Maugis' m at a/r <= 0.1; at
    lambda = 100 the zone is below the element size and the FEM falls back on JKR's edge
    (its pull-off within 0.5 % of Maugis', which is JKR's there; measured 1e-3)."""
    from afmfit.fem.cohesive import CohesiveContact, dugdale_stress

    w = 1e-4
    fine = get_model(SolverSettings(nu=0.5, **dict(LEVEL2, h_min=1.5e-3)))
    s0 = dugdale_stress(1.0, w)
    assert RA.maugis_parameter(1, 1, w, s0) == pytest.approx(1.0, rel=1e-12)
    cc = CohesiveContact.from_model(fine, 0.0, w, s0, a_max=0.25)
    assert cc.pull_off()[0] / RA.maugis_dugdale_pull_off_force(1, 1, w, s0) == pytest.approx(
        1, abs=2e-2)
    sel = cc.a_pairs <= 0.1
    K = 4.0 / 3.0
    A = cc.a_pairs[sel] / np.cbrt(np.pi * w / K)
    m_ref = np.array([RA._md_m(x, 1.0)[0] for x in A])
    np.testing.assert_allclose(cc.zone_pairs[sel] / cc.a_pairs[sel], m_ref, rtol=2e-2)
    s0 = dugdale_stress(100.0, w)
    cc = CohesiveContact.from_model(get_model(SolverSettings(nu=0.5, **LEVEL0)), 0.0, w, s0,
                                    a_max=0.25)
    assert cc.pull_off()[0] / RA.maugis_dugdale_pull_off_force(1, 1, w, s0) == pytest.approx(
        1, abs=5e-3)
