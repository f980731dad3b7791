"""What the report draws, computed: the force table, reloaded curves, model curves.

No matplotlib here. :func:`curve_data` gathers everything a curve page's panels draw (the
prepared approach/retract reloaded from the row's source, indentation, the model curves over
the drawn depth range) into one :class:`CurveData`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from afmfit import reference
from afmfit.errors import AfmfitError
from afmfit.forcetable import TIP
from afmfit.reporting.rows import contact_of, fin, num, row_curve_index, row_file, setting


def table_for(rows: Sequence[Mapping], table) -> tuple[Any, str | None]:
    """(ForceTable or None, note). `table`: a ForceTable, a path, or None (the rows' table,
    else the default)."""
    from afmfit.forcetable import ForceTable, load_table

    if isinstance(table, ForceTable):
        return table, None
    cands = []
    if table is not None:
        cands.append(str(table))
    for r in rows:
        p = r.get("table_path")
        if isinstance(p, str) and p and p not in cands:
            cands.append(p)
    cands.append(None)
    notes = []
    for c in cands:
        try:
            return load_table(c), None
        except AfmfitError as exc:
            notes.append(str(exc))
    return None, notes[0] if notes else "no force table"


@dataclass
class Reloaded:
    """The prepared approach/retract of a row's curve, or None with a note saying why."""

    approach: Any = None
    retract: Any = None
    note: str | None = None


def _source(row: Mapping, src: str, base_dir: Path | None) -> Path:
    """The row's file: its ``source_path`` (absolute) or ``file`` (as given), also looked
    for in `base_dir`."""
    cands = [Path(str(v)) for v in (row.get("source_path"), src) if v]
    if base_dir is not None:
        cands += [base_dir / c for c in cands if not c.is_absolute()]
        cands += [base_dir / c.name for c in cands]
    return next((c for c in cands if c.is_file()), Path(src))


def _load_options(row: Mapping) -> dict:
    """The ``--k``, ``--invols`` and ``--units`` the row's curve was read with."""
    return {k: setting(row, k) for k in ("k", "invols", "units") if setting(row, k) is not None}


def _load(row: Mapping, base_dir: Path | None):
    """(curves of the row's file, None) or (None, why not)."""
    from afmfit.curves import load_curves

    src = row_file(row)
    if not src:
        return None, "the row names no source file"
    p = _source(row, src, base_dir)
    if not p.exists():
        return None, f"source {src} not found"
    try:
        return load_curves(p, **_load_options(row)), None
    except AfmfitError as exc:
        return None, f"cannot reload {src}: {exc}"


def reload(row: Mapping, base_dir: Path | None) -> Reloaded:
    """The row's curve read again from its source (``load_curves`` + ``prepare`` with the
    row's settings: ``k``, ``invols``, ``units``, ``segment``); relative paths are also
    looked for in `base_dir`."""
    from afmfit.curves import prepare

    curves, note = _load(row, base_dir)
    if curves is None:
        return Reloaded(note=note)
    src = row_file(row)
    segment = str(setting(row, "segment", "approach"))
    try:
        i = row_curve_index(row)
        if not 0 <= i < len(curves):
            return Reloaded(note=f"{src} has {len(curves)} curves; no curve {i}")
        c = curves[i]
        app = prepare(c, segment)
        ret = None
        if segment == "approach" and c.retract is not None and len(c.retract) > 0:
            ret = prepare(c, "retract")
        return Reloaded(app, ret)
    except AfmfitError as exc:
        return Reloaded(note=f"cannot reload {src}: {exc}")


def map_positions(rows: Sequence[Mapping], base_dir: Path | None) -> list:
    """Each row's (x, y) grid index on its force map, None off a map.

    A file that two or more rows name is read once; a curve's position is its
    ``grid index x``/``grid index y`` metadata (JPK force maps and QI data). A file that
    cannot be read gives None (its rows' curve pages say why).
    """
    by_file: dict[str, list[int]] = {}
    for i, r in enumerate(rows):
        if row_file(r) and r.get("curve") is not None:
            by_file.setdefault(row_file(r), []).append(i)
    out: list = [None] * len(rows)
    for idx in by_file.values():
        if len(idx) < 2:
            continue
        curves, _ = _load(rows[idx[0]], base_dir)
        for i in idx:
            c = row_curve_index(rows[i])
            md = curves[c].metadata if curves is not None and 0 <= c < len(curves) else {}
            x, y = md.get("grid index x"), md.get("grid index y")
            if fin(x) and fin(y):
                out[i] = (float(x), float(y))
    return out


#: the row's ``model`` values drawn with the force table, else Sneddon (t = 0)
_TABLE_OR_SNEDDON = ("", "table", "sneddon", "sneddon (t = 0)", "table (t = 0)")


def _registered_force(name: str, row: Mapping, r, E, t, nu):
    """(F(δ), name) of the registered force model `name` at the row's parameters; (None,
    "") when it is not registered here or cannot be evaluated with r, E, t, ν."""
    from afmfit.fitting.modelchoice import force_model

    try:
        m, kw = force_model(name, contact_of(row))

        def f(d):
            return m.force(np.asarray(d, dtype=float), r=r, E=E, t=t, nu=nu, **kw)

        f(np.array([1e-3 * r]))
        return f, name
    except (AfmfitError, TypeError, ValueError):
        return None, ""


def model_force(row: Mapping, table):
    """(F(δ), name) of the fitted model: the row's ``model`` when it is a registered force
    model other than Sneddon, else the table when it can evaluate the row's parameters,
    else Sneddon when t = 0; (None, "") when there is none."""
    r, E = num(row.get("r_m")), num(row.get("E_Pa"))
    nu = num(row.get("nu")) if fin(row.get("nu")) else 0.5
    t = num(row.get("t_N_per_m")) if fin(row.get("t_N_per_m")) else 0.0
    if not (r > 0 and E > 0):
        return None, ""
    name = str(row.get("model") or "")
    if name not in _TABLE_OR_SNEDDON:
        return _registered_force(name, row, r, E, t, nu)
    if table is not None:
        def f(d):
            return table.force(np.asarray(d, dtype=float), r, E, t, nu, contact_of(row))
        # at t = 0 a Sneddon row's model is Sneddon (the table equals it there, to 4e-10)
        name = ("table model" if t else "Sneddon (t = 0)" if name.startswith("sneddon")
                else "table model (t = 0)")
        try:
            f(np.array([1e-3 * r]))
            return f, name
        except AfmfitError:
            pass
    if t:
        return None, ""
    Es = reference.reduced_modulus(E, nu)
    return (lambda d: reference.sneddon_force(np.asarray(d, dtype=float), r, Es)), "Sneddon"


def safe(fn, d) -> np.ndarray:
    """fn(d) as floats, NaN where the model cannot be evaluated."""
    try:
        with np.errstate(all="ignore"):
            return np.asarray(fn(d), dtype=float)
    except (AfmfitError, ValueError, FloatingPointError):
        return np.full(np.shape(d), np.nan)


def apparent_E_model(fn, depths, r, nu, n=300) -> np.ndarray:
    """Apparent Hertz E (Pa) of the model curve itself, fitted on [0, depth] (uniform
    samples), at each of `depths` (m)."""
    out = []
    for dep in np.asarray(depths, dtype=float):
        d = np.linspace(dep / n, dep, n)
        F = safe(fn, d)
        g = d ** TIP.exponent
        c = float(np.sum(g * F) / np.sum(g * g))
        out.append(TIP.apparent_modulus(c, nu, r))
    return np.array(out)


def table_b_of_tau(table, nu: float, contact: str):
    """(tau grid, b) of the canonical power law of the table model at each grid τ."""
    taus, bs = [], []
    E = 1.0 - nu * nu  # so that E* = 1, r = 1: t = tau
    for tau in table.tau:
        try:
            pl = reference.canonical_powerlaw(
                lambda d, tau=tau: table.force(d, 1.0, E, float(tau), nu, contact), 1.0)
        except (AfmfitError, ValueError, np.linalg.LinAlgError):
            continue
        taus.append(float(tau))
        bs.append(pl.b)
    return np.array(taus), np.array(bs)


@dataclass
class CurveData:
    """Everything the panels of one curve page draw (SI units).

    ``delta``/``force`` are the reloaded approach as indentation and force (None without
    data); ``dm`` the depths the models are drawn over; ``models`` (label, F(dm), colour,
    line style) of the power law, Hertz and the fitted model ``fn`` named ``model_name``.
    """

    reloaded: Reloaded
    table: Any
    z0: float
    r: float
    nu: float
    a: float
    b: float
    fn: Any
    model_name: str
    delta: np.ndarray | None = None
    force: np.ndarray | None = None
    dmax: float = float("nan")
    dm: np.ndarray = field(default_factory=lambda: np.array([]))
    models: list = field(default_factory=list)

    @property
    def approach(self):
        return self.reloaded.approach

    @property
    def retract(self):
        return self.reloaded.retract

    @property
    def note(self):
        return self.reloaded.note


def _depth_range(row: Mapping, delta, r: float) -> float:
    """Deepest indentation to draw the models to: the data's, else the row's, else r/4."""
    if delta is not None and np.any(delta > 0):
        dmax = float(np.max(delta))
    else:
        dep = (row.get("apparent_E") or {}).get("depth_m") or []
        dep = [x for x in dep if fin(x)]
        dmax = max(dep) if dep else num(row.get("powerlaw_delta_max_m"))
    if not (dmax > 0) and r > 0:
        dmax = 0.25 * r
    return dmax


def _model_curves(cd: CurveData, hz: float) -> list:
    dm, out = cd.dm, []
    if dm.size and math.isfinite(cd.a) and math.isfinite(cd.b):
        out.append(("power law a·δ^b", cd.a * dm ** cd.b, "tab:green", "--"))
    if dm.size and math.isfinite(hz) and cd.r > 0:
        out.append(("Hertz (t=0)", reference.hertz_force(
            dm, cd.r, reference.reduced_modulus(hz, cd.nu)), "tab:orange", ":"))
    if dm.size and cd.fn is not None:
        out.append((cd.model_name, safe(cd.fn, dm), "tab:red", "-"))
    return out


def curve_data(row: Mapping, table, base_dir: Path | None) -> CurveData:
    """The :class:`CurveData` of a fitted row: its curve reloaded, its models evaluated."""
    fn, model_name = model_force(row, table)
    cd = CurveData(reload(row, base_dir), table, z0=num(row.get("contact_point_m")),
                   r=num(row.get("r_m")),
                   nu=num(row.get("nu")) if fin(row.get("nu")) else 0.5,
                   a=num(row.get("a")), b=num(row.get("b")), fn=fn, model_name=model_name)
    if cd.approach is not None and math.isfinite(cd.z0):
        cd.delta = cd.z0 - cd.approach.tip_position_m
        cd.force = cd.approach.force_N
    cd.dmax = _depth_range(row, cd.delta, cd.r)
    cd.dm = np.linspace(cd.dmax / 400, cd.dmax, 400) if cd.dmax > 0 else np.array([])
    cd.models = _model_curves(cd, num(row.get("hertz_E_Pa")))
    return cd
