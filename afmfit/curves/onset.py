"""Contact-point estimators on a prepared approach segment (arrays from far to near).

Every estimator returns an :class:`Onset`: the contact position (tip position, m), the index
of the point closest to it, and the baseline noise σ (N) that the ``fit`` method of
:mod:`afmfit.fitting` (contact point as a free parameter) uses to weight residuals.

``min-force``
    The minimum of the force before contact: walking back from the maximum force to the last
    point within σ of the baseline (or below it), the lowest point of the run of such points
    (the bottom of the adhesion well when the tip snaps on; the last baseline point
    otherwise); among points within σ of that minimum, the one nearest the contact.
``baseline``
    First lasting departure from the baseline noise band: the force stays above ``n_sigma``·σ
    from there on; the contact is the last point before that departure within σ of the
    baseline (interpolated to zero force when that point lies below the baseline).
``rov``
    Ratio of variances (Gavara, Sci. Rep. 6, 21267, 2016): the point maximising
    var(F after) / var(F before) over windows of ``window`` points on each side.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from afmfit.curves.curve import Curve
from afmfit.curves.preprocess import Prepared, as_prepared, robust_noise
from afmfit.curves.views import LiveNames
from afmfit.errors import InputError

DEFAULT_N_SIGMA = 5.0


class NoContactError(InputError):
    """The force never leaves the baseline noise band: no contact to find."""


@dataclass(frozen=True)
class Onset:
    contact_m: float
    index: int
    noise_N: float
    method: str


def baseline_noise(data: Curve | Prepared) -> float:
    """Baseline noise σ (N): spread of the pre-contact force about the fitted baseline.

    Parameters
    ----------
    data : Curve or Prepared

    Returns
    -------
    float
        σ in N (the robust point-to-point estimate when the baseline fit gives none).
    """
    p = as_prepared(data)
    sigma = p.noise_N
    return float(sigma if sigma > 0 else robust_noise(p.force_N))


def _noise_floor(p: Prepared) -> float:
    sigma = baseline_noise(p)
    scale = float(np.max(np.abs(p.force_N))) if len(p) else 0.0
    return max(sigma, 1e-9 * scale, 1e-30)


def _require_contact(p: Prepared, n_sigma: float) -> float:
    if len(p) < 5:
        raise InputError(f"{p.label}: {len(p)} points in the {p.segment} segment; need at least 5")
    sigma = _noise_floor(p)
    fmax = float(np.max(p.force_N))
    if not fmax > n_sigma * sigma:
        raise NoContactError(
            f"{p.label}: no contact in the {p.segment} segment: the force never rises above "
            f"{n_sigma:g} σ = {n_sigma * sigma:.3g} N of the baseline (max {fmax:.3g} N); "
            "approach the sample further or drop this curve"
        )
    return sigma


def _approach(data: Curve | Prepared, n_sigma: float):
    """The prepared approach, its noise σ (N), z (m), F (N) and the index of the maximum force,
    after checking there is a contact to find."""
    p = as_prepared(data)
    sigma = _require_contact(p, n_sigma)
    f = p.force_N
    return p, sigma, p.tip_position_m, f, int(np.argmax(f))


def _departure_index(force: np.ndarray, threshold: float, end: int) -> int:
    """First index after which force[:end+1] stays above threshold."""
    below = np.flatnonzero(force[: end + 1] <= threshold)
    return int(below[-1]) + 1 if below.size else 0


def onset_baseline(data: Curve | Prepared, *, n_sigma: float = DEFAULT_N_SIGMA) -> Onset:
    """Contact point by the ``baseline`` method (module docstring).

    Parameters
    ----------
    data : Curve or Prepared
    n_sigma : float
        Departure threshold in noise widths.

    Returns
    -------
    Onset

    Raises
    ------
    InputError
        Fewer than 5 points.
    NoContactError
        The force never leaves the baseline noise band.
    """
    _, sigma, z, f, imax = _approach(data, n_sigma)
    dep = _departure_index(f, n_sigma * sigma, imax)
    below = np.flatnonzero(f[:dep] <= sigma)
    if below.size == 0:
        return Onset(float(z[0]), 0, sigma, "baseline")
    j = int(below[-1])
    if f[j] >= 0 or j + 1 >= f.size or f[j + 1] <= f[j]:
        return Onset(float(z[j]), j, sigma, "baseline")
    t = min(1.0, (0.0 - f[j]) / (f[j + 1] - f[j]))
    contact = float(z[j] + t * (z[j + 1] - z[j]))
    return Onset(contact, j + (1 if t > 0.5 else 0), sigma, "baseline")


def onset_min_force(data: Curve | Prepared) -> Onset:
    """Contact point by the ``min-force`` method (module docstring).

    Parameters
    ----------
    data : Curve or Prepared

    Returns
    -------
    Onset

    Raises
    ------
    InputError
        Fewer than 5 points.
    NoContactError
        The force never leaves the baseline noise band.
    """
    _, sigma, z, f, imax = _approach(data, DEFAULT_N_SIGMA)
    below = np.flatnonzero(f[:imax] <= sigma)
    if below.size == 0:
        return Onset(float(z[0]), 0, sigma, "min-force")
    j = int(below[-1])
    start = j
    while start > 0 and f[start - 1] <= sigma:
        start -= 1
    run = f[start : j + 1]
    # the minimum; among points within σ of it, the one nearest the contact
    i = start + int(np.flatnonzero(run <= run.min() + sigma)[-1])
    return Onset(float(z[i]), i, sigma, "min-force")


def onset_rov(data: Curve | Prepared, *, window: int | None = None) -> Onset:
    """Contact point by the ``rov`` method (module docstring).

    Parameters
    ----------
    data : Curve or Prepared
    window : int, optional
        Points on each side (default: from the rise distance).

    Returns
    -------
    Onset

    Raises
    ------
    InputError
        Fewer than 5 points, or a window that does not fit.
    NoContactError
        The force never leaves the baseline noise band.
    """
    p, sigma, z, f, imax = _approach(data, DEFAULT_N_SIGMA)
    n = f.size
    if window is None:
        dep = _departure_index(f, DEFAULT_N_SIGMA * sigma, imax)
        window = int(np.clip((imax - dep) // 2, 3, max(3, n // 10)))
    w = int(window)
    if w < 2 or 2 * w + 1 > n:
        raise InputError(
            f"{p.label}: ROV window of {w} points does not fit in {n} points; use a window "
            f"between 2 and {(n - 1) // 2}"
        )
    g = f  # baseline-corrected: ~0 before contact, so the cumulative sums stay exact there
    c1 = np.concatenate(([0.0], np.cumsum(g)))
    c2 = np.concatenate(([0.0], np.cumsum(g * g)))

    def var(a: np.ndarray, b: np.ndarray) -> np.ndarray:  # variance of g[a:b]
        s1 = c1[b] - c1[a]
        s2 = c2[b] - c2[a]
        return np.maximum(s2 / w - (s1 / w) ** 2, 0.0)

    i = np.arange(w, n - w)
    before = var(i - w, i)
    after = var(i + 1, i + 1 + w)
    rov = after / (before + sigma**2)
    rov[i > imax] = -np.inf
    best = int(i[int(np.argmax(rov))])
    return Onset(float(z[best]), best, sigma, "rov")


@dataclass(frozen=True)
class OnsetMethod:
    """A contact-point method: its name, its estimator (None: fitted) and one line about it."""

    name: str
    estimate: Callable[..., Onset] | None
    description: str = ""


_METHODS: dict[str, OnsetMethod] = {}


def register_onset(
    name: str, estimate: Callable[..., Onset] | None, description: str = "",
    *, replace: bool = False,
) -> OnsetMethod:
    """Add a contact-point method to the registry.

    Parameters
    ----------
    name : str
        The method's name (``--onset`` value).
    estimate : callable or None
        ``estimate(data: Curve | Prepared, **options) -> Onset``; None for a method resolved
        in the fitting step (``fit``: the contact point is a fit parameter).
    description : str
        One line for the CLI's help.
    replace : bool
        Replace a method of that name instead of raising.

    Returns
    -------
    OnsetMethod

    Raises
    ------
    ValueError
        An empty name, a non-callable estimator, or a name taken (without `replace`).
    """
    if not isinstance(name, str) or not name.strip():
        raise ValueError("an onset method needs a non-empty name")
    if estimate is not None and not callable(estimate):
        raise ValueError(f"onset method {name!r}: the estimator must be callable or None")
    if name in _METHODS and not replace:
        raise ValueError(f"an onset method named {name!r} is already registered")
    method = OnsetMethod(name, estimate, description)
    _METHODS[name] = method
    return method


def unregister_onset(name: str) -> OnsetMethod:
    """Remove the contact-point method called `name` from the registry.

    Parameters
    ----------
    name : str

    Returns
    -------
    OnsetMethod
        The method removed.

    Raises
    ------
    KeyError
        No method of that name.
    """
    return _METHODS.pop(name)


def onset_methods() -> dict[str, OnsetMethod]:
    """Every registered contact-point method by name, in registration order (a copy)."""
    return dict(_METHODS)


def _names(estimators_only: bool) -> tuple[str, ...]:
    return tuple(n for n, m in _METHODS.items() if not (estimators_only and m.estimate is None))


#: every ``--onset`` choice, ``fit`` first (the CLI's click Choice reads this)
ONSET_CHOICES: Sequence[str] = LiveNames(lambda: _names(False))
#: the methods that estimate a contact point before the fit (all but ``fit``)
METHODS: Sequence[str] = LiveNames(lambda: _names(True))

register_onset("fit", None, "contact point a free parameter of the fit")
register_onset("min-force", onset_min_force, "minimum of the force before contact")
register_onset("baseline", onset_baseline, "first lasting departure from the baseline noise")
register_onset("rov", onset_rov, "ratio of variances (Gavara 2016)")


def contact_point(data: Curve | Prepared, method: str = "rov", **options) -> Onset:
    """Contact point of a prepared approach segment by a registered method.

    Parameters
    ----------
    data : Curve or Prepared
        The curve (prepared on the fly) or its prepared approach.
    method : str
        One of :data:`METHODS` (``fit`` is resolved in the fitting step).
    **options
        Passed to the estimator (``n_sigma`` for ``baseline``, ``window`` for ``rov``).

    Returns
    -------
    Onset

    Raises
    ------
    InputError
        An unknown method or ``fit``; :class:`NoContactError` when the force never leaves
        the baseline noise band.
    """
    entry = _METHODS.get(method) if isinstance(method, str) else None
    if entry is None or entry.estimate is None:
        raise InputError(
            f"unknown contact-point method '{method}': choose one of {', '.join(METHODS)} "
            "(or 'fit' in the fitting step)"
        )
    return entry.estimate(data, **options)
