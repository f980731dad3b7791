"""The fast JPK reader (afmfit.curves.jpk) reads what afmformats reads, or declines.

Reference: ``afmformats.load_data`` on every JPK file in tests/data (afmformats 0.18.7's own
public JPK test files among them, MIT) and on any more in $AFMFORMATS_TEST_DATA, if set.
Arrays must be bitwise identical (the reader applies afmformats' floating-point operations in
afmformats' order), metadata identical in value and type; files afmformats cannot read
without options, and crafted files with anything the reader does not understand, must give
None (the caller then falls back to afmformats), never different data.
"""

from __future__ import annotations

import functools
import io
import logging
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afmfit.curves import jpk
from afmfit.curves import vendor as curves_io

DATA = Path(__file__).parent / "data"
# more JPK files to check against (e.g. an unpacked afmformats sdist's tests/data), if given
SDIST = Path(os.environ.get("AFMFORMATS_TEST_DATA", str(DATA)))
SPOT = DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
MAP = DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"


def _jpk_files() -> list[Path]:
    files = sorted(DATA.glob("*.jpk-*"))
    names = {p.name for p in files}
    if SDIST.is_dir():
        files += sorted(p for p in SDIST.glob("*.jpk-*") if p.name not in names)
    return files


FILES = _jpk_files()


def _id(path: Path) -> str:
    return ("data/" if path.parent == DATA else "sdist/") + path.name


@functools.cache
def _reference(path: Path):
    """afmformats' datasets for `path` (columns decoded), or the exception it raises."""
    import afmformats

    logger = logging.getLogger("afmformats")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        datasets = afmformats.load_data(path)
        for d in datasets:  # afmformats decodes lazily: decode now, so failures show here
            for column in d.columns:
                d[column]
        return datasets
    except BaseException as exc:  # afmformats errors derive from BaseException
        if isinstance(exc, (KeyboardInterrupt, SystemExit)):
            raise
        return exc
    finally:
        logger.setLevel(level)


def _assert_same(mine: list[dict], ref, other_path: bool = False) -> None:
    assert len(mine) == len(ref)
    for curve, d in zip(mine, ref, strict=True):
        md = curve["metadata"]
        ref_md = dict(d.metadata)
        z_range = ref_md.pop("z range")  # lazy in afmformats (np.ptp of the piezo height)
        assert set(md) == set(ref_md)
        for key, value in ref_md.items():
            assert type(md[key]) is type(value), key
            if key == "path" and other_path:
                continue
            assert md[key] == value, key
        for key in ("spring constant", "sensitivity", "position x", "position y", "enum",
                    "curve id", "imaging mode", "point count"):
            assert md[key] == ref_md[key]
        for key in ("grid index x", "grid index y", "grid shape x", "grid shape y"):
            assert md.get(key) == ref_md.get(key)
        assert list(curve["data"]) == list(d.columns)
        for column in d.columns:
            a, b = curve["data"][column], d[column]
            assert a.dtype == b.dtype, column
            assert a.tobytes() == b.tobytes(), column  # bitwise
        seg = curve["data"]["segment"]
        for s in range(md["segment count"] + 1):
            assert np.array_equal(np.flatnonzero(seg == s), np.flatnonzero(d["segment"] == s))
        assert np.ptp(curve["data"]["height (piezo)"]) == z_range()


def test_test_files_present():
    assert any(p.parent == DATA for p in FILES)
    assert {".jpk-force", ".jpk-force-map"} <= {p.suffix for p in FILES}


@pytest.mark.parametrize("path", FILES, ids=_id)
def test_reads_what_afmformats_reads(path):
    ref = _reference(path)
    mine = jpk.read_jpk(path)
    if isinstance(ref, BaseException):
        # afmformats needs options for these (spring constant or sensitivity not recorded):
        # the fast reader declines, so the caller takes afmformats' path and its message
        from afmformats.errors import MissingMetaDataError

        assert isinstance(ref, MissingMetaDataError), repr(ref)
        assert mine is None
        with pytest.raises(jpk.JPKNotUnderstood, match="does not record"):
            jpk.read_jpk_strict(path)
        return
    assert mine is not None, jpk.read_jpk_strict(path)
    _assert_same(mine, ref)
    # streaming gives the same curves
    _assert_same(list(jpk.iter_jpk(path)), ref)


@pytest.mark.parametrize("path", FILES, ids=_id)
def test_routing_builds_the_same_curves(path):
    """jpk_datasets + io._curve_from_afm (the merge's route) == afmformats + _curve_from_afm."""
    ref = _reference(path)
    fast = jpk.jpk_datasets(path)
    if isinstance(ref, BaseException) or ref[0].metadata["imaging mode"] != "force-distance":
        assert fast is None  # non-FD or uncalibrated files stay on afmformats' path
        return
    assert fast is not None
    n = len(ref)
    assert len(fast) == n
    for ov in ({}, {curves_io.SPRING_CONSTANT: 0.05}):  # a --k override rescales the force
        for i in range(n):
            a = curves_io._curve_from_afm(path, i, fast[i], ov, set(), n)
            b = curves_io._curve_from_afm(path, i, ref[i], ov, set(), n)
            assert a.metadata == b.metadata
            assert a.provenance == b.provenance and a.format == b.format
            for sa, sb in ((a.approach, b.approach), (a.retract, b.retract)):
                for field in ("height_m", "tip_position_m", "force_N", "time_s"):
                    xa, xb = getattr(sa, field), getattr(sb, field)
                    assert (xa is None) == (xb is None)
                    if xa is not None:
                        assert xa.tobytes() == xb.tobytes()


def test_modality_reported():
    """Non force-distance files: the reader gives afmformats' modality, routing declines."""
    seen = {}
    for path in FILES:
        curves = jpk.read_jpk(path)
        if curves:
            seen[path.name.split("_")[0]] = curves[0]["metadata"]["imaging mode"]
    assert seen.get("fmt-jpk-fd") == "force-distance"
    if "fmt-jpk-cc" in seen:
        assert seen["fmt-jpk-cc"] == "creep-compliance"
    if "fmt-jpk-sr" in seen:
        assert seen["fmt-jpk-sr"] == "stress-relaxation"


# ------------------------------------------------------------------------ properties parser


def test_parser_matches_jprops_on_every_header():
    jprops = pytest.importorskip("jprops")
    n = 0
    for path in FILES:
        with zipfile.ZipFile(path) as zf:
            for name in zf.namelist():
                if name.endswith(".properties"):
                    raw = zf.read(name)
                    assert jpk.parse_properties(raw) == jprops.load_properties(io.BytesIO(raw))
                    n += 1
    assert n >= 3 * len(FILES)


SYNTAX = (
    "# comment = not a key\n"
    "! another comment\n"
    "a=1\n"
    "b = 2\n"
    "c:3\n"
    "d 4\n"
    "e\t:\t5\n"
    "   f=6   \n"
    "g=\n"
    "h\n"
    "\n"
    "   \n"
    "stamp=2016-03-31 17\\:51\\:14.543 +0200\n"
    "key\\=with\\:seps\\ sp=v\n"
    "path=C\\:\\\\dir\\\\file\n"
    "uni=\\u00e9t\\u00C9\n"
    "cont=one \\\n    two \\\n three\n"
    "even=ends in a backslash\\\\\n"
    "tab=a\\tb\n"
    "dup=first\n"
    "dup=second\n"
    "  indented = yes\n"
    "x=#not a comment\n"
)
# Java's java.util.Properties.load reading of SYNTAX
SYNTAX_JAVA = {
    "a": "1", "b": "2", "c": "3", "d": "4", "e": "5", "f": "6   ", "g": "", "h": "",
    "stamp": "2016-03-31 17:51:14.543 +0200", "key=with:seps sp": "v",
    "path": "C:\\dir\\file", "uni": "\u00e9t\u00c9", "cont": "one two three",
    "even": "ends in a backslash\\", "tab": "a\tb", "dup": "second", "indented": "yes",
    "x": "#not a comment",
}


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_parser_syntax(newline):
    raw = SYNTAX.replace("\n", newline).encode("latin-1")
    assert jpk.parse_properties(raw) == SYNTAX_JAVA
    jprops = pytest.importorskip("jprops")
    assert jprops.load_properties(io.BytesIO(raw)) == SYNTAX_JAVA


# any text but the whitespace on which Java and Python's str.strip disagree (declined, below)
_TEXT = st.text(st.characters(blacklist_characters="\x0b\x1c\x1d\x1e\x1f\x85\xa0",
                              blacklist_categories=("Cs",), max_codepoint=0xFFFF),
                max_size=12)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(_TEXT.filter(lambda k: not k.endswith("\\")), _TEXT, max_size=6))
def test_parser_round_trip(props):
    """What a properties writer escapes (jprops.store_properties: '\\:', '\\=', '\\ ',
    '\\\\', '\\t', '\\uXXXX', ...) reads back as written. (A key ending in a backslash is
    declined: jprops itself misreads it, see DIVERGENT.)"""
    jprops = pytest.importorskip("jprops")
    buf = io.BytesIO()
    jprops.store_properties(buf, props, comment="a comment\nover two lines")
    assert jpk.parse_properties(buf.getvalue()) == props


# constructs where jprops (afmformats' parser) and Java disagree: the reader declines
DIVERGENT = [
    ("#comment \\\nnext=1\n", lambda p: "next" not in p),  # jprops continues the comment
    ("a=b\\\n\nc=d\n", lambda p: p.get("a") == "bc=d"),  # jprops skips the blank line
    ("a=b\\", lambda p: "a" not in p),  # continuation at the end of the file
    ("a\\\\=b\n", lambda p: "a\\" not in p),  # escaped backslash ending a key
    ("a\\\\ b\n", lambda p: "a\\" not in p),
    ("a=\\u0074\n", lambda p: p["a"] == "\t"),  # \u0074 is 't', jprops makes it a tab
    ("a=\\u00g1\n", lambda p: p["a"] == "u00g1"),  # malformed: Java throws
    ("a=\xa0b\n", lambda p: p["a"] == "b"),  # str.lstrip strips NBSP, Java does not
]


@pytest.mark.parametrize("text, jprops_differs", DIVERGENT, ids=range(len(DIVERGENT)))
def test_parser_declines_where_java_and_jprops_disagree(text, jprops_differs):
    raw = text.encode("latin-1")
    with pytest.raises(jpk.JPKNotUnderstood):
        jpk.parse_properties(raw)
    jprops = pytest.importorskip("jprops")
    assert jprops_differs(jprops.load_properties(io.BytesIO(raw)))


# --------------------------------------------------------------------- crafted archives


def _rewrite(src: Path, dst: Path, edits: dict) -> Path:
    """Copy the zip `src` to `dst`; edits: member → None (drop) or bytes → bytes."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename in edits:
                if edits[info.filename] is None:
                    continue
                data = edits[info.filename](data)
            zout.writestr(info, data)
    return dst


def _sub(old: str, new: str):
    def edit(data: bytes) -> bytes:
        assert old.encode() in data
        return data.replace(old.encode(), new.encode())

    return edit


SEG0 = "segments/0/segment-header.properties"
VDEF = "channel.vDeflection"
DECLINED = {
    "unknown encoder": (SEG0, f"{VDEF}.data.encoder.type=signedshort",
                        f"{VDEF}.data.encoder.type=float", True),
    "float data": (SEG0, f"{VDEF}.data.type=short", f"{VDEF}.data.type=float", False),
    "non-linear scaling": (SEG0, "calibrated.scaling.style=offsetmultiplier",
                           "calibrated.scaling.style=polynomial", False),
    "conversion cycle": (SEG0, "distance.base-calibration-slot=volts",
                         "distance.base-calibration-slot=force", None),  # afmformats hangs
    "other data file": (SEG0, f"{VDEF}.data.file.name=channels/vDeflection.dat",
                        f"{VDEF}.data.file.name=channels/other.dat", False),
    "unit": (SEG0, "force.scaling.unit.unit=N", "force.scaling.unit.unit=lbf", True),
    "feedback mode": (SEG0, "feedback-mode.name=contact", "feedback-mode.name=tapping", True),
    "no time stamp": (SEG0, "force-segment-header.time-stamp=", "force-segment-header.stamp=",
                      True),
    "odd header": (SEG0, "force-segment-header.type=", "#x \\\nforce-segment-header.type=",
                   False),
}


@pytest.mark.parametrize("case", list(DECLINED))
def test_declines_what_it_does_not_understand(case, tmp_path):
    member, old, new, afm_raises = DECLINED[case]
    path = _rewrite(SPOT, tmp_path / "x.jpk-force", {member: _sub(old, new)})
    assert jpk.read_jpk(path) is None
    assert jpk.jpk_datasets(path) is None
    if afm_raises:  # afmformats fails on it too; a None here is not lost data
        assert isinstance(_reference(path), BaseException)


def test_declines_missing_or_short_channel(tmp_path):
    missing = _rewrite(SPOT, tmp_path / "a.jpk-force",
                       {"segments/1/channels/strainGaugeHeight.dat": None})
    short = _rewrite(SPOT, tmp_path / "b.jpk-force",
                     {"segments/0/channels/vDeflection.dat": lambda d: d[:-2]})
    for path in (missing, short):
        with pytest.raises(jpk.JPKNotUnderstood):
            jpk.read_jpk_strict(path)
    (tmp_path / "c.jpk-force").write_bytes(b"not a zip archive")
    assert jpk.read_jpk(tmp_path / "c.jpk-force") is None
    assert jpk.read_jpk(tmp_path / "absent.jpk-force") is None
    assert jpk.jpk_datasets(DATA / "fmt-igor-fd_U3_3_p10004.ibw") is None


def test_escapes_and_continuations_in_a_real_header(tmp_path):
    """The calibration written with a continuation, ':' separators and comments reads the same."""
    k_line = f"{VDEF}.conversion-set.conversion.force.scaling.multiplier=0.043493666407368466"
    s_line = f"{VDEF}.conversion-set.conversion.distance.scaling.multiplier=7.000143623002982E-8"
    edit0 = _sub(k_line, "! a comment\n" + k_line.replace("=0.0434936", " = 0.0434936\\\n    "))
    edit1 = _sub(s_line, "# another\n" + s_line.replace("=", ": "))
    path = _rewrite(SPOT, tmp_path / "x.jpk-force", {SEG0: edit0,
                                                      "segments/1/segment-header.properties":
                                                      edit1})
    mine = jpk.read_jpk(path)
    _assert_same(mine, _reference(path))
    original = jpk.read_jpk(SPOT)[0]
    assert mine[0]["metadata"]["spring constant"] == 0.043493666407368466
    assert mine[0]["data"]["force"].tobytes() == original["data"]["force"].tobytes()


@pytest.mark.parametrize("encoder, data_type, dtype",
                         [("signedinteger", "integer", ">i4"), ("signedlong", "long", ">i8")])
def test_wider_encoders_give_the_same_force(encoder, data_type, dtype, tmp_path):
    """vDeflection re-encoded in 32/64-bit integers (same counts): the same force, bitwise."""
    dat = "segments/0/channels/vDeflection.dat"
    header = _sub(f"{VDEF}.data.type=short\n{VDEF}.data.encoder.type=signedshort",
                  f"{VDEF}.data.type={data_type}\n{VDEF}.data.encoder.type={encoder}")
    path = _rewrite(SPOT, tmp_path / "x.jpk-force", {
        SEG0: header,
        dat: lambda d: np.frombuffer(d, ">i2").astype(dtype).tobytes(),
    })
    mine = jpk.read_jpk(path)
    _assert_same(mine, _reference(path))
    original = jpk.read_jpk(SPOT)[0]
    assert mine[0]["data"]["force"].tobytes() == original["data"]["force"].tobytes()


def test_map_streams_curve_by_curve(tmp_path):
    """A map whose last curve is broken: the stream gives the first curves, read_jpk None."""
    last = "index/3/segments/1/channels/vDeflection.dat"
    path = _rewrite(MAP, tmp_path / "m.jpk-force-map", {last: lambda d: d[:-2]})
    stream = jpk.iter_jpk(path)
    first = [next(stream) for _ in range(3)]
    with pytest.raises(jpk.JPKNotUnderstood, match="bytes for"):
        next(stream)
    assert [c["metadata"]["enum"] for c in first] == [0, 1, 2]
    _assert_same(first, _reference(MAP)[:3], other_path=True)
    assert jpk.read_jpk(path) is None
