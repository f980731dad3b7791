"""Which force model a fit uses (``--model``): the names offered, their checks, the model.

``--model`` names a model of the registry (:func:`afmfit.fitting.models.register_model`,
read when asked, so a plugin's model is offered) or ``table``, the force table of
``--table``; left out, the fit uses the table, or Sneddon when only E is deduced at t = 0.
A registered model that does not take all of r, E, t, ν is given only the ones it takes
(:class:`OnlyItsParameters`); :func:`check_model` says in one line what it cannot do.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from afmfit.errors import InputError
from afmfit.fitting import models

__all__ = ["TABLE", "OnlyItsParameters", "check_model", "force_model", "model_choices"]

#: the ``--model`` name of the force table
TABLE = "table"
#: the parameters the fit gives every model (the force table's)
FIT_PARAMETERS = ("r", "E", "t", "nu")
_OPTION = {"r": "--r", "E": "--E", "t": "--t"}


def _can_deduce(name: str, solve) -> bool:
    """Whether the --model choice `name` fits every parameter of `solve`."""
    if name == TABLE:
        return True
    m = models.get_model(name)
    return all(p in m.fit_params for p in solve)


def model_choices() -> list[str]:
    """The names ``--model`` takes: ``table`` and every registered contact model, sorted (the
    adhesive models, whose force is not zero out of contact, are fitted to the retract curve
    by ``--adhesion``)."""
    return sorted({TABLE, *(n for n in models.available_models() if not _adhesive(n))})


def _adhesive(name: str) -> bool:
    return bool(getattr(models.get_model(name), "adhesive", False))


class OnlyItsParameters:
    """A force model called with only the keywords it declares (`params`).

    The fit passes r, E, t, ν (and ``contact``) to every model; this wrapper leaves out the
    ones the model does not take. A held t other than 0 for a model without t is an
    InputError (the model would silently ignore the tension).
    """

    def __init__(self, model):
        self.model = model
        for a in ("name", "params", "fit_params", "units", "bounds", "example",
                  "array_params"):
            setattr(self, a, getattr(model, a))
        self.__name__ = model.name
        # no analytic gradient: the engine differentiates numerically, as for the model
        self.grad = self._grad if getattr(model, "grad", None) is not None else None

    def _kw(self, params: dict) -> dict:
        out = {}
        for k, v in params.items():
            if k in self.params:
                out[k] = v
            elif k == "t" and np.any(np.asarray(v) != 0):
                raise InputError(f"the force model '{self.name}' has no surface tension t; "
                                 "give --t 0 or choose a model with t")
        return out

    def force(self, delta, **params):
        """Force [N] at `delta` [m], with only the model's own parameters."""
        return self.model.force(delta, **self._kw(params))

    __call__ = force

    def _grad(self, delta, wrt=("E",), **params):
        return self.model.grad(delta, wrt=wrt, **self._kw(params))

    def __repr__(self) -> str:
        return f"<force model {self.name!r}, parameters {', '.join(self.params)}>"


def check_model(name: str, solve: Sequence[str], t: float | None) -> None:
    """Check that model `name` can deduce `solve` with the held t.

    Parameters
    ----------
    name : str
        A name of :func:`model_choices`.
    solve : sequence of {"E", "t", "r"}
        What the settings deduce.
    t : float or None
        The held surface tension (N/m), None when it is deduced.

    Raises
    ------
    InputError
        An unknown name, a parameter the model cannot fit, or a held t the model cannot
        take; one line saying what to change.
    """
    if name == TABLE:
        return
    if name not in models.available_models():
        raise InputError(f"--model: unknown force model {name!r}; choose one of "
                         f"{', '.join(model_choices())}")
    if _adhesive(name):
        raise InputError(f"--model {name} is an adhesive model: it is fitted to the retract "
                         "curve by --adhesion (jkr, or jkr_tension when t is not 0); --model "
                         f"chooses the approach fit's contact model ({', '.join(model_choices())})")
    m = models.get_model(name)
    cannot = [p for p in solve if p not in m.fit_params]
    if cannot:
        give = " and ".join(f"{_OPTION[p]}" for p in cannot)
        able = [c for c in model_choices() if c != name and _can_deduce(c, solve)]
        other = (f", or choose a --model that can ({', '.join(able)})" if able else "")
        raise InputError(f"--model {name} cannot deduce {' and '.join(cannot)} (it fits "
                         f"{', '.join(m.fit_params) or 'nothing'}): give {give}{other}")
    if t:
        if "t" not in m.params:
            raise InputError(f"--model {name} has no surface tension: --t {t:g} cannot be "
                             "used with it; give --t 0, or choose --model table")
        probe = {k: v for k, v in {**m.example, "t": t}.items() if k in m.params}
        try:
            m.force(np.array([1e-3 * float(probe.get("r", 1e-6))]), **probe)
        except InputError as exc:
            raise InputError(f"--model {name}: {exc}") from None


def force_model(name: str, contact: str):
    """(model, keyword arguments) of registered model `name` for the fit.

    Parameters
    ----------
    name : str
        A registered force model (not ``table``).
    contact : str
        The contact condition, passed when the model takes ``contact``.

    Returns
    -------
    (ForceModel, dict)
        The registered model itself when it takes r, E, t and ν, else it wrapped in
        :class:`OnlyItsParameters`.
    """
    m = models.get_model(name)
    kwargs = {"contact": contact} if "contact" in m.params else {}
    if all(p in m.params for p in FIT_PARAMETERS):
        return m, kwargs
    return OnlyItsParameters(m), kwargs
