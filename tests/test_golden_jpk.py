"""Golden value from published software: the spot3 JPK curve fitted with Hertz's paraboloid.

nanite's own test (tests/test_model_hertz_parabol.py, nanite 4.x) takes from JPK's Data
Processing software, for tests/data/fmt-jpk-fd_spot3-0192.jpk-force with "Vertical Tip
Position", the baseline subtracted, a parabolic indenter of R = 40 nm, ν = 0.5: E = 233.1 kPa,
contact point 18.03 µm; nanite reproduces them to 4e-4 and 4e-5 with JPK's own preprocessing
(the force offset only, the approach cropped to 3 × its contact part).

afmfit's preprocessing is its own, so its Hertz E is not expected to the last digit:
- its baseline subtracts a tilt when the tilt is significant against the noise (here it is),
  where JPK subtracts an offset;
- it fits the whole approach with the pre-contact part as zero force, where JPK fits the crop;
- the curve is adhesive and not exactly Hertzian (afmfit rates it "poor": reduced χ² ≈ 17),
  so the window changes E.
Measured: 233.9 kPa, +0.35 %. The tolerance is 1 % for those reasons. The contact point is
compared to JPK's last printed digit (18.03 µm ± 5 nm), where preprocessing matters little.
"""

from __future__ import annotations

from pathlib import Path

import afmfit

SPOT3 = Path(__file__).resolve().parent / "data" / "fmt-jpk-fd_spot3-0192.jpk-force"
E_JPK, CP_JPK = 233.1e3, 18.03e-6


def test_hertz_E_and_contact_point_match_jpk_data_processing():
    row = afmfit.fit(SPOT3, r=40e-9, t=0.0, nu=0.5, sensitivity=False)[0]
    print(f"\nHertz E {row.hertz_E_Pa:.6g} Pa (JPK {E_JPK:g}: {row.hertz_E_Pa / E_JPK - 1:+.2%}), "
          f"contact point {row['contact_point_m']:.7g} m (JPK {CP_JPK:g})")
    assert abs(row.hertz_E_Pa / E_JPK - 1) < 0.01
    assert abs(row["contact_point_m"] - CP_JPK) < 0.005e-6
