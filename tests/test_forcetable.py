"""The force table: schema, validation, interpolation accuracy, edges and resumable builds."""

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from afmfit import reference as ref
from afmfit.errors import OutOfRangeError, TableError
from afmfit.forcetable import SCHEMA_VERSION, default_table_path, load_table
from afmfit.forcetable.build import build_table

SHIPPED = default_table_path()
needs_shipped = pytest.mark.skipif(not SHIPPED.exists(), reason="no shipped table")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A small frictionless + bonded table built by the command itself (coarse, fast)."""
    out = tmp_path_factory.mktemp("tab") / "tiny.h5"
    build_table(out, n_tau=6, n_delta=10, nus=(0.5, 0.3), contacts=("frictionless", "bonded"),
                accuracy=2e-2, progress=False)
    return out


def test_schema_and_attributes(tiny):
    tab = load_table(tiny)
    with h5py.File(tiny) as f:
        assert f.attrs["schema_version"] == SCHEMA_VERSION
        for key in ("afmfit_version", "command_line", "build_wall_time_s", "content_hash",
                    "accuracy", "model"):
            assert key in f.attrs
        for g in f["slices"].values():
            s = json.loads(g.attrs["settings"])
            assert {"solver", "plan", "nu_check"} <= set(s)
            assert s["solver"]["D"] > 1 and g.attrs["check_max_error"] >= 0
    assert set(tab.contacts()) == {"frictionless", "bonded"}
    assert np.isfinite(tab.accuracy)
    with h5py.File(tiny) as f:      # the adhesive group: frictionless only (one, nu-free)
        assert set(f["adhesive"]) == {"nu=0.5,frictionless"}
        g = f["adhesive"]["nu=0.5,frictionless"]
        assert g["K"].shape == (len(tab.tau) + 1, g["a_over_r"].size)
        assert json.loads(g.attrs["checks"])["nu_check"]["nu"] == 0.3


def test_frictionless_nu_independence_is_measured(tiny):
    with h5py.File(tiny) as f:
        g = f["slices"]["nu=0.5,frictionless"]
        check = json.loads(g.attrs["settings"])["nu_check"]
    assert check["nu"] == 0.3 and check["max_rel_diff"] < 2e-2


def _corrupt_copies(src, tmp_path):
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(src.read_bytes()[:2000])
    flipped = tmp_path / "flipped.h5"
    shutil.copy(src, flipped)
    with h5py.File(flipped, "r+") as f:
        d = f["slices"]["nu=0.5,frictionless"]["log_ratio"]
        d[0, 0] = d[0, 0] + 1e-3
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(3)
    newer = tmp_path / "newer.h5"
    shutil.copy(src, newer)
    with h5py.File(newer, "r+") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"not an hdf5 file at all")
    return {"truncated": trunc, "content hash": flipped, "not an afmfit": foreign,
            "newer": newer, "truncated or corrupted": garbage}


def test_bad_files_are_refused_clearly(tiny, tmp_path):
    for words, path in _corrupt_copies(tiny, tmp_path).items():
        with pytest.raises(TableError) as exc:
            load_table(path)
        msg = str(exc.value)
        assert "\n" not in msg and str(path) in msg
        assert words.split()[0] in msg or words in msg


def test_bad_table_cli_exit_2(tiny, tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_bytes(tiny.read_bytes()[:500])
    p = subprocess.run([sys.executable, "-m", "afmfit.cli", "simulate", "--r", "5e-8", "--E",
                        "1e6", "--t", "0.03", "--model", "table", "--table", str(bad)],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0 and "corrupted" in p.stderr


def test_edges_and_ranges(tiny):
    tab = load_table(tiny)
    d = np.geomspace(1e-3, 0.5, 30)
    # t = 0 is exactly Sneddon; just below tau_min the first-order expansion continues the grid
    assert np.all(tab.log_ratio(d, 0.0) == 0.0)
    lo = tab.tau[0]
    inside = tab.log_ratio(d, lo)
    below = tab.log_ratio(d, lo * (1 - 1e-9))
    np.testing.assert_allclose(below, inside, rtol=1e-6, atol=1e-12)
    with pytest.raises(OutOfRangeError, match="delta/r"):
        tab.log_ratio([0.9], 1.0)
    with pytest.raises(OutOfRangeError, match="nu"):
        tab.force([1e-9], 1e-7, 1e5, 0.01, nu=0.2, contact="bonded")
    # in SI the force scales as E* r^2 at fixed tau and delta/r
    r, E, nu = 50e-9, 1e6, 0.5
    tau = 0.5
    t = tau * r * ref.reduced_modulus(E, nu)
    F1 = tab.force(d * r, r, E, t, nu)
    F2 = tab.force(d * 2 * r, 2 * r, 3 * E, 2 * 3 * t, nu)
    np.testing.assert_allclose(F2, F1 * 3 * 4, rtol=1e-12)


@needs_shipped
def test_shipped_table_is_smooth_and_monotone():
    tab = load_table()
    d = np.geomspace(tab.delta[0], tab.delta[-1], 400)
    taus = np.geomspace(tab.tau[0], tab.tau[-1], 200)
    for contact in tab.contacts():
        nus = [0.5] if contact == "frictionless" else sorted({s.nu for s in tab.slices.values()
                                                               if s.contact == contact})
        for nu in nus:
            F = np.array([np.exp(tab.log_ratio(d, tau, nu, contact))
                          * ref.sneddon_force(d, 1.0, 1.0) for tau in taus])
            assert np.all(np.diff(F, axis=1) > 0), f"F not increasing in delta ({contact}, {nu})"
            assert np.all(np.diff(F, axis=0) > 0), f"F not increasing in tau ({contact}, {nu})"


@needs_shipped
def test_shipped_table_rebuilt_slice_and_off_grid_accuracy():
    """Rebuild one slice with its recorded settings: grid values match the file, and mid-cell
    (off-grid in tau and delta) interpolation is within 0.2 % of direct solves."""
    from afmfit.fem.solve import SolverSettings, get_model

    tab = load_table()
    name = "nu=0.5,frictionless"
    with h5py.File(SHIPPED) as f:
        settings = json.loads(f["slices"][name].attrs["settings"])["solver"]
    model = get_model(SolverSettings(**settings))  # shared with test_adhesive_table
    i = len(tab.tau) // 2
    res = model.sweep(float(tab.tau[i]), tab.delta)
    stored = tab.slices[name].log_ratio[i]
    np.testing.assert_allclose(np.log(res.force / ref.sneddon_force(tab.delta, 1.0, 1.0)),
                               stored, atol=1e-9)
    lt, ld = np.log(tab.tau), np.log(tab.delta)
    worst = 0.0
    for j in range(0, len(tab.tau) - 1, max(1, len(tab.tau) // 6)):
        tau_mid = float(np.exp(0.5 * (lt[j] + lt[j + 1])))
        d_mid = np.exp(0.5 * (ld[1:] + ld[:-1]))[::7]
        direct = model.sweep(tau_mid, d_mid).force
        interp = np.exp(tab.log_ratio(d_mid, tau_mid)) * ref.sneddon_force(d_mid, 1.0, 1.0)
        worst = max(worst, float(np.abs(interp / direct - 1).max()))
    print("worst mid-cell interpolation error", worst)
    assert worst <= 2e-3


def test_interrupted_build_resumes(tmp_path):
    out = tmp_path / "t.h5"
    cmd = [sys.executable, "-m", "afmfit.cli", "build-table", "--out", str(out), "--n-tau", "8",
           "--n-delta", "8", "--accuracy", "3e-2", "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    part = Path(str(out) + ".partial")
    deadline = time.time() + 120
    while time.time() < deadline:
        if part.exists() and any(part.rglob("tau_*.npy")):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists(), "a partial build must not leave the final file"
    done = len(list(part.rglob("tau_*.npy")))
    assert done >= 1
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 2 and "--resume" in again.stderr
    ok = subprocess.run(cmd + ["--resume"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert out.exists() and not part.exists()
    fresh = tmp_path / "fresh.h5"
    fresh_cmd = [c if c != str(out) else str(fresh) for c in cmd]
    subprocess.run(fresh_cmd, check=True, capture_output=True)
    assert load_table(out).content_hash == load_table(fresh).content_hash
    with h5py.File(out) as a, h5py.File(fresh) as b:
        assert (a["adhesive/nu=0.5,frictionless"].attrs["content_hash"]
                == b["adhesive/nu=0.5,frictionless"].attrs["content_hash"])
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


# ---- fast evaluation and derivatives (used by the fitter's analytic Jacobian) ------------
@needs_shipped
def test_cell_polynomials_reproduce_the_spline():
    """The per-cell bicubic form equals the bicubic spline and its derivatives, also below
    delta_min (linear extension in ln delta) — checked at random points, 1e-10."""
    tab = load_table()
    rng = np.random.default_rng(7)
    for sl in tab.slices.values():
        spl = tab._spline(sl)
        for lt in rng.uniform(tab._lt[0], tab._lt[-1], 6).tolist() + [tab._lt[0], tab._lt[-1]]:
            ld = np.concatenate([rng.uniform(tab._ld[0] - 3.0, tab._ld[-1], 300), tab._ld])
            L, Lt, Ld = tab._scalar_tau_grad(np.exp(ld), math.exp(lt), sl.nu, sl.contact, True)
            ldc = np.maximum(ld, tab._ld[0])
            x = np.full(ld.size, lt)
            want_L, want_Ld = spl.ev(x, ldc), spl.ev(x, ldc, dy=1)
            want_Lt = spl.ev(x, ldc, dx=1)
            ext = ld - ldc
            want_L = want_L + want_Ld * ext
            want_Lt = want_Lt + spl.ev(x, ldc, dx=1, dy=1) * ext
            for got, want in ((L, want_L), (Lt, want_Lt), (Ld, want_Ld)):
                assert np.abs(got - want).max() < 1e-10


def test_sneddon_log_ratio_matches_the_exact_force():
    from afmfit.forcetable import sneddon_log_ratio

    x = np.geomspace(1e-10, 1.0, 30001)
    S, Sx = sneddon_log_ratio(x)
    F, dF = ref.sneddon_force_grad(x, 1.0, 1.0)
    assert np.abs(S - np.log(F / ref.hertz_force(x, 1.0, 1.0))).max() < 1e-9
    assert np.abs(Sx - (x * dF / F - 1.5)).max() < 1e-7
    assert np.allclose(F, ref.sneddon_force(x, 1.0, 1.0), rtol=1e-15, atol=0)


@needs_shipped
@pytest.mark.parametrize("contact,nu", [("frictionless", 0.5), ("bonded", 0.47)])
@pytest.mark.parametrize("tau", [5e-5, 3e-3, 0.5, 40.0, 3e3])
def test_force_grad_matches_central_differences(contact, nu, tau):
    """force_grad's dF/d(delta, E, t, r) against central differences of force (step 1e-6
    relative; tolerance 1e-6 of the largest value), on and off the grid (tau = 5e-5 is the
    first-order extension below tau_min, 3e3 the membrane asymptote above tau_max)."""
    tab = load_table()
    r, E = 1e-6, 1e4
    t = tau * r * E / (1 - nu * nu)
    d = np.geomspace(1e-4 * r, 0.49 * r, 200)
    F, Fd, parts = tab.force_grad(d, r, E, t, nu, contact, wrt=("E", "t", "r"))
    assert np.allclose(F, tab.force(d, r, E, t, nu, contact), rtol=1e-14, atol=0)
    h = 1e-6

    def central(**kw):
        up = {k: v * (1 + h) for k, v in kw.items()}
        dn = {k: v * (1 - h) for k, v in kw.items()}
        base = dict(delta=d, r=r, E=E, t=t)
        (name, v), = kw.items()
        return (tab.force(**{**base, **up}, nu=nu, contact=contact)
                - tab.force(**{**base, **dn}, nu=nu, contact=contact)) / (2 * h * v)

    num = {"E": central(E=E), "t": central(t=t), "r": central(r=r)}
    for k, v in num.items():
        assert np.abs(parts[k] - v).max() <= 1e-6 * np.abs(v).max(), k
    nd = central(delta=d)
    assert np.abs(Fd - nd).max() <= 1e-6 * np.abs(nd).max()


@needs_shipped
def test_the_first_order_extension_below_tau_min_has_its_exact_derivatives():
    """Below tau_min, ln R = ln(R0 + tau A(delta)): log_ratio_grad's d ln R/d ln tau and
    d ln R/d ln delta are that expression's (central differences of log_ratio, step 1e-6 in
    the logarithms, agree to 1e-6 of each derivative's largest value: the cubic cells are
    only C1 at their knots, where a central difference is first order), 0 in ln delta below
    delta_min, where it is constant; the value is log_ratio's, bitwise. (Until 2026-12-22
    they were central differences themselves: four more evaluations of the cells.)"""
    tab = load_table()
    d = np.concatenate([np.geomspace(0.2 * tab.delta[0], 0.9 * tab.delta[0], 5),
                        np.geomspace(1.5 * tab.delta[0], 0.95 * tab.delta[-1], 40)])
    h = 1e-6
    # frictionless (t = 0: Sneddon, ln R = 0) and bonded at nu = 0.3 (its own t = 0 limit,
    # the tangent in tau to the grid at tau_min)
    for nu, contact in ((0.5, "frictionless"), (0.3, "bonded")):
        for tau in (0.0, 1e-6, 3e-5, 0.9 * tab.tau[0]):
            t = np.full(d.shape, tau)
            L, Lt, Ld = tab.log_ratio_grad(d, t, nu, contact)
            assert np.array_equal(L, tab.log_ratio(d, t, nu, contact))
            if tau == 0:
                assert not Lt.any()
                assert not L.any() and not Ld.any() if contact == "frictionless" else L.all()
                continue

            def lr(dd, tt, nu=nu, contact=contact):
                return tab.log_ratio(dd, tt, nu, contact)

            # the central difference's own rounding: bonded ln R = log(R), R ≈ 1.017, is
            # rounded to about one ulp of 1, so a difference of two over 2h to 2 eps/h (1e-6
            # of its derivative at tau = 1e-6, 5e-5, is below that); frictionless ln R is
            # log1p of the first-order term, rounded relative to it: no such floor
            fd_noise = 0.0 if contact == "frictionless" else 2 * np.finfo(float).eps / h
            nt = (lr(d, t * math.exp(h)) - lr(d, t * math.exp(-h))) / (2 * h)
            assert np.abs(Lt - nt).max() <= 1e-6 * np.abs(nt).max() + fd_noise
            inner = (d * math.exp(-h) > tab.delta[0]) & (d * math.exp(h) < tab.delta[-1])
            nd = (lr(d * math.exp(h), t) - lr(d * math.exp(-h), t)) / (2 * h)
            assert (np.abs(Ld[inner] - nd[inner]).max()
                    <= 1e-6 * np.abs(nd[inner]).max() + fd_noise)
            assert not Ld[d < tab.delta[0]].any()


@needs_shipped
@pytest.mark.parametrize("nu,contact", [(0.5, "frictionless"), (0.3, "bonded"),
                                        (0.49, "bonded")])
def test_the_extension_below_tau_min_joins_the_grid_in_slope(nu, contact):
    """ln R and d ln R/d ln tau are continuous at tau_min (C1). The line from Sneddon's R = 1
    to R(tau_min) had a slope up to 45 % off the grid's there (the grid's error at tau_min
    divided by tau_min), and a kink in the force against t held the E-t fit of a real curve
    (the reference-points map's curve 2) on the seam, tau = tau_min to 3e-7. (Below
    delta_min the two differ as before: the extension is constant in ln delta there, the grid
    linear; a shallow point's force is small, and the grid's slope there is its edge's.)"""
    tab = load_table()
    d = np.geomspace(1.001 * tab.delta[0], 0.95 * tab.delta[-1], 60)
    lo, hi = (tab.log_ratio_grad(d, np.full(d.shape, tab.tau[0] * k), nu, contact)
              for k in (1 - 1e-9, 1 + 1e-9))
    np.testing.assert_allclose(lo[0], hi[0], rtol=1e-6)
    np.testing.assert_allclose(lo[1], hi[1], rtol=1e-6)  # d ln R/d ln tau
    np.testing.assert_allclose(lo[2], hi[2], rtol=1e-5, atol=1e-9)  # d ln R/d ln delta
    # the t = 0 limit: Sneddon's for the frictionless slice; and R grows with tau below
    # tau_min, as it does on the grid (a tension only stiffens the contact)
    taus = tab.tau[0] * np.linspace(0.0, 1.0, 21)
    L = np.array([tab.log_ratio(d, np.full(d.shape, x), nu, contact) for x in taus])
    assert np.all(np.diff(L, axis=0) > 0)
    if contact == "frictionless":
        assert not L[0].any()


def test_a_real_curves_tension_is_not_held_on_the_tau_min_seam():
    """The reference-points map's curve 2 (real, r = 10 µm), E and t fitted with the table:
    the fit's tau was 1.0000003e-4, on tau_min, where the extension below it met the grid
    at a kink. With the C1 join it ends off the seam. (The row no longer reports this t: with
    the residuals' correlation, lag-1 0.99, in t's likelihood ratio, the data do not
    determine it.)"""
    import afmfit
    from afmfit.curves import prepare
    from afmfit.fitting.modelfit import fit_model

    path = Path(__file__).parent / "data" / "fmt-jpk-fd_map-data-reference-points.jpk-force-map"
    curve = afmfit.load(str(path))[2]
    tab = load_table()
    got = fit_model(prepare(curve), tab.force, {"E": 57.0, "t": 7e-8},
                    {"r": 10e-6, "nu": 0.5, "contact": "frictionless"},
                    delta_max=0.499 * 10e-6)
    E, t = got.values["E"], got.values["t"]
    tau = t / (10e-6 * E / 0.75)
    assert abs(tau / tab.tau[0] - 1) > 1e-3 and 50 < E < 65


def test_a_bonded_contact_keeps_its_t_0_force_below_tau_min():
    """Bonded, nu = 0.3: its t = 0 force is 1.7 % above Sneddon's (the FEM, simulate). Below
    tau_min the table's first-order extension was anchored at Sneddon's R = 1, so the bonded
    force faded into the frictionless one as tau -> 0 (0 at t = 0, 0.83 % at tau = 5e-5).
    Now: at t = 0 the table's bonded/frictionless ratio is the FEM's within twice the table's
    accuracy (each force within it), the extension joins the grid at tau_min, and a fit at
    t = 0 with a bonded contact uses it (Sneddon is frictionless)."""
    import afmfit

    T = afmfit.ForceTable.default()
    r, E, nu = 50e-9, 130e3, 0.3
    d = np.array([2e-9, 5e-9, 10e-9])
    fem = [np.asarray(afmfit.simulate(r, E, nu=nu, t=0.0, deltas=d, contact=c).force_N)
           for c in ("bonded", "frictionless")]
    table = [T.force(d, r, E, 0.0, nu, c) for c in ("bonded", "frictionless")]
    np.testing.assert_allclose(table[0] / table[1], fem[0] / fem[1], rtol=2 * T.accuracy)
    assert np.all(fem[0] / fem[1] - 1 > 0.015)  # the effect is there to lose
    Es = E / (1 - nu ** 2)
    lo, hi = (T.force(d, r, E, k * T.tau[0] * r * Es, nu, "bonded") for k in (0.9999, 1.0001))
    np.testing.assert_allclose(lo, hi, rtol=1e-6)
    pdms = Path(__file__).resolve().parents[1] / "sample_curves" / "pdms_sharp_tip.csv"
    rows = [afmfit.fit(str(pdms), r=50e-9, nu=nu, contact="bonded", t=t)[0] for t in (0.0, 1e-7)]
    assert rows[0].model == "table" and rows[0].E_Pa == pytest.approx(rows[1].E_Pa, rel=1e-4)
    sneddon = afmfit.fit(str(pdms), r=50e-9, nu=nu, t=0.0)[0]
    assert sneddon.model == "sneddon" and rows[0].E_Pa < 0.99 * sneddon.E_Pa


def test_a_bonded_contact_with_t_not_determined_reports_its_own_t_0_E():
    """spot3 (real), r only, ν = 0.3 bonded: t is not determined, and E was reported at
    t = 0 as the frictionless Sneddon fit's (17.98 kPa, the row saying bonded). It is now
    the table's bonded fit at t = 0, the E that --t 0 gives, with its onset sensitivity."""
    import afmfit

    spot = Path(__file__).parent / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
    # with the contact fitted, and held at an onset method's (the t = 0 fit must hold it too:
    # a first version re-fitted it, E 17.69 against the held onset's 8.56 kPa)
    for onset in ("fit", "min-force"):
        kw = dict(r=10e-6, nu=0.3, contact="bonded", onset=onset)
        row = afmfit.fit(str(spot), **kw)[0]
        held = afmfit.fit(str(spot), t=0.0, **kw)[0]
        assert row.t_N_per_m is None and row.bound["parameter"] == "t"
        assert row.model == "table (t = 0)" and held.model == "table"
        assert row.E_Pa == pytest.approx(held.E_Pa, rel=1e-6), onset
        assert row.E_Pa < 0.99 * row.sneddon_E_Pa  # the frictionless one it was
        assert "sensitivity" not in (row.errors or {})
        # the onset sensitivity is the t = 0 fit's, around its own contact point
        np.testing.assert_allclose(row.onset_sensitivity["value"],
                                   held.onset_sensitivity["value"], rtol=1e-5)
    from afmfit.reporting.formatting import regime

    assert regime(row.row, None) == "table (t=0)"  # the report called it Sneddon


def test_the_extension_below_tau_min_keeps_the_joint_fit_of_a_real_curve_short(monkeypatch):
    """spot3 (real), r only: its E–t fit runs t down to its floor through the extension below
    tau_min in 23 model calls. A first C1 extension, the quadratic from R(0) = 1 to the
    grid's value and slope at tau_min, doubled the grid's error in the depth shape of small
    tensions, and the fit zig-zagged in ln t for 134 calls (spot3 at r only 2.2 times
    slower); the bend flat at tau = 0 keeps the secant's shape there."""
    from afmfit import batch
    from afmfit.curves import load_curves
    from afmfit.fitting import FitSettings, modelfit

    calls = []
    real = modelfit._quick_start

    def counted(prob, *a, **k):
        got = yield from real(prob, *a, **k)
        if list(prob.names) == ["E", "t"]:
            calls.append(prob.nfev)
        return got

    monkeypatch.setattr(modelfit, "_quick_start", counted)
    spot = Path(__file__).parent / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
    row = batch.fit_one(load_curves(str(spot))[0], FitSettings(r=10e-6).with_table())
    assert row["error"] is None and row["t_N_per_m"] is None
    assert calls and max(calls) <= 40, calls
