"""Synthetic raw AFM force-distance curves: experiment planning, sample files, round-trip tests.

A raw curve is sampled at uniform cantilever base heights h (decreasing toward the sample);
at each h the force solves the cantilever-sample equilibrium F = F_model(contact − h − F/k)
(a bracketed secant, to a few ulps), then the measured force gets Gaussian noise and a
baseline artefact offset + tilt·(h − contact). :func:`synth_curve` returns a DataFrame with the
columns of a plain table and the calibration in ``df.attrs``; :func:`write_curve_csv` writes a
file :func:`afmfit.curves.load_curves` reads back. Method and an example:
docs/method/solver-and-table.md ("Synthetic curves"). SI units.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from afmfit.curves.plaintext import METADATA_KEYS, normalise_name
from afmfit.errors import InputError

__all__ = ["DEFLECTION_UNITS", "solve_equilibrium", "synth_curve", "write_curve_csv"]

ForceModel = Callable[[np.ndarray], np.ndarray]

#: ``deflection`` argument of :func:`synth_curve` -> column name
DEFLECTION_UNITS = {"force": "force (N)", "m": "deflection (m)", "V": "deflection (V)"}

#: SI unit written after a numeric value of a calibration key (canonical name)
_META_UNITS = {
    "spring constant": "N/m",
    "sensitivity": "m/V",
    "tip radius": "m",
    "poisson ratio": "",
}
_META_CANON = {a: c for c, (_, _, aliases) in METADATA_KEYS.items() for a in aliases}

_EPS = float(np.finfo(float).eps)


# --------------------------------------------------------------------------------------
# cantilever equilibrium
# --------------------------------------------------------------------------------------
def _model_force(force_model: ForceModel, delta: np.ndarray) -> np.ndarray:
    """F_model on δ > 0 (0 elsewhere, the model is not called there); checks the values."""
    delta = np.asarray(delta, dtype=float)
    out = np.zeros_like(delta)
    pos = delta > 0
    if np.any(pos):
        f = np.asarray(force_model(delta[pos]), dtype=float)
        if f.shape != (int(np.count_nonzero(pos)),):
            f = np.broadcast_to(f, delta[pos].shape)
        if not np.all(np.isfinite(f)) or np.any(f < 0):
            bad = delta[pos][~(np.isfinite(f) & (f >= 0))][0]
            raise InputError(
                f"force_model must return finite forces >= 0 for indentations > 0 "
                f"(got {f[~(np.isfinite(f) & (f >= 0))][0]!r} N at δ = {bad:g} m)"
            )
        out[pos] = f
    return out


def solve_equilibrium(
    force_model: ForceModel, k: float, s, *, maxiter: int = 400
) -> tuple[np.ndarray, np.ndarray]:
    """Indentation δ and force F of a cantilever pushed a distance ``s = contact − h``.

    Solves ``δ + F_model(δ)/k = s`` for δ in [0, s] (vectorised; δ = s, F = 0 where the
    model force is 0, and δ = s ≤ 0, F = 0 out of contact), for a model force that is
    continuous and increasing in δ. Illinois regula falsi on the bracket, with a bisection
    step whenever the bracket did not halve over the last two iterations (so at most 3
    iterations per halving, typically 3-10 in all; a secant point next to an end is
    pushed 2 ulps inside, as in Dekker's method); stops when the bracket is 4 ulps wide
    (δ is its midpoint) or the residual is exactly 0.

    Parameters
    ----------
    force_model : callable
        ``F_N = force_model(delta_m)``, vectorised, continuous, increasing, >= 0.
    k : float
        Spring constant (N/m).
    s : array_like
        Push distance contact − h (m).
    maxiter : int
        Iteration cap of the bracketed secant.

    Returns
    -------
    (ndarray, ndarray)
        δ (m) and ``F_model(δ)`` (N).
    """
    s = np.asarray(s, dtype=float)
    k = float(k)
    delta = np.where(s > 0, 0.0, s)
    force = np.zeros_like(s)
    idx = np.flatnonzero(s > 0)
    if idx.size == 0:
        return delta, force
    sv = s[idx]
    a = np.zeros_like(sv)  # g(a) < 0
    b = sv.copy()  # g(b) >= 0
    ga = -sv
    gb = _model_force(force_model, b) / k  # g(s) = F(s)/k
    root = np.where(gb <= 0, b, np.nan)  # model force 0 at s: not in contact yet
    act = np.flatnonzero(gb > 0)
    side = np.zeros(sv.size, dtype=np.int8)  # endpoint replaced last: -1 a, +1 b
    w1 = np.full(sv.size, np.inf)  # bracket width one and two iterations ago
    w2 = np.full(sv.size, np.inf)
    for _ in range(maxiter):
        if act.size == 0:
            break
        aa, bb, gaa, gbb = a[act], b[act], ga[act], gb[act]
        w = bb - aa
        x = bb - gbb * (w / (gbb - gaa))
        # a secant point within 2 ulps of an end (converged from one side) is moved 2 ulps
        # inside, so that the next bracket may be that narrow (as in Dekker's method)
        tol = 2.0 * _EPS * bb
        x = np.where(x - aa < tol, aa + tol, x)
        x = np.where(bb - x < tol, bb - tol, x)
        # bisect if the secant point is not strictly inside the bracket, or if the bracket
        # did not halve over the last two iterations (keeps the bisection's guarantee)
        bisect = ~((x > aa) & (x < bb)) | (w > 0.5 * w2[act])
        x = np.where(bisect, 0.5 * (aa + bb), x)
        w2[act] = w1[act]
        w1[act] = w
        gx = x + _model_force(force_model, x) / k - sv[act]
        neg = gx < 0  # x replaces a
        # Illinois: halve the residual of an endpoint retained twice in a row
        sd = side[act]
        gbb = np.where(neg & (sd == -1), 0.5 * gbb, gbb)
        gaa = np.where(~neg & (sd == 1), 0.5 * gaa, gaa)
        a[act] = np.where(neg, x, aa)
        ga[act] = np.where(neg, gx, gaa)
        b[act] = np.where(neg, bb, x)
        gb[act] = np.where(neg, gbb, gx)
        side[act] = np.where(neg, -1, 1)
        exact = gx == 0
        root[act[exact]] = x[exact]
        narrow = ~exact & ((b[act] - a[act]) <= 4.0 * _EPS * b[act])
        fin = act[narrow]
        root[fin] = 0.5 * (a[fin] + b[fin])
        act = act[~(exact | narrow)]
    if act.size:
        raise RuntimeError(f"cantilever equilibrium not converged at {act.size} heights")
    dsol = root
    delta[idx] = dsol
    force[idx] = _model_force(force_model, dsol)
    return delta, force


# --------------------------------------------------------------------------------------
# curves
# --------------------------------------------------------------------------------------
def _positive(name: str, value, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise InputError(f"{name} must be a finite number {need}, got {value!r}")
    return v


def _checked(k, approach_range_m, delta_max_m, noise_N, contact_m, tilt_N_per_m, offset_N,
             n_points, deflection, invols):
    """synth_curve's arguments as validated floats (InputError naming the bad one)."""
    k = _positive("k", k)
    approach_range_m = _positive("approach_range_m", approach_range_m, allow_zero=True)
    delta_max_m = _positive("delta_max_m", delta_max_m)
    noise_N = _positive("noise_N", noise_N, allow_zero=True)
    contact_m = float(contact_m)
    tilt = float(tilt_N_per_m)
    offset = float(offset_N)
    if not all(math.isfinite(v) for v in (contact_m, tilt, offset)):
        raise InputError("contact_m, tilt_N_per_m and offset_N must be finite numbers")
    if not isinstance(n_points, numbers.Integral) or n_points < 2:
        raise InputError(f"n_points must be an integer >= 2, got {n_points!r}")
    if deflection not in DEFLECTION_UNITS:
        raise InputError(
            f"deflection must be one of {', '.join(map(repr, DEFLECTION_UNITS))}, "
            f"got {deflection!r}"
        )
    if invols is not None:
        invols = _positive("invols", invols)
    if deflection == "V" and invols is None:
        raise InputError("deflection='V' needs invols (the deflection sensitivity, m/V)")

    return k, approach_range_m, delta_max_m, noise_N, contact_m, tilt, offset, invols


def synth_curve(
    force_model: ForceModel,
    *,
    k: float,
    contact_m: float,
    approach_range_m: float,
    delta_max_m: float,
    n_points: int,
    noise_N: float = 0.0,
    tilt_N_per_m: float = 0.0,
    offset_N: float = 0.0,
    retract: bool = True,
    seed=None,
    deflection: str = "force",
    invols: float | None = None,
    retract_model: ForceModel | None = None,
) -> pd.DataFrame:
    """A raw force-distance curve sampled uniformly in base height (see module docstring).

    force_model: vectorised ``F_N = force_model(delta_m)``, continuous, increasing, >= 0;
        called only at δ > 0 (F = 0 for δ <= 0), so e.g. ``reference.hertz_force`` works.
    k: spring constant (N/m). contact_m: tip position at first contact (m), the sample
        surface in the tip-position frame; the loader's ``indentation(p, contact_m)`` gives
        the true δ. approach_range_m: pre-contact travel (m): the approach starts at base
        height ``contact_m + approach_range_m`` (force 0 there) and ends where δ =
        delta_max_m, i.e. at ``h = contact_m − delta_max_m − F_model(delta_max_m)/k``.
    n_points: points per segment, uniformly spaced in height.
    noise_N: standard deviation of white Gaussian noise on the measured force (N), drawn
        independently for each segment from ``numpy.random.default_rng(seed)``.
    tilt_N_per_m, offset_N: baseline artefact ``offset_N + tilt_N_per_m·(h − contact_m)``
        added to the measured force (not felt by the cantilever).
    retract: add a retract segment: the approach heights reversed (starting at the turning
        point, which both segments contain), with the same elastic force (no hysteresis)
        unless ``retract_model`` gives another force law for it.
    deflection: ``"force"`` writes ``force (N)``; ``"m"`` writes ``deflection (m)`` =
        F_measured/k; ``"V"`` writes ``deflection (V)`` = F_measured/(k·invols) and needs
        ``invols`` (InvOLS, m/V).

    Returns a DataFrame with columns ``height (m)``, the load column, ``segment``
    (``approach``/``retract``), approach rows first (height decreasing), then retract rows.
    ``df.attrs`` holds header metadata for :func:`write_curve_csv`: ``spring constant``
    ``(k, "N/m")``, ``sensitivity`` ``(invols, "m/V")`` when given, and the truth:
    ``true contact point`` (m), ``true delta max`` (m), ``true noise`` (N),
    ``true tilt`` (N/m), ``true offset`` (N).
    """
    k, approach_range_m, delta_max_m, noise_N, contact_m, tilt, offset, invols = _checked(
        k, approach_range_m, delta_max_m, noise_N, contact_m, tilt_N_per_m, offset_N,
        n_points, deflection, invols)
    f_max = float(_model_force(force_model, np.array([delta_max_m]))[0])
    h_start = contact_m + approach_range_m
    h_end = contact_m - delta_max_m - f_max / k
    height = np.linspace(h_start, h_end, int(n_points))
    _, f_app = solve_equilibrium(force_model, k, contact_m - height)
    rng = np.random.default_rng(seed)

    def measured(h, f):
        out = f + offset + tilt * (h - contact_m)
        if noise_N > 0:
            out = out + noise_N * rng.standard_normal(h.size)
        return out

    heights = [height]
    forces = [measured(height, f_app)]
    segments = [np.full(height.size, "approach", dtype=object)]
    if retract:
        h_ret = height[::-1].copy()
        if retract_model is None:
            f_ret = f_app[::-1].copy()
        else:
            _, f_ret = solve_equilibrium(retract_model, k, contact_m - h_ret)
        heights.append(h_ret)
        forces.append(measured(h_ret, f_ret))
        segments.append(np.full(h_ret.size, "retract", dtype=object))
    h_all = np.concatenate(heights)
    f_all = np.concatenate(forces)
    if deflection == "force":
        load = f_all
    elif deflection == "m":
        load = f_all / k
    else:
        load = f_all / k / invols
    df = pd.DataFrame(
        {
            "height (m)": h_all,
            DEFLECTION_UNITS[deflection]: load,
            "segment": np.concatenate(segments),
        }
    )
    attrs: dict[str, Any] = {"spring constant": (k, "N/m")}
    if invols is not None:
        attrs["sensitivity"] = (invols, "m/V")
    attrs.update(
        {
            "true contact point": (contact_m, "m"),
            "true delta max": (delta_max_m, "m"),
            "true noise": (noise_N, "N"),
            "true tilt": (tilt, "N/m"),
            "true offset": (offset, "N"),
        }
    )
    df.attrs = attrs
    return df


# --------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------
def _canonical_key(key: str) -> str:
    """Canonical calibration key for an alias ('k' -> 'spring constant'), else the name."""
    n = normalise_name(key)
    return _META_CANON.get(n, n)


def _format_value(key: str, value) -> str:
    unit = None
    if isinstance(value, tuple):
        if len(value) != 2:
            raise InputError(f"metadata '{key}': give a value or a (value, unit) pair")
        value, unit = value
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        v = float(value)
        if not math.isfinite(v):
            raise InputError(f"metadata '{key}': {value!r} is not a finite number")
        if unit is None:
            unit = _META_UNITS.get(_canonical_key(key), "")
        text = f"{v!r} {unit}".rstrip()
    else:
        text = str(value) if unit is None else f"{value} {unit}"
    return text


def _header_lines(metadata: Mapping[str, Any]) -> list[str]:
    lines = []
    for key, value in metadata.items():
        key = str(key).strip()
        text = _format_value(key, value)
        if not key or ":" in key or any(c in key + text for c in "\r\n"):
            raise InputError(
                f"metadata key {key!r} / value {text!r}: keys must be non-empty without ':', "
                "and neither may contain line breaks"
            )
        lines.append(f"# {key}: {text}")
    return lines


def write_curve_csv(df: pd.DataFrame, path, metadata: Mapping[str, Any] | None = None) -> Path:
    """Write a curve of :func:`synth_curve` as a CSV table with ``# key: value`` header lines.

    The header holds ``df.attrs`` (calibration and truth from :func:`synth_curve`), updated by
    `metadata`; keys are matched through the loader's aliases (``k`` replaces ``spring
    constant``), and a value ``None`` drops a key. Values: a number (written with ``repr``,
    exact round trip; calibration keys get their SI unit: N/m, m/V, m), a string (verbatim)
    or a ``(value, unit)`` pair, e.g. ``{"true E": (5e3, "Pa")}`` -> ``# true E: 5000.0 Pa``.
    Calibration keys the loader reads: ``spring constant``, ``sensitivity``, ``tip radius``,
    ``poisson ratio`` (see :mod:`afmfit.curves.plaintext`); other keys end up as text in
    ``Curve.metadata`` under their normalised name (``true e``).

    Data: the DataFrame's columns (their names are the headers, e.g. ``height (m)``), comma
    separated, floats as ``repr`` (17 significant digits at most, exact). Written atomically:
    to a temporary file in the same folder, then ``os.replace``; the temporary file is removed
    on failure.

    Parameters
    ----------
    df : DataFrame
        A curve of :func:`synth_curve`.
    path : path
        The file to write.
    metadata : mapping, optional
        Header entries to add, replace (None drops one).

    Returns
    -------
    Path
        `path`.

    Raises
    ------
    InputError
        Column names or values the loader would reject (commas, line breaks, non-finite
        numbers).
    """
    path = Path(path)
    merged: dict[str, Any] = {}
    canon_of: dict[str, str] = {}
    for source in (dict(df.attrs), dict(metadata or {})):
        for key, value in source.items():
            c = _canonical_key(str(key))
            if c in canon_of:
                merged.pop(canon_of[c], None)
            if value is None:
                canon_of.pop(c, None)
                continue
            canon_of[c] = str(key)
            merged[str(key)] = value
    # calibration keys first, in the loader's order, then the rest as given
    order = {c: i for i, c in enumerate(METADATA_KEYS)}
    keys = sorted(merged, key=lambda kk: order.get(_canonical_key(kk), len(order)))
    lines = _header_lines({kk: merged[kk] for kk in keys})
    columns = [str(c) for c in df.columns]
    if any("," in c or "\n" in c for c in columns):
        raise InputError(f"column names must not contain ',' or line breaks: {columns}")
    lines.append(", ".join(columns))
    cols = []
    for c in df.columns:
        s = df[c]
        if pd.api.types.is_numeric_dtype(s) and not pd.api.types.is_bool_dtype(s):
            arr = s.to_numpy(dtype=float)
            if not np.all(np.isfinite(arr)):
                raise InputError(f"column '{c}' has non-finite values; the loader rejects them")
            cols.append([repr(v) for v in arr.tolist()])
        else:
            vals = [str(v) for v in s.tolist()]
            if any("," in v or "\n" in v for v in vals):
                raise InputError(f"column '{c}' has values with ',' or line breaks")
            cols.append(vals)
    lines.extend(", ".join(row) for row in zip(*cols, strict=True))
    text = "\n".join(lines) + "\n"

    from .atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    return path
