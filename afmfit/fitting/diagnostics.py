"""Diagnostics of a fit: onset sensitivity, apparent E against depth, adhesion, and the
seed's eq. 3 cross-check of the power-law exponent."""

from __future__ import annotations

import math
from collections.abc import Generator, Mapping, Sequence
from statistics import NormalDist
from typing import Any, NamedTuple

import numpy as np

from afmfit import reference
from afmfit.curves import Prepared
from afmfit.errors import AfmfitError, InputError
from afmfit.forcetable import TIP

from .data import CurveLike, _as_prepared, _data, _retract_of
from .modelfit import ModelFit, fit_model
from .models import as_force_model
from .refits import RefitRequest, _held_refit, _log_set
from .start import _noise_depth
from .steps import answer_alone

#: pull-off force, as a fraction of the maximum indentation force, above which we warn
ADHESION_WARN_FRACTION = 0.10
#: default multiples of the unit shift in :func:`onset_sensitivity`
DEFAULT_SHIFTS = (-3, -2, -1, 0, 1, 2, 3)


def noise_shift_m(fit: ModelFit, model, noise_N: float) -> float:
    """The baseline noise width as a distance: the depth at which the fitted force reaches σ.

    Parameters
    ----------
    fit : ModelFit
        The fit (its parameters and deepest indentation).
    model : ForceModel or callable
        Its force model.
    noise_N : float
        Baseline noise σ [N].

    Returns
    -------
    float
        Depth [m] (the deepest fitted indentation when the force never reaches σ).
    """
    return _noise_depth(model, fit.params, noise_N, max(fit.delta_max_m, 1e-12))


def onset_sensitivity(data: CurveLike, model, params, fixed=None, **kw
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Re-fit `parameter` with the onset held at ``contact_point_m + k·shift_m`` (seed fig. 12).

    A positive shift moves the contact away from the sample (earlier onset, deeper
    indentation). The other free parameters are re-fitted at each onset.

    Parameters
    ----------
    data, model, params, fixed
        As for :func:`fit_model` (`params`: the start values).
    contact_point_m : float
        The unshifted onset [m].
    parameter : str, optional
        The parameter reported (default: the first of `params`).
    shift_m : float, optional
        The unit shift [m] (default: the baseline noise width as a distance,
        :func:`noise_shift_m`, from a fit at `contact_point_m`).
    shifts : sequence of float
        The multiples k (default :data:`DEFAULT_SHIFTS`).
    value_at_zero : float, optional
        The value at shift 0 when already known (the fit with the onset free), used instead
        of a re-fit.
    **kw
        Further :func:`fit_model` arguments (window, bounds, log parameters).

    Returns
    -------
    shift_m, value : ndarray
        Shifts [m] and the re-fitted values (SI); NaN where a fit failed.

    Raises
    ------
    InputError
        If `parameter` is not free.
    """
    return answer_alone(onset_sensitivity_steps(data, model, params, fixed, **kw))


def onset_sensitivity_steps(
    data: CurveLike,
    model,
    params: Mapping[str, float | None],
    fixed: Mapping[str, Any] | None = None,
    *,
    contact_point_m: float,
    parameter: str | None = None,
    shift_m: float | None = None,
    shifts: Sequence[float] = DEFAULT_SHIFTS,
    value_at_zero: float | None = None,
    **kw,
) -> Generator[RefitRequest, Any, tuple[np.ndarray, np.ndarray]]:
    """:func:`onset_sensitivity` as steps: a generator that yields its batched re-fits as
    one :class:`~afmfit.fitting.refits.RefitRequest` (sent back their answer) and returns
    ``(shift_m, value)``; the caller may solve the requests of many curves at once
    (:func:`afmfit.fitting.refits.held_refits_many`)."""
    parameter = parameter or next(iter(params))
    if parameter not in params:
        raise InputError(f"onset sensitivity: '{parameter}' is not a free parameter")
    start = dict(params)
    if shift_m is None:
        base = fit_model(data, model, params, fixed, contact_point_m=contact_point_m, **kw)
        shift_m = noise_shift_m(base, model, _data(data).noise)
        start = {k: base.values[k] for k in params}
    ks = np.asarray(shifts, dtype=float)
    out = np.full(ks.size, np.nan)
    lean = set(kw) <= {"delta_max", "delta_min", "log_params", "bounds"} and all(
        v is not None for v in start.values())
    d = _data(data) if lean else None
    todo = [i for i in range(ks.size) if not (ks[i] == 0 and value_at_zero is not None)]
    pre_solved: dict[float, dict[str, float]] = {}
    fm = as_force_model(model)
    if lean and todo and fm.grad is not None and fm.array_params:
        got = yield RefitRequest(d, fm, start, fixed or {}, contact_point_m,
                                 ks[todo] * shift_m, kw)
        if got is not None:
            out[todo] = got[:, list(start).index(parameter)]
            if value_at_zero is not None:
                out[ks == 0] = float(value_at_zero)
            if np.all(np.isfinite(out)):
                return ks * shift_m, out
            # the ones the batch left: one at a time below, keeping the batch's others
            for j, i in enumerate(todo):
                if np.all(np.isfinite(got[j])) and ks[i] != 0:
                    pre_solved[float(ks[i])] = dict(zip(start, got[j], strict=True))
    _one_at_a_time(data, d, model, start, fixed, contact_point_m, shift_m, ks, out,
                   parameter, value_at_zero, pre_solved, lean, kw)
    return ks * shift_m, out


def _one_at_a_time(data, d, model, start, fixed, z0, shift_m, ks, out, parameter,
                   value_at_zero, pre_solved, lean, kw) -> None:
    """The re-fits the batch did not give, from the unshifted onset outwards, each started
    from its solved neighbours (filling `out`; NaN where a fit failed)."""
    order = sorted(range(ks.size), key=lambda i: (abs(ks[i]), ks[i]))
    solved: dict[float, dict[str, float]] = {0.0: dict(start), **pre_solved}
    for i in order:
        k = float(ks[i])
        if k == 0 and value_at_zero is not None:
            out[i] = float(value_at_zero)
            continue
        if k in pre_solved:
            out[i] = pre_solved[k][parameter]
            continue
        near = min(solved, key=lambda q: (abs(q - k), -abs(q)))
        guess = dict(solved[near])
        back = near - math.copysign(1.0, k) if near != 0 else None
        if back is not None and back in solved and lean:
            # linear extrapolation from the two solved neighbours (log values in log space)
            for n in start:
                a, b = solved[near][n], solved[back][n]
                guess[n] = (a * a / b if n in _log_set(kw) and a > 0 and b > 0
                            else 2 * a - b)
        try:
            if lean:
                vals = _held_refit(d, model, guess, fixed or {}, z0 + k * shift_m, **kw)
            else:
                vals = fit_model(data, model, start, fixed, contact_point_m=z0 + k * shift_m,
                                 **kw).values
        except AfmfitError:
            continue
        solved[k] = {n: vals[n] for n in start}
        out[i] = vals[parameter]


def apparent_E(
    data: CurveLike,
    contact_point_m: float,
    r: float,
    nu: float = 0.5,
    *,
    depths_m: Sequence[float] | None = None,
    n: int = 20,
    min_points: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """Apparent Hertz E against depth: E fitted on 0 < δ ≤ δ_max, contact held, for growing δ_max.

    Closed-form least squares on the tip's small-depth law F = c δ^n, E from c
    (:meth:`afmfit.tip.Tip.apparent_modulus`; sphere: n = 1.5, E = 3 c (1−ν²) / (4 sqrt r)),
    r the tip's length scale. A depth-dependent E
    (decreasing with depth) is the signature of surface tension (or of a wrong contact point).

    Parameters
    ----------
    data : Prepared, Curve or (z, F) arrays
        The curve.
    contact_point_m : float
        Contact point [m] (held).
    r : float
        Tip radius [m].
    nu : float
        Poisson's ratio.
    depths_m : sequence of float, optional
        The δ_max values [m] (default: `n` geometrically spaced values from the depth that
        holds `min_points` contact points to the deepest indentation).
    n, min_points : int
        See `depths_m`.

    Returns
    -------
    depth_m, E_app_Pa : ndarray

    Raises
    ------
    InputError
        Fewer than `min_points` points in contact.
    """
    d = _data(data)
    delta = contact_point_m - d.z
    m = delta > 0
    dd, ff = delta[m], d.f[m]
    if dd.size < min_points:
        raise InputError(f"{d.label}: {dd.size} points in contact; need {min_points}")
    order = np.argsort(dd)
    dd, ff = dd[order], ff[order]
    if depths_m is None:
        lo, hi = dd[min_points - 1], dd[-1]
        depths = np.geomspace(lo, hi, n) if hi > lo else np.array([hi])
    else:
        depths = np.asarray(depths_m, dtype=float)
    g = dd**TIP.exponent
    cg2 = np.concatenate(([0.0], np.cumsum(g * g)))
    cgf = np.concatenate(([0.0], np.cumsum(g * ff)))
    k = np.searchsorted(dd, depths * (1 + 1e-12), side="right")
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(k > 0, cgf[k] / cg2[k], np.nan)
    E = TIP.apparent_modulus(c, nu, r)
    return depths, E


def percent(fraction: float) -> str:
    """A fraction in %, to as many digits as tell it from a threshold it is compared with
    (10.4 % shows as 10.4, not as 10, beside "> 10 %")."""
    return f"{100.0 * fraction:.4g}"


def adhesion_check(
    data: CurveLike,
    retract: CurveLike | None = None,
    *,
    contact_point_m: float | None = None,
    warn_fraction: float = ADHESION_WARN_FRACTION,
) -> dict[str, Any]:
    """Snap-in and pull-off forces; a warning when pull-off is not small against max force.

    Snap-in: the most negative approach force before contact (z > contact point, or before
    the force starts its final rise when no contact is given); pull-off: the most negative
    force of the retract segment. Both ≤ 0 (0: none).

    Parameters
    ----------
    data : Prepared, Curve or (z, F) arrays
        The approach segment.
    retract : Prepared, Curve or (z, F) arrays, optional
        The retract segment (default: a Curve's own retract).
    contact_point_m : float, optional
        Contact point [m].
    warn_fraction : float
        The warning is set when |pull-off| > `warn_fraction` × the maximum approach force
        (and above 5 σ of the baseline): the fitted models have no tip–sample adhesion.

    Returns
    -------
    dict
        ``snap_in_N``, ``pull_off_N`` (None without retract), ``max_force_N``,
        ``pull_off_fraction``, ``noise_N`` [N] and ``warning`` (str or None).
    """
    d = _data(data)
    fmax = float(np.max(d.f))
    if contact_point_m is not None:
        pre = d.z > contact_point_m
    else:
        imax = int(np.argmax(d.f))
        pre = np.arange(d.f.size) < imax
    snap = float(min(0.0, np.min(d.f[pre]))) if np.any(pre) else 0.0
    ret = retract if retract is not None else _retract_of(data)
    pull = None
    if ret is not None:
        rp = _as_prepared(ret, "retract") if not isinstance(ret, Prepared) else ret
        pull = float(min(0.0, np.min(rp.force_N)))
    ratio = abs(pull) / fmax if (pull is not None and fmax > 0) else None
    warning = None
    # a pull-off within the noise (5 σ of the baseline) is noise, not adhesion
    if ratio is not None and ratio > warn_fraction and abs(pull) > 5.0 * d.noise:
        warning = (
            f"adhesion: pull-off force {pull:.3g} N is {percent(ratio)} % of the maximum "
            f"indentation force {fmax:.3g} N (> {100 * warn_fraction:.0f} %); the approach fit "
            "has no tip-sample adhesion, so its E and t are biased (fit --adhesion fits the "
            "retract with it)"
        )
    return {
        "snap_in_N": snap,
        "pull_off_N": pull,
        "max_force_N": fmax,
        "pull_off_fraction": ratio,
        "noise_N": d.noise,
        "warning": warning,
    }


#: the exponents of F = a δ^b a rigid sphere gives on an elastic solid with constant surface
#: tension: b in (1, 1.5] ([Seed]; 1.5 is Hertz, 1 the tension-dominated limit)
PHYSICAL_B_RANGE = (1.0, 1.5)
#: a difference in b below which two exponents are not told apart in practice: a few nm of
#: contact point move b on [0, r/4] by this much (the Sneddon b is 1.49 there, Hertz's 1.5)
B_PRACTICAL_TOL = 0.005


class PowerLawVerdict(NamedTuple):
    """What b says against the physical range: `kind` None (consistent), "undetermined",
    "below" or "above", and the warning worded for the user (None when consistent)."""

    kind: str | None
    message: str | None


def powerlaw_verdict(b: float, se_b: float, level: float = 0.95,
                     held: Sequence[str] = ()) -> PowerLawVerdict:
    """What the power-law exponent says against the physical range.

    With the interval b ± z·se_b at `level` (normal quantile: se_b is itself a
    large-sample error) and the range :data:`PHYSICAL_B_RANGE` (1, 1.5]:

    - "undetermined": b or se_b not finite, or the interval contains the whole range (every
      exponent a sphere on an elastic solid can give fits the data);
    - "below": the interval ends below 1 − :data:`B_PRACTICAL_TOL` (the force does not rise
      like an indentation: little contact in the range, or a wrong contact point, which a
      held E or t that does not describe the curve moves);
    - "above": the interval starts above 1.5 + :data:`B_PRACTICAL_TOL` (steeper than Hertz:
      adhesion, a thin sample on a stiff substrate, a stiffening material, a tip that is not
      a sphere at these depths, or a wrong contact point).

    Parameters
    ----------
    b, se_b : float
        The exponent and its standard error.
    level : float
        Confidence level of the interval, in (0, 1).
    held : sequence of str
        The parameters the user held (``"E"``, ``"t"``): named among the causes of "below".

    Returns
    -------
    PowerLawVerdict
    """
    lo, hi = PHYSICAL_B_RANGE
    rng = f"({lo:g}, {hi:g}]"
    if not (math.isfinite(b) and math.isfinite(se_b)):
        return PowerLawVerdict("undetermined", (
            f"power law: b = {b:.4g} ± {se_b:.3g} is not determined by the data (not "
            "finite); a, b and eq. 3's τ mean nothing for this curve"))
    z = NormalDist().inv_cdf(0.5 + 0.5 * level)
    b_lo, b_hi = b - z * se_b, b + z * se_b
    pct = f"{100 * level:g} %"
    if b_lo <= lo and b_hi >= hi:
        return PowerLawVerdict("undetermined", (
            f"power law: b = {b:.4g} ± {se_b:.3g} (standard error) is not determined by the "
            f"data: its {pct} interval contains the whole range {rng} a sphere on an elastic "
            "solid gives; a, b and eq. 3's τ mean nothing for this curve"))
    if b_hi < lo - B_PRACTICAL_TOL:
        why = "little contact in the range, or a wrong contact point"
        if held:
            why += (f" (the fitted one, which a held {' or '.join(held)} that does not "
                    "describe the curve moves)")
        return PowerLawVerdict("below", (
            f"power law: b = {b:.4g} ± {se_b:.3g} lies below the range {rng} of a sphere on an "
            f"elastic solid (its {pct} interval ends at {b_hi:.3g}): the force does not rise "
            f"like an indentation on [0, r/4] ({why}); eq. 3's τ means nothing for this "
            "curve"))
    if b_lo > hi + B_PRACTICAL_TOL:
        return PowerLawVerdict("above", (
            f"power law: b = {b:.4g} ± {se_b:.3g} lies above the range {rng} of a sphere on an "
            f"elastic solid (its {pct} interval starts at {b_lo:.3g}): the force rises more "
            "steeply than Hertz (adhesion, a thin sample on a stiff substrate, a stiffening "
            "material, a tip that is not a sphere at these depths — a cone or pyramid gives "
            "b = 2 — or a wrong contact point); Hertz and Sneddon E may be biased too"))
    return PowerLawVerdict(None, None)


class Eq3Check(NamedTuple):
    """τ from [Seed] eq. 3 (NaN outside its range) and an explanation when not usable."""

    tau: float
    message: str | None


_SNEDDON_B: list[float] = []


def _sneddon_b() -> float:
    """b of the canonical power-law fit of a pure Sneddon curve (≈ 1.49), cached."""
    if not _SNEDDON_B:
        _SNEDDON_B.append(reference.canonical_powerlaw(
            lambda dl: reference.sneddon_force(dl, 1.0, 1.0), 1.0).b)
    return _SNEDDON_B[0]


def seed_eq3_crosscheck(b: float, se_b: float | None = None) -> Eq3Check:
    """The seed's eq. 3 estimate ``τ = 0.2 {0.41/(b − 1.09) − 1}^1.15``, guarded.

    Eq. 3 is a Boltzmann fit of b(τ) whose τ = 0 end is the Hertz b = 1.5; a pure Sneddon
    curve already gives b ≈ 1.49 on [0, r/4], so a b within ~2 se_b (or
    :data:`B_PRACTICAL_TOL`) of that value gets τ but with the message that tension is not
    detectable by eq. 3.

    Parameters
    ----------
    b : float
        Power-law exponent on [0, r/4].
    se_b : float, optional
        Its standard error.

    Returns
    -------
    Eq3Check
        τ (NaN with a message for b ≥ 1.5 or b ≤ 1.09, outside the formula) and the message
        (None when τ is usable).
    """
    b = float(b)
    if not np.isfinite(b):
        return Eq3Check(float("nan"), "eq. 3: b is not finite")
    lo = reference.SEED_EQ3["b_min"]
    hi = lo + reference.SEED_EQ3["span"]
    if b >= hi:
        return Eq3Check(float("nan"), f"eq. 3 needs b < {hi:g} (got b = {b:.4f}): no tension "
                        "detectable, use Hertz/Sneddon")
    if b <= lo:
        return Eq3Check(float("nan"), f"eq. 3 needs b > {lo:g} (got b = {b:.4f}): outside the "
                        "range of the seed's fit")
    tau = float(reference.seed_eq3_tau(b))
    bs = _sneddon_b()
    tol = max(2.0 * se_b, B_PRACTICAL_TOL) if se_b is not None and np.isfinite(se_b) \
        else B_PRACTICAL_TOL
    if b >= bs - tol:
        # tension lowers b below Sneddon's: a b above it, or within tol below, shows none
        where = (f"is within {tol:.3g} of the pure Sneddon value {bs:.4f}" if b <= bs + tol
                 else f"lies above the pure Sneddon value {bs:.4f}")
        return Eq3Check(tau, f"b = {b:.4f} {where}: tension not detectable by eq. 3 "
                        f"(τ = {tau:.3g} is an upper estimate of geometry, not tension)")
    return Eq3Check(tau, None)

