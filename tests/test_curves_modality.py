"""Modality: only force-distance curves are fitted; the others get one clear load error.

The real files are afmformats' own test files (tests/data, MIT licence): creep-compliance
(``fmt-jpk-cc_*``: approach, constant-force pause, retract), stress-relaxation
(``fmt-jpk-sr_*``: approach, constant-height pause, retract) and a JPK calibration save
(``fmt-jpk-cl_*``: deflection in volts, no sensitivity or force conversion defined).
"""

import json

import pytest
from click.testing import CliRunner
from test_curves_io import NON_FD, REAL

from afmfit.batch import fit_paths
from afmfit.cli import main
from afmfit.curves import load_curves
from afmfit.curves.vendor import file_modality
from afmfit.errors import InputError

EXCEPTION_NAMES = ("Error", "Exception", "Traceback")


@pytest.mark.parametrize("path", list(NON_FD), ids=lambda p: p.name[:16])
def test_non_fd_file_gives_one_line_naming_its_modality(path):
    modality = NON_FD[path]
    assert file_modality(path) == modality
    # also with the calibration a calibration save lacks: the modality is the problem
    for options in ({}, {"k": 0.1, "invols": 50e-9}):
        with pytest.raises(InputError) as err:
            load_curves(path, **options)
        msg = str(err.value)
        assert "\n" not in msg
        assert msg.startswith(str(path))
        assert f"holds a {modality} curve" in msg
        assert "force-distance curves only" in msg  # what afmfit fits: the way out
        assert not any(word in msg for word in EXCEPTION_NAMES)


@pytest.mark.parametrize("path", list(REAL), ids=lambda p: p.name[:24])
def test_every_fd_file_is_force_distance(path):
    modality = file_modality(path)
    assert modality in ("force-distance", None)  # None: afmformats cannot tell before loading
    options = REAL[path][0]
    curves = load_curves(path, **options)
    assert all(c.metadata.get("imaging mode", "force-distance") == "force-distance"
               for c in curves)


def test_batch_row_and_cli_for_a_creep_compliance_file():
    path = next(p for p, m in NON_FD.items() if m == "creep-compliance")
    (row,) = fit_paths([str(path)], r=10e-6, t=0.0, progress=False)
    assert row["error_stage"] == "load"
    assert "creep-compliance" in row["error"]
    res = CliRunner().invoke(main, ["fit", str(path), "--r", "10e-6", "--json"])
    assert res.exit_code != 0  # was: fitted as force-distance, exit 0
    rows = json.loads(res.stdout)
    assert "creep-compliance" in rows[0]["error"]
    assert rows[0]["E_Pa"] is None


def test_stress_relaxation_message_is_about_the_modality():
    """Was: "no initial value for 'E' and no tip radius" although --r was given."""
    path = next(p for p, m in NON_FD.items() if m == "stress-relaxation")
    (row,) = fit_paths([str(path)], r=10e-6, progress=False)
    assert "stress-relaxation" in row["error"] and "tip radius" not in row["error"]
