"""``--model NAME``: a force model registered from outside the package (here, in this file)
is offered by ``afmfit fit --model``, fitted by ``afmfit.fit(..., model=...)`` and the CLI on a
synthetic CSV curve, and gives its parameter back; what it cannot deduce is one clear line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import write_synthetic_csv

import afmfit
from afmfit.cli import main
from afmfit.fitting import models as M
from afmfit.fitting.settings import FitSettings

R, E, NU, K = 2e-6, 5e3, 0.5, 0.05


class FlatPunch:
    """A rigid flat punch of radius r on an elastic half-space: F = 2 E/(1 − ν²) r δ [N]
    (Sneddon 1965). Parameters r, E, ν only: no surface tension."""

    name = "toy-flat-punch"
    params = ("r", "E", "nu")
    fit_params = ("E",)
    units = {"r": "m", "E": "Pa", "nu": "1"}
    bounds = {"E": (1e-3, 1e12)}
    example = {"r": R, "E": E, "nu": NU}
    array_params = True

    def force(self, delta, r, E, nu=0.5):
        d = np.asarray(delta, dtype=float)
        return np.where(d > 0, 2.0 * E / (1 - nu * nu) * r * d, 0.0)

    __call__ = force

    def grad(self, delta, wrt=("E",), r=None, E=None, nu=0.5):
        d = np.asarray(delta, dtype=float)
        F = self.force(d, r, E, nu)
        slope = np.where(d > 0, 2.0 * E / (1 - nu * nu) * r, 0.0)
        return F, slope, {p: F / E for p in wrt}


@pytest.fixture
def punch(monkeypatch):
    monkeypatch.setattr(M, "_REGISTRY", dict(M._REGISTRY))  # leave the registry as it was
    return M.register_model(FlatPunch.name, FlatPunch())


@pytest.fixture
def curve(tmp_path):
    """A noise-free curve of the flat punch (E = 5 kPa, r = 2 µm), tip radius in the header."""
    toy = FlatPunch()
    return write_synthetic_csv(tmp_path / "punch.csv", lambda d: toy.force(d, R, E, NU),
                               {"tip radius": R}, k=K, contact_m=1e-6, approach_range_m=0.8e-6,
                               delta_max_m=0.3e-6, n_points=300, seed=1)


def test_the_registered_model_is_fitted_through_the_api(punch, curve):
    [res] = afmfit.fit(str(curve), t=0, model=FlatPunch.name)
    assert res.ok and res.model == FlatPunch.name and res.solved_for == ["E"]
    # noise-free data of the model itself: E back to the Gauss-Newton tolerance (1e-6 leaves
    # room for the stopping rule; the Sneddon fit of the same curve is off by tens of %)
    assert res.E_Pa == pytest.approx(E, rel=1e-6)
    assert abs(res.sneddon_E_Pa / E - 1) > 0.1
    assert res.table_path is None and res.r_source == "file"


def test_the_cli_offers_and_fits_the_registered_model(punch, curve):
    runner = CliRunner()
    assert FlatPunch.name in runner.invoke(main, ["fit", "--help"]).output
    out = runner.invoke(main, ["fit", str(curve), "--t", "0", "--model", FlatPunch.name,
                               "--json"])
    assert out.exit_code == 0, out.output
    [row] = json.loads(out.output)
    assert row["model"] == FlatPunch.name
    assert row["E_Pa"] == afmfit.fit(str(curve), t=0, model=FlatPunch.name)[0].E_Pa


def test_what_the_model_cannot_deduce_is_one_clear_line(punch, curve):
    runner = CliRunner()
    for args, needle in (
        ([], "--model toy-flat-punch cannot deduce t (it fits E): give --t"),
        (["--E", "5e3"], "--model toy-flat-punch cannot deduce t (it fits E): give --t"),
        (["--E", "5e3", "--t", "0"], "cannot deduce r (it fits E): give --r"),
        (["--t", "0.002"], "--model toy-flat-punch has no surface tension: --t 0.002"),
    ):
        out = runner.invoke(main, ["fit", str(curve), "--model", FlatPunch.name, *args])
        assert out.exit_code == 2, (args, out.output)
        lines = [ln for ln in out.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("afmfit: error: --model"), out.output
        assert needle in lines[0], (args, lines[0])
    with pytest.raises(afmfit.InputError, match="cannot deduce t"):
        FitSettings(model=FlatPunch.name)
    # the alternatives offered can deduce what was asked (hertz and sneddon cannot deduce t)
    with pytest.raises(afmfit.InputError) as exc:
        FitSettings(model="hertz", r=10e-6)
    offered = str(exc.value).split("choose a --model that can (")[1].rstrip(")").split(", ")
    assert "table" in offered and "sneddon" not in offered and "hertz" not in offered
    for name in offered:
        FitSettings(model=name, r=10e-6)  # each of them takes it


def test_a_built_in_model_without_tension_rejects_a_held_t():
    with pytest.raises(afmfit.InputError, match="--model sneddon: .*no surface tension"):
        FitSettings(E=5e3, t=1e-3, model="sneddon")
    with pytest.raises(afmfit.InputError, match="unknown force model 'nope'; choose one of "
                       "hertz, sneddon, table, tension_first_order"):
        FitSettings(t=0, model="nope")
    out = CliRunner().invoke(main, ["fit", "x.csv", "--model", "nope"])
    assert out.exit_code == 2 and "'nope' is not one of" in out.output


def test_an_adhesive_model_is_not_an_approach_model(curve):
    """jkr and jkr_tension pull out of contact: --model refuses them (one line, exit 2) and
    says that --adhesion fits them to the retract curve."""
    for name in ("jkr", "jkr_tension"):
        with pytest.raises(afmfit.InputError, match=f"--model {name} is an adhesive model: "
                           "it is fitted to the retract curve by --adhesion"):
            FitSettings(t=0, model=name)
        out = CliRunner().invoke(main, ["fit", str(curve), "--t", "0", "--model", name])
        lines = [ln for ln in out.output.splitlines() if ln.strip()]
        assert out.exit_code == 2 and len(lines) == 1, out.output
        assert lines[0].startswith(f"afmfit: error: --model {name} is an adhesive model")


def test_the_default_is_todays_choice(curve):
    """No --model: Sneddon when only E is deduced at t = 0; --model sneddon is that fit."""
    [auto] = afmfit.fit(str(curve), t=0)
    [named] = afmfit.fit(str(curve), t=0, model="sneddon")
    assert auto.model == "sneddon" and auto.row == named.row
    assert FitSettings(t=0).needs_table is False and FitSettings(t=0, model="table").needs_table


def test_the_report_draws_the_fitted_registered_model(punch, curve):
    """The curve page's model curve is the row's model (not the table) at its fitted E."""
    from afmfit.reporting.data import model_force

    [res] = afmfit.fit(str(curve), t=0, model=FlatPunch.name)
    fn, name = model_force(res.row, None)
    d = np.linspace(1e-9, 3e-7, 7)
    assert name == FlatPunch.name
    np.testing.assert_array_equal(fn(d), FlatPunch().force(d, R, res.E_Pa, NU))


def test_tension_first_order_outside_its_validity_is_flagged():
    """tension_first_order stands in for the table while τ√(r/δ) << 1. On the PDMS sample
    (τ = 0.5, δ/r up to 0.3) it gave E = 87 kPa [84, 91] for a true 130 kPa, rated good;
    now the row is poor and says why. On the colloid sample (τ = 0.015) it is not."""
    root = Path(__file__).resolve().parent.parent / "sample_curves"
    row = afmfit.fit(str(root / "pdms_sharp_tip.csv"), r=50e-9, t=4.333e-3,
                     model="tension_first_order")[0]
    (why,) = [w for w in row.quality_reasons if w.startswith("tension_first_order is valid")]
    assert row.quality == "poor" and why in row.warnings
    share = float(why.split("here ")[1].split(" ")[0])
    assert share > 1  # far beyond the first order: the 33 % bias in E is no surprise
    ok = afmfit.fit(str(root / "colloid_cell.csv"), r=5e-6, t=1e-4,
                    model="tension_first_order")[0]
    assert not any(w.startswith("tension_first_order is valid") for w in ok.warnings)
