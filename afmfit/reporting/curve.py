"""The report's page of one curve, built from panels, and the page of a curve that failed.

Each panel is ``_panel_<what>(ax, data, row)``: `data` is the curve's
:class:`~afmfit.reporting.data.CurveData`, `row` its result row.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from afmfit.reporting.canvas import empty, new_page
from afmfit.reporting.data import CurveData, apparent_E_model, curve_data, reload, safe
from afmfit.reporting.formatting import (
    failure_lines,
    format_value,
    headline,
    quality_text,
    scale,
    value_lines,
    wrap,
)
from afmfit.reporting.rows import UNITS, fin, is_bad, label, main_param, num

NM = 1e9  # m -> nm, N -> nN on the axes


def _panel_raw(ax, data: CurveData, row: Mapping) -> None:
    """Raw force against tip position, with the onset marked."""
    app = data.approach
    if app is not None:
        ax.plot(app.tip_position_m * NM, app.force_N * NM, ".", ms=1.5, color="0.3",
                label="approach")
        if math.isfinite(data.z0):
            how = row.get("contact_method") or "fit"
            ax.axvline(data.z0 * NM, color="tab:red", lw=1, label=f"onset ({how})")
        ax.legend(fontsize=6)
    else:
        empty(ax, "no data")
    ax.set_xlabel("tip position z (nm)", fontsize=7)
    ax.set_ylabel("force (nN)", fontsize=7)
    ax.set_title("raw curve", fontsize=8)


def _adhesion_message(adh: Mapping, has_retract: bool) -> str:
    msg = []
    if fin(adh.get("pull_off_N")):
        frac = num(adh.get("pull_off_fraction"))
        msg.append(f"pull-off {format_value(adh['pull_off_N'], 'N', 3)}"
                   + (f" ({100 * frac:.1f} % of F max)" if math.isfinite(frac) else ""))
    elif not has_retract:
        msg.append("no retract segment")
    if fin(adh.get("snap_in_N")):
        msg.append(f"snap-in {format_value(adh['snap_in_N'], 'N', 3)}")
    return "\n".join(msg)


def adhesive_curve(row: Mapping, n: int = 400):
    """The adhesive fit of a row (``afmfit fit --adhesion``) to draw over the retract: (tip
    position [m], force [N]) of the model from the deepest fitted δ to the jump-off, then
    free (F = 0); (z, F) of its pull-off and of the jump-off. None without an adhesive fit,
    or when its model cannot be evaluated here."""
    fit = row.get("adhesion_fit") or {}
    par = fit.get("params") or {}
    z0, dmax = num(fit.get("contact_point_m")), num(fit.get("delta_max_m"))
    if not (fit.get("model") and math.isfinite(z0) and fin(par.get("E"))):
        return None
    from afmfit.errors import AfmfitError
    from afmfit.fitting.models import get_model

    try:
        model = get_model(fit["model"])
        kw = {k: v for k, v in par.items() if k in model.params and v is not None}
        d_jump = num(fit.get("jump_off_delta_m"))
        if not math.isfinite(dmax) or not math.isfinite(d_jump):
            return None
        lo = d_jump - 0.2 * max(dmax - d_jump, 0.0)
        d = np.r_[np.linspace(dmax, d_jump, n), np.nextafter(d_jump, -np.inf), lo]
        F = np.asarray(model.force(d, **kw), dtype=float)
    except (AfmfitError, ArithmeticError, ValueError, TypeError):
        return None
    pull = (z0 - num(fit.get("pull_off_delta_m")), num(fit.get("pull_off_N")))
    jump = (z0 - d_jump, num(fit.get("jump_off_N")))
    return z0 - d, F, pull, jump


def _draw_adhesive(ax, row: Mapping) -> str:
    """The adhesive fit over the retract with its pull-off and jump-off marked; its legend
    text for the panel's message ('' when there is none)."""
    cur = adhesive_curve(row)
    if cur is None:
        return ""
    z, F, (zp, Fp), (zj, Fj) = cur
    ax.plot(z * NM, F * NM, "-", color="tab:red", lw=1.1,
            label=f"{row.get('adhesion_model')} fit (retract)")
    if math.isfinite(zp) and math.isfinite(Fp):
        ax.plot([zp * NM], [Fp * NM], "v", color="tab:red", ms=5, label="model pull-off")
    if math.isfinite(zj) and math.isfinite(Fj):
        ax.plot([zj * NM], [Fj * NM], "x", color="tab:red", ms=5, label="jump-off")
    span = float(np.ptp(z))
    ax.set_xlim((float(np.min(z)) - 0.05 * span) * NM, (float(np.max(z)) + 0.6 * span) * NM)
    w = row.get("w_J_per_m2")
    iv = row.get("interval_w_J_per_m2") or [None, None]
    b = row.get("adhesion_bound") or {}
    if fin(w):
        txt = f"w = {format_value(w, 'J/m^2', 3)}" + (
            f" [{format_value(iv[0], 'J/m^2', 3)}, {format_value(iv[1], 'J/m^2', 3)}]"
            if fin(iv[0]) and fin(iv[1]) else "")
    elif b.get("parameter") == "w":
        txt = "w not determined" + (f" (≤ {format_value(b['value'], 'J/m^2', 3)})"
                                    if fin(b.get("value")) else "")
    else:
        txt = ""
    return txt + f"\nmodel pull-off {format_value(row.get('pull_off_model_N'), 'N', 3)}"


def _panel_adhesion(ax, data: CurveData, row: Mapping) -> None:
    """Approach and retract near zero force, with pull-off and snap-in marked; with
    ``--adhesion`` the adhesive fit over the retract and its pull-off."""
    adh = row.get("adhesion") or {}
    app = data.approach
    if app is not None:
        ax.plot(app.tip_position_m * NM, app.force_N * NM, "-", lw=0.7, color="0.3",
                label="approach")
        if data.retract is not None:
            ax.plot(data.retract.tip_position_m * NM, data.retract.force_N * NM, "-", lw=0.7,
                    color="tab:blue", label="retract")
        if fin(adh.get("pull_off_N")):
            ax.axhline(float(adh["pull_off_N"]) * NM, color="tab:blue", ls=":", lw=0.8,
                       label="pull-off")
        if fin(adh.get("snap_in_N")):
            ax.axhline(float(adh["snap_in_N"]) * NM, color="0.3", ls=":", lw=0.8,
                       label="snap-in")
        fitted = _draw_adhesive(ax, row)
        ax.legend(fontsize=5 if fitted else 6, loc="upper right" if fitted else "best")
        fmax = num(adh.get("max_force_N"))
        pull = min(num(adh.get("pull_off_N")), num(row.get("pull_off_model_N")), 0.0)
        if math.isfinite(fmax) and fmax > 0:
            lo = min(-0.3 * fmax, 1.3 * pull) if math.isfinite(pull) else -0.3 * fmax
            ax.set_ylim(lo * NM, max(0.3 * fmax, -lo) * NM)
    else:
        fitted = ""
        empty(ax, "no data")
    ax.set_title("adhesion: the retract's adhesive fit" if fitted else "adhesion check",
                 fontsize=8)
    ax.text(0.03, 0.04, "\n".join(x for x in (_adhesion_message(
        adh, data.retract is not None), fitted) if x),
            transform=ax.transAxes, fontsize=6.5, va="bottom",
            color="tab:red" if adh.get("warning") else "black")
    ax.set_xlabel("tip position z (nm)", fontsize=7)
    ax.set_ylabel("force (nN)", fontsize=7)


def _panel_force(ax, data: CurveData, row: Mapping, log: bool = False) -> None:
    """Force against indentation with the power law, Hertz and the fitted model; `log`:
    log-log axes, positive values only."""
    delta, force = data.delta, data.force
    if delta is not None:
        m = delta > 0 if log else delta > -0.1 * data.dmax
        if log:
            m &= force > 0
        ax.plot(delta[m] * NM, force[m] * NM, ".", ms=1.5, color="0.3", label="data")
    for name, F, c, ls in data.models:
        ok = np.isfinite(F) & ((F > 0) if log else True)
        ax.plot(data.dm[ok] * NM, F[ok] * NM, ls, color=c, lw=1.2, label=name)
    if log:
        ax.set_xscale("log")
        ax.set_yscale("log")
        if math.isfinite(data.b):
            ax.text(0.04, 0.9, f"b = {data.b:.4f}", transform=ax.transAxes, fontsize=7)
    ax.set_xlabel("indentation δ (nm)", fontsize=7)
    ax.set_ylabel("force (nN)", fontsize=7)
    ax.set_title("force vs indentation" + (" (log-log)" if log else ""), fontsize=8)
    ax.legend(fontsize=6, loc="lower right" if log else "upper left")


def _panel_loglog(ax, data: CurveData, row: Mapping) -> None:
    """:func:`_panel_force` on log-log axes."""
    _panel_force(ax, data, row, log=True)


def _panel_residuals(ax, data: CurveData, row: Mapping) -> None:
    """Data minus the fitted model against indentation (pN)."""
    delta, fn = data.delta, data.fn
    if delta is not None and fn is not None:
        m = delta > -0.1 * data.dmax
        pred = np.zeros_like(delta)
        pos = delta > 0
        pred[pos] = safe(fn, delta[pos])
        ax.plot(delta[m] * NM, (data.force[m] - pred[m]) * 1e12, ".", ms=1.5, color="0.3")
        ax.axhline(0, color="tab:red", lw=0.8)
        ax.set_ylabel("data − model (pN)", fontsize=7)
    else:
        empty(ax, "no data" if delta is None else "no model to compare")
    ax.set_xlabel("indentation δ (nm)", fontsize=7)
    ax.set_title(f"residuals of the {data.model_name or 'model'}", fontsize=8)


def _panel_onset(ax, data: CurveData, row: Mapping) -> None:
    """The deduced parameter re-fitted with the onset shifted (the seed's fig. 12)."""
    os_ = row.get("onset_sensitivity") or {}
    s, v = os_.get("shift_m") or [], os_.get("value") or []
    pname = os_.get("parameter") or main_param(row)
    key, unit = UNITS.get(pname, (pname, ""))
    if s and v and len(s) == len(v):
        s = np.array([num(x) for x in s])
        v = np.array([num(x) for x in v])
        ok = np.isfinite(s) & np.isfinite(v)
        sc, pre = scale(float(np.nanmedian(v[ok])) if ok.any() else 1.0)
        ax.plot(s[ok] * NM, v[ok] / sc, "o-", ms=3, color="tab:purple")
        if fin(row.get(key)):
            ax.axhline(float(row[key]) / sc, color="0.5", lw=0.7, ls=":")
        ax.set_ylabel(f"{pname} ({pre}{unit})", fontsize=7)
        u = num(os_.get("unit_shift_m"))
        ax.set_title(f"onset sensitivity (unit shift {format_value(u, 'm', 3)})", fontsize=8)
    else:
        empty(ax, "not computed")
        ax.set_title("onset sensitivity", fontsize=8)
    ax.set_xlabel("onset shift (nm, + = earlier contact)", fontsize=7)


def _panel_apparent_E(ax, data: CurveData, row: Mapping) -> None:
    """Apparent Hertz E against fit depth, with the fitted model's prediction of it."""
    ae = row.get("apparent_E") or {}
    dep = np.array([num(x) for x in (ae.get("depth_m") or [])])
    eap = np.array([num(x) for x in (ae.get("E_app_Pa") or [])])
    if dep.size and dep.size == eap.size:
        ok = np.isfinite(dep) & np.isfinite(eap) & (dep > 0)
        sc, pre = scale(float(np.nanmedian(eap[ok])) if ok.any() else 1.0)
        ax.plot(dep[ok] * NM, eap[ok] / sc, "o", ms=3, color="0.3", label="data (Hertz fit)")
        if data.fn is not None and data.r > 0 and ok.any():
            em = apparent_E_model(data.fn, dep[ok], data.r, data.nu)
            ax.plot(dep[ok] * NM, em / sc, "-", color="tab:red",
                    label=f"{data.model_name} prediction")
        ax.set_ylabel(f"apparent E ({pre}Pa)", fontsize=7)
        ax.legend(fontsize=6)
    else:
        empty(ax, "not computed")
    ax.set_xlabel("fit depth δ max (nm)", fontsize=7)
    ax.set_title("apparent Hertz E vs depth", fontsize=8)


def _panel_values(ax, data: CurveData, row: Mapping) -> None:
    """The fitted values as text, then the first warnings in red."""
    ax.axis("off")
    y = 1.0
    for ln in value_lines(row, data.table):
        ax.text(0, y, ln, fontsize=7, transform=ax.transAxes, va="top")
        y -= 0.09
    warnings = row.get("warnings") or []
    shown = 0
    for w in warnings:
        pieces = wrap("! " + w, 70)
        if y - 0.075 * len(pieces) < -0.1:  # a whole warning or none (one was cut mid-word)
            break
        for piece in pieces:
            ax.text(0, y, piece, fontsize=6, transform=ax.transAxes, va="top",
                    color="tab:red")
            y -= 0.075
        shown += 1
    if shown < len(warnings):
        ax.text(0, max(y, -0.12), f"+ {len(warnings) - shown} more warnings: on the row page",
                fontsize=6, transform=ax.transAxes, va="top", color="tab:blue")


#: (grid row, grid column, panel) of a fitted curve's page, in drawing order
_PANELS = ((0, 0, _panel_raw), (0, 1, _panel_adhesion), (1, 0, _panel_force),
           (1, 1, _panel_loglog), (2, 0, _panel_residuals), (2, 1, _panel_onset),
           (3, 0, _panel_apparent_E), (3, 1, _panel_values))


def _heading(fig, row: Mapping, note: str | None) -> None:
    qt = quality_text(row)
    if qt:
        for k, piece in enumerate(wrap(qt, 140)[:2]):
            fig.text(0.1, 0.928 - 0.011 * k, piece, fontsize=7,
                     color="tab:red" if row.get("quality") == "poor" else "tab:green")
    fig.text(0.1, 0.955, headline(row), fontsize=8.5)
    if note:
        fig.text(0.1, 0.941, f"{note}: drawing what the result row holds (no data points)",
                 fontsize=7.5, color="tab:red")


def curve_page(i: int, row: Mapping, table, base_dir) -> Any:
    """The page of curve `i`: heading (values, quality) and the eight panels; a failed
    curve gets :func:`failed_page`."""
    if is_bad(row):
        return failed_page(i, row, base_dir)
    fig = new_page(f"curve {i}: {label(row, i)}")
    data = curve_data(row, table, base_dir)
    _heading(fig, row, data.note)
    # top below the two lines a quality verdict may take (they ran over the panel titles)
    gs = fig.add_gridspec(4, 2, left=0.1, right=0.96, top=0.895, bottom=0.06,
                          hspace=0.45, wspace=0.3)
    for gr, gc, panel in _PANELS:
        panel(fig.add_subplot(gs[gr, gc]), data, row)
    for a_ in fig.axes:
        a_.tick_params(labelsize=6)
    return fig


def failed_page(i: int, row: Mapping, base_dir) -> Any:
    """The page of a curve that could not be fitted: its raw curve (when it can be read),
    the stage it stopped at and why, the stages that failed besides and what was found."""
    fig = new_page(f"curve {i}: {label(row, i)} (not fitted)")
    gs = fig.add_gridspec(2, 1, left=0.1, right=0.96, top=0.9, bottom=0.08, hspace=0.35)
    ax = fig.add_subplot(gs[0, 0])
    data = reload(row, base_dir)
    if data.approach is not None:
        ax.plot(data.approach.tip_position_m * 1e9, data.approach.force_N * 1e9, ".",
                ms=1.5, color="0.3", label="approach")
        if data.retract is not None:
            ax.plot(data.retract.tip_position_m * 1e9, data.retract.force_N * 1e9, ".",
                    ms=1.0, color="tab:blue", alpha=0.5, label="retract")
        ax.set_xlabel("tip position (nm)", fontsize=7)
        ax.set_ylabel("force (nN)", fontsize=7)
        ax.legend(fontsize=6)
        ax.set_title("raw curve (baseline removed)", fontsize=8)
    else:
        empty(ax, data.note or "no data")
    ax = fig.add_subplot(gs[1, 0])
    ax.axis("off")
    y = 1.0
    for text, color in failure_lines(row):
        ax.text(0, y, text, fontsize=7.5, transform=ax.transAxes, va="top", color=color)
        y -= 0.07
    return fig
