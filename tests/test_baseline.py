"""Baseline and onset on raw synthetic curves: E through the real pipeline (batch.fit_paths).

Scenes: a sphere (r = 5 µm) on a Sneddon solid (E = 5 kPa, ν = 0.5, t = 0), cantilever
k = 0.02 N/m, indented to δ = 0.3 r, 1000 points per segment in height, Gaussian noise 0.5 %
of the maximum force. Baselines: short (0.1 r and 0.15 r of approach before contact), long
(10 r), tilted, offset, drifting (a slow quadratic in time). Both CSV layouts, each with the
spring constant in its header: ``height (m), force (N)`` and ``indentation (m), force (N)``
(δ = true contact − (h + F/k) from the measured force, i.e. processed by someone who knew
the contact point but removed no baseline; with k, preprocessing recovers the base height
and removes a tilt against it; without k a tilt also scales δ by ~(1 + tilt/k), which no
force-only correction undoes). The fit is given r and t = 0 and solves E with the contact
point free (the default ``--onset fit``).

Run ``python tests/test_baseline.py [SEEDS...]`` to print the table of E errors (default
seeds 1 2 3), ``python tests/test_baseline.py eiv`` for the errors-in-variables study.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import sphere_model

from afmfit import reference, synthetic
from afmfit.batch import fit_paths
from afmfit.curves import load_curves, prepare

R = 5e-6
E = 5e3
NU = 0.5
K = 0.02
DELTA_MAX = 0.3 * R
N_POINTS = 1000
NOISE = 0.005  # of the maximum force
E_TOL = 0.02

E_STAR = reference.reduced_modulus(E, NU)
F_MAX = float(reference.sneddon_force(np.array([DELTA_MAX]), R, E_STAR)[0])

#: name -> (approach before contact / r, tilt in F_max per r of height, offset / F_max,
#: drift / F_max over the whole recording: a quadratic in acquisition time)
CASES = {
    "short 0.1 r": (0.1, 0.0, 0.0, 0.0),
    "short 0.15 r": (0.15, 0.0, 0.0, 0.0),
    "short 0.15 r, offset": (0.15, 0.0, 0.3, 0.0),
    "medium 1 r": (1.0, 0.0, 0.0, 0.0),
    "long 10 r": (10.0, 0.0, 0.0, 0.0),
    "long 10 r, tilted": (10.0, 0.02, 0.0, 0.0),
    "tilted 1 r": (1.0, 0.05, 0.0, 0.0),
    "offset 1 r": (1.0, 0.0, 0.3, 0.0),
    "offset + tilt 1 r": (1.0, 0.05, 0.3, 0.0),
    "drifting 1 r": (1.0, 0.0, 0.0, 0.05),
    "drifting 10 r": (10.0, 0.0, 0.0, 0.05),
}
#: printed by the table, not asserted: a tilt under a short baseline is not determined well
#: enough. From 0.15 r of baseline (~150 points) its standard error is ~0.012 F_max per r;
#: extrapolated over the ~0.65 r of height the contact part spans, that is ~0.8 % of F_max
#: at the deepest point, i.e. ~2-3 % in E whether the tilt is subtracted or not.
LIMIT_CASES = {
    "short 0.15 r, tilted": (0.15, 0.02, 0.0, 0.0),
    "short 0.15 r, offset + tilt": (0.15, 0.05, 0.3, 0.0),
}
ALL_CASES = {**CASES, **LIMIT_CASES}
LAYOUTS = ("height", "indentation")


_force = sphere_model("sneddon", R, E_STAR)


def write_case(path: Path, case: str, layout: str, seed: int = 1) -> Path:
    """Write the raw curve of `case` in `layout` ('height' or 'indentation') to `path`."""
    approach, tilt, offset, drift = ALL_CASES[case]
    df = synthetic.synth_curve(
        _force, k=K, contact_m=0.0, approach_range_m=approach * R, delta_max_m=DELTA_MAX,
        n_points=N_POINTS, noise_N=NOISE * F_MAX, tilt_N_per_m=tilt * F_MAX / R,
        offset_N=offset * F_MAX, seed=seed,
    )
    force = df["force (N)"].to_numpy().copy()
    if drift:
        s = np.linspace(0.0, 1.0, force.size)  # acquisition time, both segments
        force += drift * F_MAX * s**2
    h = df["height (m)"].to_numpy()
    if layout == "height":
        out = pd.DataFrame({"height (m)": h, "force (N)": force, "segment": df["segment"]})
        meta = {"spring constant": (K, "N/m")}
    else:
        delta = 0.0 - (h + force / K)
        out = pd.DataFrame({"indentation (m)": delta, "force (N)": force,
                            "segment": df["segment"]})
        meta = {"spring constant": (K, "N/m")}
    out.attrs = {}
    meta.update({"tip radius": (R, "m"), "true E": (E, "Pa")})
    return synthetic.write_curve_csv(out, path, meta)


def fit_case(tmp: Path, case: str, layout: str, seed: int = 1) -> dict:
    path = write_case(tmp / f"{case.replace(' ', '_').replace(',', '')}_{layout}.csv", case,
                      layout, seed)
    (row,) = fit_paths([str(path)], r=R, t=0.0, nu=NU, progress=False)
    return row


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("case", list(CASES))
def test_E_within_2_percent(tmp_path, case, layout):
    row = fit_case(tmp_path, case, layout)
    assert row["error"] is None, row["error"]
    err = row["E_Pa"] / E - 1
    assert abs(err) < E_TOL, (case, layout, err, row["preprocessing"])


@pytest.mark.parametrize("case", list(ALL_CASES))
def test_window_ends_before_the_true_contact(tmp_path, case):
    """Height layout: z is the true tip position (to noise/k), the true contact is z = 0:
    the window holds no contact point (its end is at z > 0)."""
    from afmfit.curves.preprocess import TILT_SIGNIFICANCE  # (the table runs on older code)

    (curve,) = load_curves(write_case(tmp_path / "c.csv", case, "height"))
    p = prepare(curve)
    rec = p.describe(curve)
    assert rec["baseline_window_end_m"] > 0, rec
    assert rec["baseline_contact_estimate_m"] < rec["baseline_window_end_m"]
    assert rec["baseline_converged"]
    assert rec["baseline_points"] == p.baseline.n_points >= 10
    approach, tilt, offset, drift = ALL_CASES[case]
    if tilt and approach >= 1:  # determined by a long baseline: corrected, and said so
        assert rec["baseline_method"] == "offset+tilt"
        assert rec["baseline_tilt_significance"] > TILT_SIGNIFICANCE
        assert rec["baseline_slope_N_per_m"] == pytest.approx(tilt * F_MAX / R, rel=0.1)
    if not tilt and not drift and approach >= 1:
        # no tilt in the scene (a drift has a local slope): a significant slope would be a
        # 0.27 % false alarm
        assert rec["baseline_method"] == "offset", rec["baseline_reason"]
        assert "offset only" in rec["baseline_reason"]
    if offset:
        assert rec["baseline_offset_N"] == pytest.approx(offset * F_MAX, rel=0.02)
    json.dumps(rec)  # plain values only


#: the record's keys before this change (kept: the team's docs and scripts read them)
OLD_KEYS = ("segment", "baseline", "baseline_slope_N_per_m", "baseline_offset_N",
            "baseline_noise_N", "baseline_points", "force_flipped", "height_flipped",
            "processed_input", "spring_constant_N_per_m", "sensitivity_m_per_V")
NEW_KEYS = ("baseline_method", "baseline_reason", "baseline_slope_se_N_per_m",
            "baseline_tilt_significance", "baseline_abscissa", "baseline_window_end_m",
            "baseline_contact_estimate_m", "baseline_margin_m", "baseline_iterations",
            "baseline_converged")


def test_batch_row_carries_the_preprocessing_record(tmp_path):
    row = fit_case(tmp_path, "tilted 1 r", "height")
    rec = row["preprocessing"]
    assert set(OLD_KEYS) | set(NEW_KEYS) == set(rec)
    assert rec["baseline_method"] == "offset+tilt"
    assert rec["spring_constant_N_per_m"] == K
    # the margin is measured in the same tip-position frame as the fitted contact point
    assert rec["baseline_window_end_m"] > row["contact_point_m"]
    assert rec["baseline_margin_m"] == pytest.approx(
        rec["baseline_window_end_m"] - rec["baseline_contact_estimate_m"])


def test_tilt_decision_follows_the_slope_significance():
    """A pure noisy baseline with a known slope: corrected when > 3 standard errors."""
    from afmfit.curves.preprocess import fit_baseline

    rng = np.random.default_rng(3)
    x = np.linspace(1e-6, 0.0, 400)
    sigma = 1e-11
    sxx = float(np.sum((x - x.mean()) ** 2))
    se = sigma / np.sqrt(sxx)
    f_contact = np.r_[np.zeros(400), 1e-9 * np.linspace(0, 1, 100) ** 1.5]
    xx = np.r_[x, np.linspace(0, -1e-7, 101)[1:]]
    for slope, want in ((0.0, "offset"), (20 * se, "offset+tilt")):
        f = f_contact + slope * xx + sigma * rng.standard_normal(xx.size)
        b = fit_baseline(xx, f)
        assert b.method == want, b.reason
        assert 380 < b.n_points < 400  # ends before the contact at index 400
        assert 395 <= b.contact_index <= 410
    b = fit_baseline(xx, f, tilt=False)
    assert b.method == "offset" and "switched off" in b.reason


def test_processed_curve_with_zero_baseline_is_taken_as_given(tmp_path):
    """Indentation layout whose force is already from the baseline: nothing subtracted."""
    delta = np.linspace(-200e-9, 300e-9, 501)
    rng = np.random.default_rng(0)
    force = np.where(delta > 0, 1e-3 * np.clip(delta, 0, None) ** 1.5, 0.0)
    force += 1e-12 * rng.standard_normal(delta.size)
    path = tmp_path / "p.csv"
    pd.DataFrame({"indentation (m)": delta, "force (N)": force}).to_csv(path, index=False)
    (curve,) = load_curves(path)
    p = prepare(curve)
    assert p.baseline.method == "none", p.baseline.reason
    np.testing.assert_array_equal(p.force_N, force[::-1] if p.tip_position_m[0] < 0 else force)
    assert p.noise_N == pytest.approx(1e-12, rel=0.2)
    # only contact points (no δ < 0): too few to judge, taken as given
    path2 = tmp_path / "q.csv"
    keep = delta > 0
    pd.DataFrame({"indentation (m)": delta[keep], "force (N)": force[keep]}).to_csv(path2,
                                                                                 index=False)
    (c2,) = load_curves(path2)
    p2 = prepare(c2)
    assert p2.baseline.method == "none" and "too few" in p2.baseline.reason


def table(tmp: Path, seeds=(1, 2, 3)) -> list[str]:
    """Rows 'case | layout | E error (%) per seed | baseline method, points, window end'."""
    lines = [f"{'case':28} {'layout':12} " + " ".join(f"{'seed ' + str(s):>8}" for s in seeds)
             + "  baseline (seed 1)"]
    for case in ALL_CASES:
        for layout in LAYOUTS:
            errs, info = [], ""
            for seed in seeds:
                row = fit_case(tmp, case, layout, seed)
                if row["error"] is not None:
                    errs.append(f"{'error':>8}")
                    continue
                errs.append(f"{100 * (row['E_Pa'] / E - 1):+8.2f}")
                if seed == seeds[0]:
                    pp = row.get("preprocessing") or {}
                    end = pp.get("baseline_window_end_m")
                    info = (f"{pp.get('baseline_method', pp.get('baseline', ''))}, "
                            f"{pp.get('baseline_points')} pts"
                            + ("" if end is None else f", ends {end * 1e9:.0f} nm before contact"))
            tag = " (limit, not asserted)" if case in LIMIT_CASES else ""
            lines.append(f"{case:28} {layout:12} " + " ".join(errs) + "  " + info + tag)
    return lines


def eiv_study(tmp: Path, n_seeds: int = 20, k: float = 0.0093) -> list[str]:
    """Mean E error of a short-baseline curve (0.15 r, δ_max = 0.25 r, soft cantilever) in
    the indentation layout, δ computed from the noisy measured force (as any real δ is)
    and from the noise-free force: the difference is the errors-in-variables bias of the
    least-squares fit (force noise also moves the tip position, z = h + F/k)."""
    kw = dict(k=k, contact_m=0.0, approach_range_m=0.15 * R, delta_max_m=0.25 * R,
              n_points=N_POINTS)
    fmax = float(_force(np.array([0.25 * R]))[0])
    clean = synthetic.synth_curve(_force, **kw)["force (N)"].to_numpy()
    errs: dict[str, list[float]] = {"z from the noisy force": [], "z from the true force": []}
    for seed in range(n_seeds):
        df = synthetic.synth_curve(_force, noise_N=NOISE * fmax, seed=seed, **kw)
        h, f = df["height (m)"].to_numpy(), df["force (N)"].to_numpy()
        for name, delta in zip(errs, (-(h + f / k), -(h + clean / k)), strict=True):
            out = pd.DataFrame({"indentation (m)": delta, "force (N)": f,
                                "segment": df["segment"]})
            path = synthetic.write_curve_csv(out, tmp / "eiv.csv", {"tip radius": (R, "m")})
            (row,) = fit_paths([str(path)], r=R, t=0.0, nu=NU, progress=False)
            errs[name].append(row["E_Pa"] / E - 1)
    lines = [f"errors in variables: k = {k:g} N/m, {n_seeds} seeds, noise {100 * NOISE:g} % "
             "of F_max, indentation layout"]
    for name, v in errs.items():
        a = 100 * np.array(v)
        lines.append(f"  {name:24} mean {a.mean():+.3f} %  sd {a.std(ddof=1):.3f} %  "
                     f"sem {a.std(ddof=1) / np.sqrt(a.size):.3f} %")
    return lines


if __name__ == "__main__":
    import tempfile

    args = sys.argv[1:]
    with tempfile.TemporaryDirectory() as d:
        if args and args[0] == "eiv":
            print("\n".join(eiv_study(Path(d))))
            sys.exit(0)
        print(f"E error (%) of raw synthetic curves, r = {R:g} m, E = {E:g} Pa, k = {K:g} N/m, "
              f"delta_max = {DELTA_MAX / R:g} r, noise {100 * NOISE:g} % of F_max = "
              f"{F_MAX:.3g} N, {N_POINTS} points; fit with r and t = 0 given")
        for line in table(Path(d), seeds=tuple(int(a) for a in args) or (1, 2, 3)):
            print(line)


def _well_start_by_loop(resid, c, sigma, w=5):
    """The adhesion well's start as _contact_estimate first found it: a Python walk down
    the running mean (the reference for its vectorised search)."""
    run = np.convolve(resid[: c + 1], np.ones(w) / w, mode="valid")
    k = run.size - 1
    floor = c // 2
    while k > floor and run[k] < -sigma:
        k -= 1
    return min(c, k)


def test_adhesion_well_search_equals_the_walk():
    """The start of the contact region before an adhesion well (vectorised) is the walk's
    on wells of every depth and width, noise only, and NaN residuals."""
    from afmfit.curves.preprocess import _contact_estimate

    rng = np.random.default_rng(7)
    checked = 0
    for trial in range(400):
        n = int(rng.integers(40, 400))
        resid = rng.normal(0.0, 1.0, n)
        c = int(rng.integers(10, n - 10))
        width = int(rng.integers(0, c))
        resid[c - width:c] -= rng.uniform(0.0, 30.0)  # a well of some depth before contact
        resid[c + 1:] = 50.0 + np.arange(n - c - 1)   # then the contact rise
        if trial % 50 == 0:
            resid[int(rng.integers(0, c))] = np.nan
        est = _contact_estimate(np.arange(n, dtype=float)[::-1], resid, 1.0, 5.0)
        if est is None:
            continue
        cc, _dep, start = est
        if cc >= 5 and float(np.min(resid[:cc])) < -5.0:
            assert start == _well_start_by_loop(resid, cc, 1.0)
            checked += 1
    assert checked > 100



#: files whose curves have both segments and prepare (real ones of tests/data, the samples)
PREPARABLE = [Path(__file__).parent / "data" / n for n in (
    "fmt-jpk-fd_spot3-0192.jpk-force", "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force",
    "fmt-jpk-fd_map2x2_extracted.jpk-force-map", "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data",
    "fmt-igor-fd_U3_3_p10004.ibw", "fmt-tab-fd_version_0.13.3.tab",
    "fmt-chiaro-txt_AEBP1_Indentation_002.txt")] + \
    sorted((Path(__file__).parents[1] / "sample_curves").glob("*.csv"))


def _flipped_copy(src: Path, dst: Path) -> Path:
    """`src` (a height, force, segment CSV) with height and force negated: the file's
    own convention inverted, which preprocessing must detect on the approach."""
    out = []
    for line in src.read_text().splitlines():
        parts = line.split(",")
        if line.startswith("#") or len(parts) != 3 or parts[0].strip().startswith("height"):
            out.append(line)
        else:
            out.append(f"{-float(parts[0])!r}, {-float(parts[1])!r},{parts[2]}")
    dst.write_text("\n".join(out) + "\n")
    return dst


@pytest.mark.parametrize("path", PREPARABLE + ["flipped"],
                         ids=lambda p: p if isinstance(p, str) else p.name)
def test_retract_prepared_with_the_approach_signs_is_the_retract_prepared_alone(path,
                                                                                tmp_path):
    """prepare(curve, "retract", approach=...) takes the sign conventions found on the
    approach instead of finding them again: the same arrays and baseline, on real files
    and on a sample whose height and force signs are inverted (both found flipped)."""
    if path == "flipped":
        path = _flipped_copy(Path(__file__).parents[1] / "sample_curves" / "soft_gel.csv",
                             tmp_path / "flipped.csv")
    curves = [c for c in load_curves(str(path)) if c.retract is not None and len(c.retract)]
    assert curves
    for c in curves:
        app = prepare(c)
        if path.name == "flipped.csv":
            assert app.force_flipped and app.height_flipped
        alone, given = prepare(c, "retract"), prepare(c, "retract", approach=app)
        assert np.array_equal(alone.tip_position_m, given.tip_position_m)
        assert np.array_equal(alone.force_N, given.force_N)
        assert alone.baseline == given.baseline
        assert (alone.force_flipped, alone.height_flipped) == \
            (given.force_flipped, given.height_flipped)
