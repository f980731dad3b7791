"""The Tip object: the sphere's gap and small-depth law, and who reads them."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from afmfit import reference as ref
from afmfit.errors import TableError
from afmfit.fem.solve import SolverSettings
from afmfit.fitting.models import hertz_model
from afmfit.forcetable import TIP, default_table_path, load_table
from afmfit.scene import Scene
from afmfit.tip import UNIT_SPHERE, Sphere, Tip


def test_sphere_gap_is_the_exact_sphere_with_the_paraboloid_as_its_small_x_limit():
    r = 2e-6
    x = np.linspace(0.0, 0.99, 200) * r
    tip = Sphere(r)
    exact = r - np.sqrt(r * r - x * x)
    # the cancellation-free form agrees with r - sqrt(r^2 - x^2) to rounding of r
    np.testing.assert_allclose(tip.gap(x), exact, rtol=0, atol=4 * np.finfo(float).eps * r)
    small = x[x < 1e-3 * r]
    # paraboloid x^2/(2r), relative error x^2/(4 r^2) <= 2.5e-7 here
    np.testing.assert_allclose(tip.gap(small), small**2 / (2 * r), rtol=3e-7)
    assert np.all(np.isinf(tip.gap(np.array([r, 1.5 * r]))))


def test_sphere_small_depth_law_is_hertz():
    r, E_star = 5e-6, 3e4
    d = np.geomspace(1e-9, 1e-6, 7)
    np.testing.assert_allclose(Sphere(r).small_depth_force(d, E_star),
                               ref.hertz_force(d, r, E_star), rtol=1e-14)
    # and Sneddon's exact sphere tends to it at small depth: F_S/F_H = 1 - x/10 + O(x^2)
    x = 1e-4
    ratio = ref.sneddon_force(x * r, r, E_star) / Sphere(r).small_depth_force(x * r, E_star)
    assert ratio == pytest.approx(1 - x / 10, abs=1e-3 * x)


def test_sphere_rejects_bad_radius():
    for r in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="positive finite radius"):
            Sphere(r)


def test_scene_fem_and_table_read_the_tip():
    s = Scene(r=3e-6, E=1e4, t=0.01)
    assert s.tip == Sphere(3e-6)
    assert s.tau == s.t / (s.tip.length_m * s.E_star)
    assert SolverSettings().tip == UNIT_SPHERE and TIP == UNIT_SPHERE


def test_a_table_for_another_tip_is_refused(tmp_path):
    other = tmp_path / "cone.h5"
    shutil.copy(default_table_path(), other)
    with h5py.File(other, "r+") as f:
        f.attrs["tip"] = "cone"
    with pytest.raises(TableError, match="for a 'cone' tip"):
        load_table(other)


class _Wedge(Tip):
    """A toy second shape (n = 1.8, C = 0.9, L = 1 µm): the generic formulas, not the sphere's."""

    name, exponent, prefactor = "toy", 1.8, 0.9

    @property
    def length_m(self) -> float:
        return 1e-6

    def unit_gap(self, xi):
        return np.abs(np.asarray(xi, dtype=float))


@pytest.mark.parametrize("tip", [Sphere(5e-6), _Wedge()], ids=["sphere", "toy"])
def test_apparent_modulus_and_length_invert_the_small_depth_law(tip):
    E, nu = 2e4, 0.3
    E_star = E / (1 - nu * nu)
    L = tip.length_m
    d = np.geomspace(1e-9, 1e-7, 5)
    c = tip.small_depth_force(d, E_star) / d**tip.exponent  # the prefactor of F = c δ^n
    np.testing.assert_allclose(tip.apparent_modulus(c, nu), E, rtol=1e-13)
    # the modulus fitted with L = 1 m, and the L that reproduces the force with E
    E1 = float(tip.apparent_modulus(c[0], nu, 1.0))
    assert tip.length_for_modulus(E1, E) == pytest.approx(L, rel=1e-12)
    assert tip.tau(0.01, E_star) == pytest.approx(0.01 / (L * E_star), rel=1e-15)


def test_a_law_without_length_dependence_gives_no_length():
    cone = _Wedge()
    cone.exponent = 2.0
    with pytest.raises(ValueError, match="cannot be deduced from E"):
        cone.length_for_modulus(2.0, 1.0)


def test_sphere_apparent_modulus_is_the_hertz_inversion():
    r, c, nu = 4e-6, 7.0, 0.5
    assert Sphere(r).apparent_modulus(c, nu) == pytest.approx(
        3 * c * (1 - nu * nu) / (4 * np.sqrt(r)), rel=1e-15)
    # E_Hertz ∝ r^-1/2: the r that gives E from the E fitted at r = 1 m is (E1/E)²
    assert UNIT_SPHERE.length_for_modulus(8.0, 2.0) == pytest.approx(16.0, rel=1e-15)


def test_the_fit_side_reads_the_tables_tip():
    r, E, nu = 3e-6, 1e4, 0.5
    d = np.geomspace(1e-9, 3e-7, 6)
    E_star = E / (1 - nu * nu)
    # Hertz adapter: the table tip's small-depth law with length r (the sphere: Hertz)
    np.testing.assert_allclose(hertz_model(d, r, E, nu), TIP.small_depth_force(d, E_star, r),
                               rtol=1e-15)
    np.testing.assert_allclose(hertz_model(d, r, E, nu), ref.hertz_force(d, r, E_star),
                               rtol=1e-14)
    # arrays of r (the batched fits) broadcast
    rs = np.array([1e-6, 2e-6])
    np.testing.assert_allclose(TIP.small_depth_force(1e-8, E_star, rs),
                               ref.hertz_force(1e-8, rs, E_star), rtol=1e-14)
