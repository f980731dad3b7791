"""Curve access for the fits: a Prepared segment, a Curve or arrays as (z, F, noise) data.

Every fitting function takes a :class:`~afmfit.curves.Prepared` segment, a
:class:`~afmfit.curves.Curve` (prepared with the defaults), or a pair of arrays ``(z, F)``:
tip position (m, decreasing toward the sample) and baseline-corrected force (N, positive in
contact). The indentation is ``δ = z0 − z`` for a contact point z0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from afmfit.curves import Curve, NoContactError, Prepared, contact_point, prepare
from afmfit.curves.preprocess import Baseline, fit_baseline, robust_noise
from afmfit.errors import InputError

CurveLike = Prepared | Curve | Sequence[np.ndarray]


@dataclass(frozen=True)
class _Data:
    label: str
    z: np.ndarray  # far to near (decreasing)
    f: np.ndarray
    noise: float  # baseline noise σ [N], > 0
    prepared: Prepared


def _prepared_from_arrays(z, f, label: str = "arrays", segment: str = "approach") -> Prepared:
    z = np.asarray(z, dtype=float).ravel()
    f = np.asarray(f, dtype=float).ravel()
    if z.size != f.size:
        raise InputError(f"{label}: z has {z.size} points but F has {f.size}")
    if z.size < 5:
        raise InputError(f"{label}: {z.size} points; need at least 5")
    if not (np.all(np.isfinite(z)) and np.all(np.isfinite(f))):
        raise InputError(f"{label}: non-finite tip position or force values")
    if z[0] < z[-1]:  # make it far to near
        z, f = z[::-1].copy(), f[::-1].copy()
    base = fit_baseline(z, f, tilt=False)  # only for the noise; nothing subtracted
    return Prepared(
        label=label,
        segment=segment,
        tip_position_m=z,
        force_N=f,
        baseline=Baseline(0.0, 0.0, base.noise_N, base.n_points),
        force_flipped=False,
        height_flipped=False,
        processed=False,
    )


def _as_prepared(data: CurveLike, segment: str = "approach") -> Prepared:
    if isinstance(data, Prepared):
        return data
    if isinstance(data, Curve):
        return prepare(data, segment)
    if isinstance(data, Sequence | tuple) and len(data) == 2:
        return _prepared_from_arrays(data[0], data[1], segment=segment)
    raise InputError(
        "a curve must be a Prepared segment, a Curve, or a pair of arrays (z, F); got "
        f"{type(data).__name__}"
    )


def _data(data: CurveLike) -> _Data:
    p = _as_prepared(data)
    z, f = p.tip_position_m, p.force_N
    order_ok = z.size < 2 or z[0] >= z[-1]
    if not order_ok:
        z, f = z[::-1], f[::-1]
    noise = float(p.noise_N)
    if not noise > 0:
        noise = robust_noise(f)
    if not noise > 0:
        noise = 1e-6 * float(np.max(np.abs(f))) if f.size and np.any(f) else 1e-30
    return _Data(p.label, z, f, noise, p)


def _retract_of(data: CurveLike) -> Prepared | None:
    if isinstance(data, Curve) and data.retract is not None and len(data.retract) > 0:
        return prepare(data, "retract")
    return None


def _onset_guesses(d: _Data) -> list[float]:
    """Contact points [m] of the ROV and baseline onset methods (those that find one), once
    per prepared segment (each of its fits' grids starts from them)."""
    p = d.prepared
    key = ("onset_guesses", p.tip_position_m.tobytes(), p.force_N.tobytes())
    return list(p.cached(key, lambda: _onset_guesses_of(p)))


def _onset_guesses_of(prepared: Prepared) -> tuple[float, ...]:
    out = []
    for method in ("rov", "baseline"):
        try:
            out.append(contact_point(prepared, method).contact_m)
        except (NoContactError, InputError):
            continue
    return tuple(out)


def fit_window(z, z0, delta_max=None, delta_min=None) -> np.ndarray:
    """The points fitted for contact point z0.

    Parameters
    ----------
    z : array_like
        Tip positions [m].
    z0 : float
        Contact point [m].
    delta_max : float, optional
        Keep δ = z0 − z ≤ `delta_max` [m] (all if None).
    delta_min : float, optional
        Leave out 0 < δ < `delta_min` [m] (the non-contact part always stays).

    Returns
    -------
    ndarray of bool
        Mask of the points fitted.
    """
    dd = z0 - np.asarray(z)
    keep = np.ones(dd.size, dtype=bool) if delta_max is None else dd <= delta_max
    if delta_min:
        keep &= ~((dd > 0) & (dd < delta_min))
    return keep
