"""Vendor-file readers as format recipes: the fast JPK reader and the afmformats fall-back.

The functions here are the ``load`` and ``sniff`` of the built-in recipes registered in
:mod:`afmfit.curves.formats`. afmformats is imported on first use (it pulls in h5py).
Calibration given by the user (``request.overrides``) replaces the file's; a force the file
computed with its own calibration is rescaled: ``F_new = F_file · (k_new / k_file) ·
(s_new / s_file)``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from afmfit.curves.curve import (
    NOT_APPLIED,
    OVERRIDE_OPTIONS,
    READER_NOTES,
    SENSITIVITY,
    SPRING_CONSTANT,
    Curve,
    Segment,
    check_calibration,
    set_overrides,
)
from afmfit.errors import InputError

_OPTION = OVERRIDE_OPTIONS

JPK_SUFFIXES = (".jpk-force", ".jpk-force-map", ".jpk-qi-data", ".jpk-qi-series")
AFMFORMATS_SUFFIXES = JPK_SUFFIXES + (".ibw", ".zip", ".tab", ".h5", ".csv", ".txt")


def sniff_afmformats(request) -> bool:
    """Whether afmformats reads the file: always, except for plain-table ``.csv``/``.txt``.

    A ``.csv`` is AFM Workshop's when its first line names a ``Force-Distance Curve``; a
    ``.txt`` is Optics11 Chiaro's (``Device: Chiaro`` in the head) or NT-MDT Nova's (a first
    line of three numbers with decimal commas, no header).
    """
    suffix = request.path.suffix.lower()
    if suffix not in (".csv", ".txt"):
        return True
    head = request.head()
    first = next((s for ln in head.splitlines() if (s := ln.strip())), None)
    if first is None:
        return False
    if suffix == ".csv":
        return "Force-Distance Curve" in first
    if "Device:\tChiaro" in head:
        return True
    fields = first.replace(",", ".").split()
    try:
        [float(f) for f in fields]
    except ValueError:
        return False
    return len(fields) == 3


def load_plaintext(request) -> list[Curve]:
    """The plain CSV/TSV recipe's loader (:func:`afmfit.curves.plaintext.read_table`)."""
    from afmfit.curves.plaintext import read_table

    return [read_table(request.path, units=request.units, data=request.data_if_read)]


def load_jpk_fast(request) -> list[Curve] | None:
    """The fast JPK reader's loader: its force-distance curves, or None (afmformats reads it)."""
    from afmfit.curves.jpk import jpk_datasets

    path = request.path
    fast = jpk_datasets(path)
    if fast is None:
        return None
    n = len(fast)
    return [_curve_from_afm(path, i, d, request.overrides, set(), n) for i, d in enumerate(fast)]


def stream_jpk_fast(request, start: int = 0, stop: int | None = None):
    """The fast JPK reader's stream: (curves in the file, an iterator of the Curves
    start..stop-1, read one at a time), or None (the file goes to :func:`load_jpk_fast`'s
    path). Where the fast reader stops understanding the file part-way, the rest of the
    range is what afmformats reads (:func:`load_afmformats`, its errors included)."""
    from afmfit.curves.jpk import JPKDataset, JPKNotUnderstood, jpk_stream

    path = request.path
    got = jpk_stream(path, start, stop)
    if got is None:
        return None
    n, it = got
    first = max(int(start), 0)
    last = n if stop is None else min(int(stop), n)

    def curves():
        i = first
        try:
            for c in it:
                yield _curve_from_afm(path, i, JPKDataset(c), request.overrides, set(), n)
                i += 1
        except JPKNotUnderstood:
            yield from load_afmformats(request)[i:last]

    return n, curves()


_AFM_TO_KEY = {"spring constant": SPRING_CONSTANT, "sensitivity": SENSITIVITY}


def suffix_is_ntmdt(path: Path) -> bool:
    return path.suffix.lower() == ".txt"


#: loggers of afmformats and of the libraries it reads with, silenced during a read: they log
#: tracebacks and raw bytes (igor2 logs a truncated wave's whole buffer); we raise one line
_READER_LOGGERS = ("afmformats", "igor2")
#: the longest reader message quoted in an error line
_MESSAGE_MAX = 160


def _afmformats_call(path: Path, meta_override: dict | None = None):
    """afmformats' datasets of `path` and the texts of the warnings it gave on the way (they
    go to the rows, not to stderr as a Python warning with a site-packages path)."""
    import warnings

    import afmformats  # lazy: pulls in h5py

    loggers = [logging.getLogger(name) for name in _READER_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            datasets = afmformats.load_data(path, meta_override=meta_override or {})
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)
    # afmformats' own (a numpy RuntimeWarning on the way is not a reader's word)
    said = list(dict.fromkeys(f"afmformats: {w.message}" for w in caught
                              if not issubclass(w.category, DeprecationWarning)
                              and "afmformats" in str(w.filename)))
    return datasets, said


def _reader_failure(path: Path, exc: BaseException) -> str:
    """One line on why afmformats could not read `path`: what its message means for a user
    (a truncated or corrupt file, mostly), never a byte dump or a bare class name."""
    import zipfile

    suffix = path.suffix.lower()
    if suffix in JPK_SUFFIXES + (".zip",) and not zipfile.is_zipfile(path):
        return (f"{path}: not a valid '{path.suffix}' file: it is not a complete zip archive "
                "(truncated or corrupt; copy or export it again)")
    msg = " ".join(str(exc).split())
    if "Could not determine file format recipe" in msg:
        return (f"{path}: afmformats recognises no '{path.suffix}' force-curve format in it: "
                "the file is truncated, corrupt, or another program's export")
    if "b'" in msg or 'b"' in msg:  # raw bytes quoted: the message says nothing readable
        msg = ""
    if len(msg) > _MESSAGE_MAX:
        msg = msg[:_MESSAGE_MAX].rstrip() + " ..."
    said = f" ({msg})" if msg else ""  # never a bare exception name
    return (f"{path}: cannot read it as a '{path.suffix}' force curve{said}; the file may "
            "be truncated or corrupt")


#: afmformats' modality -> what the message calls it (afmfit fits force-distance only)
MODALITY_NAMES = {
    "creep-compliance": "a creep-compliance curve (approach, constant-force pause, retract)",
    "stress-relaxation": "a stress-relaxation curve (approach, constant-height pause, retract)",
    "calibration": (
        "a calibration curve (a JPK calibration save: deflection in volts, no sensitivity or "
        "force conversion defined)"
    ),
}


def _jpk_is_calibration(path: Path) -> bool:
    """True for a JPK file whose deflection has no distance conversion (JPK calibration save).

    afmformats calls such a file force-distance; the undefined sensitivity marks the curve
    recorded to calibrate the cantilever (e.g. on glass), not a measurement of a sample.
    """
    try:
        from afmformats.formats.fmt_jpk.jpk_reader import JPKReader

        prop = JPKReader(path)._get_index_segment_properties(0, 0)
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException:  # noqa: BLE001 - private afmformats API: no answer, no verdict
        return False
    key = "channel.vDeflection.conversion-set.conversion.distance.defined"
    return str(prop.get(key, "true")).strip().lower() == "false"


def file_modality(path: Path) -> str | None:
    """The acquisition modality of a vendor file, as afmformats detects it (or None).

    ``"force-distance"``, ``"creep-compliance"``, ``"stress-relaxation"`` (from the recipe's
    ``modalities`` and, for JPK, the number and pause type of the segments), or
    ``"calibration"`` for a JPK calibration save (:func:`_jpk_is_calibration`).
    """
    import afmformats.formats as af_formats  # lazy: pulls in h5py

    logger = logging.getLogger("afmformats")
    level = logger.level
    logger.setLevel(logging.CRITICAL + 1)
    try:
        recipe = af_formats.get_recipe(path)
        modality = recipe.get_modality(path)
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException:  # noqa: BLE001 - the loader then reports what is wrong
        return None
    finally:
        logger.setLevel(level)
    if modality == "force-distance" and recipe.suffix.startswith(".jpk"):
        if _jpk_is_calibration(path):
            return "calibration"
    return modality


def _check_modality(path: Path, modality: str | None) -> None:
    if modality is None or modality == "force-distance":
        return
    what = MODALITY_NAMES.get(modality, f"a '{modality}' curve")
    raise InputError(
        f"{path}: the file holds {what}, not a force-distance curve; afmfit fits "
        "force-distance curves only: give an approach/retract force-distance file"
    )


def load_afmformats(request) -> list[Curve]:
    """The afmformats recipe's loader: every force-distance curve afmformats reads.

    Raises
    ------
    InputError
        afmformats missing, a non-force-distance modality, calibration the file lacks and the
        options do not give, or any afmformats error (one line).
    """
    path, overrides = request.path, request.overrides
    try:
        from afmformats import errors as af_errors
    except ImportError:
        raise InputError(
            f"{path}: reading '{path.suffix}' files needs the afmformats package: "
            "pip install afmformats"
        ) from None
    _check_modality(path, file_modality(path))
    passed: set[str] = set()
    try:
        try:
            datasets, said = _afmformats_call(path)
        except af_errors.MissingMetaDataError as exc:
            missing = list(getattr(exc, "meta_keys", []) or [])
            lacking = [m for m in missing if _AFM_TO_KEY.get(m) not in overrides]
            if lacking:
                names = " and ".join(f"the {m}" for m in lacking)
                opts = " and ".join(
                    " ".join(_OPTION[_AFM_TO_KEY[m]]) for m in lacking if m in _AFM_TO_KEY
                )
                note = ""
                if suffix_is_ntmdt(path):
                    note = " (NT-MDT exports deflection in nA, so --invols is in m/A here)"
                raise InputError(
                    f"{path}: the file does not record {names}: pass {opts or 'them'}{note}"
                ) from None
            mo = {m: overrides[_AFM_TO_KEY[m]] for m in missing}
            passed = set(mo)
            datasets, said = _afmformats_call(path, mo)
    except InputError:
        raise
    except (KeyboardInterrupt, SystemExit):
        raise
    except BaseException as exc:  # afmformats errors derive from BaseException
        raise InputError(_reader_failure(path, exc)) from None
    if not datasets:
        raise InputError(f"{path}: the file holds no force-distance curves")
    for d in datasets:  # the datasets' own word, for recipes that detect per curve
        _check_modality(path, d.metadata.get("imaging mode"))
    n = len(datasets)
    curves = [_curve_from_afm(path, i, d, overrides, passed, n) for i, d in enumerate(datasets)]
    for c in curves:
        if said:
            c.metadata[READER_NOTES] = said
    return curves


def _calibrated(path: Path, md: dict, overrides: dict, passed: set, force, n_curves: int):
    """(metadata, provenance, force) of a dataset: its metadata kept (plain values), the
    calibration given by the user recorded, and the force rescaled by the ratio of the given
    to the file's spring constant and sensitivity where the file's force was computed with
    them (`passed`: the values afmformats was given, already in its force)."""
    metadata: dict[str, Any] = {
        key: value
        for key, value in md.items()
        if key != "path" and isinstance(value, (str, int, float, bool))
    }
    metadata["curves in file"] = n_curves
    provenance: dict[str, str] = {}
    if SENSITIVITY in overrides and not suffix_is_ntmdt(path):  # m/V (NT-MDT's is m/A)
        check_calibration(SENSITIVITY, overrides[SENSITIVITY], str(path), "option --invols")
    scale = 1.0
    for af_key, key in _AFM_TO_KEY.items():
        file_value = md.get(af_key)
        if key in overrides:
            if af_key not in passed and file_value:
                scale *= overrides[key] / float(file_value)
            elif af_key not in passed and key == SENSITIVITY:
                # neither in the file nor asked for by afmformats: this force is not a
                # deflection voltage times it (Optics11 Chiaro's is measured optically)
                metadata[NOT_APPLIED] = [SENSITIVITY]
        elif file_value:
            metadata[key] = float(file_value)
            provenance[key] = "file"
    set_overrides(metadata, provenance, overrides)
    if scale != 1.0:
        force = force * scale
        metadata["force rescaled by"] = scale
    return metadata, provenance, force


def _curve_from_afm(
    path: Path, index: int, data, overrides: dict, passed: set, n_curves: int
) -> Curve:
    md = dict(data.metadata)
    columns = list(data.columns)
    force = np.asarray(data["force"], dtype=float) if "force" in columns else None
    if "height (measured)" in columns:
        height = np.asarray(data["height (measured)"], dtype=float)
    elif "height (piezo)" in columns:
        height = np.asarray(data["height (piezo)"], dtype=float)
    else:
        height = None
    tip = np.asarray(data["tip position"], dtype=float) if "tip position" in columns else None
    time = np.asarray(data["time"], dtype=float) if "time" in columns else None
    seg = np.asarray(data["segment"]) if "segment" in columns else None
    if force is None or (height is None and tip is None):
        raise InputError(
            f"{path}, curve {index}: afmformats gives columns {columns}; need force and height"
        )
    declared = md.get("point count")
    if isinstance(declared, int) and 0 < force.size < declared:
        raise InputError(
            f"{path}, curve {index}: {force.size} of the {declared} points its header "
            "declares: the file is truncated (copy or export it again)")

    metadata, provenance, force = _calibrated(path, md, overrides, passed, force, n_curves)
    pos = height if height is not None else tip
    n = force.size
    if seg is None:
        seg = np.zeros(n, dtype=int)
    app_idx = np.flatnonzero(seg == 0)
    ret_idx = np.flatnonzero(seg == 1)
    if ret_idx.size == 0 and app_idx.size > 2:
        # one sweep in one segment (e.g. Asylum .ibw): split at the turning point
        turn = int(app_idx[np.argmin(pos[app_idx])])
        if 0 < turn < app_idx[-1]:
            ret_idx = app_idx[app_idx > turn]
            app_idx = app_idx[app_idx <= turn]
            metadata["segmentation"] = "turning point"
    if app_idx.size < 2:
        raise InputError(f"{path}, curve {index}: fewer than 2 approach points")

    def build(idx: np.ndarray, name: str) -> Segment:
        return Segment(
            name=name,
            height_m=None if height is None else height[idx],
            tip_position_m=None if tip is None else tip[idx],
            force_N=force[idx],
            time_s=None if time is None else time[idx],
        )

    return Curve(
        source=path,
        index=index,
        approach=build(app_idx, "approach"),
        retract=build(ret_idx, "retract") if ret_idx.size else None,
        metadata=metadata,
        provenance=provenance,
        format=str(md.get("format", "afmformats")),
    )
