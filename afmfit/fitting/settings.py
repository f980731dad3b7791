"""The options of a fit (``afmfit fit``, :func:`afmfit.fit`) as one frozen, validated object.

:class:`FitSettings` is built once (by the CLI from its options, by :func:`afmfit.api.fit`
from its keywords) and passed down to the batch and to every curve. SI units: r in m, E in
Pa, t in N/m, k in N/m, InvOLS in m/V. What is solved for and the fit range are decided here
(:meth:`FitSettings.resolve`, :meth:`FitSettings.delta_max`); docs/method/pipeline.md
describes both.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Any, NamedTuple

from afmfit.errors import InputError

#: the tip-sample contact conditions and interval methods a fit takes (checked here: the
#: CLI's choices, and the same for the Python API; modelfit.INTERVAL_METHODS is the engine's)
CONTACTS = ("frictionless", "bonded")
INTERVALS = ("jacobian", "profile")

__all__ = ["FitRange", "FitSettings", "Resolved", "parse_range"]

_LEN_UNITS = {"m": 1.0, "mm": 1e-3, "um": 1e-6, "µm": 1e-6, "nm": 1e-9, "pm": 1e-12}
_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
#: the settings a row records (its ``settings`` key), in this order
ROW_SETTINGS = ("r", "E", "t", "nu", "contact", "onset", "fit_range", "segment", "k", "invols",
                "units", "interval", "k_err", "invols_err", "r_err", "sensitivity")


class FitRange(NamedTuple):
    """``--range LOW:HIGH``: each end a length (kind 'm', in m) or a fraction of r ('r')."""

    low: float
    low_kind: str
    high: float
    high_kind: str


def _parse_end(text: str) -> tuple[float, str]:
    s = text.strip().replace(" ", "")
    m = re.fullmatch(rf"({_NUM})(r|m|mm|um|µm|nm|pm)?", s)
    if not m:
        raise InputError(f"--range: cannot read {text!r}: give a length with a unit (12nm) or "
                         "a fraction of r (0.25r)")
    v, u = float(m.group(1)), m.group(2) or ""
    if u == "r":
        return v, "r"
    if u == "":
        if v == 0:
            return 0.0, "m"
        raise InputError(f"--range: {text!r} needs a unit: a length (nm, um, m) or r (a "
                         "fraction of the tip radius)")
    return v * _LEN_UNITS[u], "m"


def parse_range(text: str | None) -> FitRange | None:
    """The fit range of ``--range``.

    Parameters
    ----------
    text : str or None
        ``'0:12nm'``, ``'0:0.25r'``, ``'2nm:0.25r'``; None or blank for the whole curve.

    Returns
    -------
    FitRange or None
        ``'2nm:0.25r'`` -> ``FitRange(2e-9, 'm', 0.25, 'r')``; None for None.

    Raises
    ------
    InputError
        Not ``LOW:HIGH`` with units, or not ``0 <= LOW < HIGH``.
    """
    if text is None or not str(text).strip():
        return None
    parts = str(text).split(":")
    if len(parts) != 2:
        raise InputError(f"--range takes LOW:HIGH, e.g. 0:12nm or 0:0.25r; got {text!r}")
    lo, hi = _parse_end(parts[0]), _parse_end(parts[1])
    if not lo[0] >= 0 or not math.isfinite(lo[0]):
        raise InputError(f"--range {text}: the lower end must be >= 0")
    if not hi[0] > 0 or not math.isfinite(hi[0]):
        raise InputError(f"--range {text}: the upper end must be > 0")
    if lo[1] == hi[1] and lo[0] >= hi[0]:
        raise InputError(f"--range {text}: the lower end must be below the upper end")
    return FitRange(lo[0], lo[1], hi[0], hi[1])


def check_positive(name: str, v, allow_zero: bool = False) -> float | None:
    """`v` as a float, checked.

    Parameters
    ----------
    name : str
        The option, for the message (``"--r"``).
    v : number or None
        None stays None.
    allow_zero : bool
        Whether 0 is allowed.

    Returns
    -------
    float or None

    Raises
    ------
    InputError
        Not a positive (with `allow_zero`: non-negative) finite number.
    """
    if v is None:
        return None
    v = float(v)
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InputError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} "
                         f"number, got {v}")
    return v


#: what each SI option means, and an example of it in SI, for the unit hint of
#: :func:`check_plausible`
_SI_HINT = {"r": ("an AFM tip radius", "m", "--r 10e-6 for 10 µm"),
            "E": ("a Young's modulus", "Pa", "--E 130e3 for 130 kPa"),
            "t": ("a surface tension", "N/m", "--t 30e-3 for 30 mN/m")}
#: a given t above this [N/m] gets a unit hint in the row's warnings: soft solids' surface
#: tensions are 0.02-0.07 N/m, mercury's 0.49 N/m (the fits take up to 10 N/m)
T_UNIT_HINT = 1.0
#: water's surface tension at 20 °C [N/m], the scale the hint gives t on
WATER_SURFACE_TENSION = 0.0728
#: how a plain-text file's header gives the tip radius with its unit
HEADER_RADIUS = "'# tip radius: 5 um'"


def check_plausible(name: str, v: float | None, where: str = "",
                    fix: str = "") -> float | None:
    """`v` (r, E or t in SI) if within the physical range the fits use
    (:data:`afmfit.fitting.problem.PHYSICAL_BOUNDS`; t may be 0), else InputError naming
    the likely cause, a value in another unit (``--r 10`` meant as 10 µm is 10 m).

    Parameters
    ----------
    name : {'r', 'E', 't'}
    v : float or None
        The value given [m, Pa, N/m].
    where : str
        Where it came from, for the message (default: the option ``--name``).
    fix : str
        How to mend it (default: the option in SI, with an example).
    """
    if v is None:
        return None
    from afmfit.fitting.problem import PHYSICAL_BOUNDS

    lo, hi = PHYSICAL_BOUNDS[name]
    if name == "t":
        lo = 0.0  # a given t may be 0 (or below what a fit could tell from 0)
    if lo <= v <= hi:
        return v
    what, unit, example = _SI_HINT[name]
    raise InputError(f"{where or '--' + name} {v:g} {unit} is not {what}: expected {lo:g} to "
                     f"{hi:g} {unit}; {fix or 'values are in SI units, e.g. ' + example}")


class Resolved(NamedTuple):
    """What one curve is fitted for: `solve` (subset of E, t, r), the values held or the
    start (`r` may be None when r is solved for without a start), ν, notes for the row's
    warnings, and where r came from (`r_source`)."""

    solve: list
    r: float | None
    E: float | None
    t: float | None
    nu: float
    notes: list
    r_source: str


@dataclass(frozen=True)
class FitSettings:
    """The options of a fit, checked once (SI units).

    Parameters
    ----------
    r, E, t : float, optional
        Tip radius (m), Young's modulus (Pa), surface tension (N/m); the ones left out are
        solved for (r defaults to the file's ``# tip radius``; see :meth:`resolve`).
    nu : float, optional
        Poisson's ratio in (-1, 0.5]; None: the file's, else 0.5.
    contact : {"frictionless", "bonded"}
        Tip-sample contact condition.
    onset : str
        ``"fit"`` (the contact point a fit parameter) or a method of
        :func:`afmfit.curves.contact_point` (held).
    fit_range : str, optional
        ``"LOW:HIGH"`` (:func:`parse_range`); parsed into :attr:`range`.
    segment : {"approach", "retract"}
    k, invols : float, optional
        Spring constant (N/m) and InvOLS (m/V) overriding the files'.
    units : str, optional
        Units of CSV columns without one (``"force=nN,height=nm"``).
    table : str, optional
        Force table path (None: ``$AFMFIT_TABLE`` or the shipped one).
    interval : {"jacobian", "profile"}
    k_err, invols_err, r_err : float, optional
        Relative 1-σ calibration errors.
    sensitivity : bool
        Whether the onset-sensitivity re-fits run.
    model : str, optional
        The force model fitted: ``"table"`` (the force table) or a name of the force-model
        registry (:func:`afmfit.fitting.modelchoice.model_choices`); None: the table, or
        Sneddon when only E is deduced at t = 0.
    adhesion : bool
        Also fit the retract curve with an adhesive model (JKR, with tension when t ≠ 0),
        started from the approach fit (:func:`afmfit.fitting.adhesive_fit.fit_adhesive`).
    w : float, optional
        Work of adhesion (J/m²) held in the adhesive fit (needs `adhesion`); None: deduced.

    Raises
    ------
    InputError
        A bad value, with the message of the CLI option it comes from.
    """

    r: float | None = None
    E: float | None = None
    t: float | None = None
    nu: float | None = 0.5
    contact: str = "frictionless"
    onset: str = "fit"
    fit_range: str | None = None
    segment: str = "approach"
    k: float | None = None
    invols: float | None = None
    units: str | None = None
    table: str | None = None
    interval: str = "jacobian"
    k_err: float | None = None
    invols_err: float | None = None
    r_err: float | None = None
    sensitivity: bool = True
    model: str | None = None
    adhesion: bool = False
    w: float | None = None
    #: the parsed `fit_range` (set by the validation)
    range: FitRange | None = dataclasses.field(default=None, init=False, compare=False)

    def __post_init__(self):
        from afmfit.curves import METHODS, ONSET_CHOICES

        put = object.__setattr__  # frozen: the normalised values are set once, here
        put(self, "r", check_plausible("r", check_positive("--r", self.r)))
        put(self, "E", check_plausible("E", check_positive("--E", self.E)))
        put(self, "t", check_plausible("t", check_positive("--t", self.t, allow_zero=True)))
        for name, v in (("--k-err", self.k_err), ("--invols-err", self.invols_err),
                        ("--r-err", self.r_err)):
            check_positive(name, v, allow_zero=True)
            if v is not None and v >= 1:  # a relative error of 100 % or more: meant in %
                raise InputError(f"{name} is a relative error (0.1 for 10 %); {v:g} is "
                                 f"{100 * v:g} %: for {v:g} % give {name} {v / 100:g}")
        if self.k is not None:  # N/m whatever the file: once here, not once per file
            from afmfit.curves.curve import SPRING_CONSTANT, check_calibration

            put(self, "k", check_calibration(SPRING_CONSTANT, check_positive("--k", self.k),
                                             "--k"))
        if self.nu is not None and not (-1 < float(self.nu) <= 0.5):
            raise InputError(f"--nu must be in (-1, 0.5], got {self.nu}")
        if self.onset not in ONSET_CHOICES:
            raise InputError(f"--onset must be fit or one of {', '.join(METHODS)}; got "
                             f"{self.onset!r}")
        if self.segment not in ("approach", "retract"):
            raise InputError(f"--segment must be approach or retract, got {self.segment!r}")
        if self.contact not in CONTACTS:
            raise InputError(f"--contact must be frictionless or bonded, got {self.contact!r}")
        if self.interval not in INTERVALS:
            raise InputError(f"--interval must be jacobian or profile, got {self.interval!r}")
        if self.r is not None and self.E is not None and self.t is not None:
            raise InputError("--r, --E and --t are all given: nothing to solve for; leave out "
                             "the one to deduce")
        put(self, "sensitivity", bool(self.sensitivity))
        put(self, "adhesion", bool(self.adhesion))
        put(self, "w", check_positive("--w (work of adhesion, J/m^2)", self.w, allow_zero=True))
        if self.w is not None and not self.adhesion:
            raise InputError(f"--w {self.w:g} is the work of adhesion of the adhesive fit: "
                             "add --adhesion (or leave out --w)")
        if self.adhesion and self.r is None and self.E is not None and self.t is not None:
            raise InputError("--adhesion with --E and --t given (solving for r) is not "
                             "supported: leave out --E or --t")
        put(self, "range", parse_range(self.fit_range))
        if self.model is not None:
            from afmfit.fitting.modelchoice import check_model

            check_model(self.model, self.solve_for, self.t)

    @property
    def solve_for(self) -> list[str]:
        """What is deduced (the same on every curve): r when E and t are given without r,
        else the ones of E and t left out."""
        if self.r is None and self.E is not None and self.t is not None:
            return ["r"]
        return [p for p, v in (("E", self.E), ("t", self.t)) if v is None]

    @property
    def needs_table(self) -> bool:
        """Whether a curve may need the force table: ``--model table``, or no ``--model``
        with t ≠ 0 or E given."""
        if self.model is not None:
            return self.model == "table"
        return self.t != 0 or self.E is not None

    def with_table(self) -> FitSettings:
        """These settings with the force table loaded and checked once (its path in
        `table`), when a curve may need it; TableError if it cannot serve ν and contact."""
        if not self.needs_table:
            return self
        from afmfit.forcetable import load_table

        tab = load_table(self.table)
        tab._slices_for(0.5 if self.nu is None else float(self.nu), self.contact)
        return dataclasses.replace(self, table=tab.path)

    def as_dict(self) -> dict[str, Any]:
        """Plain dict of the settings (`fit_range` parsed, `fit_range_text` as given)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}
        out = {}
        for k, v in d.items():
            if k == "fit_range":
                out.update(fit_range=self.range, fit_range_text=v)
            else:
                out[k] = v
        return out

    def row_settings(self) -> dict[str, Any]:
        """The ``settings`` a row records (:data:`ROW_SETTINGS`)."""
        d = self.as_dict()
        out = {k: d.get(k) for k in ROW_SETTINGS}
        if self.adhesion:  # only then: the rows of other fits keep their settings
            out.update(adhesion=True, w=self.w)
        return out

    def resolve(self, curve) -> Resolved:
        """What to solve for on `curve` (a :class:`afmfit.curves.Curve`), r (value or start)
        and ν.

        Raises
        ------
        InputError
            r is neither given nor in the file while it is needed.
        """
        r, E, t = self.r, self.E, self.t
        r_file = curve.tip_radius
        nu = self.nu
        if nu is None:
            nu = float(curve.metadata.get("poisson_ratio") or 0.5)
        notes = curve.load_notes()
        if t is not None and t > T_UNIT_HINT:
            notes.append(f"t = {t:.4g} N/m given, {t / WATER_SURFACE_TENSION:.0f} times water's "
                         "surface tension and more than any soft solid's: if it was meant in "
                         f"mN/m, give --t {t:.4g}e-3")
        fix = (f"give it a unit in the header ({HEADER_RADIUS}) or pass --r (m)"
               if curve.is_table else "pass --r (m)")
        if r is None and E is not None and t is not None:
            if r_file:
                try:
                    check_plausible("r", float(r_file), "the file's tip radius", fix)
                    notes.append(f"solving for r: the file's tip radius {r_file:.4g} m is "
                                 "only the start")
                except InputError as exc:
                    notes.append(f"solving for r: {exc}; it is not used as the start")
                    r_file = None
            return Resolved(["r"], r_file, E, t, nu, notes, "solved")
        if r is None:
            if not r_file:
                how = f" or add {HEADER_RADIUS} to the file header" if curve.is_table else ""
                raise InputError(f"{curve.label}: needs the tip radius: pass --r (m){how}")
            r = check_plausible("r", float(r_file), f"{curve.label}: the file's tip radius",
                                fix)
            r_source = "file"
        else:
            r_source = "option --r"
        return Resolved(self.solve_for, r, E, t, nu, notes, r_source)

    def delta_max(self, r: float, cap_over_r: float | None) -> float | None:
        """Deepest indentation fitted (m) with tip radius `r`: the range's upper end, capped
        at `cap_over_r`·r (the table's depth); None: all."""
        dm = None
        if self.range is not None:
            v, kind = self.range.high, self.range.high_kind
            dm = v * r if kind == "r" else v
        if cap_over_r is not None:
            cap = cap_over_r * r
            dm = cap if dm is None else min(dm, cap)
        return dm

    def delta_min(self, r: float) -> float | None:
        """Shallowest indentation fitted (m) with tip radius `r`; None: from the contact."""
        if self.range is None or not self.range.low:
            return None
        return self.range.low * r if self.range.low_kind == "r" else self.range.low
