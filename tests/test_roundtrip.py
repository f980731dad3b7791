"""Round trips: simulate a raw curve with known (r, E, t) and noise, fit the missing one.

Curves: :func:`afmfit.synthetic.synth_curve` with the force table as force model (so model
error is nil), r = 2 um, E = 10 kPa, tau = 0.4 (t = 10.7 mN/m), k = 0.1 N/m, depth r/4,
400 points per segment, white noise 40 pN (about 0.4 % of the maximum force, typical of a
colloidal probe), baseline offset and tilt that preprocessing must remove; seeded.

Tolerance, per solved parameter p: |ln(p_fit / p_true)| < 4 se + 2 ε_table, where se is
the fit's own standard error of ln p (from its 95 % interval) and ε_table the table's
accuracy. A correct, unbiased fit is inside 4 se with probability 0.99994, so a failure
means a bias, not bad luck; and an absolute 5 % cap, so that a huge se cannot hide a bad fit.
"""

import math
import os
from pathlib import Path

import pytest
from conftest import write_synthetic_csv

from afmfit import reference
from afmfit.batch import fit_paths

TABLE = None
if not os.environ.get("AFMFIT_TABLE"):
    from afmfit.forcetable import default_table_path

    if not default_table_path().exists() and Path("/tmp/tab1.h5").exists():
        TABLE = "/tmp/tab1.h5"

R, E, TAU, NU = 2e-6, 10e3, 0.4, 0.5
T = TAU * R * float(reference.reduced_modulus(E, NU))


def _tab():
    from afmfit.forcetable import load_table

    try:
        return load_table(TABLE)
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"no force table: {exc}")


def make_curve(path, seed, noise=40e-12):
    tab = _tab()
    write_synthetic_csv(path, lambda d: tab.force(d, R, E, T, NU), {"tip radius": R}, k=0.1,
                        contact_m=3e-6, approach_range_m=1e-6, delta_max_m=R / 4, n_points=400,
                        noise_N=noise, tilt_N_per_m=2e-4, offset_N=1e-10, seed=seed)
    return tab


def check(row, p, truth, acc):
    key = {"E": "E_Pa", "t": "t_N_per_m", "r": "r_m"}[p]
    v = row[key]
    lo, hi = row["interval_" + key]
    se = math.log(hi / lo) / (2 * 1.96)
    err = math.log(v / truth)
    assert abs(err) < 4 * se + 2 * acc, (p, v, truth, se)
    assert abs(v / truth - 1) < 0.05, (p, v, truth)
    return v / truth - 1


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("solve", ["E", "t", "r"])
def test_round_trip_recovers_the_missing_one(tmp_path, solve, seed):
    f = tmp_path / "c.csv"
    tab = make_curve(f, seed)
    given = {"r": R, "E": E, "t": T}
    given[solve] = None
    rows = fit_paths([str(f)], table=TABLE, progress=False, **given)
    assert len(rows) == 1 and rows[0]["error"] is None, rows[0]["error"]
    assert rows[0]["solved_for"] == [solve]
    check(rows[0], solve, {"r": R, "E": E, "t": T}[solve], tab.accuracy)


def test_round_trip_joint_E_and_t(tmp_path):
    f = tmp_path / "c.csv"
    tab = make_curve(f, 3, noise=10e-12)
    rows = fit_paths([str(f)], r=R, table=TABLE, progress=False)
    row = rows[0]
    assert row["error"] is None and row["solved_for"] == ["E", "t"]
    check(row, "E", E, tab.accuracy)
    check(row, "t", T, tab.accuracy)
    assert row["corr_E_t"] < 0


def test_undetermined_tension_gives_a_bound(tmp_path):
    """tau = 1e-4 with 40 pN noise: tension is invisible -> an upper bound, no number."""
    tab = _tab()
    t_small = 1e-4 * R * float(reference.reduced_modulus(E, NU))
    f = write_synthetic_csv(tmp_path / "c.csv", lambda d: tab.force(d, R, E, t_small, NU),
                            {"tip radius": R}, k=0.1, contact_m=3e-6, approach_range_m=1e-6,
                            delta_max_m=R / 4, n_points=400, noise_N=40e-12, seed=5)
    row = fit_paths([str(f)], r=R, E=E, table=TABLE, progress=False)[0]
    assert row["error"] is None
    assert row["t_N_per_m"] is None
    b = row["bound"]
    assert b["parameter"] == "t" and b["side"] == "upper"
    assert b["value"] is not None and b["value"] > t_small


def test_calibration_errors_widen_the_interval(tmp_path):
    f = tmp_path / "c.csv"
    make_curve(f, 1)
    a = fit_paths([str(f)], r=R, t=T, table=TABLE, progress=False)[0]
    b = fit_paths([str(f)], r=R, t=T, table=TABLE, k_err=0.1, r_err=0.05, progress=False)[0]
    wa = a["interval_E_Pa"][1] / a["interval_E_Pa"][0]
    wb = b["interval_E_Pa"][1] / b["interval_E_Pa"][0]
    assert wb > wa * 1.5
    # with t held, a larger E also lowers tau, so F grows slower than E: dlnE/dlnF > 1
    assert 1.0 < b["calibration"]["parameters"]["E"]["S_force"] < 4.0


@pytest.mark.slow
@pytest.mark.parametrize("solve", ["E", "t", "r"])
def test_interval_coverage(tmp_path, solve):
    """>= 90 % of 100 seeded replicates have the truth in the 95 % interval."""
    truth = {"r": R, "E": E, "t": T}
    given = dict(truth)
    given[solve] = None
    key = {"E": "E_Pa", "t": "t_N_per_m", "r": "r_m"}[solve]
    hit = 0
    n = 100
    for seed in range(n):
        f = tmp_path / f"c{seed}.csv"
        make_curve(f, 1000 + seed)
        row = fit_paths([str(f)], table=TABLE, progress=False, **given)[0]
        lo, hi = row["interval_" + key]
        hit += lo <= truth[solve] <= hi
    print(f"\ncoverage of the 95 % interval of {solve} over {n} replicates: {hit}/{n}")
    assert hit >= 0.9 * n, hit
