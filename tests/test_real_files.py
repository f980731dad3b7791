"""Real instrument files and the shipped samples through ``afmfit fit`` (issue 10).

Every curve file in tests/data (globbed, so files added later are included) and every
sample_curves/*.csv, with r only (``--r 10e-6`` for the vendor files, the header's r for the
samples), r + t (t = 1 mN/m), r + E (E = 5 kPa) and the defaults: every file gives rows,
no row carries an exception's type name, nothing reaches stderr, and the Hertz E of each
row equals the one of the Hertz fit path run on its own (:func:`reference_hertz_E`: the
stages around it do not change it).
"""

import json
import re
from pathlib import Path

import pytest

from afmfit import batch
from afmfit import fitting as F
from afmfit.curves import load_curves, prepare
from afmfit.curves.io import SUPPORTED_SUFFIXES

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
SAMPLES = ROOT / "sample_curves"
VENDOR = sorted(p for p in DATA.glob("*") if p.suffix.lower() in SUPPORTED_SUFFIXES)
SAMPLE_FILES = sorted(SAMPLES.glob("*.csv"))

#: an exception's type name, or a traceback, anywhere in a row's text
TYPE_NAME = re.compile(r"\b[A-Z][A-Za-z]*(Error|Exception|Warning)\b|Traceback|Error:")

#: (name, options): r only, r + t, r + E, defaults (the r option is added per file)
CASES = [("r", {}), ("r+t", {"t": 1e-3}), ("r+E", {"E": 5e3}), ("defaults", None)]


def _r_option(path: Path) -> float | None:
    """--r for the vendor files (10 µm); the samples carry theirs in the header."""
    return None if path.parent == SAMPLES else 10e-6


def reference_hertz_E(path: Path, row: dict) -> float:
    """Hertz E of `row`'s curve from the Hertz fit path alone: prepare, then
    fitting.hertz_E_Pa with the row's r, nu, onset and fit window."""
    curve = load_curves(path)[row["curve"] or 0]
    prepared = prepare(curve, "approach")
    kw = {"delta_max": row.get("fit_delta_max_m"), "delta_min": row.get("fit_delta_min_m")}
    return F.hertz_E_Pa(prepared, row["r_m"], row["nu"], **kw).values["E"]


def _check_rows(rows, path, capfd):
    assert rows, f"{path.name}: no row"
    out, err = capfd.readouterr()
    assert err == "", f"{path.name}: stderr: {err[:500]}"
    for row in rows:
        text = json.dumps(row, ensure_ascii=False)
        hit = TYPE_NAME.search(text)
        assert hit is None, f"{path.name}: row carries {hit.group(0)!r}: {row.get('error')}"
        if row.get("error"):
            assert row.get("error_stage"), row["error"]
        else:
            assert row["quality"] in ("good", "poor")
            assert isinstance(row["quality_reasons"], list)
            assert isinstance(row["errors"], dict)
            # a correlation is within [-1, 1] (rounding in a near-singular covariance
            # gave 1.0000000000011695 on the NT-MDT file)
            matrix = (row.get("corr") or {}).get("matrix") or []
            assert all(abs(v) <= 1.0 for line in matrix for v in line if v is not None)


@pytest.mark.parametrize("case,extra", CASES, ids=[c for c, _ in CASES])
@pytest.mark.parametrize("path", VENDOR + SAMPLE_FILES, ids=lambda p: p.name)
def test_real_file_rows(path, case, extra, capfd):
    kw = {}
    if extra is not None:
        r = _r_option(path)
        if r is not None:
            kw["r"] = r
        kw.update(extra)
    rows = batch.fit_paths([str(path)], progress=False, **kw)
    _check_rows(rows, path, capfd)
    for row in rows:
        if row.get("error") or row.get("hertz_E_Pa") is None or "r" in row["solved_for"]:
            continue
        # the stages around the Hertz fit leave it as it is
        assert row["hertz_E_Pa"] == pytest.approx(reference_hertz_E(path, row), rel=1e-9)


def test_the_issue_files_fit_with_r_only(capfd):
    """The curves of issue 10 that ended as an overflow: now fitted, E given."""
    names = ["fmt-jpk-fd_spot3-0192.jpk-force", "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
             "fmt-tab-fd_version_0.13.3.tab"]
    for name in names:
        rows = batch.fit_paths([str(DATA / name)], r=10e-6, progress=False)
        _check_rows(rows, DATA / name, capfd)
        for row in rows:
            assert row["error"] is None and row["E_Pa"] > 0, row["error"]
            assert row["sneddon_E_Pa"] > 0 and row["hertz_E_Pa"] > 0


def test_t_zero_answer_has_sneddon_interval(capfd):
    """When the data prefer no tension: E from Sneddon, t <= bound; E's interval the
    Sneddon fit's up to its upper end, down to the E of the fit at t's bound where that is
    lower (tension._e_interval_with_t: on spot3, since t's test carries the residuals'
    correlation)."""
    rows = batch.fit_paths([str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force")], r=10e-6,
                           progress=False)
    row = rows[0]
    assert row["model"] == "sneddon (t = 0)" and row["t_N_per_m"] is None
    assert row["E_Pa"] == row["sneddon_E_Pa"]
    lo, hi = row["interval_E_Pa"]
    sn_lo, sn_hi = row["sneddon_interval_E_Pa"]
    assert lo < row["E_Pa"] < hi and hi == sn_hi and lo <= sn_lo
    assert row["bound"]["parameter"] == "t" and row["bound"]["value"] > 0


def test_poor_fit_is_flagged_not_solved(capfd):
    """The .tab file with r = 10 µm and t = 30 mN/m: R² far below 0 in issue 10, reported
    as solved; now the row is flagged poor with the measured reasons and a computed hint."""
    rows = batch.fit_paths([str(DATA / "fmt-tab-fd_version_0.13.3.tab")], r=10e-6, t=30e-3,
                           progress=False)
    row = rows[0]
    assert row["quality"] == "poor"
    assert any(s.startswith("R²") for s in row["quality_reasons"])
    assert "the tip radius may be wrong" in (row["bound_message"] or "")
    assert re.search(r"r ≈ \d", row["bound_message"])


def test_a_t_0_fit_deeper_than_the_table_says_so():
    """The Chiaro cell curve (real) with r = 10 um reaches δ/r = 1.2. With t free the table
    caps the fit at δ/r = 0.5 and says so; with --t 0 Sneddon fitted all of it, silently.
    Now it says how deep it fitted, and that it went past the sphere's equator; the spot3
    curve (δ/r = 0.013) gets no such warning."""
    chiaro = DATA / "fmt-chiaro-txt_AEBP1_Indentation_002.txt"
    row = batch.fit_paths([str(chiaro)], r=10e-6, t=0.0, progress=False)[0]
    (w,) = [w for w in row["warnings"] if w.startswith("fitted to δ/r = ")]
    deepest = (row["contact_point_m"] - prepare(load_curves(chiaro)[0]).tip_position_m).max()
    assert f"fitted to δ/r = {deepest / 10e-6:.3g}," in w and "past the sphere's equator" in w
    spot = batch.fit_paths([str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force")], r=10e-6, t=0.0,
                           progress=False)[0]
    assert not any(w.startswith("fitted to δ/r") for w in spot["warnings"])


def test_a_force_no_afm_measures_is_flagged_and_no_real_files_is():
    """The largest force of every real file that loads with its own calibration lies a
    decade inside quality.QUALITY_FORCE_RANGE; the NT-MDT file with its InvOLS given as
    70e-9 (read as m/V, it is m/A: forces of 1e-17 N) is flagged poor for it, and with 70
    (m/A, the file's unit) is not."""
    from afmfit.fitting.quality import QUALITY_FORCE_RANGE

    lo, hi = QUALITY_FORCE_RANGE
    seen = []
    for path in VENDOR + SAMPLE_FILES:
        kw = {"r": _r_option(path)} if _r_option(path) else {}
        for row in batch.fit_paths([str(path)], t=0.0, progress=False, **kw):
            if row.get("error"):
                continue
            fmax = row["adhesion"]["max_force_N"]
            seen.append(fmax)
            assert 10 * lo <= fmax <= hi / 10, (path.name, fmax)
            assert not any(r.startswith("the largest force") for r in row["quality_reasons"])
    assert len(seen) >= 20
    ntmdt = DATA / "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt"
    for invols, flagged in ((70e-9, True), (70.0, False)):
        row = batch.fit_paths([str(ntmdt)], r=10e-6, t=0.0, k=0.05, invols=invols,
                              progress=False)[0]
        said = [r for r in row["quality_reasons"] if r.startswith("the largest force")]
        assert bool(said) == flagged and (row["quality"] == "poor" or not flagged)
        if flagged:
            assert "below any AFM's force resolution" in said[0]


def test_the_profile_interval_says_which_parameter_it_profiled():
    """r only, --interval profile: E gets the profile interval, t keeps the Jacobian one,
    which only the JSON said; the row now says it (pdms_sharp_tip.csv, t determined well
    beyond PROFILE_LR). The Igor curve (real): t rejects t = 0 by less than PROFILE_LR once
    its ratio carries the residuals' correlation, so t's interval is a profile too, and
    nothing is said."""
    pdms = SAMPLES / "pdms_sharp_tip.csv"
    row = batch.fit_paths([str(pdms)], r=50e-9, interval="profile", progress=False)[0]
    assert row["solved_for"] == ["E", "t"]
    assert row["interval_method"]["E"] == "profile" and row["interval_method"]["t"] == "jacobian"
    assert ("--interval profile profiles one parameter: the interval of t is the linearised "
            "(Jacobian) one") in row["warnings"]
    plain = batch.fit_paths([str(pdms)], r=50e-9, progress=False)[0]
    assert not any(w.startswith("--interval profile") for w in plain["warnings"])
    igor = DATA / "fmt-igor-fd_U3_3_p10004.ibw"
    row = batch.fit_paths([str(igor)], r=10e-6, interval="profile", progress=False)[0]
    assert row["interval_method"]["E"] == "profile" and row["interval_method"]["t"] == "profile"
    assert not any(w.startswith("--interval profile") for w in row["warnings"])
    # t not determined (spot3): E is the t = 0 fit's; its interval's upper end linearised,
    # its lower end the E at t's bound
    spot = batch.fit_paths([str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force")], r=10e-6,
                           interval="profile", progress=False)[0]
    assert spot["interval_method"] == {"E": "t = 0 fit; lower end: t up to its bound"}
    assert spot["t_N_per_m"] is None
    assert ("--interval profile: the upper end of E's interval is the linearised (Jacobian) "
            "one of the t = 0 fit reported; its lower end allows t up to its bound") \
        in spot["warnings"]


def test_an_onset_far_from_the_force_rise_is_questioned():
    """--onset baseline on the flipsign JPK curve (real) finds its contact 2.7 µm before a
    rise 0.25 µm deep (a long-range force precedes the contact): E = 35 Pa against 5 kPa
    with the contact fitted, said nowhere. A held onset more than an indentation depth
    from the Hertz scan's contact is now questioned on the row; the spot3 curve's rov onset
    (9 nm from it) is not."""
    flip = DATA / "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force"
    row = batch.fit_paths([str(flip)], r=10e-6, t=0.0, onset="baseline", progress=False)[0]
    fitted = batch.fit_paths([str(flip)], r=10e-6, t=0.0, progress=False)[0]
    (w,) = [w for w in row["warnings"] if w.startswith("onset baseline:")]
    assert " before the one where the force rises like a contact" in w
    assert row["sneddon_E_Pa"] < 0.1 * fitted["E_Pa"]  # what the warning is about
    spot = batch.fit_paths([str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force")], r=10e-6, t=0.0,
                           onset="rov", progress=False)[0]
    assert not any(w.startswith("onset rov:") for w in spot["warnings"])


def test_a_failed_fit_names_its_file_once():
    """soft_gel.csv with E and t given far from its own (r deduced beyond the table): the
    error read "soft_gel.csv: model: soft_gel.csv: the fit ended outside ..."."""
    row = batch.fit_paths([str(SAMPLES / "soft_gel.csv")], E=12.8e3, t=25e-3,
                          progress=False)[0]
    assert row["error"] and row["error_stage"] == "model"
    assert row["error"].count("soft_gel.csv") == 1, row["error"]
    assert row["error"].startswith("soft_gel.csv: model: ")
