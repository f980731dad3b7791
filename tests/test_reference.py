"""Physics checks of the reference solutions in afmfit.reference (SI units)."""

from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, optimize, special

from afmfit import reference as R

# a typical AFM configuration (seed, fig. 6): r = 50 nm, E = 1 MPa, nu = 0.42, t = 0.03 N/m
R_TIP = 50e-9
E_STAR = R.reduced_modulus(1e6, 0.42)
T_SURF = 0.03


def test_reduced_modulus():
    assert R.reduced_modulus(3.0, 0.5) == pytest.approx(3.0 / 0.75, rel=1e-15)
    np.testing.assert_allclose(R.reduced_modulus(2.0, [0.0, 0.3]), [2.0, 2.0 / 0.91], rtol=1e-15)


def test_hertz_scaling():
    d = np.array([1e-9, 4e-9])
    F = R.hertz_force(d, R_TIP, E_STAR)
    assert F[1] / F[0] == pytest.approx(4.0**1.5, rel=1e-14)
    assert F[0] == pytest.approx(4 / 3 * E_STAR * np.sqrt(R_TIP * d[0]) * d[0], rel=1e-14)


# ---------------------------------------------------------------- Sneddon
def _sneddon_closed(a, r, E):
    """Sneddon's formulas exactly as printed, with plain logarithms."""
    lg = np.log((r + a) / (r - a))
    return 0.5 * a * lg, 0.5 * E * ((a * a + r * r) * lg - 2 * a * r)


def test_sneddon_force_from_a_matches_closed_form():
    # moderate a/r, where the plain-log form is accurate to ~1e-14
    x = np.linspace(0.05, 0.95, 37)
    d_ref, F_ref = _sneddon_closed(x * R_TIP, R_TIP, E_STAR)
    np.testing.assert_allclose(R.sneddon_delta(x * R_TIP, R_TIP), d_ref, rtol=1e-13)
    np.testing.assert_allclose(R.sneddon_force_from_a(x * R_TIP, R_TIP, E_STAR), F_ref, rtol=1e-11)
    # series/closed-form switch at x = 0.5 is seamless
    g = R._sneddon_g(np.array([0.5 - 1e-12, 0.5]))
    assert g[1] / g[0] - 1 == pytest.approx(0.0, abs=1e-11)


def test_sneddon_small_a_is_hertz_with_right_rate():
    # series: F/(E* r^2) = 4/3 x^3 + 8/15 x^5 + ..., delta/r = x^2 + x^4/3 + ...
    # => F/F_H(delta) = 1 + (8/15 / (4/3) - 3/2 * 1/3) delta/r + O(delta^2/r^2)
    slope = (8 / 15) / (4 / 3) - 1.5 * (1 / 3)
    d = np.logspace(-8, -2, 25) * R_TIP
    ratio = R.sneddon_force(d, R_TIP, E_STAR) / R.hertz_force(d, R_TIP, E_STAR)
    dev = (ratio - 1) / (d / R_TIP) - slope
    # remainder is O(delta/r); roundoff 1e-15/(delta/r) dominates at the smallest depth
    assert np.all(np.abs(dev) < 0.1 * d / R_TIP + 2e-15 / (d / R_TIP))
    # force from a at small a/r: 4 E* a^3/(3r), with no cancellation loss at a/r = 1e-5
    a = 1e-5 * R_TIP
    assert R.sneddon_force_from_a(a, R_TIP, E_STAR) == pytest.approx(
        4 / 3 * E_STAR * a**3 / R_TIP * (1 + 0.4 * (a / R_TIP) ** 2), rel=1e-14
    )


def test_sneddon_contact_radius_round_trips():
    d = np.logspace(-8, 0, 81) * R_TIP
    a = R.sneddon_contact_radius(d, R_TIP)
    np.testing.assert_allclose(R.sneddon_delta(a, R_TIP), d, rtol=1e-13)
    # the other way, up to a/r close to 1 (delta/r ~ 13)
    x = np.concatenate([np.logspace(-6, -0.1, 40), 1 - np.logspace(-2, -11, 10)])
    back = R.sneddon_contact_radius(R.sneddon_delta(x * R_TIP, R_TIP), R_TIP)
    np.testing.assert_allclose(back, x * R_TIP, rtol=1e-13)


def test_sneddon_contact_radius_against_brentq():
    for dr in (1e-8, 3e-4, 0.2, 1.0, 5.0):
        a_ref = optimize.brentq(
            lambda x, dr=dr: x * np.arctanh(x) - dr, 0.0, 1 - 1e-16, xtol=1e-300, rtol=1e-15
        )
        a = R.sneddon_contact_radius(dr * R_TIP, R_TIP)
        assert a == pytest.approx(a_ref * R_TIP, rel=1e-13)


def test_sneddon_fast_solver_matches_bracketed_and_round_trips():
    # fast guess + 3 Newton steps vs the slow bracketed Newton, delta/r from 1e-10 to 1e3
    dr = np.logspace(-10, 3, 2001)
    u = R._sneddon_u(dr)
    np.testing.assert_allclose(u, R._sneddon_u_bracketed(dr), rtol=1e-14, atol=0)
    # direct evaluation of delta(a): a artanh(a/r) = delta, here via u (x -> 1 is exact in u)
    np.testing.assert_allclose(u * np.tanh(u), dr, rtol=1e-14, atol=0)
    a = R.sneddon_contact_radius(dr * R_TIP, R_TIP)
    small = a < 0.999 * R_TIP  # delta(a) in a is itself ill-conditioned as a -> r
    np.testing.assert_allclose(R.sneddon_delta(a[small], R_TIP), dr[small] * R_TIP, rtol=1e-13)
    # the guess alone (no Newton step) leaves the fallback to the bracketed solver; the result
    # is the same, and extremes of the double range are handled without warnings
    np.testing.assert_allclose(R._sneddon_u(dr, newton_steps=0), u, rtol=1e-14)
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        ext = R._sneddon_u(np.array([5e-324, 1e-300, 1e300, 1.7e308]))
    np.testing.assert_allclose(ext[1:] * np.tanh(ext[1:]), [1e-300, 1e300, 1.7e308], rtol=1e-15)
    # force is continuous and increasing across the guess switch (d = 2) and x = 0.5
    dd = np.linspace(0.2, 3.0, 2001) * R_TIP
    assert np.all(np.diff(R.sneddon_force(dd, R_TIP, E_STAR)) > 0)


def test_sneddon_vectorised_and_guards():
    d = np.array([[0.0, 1e-9], [2e-9, 3e-9]])
    a = R.sneddon_contact_radius(d, R_TIP)
    assert a.shape == d.shape and a[0, 0] == 0.0
    assert R.sneddon_force(d, R_TIP, E_STAR).shape == d.shape
    assert np.isnan(R.sneddon_contact_radius(-1e-9, R_TIP))
    assert R.sneddon_force(0.0, R_TIP, E_STAR) == 0.0


def test_sneddon_large_depth_finite():
    # a -> r: F = E* r^2 [(1 + x^2) u - x], u -> delta/r, x -> 1 => F -> E* r (2 delta - r)
    d = np.array([20.0, 100.0, 1e3]) * R_TIP
    F = R.sneddon_force(d, R_TIP, E_STAR)
    assert np.all(np.isfinite(F))
    np.testing.assert_allclose(F, E_STAR * R_TIP * (2 * d - R_TIP), rtol=1e-12)
    # monotone over the whole range
    dd = np.logspace(-8, 3, 400) * R_TIP
    assert np.all(np.diff(R.sneddon_force(dd, R_TIP, E_STAR)) > 0)


# ---------------------------------------------------------------- drum
@pytest.mark.parametrize("D_over_r", [1.5, 100.0, 1e4])
def test_drum_closed_form_vs_quadrature(D_over_r):
    r, D = R_TIP, D_over_r * R_TIP
    for x in (1e-4, 0.01, 0.3, 0.9, 0.999):
        a = x * r
        c = a * a / r
        # rho = a exp(s): smooth integrand over many decades
        integral, _ = integrate.quad(
            lambda s, a=a, c=c: (c / (a * np.exp(s))) / np.sqrt(1 - (c / (a * np.exp(s))) ** 2)
            * a * np.exp(s),
            0.0, np.log(D / a), epsabs=0.0, epsrel=1e-13, limit=200,
        )
        ref = r - np.sqrt(r * r - a * a) + integral
        assert R.drum_delta(a, r, D) == pytest.approx(ref, rel=1e-10)


def test_drum_small_a_limit():
    # linearised membrane: delta = (a^2/r) [ln(D/a) + 1/2] + O(a^4/r^3 ln)
    r, D = R_TIP, 100 * R_TIP
    x = np.logspace(-6, -2, 9)
    a = x * r
    lin = a * a / r * (np.log(D / a) + 0.5)
    rel = R.drum_delta(a, r, D) / lin - 1
    assert np.all(np.abs(rel) < 2 * x * x)


def test_drum_derivative_and_monotone():
    r, D = R_TIP, 30 * R_TIP
    a = np.linspace(0.01, 0.99, 50) * r
    h = 1e-6 * r
    fd = (R.drum_delta(a + h, r, D) - R.drum_delta(a - h, r, D)) / (2 * h)
    np.testing.assert_allclose(R._drum_ddelta_da(a, r, D), fd, rtol=1e-6)
    assert np.all(R._drum_ddelta_da(a, r, D) > 0)


@pytest.mark.parametrize("D_over_r", [0.5, 3.0, 300.0])
def test_drum_inversion_round_trip(D_over_r):
    r, D = R_TIP, D_over_r * R_TIP
    amax = min(r, D)
    dmax = R.drum_delta(amax, r, D)
    d = np.concatenate([np.logspace(-8, 0, 60) * dmax, [dmax]])
    a = R.drum_contact_radius(d, r, D)
    np.testing.assert_allclose(R.drum_delta(a, r, D), d, rtol=1e-12)
    # for D < r, d delta/da = 0 at a = D (sphere wetted up to the rim): a is then only
    # determined to ~sqrt(eps) there, so the a-round trip stops short of that end point
    a_in = np.logspace(-6, 0, 40) * amax * 0.999
    if D > r:
        a_in = np.append(a_in, amax)
    np.testing.assert_allclose(R.drum_contact_radius(R.drum_delta(a_in, r, D), r, D), a_in,
                               rtol=1e-12)
    F = R.drum_force(d, r, T_SURF, D)
    np.testing.assert_allclose(F, 2 * np.pi * T_SURF * a * a / r, rtol=1e-15)
    # beyond full wrap, or negative: no solution
    assert np.isnan(R.drum_force(1.01 * dmax, r, T_SURF, D))
    assert np.isnan(R.drum_force(-1e-9, r, T_SURF, D))
    assert R.drum_force(0.0, r, T_SURF, D) == 0.0


def test_drum_force_decreases_with_rim_radius():
    # seed sec. 2.4: at fixed delta the drum force -> 0 as D -> inf
    F = [R.drum_force(5e-9, R_TIP, T_SURF, k * R_TIP) for k in (10, 100, 1e3, 1e4, 1e6)]
    assert np.all(np.diff(F) < 0)


# ---------------------------------------------------------------- membrane on half-space
def _kernel_z(z):
    return 0.5 * np.pi * (special.struve(0, z) - special.y0(z))


def test_kernel_matches_hankel_integral():
    # int_0^inf J0(k rho)/(k+kappa) dk = int_0^inf exp(-kappa s)/sqrt(s^2+rho^2) ds
    for z in (1e-3, 0.1, 1.0, 10.0):
        ref, _ = integrate.quad(lambda s, z=z: np.exp(-z * s) / np.hypot(s, 1.0), 0, np.inf,
                                epsabs=0.0, epsrel=1e-12, limit=400)
        assert _kernel_z(z) == pytest.approx(ref, rel=1e-9)
    # and the public kernel is F-normalised: w/F = kernel/(2 pi t)
    t, E, rho = 0.5, 2e4, 3e-6
    assert R.membrane_halfspace_kernel(rho, t, E) == pytest.approx(
        _kernel_z(E / (2 * t) * rho) / (2 * np.pi * t), rel=1e-14
    )


def test_kernel_small_argument_expansion():
    # (pi/2)(H0 - Y0)(z) = ln(2 e^-gamma / z) + z + O(z^2 ln z)
    z = np.logspace(-6, -2, 9)
    logpart = np.log(2 * np.exp(-np.euler_gamma) / z)
    err_log = _kernel_z(z) - logpart
    assert np.all(np.abs(err_log) < 1.01 * z)          # the log form alone: error ~ z
    rest = (err_log - z) / (z * z * np.log(1 / z))
    assert np.all(np.abs(rest) < 1.0)                   # next terms O(z^2 ln z)
    # in dimensional form: D_eff is where the log expansion vanishes
    t, E = 0.03, E_STAR
    d_eff = R.membrane_effective_radius(t, E)
    assert E / (2 * t) * d_eff == pytest.approx(2 * np.exp(-np.euler_gamma), rel=1e-15)
    rho = 1e-4 * t / E
    assert R.membrane_halfspace_kernel(rho, t, E) * 2 * np.pi * t == pytest.approx(
        np.log(d_eff / rho), rel=2e-4
    )


def test_kernel_far_field_is_boussinesq():
    t, E = 0.03, E_STAR
    rho = np.logspace(2, 4, 5) * t / E
    w = R.membrane_halfspace_kernel(rho, t, E)
    z = E / (2 * t) * rho
    # H0 - Y0 ~ (2/pi)(1/z - 1/z^3 + ...): relative deviation below 2/z^2
    assert np.all(np.abs(w * np.pi * E * rho - 1.0) < 2 / z**2)


def test_membrane_halfspace_force_is_drum_with_d_eff():
    t, E, r = 1.0, 1e5, R_TIP          # tau = 200
    d = np.linspace(1e-10, 0.25 * r, 20)
    np.testing.assert_array_equal(
        R.membrane_halfspace_force(d, r, E, t),
        R.drum_force(d, r, t, R.membrane_effective_radius(t, E)),
    )


def test_mean_distance_in_disc_constant():
    # the error estimate uses <|x - x'|> = 128 a/(45 pi) over a disc of radius a = 1
    def ring(rho, rho2):
        s = rho + rho2
        return 4 * s * special.ellipe(4 * rho * rho2 / (s * s)) if s > 0 else 0.0

    val, _ = integrate.dblquad(lambda r2, r1: ring(r1, r2) * r1 * r2 * 2 * np.pi, 0, 1, 0, 1,
                               epsabs=1e-13, epsrel=1e-11)
    assert val / np.pi**2 == pytest.approx(128 / (45 * np.pi), rel=1e-8)


def test_membrane_rel_error_estimate_behaviour():
    r, E = R_TIP, 1e5
    d = np.linspace(0.01, 0.25, 10) * r
    e1 = R.membrane_halfspace_rel_error(d, r, E, 1.0)
    e10 = R.membrane_halfspace_rel_error(d, r, E, 10.0)
    assert np.all(np.diff(e1) > 0) and np.all(e10 < e1) and np.all(e1 < 0.05)
    # ~ kappa a / ln: roughly 1/t at fixed delta (a changes only through the log)
    assert np.all((e1 / e10 > 5) & (e1 / e10 < 20))
    # regime left: a comparable to D_eff (here D_eff = r, a ~ 0.4 D_eff at delta = r/4)
    t_small = r * E / (4 * np.exp(-np.euler_gamma))
    assert np.isinf(R.membrane_halfspace_rel_error(0.25 * r, r, E, t_small))


# ---------------------------------------------------------------- first-order tension
def _phi(s):
    """Hertz surface profile in units a^2/r vs s = rho/a (Johnson)."""
    s = np.asarray(s, dtype=float)
    out = np.where(
        s < 1, 1 - s * s / 2,
        ((2 - s * s) * np.arcsin(1 / np.maximum(s, 1)) + np.sqrt(np.maximum(s * s - 1, 0)))
        / np.pi,
    )
    return out


def test_johnson_profile_continuous_and_decays():
    eps = 1e-9
    assert _phi(1 + eps) == pytest.approx(_phi(1 - eps), abs=1e-8)
    slope_out = (_phi(1 + 2 * eps) - _phi(1 + eps)) / eps
    assert slope_out == pytest.approx(-1.0, abs=1e-4)  # slope continuous too
    # Boussinesq far field: w = F/(pi E* rho) => phi ~ 4/(3 pi s)
    s = np.array([1e2, 1e3])
    np.testing.assert_allclose(_phi(s) * s, 4 / (3 * np.pi), rtol=2e-4)


def test_c0_two_independent_quadratures():
    # (1) the module: real-space profile, s > 1 part in theta = arcsin(1/s)
    c0 = R.TENSION_C0
    assert R.tension_c0() == c0
    # (2) Hankel space: Hertz pressure -> w(k) = 2 p(k)/(E* k); Parseval gives
    #     c0 = (16/pi^2) int_0^inf j1(x)^2/x dx. Split at X; tail by Fourier-weight quadrature.
    X = 20.0
    head, _ = integrate.quad(lambda x: special.spherical_jn(1, x) ** 2 / x, 0, X,
                             epsabs=0.0, epsrel=1e-13, limit=400)
    # j1^2/x = (1 - cos2x)/(2x^5) - sin2x/x^4 + (1 + cos2x)/(2x^3)
    smooth = 1 / (8 * X**4) + 1 / (4 * X**2)
    tc, _ = integrate.quad(lambda x: 1 / (2 * x**3) - 1 / (2 * x**5), X, np.inf,
                           weight="cos", wvar=2.0)
    ts, _ = integrate.quad(lambda x: -1 / x**4, X, np.inf, weight="sin", wvar=2.0)
    c0_hankel = 16 / np.pi**2 * (head + smooth + tc + ts)
    assert c0 == pytest.approx(c0_hankel, rel=1e-8)
    # (3) direct s-space quadrature of phi'(s)^2 s (cancellation-limited at large s)
    def dphi(s):
        return 2 / np.pi * (np.sqrt(s * s - 1) / s - s * np.arcsin(1 / s))

    outer, _ = integrate.quad(lambda s: dphi(s) ** 2 * s, 1, 1e3, epsrel=1e-12, limit=400)
    tail = (4 / (3 * np.pi)) ** 2 / (2 * 1e3**2)  # phi' ~ -4/(3 pi s^2)
    assert c0 == pytest.approx(0.25 + outer + tail, rel=1e-7)
    # (4) closed form: int J_{3/2}^2 x^-2 dx = 1/(2 pi) (Weber-Schafheitlin) => c0 = 4/pi^2
    assert c0 == pytest.approx(4 / np.pi**2, rel=1e-12)


def test_tension_first_order_scaling():
    d = np.array([1e-9, 4e-9])
    tau = T_SURF / (R_TIP * E_STAR)
    share = R.tension_share_first_order(d, R_TIP, tau)
    assert share[0] / share[1] == pytest.approx(2.0, rel=1e-14)       # ~ delta^-1/2
    assert R.tension_share_first_order(d[0], R_TIP, 2 * tau) == pytest.approx(2 * share[0])
    F = R.tension_first_order_force(d, R_TIP, E_STAR, T_SURF)
    FH = R.hertz_force(d, R_TIP, E_STAR)
    np.testing.assert_allclose(F / FH - 1, share, rtol=1e-12)
    # dF = 2 pi c0 t delta: linear in t and delta, independent of E*
    dF = R.tension_first_order_force(d, R_TIP, 2 * E_STAR, T_SURF) - R.hertz_force(
        d, R_TIP, 2 * E_STAR)
    np.testing.assert_allclose(dF, 2 * np.pi * R.TENSION_C0 * T_SURF * d, rtol=1e-10)


def test_tension_first_order_from_envelope_theorem():
    # F_1 = d/ddelta [1/2 int |grad w0|^2 dA], profile integrated numerically at two depths
    def half_area(delta):
        a = np.sqrt(R_TIP * delta)
        inner = 0.25
        outer, _ = integrate.quad(lambda th: float(R._c0_integrand_theta(np.asarray(th))),
                                  0, np.pi / 2, epsrel=1e-12)
        return np.pi * a**4 / R_TIP**2 * (inner + outer)

    d, h = 2e-9, 1e-12
    dF = T_SURF * (half_area(d + h) - half_area(d - h)) / (2 * h)
    F = R.tension_first_order_force(d, R_TIP, E_STAR, T_SURF) - R.hertz_force(d, R_TIP, E_STAR)
    assert dF == pytest.approx(F, rel=1e-6)


# ---------------------------------------------------------------- power law
def test_powerlaw_exact_recovery():
    for a_true, b_true, r in [(3.7, 1.2, 50e-9), (1e4, 1.5, 128e-9), (0.98, 1.15, 64e-9)]:
        fit = R.canonical_powerlaw(lambda d, a=a_true, b=b_true: a * d**b, r)
        assert fit.a == pytest.approx(a_true, rel=1e-8)
        assert fit.b == pytest.approx(b_true, rel=1e-8)
        assert fit.se_b < 1e-8 and fit.se_a < 1e-8 * a_true


def test_powerlaw_sneddon_canonical_exponent():
    fit = R.canonical_powerlaw(lambda d: R.sneddon_force(d, R_TIP, E_STAR), R_TIP)
    assert 1.47 < fit.b < 1.495
    # Hertz itself is exact
    fit_h = R.canonical_powerlaw(lambda d: R.hertz_force(d, R_TIP, E_STAR), R_TIP)
    assert fit_h.b == pytest.approx(1.5, rel=1e-10)


def test_powerlaw_matches_curve_fit_with_noise():
    rng = np.random.default_rng(1)
    d = np.linspace(1, 100, 100) * 0.125e-9
    F = 2.0 * (d / 1e-8) ** 1.3 * 1e-9 * (1 + 0.02 * rng.standard_normal(d.size))
    fit = R.powerlaw_fit(d, F)
    # reference: curve_fit on the same model in scaled units (delta in 10 nm, F in nN)
    p, cov = optimize.curve_fit(lambda x, A, b: A * x**b, d / 1e-8, F / 1e-9, p0=[1.0, 1.0])
    a_ref = p[0] * 1e-9 / 1e-8 ** p[1]
    assert fit.b == pytest.approx(p[1], rel=1e-7)
    assert fit.a == pytest.approx(a_ref, rel=1e-6)
    assert fit.se_b == pytest.approx(np.sqrt(cov[1, 1]), rel=1e-4)


def test_powerlaw_fit_reaches_the_least_squares_optimum():
    """The numpy Levenberg–Marquardt ends where a further Gauss–Newton step moves (a, b) by
    < 1e-12 relative, with a cost no higher than MINPACK's (which stops on its cost tolerance,
    up to ~1e-8 relative short in the parameters): a, b agree with least_squares to 1e-7."""
    rng = np.random.default_rng(3)
    for noise in (1e-3, 0.05, 0.3):
        for n in (8, 60, 400):
            d = np.sort(rng.uniform(0.01, 1.0, n)) * 50e-9
            b_true = rng.uniform(1.1, 2.4)
            F = 1e-9 * (d / 50e-9) ** b_true * (1 + noise * rng.standard_normal(n))
            F += 0.02e-9 * rng.standard_normal(n)
            fit = R.powerlaw_fit(d, F)
            x, y = d / d.max(), F / np.abs(F).max()
            A = fit.a * d.max() ** fit.b / np.abs(F).max()
            xb = x ** fit.b
            r = A * xb - y
            J = np.column_stack([xb, A * xb * np.log(x)])
            step = np.linalg.solve(J.T @ J, -J.T @ r)
            assert np.all(np.abs(step) <= 1e-12 * np.abs([A, fit.b]))
            sol = optimize.least_squares(lambda p, x=x, y=y: p[0] * x ** p[1] - y,
                                         [A, fit.b * 0.9],
                                         method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
            assert r @ r <= np.sum(sol.fun ** 2) * (1 + 1e-14)
            assert fit.b == pytest.approx(sol.x[1], rel=1e-7)
            assert A == pytest.approx(sol.x[0], rel=1e-7)


def test_levenberg_marquardt_ends_when_no_step_is_accepted_any_more():
    """A cost that never reaches its minimum (r = e^p: every Gauss–Newton step is -1) and then
    turns non-finite: the loop ends (once Gauss–Newton, λ = 0, took over, a rejected step
    must raise λ again) and returns the last good parameters."""
    from afmfit.reference_powerlaw import _levenberg_marquardt

    calls = []

    def resid(p):
        calls.append(1)
        assert len(calls) < 10_000, "the loop does not end"
        return np.exp(p) if len(calls) < 40 else np.full(2, np.inf)

    p = _levenberg_marquardt(resid, lambda p: np.diag(np.exp(p)), [0.0, 1.0])
    assert p is not None and np.all(np.isfinite(p)) and np.all(p < -10)


def test_powerlaw_fit_does_not_import_scipy_optimize():
    import subprocess
    import sys

    code = ("import sys, numpy as np; from afmfit import reference as R; "
            "d = np.linspace(1, 50, 50) * 1e-9; R.powerlaw_fit(d, 1e-3 * d ** 1.4); "
            "sys.exit('scipy.optimize' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# ---------------------------------------------------------------- seed eq. 3
def test_seed_eq3_round_trip():
    tau = np.logspace(-4, 3, 50)
    b = R.seed_eq3_b(tau)
    assert np.all((b > 1.09) & (b < 1.5)) and np.all(np.diff(b) < 0)
    np.testing.assert_allclose(R.seed_eq3_tau(b), tau, rtol=1e-9)
    bb = np.linspace(1.1, 1.49, 40)
    np.testing.assert_allclose(R.seed_eq3_b(R.seed_eq3_tau(bb)), bb, rtol=1e-13)


def test_seed_eq3_guards():
    assert R.seed_eq3_b(0.0) == pytest.approx(1.5, abs=1e-15)
    assert R.seed_eq3_tau(1.5) == 0.0
    out = R.seed_eq3_tau([1.0, 1.09, 1.5 + 1e-9, 2.0])
    assert np.all(np.isnan(out))
    assert np.isnan(R.seed_eq3_b(-1.0))
    # eq. 3 at b = 1.2 (seed fig. 6 exponent) gives tau of order 1
    assert 0.3 < R.seed_eq3_tau(1.2) < 1.0


def test_drum_contact_radius_broadcasts_over_r_and_D():
    r = np.array([30e-9, 50e-9, 80e-9])
    D = np.array([[10 * R_TIP], [100 * R_TIP]])
    a = R.drum_contact_radius(2e-9, r, D)
    assert a.shape == (2, 3)
    for i in range(2):
        for j in range(3):
            assert a[i, j] == pytest.approx(R.drum_contact_radius(2e-9, r[j], D[i, 0]), rel=1e-15)
    np.testing.assert_allclose(R.drum_delta(a, r, D), 2e-9, rtol=1e-12)


def test_sneddon_force_grad_is_2_E_star_a():
    d = np.geomspace(1e-8, 2.0, 400)
    F, dF = R.sneddon_force_grad(d, 1.0, 3.0)
    assert np.array_equal(F, R.sneddon_force(d, 1.0, 3.0))
    h = 1e-6
    num = (R.sneddon_force(d * (1 + h), 1.0, 3.0) - R.sneddon_force(d * (1 - h), 1.0, 3.0)) / (
        2 * h * d)
    assert np.allclose(dF, num, rtol=1e-8)
    assert np.allclose(dF, 2 * 3.0 * R.sneddon_contact_radius(d, 1.0), rtol=1e-14)


def _lm_only(monkeypatch):
    from afmfit import reference_powerlaw

    monkeypatch.setattr(reference_powerlaw, "_variable_projection", lambda *a, **k: None)


def test_powerlaw_variable_projection_equals_levenberg_marquardt(monkeypatch):
    """The variable-projection Newton in b and the two-parameter Levenberg–Marquardt it runs
    before reach the same optimum: a and b to 1e-9 relative and the same residual sum of
    squares to 1e-12, on noisy synthetic power laws and on real curves (tests/data JPK
    files and the samples, each at the contact point of its own fit, r only)."""
    from afmfit.curves import load_curves, prepare
    from afmfit.fitting import FitSettings, many
    from afmfit.fitting.data import _data

    cases = []
    rng = np.random.default_rng(11)
    for noise in (1e-3, 0.05, 0.3):
        d = np.sort(rng.uniform(0.01, 1.0, 120)) * 50e-9
        F = 1e-9 * (d / 50e-9) ** rng.uniform(1.1, 2.0) * (1 + noise * rng.standard_normal(120))
        cases.append((d, F))
    root = Path(__file__).resolve().parents[1]
    files = [root / "tests" / "data" / n for n in (
        "fmt-jpk-fd_spot3-0192.jpk-force", "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
        "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data")]
    files += sorted((root / "sample_curves").glob("*.csv"))
    for f in files:
        for r in (10e-6, 2e-6):
            curves = load_curves(str(f))
            for c, row in zip(curves, many.fit_many(curves, FitSettings(r=r).with_table()),
                              strict=True):
                if row.get("error"):
                    continue
                d = _data(prepare(c))
                delta = row["contact_point_m"] - d.z
                m = (delta > 0) & (delta <= r / 4)
                if int(np.sum(m & (d.f > 0))) >= 3:
                    cases.append((delta[m], d.f[m]))
    assert len(cases) >= 20

    def rss(fit, d, F):
        return float(np.sum((fit.a * d ** fit.b - F) ** 2))

    # the comparison means something only where the variable projection did the fit
    from afmfit.reference_powerlaw import _variable_projection

    solved = 0
    for d, F in cases:
        x, y = d / d.max(), F / np.abs(F).max()
        pos = (x > 0) & (y > 0)
        b0 = np.polyfit(np.log(x[pos]), np.log(y[pos]), 1)[0]
        solved += _variable_projection(x, y, np.log(x), b0) is not None
    assert solved >= 0.9 * len(cases), f"variable projection solved {solved} of {len(cases)}"
    vp = [R.powerlaw_fit(d, F) for d, F in cases]
    with monkeypatch.context() as m:
        _lm_only(m)
        lm = [R.powerlaw_fit(d, F) for d, F in cases]
    for (d, F), a, b in zip(cases, vp, lm, strict=True):
        assert a.b == pytest.approx(b.b, rel=1e-9)
        assert a.a == pytest.approx(b.a, rel=1e-9)
        assert rss(a, d, F) == pytest.approx(rss(b, d, F), rel=1e-12)


def test_powerlaw_variable_projection_hands_over_when_it_cannot_step():
    """No positive x^b·y (a force that is negative everywhere) or a start where the
    projected fit curves the wrong way: None, and powerlaw_fit runs Levenberg–Marquardt."""
    from afmfit.reference_powerlaw import _variable_projection

    x = np.linspace(0.05, 1.0, 30)
    assert _variable_projection(x, -x ** 1.5, np.log(x), 1.5) is None
    y = x ** 1.5
    assert _variable_projection(x, y, np.log(x), 40.0) is None
    assert _variable_projection(x, y, np.log(x), 1.2)[1] == pytest.approx(1.5, rel=1e-12)


def test_powerlaw_refit_reaches_the_fresh_fits_optimum():
    """The warm-started re-fit (the power law's contact-point error, a and b at z0 ± se)
    reaches the optimum of a fresh :func:`powerlaw_fit` on the same points: a and b to 1e-11,
    on real curves with the contact point shifted by its standard error either side, and
    hands over (None) where the start is out of the Newton step's reach."""
    from afmfit.curves import load_curves, prepare
    from afmfit.fitting import FitSettings, many
    from afmfit.fitting.data import _data

    root = Path(__file__).resolve().parents[1]
    files = [root / "tests" / "data" / "fmt-jpk-fd_spot3-0192.jpk-force",
             root / "tests" / "data" / "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
             *sorted((root / "sample_curves").glob("*.csv"))[:3]]
    checked = 0
    for f in files:
        curves = load_curves(str(f))
        r = 10e-6
        for c, row in zip(curves, many.fit_many(curves, FitSettings(r=r, t=0.0)), strict=True):
            if row.get("error") or not row.get("se_contact_point_m"):
                continue
            d = _data(prepare(c))
            z0, se = row["contact_point_m"], row["se_contact_point_m"]
            delta = z0 - d.z
            m = (delta > 0) & (delta <= r / 4)
            b0 = R.powerlaw_fit(delta[m], d.f[m]).b
            for z in (z0 - se, z0 + se):
                delta = z - d.z
                m = (delta > 0) & (delta <= r / 4)
                fresh = R.powerlaw_fit(delta[m], d.f[m])
                a, b = R.powerlaw_refit(delta[m], d.f[m], b0)
                assert b == pytest.approx(fresh.b, rel=1e-11)
                assert a == pytest.approx(fresh.a, rel=1e-11)
                checked += 1
    assert checked >= 12
    x = np.linspace(0.05, 1.0, 30) * 1e-7
    assert R.powerlaw_refit(x, (x / 1e-7) ** 1.5, 40.0) is None
