"""`afmfit simulate` from the command line: plan, JSON, clear errors."""

import json
import subprocess
import sys

import numpy as np
from click.testing import CliRunner

from afmfit import reference as ref
from afmfit.cli import main


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_simulate_json_sneddon():
    res = run("simulate", "--r", "50e-9", "--E", "1e6", "--nu", "0.42", "--t", "0",
              "--deltas", "0.01,0.1,0.25", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["plan"]["model"] == "sneddon"
    d = np.array(out["delta_m"])
    np.testing.assert_allclose(d, [0.5e-9, 5e-9, 12.5e-9])
    np.testing.assert_allclose(out["force_N"],
                               ref.sneddon_force(d, 50e-9, ref.reduced_modulus(1e6, 0.42)))


def test_simulate_fem_text_and_json():
    args = ["simulate", "--r", "50e-9", "--E", "1e6", "--nu", "0.42", "--t", "0.03",
            "--deltas", "0.05,0.125,0.25", "--surface", "linear", "--accuracy", "3e-3"]
    res = run(*args)
    assert res.exit_code == 0, res.output
    assert "plan: fem" in res.output and "mesh level" in res.output
    js = json.loads(run(*args, "--json").output)
    ratio = js["force_over_hertz"][1]
    assert 2.8 <= ratio <= 3.1
    assert js["plan"]["settings"]["D"] > 100


def test_simulate_bad_input_one_line_exit_2():
    for args in (["--r", "-1", "--E", "1e6"], ["--r", "1e-8", "--E", "1e6", "--deltas", "a,b"],
                 ["--r", "1e-8", "--E", "1e6", "--nu", "0.9"]):
        res = run("simulate", *args)
        assert res.exit_code == 2
        assert res.output.count("\n") == 1 and "error" in res.output
        assert "Traceback" not in res.output


def test_help_is_fast_and_light():
    code = ("import sys, afmfit.cli; "
            "bad = [m for m in ('skfem', 'matplotlib', 'h5py', 'pandas') if m in sys.modules]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
