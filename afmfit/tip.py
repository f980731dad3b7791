"""Tip shapes: the gap h(x), the small-depth force law F ≈ C E* L^(2-n) δ^n and the length scale.

A :class:`Tip` is what the solver, the planner and the force table need to know about the
indenter: its surface height above the apex at radial distance x (the gap), the length scale
L that makes depths dimensionless (δ/L) and the Hertz-like law it follows at small depths
(exponent n and prefactor C). :class:`Sphere` is the one implementation; a second shape
implements the same members. SI units; the ``unit_*`` members are dimensionless (lengths in
units of L, forces in units of E* L²), as the FEM and the table use them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


class Tip(ABC):
    """An axisymmetric rigid indenter (abstract)."""

    #: short name, e.g. "sphere"
    name: str = ""
    #: exponent n of the small-depth law F ≈ C E* L^(2-n) δ^n
    exponent: float = float("nan")
    #: prefactor C of the small-depth law
    prefactor: float = float("nan")

    @property
    @abstractmethod
    def length_m(self) -> float:
        """The length scale L (m) that makes depths and radii dimensionless."""

    @abstractmethod
    def unit_gap(self, xi: np.ndarray) -> np.ndarray:
        """Gap h(xi L)/L at radial distance xi = x/L (inf where the tip cannot touch)."""

    def gap(self, x_m) -> np.ndarray:
        """Height h(x) (m) of the tip surface above its apex at radial distance x (m).

        Parameters
        ----------
        x_m : array_like
            Radial distance from the axis (m).

        Returns
        -------
        ndarray
            h(x) in m, inf where the tip surface cannot touch the sample.
        """
        L = self.length_m
        return L * self.unit_gap(np.asarray(x_m, dtype=float) / L)

    def unit_small_depth_force(self, x, scale=1.0) -> np.ndarray:
        """``scale · C · x^n``: the small-depth force at x = δ/L (scale = E* L² gives N)."""
        return scale * self.prefactor * np.asarray(x, dtype=float) ** self.exponent

    def small_depth_force(self, delta_m, E_star, length_m=None) -> np.ndarray:
        """The small-depth law F = C E* L^(2-n) δ^n (N) at depths `delta_m` (m), E* in Pa.

        Parameters
        ----------
        delta_m : array_like
            Indentation depths (m), >= 0.
        E_star : float or ndarray
            Reduced modulus E/(1 − ν²) (Pa).
        length_m : float or ndarray, optional
            The length scale L (m) of this shape (default :attr:`length_m`; the fit passes
            its r, which may be an array over curves).

        Returns
        -------
        ndarray
            Force (N).
        """
        L = self.length_m if length_m is None else length_m
        return self.unit_small_depth_force(np.asarray(delta_m, dtype=float) / L, E_star * L * L)

    def apparent_modulus(self, c, nu, length_m=None):
        """E (Pa) of the small-depth law whose prefactor is `c`: F = c δ^n gives
        E = c (1 − ν²) / (C L^(2-n)) (for the sphere, 3 c (1 − ν²) / (4 √r)).

        Parameters
        ----------
        c : float or ndarray
            Fitted prefactor (N m^-n).
        nu : float
            Poisson's ratio.
        length_m : float, optional
            The length scale L (m) (default :attr:`length_m`).

        Returns
        -------
        float or ndarray
            E in Pa.
        """
        L = self.length_m if length_m is None else length_m
        return c * (1.0 - nu * nu) / (self.prefactor * L ** (2.0 - self.exponent))

    def length_for_modulus(self, E_unit, E):
        """The length scale L (m) at which the small-depth law with modulus `E` gives the force
        that modulus `E_unit` gives at L = 1 m: L = (E_unit/E)^(1/(2-n)).

        Parameters
        ----------
        E_unit, E : float
            Moduli (Pa): fitted with L = 1 m, and the one L must reproduce.

        Returns
        -------
        float
            L in m.

        Raises
        ------
        ValueError
            For n = 2 (a cone-like law, F independent of L): no length to deduce.
        """
        if self.exponent == 2.0:
            raise ValueError(f"the small-depth law of a {self.name} tip (n = 2) does not depend "
                             "on its length scale: give the length, it cannot be deduced from E")
        return (E_unit / E) ** (1.0 / (2.0 - self.exponent))

    def tau(self, t, E_star, length_m=None):
        """The dimensionless tension τ = t / (L E*).

        Parameters
        ----------
        t : float
            Surface tension (N/m).
        E_star : float
            Reduced modulus (Pa).
        length_m : float, optional
            The length scale L (m) (default :attr:`length_m`).

        Returns
        -------
        float
        """
        L = self.length_m if length_m is None else length_m
        return t / (L * E_star)

    @property
    def description(self) -> str:
        """One line naming the shape (written into force tables)."""
        return self.name


@dataclass(frozen=True)
class Sphere(Tip):
    """A rigid sphere of radius `r` (m): exact spherical gap, Hertz law F ≈ (4/3) E* √r δ^1.5.

    Parameters
    ----------
    r : float
        Tip radius (m), > 0.

    Raises
    ------
    ValueError
        For a radius that is not a positive finite number.
    """

    r: float
    name = "sphere"
    exponent = 1.5
    prefactor = 4.0 / 3.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.r) and self.r > 0):
            raise ValueError(f"a sphere needs a positive finite radius, got {self.r!r}")

    @property
    def length_m(self) -> float:
        return float(self.r)

    def unit_gap(self, xi) -> np.ndarray:
        """1 − √(1 − ξ²) for ξ < 1 (written ξ²/(1 + √(1 − ξ²)), no cancellation), inf beyond."""
        xi = np.asarray(xi, dtype=float)
        out = np.full(xi.shape, np.inf)
        inside = xi < 1.0
        out[inside] = xi[inside] ** 2 / (1.0 + np.sqrt(1.0 - xi[inside] ** 2))
        return out

    def unit_small_depth_force(self, x, scale=1.0) -> np.ndarray:
        # x·√x rather than x**1.5: the expression the table and the fits have always used
        return scale * self.prefactor * x * np.sqrt(x)

    def small_depth_force(self, delta_m, E_star, length_m=None) -> np.ndarray:
        # Hertz's form (4/3) E* √r δ^1.5, evaluated as afmfit.reference.hertz_force does
        L = self.length_m if length_m is None else length_m
        return self.prefactor * E_star * np.sqrt(L) * np.asarray(delta_m, dtype=float) ** 1.5

    @property
    def description(self) -> str:
        return "rigid sphere (exact spherical gap)"


#: the sphere of unit radius: the FEM and the force table work in units of r
UNIT_SPHERE = Sphere(1.0)
