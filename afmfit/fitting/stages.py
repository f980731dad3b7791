"""Running the stages of a fit: a failed stage is recorded, never allowed to cost the result.

:func:`run_stage` runs one stage (:func:`run_stage_steps` one written as steps, which
pauses at its re-fits); a stage the answer needs (``required``) raises
:class:`StageFailed` instead. :func:`bound_message` words what a fit that ran to a bound
tells about the inputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Mapping, Sequence
from typing import Any

import numpy as np

from afmfit.errors import AfmfitError

__all__ = ["STAGE_EXCEPTIONS", "StageFailed", "bound_message", "run_stage", "run_stage_steps",
           "stage_message"]


class StageFailed(AfmfitError):
    """A stage the asked-for answer needs has failed (its message is in `errors`)."""

    def __init__(self, stage: str, message: str):
        super().__init__(message)
        self.stage = stage


#: exceptions a stage turns into its `errors` entry (anything else is a bug, left to the
#: batch's last-resort handler)
STAGE_EXCEPTIONS = (AfmfitError, ArithmeticError, ValueError, IndexError,
                    np.linalg.LinAlgError)


def stage_message(exc: BaseException) -> str:
    """One line for a failed stage (never the exception's type name: users read it).

    Parameters
    ----------
    exc : BaseException

    Returns
    -------
    str
        An AfmfitError's message as it is; for anything else what went wrong, in words.
    """
    msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    if isinstance(exc, AfmfitError):
        return msg or "failed"
    if isinstance(exc, OverflowError | FloatingPointError | ZeroDivisionError):
        return "a value ran out of the floating-point range" + (f" ({msg})" if msg else "")
    if isinstance(exc, np.linalg.LinAlgError):
        return "the parameters are not determined by this curve (singular system)"
    return f"could not be computed ({msg[:200]})" if msg else "could not be computed"


def run_stage(errors: dict[str, str], name: str, fn: Callable[[], Any],
              required: bool = False) -> Any:
    """Run one stage, ``fn()``, with numpy's floating-point warnings off.

    Parameters
    ----------
    errors : dict
        Failed stages; on failure ``errors[name]`` gets the :func:`stage_message`.
    name : str
        The stage.
    fn : callable
        The stage's work, no arguments.
    required : bool
        Whether the answer needs this stage.

    Returns
    -------
    object or None
        ``fn()``, or None when it failed (not `required`).

    Raises
    ------
    StageFailed
        A `required` stage failed with one of :data:`STAGE_EXCEPTIONS`; any other exception
        of a required stage (a bug) goes through unchanged.
    """
    try:
        with np.errstate(all="ignore"):
            return fn()
    except Exception as exc:  # noqa: BLE001 - a failing side stage never costs the result
        return _failed(errors, name, exc, required)


def _failed(errors: dict[str, str], name: str, exc: Exception, required: bool) -> None:
    """Record the failed stage; a required one raises StageFailed (one of
    :data:`STAGE_EXCEPTIONS`) or `exc` itself (a bug)."""
    if not isinstance(exc, STAGE_EXCEPTIONS) and required:
        raise exc
    errors[name] = stage_message(exc)
    if required:
        raise StageFailed(name, errors[name]) from None



def bound_message(d, model, fit, fixed: Mapping[str, Any],
                   solve_for: Sequence[str], window: Mapping[str, Any],
                   sneddon_E: float | None = None) -> str | None:
    """What a fit that ran to a bound says about the inputs.

    Parameters
    ----------
    d : the fitted curve (``_Data``)
    model : callable
    fit : ModelFit
        The fit that ran to a bound.
    fixed : mapping
        Its held parameters (SI).
    solve_for : sequence of str
    window : mapping
        ``delta_max``, ``delta_min`` of the fit (m).
    sneddon_E : float, optional
        The Sneddon E (Pa), quoted when t ran to its lower bound.

    Returns
    -------
    str or None
        Which parameter ran to which bound, and the r (or, when r is solved for, the t) the
        data ask for, from a re-fit with that input freed; None when no solved parameter is
        on a bound.
    """
    from afmfit.fitting import modelfit, problem

    # with E and t both free, either running to its lower bound is the other dominating
    # (t → 0: no tension seen; E → 0: the membrane limit), not a misfit of the inputs
    hit = [p for p in fit.at_bound if p in solve_for and not (
        p in ("t", "E") and {"E", "t"} <= set(solve_for) and on_lower(fit, p))]
    if not hit:
        return None
    p = hit[0]
    v = fit.values[p]
    side = "lower" if on_lower(fit, p) else "upper"
    given = ", ".join(f"{k} = {fixed[k]:.3g} {_UNIT[k]}" for k in ("r", "E", "t")
                      if k in fixed and k not in solve_for)
    msg = (f"{p} ran to its {side} bound ({v:.3g} {_UNIT[p]}): the data cannot be fitted "
           f"with {given or 'these inputs'}")
    free = "r" if "r" in fixed else ("t" if "t" in fixed else None)
    if p == "t" and side == "lower" and sneddon_E:
        msg += f" (at t = 0 the data ask for E ≈ {sneddon_E:.3g} Pa)"
    if free is None or (free == "t" and not fixed.get("t")):
        return msg + "; check the inputs and the units of the file"
    start = {q: fit.values[q] for q in solve_for if q != p}
    start[p] = fit.values[p]
    bounds = problem.PHYSICAL_BOUNDS
    start = {q: float(min(max(x, bounds[q][0] * 10), bounds[q][1] / 10))
             for q, x in start.items()}
    start[free] = float(fixed[free])
    fx = {k: v for k, v in fixed.items() if k != free}
    try:
        with np.errstate(all="ignore"):
            alt = modelfit.fit_model(d.prepared, model, start, fx, n_grid=3, **window)
    except STAGE_EXCEPTIONS:
        alt = None
    if alt is None or alt.at_bound or any(
            not (b[0] * 1.01 < alt.values[q] < b[1] / 1.01)
            for q, b in alt.bounds.items() if q in alt.values):
        return msg + f"; freeing {free} does not help either: check the inputs and the units"
    held = ", ".join(f"{k} = {fx[k]:.3g} {_UNIT[k]}" for k in ("r", "E", "t") if k in fx)
    what = {"r": "the tip radius", "t": "the surface tension"}[free]
    return (msg + f"; {what} may be wrong: with {held or 'the rest free'} the data ask for "
            f"{free} ≈ {alt.values[free]:.3g} {_UNIT[free]}")


_UNIT = {"r": "m", "E": "Pa", "t": "N/m"}


def on_lower(fit, p: str) -> bool:
    """Whether parameter p of `fit` ended nearer its lower bound than its upper one."""
    lo, hi = fit.bounds.get(p, (0.0, math.inf))
    v = fit.values[p]
    if lo <= 0 or not math.isfinite(hi):
        return v - lo < hi - v
    return abs(math.log(v / lo)) < abs(math.log(hi / v))



def run_stage_steps(errors: dict[str, str], name: str, steps: Generator[Any, Any, Any],
                    required: bool = False) -> Generator[Any, Any, Any]:
    """:func:`run_stage` of a stage written as steps (a generator: its requests pass through
    to the caller, the answers back in); numpy's warnings off while the stage runs, never
    across a pause (the paused curves of a batch take turns). A request that raised has
    its exception thrown into the stage where the request was made (the fit's own handling
    applies, as when the fit runs alone). Returns what the stage returns, or None when it
    failed (not `required`)."""
    try:
        with np.errstate(all="ignore"):
            req = next(steps)
        while True:
            try:
                got = yield req
            except Exception as exc:  # noqa: BLE001 - the request's own error: to its fit
                got = exc
            with np.errstate(all="ignore"):
                req = steps.throw(got) if isinstance(got, Exception) else steps.send(got)
    except StopIteration as stop:
        return stop.value
    except Exception as exc:  # noqa: BLE001 - a failing side stage never costs the result
        return _failed(errors, name, exc, required)
