"""The numpy Student-t quantile (afmfit.fitting.student_t) against scipy.special.stdtrit."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from scipy.special import stdtrit

from afmfit.fitting.student_t import SERIES_MAX_DOF, t_quantile

DOFS = [*range(1, 41), 57, 97, 100, 101, 399, 1000, 1999, SERIES_MAX_DOF, SERIES_MAX_DOF + 1,
        10 ** 4, 10 ** 6]
#: q -> relative tolerance (the series sums P(|T| <= t): the far tail loses digits)
TOLERANCE = {0.6: 5e-13, 0.8: 5e-13, 0.9: 5e-13, 0.95: 5e-13, 0.975: 5e-13, 0.995: 5e-13,
             0.9995: 3e-12, 0.99999: 3e-11}


@pytest.mark.parametrize("q", sorted(TOLERANCE))
def test_t_quantile_matches_scipy(q):
    for dof in DOFS:
        got, want = t_quantile(dof, q), float(stdtrit(dof, q))
        assert abs(got - want) <= TOLERANCE[q] * want, (dof, q, got, want)
        assert t_quantile(dof, 1.0 - q) == -got


def test_t_quantile_closed_forms():
    """dof = 1 (Cauchy): tan(pi (q - 1/2)); dof = 2: (2q - 1) sqrt(2 / (4 q (1 - q))); to the
    tolerances of the comparison with scipy."""
    for q in (0.6, 0.9, 0.975, 0.9995):
        rel = TOLERANCE[q]
        assert t_quantile(1, q) == pytest.approx(math.tan(math.pi * (q - 0.5)), rel=rel)
        assert t_quantile(2, q) == pytest.approx((2 * q - 1) * math.sqrt(2 / (4 * q * (1 - q))),
                                                 rel=rel)
    assert t_quantile(7, 0.5) == 0.0


def test_t_quantile_rejects_bad_arguments():
    for dof, q in ((0, 0.9), (5, 0.0), (5, 1.0), (5, float("nan"))):
        with pytest.raises(ValueError):
            t_quantile(dof, q)


def test_t_quantile_does_not_import_scipy():
    code = ("import sys; from afmfit.fitting.student_t import t_quantile; t_quantile(398, 0.975); "
            "sys.exit('scipy' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
