"""The in-memory force curve: a source, segments of SI arrays, and calibration metadata.

Conventions (those of afmformats):

* ``height_m``: cantilever base (piezo) height; it *decreases* as the tip approaches the sample.
* ``tip_position_m``: height of the tip, ``height + force / k``; also decreases toward the sample.
* ``force_N``: positive when the sample pushes the tip (repulsive, in contact).
* ``deflection_m`` / ``deflection_V``: cantilever deflection, positive upward (away from sample).
* ``indentation_m``: for already-processed curves, δ > 0 in contact.

A segment holds whichever of these arrays the file provides; :mod:`afmfit.curves.preprocess`
derives tip position and force from them.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from afmfit.errors import InputError

#: metadata keys (SI) that the package uses; other keys are kept verbatim
SPRING_CONSTANT = "spring_constant_N_per_m"
SENSITIVITY = "sensitivity_m_per_V"
TIP_RADIUS = "tip_radius_m"
POISSON_RATIO = "poisson_ratio"

#: the CLI option that overrides each calibration key, and its unit
OVERRIDE_OPTIONS = {
    SPRING_CONSTANT: ("--k", "N/m"),
    SENSITIVITY: ("--invols", "m/V"),
    TIP_RADIUS: ("--tip-radius", "m"),
    POISSON_RATIO: ("--poisson-ratio", ""),
}


#: metadata key: the calibration keys given by the user that a vendor file's force does not
#: use (set by its reader; for a plain table the columns tell, :meth:`Curve.unused_calibration`)
NOT_APPLIED = "calibration not applied"
#: metadata key: what the file's reader (afmformats) warned of while reading it
READER_NOTES = "reader warnings"


#: the range a spring constant or a deflection sensitivity given by the user must lie in
#: (SI), wide: cantilevers are 0.005-50 N/m, sensitivities 10-500 nm/V (every real file of
#: tests/data lies a decade inside, tests/test_curves_io.py); a value outside was given in
#: another unit (an InvOLS of 50 meant as nm/V is 50 m/V). Key: (low, high, its name, the
#: option's value in SI for an example, the header line of that example).
PLAUSIBLE_CALIBRATION = {
    SPRING_CONSTANT: (1e-5, 1e4, "spring constant", "0.1 for 0.1 N/m",
                      "spring constant: 0.1 N/m"),
    SENSITIVITY: (1e-10, 1e-4, "deflection sensitivity (InvOLS)", "50e-9 for 50 nm/V",
                  "sensitivity: 50 nm/V"),
}


def check_calibration(key: str, value: float, label: str, source: str | None = None) -> float:
    """`value` of calibration `key` [SI] if plausible (:data:`PLAUSIBLE_CALIBRATION`), else
    an InputError: `label` (a curve's, or the option), the `source` of the value (a header
    line, ``option --k``) and how to give it in SI."""
    lo, hi, name, example, header = PLAUSIBLE_CALIBRATION[key]
    if lo <= value <= hi:
        return value
    option, unit = OVERRIDE_OPTIONS[key]
    fix = (f"check the header's value and unit, e.g. '# {header}'"
           if source and not source.startswith("option") else
           f"values are in SI units, e.g. {option} {example}")
    given = f" ({source})" if source else ""
    raise InputError(f"{label}: the {name} {value:g} {unit}{given} is outside {lo:.0e} to "
                     f"{hi:.0e} {unit}, probably given in another unit; {fix}")


def set_overrides(metadata: dict, provenance: dict, overrides: dict[str, float]) -> None:
    """Write calibration values given by the user into `metadata` (SI), each with the
    provenance ``option --k`` (the CLI option of :data:`OVERRIDE_OPTIONS`)."""
    for key, value in overrides.items():
        metadata[key] = value
        provenance[key] = f"option {OVERRIDE_OPTIONS[key][0]}"


SEGMENT_NAMES = ("approach", "retract")

_ARRAY_FIELDS = (
    "height_m",
    "tip_position_m",
    "force_N",
    "deflection_m",
    "deflection_V",
    "indentation_m",
    "time_s",
)


@dataclass(repr=False)
class Segment:
    """One sweep (approach or retract) of a force curve; all arrays have the same length."""

    name: str = "approach"
    height_m: np.ndarray | None = None
    tip_position_m: np.ndarray | None = None
    force_N: np.ndarray | None = None
    deflection_m: np.ndarray | None = None
    deflection_V: np.ndarray | None = None
    indentation_m: np.ndarray | None = None
    time_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.name not in SEGMENT_NAMES:
            raise ValueError(f"segment name must be one of {SEGMENT_NAMES}, got {self.name!r}")
        n = None
        for name in _ARRAY_FIELDS:
            value = getattr(self, name)
            if value is None:
                continue
            arr = np.asarray(value, dtype=float).reshape(-1)
            setattr(self, name, arr)
            if n is None:
                n = arr.size
            elif arr.size != n:
                raise ValueError(f"segment array {name} has {arr.size} points, expected {n}")

    def __len__(self) -> int:
        for name in _ARRAY_FIELDS:
            value = getattr(self, name)
            if value is not None:
                return int(value.size)
        return 0

    def __repr__(self) -> str:  # one line: a notebook cell's last line printed every array
        return f"Segment({self.name!r}, {len(self)} points: {', '.join(self.columns)})"

    @property
    def columns(self) -> list[str]:
        """Names of the arrays present."""
        return [name for name in _ARRAY_FIELDS if getattr(self, name) is not None]

    def select(self, index: np.ndarray | slice) -> Segment:
        """A new segment with every array indexed by `index`."""
        kwargs = {
            name: (None if getattr(self, name) is None else getattr(self, name)[index])
            for name in _ARRAY_FIELDS
        }
        return Segment(name=self.name, **kwargs)

    def renamed(self, name: str) -> Segment:
        kwargs = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "name"}
        return Segment(name=name, **kwargs)


@dataclass(repr=False)
class Curve:
    """A force curve read from `source` (curve number `index` within that file).

    `metadata` uses SI keys: ``spring_constant_N_per_m``, ``sensitivity_m_per_V``,
    ``tip_radius_m``, ``poisson_ratio``; other keys (e.g. ``format``, ``curve id``) are
    informational. `provenance` says where each calibration value came from (``file``,
    ``header line 3``, ``option``), for messages.
    """

    source: Path
    index: int
    approach: Segment
    retract: Segment | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, str] = field(default_factory=dict)
    #: "table" for plain CSV/TSV, else the afmformats format description
    format: str = "table"

    def __post_init__(self) -> None:
        if not isinstance(self.source, Path):
            self.source = Path(self.source)

    def __repr__(self) -> str:
        """One line: source, points per segment, the calibration and tip radius (SI)."""
        segs = ", ".join(f"{s.name} {len(s)}" for s in (self.approach, self.retract)
                         if s is not None)
        cal = "".join(f", {name} {v:g} {unit}" for name, v, unit in (
            ("k", self.spring_constant, "N/m"), ("invols", self.sensitivity, "m/V"),
            ("r", self.tip_radius, "m")) if v is not None)
        return f"Curve({self.label!r}: {segs} points{cal})"

    @property
    def label(self) -> str:
        """``file.ext`` or ``file.ext#3`` for curve 3 of a multi-curve file."""
        return f"{self.source.name}#{self.index}" if self.is_multi else self.source.name

    @property
    def is_multi(self) -> bool:
        return bool(self.metadata.get("curves in file", 1) > 1)

    @property
    def is_table(self) -> bool:
        return self.format == "table"

    @property
    def is_processed(self) -> bool:
        """True for curves given as indentation and force (no contact point to find)."""
        return self.approach.indentation_m is not None

    @property
    def spring_constant(self) -> float | None:
        return self.metadata.get(SPRING_CONSTANT)

    @property
    def sensitivity(self) -> float | None:
        return self.metadata.get(SENSITIVITY)

    @property
    def tip_radius(self) -> float | None:
        return self.metadata.get(TIP_RADIUS)

    def load_notes(self) -> list[str]:
        """Notes on how this curve was read, for its row: the reader's warnings and the
        calibration given that its force does not use (:meth:`unused_calibration`)."""
        return [*(self.metadata.get(READER_NOTES) or ()), *self.unused_calibration()]

    def unused_calibration(self) -> list[str]:
        """A note for each deflection sensitivity given by the user (``--invols``) that this
        curve's force does not use: its force is not computed from a deflection in V (a
        table's force or deflection column in N or m, a Chiaro file's optical deflection).
        The value is kept in the metadata, but the row must not pass it off as applied."""
        source = self.provenance.get(SENSITIVITY, "")
        if not source.startswith("option") or self.sensitivity is None:
            return []
        if self.is_table:
            segs = [s for s in (self.approach, self.retract) if s is not None]
            unused = not any(s.deflection_V is not None for s in segs)
            why = "the file's force is not a deflection in V (its columns are in SI)"
        else:
            unused = SENSITIVITY in (self.metadata.get(NOT_APPLIED) or ())
            why = ("the file records no sensitivity: its force is not computed from a "
                   "deflection voltage")
        if not unused:
            return []
        option, unit = OVERRIDE_OPTIONS[SENSITIVITY]
        return [f"{source} ({self.sensitivity:g} {unit}) was not used: {why}"]

    def segment(self, which: str = "approach") -> Segment:
        """The approach or retract segment; InputError if the file has no such segment."""
        if which == "approach":
            return self.approach
        if which == "retract":
            if self.retract is None or len(self.retract) == 0:
                raise InputError(
                    f"{self.label}: the curve has no retract segment; use the approach segment "
                    "(the default) or give a file with a retract sweep"
                )
            return self.retract
        raise InputError(f"unknown segment {which!r}: choose 'approach' or 'retract'")

    def require(self, key: str, what: str, option: str, header_example: str) -> float:
        """The metadata value `key`, or an InputError saying how to supply it."""
        value = self.metadata.get(key)
        if value is not None:
            source = self.provenance.get(key, "file")
            if key in PLAUSIBLE_CALIBRATION and source != "file":  # given by the user
                return check_calibration(key, float(value), self.label, source)
            return float(value)
        how = f"pass {option}"
        if self.is_table:
            how += f" or add '# {header_example}' to the file header"
        raise InputError(f"{self.label}: needs the {what}: {how}")
