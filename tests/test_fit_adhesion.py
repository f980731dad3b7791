"""afmfit fit --adhesion: the adhesive force models of the retract and their fits.

References: the exact-sphere JKR (afmfit.reference_adhesion) at t = 0; with tension, curves of
the adhesive FEM (afmfit.fem.adhesion.AdhesiveContact, a few τ joined by a cubic spline in τ:
a stand-in for the adhesive table, so the round trip is self-consistent and tests the fit, not
the FEM). Synthetic retracts follow the model under cantilever control (no points in the gap
the jump leaves), with Gaussian noise of 1 % of the force range. Tolerances are stated per
test.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import afmfit
from afmfit import reference_adhesion as RA
from afmfit.cli import main
from afmfit.errors import InputError
from afmfit.fitting import adhesive as A
from afmfit.fitting import adhesive_fit
from afmfit.fitting.settings import FitSettings

DATA = Path(__file__).resolve().parent / "data"
SIN = str(DATA / "fmt-igor-fd_SiN_FD_plot.ibw")        # a JKR-like retract (pull-off 126 %)
SPOT3 = str(DATA / "fmt-jpk-fd_spot3-0192.jpk-force")  # a long-ranged adhesive tail

R, E, NU = 2e-6, 5e3, 0.5
E_STAR = E / (1 - NU**2)
W = 0.015 * E_STAR * R      # w/(E* r) = 0.015 (2e-4 J/m^2)
K_CANT = 0.05               # N/m
ZC = 1e-6                   # contact point of the synthetic curves (m)


def synthetic(model, params, seed, k=K_CANT, n=1500, deep=0.3):
    """A retract of `model` at `params` under a cantilever k: (z, F, σ)."""
    Fj, dj = model.jump_off(**params, k=k)
    d = np.linspace(deep * R, dj - 0.3 * R, n)
    d = d[~((d < dj) & (d > dj - abs(Fj) / k))]  # the jump leaves no points here
    F = model.force(d, **params, k=k)
    sigma = 0.01 * float(np.ptp(F))
    return ZC - d, F + np.random.default_rng(seed).normal(0.0, sigma, d.size), sigma


# ------------------------------------------------------------------- the model at t = 0
def test_jkr_model_is_the_exact_sphere_jkr_on_its_stable_branch():
    """Forces on the displacement-controlled branch equal [Maugis] to 1e-12 from 2 % above
    the jump radius (closer, where dF/dδ diverges, the jump is located to the grid's
    parabola, ~1e-3 in a); the jump-off is the displacement-control pull-off, a soft
    cantilever's the force-control one (1e-6)."""
    m = A.jkr_model
    a_d = RA.jkr_sphere_pull_off(R, E_STAR, W, "displacement")[1]
    a = np.geomspace(1.02 * a_d, 0.8 * R, 200)
    d = RA.jkr_sphere_delta_from_a(a, R, E_STAR, W)
    F = RA.jkr_sphere_force_from_a(a, R, E_STAR, W)
    got = m.force(d, r=R, E=E, w=W, nu=NU)
    assert np.max(np.abs(got - F)) <= 1e-12 * np.max(np.abs(F))
    for control, k in (("displacement", None), ("force", 1e-9)):
        F_ref = RA.jkr_sphere_pull_off(R, E_STAR, W, control)[0]
        assert m.jump_off(R, E, W, nu=NU, k=k)[0] == pytest.approx(F_ref, rel=1e-6)
    # a stiff cantilever passes the force minimum before it jumps: that minimum is the pull-off
    F_force = RA.jkr_sphere_pull_off(R, E_STAR, W, "force")[0]
    assert m.pull_off(R, E, W, nu=NU, k=None)[0] == pytest.approx(F_force, rel=1e-6)
    # beyond the jump the tip is free; w = 0 is Sneddon's sphere
    Fj, dj = m.jump_off(R, E, W, nu=NU)
    assert m.force(np.array([dj - 1e-12, -R]), r=R, E=E, w=W, nu=NU).tolist() == [0.0, 0.0]
    from afmfit.fitting.models import sneddon_model

    d = np.linspace(0.01, 0.3, 30) * R
    np.testing.assert_allclose(m.force(d, r=R, E=E, w=0.0, nu=NU), sneddon_model(d, R, E, NU),
                               rtol=1e-9)


def test_start_w_is_the_jkr_pull_off_inverted():
    F = RA.jkr_pull_off_force(R, W, "force")
    assert A.start_w(F, R) == pytest.approx(W, rel=1e-12)
    assert A.start_w(F, R, omega_large=True) == pytest.approx(1.5 * W, rel=1e-12)
    assert A.start_w(0.0, R) is None


# ------------------------------------------------------------------- round trips at t = 0
def test_jkr_round_trip_recovers_E_and_w_with_coverage():
    """8 seeds: E and w within their 95 % intervals in at least 6 (P(fewer | 95 %) < 0.6 %),
    the mean error within 2 standard errors of the mean, the model's pull-off within 3 % of
    the truth."""
    m = A.jkr_model
    ex = dict(r=R, E=E, w=W, nu=NU)
    truth_po = m.pull_off(**ex, k=K_CANT)[0]
    hits = {"E": 0, "w": 0}
    err = {"E": [], "w": []}
    for seed in range(8):
        z, f, _ = synthetic(m, ex, seed)
        out = adhesive_fit.fit_adhesive((z, f), r=R, nu=NU, E=1.3 * E, k=K_CANT,
                                    contact_start_m=ZC + 20e-9)
        assert out["adhesion_model"] == "jkr" and out["adhesion_bound"] is None
        for p, key, true in (("E", "adhesion_E_Pa", E), ("w", "w_J_per_m2", W)):
            lo, hi = out["interval_" + key]
            hits[p] += lo <= true <= hi
            err[p].append((out[key] - true) / ((hi - lo) / (2 * 1.96)))
        assert out["pull_off_model_N"] == pytest.approx(truth_po, rel=0.03)
        assert out["pull_off_measured_N"] < 0 and -1 < out["corr_E_w"] < 1
    for p in hits:
        assert hits[p] >= 6, (p, hits)
        assert abs(np.mean(err[p])) <= 2.0 / math.sqrt(8), (p, err[p])


def test_a_held_w_is_kept_and_E_recovered():
    m = A.jkr_model
    z, f, _ = synthetic(m, dict(r=R, E=E, w=W, nu=NU), seed=3)
    out = adhesive_fit.fit_adhesive((z, f), r=R, nu=NU, E=1.3 * E, w=W, k=K_CANT,
                                contact_start_m=ZC)
    assert out["adhesion_solved_for"] == ["E"] and out["w_J_per_m2"] == W
    assert out["interval_w_J_per_m2"] is None and out["corr_E_w"] is None
    lo, hi = out["interval_adhesion_E_Pa"]
    assert lo <= E <= hi


def test_no_adhesion_gives_a_bound_on_w_not_a_value():
    """A retract without adhesion (w = 0 truth): w is not determined; its upper bound is
    below the w whose pull-off would be 3 noise widths."""
    m = A.jkr_model
    z, f, sigma = synthetic(m, dict(r=R, E=E, w=0.0, nu=NU), seed=5)
    out = adhesive_fit.fit_adhesive((z, f), r=R, nu=NU, E=E, k=K_CANT, contact_start_m=ZC)
    b = out["adhesion_bound"]
    assert b["parameter"] == "w" and out["w_J_per_m2"] is None
    assert b["value"] is not None and b["value"] < A.start_w(-3 * sigma, R)
    assert out["adhesion_E_Pa"] == pytest.approx(E, rel=0.05)


# ------------------------------------------------------------------- with surface tension
KEYS = ("K", "dK_da", "b", "delta1", "F1")
D_TAU = {"K": "dK_dtau", "dK_da": "ddK_da_dtau", "b": "db_dtau", "delta1": "ddelta1_dtau",
         "F1": "dF1_dtau"}


class FEMCurves:
    """The AdhesiveCurves interface from AdhesiveContact curves at a few τ (cubic in τ)."""

    def __init__(self, contacts, nu=0.5):
        self.contacts = list(contacts)
        self.taus = np.array([c.tau for c in self.contacts])
        self.nu = nu
        self.tau_range = (float(self.taus[0]), float(self.taus[-1]))
        self._a = (max(c.a_range[0] for c in self.contacts) * 1.001,
                   min(c.a_range[1] for c in self.contacts) * 0.999)

    def a_range(self, tau):
        return self._a

    def contact(self, tau, a):
        from scipy.interpolate import CubicSpline

        a = np.asarray(a, dtype=float)
        vals = {k: [] for k in KEYS}
        for c in self.contacts:  # AdhesiveContact's K, K', b, delta1 from one inversion
            x = c._x(a)
            K, la1 = np.exp(x), c._la(x, 1)
            dK = K / (a * la1)
            b = np.exp(c._lb(x))
            d1 = b * c._lb(x, 1) / (a * la1) / dK
            for k, v in zip(KEYS, (K, dK, b, d1, K * d1 - b), strict=True):
                vals[k].append(v)
        out = {}
        for k, v in vals.items():
            sp = CubicSpline(self.taus, np.array(v), axis=0)
            out[k], out[D_TAU[k]] = sp(tau), sp(tau, 1)
        return out


@pytest.fixture(scope="module")
def tension_model():
    """jkr_tension with FEM curves at τ = 0..0.2 (the coarse mesh of tests/test_adhesion.py)."""
    pytest.importorskip("skfem")
    from afmfit.fem.adhesion import AdhesiveContact
    from afmfit.fem.solve import SolverSettings, get_model

    fem = get_model(SolverSettings(nu=0.5, grading=0.2, bulk_grading=0.8, h_min=3e-3, D=1e4))
    prov = FEMCurves([AdhesiveContact.from_model(fem, t) for t in (0.0, 0.03, 0.06, 0.1,
                                                                    0.15, 0.2)])
    return A.AdhesiveModel("jkr_tension", A.jkr_tension_model.params,
                           A.jkr_tension_model.fit_params, lambda nu: prov,
                           A.jkr_tension_model.example)


TAU, WD = 0.05, 0.003    # t/(r E*), w/(E* r): the jump at a = 0.1 r, well resolved


def test_tension_model_gradient_equals_central_differences(tension_model):
    """Analytic ∂F/∂(δ, E, t, w) against central differences (relative step 1e-6): 1e-6 of
    the largest value."""
    m = tension_model
    ex = dict(r=R, E=E, t=TAU * R * E_STAR, w=WD * E_STAR * R, nu=NU)
    d = np.linspace(0.01, 0.2, 60) * R
    _, Fd, parts = m.grad(d, wrt=("E", "t", "w"), **ex)
    h = 1e-6 * d
    num = (m.force(d + h, **ex) - m.force(d - h, **ex)) / (2 * h)
    assert np.abs(Fd - num).max() <= 1e-6 * np.abs(num).max()
    for p in ("E", "t", "w"):
        hp = 1e-6 * ex[p]
        num = (m.force(d, **{**ex, p: ex[p] + hp}) - m.force(d, **{**ex, p: ex[p] - hp})) \
            / (2 * hp)
        assert np.abs(parts[p] - num).max() <= 1e-6 * np.abs(num).max(), p


def test_tension_round_trip_recovers_E_t_w(tension_model, monkeypatch):
    """E, t, w free on one retract (τ = 0.05, w/(E* r) = 0.003): each within 4 standard
    errors of the truth on two seeds; t and w correlated (one curve separates them only
    through the shape of the branch)."""
    monkeypatch.setattr(A, "jkr_tension_model", tension_model)
    t, w = TAU * R * E_STAR, WD * E_STAR * R
    for seed in (0, 2):
        z, f, _ = synthetic(tension_model, dict(r=R, E=E, t=t, w=w, nu=NU), seed, deep=0.2)
        out = adhesive_fit.fit_adhesive((z, f), r=R, nu=NU, E=1.2 * E, t=1.5 * t, t_free=True,
                                    k=K_CANT, contact_start_m=ZC + 10e-9)
        assert out["adhesion_model"] == "jkr_tension" and out["adhesion_bound"] is None
        for key, true in (("adhesion_E_Pa", E), ("adhesion_t_N_per_m", t),
                          ("w_J_per_m2", w)):
            lo, hi = out["interval_" + key]
            se = (hi - lo) / (2 * 1.96)
            assert abs(out[key] - true) <= 4 * se, (key, out[key], true, se)
        assert abs(out["corr_t_w"]) > 0.3 and out["adhesion_corr_E_t"] is not None


def test_the_table_provider_serves_jkr_tension():
    """With the adhesive table (afmfit.forcetable.adhesive): its τ = τ_min curve is JKR on the
    sphere within 1e-2 of the largest force (the table's stated accuracy is finer)."""
    adh = pytest.importorskip("afmfit.forcetable.adhesive")
    try:
        prov = adh.load_adhesive(None, nu=0.5)
    except InputError as exc:
        pytest.skip(str(exc))
    tau0 = prov.tau_range[0]
    if tau0 > 1e-3:
        pytest.skip(f"the table starts at τ = {tau0:g}")
    assert A.jkr_tension_model.available() is None
    t = max(tau0, 1e-9 / (R * E_STAR)) * R * E_STAR
    d = np.linspace(0.02, 0.2, 20) * R
    Ft = A.jkr_tension_model.force(d, r=R, E=E, t=t, w=W, nu=NU)
    Fj = A.jkr_model.force(d, r=R, E=E, w=W, nu=NU)
    assert np.max(np.abs(Ft - Fj)) <= 1e-2 * np.max(np.abs(Fj))


# ------------------------------------------------------------------- settings and the CLI
def test_settings_check_w():
    assert FitSettings(adhesion=True, w=1e-3).w == 1e-3
    assert FitSettings(adhesion=True).row_settings()["adhesion"] is True
    assert "adhesion" not in FitSettings().row_settings()
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(InputError, match="--w"):
            FitSettings(adhesion=True, w=bad)
    with pytest.raises(InputError, match="add --adhesion"):
        FitSettings(w=1e-3)


def _cli(*args):
    return CliRunner().invoke(main, ["fit", *args], catch_exceptions=False)


def _row(res):
    assert res.exit_code == 0, res.output
    [row] = json.loads(res.output)
    return row


def test_cli_fits_a_jkr_like_retract():
    """The SiN retract: a finite w with its interval, and a JKR pull-off within 10 % of the
    measured one (the model was fitted to the whole retract, not to the pull-off)."""
    row = _row(_cli(SIN, "--r", "10e-6", "--t", "0", "--adhesion", "--no-sensitivity",
                    "--json"))
    assert row["adhesion_model"] == "jkr" and row["adhesion_bound"] is None
    w, (lo, hi) = row["w_J_per_m2"], row["interval_w_J_per_m2"]
    assert 0 < lo < w < hi < 10 * lo
    assert row["pull_off_model_N"] == pytest.approx(row["pull_off_measured_N"], rel=0.1)
    assert row["adhesion_r2"] > 0.95 and row["E_Pa"] > 0  # the approach's fit is kept
    assert row["settings"]["adhesion"] is True
    text = _cli(SIN, "--r", "10e-6", "--t", "0", "--adhesion", "--no-sensitivity").output
    assert "adhesion (jkr, retract)" in text and "mJ/m^2 [" in text


def test_cli_says_when_a_retract_does_not_determine_w():
    """The spot3 JPK retract (adhesion 10 % of F max over ~100 nm, far beyond a JKR neck): a
    row, exit 0, w not determined with an upper bound and the reason."""
    row = _row(_cli(SPOT3, "--r", "10e-6", "--t", "0", "--adhesion", "--no-sensitivity",
                    "--json"))
    b = row["adhesion_bound"]
    assert row["w_J_per_m2"] is None and b["parameter"] == "w" and b["value"] > 0
    assert "not JKR-like" in b["reason"]
    assert row["E_Pa"] > 0 and row["adhesion_E_Pa"] > 0 and row["error"] is None


def test_cli_with_w_given():
    row = _row(_cli(SIN, "--r", "10e-6", "--t", "0", "--adhesion", "--w", "3e-4",
                    "--no-sensitivity", "--json"))
    assert row["w_J_per_m2"] == 3e-4 and row["adhesion_solved_for"] == ["E"]
    assert row["interval_w_J_per_m2"] is None and row["settings"]["w"] == 3e-4


@pytest.mark.parametrize("args", [["--adhesion", "--w", "-1"], ["--adhesion", "--w", "nan"],
                                  ["--adhesion", "--w", "inf"], ["--w", "1e-3"]])
def test_cli_bad_w_is_one_line(args):
    res = CliRunner().invoke(main, ["fit", SIN, "--r", "10e-6", *args])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("afmfit: error: --w")
    assert "Traceback" not in res.output


def test_without_the_adhesive_table_tension_is_a_failed_side_stage(tmp_path):
    """t ≠ 0 needs jkr_tension: with a table that has no adhesive group the row keeps the
    approach fit and says what is missing (errors['adhesive'])."""
    import shutil

    import h5py

    from afmfit.forcetable import default_table_path

    table = tmp_path / "no_adhesive.h5"
    shutil.copy(default_table_path(), table)
    with h5py.File(table, "r+") as h5:
        del h5["adhesive"]
    [row] = afmfit.fit(SIN, r=10e-6, t=1e-3, adhesion=True, sensitivity=False,
                       table=str(table)).rows
    assert row["error"] is None and row["E_Pa"] > 0
    assert "has no adhesive group" in row["errors"]["adhesive"]
    assert row["adhesion_model"] is None


def test_jkr_tension_reads_the_table_it_is_given(monkeypatch):
    """--table: jkr_tension loads its contact functions from that file (load_adhesive(path))."""
    import sys
    import types

    seen = []
    fake = types.ModuleType("afmfit.forcetable.adhesive")
    fake.load_adhesive = lambda path=None, nu=0.5: seen.append((path, nu)) or \
        A.JKRSphereCurves(nu)
    monkeypatch.setitem(sys.modules, "afmfit.forcetable.adhesive", fake)
    model = A.jkr_tension_model.for_table("my_table.h5")
    assert model is A.jkr_tension_model.for_table("my_table.h5")
    assert model.available() is None and seen == [("my_table.h5", 0.5)]
    assert A.jkr_tension_model.for_table(None) is A.jkr_tension_model
    assert A.jkr_model.for_table("my_table.h5") is A.jkr_model
