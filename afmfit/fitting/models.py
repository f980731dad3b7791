"""Force models: the ForceModel protocol, a registry by name, and the built-in force laws.

A force model maps the indentation δ = z0 − z [m] (any sign) and keyword parameters (SI) to
the tip–sample force [N]; the fit engine also asks it for the derivatives. The built-in laws
give zero force out of contact (δ ≤ 0) through :class:`ContactModel`, the one place a model
with adhesion would change. See docs/method/fitting-engine.md.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from afmfit import reference
from afmfit.errors import InputError
from afmfit.forcetable import TIP, ForceTable, sneddon_log_ratio
from afmfit.forcetable.analytic import _SNEDDON_X

#: the largest δ/r of the Sneddon spline (beyond it, the exact inversion)
_SNEDDON_X_MAX = _SNEDDON_X[1]

__all__ = [
    "ForceModel",
    "ContactModel",
    "HertzModel",
    "SneddonModel",
    "TensionFirstOrderModel",
    "TableModel",
    "CallableModel",
    "register_model",
    "get_model",
    "available_models",
    "as_force_model",
    "model_gradient",
    "hertz_model",
    "sneddon_model",
    "tension_first_order_model",
]

#: the gradient triple of a model: (F [N], dF/dδ [N/m], {parameter: ∂F/∂parameter})
Gradient = tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]


@runtime_checkable
class ForceModel(Protocol):
    """What the fit engine needs of a force law.

    Attributes
    ----------
    name : str
        Registry name.
    params : tuple of str
        Keyword parameters of :meth:`force` (fitted or fixed).
    fit_params : tuple of str
        The parameters :meth:`grad` differentiates (the ones that can be fitted).
    units : dict
        SI unit of every parameter in `params`.
    bounds : dict
        Physical (SI) range of every parameter in `fit_params`.
    example : dict
        A typical parameter set (SI), used by the conformance test.
    array_params : bool
        Whether :meth:`grad` accepts one parameter value per depth (the batched re-fits).
    amplitude : str or None, optional
        The parameter the force is proportional to at every depth, the others held (E of
        Hertz and Sneddon); absent or None otherwise (the table: τ depends on E). Lets the
        start check a quick fit against the grid of contact points exactly.
    validity : callable, optional
        ``validity(values, deepest_m)`` -> why the fitted values (SI) lie outside the model's
        validity up to that depth [m], or None; the row is then flagged poor with it
        (``tension_first_order``: the first-order share of the force must stay small).
    """

    name: str
    params: tuple[str, ...]
    fit_params: tuple[str, ...]
    units: Mapping[str, str]
    bounds: Mapping[str, tuple[float, float]]
    example: Mapping[str, Any]
    array_params: bool

    def force(self, delta, **params) -> np.ndarray:
        """Force [N] at every indentation `delta` [m], δ ≤ 0 included."""

    def grad(self, delta, wrt=("E",), **params) -> Gradient:
        """(F, dF/dδ, {p: ∂F/∂p} for p in `wrt`) at every `delta` [m], SI."""


def _mask_params(m: np.ndarray, shape, params: Mapping[str, Any]) -> dict[str, Any]:
    """Parameters given per depth (arrays of the depth's shape) restricted to mask `m`."""
    return {k: (v[m] if isinstance(v, np.ndarray) and v.shape == shape else v)
            for k, v in params.items()}


class ContactModel:
    """Base of force laws that act only in contact: F = 0 and all derivatives 0 at δ ≤ 0.

    Subclasses define :meth:`contact_force` and :meth:`contact_grad` for δ > 0 only; calling
    the instance is :meth:`force`.
    """

    name = ""
    params: tuple[str, ...] = ()
    fit_params: tuple[str, ...] = ()
    units: Mapping[str, str] = {}
    bounds: Mapping[str, tuple[float, float]] = {}
    example: Mapping[str, Any] = {}
    array_params = True
    amplitude: str | None = None
    #: held parameters :meth:`stacked_grad` takes per problem, in `params`, and
    #: :meth:`contact_grad` per point (the batched grids, :func:`afmfit.fitting.start.
    #: grids_many`: one value a point, the same numbers as one value given once), so that
    #: problems held at different values of these still share a model call
    stacked_fixed: tuple[str, ...] = ()

    def stacked_grad(self, delta, sizes, wrt, params, fixed) -> Gradient | None:
        """:meth:`contact_grad` of K problems whose depths are stacked (`sizes` points each),
        each with its own `params` (name -> array of K: the free parameters `wrt` and the
        held ones of :attr:`stacked_fixed`): the same numbers as K calls, to the last bit,
        or None when this model cannot promise that (then the problems are evaluated one by
        one). Models whose arithmetic is elementwise in their parameters (Hertz, Sneddon)
        give each point its problem's values."""
        return None

    def _stacked_elementwise(self, delta, sizes, wrt, params, fixed) -> Gradient:
        per_point = {n: np.repeat(np.asarray(v, dtype=float), sizes) for n, v in params.items()}
        return self.contact_grad(delta, tuple(wrt), **per_point, **fixed)

    def contact_force(self, delta, **params) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def contact_grad(self, delta, wrt, **params) -> Gradient:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def __name__(self) -> str:  # the label fit_curve falls back to
        return self.name

    def __call__(self, delta, *args, **params):
        return self.force(delta, *args, **params)

    def force(self, delta, *args, **params):
        """Force [N] at `delta` [m] (0 where δ ≤ 0); parameters as in :attr:`params`."""
        params = self._named(args, params)
        d = np.asarray(delta, dtype=float)
        if d.ndim == 0:
            return self.contact_force(d, **params) if d > 0 else 0.0
        m = d > 0
        out = np.zeros(d.shape)
        if m.any():
            F = np.asarray(self.contact_force(d[m], **_mask_params(m, d.shape, params)),
                           dtype=float)
            out[m] = np.broadcast_to(F, (int(m.sum()),))
        return out

    def grad(self, delta, wrt=("E",), **params) -> Gradient:
        """(F [N], dF/dδ [N/m], {p: ∂F/∂p}) at every `delta` [m]; zeros where δ ≤ 0."""
        d = np.asarray(delta, dtype=float)
        m = d > 0
        F, Fd = np.zeros(d.shape), np.zeros(d.shape)
        parts = {p: np.zeros(d.shape) for p in wrt}
        if m.any():
            f, fd, pp = self.contact_grad(d[m], tuple(wrt), **_mask_params(m, d.shape, params))
            F[m], Fd[m] = f, fd
            for p in wrt:
                parts[p][m] = pp[p]
        return F, Fd, parts

    def _named(self, args, params):
        if args:
            params = {**dict(zip(self.params, args, strict=False)), **params}
        return params

    def __repr__(self) -> str:
        return f"<force model {self.name!r}>"


def _no_tension(name: str, t) -> None:
    if type(t) is float and t == 0.0:  # the usual call, without an array
        return
    if np.any(np.asarray(t) != 0):
        raise InputError(
            f"the {name} model has no surface tension (t = {np.max(t):g} N/m given); use a "
            "force table (or t = 0)"
        )


def _e_star(E, nu):
    return reference.reduced_modulus(E, nu)


_UNITS = {"r": "m", "E": "Pa", "t": "N/m", "nu": "1", "contact": ""}
_BOUNDS_RE = {"E": (1e-3, 1e12), "t": (1e-9, 10.0), "r": (1e-10, 1e-3)}
_EXAMPLE = {"r": 2e-6, "E": 5e3, "nu": 0.5}


class HertzModel(ContactModel):
    """The tip's small-depth law, r its length scale (:data:`afmfit.forcetable.TIP`): for the
    sphere the Hertz force ``F = 4/3 E* sqrt(r) δ^1.5``, E* = E/(1−ν²).

    [Seed] eq. 1 (H. Hertz, J. reine angew. Math. 92, 156 (1882)); t must be 0.
    """

    name = "hertz"
    amplitude = "E"
    params = ("r", "E", "nu", "t")
    fit_params = ("E", "r")
    units = {k: _UNITS[k] for k in params}
    bounds = {k: _BOUNDS_RE[k] for k in fit_params}
    example = dict(_EXAMPLE)

    def contact_force(self, delta, r, E, nu=0.5, t=0.0):
        _no_tension("Hertz", t)
        return TIP.small_depth_force(delta, _e_star(E, nu), r)

    # C E* r^(2-n) δ^n and its derivatives: elementwise in E and r, each point's value the
    # one a call with that problem's scalars gives
    stacked_grad = ContactModel._stacked_elementwise

    def contact_grad(self, delta, wrt=("E",), r=None, E=None, nu=0.5, t=0.0):
        F = self.contact_force(delta, r, E, nu, t)
        parts = {}
        for p in wrt:
            if p == "E":
                parts[p] = F / E
            elif p == "r":
                parts[p] = (2.0 - TIP.exponent) * F / r  # F ∝ r^(2-n)
            else:
                raise InputError(f"the Hertz model has no derivative with respect to '{p}'")
        return F, TIP.exponent * F / delta, parts


class SneddonModel(ContactModel):
    """Sneddon force of a rigid sphere (exact spherical gap) on an elastic half-space.

    ``F = F_Hertz exp(S(δ/r))`` with S from :func:`afmfit.forcetable.sneddon_log_ratio` (within
    4e-10 of :func:`afmfit.reference.sneddon_force`); I. N. Sneddon, Int. J. Eng. Sci. 3,
    47 (1965). t must be 0.
    """

    name = "sneddon"
    amplitude = "E"
    params = ("r", "E", "nu", "t")
    fit_params = ("E", "r")
    units = {k: _UNITS[k] for k in params}
    bounds = {k: _BOUNDS_RE[k] for k in fit_params}
    example = dict(_EXAMPLE)

    @staticmethod
    def _fast(delta, r, E, nu, t):
        _no_tension("Sneddon", t)
        d = np.asarray(delta, dtype=float)
        x = np.maximum(d, 0.0) / r
        pos = x > 0
        if d.ndim == 1 and pos.all():  # the fits' case (points in contact): no masking
            S, Sx = sneddon_log_ratio(x)
            F = TIP.prefactor * _e_star(E, nu) * r * r * x * np.sqrt(x) * np.exp(S)
            return F, F * (TIP.exponent + Sx) / d
        S, Sx = sneddon_log_ratio(np.where(pos, x, 1.0))
        # the sphere's exact solution (sneddon_log_ratio): its Hertz law C E* r² x^1.5, exp(S)
        F = np.where(pos, TIP.prefactor * _e_star(E, nu) * r * r * x * np.sqrt(x) * np.exp(S), 0.0)
        with np.errstate(divide="ignore", invalid="ignore"):
            Fd = np.where(pos, F * (TIP.exponent + Sx) / np.where(pos, d, 1.0), 0.0)
        return F, Fd

    def contact_force(self, delta, r, E, nu=0.5, t=0.0):
        return self._fast(delta, r, E, nu, t)[0]

    def stacked_grad(self, delta, sizes, wrt, params, fixed):
        # elementwise in E and r, but beyond the spline (δ > r) sneddon_log_ratio solves the
        # exact inversion, whose slow fallback is not promised point by point
        r = np.broadcast_to(np.asarray(params.get("r", fixed.get("r")), dtype=float),
                            np.shape(sizes))
        if np.any(np.asarray(delta) > _SNEDDON_X_MAX * np.repeat(r, sizes)):
            return None
        return self._stacked_elementwise(delta, sizes, wrt, params, fixed)

    def contact_grad(self, delta, wrt=("E",), r=None, E=None, nu=0.5, t=0.0):
        # F = E* r² g(δ/r): ∂F/∂r = 2F/r − (δ/r) dF/dδ
        F, Fd = self._fast(delta, r, E, nu, t)
        parts = {}
        for p in wrt:
            if p == "E":
                parts[p] = F / E
            elif p == "r":
                parts[p] = 2.0 * F / r - delta / r * Fd
            else:
                raise InputError(f"the Sneddon model has no derivative with respect to '{p}'")
        return F, Fd, parts


class TensionFirstOrderModel(ContactModel):
    """Hertz force with the first-order tension term: ``F = F_Hertz + 2π c0 t δ`` [N].

    A stand-in for the force table with surface tension, valid only while τ√(r/δ) << 1
    (:func:`afmfit.reference.tension_first_order_force`).
    """

    name = "tension_first_order"
    params = ("r", "E", "t", "nu")
    fit_params = ("E", "t", "r")
    units = {k: _UNITS[k] for k in params}
    bounds = {k: _BOUNDS_RE[k] for k in fit_params}
    example = {"r": 2e-6, "E": 5e3, "t": 2e-3, "nu": 0.5}

    def contact_force(self, delta, r, E, t, nu=0.5):
        return reference.tension_first_order_force(delta, r, _e_star(E, nu), t)

    def contact_grad(self, delta, wrt=("E",), r=None, E=None, t=None, nu=0.5):
        Fh = reference.hertz_force(delta, r, _e_star(E, nu))
        k = 2.0 * np.pi * reference.tension_c0()
        parts = {}
        for p in wrt:
            if p == "E":
                parts[p] = Fh / E
            elif p == "t":
                parts[p] = k * delta * np.ones_like(Fh)
            elif p == "r":
                parts[p] = 0.5 * Fh / r
            else:
                raise InputError(f"the first-order tension model has no derivative with "
                                 f"respect to '{p}'")
        return Fh + k * t * delta, 1.5 * Fh / delta + k * t, parts

    #: the largest first-order tension share of the force at the deepest fitted depth with
    #: which the model is within about its own second order, ~0.3 share² = 3e-3
    #: (SECOND_ORDER_C2 of the table's small-τ extension)
    SHARE_MAX = 0.1

    def validity(self, values, deepest_m: float) -> str | None:
        """Why the fitted `values` (r, E, t, nu; SI) lie outside this model's validity over
        depths up to `deepest_m` [m], or None: the tension's first-order share of the force,
        (3π c0/2) τ √(r/δ), at the deepest depth (where it is smallest) above SHARE_MAX (the
        PDMS sample, τ = 0.5: E = 87 kPa [84, 91] for a true 130 kPa)."""
        r, E, t = values.get("r"), values.get("E"), values.get("t")
        if not (r and E and t and deepest_m > 0):
            return None
        tau = float(t / (r * _e_star(E, values.get("nu", 0.5))))
        share = float(reference.tension_share_first_order(deepest_m, r, tau))
        if share <= self.SHARE_MAX:
            return None
        return (f"{self.name} is valid while the tension's share of the force, "
                f"(3π c0/2) τ √(r/δ), is small: here {share:.3g} at the deepest fitted depth "
                f"(τ = {tau:.3g}, > {self.SHARE_MAX:g}): E and t are biased; the force table "
                "(the default model) has no such limit")


class TableModel(ContactModel):
    """A force table (:class:`afmfit.forcetable.ForceTable`) as a force model: its ``force`` and
    ``force_grad`` (sphere with surface tension t; parameters r, E, t, nu, contact)."""

    name = "table"
    params = ("r", "E", "t", "nu", "contact")
    fit_params = ("E", "t", "r")
    units = {k: _UNITS[k] for k in params}
    bounds = {k: _BOUNDS_RE[k] for k in fit_params}
    example = {"r": 2e-6, "E": 5e3, "t": 2e-3, "nu": 0.5, "contact": "frictionless"}

    def __init__(self, table):
        self.table = table

    # one model per table (as_force_model wraps its ``force`` anew each time): the re-fits
    # of several curves share a batch when their models are equal
    def __eq__(self, other):
        return isinstance(other, TableModel) and other.table is self.table

    def __hash__(self):
        return hash((TableModel, id(self.table)))

    def contact_force(self, delta, **params):
        return self.table.force(delta, **params)

    def contact_grad(self, delta, wrt=("E",), **params):
        return self.table.force_grad(delta, wrt=wrt, **params)

    #: t held per problem (the profile fits of t's bound, each curve at its own t):
    #: force_grad_stacked takes one t per problem, as it takes E and r
    stacked_fixed = ("t",)

    def stacked_grad(self, delta, sizes, wrt, params, fixed):
        from afmfit.forcetable.stacked import force_grad_stacked

        kw = {**fixed, **params}
        return force_grad_stacked(self.table, delta, sizes, kw["r"], kw["E"], kw["t"],
                                  kw.get("nu", 0.5), kw.get("contact", "frictionless"),
                                  wrt=wrt)


class CallableModel(ContactModel):
    """A plain callable ``fn(delta, **params) -> F`` (δ > 0) as a force model without an
    analytic gradient: the engine uses central differences."""

    grad = None  # no analytic derivatives
    array_params = False

    def __init__(self, fn: Callable[..., np.ndarray], name: str | None = None):
        self.fn = fn
        self.name = name or getattr(fn, "__name__", "model")

    def contact_force(self, delta, **params):
        return self.fn(delta, **params)


_REGISTRY: dict[str, ForceModel] = {}


def register_model(name: str, model: ForceModel, *, replace: bool = False) -> ForceModel:
    """Make `model` available by `name` (``afmfit`` looks force laws up here).

    Parameters
    ----------
    name : str
        Registry key.
    model : ForceModel
        An object with the :class:`ForceModel` attributes and methods.
    replace : bool
        Allow replacing a model already registered under `name`.

    Returns
    -------
    ForceModel
        `model`, for use as a decorator-like one-liner.

    Raises
    ------
    InputError
        If `model` lacks part of the protocol, or `name` is taken and not `replace`.
    """
    missing = [a for a in ("params", "fit_params", "units", "bounds", "example",
                           "array_params", "force", "grad") if not hasattr(model, a)]
    if missing:
        raise InputError(f"force model '{name}' lacks {', '.join(missing)} (see ForceModel)")
    if name in _REGISTRY and not replace and _REGISTRY[name] is not model:
        raise InputError(f"a force model named '{name}' is already registered")
    _REGISTRY[name] = model
    return model


def get_model(name: str) -> ForceModel:
    """The registered force model `name`.

    Parameters
    ----------
    name : str
        Registry key.

    Returns
    -------
    ForceModel

    Raises
    ------
    InputError
        If no model has that name (the message lists the registered ones).
    """
    try:
        return _REGISTRY[name]
    except KeyError:
        raise InputError(f"unknown force model '{name}': choose one of "
                         f"{', '.join(available_models())}") from None


def available_models() -> list[str]:
    """Names of the registered force models, sorted."""
    return sorted(_REGISTRY)


def as_force_model(model) -> ForceModel:
    """`model` as a :class:`ForceModel`.

    Parameters
    ----------
    model : ForceModel, str or callable
        A model itself, a registered name, a force table's bound ``force`` method (wrapped in
        :class:`TableModel`), or any other callable ``fn(delta, **params)`` (wrapped in
        :class:`CallableModel`, without gradient).

    Returns
    -------
    ForceModel

    Raises
    ------
    InputError
        If `model` is none of these.
    """
    if isinstance(model, str):
        return get_model(model)
    if isinstance(model, ContactModel) or (
            hasattr(model, "grad") and hasattr(model, "fit_params") and hasattr(model, "force")):
        return model
    owner = getattr(model, "__self__", None)
    if owner is not None:
        if isinstance(owner, ForceTable) and getattr(model, "__func__", None) is \
                ForceTable.force:
            return TableModel(owner)
    if callable(model):
        return CallableModel(model)
    raise InputError(f"a force model must be a ForceModel, a registered name or a callable; "
                     f"got {type(model).__name__}")


def model_gradient(model):
    """The analytic gradient method of `model` (see :meth:`ForceModel.grad`), or None."""
    return as_force_model(model).grad


hertz_model = register_model("hertz", HertzModel())
sneddon_model = register_model("sneddon", SneddonModel())
tension_first_order_model = register_model("tension_first_order", TensionFirstOrderModel())

# the adhesive models of the retract curve (afmfit fit --adhesion): not contact laws
from afmfit.fitting.adhesive import jkr_model, jkr_tension_model  # noqa: E402

register_model("jkr", jkr_model)
register_model("jkr_tension", jkr_tension_model)
