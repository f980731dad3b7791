"""Synthetic raw curves (afmfit.synthetic): equilibrium, CSV round trip through the loader, fits.

The curves are sampled uniformly in base height h; the loader computes z = h + F/k and
δ = contact − z, so a noise-free file must give back F = F_model(δ) to rounding. Tolerances of
the noise-free checks: 1e-9 of the largest force (the brief's level; the solver reaches
~1e-14), of the fit: 4 standard errors of the fit (a correct fit fails with probability
6e-5, Gaussian), see test_hertz_fit_recovers_E.
"""

import os
import stat

import numpy as np
import pytest
from conftest import in_contact, sphere_model

from afmfit import fitting
from afmfit import reference as R
from afmfit import synthetic as S
from afmfit.curves import indentation, load_curves, prepare
from afmfit.curves.curve import SENSITIVITY, SPRING_CONSTANT, TIP_RADIUS
from afmfit.errors import InputError

RADIUS = 2e-6  # m
E_TRUE = 5e3  # Pa
NU = 0.5
E_STAR = float(R.reduced_modulus(E_TRUE, NU))
K = 0.05  # N/m
CONTACT = 1.2e-6  # m, tip position at first touch
INVOLS = 40e-9  # m/V
GEOMETRY = dict(k=K, contact_m=CONTACT, approach_range_m=400e-9, delta_max_m=500e-9)


hertz = sphere_model("hertz", RADIUS, E_STAR)
sneddon = sphere_model("sneddon", RADIUS, E_STAR)


def write_load(tmp_path, df, name="c.csv", **meta):
    path = S.write_curve_csv(df, tmp_path / name, {"tip radius": RADIUS, **meta})
    (curve,) = load_curves(path)
    return path, curve


# ------------------------------------------------------------------ equilibrium
@pytest.mark.parametrize("k", [1e-4, 1e-2, 1.0, 1e3])
@pytest.mark.parametrize("model", [hertz, sneddon, lambda d: 1e-3 * d], ids=["hertz", "sn", "lin"])
def test_equilibrium_solution(model, k):
    s = np.linspace(-1e-7, 3e-6, 301)
    delta, force = S.solve_equilibrium(model, k, s)
    pos = s > 0
    np.testing.assert_array_equal(delta[~pos], s[~pos])
    assert np.all(force[~pos] == 0) and np.all(delta[pos] > 0)
    np.testing.assert_array_equal(force, in_contact(model, delta))
    # cantilever balance delta + F/k = s to rounding, and monotone
    np.testing.assert_allclose(delta[pos] + force[pos] / k, s[pos], rtol=4e-15, atol=0)
    assert np.all(np.diff(force[pos]) > 0)


def test_raw_curve_is_uniform_in_height_and_in_equilibrium():
    df = S.synth_curve(hertz, n_points=400, **GEOMETRY)
    assert list(df.columns) == ["height (m)", "force (N)", "segment"]
    app = df[df["segment"] == "approach"]
    ret = df[df["segment"] == "retract"]
    assert len(app) == len(ret) == 400 and (df["segment"].iloc[:400] == "approach").all()
    h, f = app["height (m)"].to_numpy(), app["force (N)"].to_numpy()
    np.testing.assert_allclose(np.diff(h), np.diff(h)[0], rtol=1e-9)
    assert h[0] == pytest.approx(CONTACT + 400e-9, rel=1e-15)
    delta = CONTACT - (h + f / K)
    np.testing.assert_allclose(f, in_contact(hertz, delta), rtol=0, atol=1e-12 * f.max())
    assert delta[-1] == pytest.approx(500e-9, rel=1e-12)  # the turning point is at delta_max
    # not uniform in delta: the cantilever takes up part of the travel
    dd = np.diff(delta[delta > 0])
    assert dd.max() / dd.min() > 1.05
    # retract = approach reversed, without hysteresis
    np.testing.assert_array_equal(ret["height (m)"].to_numpy(), h[::-1])
    np.testing.assert_array_equal(ret["force (N)"].to_numpy(), f[::-1])
    assert df.attrs["spring constant"] == (K, "N/m")
    assert df.attrs["true contact point"] == (CONTACT, "m")


def test_retract_model_and_no_retract():
    df = S.synth_curve(hertz, n_points=50, retract=False, **GEOMETRY)
    assert set(df["segment"]) == {"approach"} and len(df) == 50
    df = S.synth_curve(hertz, n_points=50, retract_model=lambda d: 0.5 * hertz(d), **GEOMETRY)
    f = df["force (N)"].to_numpy()
    # softer retract at the same turning height: less force, but more than half of it
    # (the sample indents deeper, the cantilever bends less)
    assert 0.5 * f[49] < f[50] < 0.9 * f[49] and f[99] == 0.0


def test_seeded_noise_reproducible_and_independent_per_segment():
    a = S.synth_curve(hertz, n_points=300, noise_N=20e-12, seed=3, **GEOMETRY)
    b = S.synth_curve(hertz, n_points=300, noise_N=20e-12, seed=3, **GEOMETRY)
    c = S.synth_curve(hertz, n_points=300, noise_N=20e-12, seed=4, **GEOMETRY)
    clean = S.synth_curve(hertz, n_points=300, **GEOMETRY)["force (N)"].to_numpy()
    np.testing.assert_array_equal(a["force (N)"], b["force (N)"])
    assert not np.array_equal(a["force (N)"], c["force (N)"])
    noise = a["force (N)"].to_numpy() - clean
    assert np.std(noise) == pytest.approx(20e-12, rel=0.15)  # 600 samples: se 3 %
    assert abs(np.corrcoef(noise[:300], noise[300:][::-1])[0, 1]) < 0.25


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"deflection": "V"}, "invols"),
        ({"deflection": "nm"}, "deflection"),
        ({"k": 0.0}, "k must"),
        ({"n_points": 1}, "n_points"),
        ({"noise_N": -1.0}, "noise_N"),
    ],
)
def test_bad_arguments(kw, msg):
    args = {**GEOMETRY, "n_points": 10, **kw}
    with pytest.raises(InputError, match=msg):
        S.synth_curve(hertz, **args)


def test_negative_model_force_rejected():
    with pytest.raises(InputError, match=">= 0"):
        S.synth_curve(lambda d: -d, n_points=10, **GEOMETRY)


# ------------------------------------------------------------------ file round trip
@pytest.mark.parametrize("deflection", ["force", "m", "V"])
@pytest.mark.parametrize("model", [hertz, sneddon], ids=["hertz", "sneddon"])
def test_noise_free_round_trip_through_loader(tmp_path, model, deflection):
    df = S.synth_curve(model, n_points=300, deflection=deflection, invols=INVOLS, **GEOMETRY)
    path, curve = write_load(tmp_path, df, **{"true E": (E_TRUE, "Pa")})
    assert curve.metadata[SPRING_CONSTANT] == K and curve.metadata[TIP_RADIUS] == RADIUS
    assert curve.metadata[SENSITIVITY] == INVOLS
    assert curve.metadata["true e"] == "5000.0 Pa"
    assert curve.metadata["segmentation"] == "segment column"
    text = path.read_text()
    assert text.startswith("# spring constant: 0.05 N/m\n# sensitivity: 4e-08 m/V\n")
    for seg in ("approach", "retract"):
        delta, force = indentation(prepare(curve, seg), CONTACT)
        fmax = force.max()
        assert delta.max() == pytest.approx(500e-9, rel=1e-9)
        np.testing.assert_allclose(force, in_contact(model, delta), rtol=0, atol=1e-9 * fmax)
        big = force > 1e-3 * fmax
        np.testing.assert_allclose(force[big], in_contact(model, delta[big]), rtol=1e-9)


def test_tilt_and_offset_removed_by_preprocessing(tmp_path):
    tilt, offset = 2e-3, -3e-10  # N/m, N: the baseline spans ~1.6x the largest force
    df = S.synth_curve(hertz, n_points=400, tilt_N_per_m=tilt, offset_N=offset, **GEOMETRY)
    _, curve = write_load(tmp_path, df)
    for seg in ("approach", "retract"):
        p = prepare(curve, seg)
        assert p.baseline.slope_N_per_m == pytest.approx(tilt, rel=1e-9)
        # fitted line a·h + b equals offset + tilt (h - contact)
        assert p.baseline.offset_N == pytest.approx(offset - tilt * CONTACT, rel=1e-9)
        delta, force = indentation(p, CONTACT)
        np.testing.assert_allclose(
            force, in_contact(hertz, delta), rtol=0, atol=1e-9 * force.max()
        )
    # without the tilt correction the force is off by the tilt
    p = prepare(curve, tilt=False)
    delta, force = indentation(p, CONTACT)
    assert np.max(np.abs(force - in_contact(hertz, delta))) > 0.1 * force.max()


def test_deflection_in_volts_needs_invols_and_k(tmp_path):
    df = S.synth_curve(hertz, n_points=100, deflection="V", invols=INVOLS, **GEOMETRY)
    assert list(df.columns) == ["height (m)", "deflection (V)", "segment"]
    np.testing.assert_allclose(
        df["deflection (V)"] * INVOLS * K,
        S.synth_curve(hertz, n_points=100, **GEOMETRY)["force (N)"], rtol=1e-15,
    )
    path = S.write_curve_csv(df, tmp_path / "v.csv", {"sensitivity": None})
    assert "sensitivity" not in path.read_text()
    with pytest.raises(InputError, match="sensitivity"):
        load_curves(path)
    (c,) = load_curves(path, invols=INVOLS)
    d, f = indentation(prepare(c), CONTACT)
    np.testing.assert_allclose(f, in_contact(hertz, d), rtol=0, atol=1e-9 * f.max())
    # an alias replaces the key (no duplicate line, which the loader would reject)
    path = S.write_curve_csv(df, tmp_path / "k.csv", {"k": None})
    with pytest.raises(InputError, match="spring constant"):
        load_curves(path)
    path = S.write_curve_csv(df, tmp_path / "k2.csv", {"k": (50, "mN/m")})
    assert path.read_text().count("spring constant") + path.read_text().count("# k:") == 1
    assert load_curves(path)[0].metadata[SPRING_CONSTANT] == pytest.approx(K, rel=1e-15)


def test_write_is_atomic_and_leaves_no_temporary_files(tmp_path):
    df = S.synth_curve(hertz, n_points=20, **GEOMETRY)
    path = tmp_path / "c.csv"
    path.write_text("old\n")
    S.write_curve_csv(df, path)
    assert path.read_text().startswith("# spring constant: ")
    assert sorted(os.listdir(tmp_path)) == ["c.csv"]
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    before = path.read_text()
    for bad in ({"a:b": 1.0}, {"x": float("nan")}, {"y": "two\nlines"}):
        with pytest.raises(InputError):
            S.write_curve_csv(df, path, bad)
        assert path.read_text() == before
    assert sorted(os.listdir(tmp_path)) == ["c.csv"]


# ------------------------------------------------------------------ fit
def test_hertz_fit_recovers_E(tmp_path):
    """Noisy Hertz curve through the file and the loader; E and the contact point recovered.

    Tolerance: 4 standard errors of the fit (contact point free). The standard error is
    itself checked against the a priori Cramér-Rao bound with the contact point known,
    sigma_E = sigma / sqrt(sum (dF/dE)^2) over the contact points: a free contact point can
    only widen it (here by a factor ~3.4: E and the contact point correlate), so
    0.9 <= se/bound < 6.
    """
    sigma = 20e-12
    df = S.synth_curve(hertz, n_points=700, noise_N=sigma, seed=11, **GEOMETRY)
    _, curve = write_load(tmp_path, df)
    p = prepare(curve)
    assert p.noise_N == pytest.approx(sigma, rel=0.25)
    fit = fitting.hertz_E_Pa(p, RADIUS, NU)
    E, se = fit.values["E"], fit.se["E"]
    assert abs(E - E_TRUE) < 4 * se
    assert abs(fit.contact_point_m - CONTACT) < 4 * fit.se["contact_point_m"]
    delta, _ = indentation(p, CONTACT)
    dFdE = in_contact(hertz, delta) / E_TRUE
    bound = sigma / np.sqrt(np.sum(dFdE**2))
    assert 0.9 <= se / bound < 6
    assert se / E_TRUE < 0.01  # the check is meaningful: E known to better than 1 %
