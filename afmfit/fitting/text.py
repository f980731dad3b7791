"""The text of a result row as ``afmfit fit`` prints it: a curve's block and its one batch
line, values in the units that suit them (:func:`afmfit.fitting.schema.display`).

Shared by the CLI and the Python API (:meth:`afmfit.fitting.schema.CurveResult.summary`);
imports only the row schema.
"""

from __future__ import annotations

from .schema import PARAM_KEY, display, field


def _display(key: str, value=None) -> tuple[float, str]:
    """(scale, unit) the summary shows `value` of row key `key` in (its schema unit, SI,
    with the prefix that suits the value)."""
    return display(field(key).unit, value)


def _param(p: str, value=None) -> tuple[str, float, str]:
    """(row key, scale, unit shown) of fit parameter `p` (E, t, r) for `value` [SI]."""
    return (PARAM_KEY[p], *_display(PARAM_KEY[p], value))


def _val(row, key: str) -> str:
    return _fmt(row.get(key), *_display(key, row.get(key)))


def _iv(row, key: str) -> str:
    """The interval `key` (``interval_E_Pa``) in the unit of its value (``E_Pa``)."""
    iv = row.get(key)
    value = row.get(key.replace("interval_", "", 1))
    if value is None and iv and iv[-1] is not None:
        value = iv[-1]
    return _fmt_iv(iv, _display(key, value)[0])


def _fmt(v, scale, unit, digits=4):
    return "-" if v is None else f"{v * scale:.{digits}g} {unit}"


def _fmt_iv(iv, scale):
    if not iv or iv[0] is None or iv[1] is None:
        return ""
    return f" [{iv[0] * scale:.4g}, {iv[1] * scale:.4g}]"


def _bound_text(b: dict) -> str:
    """A bound's value as shown, e.g. ``0.06599 mN/m`` (it has one)."""
    _, scale, unit = _param(b["parameter"], b["value"])
    return f"{b['value'] * scale:.4g} {unit}"


def _error_text(name: str, row) -> str:
    """`name`: ERROR and the row's error, without the file's name again where the message
    starts with it (a loader's message names the file it could not read)."""
    msg = row["error"]
    file = str(row.get("file") or "")
    for prefix in (name, file, file.replace("\\", "/").rsplit("/", 1)[-1]):
        if prefix and msg.startswith(prefix + ": "):
            msg = msg[len(prefix) + 2:]
            break
    return f"{name}: ERROR {msg}"


def summary_lines(row) -> list[str]:
    """The block of a curve's row: what was solved for, the values with intervals, the
    references, the power law, the contact, quality, adhesion, failed stages, warnings."""
    name = row["file"] + (f" #{row['curve']}" if row.get("curve") not in (None, 0) else "")
    if row.get("error"):
        lines = [_error_text(name, row)]
        if row.get("hertz_E_Pa") is not None or row.get("sneddon_E_Pa") is not None:
            lines.append(f"  before it stopped: Hertz E = {_val(row, 'hertz_E_Pa')}   "
                         f"Sneddon E = {_val(row, 'sneddon_E_Pa')}"
                         f"{_iv(row, 'sneddon_interval_E_Pa')}")
        lines += _stage_lines(row, skip=row.get("error_stage"))
        return lines
    solved = ", ".join(row.get("solved_for") or [])
    lines = [f"{name}: solved for {solved} ({row.get('model')}, onset "
             f"{row.get('contact_method')}, nu = {row.get('nu')}, {row.get('contact')})"]
    lines.append(f"  r = {_val(row, 'r_m')}{_iv(row, 'interval_r_m')}"
                 f"   E = {_val(row, 'E_Pa')}{_iv(row, 'interval_E_Pa')}"
                 f"   t = {_val(row, 't_N_per_m')}{_iv(row, 'interval_t_N_per_m')}  (95 %)")
    b = row.get("bound")
    if b and b.get("value") is None:
        lines.append(f"  bound: no {b['side']} bound on {b['parameter']} was found (95 %; "
                     "the warnings say why)")
    elif b:
        lines.append(f"  bound: {b['parameter']} {'<=' if b['side'] == 'upper' else '>='} "
                     f"{_bound_text(b)} (95 %)")
    if row.get("corr_E_t") is not None:
        lines.append(f"  corr(E, t) = {row['corr_E_t']:.3f}")
    tau = row.get("tau")
    lines.append(f"  tau = {'-' if tau is None else format(tau, '.3g')}"
                 f"   Hertz E = {_val(row, 'hertz_E_Pa')}"
                 f"   Sneddon E = {_val(row, 'sneddon_E_Pa')}")
    a, bb = row.get("a"), row.get("b")
    if bb is not None:
        a_txt = "-" if a is None else format(a, ".4g")
        lines.append(f"  power law F = a d^b: a = {a_txt} (SI), b = {bb:.4f}"
                     + (f"   tau(eq. 3) = {row['tau_eq3']:.3g}"
                        if row.get("tau_eq3") is not None else ""))
    r2 = row.get("r2")
    lines.append(f"  contact point = {_val(row, 'contact_point_m')}   residual RMS = "
                 f"{_val(row, 'rms_N')}   R2 = {'-' if r2 is None else format(r2, '.5f')}"
                 f"   points = {row.get('n_points')}")
    q = row.get("quality")
    if q:
        reasons = row.get("quality_reasons") or []
        lines.append(f"  quality: {q}" + (": " + "; ".join(reasons) if reasons else ""))
    lines += _adhesion_lines(row)
    lines += _stage_lines(row)
    for w in row.get("warnings") or []:
        lines.append(f"  warning: {w}")
    return lines


def _adhesion_lines(row) -> list[str]:
    """The adhesive retract fit (--adhesion): model, E, t, w with intervals, correlations,
    the pull-offs, a bound."""
    if not row.get("adhesion_model"):
        return []
    lines = [f"  adhesion ({row['adhesion_model']}, retract): "
             f"adhesion E = {_val(row, 'adhesion_E_Pa')}{_iv(row, 'interval_adhesion_E_Pa')}"
             f"   adhesion t = {_val(row, 'adhesion_t_N_per_m')}"
             f"{_iv(row, 'interval_adhesion_t_N_per_m')}"
             f"   w = {_val(row, 'w_J_per_m2')}{_iv(row, 'interval_w_J_per_m2')}  (95 %)"]
    corr = [f"{lab} = {row[k]:.3f}" for lab, k in (("corr(E, w)", "corr_E_w"),
                                                  ("corr(t, w)", "corr_t_w"),
                                                  ("corr(E, t)", "adhesion_corr_E_t"))
            if row.get(k) is not None]
    r2 = row.get("adhesion_r2")
    lines.append(f"  pull-off: model {_val(row, 'pull_off_model_N')}, measured "
                 f"{_val(row, 'pull_off_measured_N')}   adhesion R2 = "
                 f"{'-' if r2 is None else format(r2, '.5f')}"
                 + ("   " + "   ".join(corr) if corr else ""))
    b = row.get("adhesion_bound")
    if b:
        scale, unit = _display("w_J_per_m2" if b["parameter"] == "w" else "adhesion_t_N_per_m",
                               b.get("value"))
        val = "not found" if b.get("value") is None else f"{b['value'] * scale:.4g} {unit}"
        lines.append(f"  adhesion bound: {b['parameter']} <= {val} (95 %): {b['reason']}")
    return lines


def _stage_lines(row, skip=None) -> list[str]:
    """One line per failed side stage (`errors`), the stopping one left out."""
    return [f"  not computed: {stage}: {msg}" for stage, msg in (row.get("errors") or {}).items()
            if stage != skip]


def batch_line(row) -> str:
    """The batch line of a curve: file, index, the deduced values with intervals, quality."""
    name = row["file"] + (f" #{row['curve']}" if row.get("curve") is not None else "")
    if row.get("error"):
        return _error_text(name, row)
    parts = []
    for p in row.get("solved_for") or []:
        key = _param(p)[0]
        b = row.get("bound")
        if b and b.get("parameter") == p and row.get(key) is None:
            val = "-" if b.get("value") is None else _bound_text(b)
            parts.append(f"{p} {'<=' if b.get('side') == 'upper' else '>='} {val}")
        else:
            parts.append(f"{p} = {_val(row, key)}{_iv(row, 'interval_' + key)}")
    b = row.get("bound")
    solved = row.get("solved_for") or []
    if b and b.get("parameter") in ("E", "t", "r") and b.get("parameter") not in solved:
        val = "-" if b.get("value") is None else _bound_text(b)
        parts.append(f"{b['parameter']} {'<=' if b.get('side') == 'upper' else '>='} {val}")
    if row.get("adhesion_model"):
        if row.get("w_J_per_m2") is not None:
            parts.append(f"w = {_val(row, 'w_J_per_m2')}{_iv(row, 'interval_w_J_per_m2')}")
        elif row.get("adhesion_bound"):
            parts.append(f"w: {row['adhesion_bound']['parameter']} not determined")
    q = row.get("quality")
    return f"{name}: {'   '.join(parts)}" + (f"   ({q})" if q else "")
