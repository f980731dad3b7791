"""Many curves' rows at once: each curve's fit as steps, the paused fits solved together.

:func:`fit_many` is what :mod:`afmfit.batch`, its workers and the Dask chunks call: every row
is the one :func:`afmfit.fitting.row.fit_one` gives for its curve alone, to the last bit
(tests/test_batched_fits.py), the curves' warm-started fits (the Hertz, Sneddon and main
fits, and the profile fits of t's bound: :func:`afmfit.fitting.stacking.solve_fit_requests`),
onset-held re-fits (:func:`afmfit.fitting.refits.held_refits_many`) and grids of starting
contact points (:func:`afmfit.fitting.start.grids_many`) solved as batches of the engine.
"""

from __future__ import annotations

from typing import Any

from afmfit.errors import AfmfitError
from afmfit.fitting.refits import RefitRequest
from afmfit.fitting.row import _fit_one, base_row, error_row
from afmfit.fitting.settings import FitSettings
from afmfit.fitting.steps import resume

__all__ = ["BATCH_CURVES", "fit_many"]


#: curves whose fits :func:`fit_many` runs together, their solves batched, at most (32 since
#: 2026-12-24, 16 before: benchmarks/against_commit.py's 64-curve cases against its 16-curve
#: ones show what the per-batch costs shared by more curves save; up to 0.8 MB a map curve
#: held)
BATCH_CURVES = 32


def fit_many(curves, settings: FitSettings) -> list[dict[str, Any]]:
    """Fit loaded curves with the batch settings, their solves stacked.

    Each curve's fit runs as steps up to its next solve (a warm-started fit, the onset-held
    re-fits, a grid of starting contact points); the requests of the curves waiting there
    (up to :data:`BATCH_CURVES` of them) are solved as batches of the Gauss–Newton engine
    (:func:`~afmfit.fitting.stacking.solve_fit_requests`,
    :func:`~afmfit.fitting.refits.held_refits_many`, :func:`~afmfit.fitting.start.grids_many`),
    which pay the per-call overhead of the model once for all of them. Each row is the one
    :func:`fit_one` gives for its curve alone, to the last bit (tests/test_batched_fits.py):
    every problem of the batch is computed from its own points and parameters only.

    Parameters
    ----------
    curves : sequence of afmfit.curves.Curve
    settings : FitSettings
        Checked, with the table resolved (:meth:`FitSettings.with_table`).

    Returns
    -------
    list of dict
        One row per curve, in order (error rows for the curves that cannot be fitted).
    """
    import numpy as np

    curves = list(curves)
    rows: list[Any] = [None] * len(curves)
    for lo in range(0, len(curves), BATCH_CURVES):
        steps, answers = {}, {}  # curve index -> its steps; -> what to send them next
        for i in range(lo, min(lo + BATCH_CURVES, len(curves))):
            got = _steps_or_row(curves[i], settings)
            if isinstance(got, dict):
                rows[i] = got
            else:
                steps[i], answers[i] = got, None
        while steps:
            requests = {}
            for i in list(steps):
                with np.errstate(all="ignore"):
                    done, got = _advance(curves[i], settings, steps[i], answers[i])
                if done:
                    rows[i] = got
                    del steps[i]
                else:
                    requests[i] = got
            if requests:
                answers = _solve_requests(requests)
    return rows


def _solve_requests(requests: dict) -> dict:
    """The answers to the curves' paused requests (curve index -> request), those of a
    kind solved together: the onset-held re-fits, the warm-started fits, the grids of
    starting contact points, the power laws."""
    from afmfit.fitting.engine import FitRequest
    from afmfit.fitting.powerlaw_many import PowerLawRequest, powerlaw_many
    from afmfit.fitting.refits import held_refits_many
    from afmfit.fitting.stacking import solve_fit_requests
    from afmfit.fitting.start import GridRequest, grids_many
    from afmfit.fitting.steps import answer

    answers = {}
    for kind, solve_many in ((RefitRequest, held_refits_many),
                             (FitRequest, solve_fit_requests), (GridRequest, grids_many),
                             (PowerLawRequest, powerlaw_many)):
        idx = [i for i, rq in requests.items() if isinstance(rq, kind)]
        if not idx:
            continue
        try:
            solved = solve_many([requests[i] for i in idx])
        except Exception:  # noqa: BLE001 - a bug there: each curve's own, alone
            solved = [answer(requests[i]) for i in idx]
        answers.update(zip(idx, solved, strict=True))
    for i in requests.keys() - answers.keys():  # any other request: alone
        answers[i] = answer(requests[i])
    return answers


def _steps_or_row(curve, settings: FitSettings):
    """The curve's fit as steps (a generator), or its error row (settings it cannot take)."""
    file = str(curve.source)
    row = base_row(settings, file, curve.index)
    try:
        how = settings.resolve(curve)
    except AfmfitError as exc:
        return error_row(settings, file, curve.index, str(exc), "settings")
    return _fit_one(curve, settings, how, row)


def _advance(curve, settings: FitSettings, steps, got) -> tuple[bool, Any]:
    """Run a curve's steps to their next request, `got` sent in (None starts them; an
    exception is thrown in): (False, the request) or (True, the row); an error row, never an
    exception, whatever went wrong."""
    file = str(curve.source)
    try:
        return False, resume(steps, got)
    except StopIteration as stop:
        return True, stop.value
    except AfmfitError as exc:
        return True, error_row(settings, file, curve.index, str(exc),
                               getattr(exc, "stage", "fit"))
    except Exception as exc:  # noqa: BLE001 - a bug must not cost the batch its other rows
        return True, error_row(settings, file, curve.index,
                               f"{curve.label}: an internal error stopped the fit "
                               f"({str(exc)[:200] or 'no message'}); please report it with "
                               "the file", "internal")
