"""From a raw :class:`~afmfit.curves.model.Curve` to tip position and baseline-corrected force.

Steps of :func:`prepare` (all SI):

1. Force from the file's force, or from deflection: ``F = k · d`` with ``d = s · V`` for a
   deflection in volts (k: spring constant, s: sensitivity/InvOLS).
2. Sign conventions, judged on the approach segment and applied to both segments: the force
   must rise (become positive) in contact, and in plain tables the height must decrease toward
   the sample. A curve whose force falls in contact (e.g. exported with the opposite
   deflection sign) is negated; so is a table whose height increases toward the sample.
3. Baseline: a line ``a·x + b`` fitted to the pre-contact part of force against position
   (height, or tip position if no height) is subtracted (``tilt=False``: only the offset).
4. Tip position ``z = height + F / k`` (F after the baseline correction; this reproduces
   afmformats/nanite's ``tip position = height (measured) + force / k`` up to a constant).
   For already processed curves ``z = −δ``.

The arrays of a :class:`Prepared` run from far to near the sample (``z`` decreasing), for the
retract segment too. :func:`indentation` gives ``δ = contact − z`` (> 0 in contact) and F.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afmfit.curves.model import SENSITIVITY, SPRING_CONSTANT, Curve, Segment
from afmfit.errors import InputError

#: first guess of the pre-contact part: this fraction of the points farthest from the sample
INITIAL_BASELINE_FRACTION = 0.25
#: departure from the baseline, in noise σ, that marks the contact in the baseline fit
BASELINE_THRESHOLD_SIGMA = 5.0


@dataclass(frozen=True)
class Baseline:
    """Line ``slope·x + offset`` subtracted from the force; x is height or tip position (m)."""

    slope_N_per_m: float
    offset_N: float
    noise_N: float  # standard deviation of the pre-contact force about the line
    n_points: int  # points used for the fit (the first ones, far from the sample)


@dataclass(frozen=True)
class Prepared:
    """One segment ready for contact detection and fitting; arrays run from far to near."""

    label: str
    segment: str
    tip_position_m: np.ndarray
    force_N: np.ndarray
    baseline: Baseline
    force_flipped: bool
    height_flipped: bool
    processed: bool

    @property
    def noise_N(self) -> float:
        return self.baseline.noise_N

    def __len__(self) -> int:
        return int(self.tip_position_m.size)


def _raw_force(curve: Curve, seg: Segment) -> np.ndarray:
    if seg.force_N is not None:
        return seg.force_N.copy()
    if seg.deflection_m is not None:
        k = curve.require(
            SPRING_CONSTANT,
            "spring constant to convert deflection to force",
            "--k N/m",
            "spring constant: 0.1 N/m",
        )
        return seg.deflection_m * k
    if seg.deflection_V is not None:
        s = curve.require(
            SENSITIVITY,
            "sensitivity (InvOLS) to convert deflection in V to m",
            "--invols m/V",
            "sensitivity: 50 nm/V",
        )
        k = curve.require(
            SPRING_CONSTANT,
            "spring constant to convert deflection to force",
            "--k N/m",
            "spring constant: 0.1 N/m",
        )
        return seg.deflection_V * s * k
    raise InputError(f"{curve.label}: the {seg.name} segment has no force or deflection data")


def _raw_position(curve: Curve, seg: Segment) -> tuple[np.ndarray, str]:
    if seg.indentation_m is not None:
        return -seg.indentation_m, "indentation"
    if seg.tip_position_m is not None:
        return seg.tip_position_m.copy(), "tip"
    if seg.height_m is not None:
        return seg.height_m.copy(), "height"
    raise InputError(
        f"{curve.label}: the {seg.name} segment has no height, tip position or indentation"
    )


def _needs_k(curve: Curve) -> bool:
    seg = curve.approach
    return seg.indentation_m is None and seg.tip_position_m is None and seg.height_m is not None


def check_convertible(curve: Curve) -> None:
    """Raise InputError now if tip position or force cannot be computed (missing k, InvOLS)."""
    for seg in (curve.approach, curve.retract):
        if seg is None or len(seg) == 0:
            continue
        _raw_force(curve, seg)
        _raw_position(curve, seg)
    if _needs_k(curve):
        curve.require(
            SPRING_CONSTANT,
            "spring constant to convert height to tip position",
            "--k N/m",
            "spring constant: 0.1 N/m",
        )


def robust_noise(force: np.ndarray) -> float:
    """Noise σ from the median absolute point-to-point difference (insensitive to slopes)."""
    if force.size < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(np.diff(force))) / np.sqrt(2.0))


def _orientation(x: np.ndarray, force: np.ndarray) -> tuple[int, int]:
    """(position sign, force sign) making the contact the low-x end with rising force.

    The contact end is the x-extreme (2 % of the points) whose force departs most from the
    median force; returns (1, 1) when neither end stands 10 σ out of the noise.
    """
    n = x.size
    if n < 20:
        return 1, 1
    order = np.argsort(x, kind="stable")
    m = max(3, n // 50)
    f_lo = float(np.mean(force[order[:m]]))
    f_hi = float(np.mean(force[order[-m:]]))
    ref = float(np.median(force))
    sigma = robust_noise(force[order])
    contact_low = abs(f_lo - ref) >= abs(f_hi - ref)
    rise = (f_lo - f_hi) if contact_low else (f_hi - f_lo)
    if abs(rise) <= 10 * sigma:
        return 1, 1
    return (1 if contact_low else -1), (1 if rise > 0 else -1)


def fit_baseline(x: np.ndarray, force: np.ndarray, *, tilt: bool = True) -> Baseline:
    """Fit the pre-contact baseline of a far-to-near segment (iterated 3 times).

    Start from the first :data:`INITIAL_BASELINE_FRACTION` of the points, find where the
    residual last rises above :data:`BASELINE_THRESHOLD_SIGMA` σ, refit on the points up to
    85 % of that index.
    """
    n = x.size
    if n < 3:
        off = float(np.mean(force)) if n else 0.0
        return Baseline(0.0, off, 0.0, n)
    m = max(min(n, 5), int(INITIAL_BASELINE_FRACTION * n))
    slope = offset = 0.0
    sigma = 0.0
    noise = robust_noise(force)  # the same in every iteration
    for _ in range(3):
        xs, fs = x[:m], force[:m]
        if tilt and m >= 3 and xs.max() > xs.min():  # np.ptp(xs) > 0
            slope, offset = (float(v) for v in np.polyfit(xs, fs, 1))
        else:
            slope, offset = 0.0, float(np.mean(fs))
        resid = force - (slope * x + offset)
        sigma = float(np.std(resid[:m], ddof=min(2, m - 1)))
        threshold = BASELINE_THRESHOLD_SIGMA * max(sigma, noise)
        below = np.flatnonzero(resid <= threshold)
        contact = int(below[-1]) + 1 if below.size else 0
        new_m = max(min(n, 5), int(0.85 * contact))
        if new_m == m:
            break
        m = new_m
    return Baseline(slope, offset, sigma, m)


def _far_to_near(*arrays: np.ndarray, x: np.ndarray) -> list[np.ndarray]:
    if x.size >= 2 and x[0] < x[-1]:
        return [a[::-1].copy() for a in arrays]
    return [a.copy() for a in arrays]


def prepare(
    curve: Curve,
    segment: str = "approach",
    *,
    baseline: bool | None = None,
    tilt: bool = True,
) -> Prepared:
    """Tip position and baseline-corrected force of one segment (see module docstring).

    `baseline`: subtract the fitted baseline (default: yes, except for curves given as
    indentation and force, which are taken as already processed).
    """
    if baseline is None:
        baseline = not curve.is_processed
    seg = curve.segment(segment)
    app = curve.approach
    check_convertible(curve)

    # sign conventions, from the approach segment
    x_app, kind = _raw_position(curve, app)
    f_app = _raw_force(curve, app)
    x_sign, f_sign = _orientation(x_app, f_app)
    if not curve.is_table or kind == "indentation":
        x_sign = 1  # afmformats and processed curves have a defined position convention

    if seg is app:
        x, force = x_app, f_app
    else:
        x, kind = _raw_position(curve, seg)
        force = _raw_force(curve, seg)
    x = x * x_sign
    force = force * f_sign
    x, force = _far_to_near(x, force, x=x)

    if baseline:
        base = fit_baseline(x, force, tilt=tilt)
        force = force - (base.slope_N_per_m * x + base.offset_N)
        # noise about the line, re-measured after subtraction
    else:
        base0 = fit_baseline(x, force, tilt=tilt)
        base = Baseline(0.0, 0.0, base0.noise_N, base0.n_points)

    if kind == "height":
        k = float(curve.metadata[SPRING_CONSTANT])
        z = x + force / k
    else:
        z = x
    return Prepared(
        label=curve.label,
        segment=segment,
        tip_position_m=z,
        force_N=force,
        baseline=base,
        force_flipped=f_sign < 0,
        height_flipped=x_sign < 0,
        processed=kind == "indentation",
    )


def as_prepared(data: Curve | Prepared, segment: str = "approach") -> Prepared:
    """`data` itself if already prepared, else :func:`prepare` with the defaults."""
    if isinstance(data, Prepared):
        return data
    return prepare(data, segment)


def indentation(
    data: Curve | Prepared,
    contact_point: float,
    *,
    segment: str = "approach",
    contact_only: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Indentation ``δ = contact_point − z`` (m, > 0 in contact) and force F (N).

    F is measured from the baseline, so it may be negative where the tip adheres. Points run
    from far to near the sample; `contact_only` keeps only δ > 0.
    """
    p = as_prepared(data, segment)
    delta = float(contact_point) - p.tip_position_m
    force = p.force_N
    if contact_only:
        keep = delta > 0
        return delta[keep], force[keep]
    return delta.copy(), force.copy()
