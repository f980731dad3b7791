"""Plain CSV/TSV force curves: accepted layouts, header units and ``# key: value`` metadata.

The layouts, column names and units, and metadata keys are documented for users in
``docs/file-formats.md`` (error messages point there); :data:`COLUMN_ALIASES` and
:data:`METADATA_KEYS` are what the reader accepts, and a test keeps the two in step.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from afmfit.curves import units as _units
from afmfit.curves.curve import (
    POISSON_RATIO,
    SENSITIVITY,
    SPRING_CONSTANT,
    TIP_RADIUS,
    Curve,
    Segment,
)
from afmfit.errors import InputError

#: canonical column -> aliases (normalised: lower case, single spaces)
COLUMN_ALIASES: dict[str, tuple[str, ...]] = {
    "indentation": ("indentation", "delta", "indentation depth"),
    "height": (
        "height",
        "z",
        "piezo height",
        "height measured",
        "height piezo",
        "z sensor",
        "z sense",
    ),
    "tip position": ("tip position", "tip", "vertical tip position"),
    "force": ("force", "f"),
    "deflection": ("deflection", "defl", "vertical deflection"),
    "segment": ("segment",),
    "time": ("time", "t"),
}
_COLUMN_BY_ALIAS = {a: c for c, aliases in COLUMN_ALIASES.items() for a in aliases}

#: canonical metadata key -> (Curve.metadata key, dimension, aliases)
METADATA_KEYS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "spring constant": (
        SPRING_CONSTANT,
        "stiffness",
        ("spring constant", "k", "cantilever spring constant", "force constant"),
    ),
    "sensitivity": (
        SENSITIVITY,
        "sensitivity",
        (
            "sensitivity",
            "invols",
            "deflection sensitivity",
            "inverse optical lever sensitivity",
        ),
    ),
    "tip radius": (
        TIP_RADIUS,
        "length",
        ("tip radius", "radius", "probe radius", "sphere radius"),
    ),
    "poisson ratio": (POISSON_RATIO, "dimensionless", ("poisson ratio", "poisson's ratio", "nu")),
}
_META_BY_ALIAS = {a: c for c, (_, _, aliases) in METADATA_KEYS.items() for a in aliases}

_DIMENSIONS = {
    "indentation": ("length",),
    "height": ("length",),
    "tip position": ("length",),
    "force": ("force",),
    "deflection": ("length", "voltage"),
    "time": ("time",),
}

_SEGMENT_TOKENS = {
    "approach": "approach",
    "extend": "approach",
    "app": "approach",
    "0": "approach",
    "0.0": "approach",
    "false": "approach",
    "retract": "retract",
    "ret": "retract",
    "1": "retract",
    "1.0": "retract",
    "true": "retract",
}

_HEADER_FIELD = re.compile(r"^(?P<name>.*?)\s*(?:[\(\[](?P<unit>[^\(\)\[\]]*)[\)\]])?\s*$")

#: largest plausible magnitude (SI) per dimension; larger values mean a wrong unit
_LIMITS = {"length": 1.0, "force": 1.0, "voltage": 1e3, "time": 1e9}

_DELIMITERS = ("\t", ";", ",")
_DELIMITER_NAMES = {"\t": "tab", ";": "semicolon", ",": "comma"}


def normalise_name(name: str) -> str:
    """Lower case, '_' and '-' as spaces, single spaces."""
    return " ".join(name.replace("_", " ").replace("-", " ").lower().split())


def _parse_units_option(units) -> dict[str, str]:
    """{canonical column: unit} from a mapping or a 'force=nN,height=nm' string."""
    if units is None:
        return {}
    if isinstance(units, str):
        pairs = {}
        for item in units.split(","):
            if not item.strip():
                continue
            if "=" not in item:
                raise InputError(
                    f"--units: '{item.strip()}' is not 'column=unit'; "
                    "write e.g. --units force=nN,height=nm"
                )
            col, unit = item.split("=", 1)
            pairs[col] = unit
        units = pairs
    out = {}
    for col, unit in dict(units).items():
        canon = _COLUMN_BY_ALIAS.get(normalise_name(str(col)))
        if canon is None or canon == "segment":
            raise InputError(
                f"--units: unknown column '{col}'; columns with units are "
                + ", ".join(c for c in COLUMN_ALIASES if c != "segment")
            )
        out[canon] = str(unit).strip()
    return out


def _choose_delimiter(header: str, path: Path, lineno: int) -> str:
    counts = {d: header.count(d) for d in _DELIMITERS}
    best = max(_DELIMITERS, key=lambda d: counts[d])
    if counts[best] == 0:
        raise InputError(
            f"{path}, line {lineno}: the column header '{_short(header)}' has one column; "
            "separate the columns (e.g. 'height (m), force (N)') with commas, tabs or semicolons"
        )
    return best


def _short(text: str, n: int = 60) -> str:
    text = text.strip().replace("\t", " ")
    text = "".join(ch if ch.isprintable() else "?" for ch in text)
    return text if len(text) <= n else text[: n - 3] + "..."


def _parse_metadata_line(content: str, path: Path, lineno: int, meta: dict, prov: dict) -> None:
    if ":" not in content:
        return  # a comment
    key, value = content.split(":", 1)
    key_n = normalise_name(key)
    if not key_n:
        return
    canon = _META_BY_ALIAS.get(key_n)
    if canon is None:
        meta.setdefault(key_n, value.strip())
        return
    meta_key, dimension, _ = METADATA_KEYS[canon]
    try:
        number = _units.parse_quantity(value, dimension)
    except ValueError as exc:
        example = f"# {canon}: 0.1 {_units.SI_UNIT[dimension]}".rstrip()
        raise InputError(
            f"{path}, line {lineno}: cannot read the {canon} '{_short(value)}': {exc}; "
            f"write e.g. '{example}'"
        ) from None
    if not math.isfinite(number) or number <= 0 and dimension != "dimensionless":
        raise InputError(
            f"{path}, line {lineno}: the {canon} must be a positive finite number, "
            f"got '{_short(value)}'"
        )
    if meta_key in meta:
        raise InputError(
            f"{path}, line {lineno}: the {canon} is given twice (also {prov[meta_key]}); "
            "keep one of the lines"
        )
    meta[meta_key] = number
    prov[meta_key] = f"{path.name} line {lineno}"


def _suffix_unit(raw: str) -> tuple[str | None, str | None]:
    """(canonical column, unit) of a name with its unit after an underscore, as scripts
    write them (``height_m``, ``tip_position_nm``, ``force_pN``, ``deflection_V``); (None,
    None) when the last part is not a unit or the rest not a column."""
    name, sep, unit = raw.rpartition("_")
    if not sep or _units.dimension_of(unit) is None:
        return None, None
    canon = _COLUMN_BY_ALIAS.get(normalise_name(name))
    return (canon, unit) if canon is not None else (None, None)


def _parse_header(fields: list[str], path: Path, lineno: int, unit_opt: dict[str, str]):
    """[(canonical or None, unit factor, dimension)] per field."""
    columns = []
    seen: dict[str, int] = {}
    for j, raw in enumerate(fields, start=1):
        m = _HEADER_FIELD.match(raw.strip())
        name = normalise_name(m.group("name")) if m else normalise_name(raw)
        unit = (m.group("unit") if m and m.group("unit") is not None else None) if m else None
        canon = _COLUMN_BY_ALIAS.get(name)
        if canon is None and unit is None:
            canon, unit = _suffix_unit(raw.strip())
        if canon is None:
            columns.append((None, 1.0, None))
            continue
        if canon in seen:
            raise InputError(
                f"{path}, line {lineno}: columns {seen[canon]} and {j} are both '{canon}'; "
                "keep one of them"
            )
        seen[canon] = j
        if canon == "segment":
            columns.append((canon, 1.0, None))
            continue
        if canon in unit_opt:
            unit = unit_opt[canon]
        if unit is None or not unit.strip():
            dims = " or ".join(_DIMENSIONS[canon])
            raise InputError(
                f"{path}, line {lineno}, column {j}: '{_short(raw)}' has no unit; write it "
                f"as '{canon} (unit)' with a {dims} unit, or pass --units {canon.replace(' ', '_')}"
                f"=UNIT"
            )
        dim = _units.dimension_of(unit)
        if dim not in _DIMENSIONS[canon]:
            accepted = "; ".join(f"{d}: {_units.accepted(d)}" for d in _DIMENSIONS[canon])
            raise InputError(
                f"{path}, line {lineno}, column {j}: unit '{_short(unit)}' of '{canon}' is not "
                f"accepted ({accepted})"
            )
        columns.append((canon, _units.factor(unit, dim), dim))
    return columns


def _layout(present: dict[str, str | None], path: Path, header_line: int) -> tuple[str, str]:
    if "indentation" in present:
        position = "indentation"
    elif "tip position" in present:
        position = "tip position"
    elif "height" in present:
        position = "height"
    else:
        position = None
    if "force" in present:
        load = "force"
    elif "deflection" in present:
        load = "deflection"
    else:
        load = None
    if position is None or load is None:
        found = ", ".join(present) or "none"
        missing = (
            "position column (height, tip position or indentation)"
            if position is None
            else "force or deflection column"
        )
        raise InputError(
            f"{path}, line {header_line}: no {missing} (recognised columns: {found}); "
            "use e.g. 'height (m), force (N)' or 'indentation (m), force (N)' "
            "(layouts: see docs/file-formats.md)"
        )
    return position, load


def _decode(data: bytes, path: Path) -> str:
    """The file's text (UTF-8, optional BOM); InputError if it is not a text table."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(
            f"{path}: not a UTF-8 text file (undecodable byte at offset {exc.start}); "
            "save the table as UTF-8 CSV or TSV"
        ) from None
    if "\x00" in text:
        raise InputError(f"{path}: contains NUL bytes, not a text table; save it as CSV or TSV")
    return text


def _rows_aligned(body: str, delim: str, ncols: int) -> bool:
    """True if every line of `body` has exactly `ncols` `delim`-separated fields.

    Checked on the UTF-8 bytes (a multi-byte character never contains a newline or a
    delimiter byte): of the separators (newlines and delimiters) in order, exactly every
    `ncols`-th one must be a newline.
    """
    b = np.frombuffer(body.encode("utf-8"), dtype=np.uint8)
    is_newline = b == 10
    separators = np.flatnonzero(is_newline | (b == ord(delim)))
    nrows, rest = divmod(separators.size + 1, ncols)
    if rest:
        return False
    ends = is_newline[separators]
    return bool(ends[ncols - 1 :: ncols].all()) and int(np.count_nonzero(ends)) == nrows - 1


def _segment_flags(cells: list[str]) -> np.ndarray | None:
    """True for the retract cells of a segment column; None if a cell is not a segment name."""
    n = len(cells)
    head = cells[0]
    turn = cells.count(head)
    tail = cells[turn] if turn < n else head
    # the usual file: the rows of one text, then the rows of one other text (counted, not hashed)
    two_blocks = cells[:turn].count(head) == turn and cells[turn:].count(tail) == n - turn
    is_retract = {}
    for cell in (head, tail) if two_blocks else set(cells):
        seg = _SEGMENT_TOKENS.get(cell.strip().lower())
        if seg is None:
            return None
        is_retract[cell] = seg == "retract"
    if two_blocks:
        flags = np.empty(n, dtype=bool)
        flags[:turn] = is_retract[head]
        flags[turn:] = is_retract[tail]
        return flags
    return np.fromiter(map(is_retract.__getitem__, cells), dtype=bool, count=n)


def _read_rows_fast(body: str, delim: str, columns: list) -> dict[str, np.ndarray] | None:
    """The data rows of `body` (the text after the header line), column by column.

    Whole columns go through ``float`` at once (the values of :func:`_read_rows_checked`,
    bitwise). Returns None whenever a row is not plainly valid (wrong field count, a cell
    that is not a finite number, an implausible value, an unknown segment): the line-by-line
    reader then decides, and reports the first bad line.
    """
    ncols = len(columns)
    body = body.rstrip("\r\n")
    if "#" in body or not _rows_aligned(body, delim, ncols):
        # blank and '#' lines between the rows are skipped, as line by line
        kept = [ln for ln in body.split("\n") if (s := ln.strip()) and not s.startswith("#")]
        body = "\n".join(kept)
        if not kept or not _rows_aligned(body, delim, ncols):
            return None
    cells = body.replace("\n", delim).split(delim)
    nrows = len(cells) // ncols
    arrays: dict[str, np.ndarray] = {}
    for j, (canon, fac, dim) in enumerate(columns):
        if canon is None:
            continue
        col = cells[j::ncols]
        if canon == "segment":
            segments = _segment_flags(col)
            if segments is None:
                return None
            arrays[canon] = segments
            continue
        try:
            number = np.fromiter(map(float, col), dtype=float, count=nrows)
        except ValueError:
            return None
        if not np.isfinite(number).all():
            return None
        number *= fac
        if (np.abs(number) > _LIMITS[dim]).any():
            return None
        arrays[canon] = number
    return arrays


def _read_rows_checked(
    body: str, path: Path, header_line: int, delim: str, columns: list
) -> dict[str, np.ndarray]:
    """The data rows of `body`, line by line; InputError naming the first bad line."""
    values: list[list] = [[] for _ in columns]
    for lineno, line in enumerate(body.split("\n"), start=header_line + 1):
        line = line.rstrip("\r")
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = line.split(delim)
        if len(fields) != len(columns):
            raise InputError(
                f"{path}, line {lineno}: {len(fields)} fields, but the header (line "
                f"{header_line}) has {len(columns)} {_DELIMITER_NAMES[delim]}-separated columns"
            )
        for j, (canon, fac, _dim) in enumerate(columns):
            if canon is None:
                continue
            cell = fields[j].strip()
            if canon == "segment":
                seg = _SEGMENT_TOKENS.get(cell.lower())
                if seg is None:
                    raise InputError(
                        f"{path}, line {lineno}, column {j + 1}: segment '{_short(cell, 20)}' "
                        "is neither 'approach' nor 'retract' (or 0/1)"
                    )
                values[j].append(seg == "retract")
                continue
            try:
                number = float(cell)
            except ValueError:
                raise InputError(
                    f"{path}, line {lineno}, column {j + 1} ({canon}): '{_short(cell, 20)}' is "
                    "not a number"
                ) from None
            if not np.isfinite(number):
                raise InputError(
                    f"{path}, line {lineno}, column {j + 1} ({canon}): '{_short(cell, 20)}' is "
                    "not a finite number; remove the row"
                )
            number *= fac
            if abs(number) > _LIMITS[_dim]:
                raise InputError(
                    f"{path}, line {lineno}, column {j + 1} ({canon}): {cell} is more than "
                    f"{_LIMITS[_dim]:g} {_units.SI_UNIT[_dim]}, implausible for a force curve; "
                    "check the unit in the header (e.g. '(nm)', '(nN)')"
                )
            values[j].append(number)
    return {
        canon: np.asarray(values[j], dtype=bool if canon == "segment" else float)
        for j, (canon, _fac, _dim) in enumerate(columns)
        if canon is not None
    }


def _read_header(text: str, path: Path, unit_opt: dict[str, str]):
    """'#' lines and the column header, line by line up to the header.

    Returns (meta, prov, columns, header_line, delim, offset of the body, position, load).
    """
    meta: dict = {}
    prov: dict[str, str] = {}
    offset, lineno, size = 0, 0, len(text)
    while offset <= size:
        stop = text.find("\n", offset)
        if stop < 0:
            stop = size
        line = text[offset:stop].rstrip("\r")
        offset = stop + 1
        lineno += 1
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            _parse_metadata_line(stripped[1:], path, lineno, meta, prov)
            continue
        delim = _choose_delimiter(line, path, lineno)
        columns = _parse_header(line.split(delim), path, lineno, unit_opt)
        present = {c: d for c, _, d in columns if c is not None}
        position, load = _layout(present, path, lineno)
        return meta, prov, columns, lineno, delim, offset, position, load
    raise InputError(
        f"{path}: no column header found; the first non-'#' line must name the columns, "
        "e.g. 'height (m), force (N)'"
    )


def _split_segments(arrays: dict, position: str, path: Path):
    """(approach indices, retract indices, how) from a segment column or the turning point."""
    pos = arrays[position]
    n = pos.size
    if "segment" in arrays:
        is_ret = arrays.pop("segment")
        app_idx = np.flatnonzero(~is_ret)
        ret_idx = np.flatnonzero(is_ret)
        if app_idx.size < 2:
            raise InputError(
                f"{path}: the segment column marks {app_idx.size} approach row(s); "
                "at least 2 are needed"
            )
        return app_idx, ret_idx, "segment column"
    turn = int(np.argmax(pos) if position == "indentation" else np.argmin(pos))
    if turn == 0:
        return np.arange(n)[::-1], np.arange(0), "reversed sweep"
    app_idx = np.arange(turn + 1)
    ret_idx = np.arange(turn + 1, n)
    return app_idx, ret_idx, "turning point" if ret_idx.size else "single sweep"


_SEGMENT_FIELD = {"indentation": "indentation_m", "height": "height_m",
                  "tip position": "tip_position_m", "force": "force_N", "time": "time_s"}


def _segment(arrays: dict, dims: dict, idx: np.ndarray, name: str) -> Segment:
    kwargs = {}
    for canon, arr in arrays.items():
        part = arr[idx]
        if canon == "deflection":
            kwargs["deflection_V" if dims[canon] == "voltage" else "deflection_m"] = part
        elif canon in _SEGMENT_FIELD:
            kwargs[_SEGMENT_FIELD[canon]] = part
    return Segment(name=name, **kwargs)


def read_table(path: str | Path, *, units=None, data: bytes | None = None) -> Curve:
    """Read one force curve from a plain CSV/TSV file (layouts in docs/file-formats.md).

    Parameters
    ----------
    path : str or Path
        The file.
    units : mapping or str, optional
        Units of columns whose header names none (``--units``), e.g. ``"force=nN"``.
    data : bytes, optional
        The file's bytes if already read.

    Returns
    -------
    Curve
        With SI arrays; calibration from ``# key: value`` lines (overrides are applied by
        :func:`afmfit.curves.io.load_curves`).

    Raises
    ------
    InputError
        Unreadable file, no header, unknown units, too few rows, a constant position column,
        or a malformed row (the message names the line).
    """
    if not isinstance(path, Path):
        path = Path(path)
    unit_opt = _parse_units_option(units)
    if data is None:
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise InputError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
    text = _decode(data, path)
    meta, prov, columns, header_line, delim, offset, position, load = _read_header(
        text, path, unit_opt)
    body = text[offset:]
    arrays = _read_rows_fast(body, delim, columns)
    if arrays is None:
        arrays = _read_rows_checked(body, path, header_line, delim, columns)
    dims: dict[str, str | None] = {c: d for c, _, d in columns if c is not None}
    n = arrays[position].size
    if n < 2:
        raise InputError(
            f"{path}: {n} data row(s) after the header (line {header_line}); a force curve needs "
            "at least 2"
        )
    if np.ptp(arrays[position]) == 0:
        raise InputError(f"{path}: the {position} column is constant; not a force curve")
    app_idx, ret_idx, how = _split_segments(arrays, position, path)
    meta.update(
        {
            "format": "table",
            "layout": f"{position}, {load}" + (" (V)" if dims.get(load) == "voltage" else ""),
            "delimiter": _DELIMITER_NAMES[delim],
            "segmentation": how,
            "curves in file": 1,
        }
    )
    return Curve(
        source=path,
        index=0,
        approach=_segment(arrays, dims, app_idx, "approach"),
        retract=_segment(arrays, dims, ret_idx, "retract") if ret_idx.size else None,
        metadata=meta,
        provenance=prov,
        format="table",
    )
