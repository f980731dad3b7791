"""The Python API (`import afmfit`): the CLI's rows, its errors, its version, a light import."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from importlib.metadata import version as dist_version
from pathlib import Path

import pytest
from click.testing import CliRunner

import afmfit
from afmfit.cli import main

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = sorted((ROOT / "sample_curves").glob("*.csv"))
PDMS = ROOT / "sample_curves" / "pdms_sharp_tip.csv"


def _cli_rows(args):
    res = CliRunner().invoke(main, ["fit", *args, "--json", "--quiet"])
    assert res.exit_code == 0, res.output
    return json.loads(res.stdout)


def test_samples_exist():
    assert len(SAMPLES) >= 5


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_api_rows_equal_cli_rows(path):
    """`afmfit.fit(path)` gives exactly the rows `afmfit fit path --json` prints (header r)."""
    cli = _cli_rows([str(path), "--no-sensitivity"])
    api = afmfit.fit(str(path), sensitivity=False)
    assert json.loads(api.to_json()) == cli


def test_api_rows_equal_cli_rows_main_command():
    cli = _cli_rows([str(PDMS), "--r", "50e-9", "--t", "4.333e-3"])
    res = afmfit.fit(PDMS, r=50e-9, t=4.333e-3)
    assert json.loads(res.to_json()) == cli
    assert res[0].E_Pa == cli[0]["E_Pa"]
    assert res.to_dataframe().E_Pa[0] == cli[0]["E_Pa"]
    # the sample's truth (its header): the README's claim, within the fitted interval
    lo, hi = res[0].interval_E_Pa
    assert lo < 130e3 < hi


def test_loaded_curves_fit_like_their_file():
    curves = afmfit.load(PDMS)
    assert len(curves) == 1
    from_curves = afmfit.fit(curves, r=50e-9, t=4.333e-3, sensitivity=False)
    from_path = afmfit.fit(str(PDMS), r=50e-9, t=4.333e-3, sensitivity=False)
    assert from_curves.rows == from_path.rows


def test_dataframe_columns_are_the_csv_columns(tmp_path):
    out = tmp_path / "rows.csv"
    res = CliRunner().invoke(main, ["fit", str(PDMS), "--r", "50e-9", "--t", "4.333e-3",
                                    "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    with open(out, newline="", encoding="utf-8") as fh:
        header = next(csv.reader(fh))
    api = afmfit.fit(PDMS, r=50e-9, t=4.333e-3)
    assert list(api.to_dataframe().columns) == header
    api.to_csv(tmp_path / "api.csv")
    assert (tmp_path / "api.csv").read_text() == out.read_text()


def test_errors_are_the_packages_with_the_cli_message():
    with pytest.raises(afmfit.InputError) as info:
        afmfit.fit(PDMS, r=50e-9, E=1e5, t=1e-3)
    res = CliRunner().invoke(main, ["fit", str(PDMS), "--r", "50e-9", "--E", "1e5",
                                    "--t", "1e-3"])
    assert res.exit_code == 2
    assert res.stderr.strip() == f"afmfit: error: {info.value}"
    with pytest.raises(afmfit.InputError, match="no such file"):
        afmfit.load("no/such/file.csv")
    assert issubclass(afmfit.TableError, afmfit.AfmfitError)
    with pytest.raises(afmfit.InputError, match="takes file paths or curves"):
        afmfit.fit([PDMS, 3.5], r=50e-9)
    with pytest.raises(afmfit.InputError, match="nothing to fit"):
        afmfit.fit([], r=50e-9)


def test_a_bad_file_is_a_failed_result_not_an_exception(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("height (m),force (N)\n1,2\n")
    res = afmfit.fit([str(bad), str(PDMS)], r=50e-9, t=4.333e-3, sensitivity=False)
    assert len(res) == 2 and len(res.failed) == 1
    assert res[0].error and not res[0].ok and res[1].ok


@pytest.mark.parametrize("model,t", [("analytic", 0.0), ("table", 4.333e-3)])
def test_simulate_equals_cli_json(model, t):
    sim = afmfit.simulate(50e-9, 130e3, t=t, model=model, n=5)
    res = CliRunner().invoke(main, ["simulate", "--r", "50e-9", "--E", "130e3", "--t", str(t),
                                    "--model", model, "--n", "5", "--json"])
    assert res.exit_code == 0, res.output
    cli = json.loads(res.stdout)
    assert cli["force_N"] == sim.to_dict()["force_N"]
    assert cli["plan"] == sim.plan.to_dict()


def test_report_from_results(tmp_path):
    res = afmfit.fit(PDMS, r=50e-9, t=4.333e-3, sensitivity=False)
    info = afmfit.report(res, tmp_path / "r.pdf")
    assert Path(info["path"]).read_bytes()[:5] == b"%PDF-"
    assert info["n_curves"] == 1 and info["n_failed"] == 0


def test_default_table_is_inside_the_package(monkeypatch):
    monkeypatch.delenv("AFMFIT_TABLE", raising=False)
    tab = afmfit.ForceTable.default()
    pkg = Path(afmfit.__file__).resolve().parent
    assert Path(tab.path).resolve().parent == pkg / "data"
    # the repository's precomputed/ is the same file, not a copy
    assert (ROOT / "precomputed" / "afmfit_default_table.h5").resolve() == Path(tab.path).resolve()


def test_version_single_sourced():
    res = CliRunner().invoke(main, ["--version"])
    assert res.output.strip() == f"afmfit, version {afmfit.__version__}"
    assert dist_version("afmfit") == afmfit.__version__
    out = subprocess.run([sys.executable, "-m", "afmfit", "--version"], capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out == f"afmfit, version {afmfit.__version__}"
    changelog = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert f"## [{afmfit.__version__}]" in changelog


def test_import_is_light():
    code = ("import sys, afmfit; "
            "print(sorted(m for m in ('numpy', 'scipy', 'h5py', 'pandas', 'matplotlib', "
            "'skfem') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_public_surface_documented():
    """Every public name has a docstring with numpydoc sections where it takes arguments."""
    for name in ("fit", "load", "simulate", "report", "build_table"):
        doc = getattr(afmfit, name).__doc__
        assert doc and "Parameters" in doc and "Returns" in doc, name
    assert set(afmfit.__all__) <= set(dir(afmfit))


def test_adhesive_simulate_equals_cli_json():
    args = dict(r=1e-6, E=1e4, t=2e-3, w=1e-3, n=20, delta_max=0.1e-6, k=0.1)  # CLI --k default
    sim = afmfit.simulate(args.pop("r"), args.pop("E"), **args)
    res = CliRunner().invoke(main, ["simulate", "--r", "1e-6", "--E", "1e4", "--t", "2e-3",
                                    "--w", "1e-3", "--n", "20", "--delta-max", "0.1",
                                    "--json"])
    assert res.exit_code == 0, res.output
    cli = json.loads(res.stdout)
    assert cli["force_N"] == sim.to_dict()["force_N"]
    assert cli["adhesion"] == json.loads(json.dumps(sim.to_dict()["adhesion"]))
    with pytest.raises(afmfit.InputError, match="needs the FEM"):
        afmfit.simulate(1e-6, 1e4, w=1e-3, model="analytic")


def test_failed_rows_say_failed_and_the_curve_index_stays_an_integer(tmp_path):
    """A folder of tests/data, r and t = 0: the files that fail to load (no calibration, not
    force-distance) had quality None, where the guide promises good, poor or failed, so
    ``df[df.quality == "failed"]`` missed them; and their missing curve index made the
    DataFrame's ``curve`` column float (0.0, 1.0, NaN)."""
    data = Path(__file__).parent / "data"
    res = afmfit.fit(str(data), r=10e-6, t=0.0)
    df = res.to_dataframe()
    assert set(df["quality"]) <= {"good", "poor", "failed"}
    failed = df[df["quality"] == "failed"]
    assert len(failed) == int(df["error"].notna().sum()) > 0
    assert all(reasons and reasons[0].startswith("stopped at ") for reasons in
               failed["quality_reasons"])
    assert str(df["curve"].dtype) == "Int64"
    assert df["curve"].isna().any() and (df["curve"].dropna() >= 0).all()


def test_simulate_checks_its_inputs_as_fit_does():
    """simulate(r=10) (10 m) was accepted where fit refuses it; simulate(n=10.0) said
    "--n must be >= 1"."""
    with pytest.raises(afmfit.InputError, match="--r 10 m is not an AFM tip radius"):
        afmfit.simulate(10, 1e3)
    with pytest.raises(afmfit.InputError, match="--n must be a whole number >= 1, got 10.0"):
        afmfit.simulate(1e-6, 1e3, n=10.0)
    with pytest.raises(afmfit.InputError, match="--E must be a positive number"):
        afmfit.simulate(1e-6, -1.0)


def test_simulate_with_the_table_states_its_model_error():
    """simulate(model="table") claimed the table's interpolation accuracy (4.5e-4) while its
    model, the linearised surface area, is 0.56 % from the exact-area FEM at tau = 0.5,
    delta/r = 0.2. Its error estimate now adds the planner's bound of the linearisation,
    which holds the difference to the FEM, and a warning says when it exceeds the accuracy
    asked; at t = 0 there is none."""
    import numpy as np

    d = np.array([2e-9, 5e-9, 10e-9])
    tab = afmfit.simulate(50e-9, 130e3, t=4.333e-3, deltas=d, model="table")
    fem = afmfit.simulate(50e-9, 130e3, t=4.333e-3, deltas=d)
    assert fem.plan.model == "fem" and "exact" in " ".join(fem.plan.reasons)
    diff = np.abs(tab.force_N / fem.force_N - 1).max()
    assert diff > 2 * 4.5e-4  # the effect the interpolation accuracy did not cover
    assert diff <= tab.plan.error_estimate
    assert any("linearised surface area" in w for w in tab.warnings)
    flat = afmfit.simulate(50e-9, 130e3, t=0.0, deltas=d, model="table")
    assert not flat.warnings and flat.plan.error_estimate < 1e-3


def test_a_result_prints_the_block_the_cli_prints():
    """print(result) gave only the dataclass-like repr: the CLI's block (values with their
    intervals in suitable units, quality, warnings) was private to the CLI."""
    sample = ROOT / "sample_curves" / "pdms_sharp_tip.csv"
    res = afmfit.fit(str(sample), r=50e-9, t=4.333e-3)[0]
    cli = CliRunner().invoke(main, ["fit", str(sample), "--r", "50e-9", "--t", "4.333e-3"])
    assert cli.exit_code == 0
    assert str(res) == res.summary() == cli.output.rstrip("\n")
    assert "E = 131.5 kPa [128.8, 134.2]" in str(res)
