"""The file-format and onset-method registries: a format from outside the package, conformance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import afmfit
from afmfit import reference, synthetic
from afmfit.curves import formats, onset
from afmfit.curves.curve import SPRING_CONSTANT, TIP_RADIUS, Curve, Segment
from afmfit.curves.preprocess import check_convertible, prepare
from afmfit.forcetable import load_table

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"

# ----------------------------------------------------------------- a toy format, defined here
# "AFMTOY 1", then "k <N/m>" and "r <m>", then rows "<height m> <force N> <segment 0|1>".
TOY_SUFFIX = ".afmtoy"
R, E, TAU, NU, K = 2e-6, 5e3, 0.5, 0.5, 0.05
T = TAU * R * float(reference.reduced_modulus(E, NU))


def _toy_sniff(request) -> bool:
    return request.head(16).startswith("AFMTOY 1")


def _toy_load(request) -> list[Curve]:
    lines = request.data().decode().splitlines()
    k = float(lines[1].split()[1])
    r = float(lines[2].split()[1])
    rows = np.array([[float(v) for v in ln.split()] for ln in lines[3:]])
    seg = rows[:, 2].astype(int)

    def part(mask, name):
        return Segment(name=name, height_m=rows[mask, 0], force_N=rows[mask, 1])

    return [Curve(source=request.path, index=0, approach=part(seg == 0, "approach"),
                  retract=part(seg == 1, "retract"), format="afmtoy",
                  metadata={SPRING_CONSTANT: k, TIP_RADIUS: r},
                  provenance={SPRING_CONSTANT: "file", TIP_RADIUS: "file"})]


def _true_curve():
    """A noise-free sweep whose force is the force table's own F(δ; r, E, t)."""
    tab = load_table()
    dm = float(tab.delta[-1]) * R

    def model(d):
        d = np.asarray(d, dtype=float)
        f = tab.force(np.minimum(d, dm), R, E, T, NU)
        return np.where(d > dm, f * (np.maximum(d, dm) / dm) ** 1.5, f)

    return synthetic.synth_curve(model, k=K, contact_m=2 * R, approach_range_m=0.4 * R,
                                 delta_max_m=0.25 * R, n_points=300, seed=3)


@pytest.fixture
def toy_format():
    recipe = formats.register_format(
        formats.Recipe("afmtoy", (TOY_SUFFIX,), _toy_load, sniff=_toy_sniff))
    try:
        yield recipe
    finally:
        formats.unregister_format("afmtoy")


def _write_toy(path: Path, df) -> Path:
    body = "\n".join(f"{h!r} {f!r} {int(s == 'retract')}" for h, f, s in
                     zip(df["height (m)"], df["force (N)"], df["segment"], strict=True))
    path.write_text(f"AFMTOY 1\nk {K!r}\nr {R!r}\n{body}\n")
    return path


def test_toy_format_loads_and_fits_through_the_public_api(tmp_path, toy_format):
    df = _true_curve()
    path = _write_toy(tmp_path / f"curve{TOY_SUFFIX}", df)
    assert TOY_SUFFIX in formats.SUPPORTED_SUFFIXES
    curves = afmfit.load(path)
    assert len(curves) == 1 and curves[0].format == "afmtoy"
    np.testing.assert_array_equal(curves[0].approach.force_N,
                                  df["force (N)"][df["segment"] == "approach"])
    res = afmfit.fit(str(path), r=R, t=T)
    # noise-free data made by the fit's own model (the table): E comes back to rounding;
    # 1e-9 leaves room for the Gauss-Newton stopping tolerance, nothing else differs
    assert res[0].E_Pa == pytest.approx(E, rel=1e-9)
    # and a folder finds the new suffix like a built-in one
    assert len(afmfit.fit(str(tmp_path), r=R, t=T).rows) == 1


def test_toy_format_gone_after_unregistering(tmp_path):
    path = _write_toy(tmp_path / f"curve{TOY_SUFFIX}", _true_curve())
    with pytest.raises(afmfit.InputError, match="unsupported file type '.afmtoy'"):
        afmfit.load(path)


def test_a_sniff_that_says_no_passes_the_file_on(tmp_path, toy_format):
    path = tmp_path / f"other{TOY_SUFFIX}"
    path.write_text("not a toy file\n")
    with pytest.raises(afmfit.InputError, match="no reader recognises"):
        afmfit.load(path)


def test_recipe_rejects_malformed_declarations(toy_format):
    with pytest.raises(ValueError, match="suffixes"):
        formats.Recipe("bad", ("csv",), _toy_load)
    with pytest.raises(ValueError, match="already registered"):
        formats.register_format(formats.Recipe("afmtoy", (".x",), _toy_load))


# ------------------------------------------------------------ conformance of the built-ins
WS_CAL = {SPRING_CONSTANT: 20.0, "sensitivity_m_per_V": 1e-8}
NTMDT_CAL = {SPRING_CONSTANT: 0.1, "sensitivity_m_per_V": 1e-7}


def _plain(tmp_path: Path, suffix: str) -> Path:
    csv = synthetic.write_curve_csv(_true_curve(), tmp_path / "plain.csv", {"tip radius": R})
    if suffix == ".csv":
        return csv
    sep = "\t" if suffix == ".tsv" else ";"
    out = tmp_path / f"plain{suffix}"
    lines = [ln if ln.startswith("#") else ln.replace(",", sep)
             for ln in csv.read_text().splitlines()]
    out.write_text("\n".join(lines) + "\n")
    return out


#: recipe -> suffix -> (example file, calibration it needs); None: a plain table written here
EXAMPLES = {
    "jpk": {
        ".jpk-force": (DATA / "fmt-jpk-fd_spot3-0192.jpk-force", {}),
        ".jpk-force-map": (DATA / "fmt-jpk-fd_map0d_extracted.jpk-force-map", {}),
        ".jpk-qi-data": (DATA / "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data", {}),
        ".jpk-qi-series": (DATA / "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series", {}),
    },
    "afmformats": {
        ".jpk-force": (DATA / "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force", {}),
        ".jpk-force-map": (DATA / "fmt-jpk-fd_map0d_extracted.jpk-force-map", {}),
        ".jpk-qi-data": (DATA / "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data", {}),
        ".jpk-qi-series": (DATA / "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series", {}),
        ".ibw": (DATA / "fmt-igor-fd_SiN_FD_plot.ibw", {}),
        ".zip": (DATA / "fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip", WS_CAL),
        ".tab": (DATA / "fmt-tab-fd_version_0.13.3.tab", {}),
        ".h5": (DATA / "fmt-hdf5-fd_version_0.13.3.h5", {}),
        ".csv": (DATA / "fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv", WS_CAL),
        ".txt": (DATA / "fmt-chiaro-txt_AEBP1_Indentation_002.txt", {}),
    },
    "plaintext": {s: (None, {}) for s in (".csv", ".tsv", ".txt", ".dat")},
}
CASES = [(name, s) for name, by in EXAMPLES.items() for s in by]


def test_every_registered_format_and_suffix_has_an_example():
    registered = {r.name: set(r.suffixes) for r in formats.formats()}
    assert registered == {name: set(by) for name, by in EXAMPLES.items()}


@pytest.mark.parametrize("name,suffix", CASES)
def test_registered_format_reads_its_example(name, suffix, tmp_path):
    path, cal = EXAMPLES[name][suffix]
    path = _plain(tmp_path, suffix) if path is None else path
    recipe = formats.get_format(name)
    request = formats.LoadRequest(path, overrides=dict(cal))
    assert recipe.accepts(request)
    curves = recipe.load(request)
    assert curves, f"{name} declined {path.name}"
    for curve in curves:
        assert isinstance(curve, Curve) and curve.source == path
        for key, value in cal.items():  # calibrating recipes take the options
            curve.metadata.setdefault(key, value)
        assert len(curve.approach) >= 2 and np.all(np.isfinite(curve.approach.force_N))
        check_convertible(curve)


def test_text_suffixes_are_routed_by_their_content(tmp_path):
    def first(path):
        request = formats.LoadRequest(path)
        return next(r.name for r in formats.recipes_for(path.suffix) if r.accepts(request))

    assert first(DATA / "fmt-afm-workshop-fd_single_2021-10-22_14.16.csv") == "afmformats"
    assert first(DATA / "fmt-chiaro-txt_AEBP1_Indentation_002.txt") == "afmformats"
    ntmdt = DATA / "fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt"
    assert first(ntmdt) == "afmformats"
    assert first(_plain(tmp_path, ".csv")) == "plaintext"
    assert first(_plain(tmp_path, ".txt")) == "plaintext"
    assert first(DATA / "fmt-jpk-fd_spot3-0192.jpk-force") == "jpk"
    assert len(afmfit.load(ntmdt, k=NTMDT_CAL[SPRING_CONSTANT], invols=1e-7)) == 1


# -------------------------------------------------------------------- onset methods
def test_onset_choices_come_from_the_registry():
    assert list(onset.ONSET_CHOICES) == ["fit", "min-force", "baseline", "rov"]
    assert list(onset.METHODS) == ["min-force", "baseline", "rov"]


def test_a_registered_onset_method_is_used_by_contact_point():
    df = _true_curve()
    app = df["segment"] == "approach"
    curve = Curve(source=Path("x.csv"), index=0,
                  approach=Segment("approach", height_m=df["height (m)"][app].to_numpy(),
                                   force_N=df["force (N)"][app].to_numpy()),
                  metadata={SPRING_CONSTANT: K})
    p = prepare(curve)
    half = int(np.flatnonzero(p.force_N > 0.5 * p.force_N.max())[0])

    def half_force(data):  # a toy estimator defined here: first point above half the maximum
        q = prepare(data) if isinstance(data, Curve) else data
        i = int(np.flatnonzero(q.force_N > 0.5 * q.force_N.max())[0])
        return onset.Onset(float(q.tip_position_m[i]), i, 0.0, "half-force")

    onset.register_onset("half-force", half_force, "test only")
    try:
        assert "half-force" in onset.ONSET_CHOICES and "half-force" in onset.METHODS
        got = onset.contact_point(curve, "half-force")
        assert got.index == half and got.contact_m == p.tip_position_m[half]
    finally:
        onset.unregister_onset("half-force")
    with pytest.raises(afmfit.InputError, match="unknown contact-point method 'half-force'"):
        onset.contact_point(curve, "half-force")


def test_the_cli_offers_a_registered_onset_method(tmp_path):
    """``afmfit fit --onset`` reads the onset registry when it parses: a method registered
    here is offered, used (the row's contact_method) and gone once unregistered."""
    import json

    from click.testing import CliRunner

    from afmfit.cli import main

    path = synthetic.write_curve_csv(_true_curve(), tmp_path / "c.csv", {"tip radius": R})

    def first_above_half(data):
        q = prepare(data) if isinstance(data, Curve) else data
        i = int(np.flatnonzero(q.force_N > 0.5 * q.force_N.max())[0])
        return onset.Onset(float(q.tip_position_m[i]), i, 0.0, "half-force")

    runner = CliRunner()
    onset.register_onset("half-force", first_above_half, "test only")
    try:
        assert "half-force" in runner.invoke(main, ["fit", "--help"]).output
        out = runner.invoke(main, ["fit", str(path), "--t", "0", "--onset", "half-force",
                                   "--json"])
        assert out.exit_code == 0, out.output
        [row] = json.loads(out.output)
        assert row["contact_method"] == "half-force"
        curve = afmfit.load(path)[0]
        assert row["contact_point_m"] == first_above_half(prepare(curve)).contact_m
    finally:
        onset.unregister_onset("half-force")
    out = runner.invoke(main, ["fit", str(path), "--onset", "half-force"])
    assert out.exit_code == 2 and "'half-force' is not one of" in out.output
