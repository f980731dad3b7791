"""The report's batch-wide pages: the model (b and F/F_Hertz against τ), the batch, the map."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from afmfit import reference
from afmfit.errors import AfmfitError
from afmfit.reporting.canvas import empty, new_page
from afmfit.reporting.data import table_b_of_tau
from afmfit.reporting.formatting import format_value, scale
from afmfit.reporting.rows import UNITS, contact_of, fin, is_bad, main_param, num


def _b_of_tau_panel(ax, good: Sequence[Mapping], table, table_note, nu, contact) -> None:
    """b against τ: the table's canonical power law, the seed's eq. 3, the batch's curves."""
    tt = np.logspace(-4, 3, 300)
    if table is not None:
        try:
            taus, bs = table_b_of_tau(table, nu, contact)
            ax.plot(taus, bs, "o-", ms=3, color="tab:blue",
                    label=f"table (ν = {nu:g}, {contact}): canonical fit on (0, r/4]")
        except AfmfitError as exc:
            ax.text(0.02, 0.05, f"table: {exc}", transform=ax.transAxes, fontsize=7)
    else:
        ax.text(0.02, 0.05, f"no table: {table_note}", transform=ax.transAxes, fontsize=7,
                color="tab:red")
    ax.plot(tt, reference.seed_eq3_b(tt), "-", color="k", lw=1,
            label="seed eq. 3: b = 1.09 + 0.41/(1 + (τ/0.2)^(1/1.15))")
    first_fit = first_eq3 = True
    shown = 0
    for r in good:
        b, tau, se_b = num(r.get("b")), num(r.get("tau")), num(r.get("se_b"))
        if not math.isfinite(b):
            continue
        if math.isfinite(tau) and tau > 0:
            given = "t" not in (r.get("solved_for") or [])
            ax.errorbar(tau, b, yerr=se_b if math.isfinite(se_b) else None, fmt="s", ms=5,
                        color="tab:red", label="this batch: τ of the fit" if first_fit else None,
                        mfc="none" if given else "tab:red")
            first_fit = False
            shown += 1
        elif fin(r.get("tau_eq3")) and float(r["tau_eq3"]) > 0:
            ax.plot(float(r["tau_eq3"]), b, "D", ms=5, mfc="none", color="tab:orange",
                    label="this batch: τ from eq. 3 (t not fitted)" if first_eq3 else None)
            first_eq3 = False
            shown += 1
    # the curves left out, and why (a page that drew none of them said nothing)
    no_tau = len(good) - shown
    ax.text(0.98, 0.35, f"this batch: {shown} of {len(good)} curves drawn"
            + (f";\n{no_tau} without a τ (t not determined, or b outside eq. 3's range)"
               if no_tau else "")
            + ";\ntheir b is fitted on their own depth, not always (0, r/4]",
            transform=ax.transAxes, ha="right", va="top", fontsize=6.5, color="0.3")
    ax.set_xscale("log")
    ax.set_xlabel("τ = t / (r E*)")
    ax.set_ylabel("b (F = a δ^b on (0, r/4])")
    ax.set_title("b against τ (the seed's figure 11)", fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3)


def _ratio_map(fig, ax, good: Sequence[Mapping], table, nu, contact) -> None:
    """log10 F/F_Hertz over (τ, δ/r) from the table, the batch's curves as red segments."""
    T, D = np.meshgrid(table.tau, table.delta, indexing="ij")
    lr = table.log_ratio(D, T, nu, contact)
    Es = 1.0
    ratio = np.exp(lr) * reference.sneddon_force(D, 1.0, Es) / \
        reference.hertz_force(D, 1.0, Es)
    im = ax.pcolormesh(table.tau, table.delta, np.log10(ratio).T, shading="auto",
                       cmap="viridis")
    cs = ax.contour(table.tau, table.delta, ratio.T, levels=[1.01, 1.1, 2, 10, 100],
                    colors="w", linewidths=0.7)
    ax.clabel(cs, fmt=lambda v: f"{v:g}", fontsize=6)
    cb = fig.colorbar(im, cax=fig.add_axes([0.85, 0.08, 0.025, 0.36]))
    cb.set_label("log10 F / F_Hertz")
    for r in good:
        tau, rr = num(r.get("tau")), num(r.get("r_m"))
        dpl = num(r.get("powerlaw_delta_max_m"))
        if math.isfinite(tau) and tau > 0 and rr > 0 and dpl > 0:
            ax.plot([tau, tau], [table.delta[0], min(dpl / rr, table.delta[-1])],
                    color="tab:red", lw=1.5)
    ax.set_xscale("log")
    ax.set_yscale("log")


def model_page(rows: Sequence[Mapping], table, table_note):
    """The model page: b against τ (the seed's fig. 11) and F/F_Hertz over (τ, δ/r)."""
    fig = new_page("the model: exponent b and F/F_Hertz against τ = t/(r E*)")
    good = [r for r in rows if not is_bad(r)]
    nu = next((num(r.get("nu")) for r in good if fin(r.get("nu"))), 0.5)
    contact = contact_of(good[0]) if good else "frictionless"
    _b_of_tau_panel(fig.add_axes([0.12, 0.55, 0.8, 0.36]), good, table, table_note, nu,
                    contact)
    ax2 = fig.add_axes([0.12, 0.08, 0.7, 0.36])
    if table is not None:
        try:
            _ratio_map(fig, ax2, good, table, nu, contact)
        except AfmfitError as exc:
            empty(ax2, f"table: {exc}")
    else:
        empty(ax2, "no force table")
    ax2.set_xlabel("τ = t / (r E*)")
    ax2.set_ylabel("δ / r")
    ax2.set_title("F / F_Hertz (where tension matters; red: this batch's curves)", fontsize=10)
    return fig


def _histogram(ax, vals: np.ndarray, name: str, unit: str, color: str) -> None:
    """A histogram of `vals` [SI `unit`] titled with n, median and IQR."""
    if not vals.size:
        empty(ax, f"no {name} values")
        return
    sc, pre = scale(float(np.median(vals))) if unit else (1.0, "")
    ax.hist(vals / sc, bins=min(30, max(5, vals.size // 2)), color=color, edgecolor="w")
    ax.set_xlabel(f"{name} ({pre}{unit})" if unit else name)
    q = np.percentile(vals, [25, 50, 75])
    ax.set_title(f"{name}: n = {vals.size}, median {format_value(q[1], unit)}, "
                 f"IQR [{format_value(q[0], unit)}, {format_value(q[2], unit)}]", fontsize=9)
    ax.set_ylabel("curves")


def batch_page(rows: Sequence[Mapping]):
    """The batch page: histograms of the deduced parameter, of t where any curve
    determined it, and of b; a line says how many curves gave E at t = 0 (t not
    determined: Sneddon's E, not a joint fit's), how many gave t only a bound, how many
    are poor."""
    fig = new_page("batch: distributions of the deduced parameters and of b")
    good = [r for r in rows if not is_bad(r)]
    par = main_param(good[0]) if good else "E"
    key, unit = UNITS.get(par, (par, ""))

    def values(k, p=None):
        """The finite values of row key `k`; with `p`, of the rows that deduced p (a given
        value is not a result: a mixed batch counted the given E of its r-deduced rows)."""
        v = np.array([num(r.get(k)) for r in good
                      if p is None or p in (r.get("solved_for") or [])])
        return v[np.isfinite(v)]

    ts = values("t_N_per_m", "t")
    panels = [(values(key, par), par, unit, "tab:blue")]
    if ts.size:
        panels.append((ts, "t", "N/m", "tab:purple"))
    panels.append((values("b"), "b", "", "tab:green"))
    h = 0.8 / len(panels)
    for k, (vals, name, u, color) in enumerate(panels):
        ax = fig.add_axes([0.12, 0.9 - (k + 1) * h + 0.06, 0.8, h - 0.1])
        _histogram(ax, vals, name, u, color)
        if name == "b":
            ax.axvline(1.5, color="k", ls=":", lw=0.8)
            ax.set_xlabel("b (1.5: Hertz)")
    n_bad = sum(is_bad(r) for r in rows)
    n_poor = sum(r.get("quality") == "poor" for r in good)
    at_t0 = sum(str(r.get("model") or "").endswith("(t = 0)") for r in good)
    bounds = sum((r.get("bound") or {}).get("parameter") == "t" for r in good)
    fig.text(0.12, 0.94, f"{len(good)} fitted curves ({n_poor} poor), {n_bad} failed; "
             f"t given only a bound on {bounds}, and their E is at t = 0 on "
             f"{at_t0}", fontsize=8)
    return fig


def map_page(rows: Sequence[Mapping], positions: Sequence):
    """The force-map page: the deduced parameter and b as images over the grid; `positions`
    the rows' (x, y) grid indices (None off the map)."""
    from matplotlib.patheffects import withStroke

    pos = [(p, r) for p, r in zip(positions, rows, strict=True) if p is not None]
    sources = sorted({Path(str(r.get("file") or "")).name for _, r in pos})
    fig = new_page("force map: " + (sources[0] if len(sources) == 1 else
                                    f"{len(sources)} files"))
    xs = sorted({p[0] for p, _ in pos})
    ys = sorted({p[1] for p, _ in pos})
    good = [r for _, r in pos if not is_bad(r)]
    par = main_param(good[0]) if good else "E"
    key, unit = UNITS.get(par, (par, ""))
    for k, (name, getter, u) in enumerate(((par, lambda r: num(r.get(key)), unit),
                                           ("b", lambda r: num(r.get("b")), ""))):
        img = np.full((len(ys), len(xs)), np.nan)
        for p, r in pos:
            img[ys.index(p[1]), xs.index(p[0])] = np.nan if is_bad(r) else getter(r)
        sc, pre = scale(float(np.nanmedian(img))) if np.isfinite(img).any() else (1.0, "")
        ax = fig.add_axes([0.12, 0.55 - 0.47 * k, 0.65, 0.36])
        im = ax.imshow(img / sc, origin="lower", cmap="magma", aspect="auto")
        cb = fig.colorbar(im, ax=ax)
        cb.set_label(f"{name} ({pre}{u})" if u else name)
        ax.set_title(f"{name} over the map (white: failed or missing; the curve's number "
                     "in each cell, * a poor fit)", fontsize=8)
        # one tick per cell, labelled with the file's own grid index (the image's pixel
        # coordinates, -0.5 to 1.5 in quarters, are not)
        ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
        ax.set_xlabel("grid index x")
        ax.set_ylabel("grid index y")
        if len(pos) <= _MAP_LABELS_MAX:
            for i, (p, r) in enumerate(zip(positions, rows, strict=True)):
                if p is None:
                    continue
                mark = "*" if r.get("quality") == "poor" else ""
                ax.text(xs.index(p[0]), ys.index(p[1]), f"{i}{mark}", ha="center",
                        va="center", fontsize=7, color="k",
                        path_effects=[withStroke(linewidth=2, foreground="w")])
    return fig


#: above this many curves the map's cells are not numbered (they would be too small)
_MAP_LABELS_MAX = 100
