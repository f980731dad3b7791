"""The words of the diagnostics: what they say must be true of the numbers they quote."""

from __future__ import annotations

from afmfit.fitting import diagnostics


def test_the_eq3_check_says_above_for_a_b_above_sneddon():
    """b = 1.4946 against the pure Sneddon b (about 1.4836): it was said to be "within
    0.005" of it, 0.011 away; it lies above it, and b just below it is within."""
    bs = diagnostics._sneddon_b()
    tol = diagnostics.B_PRACTICAL_TOL
    above = diagnostics.seed_eq3_crosscheck(bs + 2 * tol).message
    assert f"lies above the pure Sneddon value {bs:.4f}" in above and "within" not in above
    near = diagnostics.seed_eq3_crosscheck(bs - tol / 2).message
    assert f"is within {tol:.3g} of the pure Sneddon value" in near


def test_a_percentage_beside_its_threshold_shows_the_digits_that_tell_them_apart():
    """A pull-off of 10.4 % of the maximum force printed as "10 % (> 10 %)"."""
    assert diagnostics.percent(0.104) == "10.4"
    assert diagnostics.percent(0.1002) == "10.02"
    assert diagnostics.percent(0.25) == "25"


def test_the_adhesion_advice_is_not_given_when_taken():
    """spot3 (real, pull-off 10.4 % of the maximum force): its adhesion warning advised
    "fit --adhesion fits the retract with it" even with --adhesion given; then it points to
    the adhesion_* fields, and the percentage shows the digit that tells it from 10 %."""
    from pathlib import Path

    from afmfit import batch

    spot = Path(__file__).parent / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
    for adhesion, said in ((False, "(fit --adhesion fits the retract with it)"),
                           (True, "(the adhesion_* fields: the retract fitted with it)")):
        row = batch.fit_paths([str(spot)], r=10e-6, t=0.0, adhesion=adhesion,
                              progress=False)[0]
        (w,) = [w for w in row["warnings"] if w.startswith("adhesion: pull-off")]
        pct = diagnostics.percent(row["adhesion"]["pull_off_fraction"])
        assert pct.startswith("10.4") and w.endswith(said) and f" is {pct} % of the max" in w
        assert f"adhesion: pull-off is {pct} % of the maximum force (> 10 %)" in \
            row["quality_reasons"]
