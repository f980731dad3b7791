"""Fast reader for JPK force files: ``.jpk-force``, ``.jpk-force-map``, ``.jpk-qi-data``,
``.jpk-qi-series``.

A JPK file is a zip archive of Java properties headers and big-endian integer channel data.
This module opens the archive once, parses the headers with a line-oriented properties parser
and decodes the channels with :func:`numpy.frombuffer` and the header's conversion chain
(raw → volts through the encoder's offset and multiplier, then each conversion step of the
channel's conversion set down to the slot afmformats uses: "force" for vDeflection, "nominal"
for the measured height, "calibrated" for the piezo height).

afmformats is the reference and the fallback: the curves, arrays and metadata returned here are
the ones ``afmformats.load_data`` gives for the same file (tests/test_jpk_reader.py proves it on
every JPK test file), and anything this reader does not fully understand (an encoder or data
type it does not know, a missing channel or calibration, a header construct on which Java and
afmformats' properties parser disagree, a non-linear scaling, a .dat file whose length does not
match the header's point count, ...) makes it decline: :func:`read_jpk` returns None and the
caller reads the file through afmformats. It never guesses.

Metadata keys and values mirror afmformats' JPK recipe (afmformats 0.18), except the lazily
computed "z range", which afmformats' loader does not evaluate either.
"""

from __future__ import annotations

import logging
import math
import re
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "JPK_SUFFIXES",
    "JPKDataset",
    "JPKNotUnderstood",
    "iter_jpk",
    "jpk_datasets",
    "parse_properties",
    "read_jpk",
    "read_jpk_strict",
]

#: suffix → afmformats' "format" metadata for that suffix (its recipe's maker and description)
JPK_SUFFIXES = {
    ".jpk-force": "JPK Instruments (binary FD data)",
    ".jpk-force-map": "JPK Instruments (binary QMap data)",
    ".jpk-qi-data": "JPK Instruments (binary QMap data)",
    ".jpk-qi-series": "JPK Instruments (binary QMap data)",
}

COLUMNS = ("force", "height (measured)", "height (piezo)", "segment", "time")

# afmformats column → JPK channel names (file stems), the conversion slot and its unit
_CHANNELS = {
    "force": (("vDeflection",), "force", "N"),
    "height (measured)": (
        ("strainGaugeHeight", "capacitiveSensorHeight", "measuredHeight"),
        "nominal",
        "m",
    ),
    "height (piezo)": (("height", "head-height"), "calibrated", "m"),
}

_ENCODERS = {
    "signedshort": np.dtype(">i2"),
    "unsignedshort": np.dtype(">u2"),
    "signedinteger": np.dtype(">i4"),
    "unsignedinteger": np.dtype(">u4"),
    "signedlong": np.dtype(">i8"),
}
# a channel's declared data type (segment header or lcd-info) → the encoders it admits
_DATA_TYPES = {
    "short": ("signedshort", "unsignedshort"),
    "short-data": ("signedshort", "unsignedshort"),
    "integer": ("signedinteger", "unsignedinteger"),
    "integer-data": ("signedinteger", "unsignedinteger"),
    "long": ("signedlong",),
    "long-data": ("signedlong",),
}
logger = logging.getLogger(__name__)
_MAX_CONVERSIONS = 16  # a longer chain is a cycle in the header

_SERIES = (
    "force-scan-map",
    "force-scan-series",
    "quantitative-imaging-map",
    "quantitative-imaging-series",
)


def _series(suffix: str) -> list[str]:
    return [f"{s}.{suffix}" for s in _SERIES]


# afmformats' primary and secondary metadata recipes: key → properties tried in order
_PRIMARY = {
    "sensitivity": ["channel.vDeflection.conversion-set.conversion.distance.scaling.multiplier"],
    "spring constant": ["channel.vDeflection.conversion-set.conversion.force.scaling.multiplier"],
    "feedback mode": ["force-segment-header.settings.feedback-mode.name"],
    "duration": ["force-segment-header.duration"],
    "point count": ["force-segment-header.num-points"],
    "session id": ["force-segment-header.approach-id"],
    "grid center x": _series("position-pattern.grid.xcenter"),
    "grid center y": _series("position-pattern.grid.ycenter"),
    "grid shape x": _series("position-pattern.grid.ilength"),
    "grid shape y": _series("position-pattern.grid.jlength"),
    "grid size x": _series("position-pattern.grid.ulength"),
    "grid size y": _series("position-pattern.grid.vlength"),
    "instrument": _series("description.instrument"),
    "position x": _series("header.position.x"),
    "position y": _series("header.position.y"),
    "software version": _series("description.source-software"),
}
_SECONDARY = {
    "curve type": ["force-segment-header.settings.style"],
    "position index": _series("header.position-index"),
    "segment duration": ["force-segment-header.settings.segment-settings.duration"],
    "segment pause type": ["force-segment-header.settings.segment-settings.type"],
    "setpoint [V]": ["force-segment-header.settings.segment-settings.setpoint"],
    "time stamp": ["force-segment-header.time-stamp"],
    "z end": ["force-segment-header.settings.segment-settings.z-end"],
    "z start": ["force-segment-header.settings.segment-settings.z-start"],
}
_CURVE_TYPES = {"extend": "approach", "pause": "intermediate", "retract": "retract"}


class JPKNotUnderstood(Exception):
    """The file, or a channel in it, is beyond what this reader fully understands."""


# ------------------------------------------------------------------ Java properties parser

_WS = " \t\f"
# key (no escapes), then an explicit '=' or ':' (after optional blanks), or blanks, or the end
_KEY_VALUE = re.compile(r"([^=: \t\f]*)(?:[ \t\f]*[=:]|[ \t\f]+|$)[ \t\f]*")
# whitespace that Python's str.strip / re '\s' (hence afmformats' jprops) strips and Java does not
_UNUSUAL_WS = re.compile("[\x0b\x1c-\x1f\x85\xa0]")
_HEX4 = re.compile(r"[0-9a-fA-F]{4}")
_ESCAPES = {"t": "\t", "n": "\n", "f": "\f", "r": "\r"}


def _odd_backslashes(s: str) -> bool:
    return (len(s) - len(s.rstrip("\\"))) % 2 == 1


def _unescape(text: str) -> str:
    if "\\" not in text:
        return text
    out = []
    j, n = 0, len(text)
    while j < n:
        c = text[j]
        if c != "\\":
            out.append(c)
            j += 1
            continue
        d = text[j + 1] if j + 1 < n else ""
        if d == "u":
            code = text[j + 2 : j + 6]
            if not _HEX4.fullmatch(code):
                raise JPKNotUnderstood(f"malformed unicode escape '\\u{code}' in a header")
            ch = chr(int(code, 16))
            if ch in _ESCAPES:
                # jprops turns the decoded letter into a control character; Java does not
                raise JPKNotUnderstood(f"unicode escape '\\u{code}' in a header")
            out.append(ch)
            j += 6
        else:
            out.append(_ESCAPES.get(d, d))
            j += 2
    return "".join(out)


def _split_escaped(line: str) -> tuple[str, str]:
    """Key and value of a logical line that contains backslashes (Java rules)."""
    j, n = 0, len(line)
    while j < n:
        c = line[j]
        if c == "\\":
            j += 2
            continue
        if c in "=: \t\f":
            if j and line[j - 1] == "\\":
                # an escaped backslash ends the key here for Java; jprops reads on
                raise JPKNotUnderstood("a header key ends in an escaped backslash")
            break
        j += 1
    key = line[:j]
    if j >= n:
        return _unescape(key), ""
    if line[j] in "=:":
        value = line[j + 1 :].lstrip(_WS)
    else:
        value = line[j:].lstrip(_WS)
        if value[:1] in ("=", ":") and value:
            value = value[1:].lstrip(_WS)
    return _unescape(key), _unescape(value)


def parse_properties(raw: bytes | str) -> dict[str, str]:
    """Key → value of a Java properties file (ISO 8859-1 bytes, or text).

    Honours ``#``/``!`` comments, ``=``/``:``/whitespace separators, continuation lines (an
    odd number of trailing backslashes) and the escapes ``\\:``, ``\\=``, ``\\\\``, ``\\t``,
    ``\\n``, ``\\f``, ``\\r``, ``\\uXXXX``.

    Raises
    ------
    JPKNotUnderstood
        on the constructs where Java's rules and afmformats' parser (jprops) give different
        results: a comment ending in a continuation, a continuation into a blank line or the
        end of the file, an escaped backslash in a key, a malformed ``\\u`` escape, ``\\u``
        escapes of the letters t, n, f, r, and whitespace characters other than space, tab and
        form feed.
    """
    text = raw.decode("latin-1") if isinstance(raw, bytes) else raw
    if _UNUSUAL_WS.search(text):
        raise JPKNotUnderstood("unusual whitespace characters in a header")
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    lines = text.split("\n")
    props: dict[str, str] = {}
    match = _KEY_VALUE.match
    i, n = 0, len(lines)
    while i < n:
        s = lines[i].lstrip(_WS)
        i += 1
        if not s:
            continue
        if s[0] == "#" or s[0] == "!":
            if _odd_backslashes(s):
                raise JPKNotUnderstood("a header comment ends in a line continuation")
            continue
        if "\\" not in s:
            m = match(s)
            props[m.group(1)] = s[m.end() :]
            continue
        while _odd_backslashes(s):
            s = s[:-1]
            nxt = lines[i].lstrip(_WS) if i < n else ""
            i += 1
            if not nxt:
                raise JPKNotUnderstood("a header line continues into a blank line")
            s += nxt
        key, value = _split_escaped(s)
        props[key] = value
    return props


# ------------------------------------------------------------ afmformats' metadata parsing


def _fint(value: Any) -> int:
    if isinstance(value, str):
        low = value.lower()
        if low == "false":
            return 0
        if low == "true":
            return 1
    return int(float(value))


def _one_of(*allowed: str):
    def check(value: Any) -> str:
        if value not in allowed:
            raise JPKNotUnderstood(f"metadata value {value!r} is not one of {allowed}")
        return value

    return check


# afmformats' metadata keys and how its MetaData parses each value
_FLOATS = (
    "sensitivity, spring constant, duration, setpoint, z range, grid center x, grid center y, "
    "grid size x, grid size y, position x, position y, duration approach, duration retract, "
    "duration intermediate, rate approach, rate retract, speed approach, speed retract"
)
_INTS = "enum, point count, segment count, grid index x, grid index y, grid shape x, grid shape y"
_STRS = "instrument, software, software version, curve id, date, format, session id, time"
_PARSE: dict[str, Any] = {
    "feedback mode": _one_of("contact", "force-modulation"),
    "imaging mode": _one_of("creep-compliance", "force-distance", "stress-relaxation"),
    "path": Path,
    **{k: float for k in _FLOATS.split(", ")},
    **{k: _fint for k in _INTS.split(", ")},
    **{k: str for k in _STRS.split(", ")},
}


def _parse_time(value: str) -> str:
    """afmformats' "HH:MM:SS.S" normalisation (including its stripping of trailing zeros)."""
    value = value.replace("\\", "")
    if value.count(" "):
        value, ampm = value.split()
        if ampm == "PM":
            hms = value.split(":")
            hms[0] = str(int(hms[0]) + 12)
            value = ":".join(hms)
    hh, mm, ss = value.split(":")
    if ss.count("."):
        ss0, ss1 = ss.split(".")
        ss1 = ("." + ss1).rstrip(".0")
    else:
        ss0, ss1 = ss, ""
    return f"{int(hh):02d}:{int(mm):02d}:{int(ss0):02d}{ss1}"


def _grid_index(pos: float, size: float, center: float, n: int) -> int:
    x, dx = np.linspace(center - size / 2, center + size / 2, n, endpoint=False, retstep=True)
    x += dx / 2
    return int(np.nanargmin(np.abs(x - pos)))


# metadata from which afmformats derives "grid index x/y" (the curve's place in a map)
_GRID_NEED = {
    ax: (f"grid center {ax}", f"grid shape {ax}", f"grid size {ax}", f"position {ax}")
    for ax in "xy"
}
_GRID_TRIGGER = frozenset(k for need in _GRID_NEED.values() for k in need)


def _set(md: dict, key: str, value: Any) -> None:
    """Store `value` as afmformats' MetaData does: parsed, NaN dropped, grid index derived."""
    if key == "time":
        value = _parse_time(value)
    elif key == "imaging mode" and "segment count" not in md:
        _set(md, "segment count", 2 if value == "force-distance" else 3)
    if isinstance(value, float) and math.isnan(value):
        return
    md[key] = _PARSE[key](value)
    if key not in _GRID_TRIGGER:
        return
    for ax, need in _GRID_NEED.items():
        if f"grid index {ax}" not in md and all(k in md for k in need):
            md[f"grid index {ax}"] = _grid_index(
                md[f"position {ax}"], md[f"grid size {ax}"], md[f"grid center {ax}"],
                md[f"grid shape {ax}"],
            )


_MISSING = object()


def _lookup(prop: dict[str, str], key: str) -> Any:
    """A property as afmformats sees it: a float when it parses as one, NaN as absent."""
    value = prop.get(key, _MISSING)
    if value is _MISSING:
        return _MISSING
    try:
        number = float(value)
    except ValueError:
        return value
    return _MISSING if math.isnan(number) else number


def _first(prop: dict[str, str], keys: list[str]) -> Any:
    for key in keys:
        value = _lookup(prop, key)
        if value is not _MISSING:
            return value
    return _MISSING


def _number(value: Any, what: str) -> float:
    if value is _MISSING or isinstance(value, str):
        raise JPKNotUnderstood(f"{what} is missing or not a number")
    return value


# ------------------------------------------------------------------------------ the reader


def _sort_key(name: str, digits: int) -> str:
    # afmformats' archive order: numeric path components zero-padded
    if "/" not in name:
        return name
    return "/".join(f"{int(p):0{digits}d}" if p.isnumeric() else p for p in name.split("/"))


class _JPKArchive:
    """One open JPK archive: its layout, shared headers and per-curve reading."""

    def __init__(self, path: Path):
        self.path = path
        self.format = JPK_SUFFIXES[path.suffix]
        self.zip = zipfile.ZipFile(path)
        try:
            self._layout()
        except BaseException:
            self.zip.close()
            raise

    def _layout(self) -> None:
        names = self.zip.namelist()
        if not names:
            raise JPKNotUnderstood("empty archive")
        digits = int(np.ceil(np.log10(len(names)))) + 1
        self.names = sorted(names, key=lambda n: _sort_key(n, digits))
        self.name_set = set(names)
        if "segments/" in self.name_set:
            self.indexed = False
            self.enums = [0]
        elif "index/" in self.name_set:
            self.indexed = True
            self.enums = []
            for name in self.names:
                parts = name.split("/")
                if name.startswith("index/") and len(parts) == 3 and parts[2] == "":
                    if not parts[1].isdecimal() or not parts[1].isascii():
                        raise JPKNotUnderstood(f"curve folder {name!r}")
                    self.enums.append(int(parts[1]))
        else:
            raise JPKNotUnderstood("neither 'segments/' nor 'index/' in the archive")
        if not self.enums:
            raise JPKNotUnderstood("no curves in the archive")
        # archive members by segment folder, in archive order; afmformats picks a segment's
        # channel files by substring, so reject any layout where that could differ
        self.seg_files: dict[str, list[str]] = {}
        pattern = r"index/[0-9]+/segments/" if self.indexed else r"segments/"
        seg_re = re.compile(f"({pattern}[0-9]+/)(.*)|{pattern}", re.DOTALL)
        for name in self.names:
            if "segments/" not in name:
                continue
            m = seg_re.fullmatch(name)
            if m is None or (m.group(1) and "segments/" in m.group(2)):
                raise JPKNotUnderstood(f"unexpected archive member {name!r}")
            if m.group(1):
                self.seg_files.setdefault(m.group(1), []).append(m.group(2))
        self.general = self._props("header.properties")
        self.shared = (
            self._props("shared-data/header.properties")
            if "shared-data/header.properties" in self.name_set
            else {}
        )
        self._shared_groups: dict[str, list[tuple[str, str]]] = {}
        self._shared_sorted = sorted(self.shared)
        self._cache: dict[tuple[int, int], dict[str, str]] = {}
        self.n_segments = len(self._segments(self.enums[0]))
        self.mode = self._imaging_mode()

    def close(self) -> None:
        self.zip.close()

    def _props(self, name: str) -> dict[str, str]:
        try:
            raw = self.zip.read(name)
        except KeyError:
            raise JPKNotUnderstood(f"no {name} in the archive") from None
        return parse_properties(raw)

    def _base(self, enum: int) -> str:
        return f"index/{enum}/" if self.indexed else ""

    def _segments(self, enum: int) -> list[int]:
        base = self._base(enum)
        segs = []
        while f"{base}segments/{len(segs)}/" in self.name_set:
            segs.append(len(segs))
        return segs

    def _shared_group(self, start: str) -> list[tuple[str, str]]:
        group = self._shared_groups.get(start)
        if group is None:
            group = [
                (".".join(k.split(".")[2:]), self.shared[k])
                for k in self._shared_sorted
                if k.startswith(start)
            ]
            self._shared_groups[start] = group
        return group

    def segment_props(self, enum: int, seg: int, index_props: dict) -> dict[str, str]:
        """The segment's properties merged as afmformats merges them."""
        cached = self._cache.pop((enum, seg), None)
        if cached is not None:
            return cached
        prop = dict(index_props)
        prop.update(self._props(f"{self._base(enum)}segments/{seg}/segment-header.properties"))
        # lcd-info / force-segment-header-info references into shared-data, in sorted order
        for key in sorted(k for k in prop if ".*" in k):
            mediator = ".".join(key.split(".")[-2:-1])
            head = key.rsplit(".", 2)[0]
            for var, value in self._shared_group(f"{mediator}.{prop[key]}."):
                prop[f"{head}.{var}"] = value
        prop.update(self.general)
        return prop

    def _index_props(self, enum: int) -> dict[str, str]:
        return self._props(self._base(enum) + "header.properties") if self.indexed else (
            self.general
        )

    def _imaging_mode(self) -> str:
        n = self.n_segments
        if n == 2:
            return "force-distance"
        want = {3: (1, "constant-force-pause", "creep-compliance"),
                4: (2, "constant-height-pause", "stress-relaxation")}
        if n not in want:
            raise JPKNotUnderstood(f"{n} segments in a curve")
        seg, pause, mode = want[n]
        enum = self.enums[0]
        prop = self.segment_props(enum, seg, self._index_props(enum))
        self._cache[(enum, seg)] = prop
        if _first(prop, _SECONDARY["curve type"]) != "pause":
            raise JPKNotUnderstood(f"segment {seg} of a {n}-segment curve is not a pause")
        if _first(prop, _SECONDARY["segment pause type"]) != pause:
            raise JPKNotUnderstood(f"pause type of a {n}-segment curve")
        return mode

    def _segment_metadata(self, prop: dict, enum: int) -> dict[str, Any]:
        md: dict[str, Any] = {}
        for key, variants in _PRIMARY.items():
            value = _first(prop, variants)
            if value is not _MISSING:
                _set(md, key, value)
        missing = [k for k in ("spring constant", "sensitivity") if k not in md]
        if missing:
            raise JPKNotUnderstood(f"the file does not record the {' and '.join(missing)}")
        _set(md, "software", "JPK")
        _set(md, "enum", enum)
        _set(md, "path", self.path)
        sec = {key: _first(prop, variants) for key, variants in _SECONDARY.items()}
        seg = _CURVE_TYPES.get(sec["curve type"]) if isinstance(sec["curve type"], str) else None
        if seg is None:
            raise JPKNotUnderstood(f"segment style {sec['curve type']!r}")
        duration = _number(sec["segment duration"], "segment duration")
        if seg != "intermediate":
            if duration == 0:
                raise JPKNotUnderstood("zero segment duration")
            z0 = _number(sec["z start"], "z start")
            z1 = _number(sec["z end"], "z end")
            _set(md, f"rate {seg}", md["point count"] / duration)
            _set(md, f"speed {seg}", abs(z0 - z1) / duration)
        _set(md, f"duration {seg}", duration)
        _set(md, "imaging mode", self.mode)
        if not md.get("session id"):
            raise JPKNotUnderstood("no approach id (session id)")
        _set(md, "curve id", f"{md['session id']}:{_number(sec['position index'], 'index'):g}")
        if sec["setpoint [V]"] is not _MISSING:
            sp = _number(sec["setpoint [V]"], "setpoint")
            _set(md, "setpoint", sp * md["spring constant"] * md["sensitivity"])
        if seg == "approach":
            stamp = sec["time stamp"]
            parts = stamp.split() if isinstance(stamp, str) else []
            if len(parts) != 3:
                raise JPKNotUnderstood(f"time stamp {stamp!r}")
            _set(md, "date", parts[0])
            _set(md, "time", parts[1])
        return md

    def _channel(self, prop: dict, folder: str, column: str, count: int) -> np.ndarray:
        stems, slot, unit = _CHANNELS[column]
        for rel in self.seg_files.get(folder, ()):
            name = rel.rsplit("/")[-1].rsplit(".")[0]
            if name in stems:
                break
        else:
            raise JPKNotUnderstood(f"no {column} channel ({'/'.join(stems)}) in {folder}")
        ch = f"channel.{name}"
        declared = prop.get(f"{ch}.data.file.name")
        if declared != rel:
            raise JPKNotUnderstood(f"{folder}{rel}: header names data file {declared!r}")
        enc = _first(prop, [f"{ch}.data.encoder.type", f"{ch}.encoder.type"])
        if enc not in _ENCODERS:
            raise JPKNotUnderstood(f"{folder}{rel}: encoder {enc!r}")
        for key in (f"{ch}.data.type", f"{ch}.type"):
            dtype = prop.get(key)
            if dtype is not None and enc not in _DATA_TYPES.get(dtype, ()):
                raise JPKNotUnderstood(f"{folder}{rel}: data type {dtype!r} with encoder {enc}")
        mult = _number(
            _first(prop, [f"{ch}.data.encoder.scaling.multiplier",
                          f"{ch}.encoder.scaling.multiplier"]), f"{rel} encoder multiplier")
        off = _number(
            _first(prop, [f"{ch}.data.encoder.scaling.offset", f"{ch}.encoder.scaling.offset"]),
            f"{rel} encoder offset")
        self._check_linear(prop, [f"{ch}.data.encoder.scaling", f"{ch}.encoder.scaling"], rel)
        conv = f"{ch}.conversion-set"
        base = prop.get(f"{conv}.conversions.base")
        if base is None:
            raise JPKNotUnderstood(f"{rel}: no base calibration slot")
        steps = []
        cur = slot
        while cur != base:
            if len(steps) >= _MAX_CONVERSIONS:
                raise JPKNotUnderstood(f"{rel}: conversion chain does not reach '{base}'")
            step = f"{conv}.conversion.{cur}"
            if prop.get(f"{step}.defined") == "false":
                raise JPKNotUnderstood(f"{rel}: conversion '{cur}' not defined")
            s_off = _number(_lookup(prop, f"{step}.scaling.offset"), f"{rel} {cur} offset")
            s_mult = _number(_lookup(prop, f"{step}.scaling.multiplier"), f"{rel} {cur} mult")
            self._check_linear(prop, [f"{step}.scaling"], rel)
            steps.append((s_mult, s_off))
            cur = prop.get(f"{step}.base-calibration-slot")
            if cur is None:
                raise JPKNotUnderstood(f"{rel}: conversion '{step}' has no base slot")
        if base == slot:
            got = _lookup(prop, f"{ch}.data.encoder.scaling.unit.unit")
        else:
            got = _first(prop, [f"{conv}.conversion.{slot}.scaling.unit",
                                f"{conv}.conversion.{slot}.scaling.unit.unit"])
        if got != unit:
            raise JPKNotUnderstood(f"{rel}: unit {got!r} for {column} (expected {unit})")
        raw = self.zip.read(folder + rel)
        itemsize = _ENCODERS[enc].itemsize
        if len(raw) != count * itemsize:
            raise JPKNotUnderstood(
                f"{folder}{rel}: {len(raw)} bytes for {count} points of {itemsize} bytes"
            )
        # the same operations, in the same order, as afmformats (bitwise the same result)
        data = np.frombuffer(raw, dtype=_ENCODERS[enc]) * mult + off
        for s_mult, s_off in reversed(steps):
            data *= s_mult
            data += s_off
        return data

    @staticmethod
    def _check_linear(prop: dict, prefixes: list[str], rel: str) -> None:
        for p in prefixes:
            kind = prop.get(f"{p}.type")
            style = prop.get(f"{p}.style")
            if kind not in (None, "linear") or style not in (None, "offsetmultiplier"):
                raise JPKNotUnderstood(f"{rel}: scaling {kind}/{style} at {p}")

    def curve(self, i: int) -> dict[str, Any]:
        """Curve `i` (archive order): {"metadata": dict, "data": {column: ndarray}}."""
        enum = self.enums[i]
        segs = self._segments(enum)
        if len(segs) != self.n_segments:
            raise JPKNotUnderstood(f"curve {enum}: {len(segs)} segments, curve 0 has "
                                   f"{self.n_segments}")
        index_props = self._index_props(enum)
        props = [self.segment_props(enum, s, index_props) for s in segs]
        seg_md = [self._segment_metadata(p, enum) for p in props]
        md: dict[str, Any] = {}
        for s in reversed(segs):  # afmformats' merge: reverse order, durations and counts summed
            part = dict(seg_md[s])
            if "duration" in md:
                _set(md, "duration", md["duration"] + part.pop("duration"))
            if "point count" in md:
                _set(md, "point count", md["point count"] + part.pop("point count"))
            for key, value in part.items():
                _set(md, key, value)
        _set(md, "format", self.format)
        base = self._base(enum)
        data: dict[str, np.ndarray] = {}
        for column in ("force", "height (measured)", "height (piezo)"):
            data[column] = np.concatenate([
                self._channel(p, f"{base}segments/{s}/", column, seg_md[s]["point count"])
                for s, p in zip(segs, props, strict=True)
            ])
        data["segment"] = np.concatenate(
            [np.full(seg_md[s]["point count"], s, dtype=np.uint8) for s in segs]
        )
        times = []
        start: float = 0
        for s in segs:
            dur = seg_md[s]["duration"]
            times.append(np.linspace(start, start + dur, seg_md[s]["point count"],
                                     endpoint=False))
            start += dur
        data["time"] = np.concatenate(times)
        return {"metadata": md, "data": data}


def iter_jpk(path: str | Path) -> Iterator[dict[str, Any]]:
    """Curves of a JPK file one at a time, the archive opened once (streams large maps).

    Parameters
    ----------
    path
        a ``.jpk-force``, ``.jpk-force-map``, ``.jpk-qi-data`` or ``.jpk-qi-series`` file.

    Yields
    ------
    dict
        ``{"metadata": dict, "data": {column: ndarray}}`` per curve, in afmformats' order;
        columns "force" (N), "height (measured)" and "height (piezo)" (m), "segment" (uint8:
        0 approach, 1 retract for force-distance; 0, 1, 2(, 3) for creep-compliance and
        stress-relaxation) and "time" (s); metadata as afmformats' (SI), "imaging mode" the
        modality.

    Raises
    ------
    JPKNotUnderstood
        when the file or a curve is beyond this reader (possibly after earlier curves).
    """
    path = Path(path)
    if path.suffix not in JPK_SUFFIXES:
        raise JPKNotUnderstood(f"suffix {path.suffix!r}")
    try:
        archive = _JPKArchive(path)
    except JPKNotUnderstood:
        raise
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, TypeError, KeyError,
            OverflowError, ZeroDivisionError) as exc:
        raise JPKNotUnderstood(f"cannot read the archive ({exc})") from None
    try:
        for i in range(len(archive.enums)):
            try:
                yield archive.curve(i)
            except JPKNotUnderstood:
                raise
            except (ValueError, TypeError, KeyError, OverflowError, ZeroDivisionError,
                    zipfile.BadZipFile, OSError, EOFError) as exc:
                # afmformats fails (or differs) on such a header too; let it say why
                raise JPKNotUnderstood(f"curve {archive.enums[i]}: {exc}") from None
    finally:
        archive.close()


def read_jpk_strict(path: str | Path) -> list[dict[str, Any]]:
    """All curves of a JPK file (see :func:`iter_jpk`); raises JPKNotUnderstood."""
    try:
        return list(iter_jpk(path))
    except JPKNotUnderstood:
        raise
    except (ValueError, TypeError, KeyError, OverflowError, ZeroDivisionError) as exc:
        raise JPKNotUnderstood(str(exc)) from None


def read_jpk(path: str | Path) -> list[dict[str, Any]] | None:
    """All curves of a JPK file, or None when any part of it is beyond this reader.

    Parameters
    ----------
    path
        a ``.jpk-force``, ``.jpk-force-map``, ``.jpk-qi-data`` or ``.jpk-qi-series`` file.

    Returns
    -------
    list of dict or None
        per curve ``{"metadata": dict, "data": {column: ndarray}}`` as afmformats gives it
        (SI units; "imaging mode" is the modality), or None: read the file with afmformats.
    """
    try:
        return read_jpk_strict(path)
    except JPKNotUnderstood as exc:
        logger.debug("%s: fast JPK reader declines: %s", path, exc)
        return None


class JPKDataset:
    """A curve shaped like an afmformats dataset: ``.metadata``, ``.columns``, ``[column]``."""

    __slots__ = ("metadata", "_data")

    def __init__(self, curve: dict[str, Any]):
        self.metadata = curve["metadata"]
        self._data = curve["data"]

    @property
    def columns(self) -> list[str]:
        return list(self._data)

    def __getitem__(self, column: str) -> np.ndarray:
        return self._data[column]


def jpk_datasets(path: str | Path) -> list[JPKDataset] | None:
    """Force-distance curves of a JPK file for ``afmfit.curves.io``, else None.

    None for any other suffix, any other modality (creep-compliance, stress-relaxation), a
    file without curves, and anything :func:`read_jpk` declines: the caller then reads the
    file through afmformats, which reports what is wrong or missing.
    """
    path = Path(path)
    if path.suffix not in JPK_SUFFIXES:
        return None
    curves = read_jpk(path)
    if not curves or any(c["metadata"]["imaging mode"] != "force-distance" for c in curves):
        return None
    return [JPKDataset(c) for c in curves]
