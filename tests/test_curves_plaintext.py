"""Plain CSV/TSV tables: layouts, header units, '# key: value' metadata, overrides, bad input."""

import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from afmfit.curves import load_curves, prepare
from afmfit.curves import plaintext as table_reader
from afmfit.curves.curve import SENSITIVITY, SPRING_CONSTANT, TIP_RADIUS
from afmfit.errors import InputError

SAMPLES = Path(__file__).parent.parent / "sample_curves"


def write(tmp_path, text, name="c.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_layout_a_indentation_force(tmp_path):
    path = write(tmp_path, "indentation (m),force (N)\n0,0\n1e-7,1e-10\n2e-7,3e-10\n")
    (c,) = load_curves(path)
    assert c.is_processed and c.retract is None
    np.testing.assert_allclose(c.approach.indentation_m, [0, 1e-7, 2e-7])
    np.testing.assert_allclose(c.approach.force_N, [0, 1e-10, 3e-10])


def test_layout_b_height_force_split_at_turning_point(tmp_path):
    text = "# spring constant: 0.1 N/m\nheight (um);force (nN)\n3;0\n2;0\n1;1\n2;0.5\n3;0\n"
    (c,) = load_curves(write(tmp_path, text))
    assert c.metadata["delimiter"] == "semicolon"
    np.testing.assert_allclose(c.approach.height_m, [3e-6, 2e-6, 1e-6])
    np.testing.assert_allclose(c.retract.height_m, [2e-6, 3e-6])
    np.testing.assert_allclose(c.retract.force_N, [0.5e-9, 0])
    assert c.spring_constant == 0.1


@pytest.mark.parametrize("token_app, token_ret", [("approach", "retract"), ("0", "1")])
def test_segment_column(tmp_path, token_app, token_ret):
    rows = [(3, 0, token_app), (1, 2, token_app), (1.5, 1, token_ret), (3, 0, token_ret)]
    text = "height [nm]\tforce [pN]\tsegment\n" + "".join(f"{a}\t{b}\t{s}\n" for a, b, s in rows)
    (c,) = load_curves(write(tmp_path, text, "c.tsv"), k=0.02)
    np.testing.assert_allclose(c.approach.height_m, [3e-9, 1e-9])
    np.testing.assert_allclose(c.retract.force_N, [1e-12, 0])
    assert c.provenance[SPRING_CONSTANT] == "option --k"


def test_reversed_sweep_is_an_approach(tmp_path):
    text = "tip position (nm),force (nN)\n0,5\n1,2\n2,0\n3,0\n"
    (c,) = load_curves(write(tmp_path, text))
    np.testing.assert_allclose(c.approach.tip_position_m, [3e-9, 2e-9, 1e-9, 0])
    assert c.retract is None


def test_tip_position_needs_no_k(tmp_path):
    (c,) = load_curves(write(tmp_path, "tip position (nm),force (nN)\n3,0\n2,0\n1,1\n"))
    assert c.spring_constant is None


@pytest.mark.parametrize(
    "unit, factor",
    [("m", 1), ("mm", 1e-3), ("um", 1e-6), ("µm", 1e-6), ("μm", 1e-6), ("nm", 1e-9), ("pm", 1e-12)],
)
def test_length_units(tmp_path, unit, factor):
    (c,) = load_curves(write(tmp_path, f"tip position ({unit}),force (N)\n0.5,0\n0.25,0\n"))
    np.testing.assert_allclose(c.approach.tip_position_m, [0.5 * factor, 0.25 * factor])


@pytest.mark.parametrize(
    "unit, factor",
    [("N", 1), ("mN", 1e-3), ("uN", 1e-6), ("µN", 1e-6), ("nN", 1e-9), ("pN", 1e-12)],
)
def test_force_units(tmp_path, unit, factor):
    (c,) = load_curves(write(tmp_path, f"tip position (m),force [{unit}]\n2e-6,0.5\n1e-6,0.25\n"))
    np.testing.assert_allclose(c.approach.force_N, [0.5 * factor, 0.25 * factor])


def test_deflection_in_volts_needs_sensitivity_and_k(tmp_path):
    text = "height (nm),deflection (mV)\n300,0\n200,0\n100,100\n"
    path = write(tmp_path, text)
    with pytest.raises(InputError, match="--invols") as err:
        load_curves(path)
    assert "# sensitivity: 50 nm/V" in str(err.value)
    with pytest.raises(InputError, match="--k"):
        load_curves(path, invols=50e-9)
    (c,) = load_curves(path, invols=50e-9, k=0.1)
    p = prepare(c, baseline=False)
    # deflection 0.1 V * 50 nm/V = 5 nm; F = 0.5 nN; tip = height + 5 nm
    assert p.force_N[-1] == pytest.approx(0.5e-9)
    assert p.tip_position_m[-1] == pytest.approx(105e-9)


def test_a_calibration_value_in_another_unit_is_refused(tmp_path):
    """A deflection sensitivity or spring constant outside the range of AFMs
    (curve.PLAUSIBLE_CALIBRATION) was given in another unit: a header's 'sensitivity: 50'
    (50 nm/V meant: 50 m/V) and --invols 50 get one line naming where the value came from and
    how to give it; the same value with its unit converts (F = V x InvOLS x k). A --k of
    1e5 N/m is refused as it is given; a file's own calibration is not judged (vendor files:
    tests/test_curves_io.py)."""
    from afmfit.curves.curve import PLAUSIBLE_CALIBRATION

    body = "height (nm),deflection (mV)\n300,0\n200,0\n100,100\n"
    bare = write(tmp_path, "# spring constant: 0.1 N/m\n# sensitivity: 50\n" + body)
    with pytest.raises(InputError) as err:
        load_curves(bare)
    msg = str(err.value)
    assert "50 m/V (c.csv line 2)" in msg and "'# sensitivity: 50 nm/V'" in msg
    assert "\n" not in msg
    with pytest.raises(InputError, match=r"50 m/V \(option --invols\).*--invols 50e-9"):
        load_curves(bare, invols=50)
    with_unit = write(tmp_path, "# spring constant: 0.1 N/m\n# sensitivity: 50 nm/V\n" + body,
                      "u.csv")
    for c in (load_curves(with_unit)[0], load_curves(bare, invols=50e-9)[0]):
        assert prepare(c, baseline=False).force_N[-1] == pytest.approx(0.1 * 50e-9 * 0.1)
    lo, hi = PLAUSIBLE_CALIBRATION[SPRING_CONSTANT][:2]
    for k in (lo / 10, hi * 10):
        with pytest.raises(InputError, match=r"^--k: the spring constant .* N/m is outside"):
            load_curves(with_unit, k=k)
    assert load_curves(with_unit, k=hi)[0].spring_constant == hi


def test_a_unit_after_an_underscore(tmp_path):
    """Column names as scripts write them, the unit after the last underscore: the same
    curve as with bracketed units; a last part that is not a unit leaves the column
    unknown (here: no force column)."""
    body = "300,0\n200,0\n100,100\n"
    (a,) = load_curves(write(tmp_path, "tip_position_nm,force_pN\n" + body))
    (b,) = load_curves(write(tmp_path, "tip position (nm),force (pN)\n" + body, "b.csv"))
    assert np.array_equal(a.approach.tip_position_m, b.approach.tip_position_m)
    assert np.array_equal(a.approach.force_N, b.approach.force_N)
    np.testing.assert_allclose(a.approach.force_N, [0, 0, 1e-10])
    (c,) = load_curves(write(tmp_path, "height_m,deflection_V\n3e-6,0\n2e-6,0\n1e-6,0.1\n",
                             "c.csv"), k=0.1, invols=50e-9)
    assert prepare(c, baseline=False).force_N[-1] == pytest.approx(0.1 * 50e-9 * 0.1)
    with pytest.raises(InputError, match="no force or deflection column"):
        load_curves(write(tmp_path, "height_nm,force_x\n" + body, "d.csv"))


def test_deflection_in_metres(tmp_path):
    text = "# k: 100 pN/nm\ntip position (nm),deflection (nm)\n300,0\n200,0\n100,2\n"
    (c,) = load_curves(write(tmp_path, text))
    assert c.spring_constant == pytest.approx(0.1)
    assert prepare(c, baseline=False).force_N[-1] == pytest.approx(0.2e-9)


def test_metadata_lines_and_overrides(tmp_path):
    text = (
        "# exported by some program\n"
        "# Spring_Constant: 30 mN/m\n"
        "# InvOLS: 40 nm/V\n"
        "# tip radius: 2.5 µm\n"
        "# poisson ratio: 0.5\n"
        "# operator: A. N. Other\n"
        "height (nm),force (nN)\n300,0\n200,0\n100,1\n"
    )
    path = write(tmp_path, text)
    (c,) = load_curves(path)
    assert c.spring_constant == pytest.approx(0.03)
    assert c.sensitivity == pytest.approx(40e-9)
    assert c.tip_radius == pytest.approx(2.5e-6)
    assert c.metadata["poisson_ratio"] == 0.5
    assert c.metadata["operator"] == "A. N. Other"
    assert c.provenance[SPRING_CONSTANT] == "c.csv line 2"
    (c2,) = load_curves(path, k=0.2, invols=1e-7, tip_radius=1e-5)
    assert (c2.spring_constant, c2.sensitivity, c2.metadata[TIP_RADIUS]) == (0.2, 1e-7, 1e-5)
    assert c2.provenance[SENSITIVITY] == "option --invols"


def test_units_option(tmp_path):
    path = write(tmp_path, "tip position,force\n3,0\n2,0\n1,1\n")
    with pytest.raises(InputError, match=r"no unit.*--units"):
        load_curves(path)
    (c,) = load_curves(path, units="tip_position=nm,force=pN")
    np.testing.assert_allclose(c.approach.force_N, [0, 0, 1e-12])
    (c,) = load_curves(path, units={"tip position": "um", "force": "nN"})
    np.testing.assert_allclose(c.approach.tip_position_m, [3e-6, 2e-6, 1e-6])
    with pytest.raises(InputError, match="unknown column"):
        load_curves(path, units="forse=nN")


@pytest.mark.parametrize(
    "text, match",
    [
        ("height (m),force (N)\n", "0 data row"),
        ("# k: 0.1\n", "no column header"),
        ("height (m) force (N)\n1 2\n", "one column"),
        ("height (m),pressure (Pa)\n1,2\n2,3\n", "no force or deflection column"),
        ("force (N),segment\n1,approach\n2,approach\n", "no position column"),
        ("height (kg),force (N)\n1,2\n", r"unit 'kg' of 'height' is not accepted"),
        ("height (m),force (N)\n1e-6,0\n2e-6\n", "line 3: 1 fields"),
        ("height (m),force (N)\n1e-6,0\n2e-6,abc\n", r"line 3, column 2 \(force\): 'abc'"),
        ("height (m),force (N)\n1e-6,0\n2e-6,nan\n", "not a finite number"),
        ("height (nm),force (N)\n1,0\n1,1\n", "constant"),
        ("height (m),force (N)\n1500,0\n1400,1e-9\n", "implausible"),
        ("# k: 0.1 N\nheight (m),force (N)\n1e-6,0\n0,1e-9\n", "cannot read the spring constant"),
        ("# k: -0.1\nheight (m),force (N)\n1e-6,0\n0,1e-9\n", "positive"),
        ("# k: 0.1\n# k: 0.2\nheight (m),force (N)\n1e-6,0\n0,1e-9\n", "given twice"),
        ("height (m),force (N),segment\n1e-6,0,up\n0,1e-9,down\n", "neither 'approach'"),
        ("height (m),height (nm),force (N)\n1,2,3\n", "both 'height'"),
        ("height (m),force (N)\n1e-6,0\n0,1e-9\n", "--k"),
    ],
)
def test_malformed_tables_give_one_line_errors(tmp_path, text, match):
    with pytest.raises(InputError, match=match) as err:
        load_curves(write(tmp_path, text))
    message = str(err.value)
    assert "\n" not in message and "c.csv" in message


def test_binary_and_non_utf8(tmp_path):
    (tmp_path / "b.csv").write_bytes(b"height (m),force (N)\n\xff\xfe,1\n")
    with pytest.raises(InputError, match="UTF-8"):
        load_curves(tmp_path / "b.csv")
    (tmp_path / "z.csv").write_bytes(b"height (m),force (N)\n\x00\x00\n")
    with pytest.raises(InputError, match="NUL"):
        load_curves(tmp_path / "z.csv")


# ------------------------------------------------------------------ property-based tests

_SETTINGS = settings(
    max_examples=120,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


def _load_or_input_error(path, **kwargs):
    try:
        return load_curves(path, **kwargs)
    except InputError as exc:
        message = str(exc)
        assert message and "\n" not in message
        return None


@_SETTINGS
@given(data=st.binary(max_size=400))
def test_random_bytes_never_crash(tmp_path, data):
    path = tmp_path / "r.csv"
    path.write_bytes(data)
    _load_or_input_error(path, k=0.1, invols=5e-8)


_cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**6), 10**6).map(str),
    st.sampled_from(["", " ", "approach", "retract", "0", "1", "nan", "-", "1e400", "1,5", "#"]),
    st.text(alphabet=string.printable + "µμ°", max_size=8),
)
_headers = st.lists(
    st.sampled_from(
        [
            "height (nm)",
            "force (nN)",
            "tip position [um]",
            "indentation (m)",
            "segment",
            "deflection (V)",
            "deflection (nm)",
            "time (s)",
            "force",
            "height (kg)",
            "foo",
            "",
        ]
    ),
    min_size=1,
    max_size=4,
)
_meta = st.lists(
    st.sampled_from(
        [
            "# spring constant: 0.1 N/m",
            "# k: abc",
            "# invols: 40 nm/V",
            "# tip radius: 5 um",
            "# comment",
            "# k:",
            "# sensitivity: -3",
            "#: 1",
        ]
    ),
    max_size=3,
)


@_SETTINGS
@given(
    meta=_meta,
    header=_headers,
    rows=st.lists(st.lists(_cells, min_size=1, max_size=5), max_size=8),
    sep=st.sampled_from([",", "\t", ";"]),
    k=st.sampled_from([None, 0.05]),
)
def test_malformed_tables_never_crash(tmp_path, meta, header, rows, sep, k):
    text = "\n".join(meta + [sep.join(header)] + [sep.join(r) for r in rows]) + "\n"
    path = tmp_path / "m.csv"
    path.write_text(text, encoding="utf-8")
    curves = _load_or_input_error(path, k=k)
    if curves is not None:
        (c,) = curves
        for seg in (c.approach, c.retract):
            if seg is not None:
                for name in seg.columns:
                    assert np.all(np.isfinite(getattr(seg, name)))


_LENGTH = {"m": 1.0, "um": 1e-6, "µm": 1e-6, "nm": 1e-9, "pm": 1e-12}
_FORCE = {"N": 1.0, "mN": 1e-3, "uN": 1e-6, "nN": 1e-9, "pN": 1e-12}


@_SETTINGS
@given(
    n=st.integers(2, 30),
    seed=st.integers(0, 2**16),
    lunit=st.sampled_from(sorted(_LENGTH)),
    funit=st.sampled_from(sorted(_FORCE)),
    sep=st.sampled_from([",", "\t", ";"]),
    brackets=st.sampled_from(["()", "[]"]),
    position=st.sampled_from(["height", "tip position", "indentation"]),
    with_segment=st.booleans(),
)
def test_valid_tables_load_exactly(
    tmp_path, n, seed, lunit, funit, sep, brackets, position, with_segment
):
    rng = np.random.default_rng(seed)
    # decreasing position (approach), values in the file's units
    pos = (np.sort(rng.uniform(0, 1e-5, n))[::-1] + 1e-8 * np.arange(n)[::-1]) / _LENGTH[lunit]
    force = rng.uniform(-1e-8, 1e-8, n) / _FORCE[funit]
    if position == "indentation":
        pos = pos[::-1]
    o, c = brackets
    header = [f"{position} {o}{lunit}{c}", f"force {o}{funit}{c}"]
    if with_segment:
        header.append("segment")
    lines = ["# spring constant: 0.1 N/m", sep.join(header)]
    for p_, f_ in zip(pos, force, strict=True):
        cells = [repr(float(p_)), repr(float(f_))] + (["approach"] if with_segment else [])
        lines.append(sep.join(cells))
    path = tmp_path / "v.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    (curve,) = load_curves(path)
    attr = {"height": "height_m", "tip position": "tip_position_m", "indentation": "indentation_m"}[
        position
    ]
    np.testing.assert_allclose(getattr(curve.approach, attr), pos * _LENGTH[lunit], rtol=1e-12)
    np.testing.assert_allclose(curve.approach.force_N, force * _FORCE[funit], rtol=1e-12)
    assert curve.retract is None
    assert curve.spring_constant == 0.1


# ------------------------------------------------------- whole-column and line-by-line readers


def _arrays(curve):
    return {
        (seg.name, name): getattr(seg, name)
        for seg in (curve.approach, curve.retract)
        if seg is not None
        for name in seg.columns
    }


def test_sample_files_are_read_column_by_column(monkeypatch):
    def line_by_line(*args, **kwargs):
        raise AssertionError("the line-by-line reader was used")

    monkeypatch.setattr(table_reader, "_read_rows_checked", line_by_line)
    for path in sorted(SAMPLES.glob("*.csv")):
        (curve,) = load_curves(path)
        assert len(curve.approach) == 400 and len(curve.retract) == 400


def test_blank_and_comment_rows_crlf_and_bom_give_the_same_curve(tmp_path):
    text = (SAMPLES / "pdms_sharp_tip.csv").read_text(encoding="utf-8")
    (ref,) = load_curves(SAMPLES / "pdms_sharp_tip.csv")
    lines = text.split("\n")
    lines.insert(20, "")
    lines.insert(30, "   ")
    lines.insert(40, "  # a comment, between rows")
    variants = {
        "gaps.csv": "\n".join(lines).encode(),
        "crlf.csv": text.replace("\n", "\r\n").encode(),
        "bom.csv": b"\xef\xbb\xbf" + text.encode(),
        "tab.tsv": text.replace(", ", "\t").encode(),
    }
    for name, data in variants.items():
        (tmp_path / name).write_bytes(data)
        (curve,) = load_curves(tmp_path / name)
        got, want = _arrays(curve), _arrays(ref)
        assert got.keys() == want.keys()
        for key in want:
            assert got[key].tobytes() == want[key].tobytes(), (name, key)


_ROW_HEADERS = [
    "height (nm),force (nN),segment",
    "foo,tip position [um],force (pN)",
    "indentation (m),force (N),time (ms)",
    "z (pm),defl (V),segment,bar",
]
_GOOD = {
    None: st.text(alphabet=string.ascii_letters + string.digits + " .", max_size=5),
    "segment": st.sampled_from(["approach", "retract", " Approach", "RETRACT ", "0", "1", "1.0"]),
}
_ODD_CELLS = st.sampled_from(
    ["", " ", "nan", "inf", "-inf", "1e400", "1,5", "#", "# 2", "1_0", "\x1c2", " 3 ", "x", "up",
     "0x10", "+.5", "5.", "١٢", "µ", "1e-400", "2\r"]
)


@_SETTINGS
@given(
    header=st.sampled_from(_ROW_HEADERS),
    data=st.data(),
    sep=st.sampled_from([",", "\t", ";"]),
    newline=st.sampled_from(["\n", "\r\n"]),
)
def test_column_reader_agrees_with_line_by_line(header, data, sep, newline):
    """Whole-column reading gives the line-by-line reader's arrays bitwise, or defers to it."""
    path = Path("t.csv")
    columns = table_reader._parse_header(header.split(","), path, 1, {})
    number = st.floats(-2e3, 2e3, allow_nan=False).map(repr)
    rows = data.draw(
        st.lists(
            st.tuples(*(_GOOD.get(canon, number) for canon, _, _ in columns)).map(list),
            max_size=12,
        )
    )
    spoiled = False
    for _ in range(data.draw(st.integers(0, 2))):  # spoil a few cells or rows
        if rows:
            spoiled = True
            row = rows[data.draw(st.integers(0, len(rows) - 1))]
            action = data.draw(st.sampled_from(["cell", "append", "pop"]))
            if action == "cell":
                row[data.draw(st.integers(0, len(row) - 1))] = data.draw(_ODD_CELLS)
            elif action == "append":
                row.append(data.draw(_ODD_CELLS))
            elif len(row) > 1:
                row.pop()
    lines = [sep.join(r) for r in rows]
    clean = not spoiled and all(line.strip() for line in lines)
    for extra in data.draw(st.lists(st.sampled_from(["", "  ", "# note", " # a, b", "\r"]))):
        lines.insert(data.draw(st.integers(0, len(lines))), extra)
    body = newline.join(lines) + data.draw(st.sampled_from(["", newline, newline * 2]))

    fast = table_reader._read_rows_fast(body, sep, columns)
    try:
        slow = table_reader._read_rows_checked(body, path, 1, sep, columns)
    except InputError:
        assert fast is None
        return
    if fast is None:  # deferred to the line-by-line reader: never for plain valid rows
        assert not (clean and rows)
        return
    assert fast.keys() == slow.keys()
    for key, value in slow.items():
        assert fast[key].dtype == value.dtype and fast[key].tobytes() == value.tobytes()


def _doc_table(start: str) -> dict[str, set[str]]:
    """{name: aliases} of a table in docs/file-formats.md (between its start/end markers)."""
    text = (Path(__file__).parent.parent / "docs" / "file-formats.md").read_text("utf-8")
    body = text.split(f"<!-- {start}: start -->")[1].split(f"<!-- {start}: end -->")[0]
    out = {}
    for line in body.strip().splitlines()[2:]:  # after the header and the rule
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        name = cells[0].strip("`")
        out[name] = {a.strip().strip("`").replace("_", " ")
                     for a in cells[1].split(",") if a.strip()} | {name}
    return out


def test_the_documented_columns_and_keys_are_what_the_reader_accepts():
    assert _doc_table("columns") == {c: set(a) for c, a in table_reader.COLUMN_ALIASES.items()}
    assert _doc_table("metadata") == {
        k: set(a) for k, (_, _, a) in table_reader.METADATA_KEYS.items()}


def test_a_table_without_a_position_column_points_to_the_layouts(tmp_path):
    path = write(tmp_path, "force (N),foo (m)\n0,0\n1e-10,1\n")
    with pytest.raises(InputError, match="layouts: see docs/file-formats.md") as exc:
        load_curves(path)
    assert (Path(__file__).parent.parent / "docs" / "file-formats.md").is_file()
    assert "Traceback" not in str(exc.value)
