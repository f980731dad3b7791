"""Loading the real example files (copies in tests/data, from afmformats, MIT licence)."""

import json
from pathlib import Path

import numpy as np
import pytest

from afmfit.curves import contact_point, load_curves, prepare
from afmfit.curves.curve import SENSITIVITY, SPRING_CONSTANT
from afmfit.errors import InputError

DATA = Path(__file__).parent / "data"
WORKSHOP = DATA / "fmt-afm-workshop-fd_single_2021-10-22_14.16.csv"
IGOR = DATA / "fmt-igor-fd_U3_3_p10004.ibw"
FLIPSIGN = DATA / "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force"
MAP = DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
SPOT = DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
NTMDT = DATA / "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt"
TAB = DATA / "fmt-tab-fd_version_0.13.3.tab"
CHIARO = DATA / "fmt-chiaro-txt_AEBP1_Indentation_002.txt"
QI_DATA = DATA / "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data"
WORKSHOP_17 = DATA / "fmt-afm-workshop-fd_single_2021-01-15.csv"
MODIFIED = DATA / "fmt-jpk-fd_single-modified_2023.jpk-force"
#: AFM Workshop files record neither; afmformats' own tests use k = 20 N/m, s = 10 nm/V
WS_CAL = {"k": 20.0, "invols": 1e-8}

#: force-distance file -> (options it needs, number of curves, approach points of curve 0,
#: has retract)
REAL = {
    WORKSHOP: ({"k": 0.1}, 1, 1217, True),
    DATA / "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip": (WS_CAL, 16, 391, True),
    DATA / "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv": (WS_CAL, 1, 570, True),
    DATA / "fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv": ({"k": 20.0}, 1, 1015, True),
    WORKSHOP_17: (WS_CAL, 1, 3369, True),
    CHIARO: ({}, 1, 12664, True),
    DATA / "fmt-hdf5-fd_version_0.13.3.h5": ({}, 1, 5396, True),
    DATA / "fmt-igor-fd_SiN_FD_plot.ibw": ({}, 1, 1009, True),
    IGOR: ({}, 1, 5060, True),
    QI_DATA: ({}, 4, 300, True),
    FLIPSIGN: ({}, 1, 10000, True),
    DATA / "fmt-jpk-fd_map-data-reference-points.jpk-force-map": ({}, 3, 10000, True),
    DATA / "fmt-jpk-fd_map0d_extracted.jpk-force-map": ({}, 1, 12030, True),
    MAP: ({}, 4, 12030, True),
    DATA / "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series": ({}, 1, 1000, True),
    MODIFIED: ({"k": 0.1}, 1, 10000, True),
    SPOT: ({}, 1, 2000, True),
    NTMDT: ({"k": 0.1, "invols": 50.0}, 1, 822, True),
    TAB: ({}, 1, 3146, True),
}
#: files of other modalities (tests/test_curves_modality.py) -> the modality they hold
NON_FD = {
    DATA / "fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force": "creep-compliance",
    DATA / "fmt-jpk-cc_pr14-polymergel-2021.06.30.jpk-force": "creep-compliance",
    DATA / "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force": "calibration",
    DATA / "fmt-jpk-sr_cell1-0008.jpk-force": "stress-relaxation",
}
#: force-distance files whose approach does not reach 10 σ of contact force over a clean
#: baseline, and why (looked at: force against point index, window and contact marked)
UNCLEAR = {
    QI_DATA: "QI curves with a setpoint of ~8 σ of the baseline noise",
    WORKSHOP_17: "afmformats issue 17 file: the deflection drifts over the whole sweep, no "
                 "flat baseline",
    MODIFIED: "the approach ends within ~50 points of touching: the force barely leaves "
              "the noise",
}


def test_every_real_file_is_covered():
    real = {p.name for p in DATA.glob("fmt-*")}
    assert real == {p.name for p in REAL} | {p.name for p in NON_FD}
    assert (DATA / "LICENSE.afmformats").exists()


@pytest.mark.parametrize("path", list(REAL), ids=lambda p: p.name[:24])
def test_real_file_loads_and_prepares(path):
    options, n_curves, n_app, has_retract = REAL[path]
    curves = load_curves(path, **options)
    assert len(curves) == n_curves
    c = curves[0]
    assert len(c.approach) == n_app
    assert (c.retract is not None) == has_retract
    assert c.spring_constant is not None and c.spring_constant > 0
    for curve in curves:
        for segment in ("approach", "retract"):
            p = prepare(curve, segment)
            assert np.all(np.isfinite(p.tip_position_m)) and np.all(np.isfinite(p.force_N))
            # far to near: the far end is the baseline, the near end is in contact
            assert p.tip_position_m[0] > p.tip_position_m[-1]
        if path in UNCLEAR:
            continue
        p = prepare(curve)
        assert not p.force_flipped
        n = len(p)
        # baseline-corrected: ~0 far from the sample, clearly positive at the deepest point
        far = p.force_N[: n // 5]
        assert abs(np.median(far)) < 3 * p.noise_N + 1e-15
        assert p.force_N[-20:].mean() > 10 * p.noise_N


@pytest.mark.parametrize("path", list(REAL), ids=lambda p: p.name[:24])
def test_real_baseline_window_ends_before_the_contact(path):
    """On every real curve with a contact: the window ends before the contact estimate (in
    points and in tip position), and the record is plain JSON. Files with a clear contact
    (not in UNCLEAR) must have one found on the approach."""
    for curve in load_curves(path, **REAL[path][0]):
        for segment in ("approach", "retract"):
            p = prepare(curve, segment)
            rec = p.describe(curve)
            json.dumps(rec)
            assert rec["baseline_method"] in ("offset+tilt", "offset")
            assert rec["baseline_reason"]
            ci = p.baseline.contact_index
            if ci is None:
                assert segment == "retract" or path in UNCLEAR, curve.label
                assert rec["baseline_points"] == len(p)
                continue
            if ci < 10:  # no baseline at all (the minimum window): said so
                assert path in UNCLEAR and "no usable baseline" in rec["baseline_reason"]
                continue
            assert rec["baseline_points"] - 1 < ci
            if path not in UNCLEAR:
                assert rec["baseline_margin_m"] > 0, (curve.label, segment)


@pytest.mark.parametrize("path", [FLIPSIGN, SPOT, MAP], ids=lambda p: p.name[:20])
def test_jpk_force_positive_in_contact(path):
    for curve in load_curves(path):
        p = prepare(curve)
        onset = contact_point(p, "rov")
        assert p.force_N[onset.index + 1 :].mean() > 0
        assert p.force_N.max() > 1e-9  # setpoints are nN


def test_negated_force_is_detected_and_flipped_back():
    curve = load_curves(FLIPSIGN)[0]
    ref = prepare(curve)
    curve.approach.force_N = -curve.approach.force_N
    curve.retract.force_N = -curve.retract.force_N
    p = prepare(curve)
    assert p.force_flipped
    np.testing.assert_allclose(p.force_N, ref.force_N, atol=1e-15)
    np.testing.assert_allclose(p.tip_position_m, ref.tip_position_m, atol=1e-15)


@pytest.mark.parametrize("path", [IGOR, SPOT, TAB], ids=lambda p: p.suffix)
def test_tip_position_sign(path):
    """tip = height + F/k: in contact the tip moves less than the base (0 < dz/dh < 1).

    With the opposite sign (height − F/k) the tip would move more than the base. No real file
    carries afmformats' own 'tip position' column, so this physical check stands in for it.
    """
    curve = load_curves(path)[0]
    p = prepare(curve)
    k = curve.spring_constant
    height = p.tip_position_m - p.force_N / k
    deep = slice(len(p) - len(p) // 50, None)
    dz = np.ptp(p.tip_position_m[deep])
    dh = np.ptp(height[deep])
    assert 0 < dz < dh


def test_jpk_metadata():
    c = load_curves(SPOT)[0]
    assert c.spring_constant == pytest.approx(0.043493666407368466)
    assert c.sensitivity == pytest.approx(7.000143623002982e-08)
    assert c.provenance[SPRING_CONSTANT] == "file"
    assert c.metadata["format"].startswith("JPK")
    assert c.label == SPOT.name
    labels = [m.label for m in load_curves(MAP)]
    assert labels == [f"{MAP.name}#{i}" for i in range(4)]


def test_igor_single_sweep_split_at_turning_point():
    c = load_curves(IGOR)[0]
    assert c.metadata["segmentation"] == "turning point"
    assert c.approach.height_m[-1] == pytest.approx(
        min(c.approach.height_m.min(), c.retract.height_m.min())
    )


def test_override_rescales_vendor_force():
    ref = load_curves(SPOT)[0]
    k0, s0 = ref.spring_constant, ref.sensitivity
    c = load_curves(SPOT, k=2 * k0, invols=3 * s0)[0]
    assert c.spring_constant == pytest.approx(2 * k0)
    assert c.provenance[SENSITIVITY] == "option --invols"
    np.testing.assert_allclose(c.approach.force_N, 6 * ref.approach.force_N)
    # an InvOLS in nm/V given as m/V would scale the force by 1e9: refused, in one line
    with pytest.raises(InputError, match=r"70 m/V \(option --invols\).*--invols 50e-9"):
        load_curves(SPOT, invols=70)


def test_missing_calibration_errors_name_the_option():
    with pytest.raises(InputError, match=r"--k") as err:
        load_curves(WORKSHOP)
    assert "spring constant" in str(err.value)
    with pytest.raises(InputError, match=r"--invols") as err:
        load_curves(NTMDT, k=0.1)
    assert "\n" not in str(err.value)
    with pytest.raises(InputError, match=r"--k .*--invols|--invols.*--k"):
        load_curves(NTMDT)
    # not strict: loads, and the error comes when the tip position is needed
    c = load_curves(WORKSHOP, strict=False)[0]
    with pytest.raises(InputError, match="--k"):
        prepare(c)


def test_bad_paths_and_options(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_curves(tmp_path / "missing.csv")
    with pytest.raises(InputError, match="directory"):
        load_curves(tmp_path)
    (tmp_path / "x.xyz").write_text("1,2\n")
    with pytest.raises(InputError, match="unsupported file type"):
        load_curves(tmp_path / "x.xyz")
    with pytest.raises(InputError, match="--k must be a positive number"):
        load_curves(SPOT, k=-1)
    with pytest.raises(InputError, match="--units applies to plain"):
        load_curves(SPOT, units="force=nN")
    broken = tmp_path / "broken.jpk-force"
    broken.write_bytes(b"not a zip file")
    with pytest.raises(InputError, match="not a complete zip archive"):
        load_curves(broken)


def test_import_is_light():
    import subprocess
    import sys

    code = (
        "import sys, afmfit.curves; "
        "bad = [m for m in ('matplotlib', 'h5py', 'skfem', 'afmformats', 'pandas') "
        "if m in sys.modules]; print(bad); sys.exit(bool(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_chiaro_hertz_E_agrees_with_the_instruments_own_fit():
    """The Chiaro export records the tip radius and its software's Hertz E (ν = 0.5); our
    Hertz E from the same curve, with that r, agrees within 3 % (the instrument's fitting
    window and contact criterion are not recorded, so they need not be ours)."""
    from afmfit.batch import fit_paths

    head = CHIARO.read_text(encoding="latin-1").splitlines()[:40]
    field = {ln.split("\t")[0].strip(): ln.split("\t")[1] for ln in head if "\t" in ln}
    r = float(field["Tip radius (um)"]) * 1e-6
    e_file = float(field["E[v=0.500] (Pa)"])
    (row,) = fit_paths([str(CHIARO)], r=r, t=0.0, nu=0.5, sensitivity=False, progress=False)
    assert row["error"] is None
    assert row["preprocessing"]["baseline_margin_m"] > 0
    assert row["hertz_E_Pa"] == pytest.approx(e_file, rel=0.03)


def test_vendor_contact_end_is_the_low_height_end():
    """afmformats' height decreases toward the sample, so the contact is the low-height end
    even when a baseline drift makes the far end depart more from the median force (the
    end-comparison heuristic, kept for plain tables, would then negate the curve)."""
    c = load_curves(SPOT)[0]
    h = c.approach.height_m
    fmax = float(np.max(c.approach.force_N))
    span = float(np.ptp(h))
    # a drift that takes the far end 3 F_max below the near end's baseline
    c.approach.force_N = c.approach.force_N - 3 * fmax * ((h - h.min()) / span) ** 4
    p = prepare(c)
    assert not p.force_flipped
    assert p.force_N[-1] > 0  # the sample pushes the tip at the deepest point (negated: < 0)


def real_file_table(r: float = 5e-6) -> list[str]:
    """Per real force-distance curve (approach): baseline method, window points, margin from
    the window's end to the contact estimate (nm, tip position), and Hertz E (Pa) fitted with
    `r` and t = 0.
    Runs on older afmfit too (then without the record's new keys)."""
    from afmfit.batch import fit_paths

    lines = [f"{'curve':44} {'method':11} {'window':>7} {'margin nm':>9} "
             f"{'Hertz E (r = 5 um, Pa)':>22}"]
    for path, (options, *_rest) in REAL.items():
        rows = fit_paths([str(path)], r=r, t=0.0, sensitivity=False, progress=False,
                         **options)
        for row in rows:
            pp = row.get("preprocessing") or {}
            margin = pp.get("baseline_margin_m")
            hz = row.get("hertz_E_Pa")
            name = path.name[:40] + ("" if row["curve"] in (None, 0) and len(rows) == 1
                                     else f"#{row['curve']}")
            lines.append(
                f"{name:44} {pp.get('baseline_method', '-'):11} "
                f"{pp.get('baseline_points', '-')!s:>7} "
                f"{'-' if margin is None else format(margin * 1e9, '.0f'):>9} "
                f"{'-' if hz is None else format(hz, '.5g'):>22}"
                + ("" if not row.get("error") else "  error: " + row["error"][:60]))
    return lines


if __name__ == "__main__":
    print("\n".join(real_file_table()))


def test_the_real_files_calibration_lies_well_inside_the_plausible_range():
    """Every spring constant and deflection sensitivity the real files of tests/data and
    shared/data/real-afm record lies a decade inside curve.PLAUSIBLE_CALIBRATION, so the
    check that refuses a value given in another unit refuses none of theirs."""
    from afmfit.curves.curve import PLAUSIBLE_CALIBRATION

    roots = [Path(__file__).parent / "data",
             Path(__file__).resolve().parents[2] / "shared" / "data" / "real-afm"]
    seen = {k: [] for k in PLAUSIBLE_CALIBRATION}
    for path in sorted(p for r in roots if r.is_dir() for p in r.iterdir()
                       if not p.name.startswith("LICENSE")):
        try:
            curves = load_curves(path)
        except InputError:  # no calibration recorded, or not a force-distance curve
            continue
        for key in seen:
            if curves[0].metadata.get(key) is not None:
                seen[key].append(float(curves[0].metadata[key]))
    for key, values in seen.items():
        lo, hi = PLAUSIBLE_CALIBRATION[key][:2]
        assert len(values) >= 8, key
        assert 10 * lo <= min(values) and max(values) <= hi / 10, (key, values)


def test_an_invols_the_force_does_not_use_is_said_on_the_row(tmp_path):
    """``--invols`` converts a deflection in V to m. Where the force is not computed from
    one (a Chiaro file's optical deflection, a table with a force column) it changed
    nothing, silently: the row now says it was not used. Where it is used (a JPK file, which
    records its own and is rescaled; NT-MDT, whose file records none; a table with a
    deflection in V) there is no such note, and the force scales with it."""
    from afmfit.fitting import FitSettings

    s = 70e-9
    chiaro = load_curves(CHIARO, invols=s)[0]
    (note,) = chiaro.unused_calibration()
    assert note.startswith("option --invols (7e-08 m/V) was not used") and "no sensitivity" in note
    plain = load_curves(CHIARO)[0]
    assert np.array_equal(chiaro.approach.force_N, plain.approach.force_N)  # it was not used
    assert FitSettings(r=10e-6, t=0.0).resolve(chiaro).notes == [note]

    table = tmp_path / "f.csv"
    table.write_text("height_m,force_N\n3e-6,0\n2e-6,0\n1e-6,1e-9\n")
    (note,) = load_curves(table, invols=s, k=0.1)[0].unused_calibration()
    assert "not a deflection in V" in note

    volts = tmp_path / "v.csv"
    volts.write_text("height_m,deflection_V\n3e-6,0\n2e-6,0\n1e-6,0.1\n")
    assert load_curves(volts, invols=s, k=0.1)[0].unused_calibration() == []
    spot, spot2 = load_curves(SPOT)[0], load_curves(SPOT, invols=2 * s)[0]
    assert spot2.unused_calibration() == []
    ratio = spot2.approach.force_N / spot.approach.force_N
    ok = spot.approach.force_N != 0
    np.testing.assert_allclose(ratio[ok], 2 * s / spot.sensitivity, rtol=1e-12)
    assert load_curves(NTMDT, invols=s, k=0.1)[0].unused_calibration() == []


def test_empty_and_truncated_files_get_one_line_that_says_so(tmp_path, capfd):
    """An empty file, a JPK archive or AFM Workshop zip cut short, an Igor wave cut short
    and a .tab with fewer rows than its header declares: each one InputError line saying
    what is wrong with the file. Before: afmformats' wording ("Could not determine file
    format recipe", "File is not a zip file"), 258 kB of the wave's raw bytes on stderr
    (igor2 logs them), and the .tab fitted silently to E = 0.8 Pa (the whole file: 254 Pa)."""
    cuts = {
        "empty.jpk-force": (SPOT, 0, "the file is empty (0 bytes)"),
        "cut.jpk-force": (SPOT, 20000, "not a complete zip archive"),
        "cut.jpk-force-map": (MAP, 50000, "not a complete zip archive"),
        "cut.zip": (DATA / "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip", 30000,
                    "not a complete zip archive"),
        "cut.ibw": (IGOR, 82380, "the file may be truncated or corrupt"),
        "cut.tab": (TAB, 135211, "2396 of the 4028 points its header declares: the file is "
                                 "truncated"),
    }
    for name, (src, size, said) in cuts.items():
        path = tmp_path / name
        path.write_bytes(src.read_bytes()[:size])
        with pytest.raises(InputError) as exc:
            load_curves(path)
        msg = str(exc.value)
        assert said in msg and "\n" not in msg and len(msg) < 300 and "b'" not in msg, msg
    out, err = capfd.readouterr()
    assert out == "" and err == "", err[:300]


def test_afmformats_warnings_go_to_the_row_not_to_stderr(tmp_path, capfd):
    """A single curve extracted from an AFM Workshop map: afmformats warns (a Python warning
    with its site-packages path on stderr before); the warning's text is now a note of the
    curve's row."""
    import zipfile

    from afmfit import batch

    src = DATA / "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip"
    with zipfile.ZipFile(src) as z:
        name = sorted(n for n in z.namelist() if n.endswith("00.csv"))[0]
        path = tmp_path / Path(name).name
        path.write_bytes(z.read(name))
    row = batch.fit_paths([str(path)], r=10e-6, t=0.0, k=0.05, invols=50e-9,
                          progress=False)[0]
    out, err = capfd.readouterr()
    assert "Warning" not in err and "site-packages" not in err, err
    assert "afmformats: Expected 'single' curve; got 'mapping'!" in row["warnings"]


def test_a_curve_prints_as_one_line():
    """A notebook cell ending in a loaded curve printed every array (29 kB for the PDMS
    sample); a curve and a segment are one line with what identifies them."""
    (c,) = load_curves(Path(__file__).parents[1] / "sample_curves" / "pdms_sharp_tip.csv")
    assert repr(c) == ("Curve('pdms_sharp_tip.csv': approach 400, retract 400 points, "
                       "k 0.1 N/m, r 5e-08 m)")
    assert repr(c.approach) == "Segment('approach', 400 points: height_m, force_N)"
    for curve in load_curves(MAP):
        text = repr(curve)
        assert "\n" not in text and len(text) < 160 and "invols" in text
