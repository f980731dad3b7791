"""Fast reader for JPK force files (single curves, force maps, QI data and series).

Suffixes: ``.jpk-force``, ``.jpk-force-map``, ``.jpk-qi-data``, ``.jpk-qi-series``.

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

import atexit
import logging
import os
import re
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from afmfit.curves.jpk_header import (
    CURVE_TYPES,
    MISSING,
    PRIMARY,
    SECONDARY,
    JPKNotUnderstood,
    first_value,
    lookup,
    number,
    parse_properties,
    set_meta,
)
from afmfit.curves.zipindex import ZipIndex, ZipNotUnderstood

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
        try:
            # a compact index of the directory; zipfile where it declines
            self.zip: ZipIndex | zipfile.ZipFile = ZipIndex(path)
        except ZipNotUnderstood:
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
        # membership: the zip index answers it itself; a set of the names for zipfile
        self.name_set = set(names) if isinstance(self.zip, zipfile.ZipFile) else self.zip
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
                # the same few file names in every segment folder: one string each
                self.seg_files.setdefault(m.group(1), []).append(sys.intern(m.group(2)))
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
        if first_value(prop, SECONDARY["curve type"]) != "pause":
            raise JPKNotUnderstood(f"segment {seg} of a {n}-segment curve is not a pause")
        if first_value(prop, SECONDARY["segment pause type"]) != pause:
            raise JPKNotUnderstood(f"pause type of a {n}-segment curve")
        return mode

    def _segment_metadata(self, prop: dict, enum: int) -> dict[str, Any]:
        md: dict[str, Any] = {}
        for key, variants in PRIMARY.items():
            value = first_value(prop, variants)
            if value is not MISSING:
                set_meta(md, key, value)
        missing = [k for k in ("spring constant", "sensitivity") if k not in md]
        if missing:
            raise JPKNotUnderstood(f"the file does not record the {' and '.join(missing)}")
        set_meta(md, "software", "JPK")
        set_meta(md, "enum", enum)
        set_meta(md, "path", self.path)
        sec = {key: first_value(prop, variants) for key, variants in SECONDARY.items()}
        seg = CURVE_TYPES.get(sec["curve type"]) if isinstance(sec["curve type"], str) else None
        if seg is None:
            raise JPKNotUnderstood(f"segment style {sec['curve type']!r}")
        duration = number(sec["segment duration"], "segment duration")
        if seg != "intermediate":
            if duration == 0:
                raise JPKNotUnderstood("zero segment duration")
            z0 = number(sec["z start"], "z start")
            z1 = number(sec["z end"], "z end")
            set_meta(md, f"rate {seg}", md["point count"] / duration)
            set_meta(md, f"speed {seg}", abs(z0 - z1) / duration)
        set_meta(md, f"duration {seg}", duration)
        set_meta(md, "imaging mode", self.mode)
        if not md.get("session id"):
            raise JPKNotUnderstood("no approach id (session id)")
        set_meta(md, "curve id", f"{md['session id']}:{number(sec['position index'], 'index'):g}")
        if sec["setpoint [V]"] is not MISSING:
            sp = number(sec["setpoint [V]"], "setpoint")
            set_meta(md, "setpoint", sp * md["spring constant"] * md["sensitivity"])
        if seg == "approach":
            stamp = sec["time stamp"]
            parts = stamp.split() if isinstance(stamp, str) else []
            if len(parts) != 3:
                raise JPKNotUnderstood(f"time stamp {stamp!r}")
            set_meta(md, "date", parts[0])
            set_meta(md, "time", parts[1])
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
        enc = first_value(prop, [f"{ch}.data.encoder.type", f"{ch}.encoder.type"])
        if enc not in _ENCODERS:
            raise JPKNotUnderstood(f"{folder}{rel}: encoder {enc!r}")
        for key in (f"{ch}.data.type", f"{ch}.type"):
            dtype = prop.get(key)
            if dtype is not None and enc not in _DATA_TYPES.get(dtype, ()):
                raise JPKNotUnderstood(f"{folder}{rel}: data type {dtype!r} with encoder {enc}")
        mult = number(
            first_value(prop, [f"{ch}.data.encoder.scaling.multiplier",
                          f"{ch}.encoder.scaling.multiplier"]), f"{rel} encoder multiplier")
        off = number(
            first_value(prop, [f"{ch}.data.encoder.scaling.offset",
                               f"{ch}.encoder.scaling.offset"]),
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
            s_off = number(lookup(prop, f"{step}.scaling.offset"), f"{rel} {cur} offset")
            s_mult = number(lookup(prop, f"{step}.scaling.multiplier"), f"{rel} {cur} mult")
            self._check_linear(prop, [f"{step}.scaling"], rel)
            steps.append((s_mult, s_off))
            cur = prop.get(f"{step}.base-calibration-slot")
            if cur is None:
                raise JPKNotUnderstood(f"{rel}: conversion '{step}' has no base slot")
        if base == slot:
            got = lookup(prop, f"{ch}.data.encoder.scaling.unit.unit")
        else:
            got = first_value(prop, [f"{conv}.conversion.{slot}.scaling.unit",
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
                set_meta(md, "duration", md["duration"] + part.pop("duration"))
            if "point count" in md:
                set_meta(md, "point count", md["point count"] + part.pop("point count"))
            for key, value in part.items():
                set_meta(md, key, value)
        set_meta(md, "format", self.format)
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
    archive = _open(Path(path))
    try:
        yield from _read_curves(archive, range(len(archive.enums)))
    finally:
        archive.close()


def _open(path: Path) -> _JPKArchive:
    if path.suffix not in JPK_SUFFIXES:
        raise JPKNotUnderstood(f"suffix {path.suffix!r}")
    try:
        return _JPKArchive(path)
    except JPKNotUnderstood:
        raise
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, TypeError, KeyError,
            OverflowError, ZeroDivisionError) as exc:
        raise JPKNotUnderstood(f"cannot read the archive ({exc})") from None


def _read_curves(archive: _JPKArchive, indexes) -> Iterator[dict[str, Any]]:
    for i in indexes:
        try:
            yield archive.curve(i)
        except JPKNotUnderstood:
            raise
        except (ValueError, TypeError, KeyError, OverflowError, ZeroDivisionError,
                zipfile.BadZipFile, OSError, EOFError) as exc:
            # afmformats fails (or differs) on such a header too; let it say why
            raise JPKNotUnderstood(f"curve {archive.enums[i]}: {exc}") from None


def jpk_stream(path: str | Path, start: int = 0,
               stop: int | None = None) -> tuple[int, Iterator[dict[str, Any]]] | None:
    """(number of curves in the file, the force-distance curves start..stop-1 one at a time)
    of a JPK file, or None when the archive or the first curve asked for is beyond this
    reader or not force-distance (afmformats then reads the file).

    The archive is kept open for the next range (one per process); only one curve's arrays
    are held at a time, whatever the size of the map. A later curve this reader does not
    understand, or of another modality, raises :class:`JPKNotUnderstood` from the iterator.
    """
    try:
        archive = _kept_open(Path(path))
    except JPKNotUnderstood as exc:
        logger.debug("%s: fast JPK reader declines: %s", path, exc)
        return None
    n = len(archive.enums)
    stop = n if stop is None else min(int(stop), n)
    indexes = range(max(int(start), 0), stop)
    try:
        first = next(_read_curves(archive, indexes[:1]), None)
    except JPKNotUnderstood as exc:
        logger.debug("%s: fast JPK reader declines: %s", path, exc)
        first = None
    if first is None and len(indexes) or (
            first is not None and first["metadata"]["imaging mode"] != "force-distance"):
        return None

    def curves() -> Iterator[dict[str, Any]]:
        if first is not None:
            yield first
        for c in _read_curves(archive, indexes[1:]):
            if c["metadata"]["imaging mode"] != "force-distance":
                raise JPKNotUnderstood(f"a curve of modality {c['metadata']['imaging mode']}")
            yield c

    return n, curves()


#: the archive :func:`jpk_stream` read last, kept open: the curve ranges of one map are read
#: one after another in a process, and opening lists the whole zip (~0.17 ms a curve)
_KEPT: list = []


@atexit.register
def _close_kept() -> None:
    """Close the kept archive at exit (the garbage collector would warn of an open file)."""
    while _KEPT:
        key, archive = _KEPT.pop()
        if key[0] == os.getpid():  # a forked worker's copy is its parent's to close
            archive.close()


def _kept_open(path: Path) -> _JPKArchive:
    """The open archive of `path` (reused while the file's size and mtime are the same)."""
    try:
        st = path.stat()
    except OSError as exc:
        raise JPKNotUnderstood(f"cannot read the archive ({exc})") from None
    # the process id too: a worker forked while its parent held the archive must not read
    # through the parent's file offset (zlib then fails on the interleaved reads)
    key = (os.getpid(), str(path.resolve()), st.st_size, st.st_mtime_ns)
    if _KEPT and _KEPT[0][0] == key:
        return _KEPT[0][1]
    archive = _open(path)
    if _KEPT:
        old_key, old = _KEPT.pop()
        if old_key[0] == key[0]:
            old.close()
    _KEPT.append((key, archive))
    return archive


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
    """Force-distance curves of a JPK file as afmformats-like datasets, else None.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of JPKDataset or None
        None for any other suffix, any other modality (creep-compliance, stress-relaxation),
        a file without curves, and anything :func:`read_jpk` declines: the caller then reads
        the file through afmformats, which reports what is wrong or missing.
    """
    path = Path(path)
    if path.suffix not in JPK_SUFFIXES:
        return None
    curves = read_jpk(path)
    if not curves or any(c["metadata"]["imaging mode"] != "force-distance" for c in curves):
        return None
    return [JPKDataset(c) for c in curves]
