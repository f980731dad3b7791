"""A fit that cannot blow up (issue 10): bounds, stages, quality, messages, property test.

The hypothesis test draws scenes (afmfit.synthetic curves with the force table as the
model): τ in [1e-4, 1e3], noise 0.1-10 % of the maximum force, baseline 0.1-10 r, tilt,
offset, r given wrong by 0.1-10x, truncated and constant curves; every run gives one row,
never raises, never writes to stderr. The coverage of the 95 % interval is the slow test
at the end (pytest -m slow).
"""

import json
import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import write_synthetic_csv
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from afmfit import batch, reference, synthetic
from afmfit import fitting as F
from afmfit.cli.fit import _summary
from afmfit.fitting.problem import _Problem
from afmfit.forcetable import _membrane_log_ratio_grad, load_table

R, NU, K = 1e-6, 0.5, 0.05
TYPE_NAME = re.compile(r"\b[A-Z][A-Za-z]*(Error|Exception|Warning)\b|Traceback")


@pytest.fixture(scope="module")
def table():
    return load_table()


def _scene_csv(path: Path, table, *, tau=0.3, E=5e3, noise_rel=0.01, base_over_r=1.0,
               tilt=0.0, offset=0.0, depth_over_r=0.3, n=300, seed=0, constant=False):
    """Write one synthetic curve (table model, r = R) to `path`; returns its truth."""
    t = tau * R * reference.reduced_modulus(E, NU)
    fmax = float(table.force(np.array([depth_over_r * R]), R, E, t, NU)[0])
    if constant:  # no contact at all: a flat, noisy line
        h = np.linspace(2 * R, 0.5 * R, n)
        rng = np.random.default_rng(seed)
        df = pd.DataFrame({"height (m)": h, "force (N)": 1e-10 * rng.standard_normal(n),
                           "segment": "approach"})
        df.attrs["spring constant"] = (K, "N/m")
        synthetic.write_curve_csv(df, path, {"tip radius": R, "poisson ratio": NU})
    else:
        cap = 0.45 * R  # the solver brackets beyond the curve's depth: a stiff extension

        def model(d):
            return table.force(np.minimum(d, cap), R, E, t, NU) + np.maximum(d - cap, 0.0)

        write_synthetic_csv(path, model, {"tip radius": R, "poisson ratio": NU}, k=K,
                            contact_m=2 * R, approach_range_m=base_over_r * R,
                            delta_max_m=depth_over_r * R, n_points=n, noise_N=noise_rel * fmax,
                            tilt_N_per_m=tilt, offset_N=offset, seed=seed, retract=False)
    return {"E": E, "t": t, "tau": tau}


def _clean(rows, capfd):
    out, err = capfd.readouterr()
    assert err == "", err[:500]
    for row in rows:
        text = json.dumps(row, ensure_ascii=False)
        assert TYPE_NAME.search(text) is None, row.get("error") or text[:300]


# ---- bounds ---------------------------------------------------------------------------
def test_from_theta_cannot_overflow():
    """θ far outside the physical range (an unbounded solver step) maps to the bound."""
    z = np.linspace(1e-6, 0, 50)
    prob = _Problem(z, np.zeros(50), F.hertz_model, ["E"], [True], [1.0], {"r": R},
                      None, zref=0.5e-6, L=1e-6, w=1e-12)
    vals, _ = prob.from_theta(np.array([1e4, 0.0]))
    assert vals["E"] == pytest.approx(F.PHYSICAL_BOUNDS["E"][1])
    vals, _ = prob.from_theta(np.array([-1e4, 0.0]))
    assert vals["E"] == pytest.approx(F.PHYSICAL_BOUNDS["E"][0])


def test_fit_bounds_within_physical_and_refits_share_them(table, tmp_path):
    _scene_csv(tmp_path / "c.csv", table)
    rows = batch.fit_paths([str(tmp_path / "c.csv")], r=R, progress=False)
    row = rows[0]
    for p, (lo, hi) in row["fit_bounds"].items():
        plo, phi = F.PHYSICAL_BOUNDS[p]
        assert plo * (1 - 1e-12) <= lo < hi <= phi * (1 + 1e-12)
    # every onset-sensitivity value within the main fit's bounds of its parameter
    sens = row["onset_sensitivity"]
    lo, hi = row["fit_bounds"][sens["parameter"]]
    vals = [v for v in sens["value"] if v is not None]
    assert vals and all(lo * (1 - 1e-9) <= v <= hi * (1 + 1e-9) for v in vals)


def test_interval_never_beyond_bounds(table, tmp_path):
    """An undetermined E (curve far deeper than the table with a wrong r) has its interval
    clipped to the bounds (issue 10 printed E <= 4.8e49 Pa)."""
    _scene_csv(tmp_path / "c.csv", table, tau=1.0)
    rows = batch.fit_paths([str(tmp_path / "c.csv")], r=R / 20, t=1e-3, progress=False)
    row = rows[0]
    b = row["bound"]
    if b is not None and b["parameter"] == "E":
        assert b["value"] <= F.PHYSICAL_BOUNDS["E"][1]
    iv = row["interval_E_Pa"]
    if iv:
        assert F.PHYSICAL_BOUNDS["E"][0] <= iv[0] <= iv[1] <= F.PHYSICAL_BOUNDS["E"][1]


# ---- stages ----------------------------------------------------------------------------
def test_a_failing_side_stage_keeps_the_result(table, tmp_path, monkeypatch, capfd):
    _scene_csv(tmp_path / "c.csv", table)
    ref = batch.fit_paths([str(tmp_path / "c.csv")], r=R, t=0.0, progress=False)[0]

    def boom(*a, **k):
        raise RuntimeError("adhesion exploded")

    monkeypatch.setattr(F.diagnostics, "adhesion_check", boom)
    from afmfit.fitting import powerlaw_many

    monkeypatch.setattr(powerlaw_many, "powerlaw_many", lambda *a, **k: (_ for _ in ()).throw(
        OverflowError("math range error")))
    row = batch.fit_paths([str(tmp_path / "c.csv")], r=R, t=0.0, progress=False)[0]
    _clean([row], capfd)
    assert row["error"] is None and row["E_Pa"] == ref["E_Pa"]
    assert set(row["errors"]) == {"adhesion", "power_law"}
    assert "floating-point range" in row["errors"]["power_law"]
    assert row["a"] is None and row["hertz_E_Pa"] == ref["hertz_E_Pa"]


def test_a_failing_needed_stage_keeps_the_earlier_ones(table, tmp_path, monkeypatch, capfd):
    """The table fit fails: the row is an error (stage 'model') with Hertz and Sneddon E."""
    _scene_csv(tmp_path / "c.csv", table)
    real = F.fit_model

    def failing(data, model, *a, **k):
        if model is not F.hertz_model and model is not F.sneddon_model:
            raise ZeroDivisionError("float division by zero")
        return real(data, model, *a, **k)

    monkeypatch.setattr(F.modelfit, "fit_model", failing)
    row = batch.fit_paths([str(tmp_path / "c.csv")], r=R, progress=False)[0]
    _clean([row], capfd)
    assert row["error"] and row["error_stage"] == "model"
    assert row["hertz_E_Pa"] > 0 and row["sneddon_E_Pa"] > 0
    assert "model" in row["errors"]
    text = "\n".join(_summary(row))
    assert "ERROR" in text and "Hertz E" in text


# ---- quality ----------------------------------------------------------------------------
def test_quality_good_on_its_own_model_poor_on_a_wrong_one(table, tmp_path):
    _scene_csv(tmp_path / "c.csv", table, tau=3.0, noise_rel=0.003)
    good = batch.fit_paths([str(tmp_path / "c.csv")], r=R, progress=False)[0]
    assert good["quality"] == "good", good["quality_reasons"]
    # Sneddon (t = 0) on a tension-dominated curve: structured residuals, χ² >> 1
    poor = batch.fit_paths([str(tmp_path / "c.csv")], r=R, t=0.0, progress=False)[0]
    assert poor["quality"] == "poor"
    reasons = " ".join(poor["quality_reasons"])
    assert "χ²" in reasons and "structured residuals" in reasons
    st_ = poor["residual_stats"]
    assert st_["chi2_reduced"] > F.QUALITY_CHI2_MAX
    assert "quality: poor" in "\n".join(_summary(poor))


def test_residual_stats_white_noise():
    """White noise of known σ: χ² ≈ 1, lag-1 autocorrelation ≈ 0 (within 4/sqrt(n))."""
    rng = np.random.default_rng(3)
    rc, rf = 2e-12 * rng.standard_normal(4000), 2e-12 * rng.standard_normal(4000)
    s = F.residual_stats(rc, rf, 2e-12, 2)
    assert s["chi2_reduced"] == pytest.approx(1.0, abs=4 * math.sqrt(2 / 4000))
    assert abs(s["lag1_contact"]) < 4 / math.sqrt(4000)


# ---- messages ---------------------------------------------------------------------------
def test_wrong_E_gives_a_computed_hint(table, tmp_path, capfd):
    """E given 4x too large: t runs to 0, the message names the E the data ask for at t = 0
    (the Sneddon fit's) and the r that would fit with that E, both computed."""
    truth = _scene_csv(tmp_path / "c.csv", table, tau=1e-3)
    row = batch.fit_paths([str(tmp_path / "c.csv")], r=R, E=4 * truth["E"], progress=False)[0]
    _clean([row], capfd)
    msg = row["bound_message"]
    assert msg and "t ran to its lower bound" in msg
    m = re.search(r"at t = 0 the data ask for E ≈ ([0-9.e+-]+) Pa", msg)
    assert m and float(m.group(1)) == pytest.approx(row["sneddon_E_Pa"], rel=1e-2)
    assert row["quality"] == "poor"


def test_membrane_asymptote_vectorised_matches_reference():
    """One vectorised solve for ln R and its derivatives equals the reference's
    membrane force over the exact Sneddon force (to 5e-10: ln F_Sneddon is the spline of
    :func:`afmfit.forcetable.sneddon_log_ratio`, within 4e-10 of exact) and central
    differences of it (to 1e-7)."""
    d = np.geomspace(1e-3, 0.3, 40)
    for tau in (2e3, 1e5):
        tt = np.full(d.size, tau)
        L, Lt, Ld, err = _membrane_log_ratio_grad(d, tt)
        ok = np.isfinite(reference.membrane_halfspace_rel_error(d, 1.0, 1.0, tt))
        assert ok.any()

        def lnR(dd, ta):
            return np.log(reference.membrane_halfspace_force(dd, 1.0, 1.0, ta)
                          / reference.sneddon_force(dd, 1.0, 1.0))

        h = 1e-5
        assert np.allclose(L[ok], lnR(d, tt)[ok], rtol=0, atol=5e-10)
        lt = (lnR(d, tt * math.exp(h)) - lnR(d, tt * math.exp(-h))) / (2 * h)
        ld = (lnR(d * math.exp(h), tt) - lnR(d * math.exp(-h), tt)) / (2 * h)
        assert np.allclose(Lt[ok], lt[ok], rtol=0, atol=1e-7)
        assert np.allclose(Ld[ok], ld[ok], rtol=0, atol=1e-7)
        ref_err = reference.membrane_halfspace_rel_error(d, 1.0, 1.0, tt)
        assert np.allclose(err[ok], ref_err[ok], rtol=1e-9)


# ---- property test ----------------------------------------------------------------------
SCENES = st.fixed_dictionaries({
    "log_tau": st.floats(-4, 3),
    "noise_rel": st.floats(0.001, 0.1),
    "base_over_r": st.floats(0.1, 10.0),
    "tilt": st.sampled_from([0.0, 2e-4, -5e-4]),
    "offset": st.sampled_from([0.0, 1e-9]),
    "r_factor": st.sampled_from([0.1, 0.5, 1.0, 2.0, 10.0]),
    "kind": st.sampled_from(["normal", "normal", "truncated", "constant"]),
    "case": st.sampled_from(["r", "r+t", "r+E"]),
    "seed": st.integers(0, 1000),
})


#: examples of the property test (AFMFIT_HYP_N=200 for a longer local search)
HYP_N = int(os.environ.get("AFMFIT_HYP_N", "12"))


@settings(max_examples=HYP_N, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture,
                                 HealthCheck.too_slow])
@given(scene=SCENES)
def test_every_scene_gives_a_row_without_noise(scene, table, capfd):
    capfd.readouterr()
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "scene.csv"
        truth = _scene_csv(p, table, tau=10 ** scene["log_tau"], noise_rel=scene["noise_rel"],
                           base_over_r=scene["base_over_r"], tilt=scene["tilt"],
                           offset=scene["offset"], seed=scene["seed"],
                           depth_over_r=0.003 if scene["kind"] == "truncated" else 0.3,
                           constant=scene["kind"] == "constant")
        kw = {"r": R * scene["r_factor"]}
        if scene["case"] == "r+t":
            kw["t"] = truth["t"]
        elif scene["case"] == "r+E":
            kw["E"] = truth["E"]
        rows = batch.fit_paths([str(p)], progress=False, **kw)
    assert len(rows) == 1
    _clean(rows, capfd)
    row = rows[0]
    if row["error"]:
        assert row["error_stage"]
    else:
        assert row["quality"] in ("good", "poor")
    "\n".join(_summary(row))  # the summary prints any row


@pytest.mark.slow
def test_interval_coverage_where_the_scene_determines_E(table, tmp_path):
    """r and t given, E solved: the 95 % interval covers the true E in >= 90 % of 60
    scenes (τ 0.01-3, noise 0.5-2 %)."""
    rng = np.random.default_rng(11)
    hits = n = 0
    for i in range(60):
        tau = 10 ** rng.uniform(-2, 0.5)
        p = tmp_path / f"c{i}.csv"
        truth = _scene_csv(p, table, tau=tau, noise_rel=10 ** rng.uniform(-2.3, -1.7),
                           seed=i)
        row = batch.fit_paths([str(p)], r=R, t=truth["t"], sensitivity=False,
                              progress=False)[0]
        if row["error"] or not row["interval_E_Pa"]:
            continue
        n += 1
        lo, hi = row["interval_E_Pa"]
        hits += lo <= truth["E"] <= hi
    assert n >= 50 and hits / n >= 0.90, (hits, n)


def test_quality_in_summary_json_and_csv(tmp_path):
    """The verdict is printed, and a column of the CSV and a key of the JSON rows."""
    import csv

    import click
    from click.testing import CliRunner

    from afmfit.cli.fit import fit

    @click.group()
    def cli():
        pass

    cli.add_command(fit)
    src = Path(__file__).resolve().parents[1] / "sample_curves" / "pdms_sharp_tip.csv"
    out = tmp_path / "rows.csv"
    res = CliRunner().invoke(cli, ["fit", "--quiet", str(src), "--r", "50e-9", "--t",
                                   "4.333e-3", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "  quality: good" in res.output
    with open(out, newline="", encoding="utf-8") as fh:
        row = next(csv.DictReader(fh))
    assert row["quality"] == "good" and json.loads(row["quality_reasons"]) == []
    assert f"E = {float(row['E_Pa']) / 1e3:.4g} kPa" in res.output  # the summary shows the row
    assert json.loads(row["errors"]) == {}
    res = CliRunner().invoke(cli, ["fit", "--quiet", str(src), "--r", "50e-9", "--json"])
    row = json.loads(res.stdout)[0]
    assert {"quality", "quality_reasons", "residual_stats", "errors", "fit_bounds",
            "sneddon_interval_E_Pa"} <= set(row)


# ---- the membrane limit: E and t both free, tension dominating --------------------------
@pytest.mark.parametrize("tau", [30.0, 100.0])
def test_a_tension_the_data_determine_is_never_reported_as_t_0(table, tmp_path, tau):
    """tau = 30 and 100, r only (E and t free), a soft cantilever (tip-position noise):
    the joint fit trades E for t along their valley (E runs to its lower bound, or nearly),
    and t's linearised interval spans the whole box. The likelihood ratio rejects t = 0, so
    t is determined: the row gives t with its profile-likelihood interval, which holds the
    true t, and E as a bound that holds the true E, no higher than the t = 0 fit's upper
    end. Before, the wide interval sent the row to t = 0: E = 147 kPa (true 5 kPa) and
    "t <= 1.96e-05 N/m" at tau = 30 (true t = 0.2 N/m); at tau = 100 the Sneddon fit's
    window, 14 points short of the joint fit's (the table's depth cap is measured from
    each fit's contact point), made the likelihood ratio 0 instead of 11 sigma²."""
    from afmfit.fitting import tprofile

    truth = _scene_csv(tmp_path / "c.csv", table, tau=tau, seed=0, noise_rel=0.02)
    calls = []
    real = tprofile.t_profile_interval

    def spy(*a, **k):
        calls.append((a, k))
        return real(*a, **k)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tprofile, "t_profile_interval", spy)
        row = batch.fit_paths([str(tmp_path / "c.csv")], r=R, progress=False)[0]
    assert row["error"] is None and len(calls) == 1
    # each end is a crossing of the profile's threshold, not a chord's zero inside it (the
    # first version's upper end at tau = 30 was 6 times too close to t)
    (prepared, model, base), k = calls[0]

    def g(t):
        return tprofile.profile_rss(prepared, model, dict(base, t=t), True, k["onset_held"],
                                     k["z0"], k["window"], k["E0"], k["e_bounds"], None,
                                     k["n_ref"]) - k["rss_min"] - k["thresh"]

    step = math.exp(3 * tprofile.PROFILE_LN_TOL)
    for end in row["interval_t_N_per_m"]:
        inner, outer = (end * step, end / step) if end < row["t_N_per_m"] else \
            (end / step, end * step)
        assert g(inner) <= 0 < g(outer), end
    lr = row["tension_lr"]
    assert lr["delta_rss_over_s2"] > lr["threshold"]  # t = 0 rejected
    assert row["t_N_per_m"] is not None and row["interval_method"]["t"] == "profile"
    lo, hi = row["interval_t_N_per_m"]
    assert lo <= truth["t"] <= hi and lo < row["t_N_per_m"] <= hi * (1 + 1e-12)
    b = row["bound"]
    assert b["parameter"] == "E" and b["side"] == "upper" and row["E_Pa"] is None
    assert truth["E"] <= b["value"] <= row["sneddon_interval_E_Pa"][1] * (1 + 1e-12)
    assert not any("ran to its lower bound" in w for w in row["warnings"])
    assert any("its interval is the profile-likelihood one" in w for w in row["warnings"])


def test_an_undetermined_E_is_bounded_by_the_t_0_fit_on_a_real_curve(tmp_path):
    """An AFM Workshop map curve (real, r = 10 um). E's upper limit was the end of its
    linearised interval, 26.3 kPa, above the Sneddon (t = 0) E of 4.8 kPa, which a tension
    t >= 0 can only lower. With the residuals' correlation in t's likelihood ratio (lag-1
    autocorrelation near 1) the data no longer determine t: E is reported at t = 0, its
    interval's upper end the t = 0 fit's, also with --interval profile; at t's bound the fit
    runs E to its floor, so E is not bounded from below: the interval starts at 0, and the
    row says so."""
    import zipfile

    src = Path(__file__).parent / "data" / "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip"
    with zipfile.ZipFile(src) as z:
        name = sorted(n for n in z.namelist() if n.endswith("00.csv"))[0]
        path = tmp_path / Path(name).name
        path.write_bytes(z.read(name))
    kw = dict(r=10e-6, k=0.05, invols=50e-9, progress=False)
    row = batch.fit_paths([str(path)], **kw)[0]
    prof = batch.fit_paths([str(path)], interval="profile", **kw)[0]
    for r in (row, prof):
        assert r["t_N_per_m"] is None and r["bound"]["parameter"] == "t"
        lo, hi = r["interval_E_Pa"]
        assert hi == r["sneddon_interval_E_Pa"][1]
        assert r["sneddon_E_Pa"] < hi < 1.3 * r["sneddon_E_Pa"]
        assert lo == 0.0
        assert any("the curve bounds E only from above" in w for w in r["warnings"])
    assert row["tension_lr"]["variance_inflation"] > 10
