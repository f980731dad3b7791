"""The power laws of a batch of curves (afmfit.fitting.powerlaw_many) against the reference
curve by curve (afmfit.fitting.fits.powerlaw), on the requests real and shipped curves make.

Tolerances: a and b to 1e-11 relative (both converge to a Newton step below 1e-13 of b; the
sums differ from the reference's dot products in rounding only). The standard errors to 1e-6
relative: they come from the pseudo-inverse of the sandwich's normal matrix in unscaled δ,
whose columns δ^b and a δ^b ln δ are nearly parallel (condition numbers up to ~1e14 on these
curves), so a rounding difference of 1e-16 in a sum moves them by up to cond × 1e-16; the
largest difference seen was 1.8e-7 (2026-12-24).
"""

from pathlib import Path

import numpy as np
import pytest

from afmfit.curves import load_curves
from afmfit.errors import InputError
from afmfit.fitting import FitSettings, fits
from afmfit.fitting import powerlaw_many as plm
from afmfit.fitting.many import fit_many
from afmfit.fitting.powerlaw_many import PowerLawRequest, powerlaw_many

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
#: every file of tests/data that loads without further options (the others need k, InvOLS
#: or are not force-distance curves)
REAL = ["fmt-jpk-fd_spot3-0192.jpk-force",
        "fmt-jpk-fd_flipsign_2015.05.22-15.31.49.352.jpk-force",
        "fmt-jpk-fd_map-data-reference-points.jpk-force-map",
        "fmt-jpk-fd_map0d_extracted.jpk-force-map", "fmt-jpk-fd_map2x2_extracted.jpk-force-map",
        "fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series",
        "fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data",
        "fmt-chiaro-txt_AEBP1_Indentation_002.txt", "fmt-hdf5-fd_version_0.13.3.h5",
        "fmt-igor-fd_SiN_FD_plot.ibw", "fmt-igor-fd_U3_3_p10004.ibw",
        "fmt-tab-fd_version_0.13.3.tab"]
SAMPLES = ["pdms_sharp_tip.csv", "noisy.csv"]


@pytest.fixture(scope="module")
def requests_made():
    """The power-law requests the fits of real and shipped curves make (t = 0 and t given)."""
    made = []
    real = powerlaw_many

    def recording(reqs):
        reqs = list(reqs)
        made.extend(reqs)
        return real(reqs)

    curves = [c for name in REAL for c in load_curves(str(DATA / name))]
    samples = [c for name in SAMPLES for c in load_curves(str(ROOT / "sample_curves" / name))]
    mp = pytest.MonkeyPatch()
    mp.setattr(plm, "powerlaw_many", recording)
    try:
        fit_many(curves, FitSettings(r=10e-6, t=0.0).with_table())
        fit_many(samples, FitSettings(r=50e-9, t=4.333e-3).with_table())
    finally:
        mp.undo()
    assert len(made) >= len(curves) + len(samples) - 2  # a curve may stop before its power law
    return made


def _reference(rq):
    try:
        return fits.powerlaw((-rq.delta, rq.f), 0.0, delta_max=rq.delta_max,
                             contact_se_m=rq.contact_se_m)
    except Exception as exc:  # noqa: BLE001 - compared with the batch's
        return exc


def _text(exc) -> str:
    """An error's message without the curve's name (the reference's is "arrays")."""
    return str(exc).split(": ", 1)[-1]


def test_the_batch_gives_each_curve_the_reference_power_law(requests_made, monkeypatch):
    lags = []
    real_lag_sums = plm._lag_sums

    def lag_sums(win, pairs, lag):
        lags.append(lag)
        return real_lag_sums(win, pairs, lag)

    monkeypatch.setattr(plm, "_lag_sums", lag_sums)
    got = powerlaw_many(requests_made)
    assert max(lags) >= 3  # correlated residuals: the Newey–West branch, over several lags
    with_se = 0
    for rq, g in zip(requests_made, got, strict=True):
        ref = _reference(rq)
        if isinstance(ref, Exception):
            assert type(g) is type(ref) and _text(g) == _text(ref)
            continue
        (fit, dmax), (rfit, rdmax) = g, ref
        assert dmax == rdmax
        assert fit.a == pytest.approx(rfit.a, rel=1e-11)
        assert fit.b == pytest.approx(rfit.b, rel=1e-11)
        assert fit.se_a == pytest.approx(rfit.se_a, rel=1e-6)
        assert fit.se_b == pytest.approx(rfit.se_b, rel=1e-6)
        with_se += rq.contact_se_m is not None
    assert with_se >= 5  # the contact point's error is exercised


def test_a_curves_power_law_does_not_depend_on_the_others_in_its_batch(requests_made):
    together = powerlaw_many(requests_made)
    backwards = powerlaw_many(requests_made[::-1])[::-1]
    for rq, a, b in zip(requests_made, together, backwards, strict=True):
        alone = rq.solve() if not isinstance(a, Exception) else a
        assert a == b and a == alone  # to the last bit (PowerLawFit is a tuple of floats)


def test_a_curve_the_newton_steps_do_not_settle_is_fitted_by_the_reference(requests_made,
                                                                           monkeypatch):
    """With no Newton step allowed, every curve goes to the reference (its own variable
    projection, else Levenberg–Marquardt): the reference's bits, the contact error aside."""
    monkeypatch.setattr(plm, "_VP_MAX_ITER", 0)
    plain = [PowerLawRequest(rq.delta, rq.f, rq.delta_max, None, rq.label)
             for rq in requests_made]
    for rq, g in zip(plain, powerlaw_many(plain), strict=True):
        ref = _reference(rq)
        if isinstance(ref, Exception):
            assert _text(g) == _text(ref)
        else:
            assert g == ref


def test_too_few_points_is_the_references_error_and_costs_no_other_curve():
    delta = np.linspace(-50e-9, 200e-9, 120)
    f = np.where(delta > 0, 1e-3 * np.clip(delta, 0, None) ** 1.4, 0.0)
    good = PowerLawRequest(delta, f, 150e-9, None, "good")
    short = PowerLawRequest(delta, f, 3e-9, None, "short")
    flat = PowerLawRequest(delta, -np.abs(f), 150e-9, None, "flat")
    got = powerlaw_many([short, good, flat])
    for rq, g in ((short, got[0]), (flat, got[2])):
        with pytest.raises(InputError) as ref:
            fits.powerlaw((-rq.delta, rq.f), 0.0, delta_max=rq.delta_max)
        assert isinstance(g, InputError) and _text(g) == _text(ref.value)
    fit, dmax = got[1]
    assert fit.b == pytest.approx(1.4, rel=1e-9) and dmax <= 150e-9


def test_a_curve_the_batch_hands_over_keeps_the_others_theirs(requests_made, monkeypatch):
    """One curve of a batch whose Newton steps fail goes to the reference (its fit and errors
    then the reference's own, the contact error aside); the others keep their batch's bits."""
    plain = [PowerLawRequest(rq.delta, rq.f, rq.delta_max, None, rq.label)
             for rq in requests_made]
    before = powerlaw_many(plain)
    first = next(i for i, g in enumerate(before) if not isinstance(g, Exception))
    real_vp = plm._vp
    calls = []

    def failing_first(win, b0):
        A, b, ok = real_vp(win, b0)
        if not calls:  # the main fits' call: curve `first` of the batch did not settle
            ok = ok.copy()
            ok[0] = False
        calls.append(1)
        return A, b, ok

    handed = []
    real_reference = plm._reference_fit

    def reference_fit(delta, f):
        handed.append(delta.size)
        return real_reference(delta, f)

    monkeypatch.setattr(plm, "_vp", failing_first)
    monkeypatch.setattr(plm, "_reference_fit", reference_fit)
    batch = [plain[first]] + plain[:first] + plain[first + 1:]
    after = powerlaw_many(batch)
    assert len(handed) == 1 and after[0] == _reference(plain[first])
    assert after[1:] == before[:first] + before[first + 1:]
