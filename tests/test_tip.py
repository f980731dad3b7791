"""The Tip object: the sphere's gap and small-depth law, and who reads them."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from afmfit import reference as ref
from afmfit.errors import TableError
from afmfit.fem.solve import SolverSettings
from afmfit.forcetable import TIP, default_table_path, load_table
from afmfit.scene import Scene
from afmfit.tip import UNIT_SPHERE, Sphere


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
