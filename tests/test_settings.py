"""FitSettings: the options of a fit checked once, with the CLI's one-line messages; what is
solved for on a curve; the fit window in m."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from afmfit.curves import load_curves
from afmfit.errors import InputError
from afmfit.fitting.settings import ROW_SETTINGS, FitRange, FitSettings

PDMS = Path(__file__).resolve().parent.parent / "sample_curves" / "pdms_sharp_tip.csv"
R_FILE = 5e-8  # the file's "# tip radius"


@pytest.mark.parametrize(("kw", "msg"), [
    (dict(r=-1e-6), "--r must be a positive number, got -1e-06"),
    (dict(E=0), "--E must be a positive number, got 0.0"),
    (dict(t=-0.1), "--t must be a non-negative number, got -0.1"),
    (dict(r_err=float("nan")), "--r-err must be a non-negative number, got nan"),
    # a relative error of 100 % or more was meant in %: --k-err 10 gave E [5e-08, 6e+09] Pa
    (dict(k_err=10), "--k-err is a relative error (0.1 for 10 %); 10 is 1000 %: for 10 % "
                     "give --k-err 0.1"),
    (dict(r_err=1.0), "--r-err is a relative error"),
    (dict(nu=0.6), "--nu must be in (-1, 0.5], got 0.6"),
    (dict(onset="guess"), "--onset must be fit or one of"),
    (dict(segment="both"), "--segment must be approach or retract, got 'both'"),
    # the Python API's own check (the CLI's choices): "sticky" fitted Sneddon at t = 0 and
    # recorded contact "sticky"; "bootstrap" failed every curve at its model stage
    (dict(contact="sticky"), "--contact must be frictionless or bonded, got 'sticky'"),
    (dict(interval="bootstrap"), "--interval must be jacobian or profile, got 'bootstrap'"),
    (dict(r=1e-6, E=1e3, t=0.01), "nothing to solve for"),
    (dict(fit_range="12nm"), "--range takes LOW:HIGH"),
    (dict(fit_range="0:12"), "needs a unit"),
    (dict(fit_range="5nm:2nm"), "the lower end must be below the upper end"),
    # SI values outside the physical bounds the fits use: another unit, most likely
    (dict(r=1, t=0), "--r 1 m is not an AFM tip radius"),
    (dict(r=1e-6, t=30), "--t 30 N/m is not a surface tension"),
    (dict(E=1e13, t=0), "--E 1e+13 Pa is not a Young's modulus"),
])
def test_bad_options_give_the_cli_message(kw, msg):
    with pytest.raises(InputError) as err:
        FitSettings(**kw)
    assert msg in str(err.value) and "\n" not in str(err.value)


def test_frozen_normalised_and_replaced_not_mutated():
    s = FitSettings(r=1e-6, t=0, fit_range="2nm:0.25r", sensitivity=0)
    assert (s.r, s.t, s.sensitivity) == (1e-6, 0.0, False) and isinstance(s.t, float)
    assert s.range == FitRange(2e-9, "m", 0.25, "r")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.r = 2.0
    s2 = dataclasses.replace(s, fit_range="0:12nm")
    assert s2.range.high == pytest.approx(12e-9, rel=1e-15) and s2.range.high_kind == "m"
    assert s.range.high_kind == "r"
    with pytest.raises(InputError):
        dataclasses.replace(s, E=1e3)  # r, E and t all given: checked again


def test_the_dict_forms_keep_their_keys():
    s = FitSettings(r=1e-6, fit_range="0:0.25r")
    d = s.as_dict()
    assert list(d)[:8] == ["r", "E", "t", "nu", "contact", "onset", "fit_range",
                           "fit_range_text"]
    assert d["fit_range"] == (0.0, "m", 0.25, "r") and d["fit_range_text"] == "0:0.25r"
    assert tuple(s.row_settings()) == ROW_SETTINGS


@pytest.mark.parametrize(("kw", "solve", "r", "source"), [
    (dict(), ["E", "t"], R_FILE, "file"),
    (dict(r=1e-6), ["E", "t"], 1e-6, "option --r"),
    (dict(t=0.0), ["E"], R_FILE, "file"),
    (dict(E=1e5), ["t"], R_FILE, "file"),
    (dict(E=1e5, t=0.004), ["r"], R_FILE, "solved"),
])
def test_what_is_solved_for(kw, solve, r, source):
    [curve] = load_curves(str(PDMS))
    how = FitSettings(**kw).resolve(curve)
    assert (how.solve, how.r, how.r_source, how.nu) == (solve, r, source, 0.5)
    assert bool(how.notes) == (source == "solved")  # the file's r is only the start


def test_fit_window_in_m():
    s = FitSettings(fit_range="2nm:0.25r")
    assert s.delta_max(1e-6, None) == pytest.approx(0.25e-6, rel=1e-15)
    assert s.delta_max(1e-6, 0.1) == pytest.approx(0.1e-6, rel=1e-15)  # the table's depth
    assert s.delta_min(1e-6) == 2e-9
    whole = FitSettings()
    assert whole.delta_max(1e-6, None) is None and whole.delta_min(1e-6) is None


def test_the_settings_choices_are_the_engines():
    """FitSettings checks against its own tuples; they must be what the engine and the
    table take."""
    from afmfit.fitting.modelfit import INTERVAL_METHODS
    from afmfit.fitting.settings import CONTACTS, INTERVALS
    from afmfit.forcetable import load_table

    assert set(INTERVALS) == set(INTERVAL_METHODS)
    assert set(CONTACTS) == {sl.contact for sl in load_table().slices.values()}
