"""Load force curves from a file through the format registry (:mod:`afmfit.curves.formats`).

What the built-in recipes read:

=====================================  ===========================================
file                                   read by
=====================================  ===========================================
``.jpk-force``, ``.jpk-force-map``,    :mod:`afmfit.curves.jpk` (JPK single curves, force maps,
``.jpk-qi-data``, ``.jpk-qi-series``   QI); afmformats for what it declines
``.ibw``                               afmformats (Asylum Research Igor binary wave)
``.csv`` starting with                 afmformats (AFM Workshop); ``.zip``: AFM Workshop map
``Force-Distance Curve``
``.txt`` of bare numbers               afmformats (NT-MDT Nova export: height in nm and
                                       deflection in nA; needs ``k`` and ``invols``, the
                                       latter in m/A as afmformats expects)
``.txt`` with ``Device: Chiaro``       afmformats (Optics11 Chiaro indenter export; its
                                       tip position is used)
``.tab``, ``.h5``                      afmformats' own export formats
any other ``.csv``, ``.tsv``,          :mod:`afmfit.curves.plaintext` (layouts, units and
``.txt``, ``.dat``                     ``# key: value`` metadata: docs/file-formats.md)
=====================================  ===========================================

Calibration given as keyword arguments (CLI ``--k``, ``--invols``, ``--tip-radius``) overrides
the file's. For vendor files whose force was computed with the file's own calibration, the
force is rescaled: ``F_new = F_file · (k_new / k_file) · (s_new / s_file)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from afmfit.curves.curve import (
    OVERRIDE_OPTIONS,
    POISSON_RATIO,
    SENSITIVITY,
    SPRING_CONSTANT,
    TIP_RADIUS,
    Curve,
    check_calibration,
    set_overrides,
)
from afmfit.curves.formats import SUPPORTED_SUFFIXES, LoadRequest, Recipe, recipes_for
from afmfit.curves.preprocess import check_convertible
from afmfit.errors import InputError

__all__ = ["SUPPORTED_SUFFIXES", "load_curves"]

_OPTION = OVERRIDE_OPTIONS


def _check_override(key: str, value: Any) -> float | None:
    if value is None:
        return None
    option, unit = _OPTION[key]
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if key == POISSON_RATIO:
        ok = math.isfinite(number) and -1 < number <= 0.5
    else:
        ok = math.isfinite(number) and number > 0
    if not ok:
        what = "a number in (-1, 0.5]" if key == POISSON_RATIO else f"a positive number in {unit}"
        raise InputError(f"{option} must be {what}, got {value!r}")
    if key == SPRING_CONSTANT:  # N/m whatever the file (an InvOLS is m/A for NT-MDT's nA)
        return check_calibration(key, number, option)
    return number


def load_curves(
    path: str | Path,
    *,
    k: float | None = None,
    invols: float | None = None,
    units: Mapping[str, str] | str | None = None,
    tip_radius: float | None = None,
    poisson_ratio: float | None = None,
    strict: bool = True,
) -> list[Curve]:
    """All force curves in `path`, with calibration metadata in SI.

    Parameters
    ----------
    path : str or Path
        A file of a registered format (:data:`SUPPORTED_SUFFIXES`).
    k, invols, tip_radius, poisson_ratio : float, optional
        Spring constant (N/m), deflection sensitivity (m/V), tip radius (m) and Poisson's
        ratio replacing the file's values (a vendor force computed with the file's k and
        sensitivity is rescaled).
    units : mapping or str, optional
        Units of table columns whose header has none, e.g. ``{"force": "nN"}`` or
        ``"force=nN,height=nm"`` (plain tables only).
    strict : bool
        Check now that tip position and force can be computed.

    Returns
    -------
    list of Curve
        One per curve in the file.

    Raises
    ------
    InputError
        A bad override, a missing file or directory, an unsupported suffix, a file no recipe
        recognises or reads, or (strict) a missing quantity, named with the option that
        supplies it.
    """
    request = _request(path, k, invols, units, tip_radius, poisson_ratio)
    recipe, curves = _load_with_recipes(request, request.path.suffix.lower())
    if not recipe.calibrates:
        for curve in curves:
            set_overrides(curve.metadata, curve.provenance, request.overrides)
    if strict:
        for curve in curves:
            check_convertible(curve)
    return curves


def iter_curves(
    path: str | Path,
    *,
    k: float | None = None,
    invols: float | None = None,
    units: Mapping[str, str] | str | None = None,
    tip_radius: float | None = None,
    poisson_ratio: float | None = None,
    strict: bool = True,
    start: int = 0,
    stop: int | None = None,
) -> tuple[int, Iterator[Curve], bool]:
    """The curves start..stop-1 of `path` one at a time: what :func:`load_curves` returns,
    without holding the file's curves at once where its format streams (the fast JPK
    reader: a force map of any size costs one curve's memory).

    Parameters
    ----------
    path, k, invols, units, tip_radius, poisson_ratio, strict
        As for :func:`load_curves`.
    start, stop : int
        The range of curve numbers (stop None: to the end).

    Returns
    -------
    n_curves : int
        Curves in the file.
    curves : iterator of Curve
        The curves of the range; a curve that cannot be used raises InputError when reached.
    streamed : bool
        Whether they are read one at a time (else the file was loaded whole).

    Raises
    ------
    InputError
        As :func:`load_curves`, for what is found before the first curve.
    """
    request = _request(path, k, invols, units, tip_radius, poisson_ratio)
    suffix = request.path.suffix.lower()
    recipe = next((r for r in recipes_for(suffix) if r.accepts(request)), None)
    got = None
    if recipe is not None and recipe.stream is not None and not (
            request.units and not recipe.units):  # (load_curves says why --units is wrong)
        got = recipe.stream(request, start, stop)
    if got is not None:  # else declined: load_curves tries the recipes in their order
        n, it = got

        def checked(it=it) -> Iterator[Curve]:
            for curve in it:
                if strict:
                    check_convertible(curve)
                yield curve

        return n, checked(), True
    curves = load_curves(path, k=k, invols=invols, units=units, tip_radius=tip_radius,
                         poisson_ratio=poisson_ratio, strict=strict)
    return len(curves), iter(curves[start:stop]), False


def _request(path, k, invols, units, tip_radius, poisson_ratio) -> LoadRequest:
    """The checked load request of `path` (overrides in SI)."""
    if not isinstance(path, Path):
        path = Path(path)
    overrides = {
        SPRING_CONSTANT: _check_override(SPRING_CONSTANT, k),
        SENSITIVITY: _check_override(SENSITIVITY, invols),
        TIP_RADIUS: _check_override(TIP_RADIUS, tip_radius),
        POISSON_RATIO: _check_override(POISSON_RATIO, poisson_ratio),
    }
    overrides = {key: v for key, v in overrides.items() if v is not None}
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a directory; give a force-curve file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: the file is empty (0 bytes); copy or export it again")
    suffix = path.suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        raise InputError(
            f"{path}: unsupported file type '{path.suffix}'; supported: "
            + ", ".join(SUPPORTED_SUFFIXES)
        )
    return LoadRequest(path, units=units, overrides=overrides)


def _load_with_recipes(request: LoadRequest, suffix: str) -> tuple[Recipe, list[Curve]]:
    """The first recipe for `suffix` that sniffs yes and does not decline, and its curves."""
    path = request.path
    for recipe in recipes_for(suffix):
        if not recipe.accepts(request):
            continue
        if request.units and not recipe.units:
            raise InputError(
                f"{path}: --units applies to plain CSV/TSV tables only; vendor files carry "
                "their units"
            )
        curves = recipe.load(request)
        if curves is not None:
            return recipe, list(curves)
    raise InputError(
        f"{path}: no reader recognises this '{path.suffix}' file; readers for the suffix: "
        + ", ".join(r.name for r in recipes_for(suffix))
    )
