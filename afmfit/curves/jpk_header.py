"""JPK header text: the Java properties parser and afmformats' typing of JPK metadata values.

:func:`parse_properties` reads a JPK ``header.properties`` / ``segment-header.properties`` the
way Java's ``Properties.load`` does, and declines (:class:`JPKNotUnderstood`) the constructs
on which Java and afmformats' parser disagree. The tables and helpers after it reproduce how
afmformats' JPK recipe (afmformats 0.18) turns properties into typed metadata. Used by
:mod:`afmfit.curves.jpk`.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

_SERIES = (
    "force-scan-map",
    "force-scan-series",
    "quantitative-imaging-map",
    "quantitative-imaging-series",
)


def _series(suffix: str) -> list[str]:
    return [f"{s}.{suffix}" for s in _SERIES]


# afmformats' primary and secondary metadata recipes: key → properties tried in order
PRIMARY = {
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
SECONDARY = {
    "curve type": ["force-segment-header.settings.style"],
    "position index": _series("header.position-index"),
    "segment duration": ["force-segment-header.settings.segment-settings.duration"],
    "segment pause type": ["force-segment-header.settings.segment-settings.type"],
    "setpoint [V]": ["force-segment-header.settings.segment-settings.setpoint"],
    "time stamp": ["force-segment-header.time-stamp"],
    "z end": ["force-segment-header.settings.segment-settings.z-end"],
    "z start": ["force-segment-header.settings.segment-settings.z-start"],
}
CURVE_TYPES = {"extend": "approach", "pause": "intermediate", "retract": "retract"}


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
            key, sep, value = s.partition("=")
            if sep and ":" not in key and " " not in key and "\t" not in key and \
                    "\f" not in key:
                # key=value, the usual line: what _KEY_VALUE splits, without a regex
                props[key] = value.lstrip(_WS)
            else:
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


def set_meta(md: dict, key: str, value: Any) -> None:
    """Store `value` as afmformats' MetaData does: parsed, NaN dropped, grid index derived."""
    if key == "time":
        value = _parse_time(value)
    elif key == "imaging mode" and "segment count" not in md:
        set_meta(md, "segment count", 2 if value == "force-distance" else 3)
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


MISSING = object()


def lookup(prop: dict[str, str], key: str) -> Any:
    """A property as afmformats sees it: a float when it parses as one, NaN as absent."""
    value = prop.get(key, MISSING)
    if value is MISSING:
        return MISSING
    try:
        number = float(value)
    except ValueError:
        return value
    return MISSING if math.isnan(number) else number


def first_value(prop: dict[str, str], keys: list[str]) -> Any:
    for key in keys:
        value = lookup(prop, key)
        if value is not MISSING:
            return value
    return MISSING


def number(value: Any, what: str) -> float:
    if value is MISSING or isinstance(value, str):
        raise JPKNotUnderstood(f"{what} is missing or not a number")
    return value


