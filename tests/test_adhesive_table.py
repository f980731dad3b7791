"""The force table's adhesive group (issue 14): stored functions, limits, derivatives, builds.

Dimensionless (r = 1, E* = 1, tau = t/(r E*), w in E* r). The shipped table's group is read
back and checked against the exact-sphere JKR at tau = 0, the liquid-like limit at large tau
and direct FEM solves (AdhesiveContact on the group's own mesh) at off-grid tau; measured
values are in benchmarks/results/adhesive_table.txt.
"""

import json
import shutil

import h5py
import numpy as np
import pytest

from afmfit import reference as R
from afmfit import reference_adhesion as RA
from afmfit.errors import InputError, OutOfRangeError, TableError
from afmfit.forcetable import adhesive_build as AB
from afmfit.forcetable import default_table_path, load_table
from afmfit.forcetable.adhesive import QUANTITIES, load_adhesive
from afmfit.forcetable.build import build_table, seed_partial

SHIPPED = default_table_path()


@pytest.fixture(scope="module")
def curves():
    return load_adhesive()


def test_shipped_group_is_there_and_small(curves):
    """One group serves every nu (frictionless); the file stays under 5 MB."""
    assert curves.tau_range == (0.0, float(load_table().tau[-1]))
    lo, hi = curves.a_range(1.0)
    h_min = json.loads(curves.attrs["settings"])["solver"]["h_min"]
    assert 10 * h_min <= lo <= 11 * h_min   # AdhesiveContact's a_min = 10 h_min, + margin
    assert hi >= 0.65          # the contact radius at delta/r = 0.5 and t = 0
    assert load_adhesive(nu=0.3).a.size == curves.a.size
    assert SHIPPED.stat().st_size <= 5e6


def test_tau0_reproduces_jkr_on_the_exact_sphere(curves):
    """tau = 0: K = 2a, K' = 2 (to 1e-6: a_k = K_k/2 by construction) and delta_1, F_1 within
    1e-3 of Sneddon's sphere (the FEM's discretisation error at this mesh, ~5e-4); the
    adhesive curve and both pull-offs within 1 % of the exact-sphere JKR for a/r <= 0.1."""
    a = np.geomspace(*curves.a_range(0.0), 301)
    c = curves.contact(0.0, a)
    np.testing.assert_allclose(c["K"], 2 * a, rtol=1e-6)
    np.testing.assert_allclose(c["dK_da"], 2.0, rtol=1e-6)
    np.testing.assert_allclose(c["delta1"], R.sneddon_delta(a, 1.0), rtol=1e-3)
    np.testing.assert_allclose(c["F1"], R.sneddon_force_from_a(a, 1.0, 1.0), rtol=1e-3)
    w = 2e-4
    a = np.geomspace(curves.a_range(0.0)[0], 0.1, 200)
    d, F = curves.curve(0.0, a, w)
    Fr, dr = RA.jkr_sphere_force_from_a(a, 1, 1, w), RA.jkr_sphere_delta_from_a(a, 1, 1, w)
    assert np.abs(F - Fr).max() <= 1e-2 * np.abs(Fr).max()
    assert np.abs(d - dr).max() <= 1e-2 * np.abs(dr).max()
    for control in ("force", "displacement"):
        F_po, _, a_po = curves.pull_off(0.0, w, control)
        F_ref, a_ref = RA.jkr_sphere_pull_off(1, 1, w, control)
        assert F_po == pytest.approx(F_ref, rel=1e-2) and a_po == pytest.approx(a_ref, rel=1e-2)


@pytest.mark.parametrize("tau", [30.0, 300.0])
def test_large_tau_is_the_liquid_like_limit(curves, tau):
    """Off-grid large tau, pull-off radius 0.06 r (w = 2 tau 0.06^2): F(a) within 2e-3 of
    max |F| of the liquid-like limit with the sphere's slope, 2 pi tau a (a/sqrt(1-a^2) -
    sqrt(2 w/tau)), for a/r <= 0.1, and the pull-off within 1e-3 of that limit's minimum
    (the elastic correction falls as 1/tau: measured 4.7e-4 at tau = 30, 4.8e-5 at 300) and
    within 3e-3 of -pi w r (the linearised paraboloid's value, 1.8e-3 from the sphere's)."""
    w = 2 * tau * 0.06**2
    a = np.geomspace(curves.a_range(tau)[0], 0.1, 200)
    F = curves.curve(tau, a, w)[1]
    Fl = RA.liquid_adhesion_force_from_a(a, 1, tau, w, sphere=True)
    assert np.abs(F - Fl).max() <= 2e-3 * np.abs(Fl).max()
    F_po = curves.pull_off(tau, w, "force")[0]
    dense = np.geomspace(0.02, 0.2, 200001)
    F_liq = RA.liquid_adhesion_force_from_a(dense, 1, tau, w, sphere=True).min()
    assert F_po / F_liq == pytest.approx(1, abs=1e-3)
    assert F_po / RA.liquid_pull_off_force(1, w) == pytest.approx(1, abs=3e-3)


def _against_direct(curves, model, taus, a, tol, w_radii=(0.05, 0.2)):
    """Max relative errors of the table against AdhesiveContact of `model` at (taus, a)."""
    from afmfit.fem.adhesion import AdhesiveContact

    for tau in taus:
        ac = AdhesiveContact.from_model(model, tau, a_max=AB.A_MAX)
        c = curves.contact(tau, a)
        for q, direct in zip(QUANTITIES, (ac.K(a), ac.dK(a), ac.delta1(a), ac.force1(a)),
                             strict=True):
            assert np.abs(c[q] / direct - 1).max() <= tol[q], (tau, q)
        for w in AB.pull_off_pairs(tau, w_radii):
            for control in ("force", "displacement"):
                got = curves.pull_off(tau, w, control)[0]
                assert got == pytest.approx(ac.pull_off(w, control)[0], rel=tol[control]), (
                    tau, w, control)


def _midpoints(x):
    lx = np.log(x)
    return np.exp(0.5 * (lx[1:] + lx[:-1]))


def test_off_grid_tau_against_direct_fem_small_table(tmp_path):
    """A table with the default tau spacing (tau in [1e-4, 10], 31 taus) on a coarse mesh
    (seconds): at every off-grid tau (geometric midpoints and tau_1/2) and every fourth
    off-grid a, K, K', delta_1, F_1 within 1e-4 of AdhesiveContact on the same mesh, the
    pull-offs (force and displacement control, radii ~0.15 and 0.3 r) within 1e-4.
    Measured: <= 1.9e-5 (F_1, tau_1/2) and <= 5e-6 (pull-offs)."""
    from afmfit.fem.solve import SolverSettings, get_model

    out = tmp_path / "dense.h5"
    build_table(out, tau_min=1e-4, tau_max=10.0, n_tau=31, n_delta=6, accuracy=3e-2,
                progress=False)
    curves = load_adhesive(out)
    model = get_model(SolverSettings(**json.loads(curves.attrs["settings"])["solver"]))
    taus = [0.5 * curves.tau[1], *_midpoints(curves.tau[1:])]
    tol = dict.fromkeys(QUANTITIES, 1e-4) | {"force": 1e-4, "displacement": 1e-4}
    _against_direct(curves, model, [float(t) for t in taus], _midpoints(curves.a)[::4], tol,
                    w_radii=(0.15, 0.3))


@pytest.mark.slow
def test_off_grid_tau_against_direct_fem(curves):
    """The shipped group (slow: its model takes ~6 s idle, a minute under load): at off-grid
    tau (tau_1/2, geometric midpoints around 1e-2 and 10) and off-grid a, K, K', delta_1, F_1
    within 2e-4 of AdhesiveContact on the group's own mesh (benchmarks/adhesive_table.py,
    every midpoint: <= 8e-5), the force-control pull-off within 1e-4 and the
    displacement-control one within 2e-3 (it sits at the flat minimum of delta(a), whose
    direct value carries the kinks of AdhesiveContact's splines' second derivatives:
    benchmark <= 7e-4, falling as 1/n_a)."""
    from afmfit.fem.solve import SolverSettings, get_model

    settings = json.loads(curves.attrs["settings"])["solver"]
    model = get_model(SolverSettings(**settings))
    lt = np.log(curves.tau[1:])
    j = [int(np.argmin(np.abs(lt - np.log(x)))) for x in (1e-2, 10.0)]
    taus = [0.5 * curves.tau[1]] + [float(np.exp(0.5 * (lt[i] + lt[i + 1]))) for i in j]
    tol = dict.fromkeys(QUANTITIES, 2e-4) | {"force": 1e-4, "displacement": 2e-3}
    _against_direct(curves, model, taus, _midpoints(curves.a)[::5], tol)


def _fd(f, x, h):
    return (f(x + h) - f(x - h)) / (2 * h)


@pytest.mark.parametrize("tau", [0.0, 3e-5, 0.37, 120.0])
def test_derivatives_are_those_of_the_interpolant(curves, tau):
    """Every derivative `contact` returns matches central differences of the returned values
    (relative step 1e-5; 1e-5 of the scale, the larger of the derivative and the value over
    a or tau + tau_1), at tau = 0 too (one-sided there, 1e-3)."""
    a = np.geomspace(curves.a[1], curves.a[-2], 37)
    c = curves.contact(tau, a)
    h = 1e-5 * a
    for name, key in (("dK_da", "K"), ("d2K_da2", "dK_da"), ("ddelta1_da", "delta1"),
                      ("dF1_da", "F1"), ("db_da", "b")):
        fd = _fd(lambda x, k=key: curves.contact(tau, x)[k], a, h)
        tol = 1e-3 if name == "dK_da" else 1e-5    # dK_da is stored, not K's derivative
        scale = max(np.abs(fd).max(), np.abs(c[key] / a).max())   # K'' = 0 at tau = 0
        assert np.abs(c[name] - fd).max() <= tol * scale, name
    ht = 1e-5 * max(tau, curves.tau[1])
    for name, key in (("dK_dtau", "K"), ("ddK_da_dtau", "dK_da"), ("ddelta1_dtau", "delta1"),
                      ("dF1_dtau", "F1"), ("db_dtau", "b")):
        if tau == 0.0:
            fd = (curves.contact(ht, a)[key] - c[key]) / ht
            rtol = 1e-3
        else:
            fd = _fd(lambda x, k=key: curves.contact(x, a)[k], tau, ht)
            rtol = 1e-5
        scale = max(np.abs(fd).max(), np.abs(c[key]).max() / (tau + curves.tau[1]))
        assert np.abs(c[name] - fd).max() <= rtol * scale, name


def test_envelope_of_the_stored_functions(curves):
    """Physics of the stored data: the non-adhesive path is the envelope of the lines
    F = K delta - b, so dF_1/da = K d delta_1/da and K' delta_1 = db/da (within 2e-3: the
    four are stored and interpolated independently)."""
    a = np.geomspace(*curves.a_range(), 200)
    for tau in (0.0, 1e-3, 0.5, 50.0):
        c = curves.contact(tau, a)
        np.testing.assert_allclose(c["dF1_da"], c["K"] * c["ddelta1_da"], rtol=2e-3)


def test_out_of_range_and_missing_group(curves, tmp_path):
    with pytest.raises(OutOfRangeError, match="tau"):
        curves.contact(2 * curves.tau[-1], [0.1])
    with pytest.raises(OutOfRangeError, match="contact radius"):
        curves.contact(1.0, [0.9])
    bare = tmp_path / "no_adhesive.h5"
    shutil.copy(SHIPPED, bare)
    with h5py.File(bare, "r+") as f:
        del f["adhesive"]
    load_table(bare)                         # still a valid force table
    with pytest.raises(InputError) as exc:
        load_adhesive(bare, nu=0.45)
    msg = str(exc.value)
    assert "\n" not in msg and str(bare) in msg and "0.45" in msg and "build-table" in msg
    flipped = tmp_path / "flipped.h5"
    shutil.copy(SHIPPED, flipped)
    with h5py.File(flipped, "r+") as f:
        d = next(iter(f["adhesive"].values()))["K"]
        d[3, 3] = d[3, 3] * (1 + 1e-6)
    with pytest.raises(TableError, match="content hash"):
        load_adhesive(flipped)


# ---- build-table: checkpointed and resumable (a tiny grid on a coarse mesh: seconds) ------
TINY = dict(n_tau=5, n_delta=6, accuracy=3e-2, progress=False)


def _adhesive(path):
    with h5py.File(path) as f:
        g = next(iter(f["adhesive"].values()))
        return {k: g[k][()] for k in g}, dict(g.attrs)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("adh") / "fresh.h5"
    build_table(out, **TINY)
    return out


def test_interrupted_adhesive_rows_resume(tiny, tmp_path, monkeypatch):
    """A build killed in the adhesive rows leaves no file; --resume computes only the rows
    not done and writes the same group, bit for bit, as an uninterrupted build."""
    out = tmp_path / "t.h5"
    real, calls = AB.row, []

    def dying(model, tau, a):
        if len(calls) == 3:
            raise KeyboardInterrupt
        calls.append(tau)
        return real(model, tau, a)

    monkeypatch.setattr(AB, "row", dying)
    with pytest.raises(KeyboardInterrupt):
        build_table(out, **TINY)
    assert not out.exists()
    part = tmp_path / "t.h5.partial" / "nu=0.5,frictionless" / "adhesive"
    assert len(list(part.glob("row_*.npy"))) == 3 and (part / "a_grid.npy").exists()
    calls.clear()
    monkeypatch.setattr(AB, "row", lambda m, t, a: (calls.append(t), real(m, t, a))[1])
    build_table(out, **TINY, resume=True)
    assert len(calls) == TINY["n_tau"] + 1 - 3
    got, attrs = _adhesive(out)
    ref, ref_attrs = _adhesive(tiny)
    for k in ref:
        assert np.array_equal(got[k], ref[k]), k
    assert attrs["content_hash"] == ref_attrs["content_hash"]
    assert load_adhesive(out).accuracy == pytest.approx(load_adhesive(tiny).accuracy)


def test_adhesive_group_added_to_an_existing_table(tiny, tmp_path, monkeypatch):
    """--from-table's path: a table without the group, seeded as done, gains the same group
    while its slices come out bit-identical (no force slice is recomputed)."""
    old = tmp_path / "old.h5"
    shutil.copy(tiny, old)
    with h5py.File(old, "r+") as f:
        del f["adhesive"]
    out = tmp_path / "new.h5"
    assert seed_partial(old, out, **{k: v for k, v in TINY.items() if k != "progress"}) == [
        "nu=0.5,frictionless"]
    from afmfit.fem.solve import IndentationModel

    real, sweeps = IndentationModel.sweep, []
    monkeypatch.setattr(IndentationModel, "sweep",
                        lambda self, tau, d: (sweeps.append(len(d)), real(self, tau, d))[1])
    build_table(out, **TINY, resume=True)
    assert sweeps.count(TINY["n_delta"]) == 1    # the t = 0 edge check; no slice recomputed
    with h5py.File(old) as a, h5py.File(out) as b:
        assert np.array_equal(a["slices/nu=0.5,frictionless/log_ratio"][()],
                              b["slices/nu=0.5,frictionless/log_ratio"][()])
        assert a.attrs["content_hash"] == b.attrs["content_hash"]
    assert _adhesive(out)[1]["content_hash"] == _adhesive(tiny)[1]["content_hash"]
    with pytest.raises(InputError, match="grid"):
        seed_partial(old, tmp_path / "other.h5", n_tau=6, n_delta=6, accuracy=3e-2)


def test_from_table_cli(tiny, tmp_path):
    """`build-table --from-table`: one line on what it takes, the group added, exit 0; a table
    of another grid is refused in one line (exit 2)."""
    import subprocess
    import sys

    old = tmp_path / "old.h5"
    shutil.copy(tiny, old)
    with h5py.File(old, "r+") as f:
        del f["adhesive"]
    out = tmp_path / "new.h5"
    base = [sys.executable, "-m", "afmfit", "build-table", "--n-delta", "6", "--accuracy",
            "3e-2", "--quiet", "--from-table", str(old)]
    p = subprocess.run(base + ["--n-tau", "5", "--out", str(out)], capture_output=True,
                       text=True)
    assert p.returncode == 0, p.stderr
    assert "1 group(s) done (nu=0.5,frictionless)" in p.stderr
    assert "adhesive group" in p.stdout
    assert _adhesive(out)[1]["content_hash"] == _adhesive(tiny)[1]["content_hash"]
    bad = subprocess.run(base + ["--n-tau", "7", "--out", str(tmp_path / "x.h5")],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "grid" in bad.stderr
