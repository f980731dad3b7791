"""Units accepted in column headers, ``# key: value`` lines and ``--units``; conversion to SI.

Length: ``m, mm, um, µm, nm, pm``; force: ``N, mN, uN, µN, nN, pN``; voltage: ``V, mV``;
time: ``s, ms, us``.
Ratios (``N/m``, ``nN/nm``, ``pN/nm``, ``nm/V``, ``um/V`` ...) combine any two of these.
The micro prefix may be written ``u``, ``µ`` (micro sign) or ``μ`` (Greek mu).
"""

from __future__ import annotations

import re

#: dimension name -> {unit symbol -> factor to SI}
_BASE: dict[str, dict[str, float]] = {
    "length": {"m": 1.0, "mm": 1e-3, "um": 1e-6, "nm": 1e-9, "pm": 1e-12},
    "force": {"N": 1.0, "mN": 1e-3, "uN": 1e-6, "nN": 1e-9, "pN": 1e-12},
    "voltage": {"V": 1.0, "mV": 1e-3},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
}

#: the SI unit of each dimension, as written in messages
SI_UNIT = {
    "length": "m",
    "force": "N",
    "voltage": "V",
    "time": "s",
    "stiffness": "N/m",
    "sensitivity": "m/V",
    "dimensionless": "",
}

#: derived dimensions as (numerator, denominator)
_RATIOS = {"stiffness": ("force", "length"), "sensitivity": ("length", "voltage")}


def _normalise(unit: str) -> str:
    unit = unit.strip().replace("µ", "u").replace("μ", "u").replace(" ", "")
    return unit


def _lookup(dimension: str, unit: str) -> float | None:
    return _BASE[dimension].get(unit)


def accepted(dimension: str) -> str:
    """A short list of the units accepted for `dimension`, for error messages.

    Parameters
    ----------
    dimension : str
        ``length``, ``force``, ``voltage``, ``time``, ``stiffness`` or ``sensitivity``.

    Returns
    -------
    str
        E.g. ``"m, mm, um, nm, pm"``; ``"none"`` for an unknown dimension.
    """
    if dimension in _BASE:
        return ", ".join(_BASE[dimension])
    if dimension in _RATIOS:
        num, den = _RATIOS[dimension]
        return f"{num} unit / {den} unit, e.g. {SI_UNIT[dimension]}"
    return "none"


def dimension_of(unit: str) -> str | None:
    """The dimension of a simple (not a ratio) unit.

    Parameters
    ----------
    unit : str
        A unit symbol (``u``, ``µ`` and ``μ`` all mean micro; spaces are ignored).

    Returns
    -------
    str or None
        ``length``, ``force``, ``voltage`` or ``time``; None for an unknown unit.
    """
    u = _normalise(unit)
    for dim, table in _BASE.items():
        if u in table:
            return dim
    return None


def factor(unit: str, dimension: str) -> float:
    """Factor converting a value in `unit` to SI for `dimension`.

    Parameters
    ----------
    unit : str
        A unit symbol or a ratio ``num/den`` of two (``nN/nm``); the empty unit means SI.
    dimension : str
        What the value measures (a key of :data:`SI_UNIT`).

    Returns
    -------
    float
        Multiply a value in `unit` by this to get SI.

    Raises
    ------
    ValueError
        `unit` is not a unit of `dimension` (the message lists the accepted ones), or the
        dimension is unknown.
    """
    u = _normalise(unit)
    if dimension == "dimensionless":
        if u in ("", "1", "-"):
            return 1.0
        raise ValueError(f"expected no unit, got '{unit}'")
    if u == "":
        return 1.0
    if dimension in _BASE:
        f = _lookup(dimension, u)
        if f is None:
            raise ValueError(f"unit '{unit}' is not a {dimension} unit ({accepted(dimension)})")
        return f
    if dimension in _RATIOS:
        num, den = _RATIOS[dimension]
        parts = u.split("/")
        if len(parts) == 2:
            fn, fd = _lookup(num, parts[0]), _lookup(den, parts[1])
            if fn is not None and fd is not None:
                return fn / fd
        raise ValueError(
            f"unit '{unit}' is not a {dimension} unit (write it as {num}/{den}, "
            f"e.g. '{SI_UNIT[dimension]}')"
        )
    raise ValueError(f"unknown dimension {dimension!r}")


_NUMBER_UNIT = re.compile(
    r"^\s*([-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)\s*([^\s\d.+-][^\s]*)?\s*$"
)


def parse_quantity(text: str, dimension: str) -> float:
    """Parse ``'0.1 N/m'``, ``'40nm/V'``, ``'5 µm'`` or ``'0.1'`` (SI) into an SI float.

    Parameters
    ----------
    text : str
        A number with an optional unit after it.
    dimension : str
        What it measures (a key of :data:`SI_UNIT`).

    Returns
    -------
    float
        The value in SI.

    Raises
    ------
    ValueError
        Not a number with an optional unit, or a unit not of `dimension`.
    """
    m = _NUMBER_UNIT.match(text)
    if not m:
        raise ValueError(f"expected a number with an optional unit, got '{text.strip()}'")
    value = float(m.group(1))
    return value * factor(m.group(2) or "", dimension)
