"""From a raw :class:`~afmfit.curves.curve.Curve` to tip position and baseline-corrected force.

Steps of :func:`prepare` (all SI):

1. Force from the file's force, or from deflection: ``F = k · d`` with ``d = s · V`` for a
   deflection in volts (k: spring constant, s: sensitivity/InvOLS).
2. Sign conventions, judged on the approach segment and applied to both segments: the force
   must rise (become positive) in contact, and in plain tables the height must decrease toward
   the sample. A curve whose force falls in contact (e.g. exported with the opposite
   deflection sign) is negated; so is a table whose height increases toward the sample.
3. Baseline (:func:`fit_baseline`): a window of the first, pre-contact points, iterated
   with the contact estimate until stable, ends a margin before the contact region; on it a
   line ``a·x + b`` against position (height; tip position if no height; base height
   ``−δ − F/k`` for indentation curves with k) is fitted, and its slope kept only when it
   exceeds :data:`TILT_SIGNIFICANCE` standard errors (else the offset only). It is
   subtracted; the choice, its reason and the window are recorded
   (:meth:`Prepared.describe`). Curves given as indentation: the window stays within the
   file's δ < 0 and only a significant offset or tilt is subtracted.
4. Tip position ``z = height + F / k`` (F after the baseline correction; this reproduces
   afmformats/nanite's ``tip position = height (measured) + force / k`` up to a constant).
   For already processed curves ``z = −δ`` (with k: ``−δ`` with the subtracted baseline's
   share of ``F/k`` removed).

The arrays of a :class:`Prepared` run from far to near the sample (``z`` decreasing), for the
retract segment too. :func:`indentation` gives ``δ = contact − z`` (> 0 in contact) and F.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from afmfit.curves.curve import SENSITIVITY, SPRING_CONSTANT, Curve, Segment
from afmfit.curves.robust import median, robust_noise
from afmfit.errors import InputError

#: departure from the baseline, in noise σ, that marks the contact in the baseline fit
BASELINE_THRESHOLD_SIGMA = 5.0
#: the tilt is corrected only when |slope| > this many standard errors of the slope
#: (two-sided significance 0.27 % for Gaussian noise); otherwise only the offset
TILT_SIGNIFICANCE = 3.0
#: the baseline window ends this many times the rise distance before the contact estimate
#: (rise distance: from the last point within σ of the baseline to the 5 σ departure)
MARGIN_FACTOR = 2.0
#: fewest points a baseline window is given (a shorter one is flagged in the reason)
MIN_BASELINE_POINTS = 10
#: most onset <-> baseline iterations
MAX_BASELINE_ITERATIONS = 12

#: baseline methods recorded in :class:`Baseline` and the preprocessing record
BASELINE_METHODS = ("offset+tilt", "offset", "none")


@dataclass(frozen=True)
class Baseline:
    """Line ``slope·x + offset`` subtracted from the force; x is height or tip position (m).

    The window is the first `n_points` points (far from the sample). `contact_index`: the
    contact estimate the window was cut from (index into the far-to-near arrays; None if
    no contact was found). `method` is one of :data:`BASELINE_METHODS`, `reason` says why.
    `slope_se_N_per_m`: standard error of the fitted slope; `tilt_significance`: |slope|/se.
    """

    slope_N_per_m: float
    offset_N: float
    noise_N: float  # standard deviation of the pre-contact force about the subtracted line
    n_points: int  # points used for the fit (the first ones, far from the sample)
    method: str = "offset+tilt"
    reason: str = ""
    contact_index: int | None = None
    slope_se_N_per_m: float = math.nan
    tilt_significance: float = math.nan
    iterations: int = 0
    converged: bool = True
    abscissa: str = "height"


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
    #: what the fits of this segment compute from it alone (the Hertz scan, the onset
    #: guesses), computed once (:meth:`cached`); a replaced copy starts empty
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def cached(self, key, compute):
        """``compute()``, computed once per `key` for this segment (its arrays are taken as
        read-only: a key that depends on them names them)."""
        try:
            return self._memo[key]
        except KeyError:
            out = self._memo[key] = compute()
            return out

    @property
    def noise_N(self) -> float:
        return self.baseline.noise_N

    def __len__(self) -> int:
        return int(self.tip_position_m.size)

    def describe(self, curve: Curve | None = None) -> dict:
        """The preprocessing record: plain JSON-able values, SI units (keys end in the unit).

        Positions (``*_m``) are tip positions, in the frame of the fitted contact point.
        With `curve`, also its spring constant and sensitivity.
        """
        b = self.baseline
        z = self.tip_position_m
        n = z.size
        end = float(z[b.n_points - 1]) if 0 < b.n_points <= n else None
        ci = b.contact_index
        contact = float(z[ci]) if ci is not None and 0 <= ci < n else None
        text = {
            "offset+tilt": "line (offset and tilt) on the pre-contact part",
            "offset": "offset only (mean of the pre-contact part)",
            "none": "none (force taken as given)",
        }[b.method]

        def num(v):
            return None if v is None or not math.isfinite(v) else float(v)

        out = {
            "segment": self.segment,
            "baseline": text,
            "baseline_method": b.method,
            "baseline_reason": b.reason,
            "baseline_slope_N_per_m": float(b.slope_N_per_m),
            "baseline_slope_se_N_per_m": num(b.slope_se_N_per_m),
            "baseline_tilt_significance": num(b.tilt_significance),
            "baseline_offset_N": float(b.offset_N),
            "baseline_noise_N": float(b.noise_N),
            "baseline_points": int(b.n_points),
            "baseline_abscissa": b.abscissa,
            "baseline_window_end_m": end,
            "baseline_contact_estimate_m": contact,
            "baseline_margin_m": None if end is None or contact is None else end - contact,
            "baseline_iterations": int(b.iterations),
            "baseline_converged": bool(b.converged),
            "force_flipped": self.force_flipped,
            "height_flipped": self.height_flipped,
            "processed_input": self.processed,
        }
        if curve is not None:
            out["spring_constant_N_per_m"] = curve.spring_constant
            out["sensitivity_m_per_V"] = curve.sensitivity
        return out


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
    """Check that tip position and force of `curve` can be computed.

    Parameters
    ----------
    curve : Curve

    Raises
    ------
    InputError
        Naming the missing quantity (k, InvOLS) and the option or header line that gives it.
    """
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


def _orientation(
    x: np.ndarray, force: np.ndarray, *, contact_low: bool | None = None
) -> tuple[int, int]:
    """(position sign, force sign) making the contact the low-x end with rising force.

    The contact end is `contact_low` when the position convention is known (vendor files,
    indentation), else the x-extreme (2 % of the points) whose force departs most from the
    median force; returns (1, 1) when neither end stands 10 σ out of the noise.
    """
    n = x.size
    if n < 20:
        return 1, 1
    order = np.argsort(x, kind="stable")
    m = max(3, n // 50)
    f_lo = float(np.mean(force[order[:m]]))
    f_hi = float(np.mean(force[order[-m:]]))
    sigma = robust_noise(force[order])
    if contact_low is None:
        ref = median(force)
        contact_low = abs(f_lo - ref) >= abs(f_hi - ref)
    rise = (f_lo - f_hi) if contact_low else (f_hi - f_lo)
    if abs(rise) <= 10 * sigma:
        return 1, 1
    return (1 if contact_low else -1), (1 if rise > 0 else -1)


def _initial_window(force: np.ndarray) -> int:
    """First guess of the baseline window, from the force range alone: 80 % of the points
    before the force last stays below 10 % of its rise (far-end level to maximum)."""
    n = force.size
    imax = int(np.argmax(force))
    level = median(force[: max(3, n // 20)])
    rise = float(force[imax]) - level
    if not rise > 0:
        return n
    below = np.flatnonzero(force[: imax + 1] - level <= 0.1 * rise)
    knee = int(below[-1]) + 1 if below.size else 0
    return int(0.8 * knee)


def _window_fit(x: np.ndarray, f: np.ndarray, tilt: bool):
    """(slope, offset, σ, se(slope), |slope|/se, method) of the baseline on the window."""
    # the sums as ndarray methods, the spread as np.std computes it (the same pairwise sums
    # and divisions, without the wrappers' cost, a third of this function's)
    m = x.size
    xm, fm = float(x.sum()) / m, float(f.sum()) / m
    dx, df = x - xm, f - fm
    sxx = float((dx ** 2).sum())
    a = float((dx * df).sum()) / sxx if m >= 3 and sxx > 0 else 0.0
    res = df - a * dx
    s_line = math.sqrt(float((res * res).sum()) / max(m - 2, 1))
    se = s_line / math.sqrt(sxx) if sxx > 0 else math.inf
    if se > 0:
        signif = abs(a) / se
    else:
        signif = math.inf if a != 0 else 0.0
    if tilt and signif > TILT_SIGNIFICANCE:
        return a, fm - a * xm, s_line, se, signif, "offset+tilt"
    s_off = math.sqrt(float((df ** 2).sum()) / (m - 1)) if m > 1 else 0.0  # np.std, ddof 1
    return 0.0, fm, s_off, se, signif, "offset"


def _contact_estimate(x, resid, sigma, n_sigma):
    """(contact index, departure index, start of the contact region) from baseline residuals,
    or None when the force never departs by n_sigma·σ.

    Departure: from there to the maximum the residual stays above n_sigma·σ. Contact: the
    last point before it within σ of the baseline. Region start: the contact, or the start
    of an adhesion well just before it (5-point running mean below −σ, deepest point below
    −n_sigma·σ; the well may cover at most half of the points before the contact).
    """
    imax = int(resid.argmax())
    thr = n_sigma * sigma
    if not resid[imax] > thr:
        return None
    # (a 1-d mask's nonzero()[0] is np.flatnonzero's result, without its wrapper)
    below = (resid[: imax + 1] <= thr).nonzero()[0]
    dep = int(below[-1]) + 1 if below.size else 0
    near = (resid[:dep] <= sigma).nonzero()[0]
    c = int(near[-1]) if near.size else 0
    start = c
    w = 5
    if c >= w and float(resid[:c].min()) < -thr:
        run = np.convolve(resid[: c + 1], np.ones(w) / w, mode="valid")  # run[i]: mean i..i+w-1
        k = run.size - 1
        floor = c // 2  # a well lies next to the contact: at most half the points before it
        if k > floor:  # down from the contact while the running mean is below -σ
            up = np.flatnonzero(~(run[floor + 1:] < -sigma))
            k = floor + 1 + int(up[-1]) if up.size else floor
        start = min(c, k)
    return c, dep, start


def fit_baseline(
    x: np.ndarray,
    force: np.ndarray,
    *,
    tilt: bool = True,
    limit: int | None = None,
    n_sigma: float = BASELINE_THRESHOLD_SIGMA,
) -> Baseline:
    """Fit the pre-contact baseline of a far-to-near segment, iterating onset <-> baseline.

    1. First window: :func:`_initial_window` (from the force range, no noise needed).
    2. Fit the window: a line, kept only if its slope exceeds :data:`TILT_SIGNIFICANCE`
       standard errors (else the mean: offset only); σ = residual spread in the window.
    3. Contact estimate from the residuals (:func:`_contact_estimate`); the new window ends
       :data:`MARGIN_FACTOR` × the rise distance (contact to 5 σ departure, at least 3
       point spacings) before the contact region.
    4. Repeat 2-3 until the window no longer changes (at most
       :data:`MAX_BASELINE_ITERATIONS`; on a cycle, the shorter window).

    `limit`: the window never extends past this many points (e.g. the points with δ < 0
    of an indentation curve). `tilt=False`: offset only.
    """
    x = np.asarray(x, dtype=float)
    force = np.asarray(force, dtype=float)
    n = x.size
    if n < 3:
        off = float(np.mean(force)) if n else 0.0
        return Baseline(0.0, off, 0.0, n, method="offset", reason="fewer than 3 points")
    cap = n if limit is None else max(1, min(int(limit), n))
    m = min(max(_initial_window(force), min(MIN_BASELINE_POINTS, n)), cap)
    dx = median(np.abs(np.diff(x)), overwrite=True) if n > 1 else 0.0
    seen: dict[int, int] = {}
    contact = None
    converged = False
    it = 0
    while it < MAX_BASELINE_ITERATIONS:
        it += 1
        seen[m] = it
        a, b, s, se, signif, method = _window_fit(x[:m], force[:m], tilt)
        sigma = max(s, 1e-300)
        resid = force - (a * x + b)
        est = _contact_estimate(x, resid, sigma, n_sigma)
        if est is None:
            contact, new_m = None, cap
        else:
            c, dep, start = est
            contact = c
            rise = abs(float(x[c] - x[dep]))
            margin = max(MARGIN_FACTOR * rise, 3.0 * dx)
            edge = float(x[start]) + margin  # x decreases toward the sample
            beyond = np.flatnonzero(x[:start + 1] <= edge)
            new_m = int(beyond[0]) if beyond.size else start
            new_m = min(new_m, max(start - 3, 0))
        new_m = min(max(new_m, min(MIN_BASELINE_POINTS, n)), cap)
        if new_m == m:
            converged = True
            break
        if new_m in seen:  # a cycle: settle on the shorter window
            m = min(m, new_m)
            a, b, s, se, signif, method = _window_fit(x[:m], force[:m], tilt)
            break
        m = new_m
    else:
        a, b, s, se, signif, method = _window_fit(x[:m], force[:m], tilt)
    if not tilt:
        why = "offset only: tilt correction switched off"
    elif method == "offset+tilt":
        why = (f"tilt corrected: slope {a:.3g} N/m is {signif:.3g} standard errors from 0 "
               f"(> {TILT_SIGNIFICANCE:g})")
    else:
        why = (f"offset only: the slope is {signif:.3g} standard errors from 0 "
               f"(<= {TILT_SIGNIFICANCE:g}), not determined against the noise")
    if contact is None:
        why += "; no departure from the baseline found: the window is the whole segment"
    if m < MIN_BASELINE_POINTS:
        why += f"; short baseline ({m} points)"
    if contact is not None and contact < m:
        why += (f"; the contact estimate (point {contact}) lies inside the {m}-point "
                "minimum window: this segment has no usable baseline")
    if not converged:
        why += f"; the window did not settle in {it} iterations (the shorter one kept)"
    return Baseline(a, b, s, m, method=method, reason=why, contact_index=contact,
                    slope_se_N_per_m=se, tilt_significance=signif, iterations=it,
                    converged=converged)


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
    approach: Prepared | None = None,
) -> Prepared:
    """Tip position and baseline-corrected force of one segment (see module docstring).

    `baseline`: subtract the fitted baseline (default: yes). Curves given as indentation and
    force are taken as processed: their window is limited to the points with δ < 0 and only
    the significant part is subtracted (the offset when it exceeds 3 standard errors, the
    tilt when significant); ``baseline=False`` subtracts nothing (the fit still gives σ).

    Parameters
    ----------
    curve : Curve
    segment : {"approach", "retract"}
    baseline : bool, optional
        Subtract the fitted baseline (default: yes).
    tilt : bool
        Allow a tilted baseline (kept only when significant).
    approach : Prepared, optional
        This curve's prepared approach: its sign conventions are taken instead of being
        found again (they come from the approach whichever segment is prepared).

    Returns
    -------
    Prepared
        Tip position (m) and force (N) from far to near, baseline and noise σ (N).

    Raises
    ------
    InputError
        Missing calibration, a missing segment, or too few points.
    """
    seg = curve.segment(segment)
    app = curve.approach
    check_convertible(curve)

    # sign conventions, from the approach segment
    if approach is not None and approach.segment == "approach" and seg is not app:
        x_sign = -1 if approach.height_flipped else 1
        f_sign = -1 if approach.force_flipped else 1
        x_app = f_app = None
    else:
        x_app, kind = _raw_position(curve, app)
        f_app = _raw_force(curve, app)
        known = not curve.is_table or kind == "indentation"
        # afmformats and processed curves have a defined position convention: contact at
        # low x
        x_sign, f_sign = _orientation(x_app, f_app, contact_low=True if known else None)

    if seg is app and x_app is not None:
        x, force = x_app, f_app
    else:
        x, kind = _raw_position(curve, seg)
        force = _raw_force(curve, seg)
    x = x * x_sign
    force = force * f_sign
    x, force = _far_to_near(x, force, x=x)

    k = curve.metadata.get(SPRING_CONSTANT)
    if kind == "indentation" and k:
        # back to the base height (relative to the contact): h = z - F/k, so that a tilt is
        # removed against height, as for raw curves, and z recomputed from the corrected F
        xb = x - force / float(k)
    else:
        xb = x
    if kind == "indentation":
        pre = np.flatnonzero(x <= 0)  # x = -δ: the file's own contact
        limit = int(pre[0]) if pre.size else x.size
        base = fit_baseline(xb, force, tilt=tilt, limit=limit)
        base = _significant_part(base, limit)
    else:
        base = fit_baseline(xb, force, tilt=tilt)
    abscissa = {"height": "height", "tip": "tip position", "indentation": "indentation"}[kind]
    base = replace(base, abscissa=abscissa)
    if baseline is False:
        base = replace(base, slope_N_per_m=0.0, offset_N=0.0, method="none",
                       reason="baseline correction switched off")
    force = force - (base.slope_N_per_m * xb + base.offset_N)

    if kind == "height":
        z = x + force / float(curve.metadata[SPRING_CONSTANT])
    elif kind == "indentation" and k:
        z = xb + force / float(k)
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


def _significant_part(base: Baseline, limit: int) -> Baseline:
    """For processed curves: keep the tilt if significant, the offset if > 3 standard errors."""
    if base.n_points < MIN_BASELINE_POINTS:
        return replace(base, slope_N_per_m=0.0, offset_N=0.0, method="none",
                       reason=f"processed curve with {limit} points before its contact "
                       f"(δ < 0): too few to judge a baseline; force taken as given")
    if base.method == "offset+tilt":
        return base
    se_off = base.noise_N / math.sqrt(base.n_points)
    if abs(base.offset_N) > TILT_SIGNIFICANCE * se_off:
        return replace(base, reason=base.reason + f"; offset {base.offset_N:.3g} N is "
                       f"> {TILT_SIGNIFICANCE:g} standard errors from 0")
    return replace(base, offset_N=0.0, method="none",
                   reason="processed curve: its baseline is at zero within the noise "
                   f"(offset {base.offset_N:.3g} N, < {TILT_SIGNIFICANCE:g} standard errors; "
                   f"slope {base.tilt_significance:.3g} standard errors); force taken as given")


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

    F is measured from the baseline, so it may be negative where the tip adheres.

    Parameters
    ----------
    data : Curve or Prepared
    contact_point : float
        Tip position at contact (m).
    segment : {"approach", "retract"}
    contact_only : bool
        Keep only the points with δ > 0.

    Returns
    -------
    (ndarray, ndarray)
        δ (m) and F (N), from far to near the sample.
    """
    p = as_prepared(data, segment)
    delta = float(contact_point) - p.tip_position_m
    force = p.force_N
    if contact_only:
        keep = delta > 0
        return delta[keep], force[keep]
    return delta.copy(), force.copy()
