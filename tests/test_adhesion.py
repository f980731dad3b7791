"""Adhesion (issue 14, solver core): the JKR references and the adhesive FEM contact.

References in SI units; the FEM in its units (r = 1, E* = 1, w in E* r, tau = t/(r E*)).
Tolerances are maxima over the stated contact radii; measured values are in
benchmarks/results/adhesion_accuracy.txt.
"""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq

from afmfit import reference as R
from afmfit import reference_adhesion as RA

R_TIP = 50e-9
E_STAR = 2.0e6
W_ADH = 0.02     # J/m^2
T_SURF = 0.03


# ---------------------------------------------------------------- references
def test_jkr_w0_is_hertz_and_sneddon():
    a = np.linspace(0.01, 0.9, 50) * R_TIP
    np.testing.assert_allclose(RA.jkr_force_from_a(a, R_TIP, E_STAR, 0.0),
                               4 * E_STAR * a**3 / (3 * R_TIP), rtol=1e-14)
    np.testing.assert_allclose(RA.jkr_delta_from_a(a, R_TIP, E_STAR, 0.0), a * a / R_TIP,
                               rtol=1e-14)
    np.testing.assert_allclose(RA.jkr_sphere_force_from_a(a, R_TIP, E_STAR, 0.0),
                               R.sneddon_force_from_a(a, R_TIP, E_STAR), rtol=1e-14)
    np.testing.assert_allclose(RA.jkr_sphere_delta_from_a(a, R_TIP, E_STAR, 0.0),
                               R.sneddon_delta(a, R_TIP), rtol=1e-14)


def _d(f, a, h=1e-6):
    return (f(a * (1 + h)) - f(a * (1 - h))) / (2 * h * a)


@pytest.mark.parametrize("control", ["force", "displacement"])
def test_jkr_pull_off_is_the_extremum(control):
    """dF/da = 0 (force control) or d delta/da = 0 (displacement control) at the closed forms."""
    a = RA.jkr_pull_off_contact_radius(R_TIP, E_STAR, W_ADH, control)
    fF = lambda x: RA.jkr_force_from_a(x, R_TIP, E_STAR, W_ADH)  # noqa: E731
    fd = lambda x: RA.jkr_delta_from_a(x, R_TIP, E_STAR, W_ADH)  # noqa: E731
    if control == "force":
        assert abs(_d(fF, a)) * a <= 1e-7 * abs(fF(a))
    else:
        assert abs(_d(fd, a)) * a <= 1e-7 * abs(fd(a))
    assert fF(a) == pytest.approx(RA.jkr_pull_off_force(R_TIP, W_ADH, control), rel=1e-12)
    # and it is the minimum over a: a brute-force scan does not go lower
    scan = np.linspace(0.2, 5, 20001) * a
    f = fF(scan) if control == "force" else fd(scan)
    ref = fF(a) if control == "force" else fd(a)
    assert f.min() >= ref * (1 + 1e-9)


def test_jkr_sphere_pull_off_tends_to_paraboloid():
    """Exact sphere -> paraboloid as a/r -> 0 (difference O((a/r)^2))."""
    for w, tol in ((1e-6, 1e-3), (1e-4, 2e-2)):
        for control in ("force", "displacement"):
            F, a = RA.jkr_sphere_pull_off(R_TIP, E_STAR, w, control)
            Fp = RA.jkr_pull_off_force(R_TIP, w, control)
            x = a / R_TIP
            assert abs(F / Fp - 1) <= tol and abs(F / Fp - 1) <= 2 * x * x + 1e-9
    with pytest.raises(ValueError):
        RA.jkr_pull_off_force(R_TIP, W_ADH, "speed")


def test_liquid_limit_pull_off():
    """Liquid-like limit: dF/da = 0 at a = r sqrt(w/(2t)) and F there = -pi w r."""
    f = lambda x: RA.liquid_adhesion_force_from_a(x, R_TIP, T_SURF, W_ADH)  # noqa: E731
    a_star = brentq(lambda x: _d(f, x), 1e-3 * R_TIP, R_TIP)
    assert a_star == pytest.approx(R_TIP * np.sqrt(W_ADH / (2 * T_SURF)), rel=1e-6)
    assert f(a_star) == pytest.approx(RA.liquid_pull_off_force(R_TIP, W_ADH), rel=1e-12)
    # the exact sphere's slope only raises the force (a/sqrt(r^2-a^2) > a/r)
    assert RA.liquid_adhesion_force_from_a(a_star, R_TIP, T_SURF, W_ADH, sphere=True) > f(a_star)


def test_hui_omega():
    """omega = t (mu r)^(-2/3) (9 pi w/4)^(-1/3), dimensionless (invariant under SI scaling)."""
    om = RA.hui_omega(T_SURF, E_STAR / 4, R_TIP, W_ADH)
    assert om == pytest.approx(T_SURF / ((E_STAR / 4 * R_TIP) ** (2 / 3)
                                         * (9 * np.pi * W_ADH / 4) ** (1 / 3)), rel=1e-14)
    # lengths x2, moduli x3, tensions x6 (same tau and w/(E* r)): same omega
    assert RA.hui_omega(6 * T_SURF, 3 * E_STAR / 4, 2 * R_TIP, 6 * W_ADH) == pytest.approx(om)


# ---------------------------------------------------------------- the FEM adhesive contact
from afmfit.fem.adhesion import AdhesiveContact  # noqa: E402
from afmfit.fem.solve import SolverSettings, get_model  # noqa: E402

# test_fem's COARSE mesh (planner level 2, shared through get_model's cache) and level 0
LEVEL2 = dict(grading=0.2, bulk_grading=0.8, h_min=3e-3, D=1e4)
LEVEL0 = dict(LEVEL2, grading=0.4)
W_JKR = 2e-4   # w/(E* r): pull-off radii 0.043 r (displacement) and 0.089 r (force)


def contact(tau, nu=0.5, **mesh):
    return AdhesiveContact.from_model(get_model(SolverSettings(nu=nu, **(mesh or LEVEL2))), tau)


def jkr_errors(ac, w=W_JKR):
    """Errors vs the exact-sphere JKR for a/r <= 0.1: F, delta (over max|.|), pull-offs."""
    a = np.geomspace(ac.a_range[0], 0.1, 200)
    d, F = ac.curve(a, w)
    Fr, dr = RA.jkr_sphere_force_from_a(a, 1, 1, w), RA.jkr_sphere_delta_from_a(a, 1, 1, w)
    out = {"F": np.abs(F - Fr).max() / np.abs(Fr).max(),
           "delta": np.abs(d - dr).max() / np.abs(dr).max()}
    for control in ("force", "displacement"):
        F_po, _, a_po = ac.pull_off(w, control)
        F_ref, a_ref = RA.jkr_sphere_pull_off(1, 1, w, control)
        out[control] = abs(F_po / F_ref - 1)
        out[control + "_a"] = abs(a_po / a_ref - 1)
    return out


def test_fem_jkr_at_t0():
    """(i) tau = 0: F(a), delta(a) within 1 % of the exact-sphere JKR for a/r <= 0.1, and the
    pull-off under force and displacement control (force and contact radius) within 1 %;
    the errors fall under refinement (level 0 -> level 2)."""
    e2 = jkr_errors(contact(0.0))
    e0 = jkr_errors(contact(0.0, **LEVEL0))
    for key, v in e2.items():
        assert v <= 1e-2, f"{key}: {v:.2e}"
    assert e2["F"] < e0["F"] and e2["delta"] < e0["delta"]
    # the paraboloid's pull-offs, to the sphere's O((a/r)^2) difference
    F_po = contact(0.0).pull_off(W_JKR, "force")[0]
    assert F_po / RA.jkr_pull_off_force(1, W_JKR) == pytest.approx(1, abs=1e-2)
    F_pd = contact(0.0).pull_off(W_JKR, "displacement")[0]
    assert F_pd / RA.jkr_pull_off_force(1, W_JKR, "displacement") == pytest.approx(1, abs=1e-2)


def griffith_ratio(ac, w, a_max=0.1):
    """[U_{k+1}(delta) - U_k(delta)]/(A_{k+1} - A_k)/w - 1 on the node sets, delta on the curve."""
    s = ac.sets
    k = np.nonzero((s.a[:-1] >= ac.a_range[0]) & (s.a[1:] <= a_max))[0]
    d, _ = ac.curve(0.5 * (s.a[k] + s.a[k + 1]), w)
    U1 = 0.5 * s.K[k + 1] * d * d - s.b[k + 1] * d + s.c[k + 1]
    U0 = 0.5 * s.K[k] * d * d - s.b[k] * d + s.c[k]
    return np.abs((U1 - U0) / (np.pi * (s.a[k + 1] ** 2 - s.a[k] ** 2)) / w - 1).max()


@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_fem_discrete_energy_differences(tau):
    """(ii) The curve satisfies the discrete Griffith condition on the node sets for a/r <= 0.1:
    ratio - 1 within 2 % on level 2 (G ~ s^2, so this is the adhesive offset s = delta_1 -
    delta within 1 %, the brief's tolerance), and converging under refinement (level 0 -> 2:
    at least 3x smaller). Measured: 1.1e-3 (tau = 0) and 1.05e-2 (tau = 0.5) on level 2.

    The ratio is sensitive: an error e in delta_1 changes it by ~2 e/(delta_1 - delta), which
    grows where adhesion is weak against the load (large a at fixed w)."""
    w = 1e-3
    r2 = griffith_ratio(contact(tau), w)
    r0 = griffith_ratio(contact(tau, **LEVEL0), w)
    assert r2 <= 2e-2 and r2 <= r0 / 3, (r0, r2)


def test_fem_force_is_dPi_ddelta():
    """(iii) Along the equilibrium path F = dPi/ddelta, Pi = U - w pi a^2 (1e-3 of max |F|)."""
    ac = contact(0.5)
    w = 1e-3
    a = np.geomspace(ac.a_range[0], 0.4, 2001)
    d, F = ac.curve(a, w)
    Pi = ac.energy(a, d) - w * np.pi * a * a
    dPi = np.gradient(Pi, d)
    assert np.abs(dPi - F)[2:-2].max() <= 1e-3 * np.abs(F).max()


@pytest.mark.parametrize("tau", [0.0, 0.5])
def test_fem_w0_is_the_non_adhesive_solver(tau):
    """(iv) w = 0 gives today's non-adhesive force within 1e-3 (the exact path through its
    segment mid-points, `force_smooth`; the raw path lies up to ~1.4e-3 below Sneddon at its
    kinks), and at tau = 0 Sneddon within 1e-3."""
    ac = contact(tau)
    a = np.geomspace(ac.a_range[0], 0.45, 40)
    d, F = ac.curve(a, 0.0)
    res = get_model(SolverSettings(nu=0.5, **LEVEL2)).sweep(tau, d)
    assert np.abs(F / res.path.force_smooth(d) - 1).max() <= 1e-3
    if tau == 0.0:
        assert np.abs(F / R.sneddon_force(d, 1, 1) - 1).max() <= 1e-3


def test_fem_liquid_limit():
    """(v) tau = 30 (a << t/E*): F(a) within 1 % (of max |F|) of the liquid-like limit with the
    sphere's slope for a/r <= 0.1, and the pull-off within 1 % of -pi w r (nu = 0.5; nu = 0.3
    in benchmarks/adhesion_accuracy.py)."""
    tau = 30.0
    w = 2 * tau * 0.06**2     # pull-off at a = 0.06 r; w/t = 7e-3
    ac = contact(tau)
    a = np.geomspace(ac.a_range[0], 0.1, 100)
    F = ac.curve(a, w)[1]
    Fl = RA.liquid_adhesion_force_from_a(a, 1, tau, w, sphere=True)
    assert np.abs(F - Fl).max() <= 1e-2 * np.abs(Fl).max()
    assert ac.pull_off(w)[0] / RA.liquid_pull_off_force(1, w) == pytest.approx(1, abs=1e-2)


def test_fem_hui_omega_trend():
    """(vi) The pull-off magnitude falls monotonically from ~1.5 pi w r (omega -> 0, JKR) to
    pi w r (omega -> inf, liquid-like) with Hui et al.'s omega; nu = 0.5 (mu = E*/4), w chosen
    per omega so that the pull-off radius stays ~0.08 r."""
    out = []
    for om in (0.01, 0.3, 3.0, 100.0):
        w, tau = _omega_case(om, 0.08)
        assert RA.hui_omega(tau, 0.25, 1.0, w) == pytest.approx(om, rel=1e-12)
        out.append(-contact(tau).pull_off(w)[0] / (np.pi * w))
    assert np.all(np.diff(out) < 0), out
    assert out[0] == pytest.approx(1.5, abs=0.03) and out[-1] == pytest.approx(1.0, abs=0.01)


def _omega_case(om, a_target):
    """(w, tau) at Hui's omega with the pull-off radius ~a_target (nu = 0.5, mu = E*/4)."""
    def radius(lw):
        w = np.exp(lw)
        tau = om * (9 * np.pi * w / 4) ** (1 / 3) / 4 ** (2 / 3)
        a_j, a_l = (9 * np.pi * w / 8) ** (1 / 3), np.sqrt(w / (2 * tau))
        return (a_j**-2 + a_l**-2) ** -0.5 - a_target
    w = np.exp(brentq(radius, np.log(1e-8), np.log(1e3)))
    return w, om * (9 * np.pi * w / 4) ** (1 / 3) / 4 ** (2 / 3)


def test_fem_hui_omega_collapse():
    """(vi) Hui et al.: the pull-off depends on omega alone. At omega = 1, three (tau, w) pairs
    whose pull-off radii are 0.05, 0.08 and 0.12 r (w over a factor 14) give P/(pi w r) within
    2 % of each other (the collapse is exact for small slopes and a paraboloid; the sphere's
    O((a/r)^2) ~ 1.4 % at 0.12 r and the discretisation ~0.5 % remain)."""
    P = []
    for a_target in (0.05, 0.08, 0.12):
        w, tau = _omega_case(1.0, a_target)
        P.append(-contact(tau).pull_off(w)[0] / (np.pi * w))
    assert max(P) / min(P) - 1 <= 2e-2, P
    assert 1.0 < min(P) and max(P) < 1.5


def test_fem_spring_jump_off():
    """A cantilever of stiffness k: k -> inf gives the displacement-control jump, k -> 0 the
    force-control pull-off (1e-4), and the jump-off force falls monotonically in between."""
    ac = contact(0.0)
    Fd, Ff = ac.pull_off(W_JKR, "displacement")[0], ac.pull_off(W_JKR, "force")[0]
    ks = (1e-6, 1e-2, 1e-1, 1.0, 10.0, 1e4)
    Fk = [ac.pull_off(W_JKR, "spring", k)[0] for k in ks]
    assert Fk[0] == pytest.approx(Ff, rel=1e-4) and Fk[-1] == pytest.approx(Fd, rel=1e-4)
    assert np.all(np.diff(Fk) > 0), Fk
    with pytest.raises(ValueError, match="stiffness"):
        ac.pull_off(W_JKR, "spring")


def test_fem_adhesion_bad_input():
    ac = contact(0.0)
    with pytest.raises(ValueError, match="resolved range"):
        ac.curve(0.9, 1e-3)
    with pytest.raises(ValueError, match="work of adhesion"):
        ac.curve(0.05, -1.0)
    bonded = SimpleNamespace(settings=SolverSettings(contact="bonded", **LEVEL0))
    with pytest.raises(ValueError, match="frictionless only"):
        AdhesiveContact.from_model(bonded, 0.0)


# ---------------------------------------------------------------- afmfit simulate --w
def _cli(*args):
    from click.testing import CliRunner

    from afmfit.cli import main

    return CliRunner().invoke(main, ["simulate", *args])


def test_cli_simulate_w_json_is_jkr_at_t0():
    """--w at t = 0: pull-offs within 1 % of the exact-sphere JKR (SI), both branches labelled,
    the jump-off of a finite cantilever between force and displacement control."""
    r, E, nu, w = 50e-9, 1e6, 0.5, 2e-4
    res = _cli("--r", str(r), "--E", str(E), "--nu", str(nu), "--w", str(w), "--n", "60",
               "--accuracy", "1e-2", "--k", "0.01", "--json")
    assert res.exit_code == 0, res.output
    import json

    out = json.loads(res.output)
    Es = R.reduced_modulus(E, nu)
    assert out["plan"]["model"] == "fem-adhesive"
    assert out["pull_off_N"] / RA.jkr_sphere_pull_off(r, Es, w)[0] == pytest.approx(1, abs=1e-2)
    assert (out["pull_off_displacement_N"] / RA.jkr_sphere_pull_off(r, Es, w, "displacement")[0]
            == pytest.approx(1, abs=1e-2))
    assert out["pull_off_N"] < out["adhesion"]["jump_off_N"] < out["pull_off_displacement_N"]
    a = np.array(out["contact_radius_m"])
    assert a.size == len(out["branch"]) == len(out["force_N"]) == 60
    assert set(out["branch"]) == {"stable", "unstable"} and np.all(np.diff(a) > 0)
    # stable where delta grows with a; F(a) there follows JKR (sphere) within 1 % of max |F|
    stable = np.array(out["branch"]) == "stable"
    assert np.all(np.diff(np.array(out["delta_m"])[stable]) > 0)
    sel = a <= 0.1 * r
    F_ref = RA.jkr_sphere_force_from_a(a[sel], r, Es, w)
    assert np.abs(np.array(out["force_N"])[sel] - F_ref).max() <= 1e-2 * np.abs(F_ref).max()


def test_cli_simulate_w_with_tension():
    """t > 0 (omega ~ 2.4): tension lowers the force-control pull-off below JKR toward the
    liquid-like -pi w r; at omega < 1 the displacement-control jump is flagged (measured
    level-to-level drift 2-4 % for omega <= 0.3)."""
    import json

    base = ["--r", "50e-9", "--E", "1e6", "--w", "1e-3", "--n", "20", "--accuracy", "1e-2",
            "--json"]
    out = json.loads(_cli(*base, "--t", "0.03").output)
    assert out["adhesion"]["hui_omega"] == pytest.approx(
        RA.hui_omega(0.03, 1e6 / 3, 50e-9, 1e-3), rel=1e-12)
    assert not any("displacement-control jump" in w for w in out["warnings"])
    P = -out["pull_off_N"] / (np.pi * 1e-3 * 50e-9)
    assert 1.0 < P < 1.1
    out = json.loads(_cli(*base, "--t", "0.003").output)
    assert out["adhesion"]["hui_omega"] < 1
    assert any("displacement-control jump" in w for w in out["warnings"])


def test_cli_simulate_w_bad_input_one_line():
    base = ["--r", "50e-9", "--E", "1e6", "--w"]
    for extra in (["-1"], ["1e-3", "--contact", "bonded"], ["1e-3", "--deltas", "0.1"]):
        res = _cli(*base, *extra)
        assert res.exit_code == 2, res.output
        assert res.output.count("\n") == 1 and "error" in res.output
        assert "Traceback" not in res.output
