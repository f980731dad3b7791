"""Contact-point estimators on synthetic Hertz curves written as plain CSV tables.

F = 4/3 E* sqrt(r) δ^1.5 with δ = z_c − z (tip position z), on a tilted, offset baseline,
with Gaussian noise σ. Tolerance: a few sampling steps plus the indentation at which the
Hertz force reaches the noise band, δ_σ = (n σ / (4/3 E* sqrt r))^(2/3).
"""

import numpy as np
import pytest
from conftest import in_contact, sphere_model, with_noise

from afmfit.curves import (
    NoContactError,
    baseline_noise,
    contact_point,
    indentation,
    load_curves,
    prepare,
)
from afmfit.errors import InputError

E_STAR = 2e3  # Pa
RADIUS = 5e-6  # m
K = 0.05  # N/m
Z_C = 1.0e-6  # contact point (tip position), m
C_HERTZ = 4 / 3 * E_STAR * np.sqrt(RADIUS)
HERTZ = sphere_model("hertz", RADIUS, E_STAR)


def hertz(z):
    return in_contact(HERTZ, Z_C - z)


def write_height_csv(
    path, *, n=600, sigma=0.0, seed=0, tilt=2e-5, offset=-3e-10, retract=True, negate=False, sep=","
):
    """A height/force table (nm, nN) of an approach from z=3 µm to z=0 (and back)."""
    z = np.linspace(3e-6, 0.0, n)
    f_true = hertz(z)
    height = z - f_true / K
    f = with_noise(f_true + tilt * height + offset, sigma, seed)
    seg = ["approach"] * n
    if retract:
        height = np.concatenate([height, height[::-1]])
        f = np.concatenate([f, f[::-1]])
        seg += ["retract"] * n
    if negate:
        f = -f
    lines = [
        "# spring constant: 50 mN/m",
        "# tip radius: 5 um",
        sep.join(["height (nm)", "force [nN]", "segment"]),
    ]
    lines += [
        sep.join([f"{h * 1e9:.6f}", f"{v * 1e9:.9g}", s])
        for h, v, s in zip(height, f, seg, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return z[0] - z[1]


@pytest.mark.parametrize("method", ["min-force", "baseline", "rov"])
def test_noise_free_contact_within_two_steps(tmp_path, method):
    step = write_height_csv(tmp_path / "c.csv")
    p = prepare(load_curves(tmp_path / "c.csv")[0])
    onset = contact_point(p, method)
    assert abs(onset.contact_m - Z_C) <= 2 * step + 1e-12


@pytest.mark.parametrize("method", ["min-force", "baseline", "rov"])
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("sigma", [2e-12, 1e-11])
def test_noisy_contact_within_noise_band(tmp_path, method, seed, sigma):
    step = write_height_csv(tmp_path / "c.csv", sigma=sigma, seed=seed)
    p = prepare(load_curves(tmp_path / "c.csv")[0])
    onset = contact_point(p, method)
    delta_sigma = (5 * sigma / C_HERTZ) ** (2 / 3)
    assert abs(onset.contact_m - Z_C) <= 3 * step + 2 * delta_sigma
    # the baseline noise estimate is the injected σ
    assert baseline_noise(p) == pytest.approx(sigma, rel=0.25)
    assert onset.noise_N == pytest.approx(sigma, rel=0.25)


def test_baseline_tilt_and_offset_removed(tmp_path):
    write_height_csv(tmp_path / "c.csv")
    p = prepare(load_curves(tmp_path / "c.csv")[0])
    np.testing.assert_allclose(p.force_N, hertz(p.tip_position_m), atol=2e-13)
    # tip position from height + F/k recovers the generating z
    np.testing.assert_allclose(p.tip_position_m, np.linspace(3e-6, 0, 600), atol=1e-11)


def test_opposite_sign_table_is_flipped(tmp_path):
    write_height_csv(tmp_path / "c.csv", sigma=1e-12, negate=True, sep="\t")
    p = prepare(load_curves(tmp_path / "c.csv")[0])
    assert p.force_flipped
    assert abs(contact_point(p, "baseline").contact_m - Z_C) < 30e-9


def test_height_increasing_toward_sample_is_flipped(tmp_path):
    z = np.linspace(3e-6, 0.0, 400)
    f = hertz(z)
    h = -(z - f / K)  # opposite height convention
    rows = "\n".join(f"{a:.9e},{b:.9e}" for a, b in zip(h, f, strict=True))
    (tmp_path / "c.csv").write_text("# k: 0.05\nheight (m),force (N)\n" + rows + "\n")
    c = load_curves(tmp_path / "c.csv")[0]
    p = prepare(c)
    assert p.height_flipped and not p.force_flipped
    assert abs(contact_point(p, "baseline").contact_m - Z_C) < 2 * (z[0] - z[1])


def test_indentation_gives_delta_and_force(tmp_path):
    write_height_csv(tmp_path / "c.csv")
    c = load_curves(tmp_path / "c.csv")[0]
    delta, force = indentation(c, Z_C)
    assert delta[0] < 0 < delta[-1]
    np.testing.assert_allclose(force, C_HERTZ * np.clip(delta, 0, None) ** 1.5, atol=2e-13)
    d_in, f_in = indentation(c, Z_C, contact_only=True)
    assert np.all(d_in > 0) and d_in.size == f_in.size < delta.size
    # retract selectable; it also runs far to near after preparation
    p_ret = prepare(c, "retract")
    assert p_ret.segment == "retract" and p_ret.tip_position_m[0] > p_ret.tip_position_m[-1]


def test_processed_curve_kept_as_is(tmp_path):
    delta = np.linspace(-1e-6, 1e-6, 300)
    f = C_HERTZ * np.clip(delta, 0, None) ** 1.5
    rows = "\n".join(f"{d * 1e6:.9f}\t{v * 1e12:.6f}" for d, v in zip(delta, f, strict=True))
    (tmp_path / "p.tsv").write_text("indentation (µm)\tforce (pN)\n" + rows + "\n")
    c = load_curves(tmp_path / "p.tsv")[0]
    assert c.is_processed
    d2, f2 = indentation(c, 0.0)
    np.testing.assert_allclose(d2, delta, atol=1e-14)
    np.testing.assert_allclose(f2, f, atol=1e-17)
    assert abs(contact_point(c, "baseline").contact_m) < 2 * (delta[1] - delta[0])


def test_no_contact_and_bad_method(tmp_path):
    rng = np.random.default_rng(0)
    z = np.linspace(3e-6, 0, 300)
    f = rng.normal(0, 1e-12, z.size)
    rows = "\n".join(f"{a:.9e},{b:.9e}" for a, b in zip(z, f, strict=True))
    (tmp_path / "flat.csv").write_text("tip position (m),force (N)\n" + rows + "\n")
    c = load_curves(tmp_path / "flat.csv")[0]
    with pytest.raises(NoContactError, match="no contact"):
        contact_point(c, "baseline")
    assert issubclass(NoContactError, InputError)
    with pytest.raises(InputError, match="unknown contact-point method"):
        contact_point(c, "magic")

