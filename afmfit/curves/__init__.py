"""Force curves: loading (vendor files, CSV/TSV), preprocessing and contact-point estimation.

* :mod:`afmfit.curves.curve`: :class:`Curve`, :class:`Segment`.
* :mod:`afmfit.curves.io`: :func:`load_curves` (vendor files through afmformats, lazily).
* :mod:`afmfit.curves.plaintext`: plain CSV/TSV reader; its docstring documents the layouts.
* :mod:`afmfit.curves.preprocess`: tip position, sign conventions, baseline, indentation.
* :mod:`afmfit.curves.onset`: contact point (``min-force``, ``baseline``, ``rov``).
* :mod:`afmfit.curves.units`: unit parsing.
"""

from afmfit.curves.curve import Curve, Segment
from afmfit.curves.io import load_curves
from afmfit.curves.onset import METHODS, NoContactError, Onset, baseline_noise, contact_point
from afmfit.curves.preprocess import Prepared, indentation, prepare

__all__ = [
    "METHODS",
    "Curve",
    "NoContactError",
    "Onset",
    "Prepared",
    "Segment",
    "baseline_noise",
    "contact_point",
    "indentation",
    "load_curves",
    "prepare",
]
