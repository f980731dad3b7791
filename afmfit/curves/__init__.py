"""Force curves: loading (format registry), preprocessing and contact-point estimation.

* :mod:`afmfit.curves.curve`: :class:`Curve`, :class:`Segment` (the in-memory curve).
* :mod:`afmfit.curves.io`: :func:`load_curves` (through the format registry).
* :mod:`afmfit.curves.formats`: :class:`Recipe`, :func:`register_format` (file formats).
* :mod:`afmfit.curves.vendor`: the fast JPK and afmformats recipes.
* :mod:`afmfit.curves.jpk`, :mod:`afmfit.curves.jpk_header`: the fast JPK reader.
* :mod:`afmfit.curves.plaintext`: plain CSV/TSV reader (layouts: docs/file-formats.md).
* :mod:`afmfit.curves.preprocess`: tip position, sign conventions, baseline, indentation.
* :mod:`afmfit.curves.onset`: contact point methods and their registry (:func:`register_onset`).
* :mod:`afmfit.curves.units`: unit parsing.
"""

from afmfit.curves.curve import Curve, Segment
from afmfit.curves.formats import Recipe, register_format
from afmfit.curves.io import iter_curves, load_curves
from afmfit.curves.onset import (
    METHODS,
    ONSET_CHOICES,
    NoContactError,
    Onset,
    baseline_noise,
    contact_point,
    register_onset,
)
from afmfit.curves.preprocess import Prepared, indentation, prepare

__all__ = [
    "METHODS",
    "Curve",
    "NoContactError",
    "Onset",
    "ONSET_CHOICES",
    "Prepared",
    "Recipe",
    "Segment",
    "baseline_noise",
    "contact_point",
    "indentation",
    "iter_curves",
    "load_curves",
    "prepare",
    "register_format",
    "register_onset",
]
