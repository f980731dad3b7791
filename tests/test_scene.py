"""The planner: the cheapest model meeting the accuracy, with its reasons (test 8)."""

import numpy as np
import pytest

from afmfit import reference as ref
from afmfit.errors import InputError
from afmfit.scene import Scene, plan, tension_share_bound
from afmfit.simulation import simulate


def test_tiny_tau_uses_sneddon_within_bound_of_fem():
    r, E, nu = 1.0, 0.75, 0.5
    tau = 1e-5
    scene = Scene(r=r, E=E, nu=nu, t=tau * r * ref.reduced_modulus(E, nu), delta_min=0.01,
                  delta_max=0.5, accuracy=1e-3)
    d = np.linspace(0.01, 0.5, 40)
    auto = simulate(scene, d)
    assert auto.plan.model == "sneddon"
    assert "fem" not in auto.timings and "no FEM" in auto.plan.reasons[-1]
    fem = simulate(scene, d, model="fem")
    assert fem.plan.model == "fem"
    bound = tension_share_bound(scene, d) + fem.plan.error_estimate
    diff = np.abs(auto.force_N / fem.force_N - 1)
    assert np.all(diff <= bound), (diff.max(), bound.min())


def test_domain_grows_with_tau():
    base = dict(r=1.0, E=0.75, nu=0.5, delta_max=0.25, accuracy=1e-3)
    d = np.linspace(0.005, 0.25, 20)
    p_small = plan(Scene(t=0.1, **base), d)
    p_big = plan(Scene(t=10.0, **base), d)
    assert p_small.model == p_big.model == "fem"
    assert p_big.settings["D"] > 5 * p_small.settings["D"]
    assert any("D/r" in x for x in p_big.reasons)


def test_choices_are_explained():
    d = np.linspace(0.005, 0.25, 20)
    p = plan(Scene(r=50e-9, E=1e6, nu=0.42, t=0.03, accuracy=1e-3), d)
    text = " ".join(p.reasons)
    for word in ("Sneddon", "membrane", "P2 displacement", "D/r", "mesh level", "surface area"):
        assert word in text
    p5 = plan(Scene(r=50e-9, E=1e6, nu=0.5, t=0.03), d)
    assert p5.settings["surface"] in ("linear", "exact") and "mixed u-p" in " ".join(p5.reasons)
    # tighter accuracy -> finer mesh, larger domain
    p_tight = plan(Scene(r=50e-9, E=1e6, nu=0.42, t=0.03, accuracy=1e-4), d)
    assert p_tight.settings["grading"] <= p.settings["grading"]
    assert p_tight.settings["D"] > p.settings["D"]


def test_membrane_dominated_uses_asymptote_when_accurate():
    scene = Scene(r=1.0, E=0.75, nu=0.5, t=1e4, delta_max=0.05, accuracy=5e-2)
    d = np.linspace(0.005, 0.05, 10)
    p = plan(scene, d)
    assert p.model == "membrane"
    sim = simulate(scene, d)
    np.testing.assert_allclose(sim.force_N, ref.membrane_halfspace_force(d, 1.0, 1.0, 1e4))


def test_seed_eq_hertz_claim_is_bounded_not_guessed():
    """The seed's 'Hertz prevails for tau < 0.01' is ~20 % off at delta/r = 0.01."""
    scene = Scene(r=1.0, E=0.75, nu=0.5, t=0.01)
    share = tension_share_bound(scene, [0.01])[0]
    assert 0.15 < share < 0.3
    assert plan(scene, [0.01]).model == "fem"


def test_bad_scenes_give_clear_errors():
    with pytest.raises(InputError, match="tip radius"):
        Scene(r=-1, E=1)
    with pytest.raises(InputError, match="Poisson"):
        Scene(r=1, E=1, nu=0.7)
    with pytest.raises(InputError, match="no analytic model"):
        plan(Scene(r=1, E=0.75, nu=0.5, t=1.0, accuracy=1e-3), [0.1], model="analytic")
