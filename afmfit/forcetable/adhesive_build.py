"""`build-table`'s adhesive groups: K, K', delta_1, F_1 per tau on a grid of a/r, checkpointed.

One group per frictionless (nu, contact) group, computed on that group's mesh (the same
IndentationModel, in the same worker) after its force slices: one row per tau of
[0, *table tau] (`afmfit.fem.adhesion.AdhesiveContact` at that tau, sampled on the a grid),
each saved atomically as ``<out>.partial/<group>/adhesive/row_<i>.npy``; the a grid itself is
the first checkpoint (``a_grid.npy``), so a resumed build samples the same radii. What is
stored and how it is read back: :mod:`afmfit.forcetable.adhesive`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .. import reference as ref
from .adhesive import QUANTITIES, AdhesiveCurves, adhesive_hash

#: the node sets reach a/r = A_MAX: past the contact radius of the deepest tabulated depth at
#: t = 0 (delta/r = 0.5 at a/r = 0.65)
A_MAX = 0.7
#: contact radii per group (log-spaced); benchmarks/adhesive_table.py measures the choice
N_A = 320
#: margin inside the node sets' smoothed radius range, which moves by ~0.3 % with tau
A_MARGIN = 1.01


def _contact(model, tau: float):
    from ..fem.adhesion import AdhesiveContact

    try:
        return AdhesiveContact.from_model(model, float(tau), a_max=A_MAX)
    except ValueError as exc:
        raise RuntimeError(f"adhesive group: {exc} (ask a smaller --accuracy for a finer "
                           "mesh)") from None


def a_grid(model, tau_max: float, n_a: int = N_A) -> np.ndarray:
    """Log-spaced a/r inside the resolved range at tau = 0 and tau_max (with a margin)."""
    r0, r1 = _contact(model, 0.0).a_range, _contact(model, tau_max).a_range
    lo, hi = max(r0[0], r1[0]) * A_MARGIN, min(r0[1], r1[1]) / A_MARGIN
    return np.geomspace(lo, hi, n_a)


def row(model, tau: float, a: np.ndarray) -> np.ndarray:
    """(4, n_a): K, dK/da, delta_1, F_1 at contact radii a and tau (dimensionless)."""
    ac = _contact(model, tau)
    lo, hi = ac.a_range
    if a[0] < lo or a[-1] > hi:
        raise RuntimeError(f"adhesive group: at tau = {tau:g} the node sets resolve a/r in "
                           f"[{lo:.4g}, {hi:.4g}], not the grid's [{a[0]:.4g}, {a[-1]:.4g}]")
    out = np.array([ac.K(a), ac.dK(a), ac.delta1(a), ac.force1(a)])
    if not np.all(np.isfinite(out) & (out > 0)):
        raise RuntimeError(f"adhesive group: non-positive K, K', delta_1 or F_1 at tau = {tau:g}")
    return out


def taus_of(job: dict) -> np.ndarray:
    return np.concatenate([[0.0], np.asarray(job["tau"], dtype=float)])


def run_rows(job: dict, model, save, queue=None) -> None:
    """All rows of the group's adhesive table, each checkpointed (skipped if done).

    `save(path, array)` writes one checkpoint atomically.
    """
    part = Path(job["partial"]) / "adhesive"
    part.mkdir(parents=True, exist_ok=True)
    taus = taus_of(job)
    gpath = part / "a_grid.npy"
    if not gpath.exists():
        save(gpath, a_grid(model, float(taus[-1])))
    a = np.load(gpath)
    for i, tau in enumerate(taus):
        f = part / f"row_{i:04d}.npy"
        if not f.exists():
            save(f, row(model, float(tau), a))
        if queue is not None:
            queue.put(1)


def load_rows(job: dict) -> tuple[np.ndarray, np.ndarray, dict]:
    """(tau, a, {quantity: (n_tau+1, n_a)}) from the checkpoints."""
    part = Path(job["partial"]) / "adhesive"
    taus = taus_of(job)
    a = np.load(part / "a_grid.npy")
    rows = np.array([np.load(part / f"row_{i:04d}.npy") for i in range(taus.size)])
    return taus, a, {q: np.ascontiguousarray(rows[:, k, :]) for k, q in enumerate(QUANTITIES)}


def _mid(x: np.ndarray, stride: int) -> np.ndarray:
    lx = np.log(x)
    return np.exp(0.5 * (lx[1:] + lx[:-1]))[::max(1, stride)]


def pull_off_pairs(tau: float, a_targets=(0.05, 0.2)) -> list[float]:
    """Works of adhesion w (E* r) whose force-control pull-off radius is near each target.

    JKR (8 a^3/(9 pi)) plus the liquid-like limit (2 tau a^2): between the two limits.
    """
    return [8.0 * x ** 3 / (9.0 * np.pi) + 2.0 * tau * x * x for x in a_targets]


def checks(job: dict, model, other=None) -> dict:
    """Direct AdhesiveContact at off-grid tau (geometric midpoints, and tau_1/2 between 0 and
    the first tau) and off-grid a against the interpolated table; the t = 0 row against the
    exact-sphere JKR (w = 0 functions); the nu-independence at `other`'s nu (a model)."""
    taus, a, arrays = load_rows(job)
    curves = AdhesiveCurves(taus, a, arrays)
    t_mid = np.concatenate([[0.5 * taus[1]], _mid(taus[1:], max(1, (taus.size - 1) // 8))])
    a_mid = _mid(a, 4)
    worst = {q: 0.0 for q in QUANTITIES}
    po = {"force": 0.0, "displacement": 0.0}
    for tau in t_mid:
        ac = _contact(model, float(tau))
        direct = dict(zip(QUANTITIES, (ac.K(a_mid), ac.dK(a_mid), ac.delta1(a_mid),
                                       ac.force1(a_mid)), strict=True))
        table = curves.contact(float(tau), a_mid)
        for q in QUANTITIES:
            worst[q] = max(worst[q], float(np.abs(table[q] / direct[q] - 1).max()))
        for w in pull_off_pairs(float(tau)):
            for control in po:
                try:
                    ref_po = ac.pull_off(w, control)[0]
                except ValueError:
                    continue
                got = curves.pull_off(float(tau), w, control)[0]
                po[control] = max(po[control], abs(got / ref_po - 1))
    out = {"t_mid": t_mid.tolist(), "n_a_checked": int(a_mid.size),
           "max_rel_error": worst, "pull_off_max_rel_error": po,
           "jkr_edge_error": _jkr_edge(a, arrays)}
    if other is not None:
        out["nu_check"] = _nu_check(model, other, t_mid[:: max(1, t_mid.size // 3)], a_mid)
    return out


def _nu_check(model, other, taus, a) -> dict:
    """Differences between the group's mesh and `other` (another nu): the pull-off force
    (force control; the curve's observable) and K, F_1 at fixed a, which also carry the
    contact-radius labelling of the node sets between the elastic and the membrane limit
    (docs/method/solver-and-table.md), element-type dependent (P2 vs Taylor-Hood)."""
    po, fun = [], []
    for tau in taus:
        x, y = _contact(model, float(tau)), _contact(other, float(tau))
        fun.append(max(float(np.abs(y.K(a) / x.K(a) - 1).max()),
                       float(np.abs(y.force1(a) / x.force1(a) - 1).max())))
        for w in pull_off_pairs(float(tau)):
            try:
                po.append(abs(y.pull_off(w)[0] / x.pull_off(w)[0] - 1))
            except ValueError:
                continue
    return {"nu": other.settings.nu, "pull_off_max_rel_diff": max(po, default=float("nan")),
            "functions_max_rel_diff": max(fun)}


def _jkr_edge(a, arrays) -> dict:
    """The tau = 0 row against the exact sphere: K = 2a, K' = 2, delta_1, F_1 (Sneddon)."""
    exact = {"K": 2.0 * a, "dK_da": np.full(a.size, 2.0), "delta1": ref.sneddon_delta(a, 1.0),
             "F1": ref.sneddon_force_from_a(a, 1.0, 1.0)}
    return {q: float(np.abs(arrays[q][0] / exact[q] - 1).max()) for q in QUANTITIES}


def group_attrs(group: dict, res: dict, taus, a, arrays) -> dict:
    """HDF5 attributes of one adhesive group (see :mod:`afmfit.forcetable.adhesive`)."""
    chk = res["checks"]
    return {"nu": group["nu"], "contact": group["contact"],
            "nu_independent": group["nu_independent"],
            "content_hash": adhesive_hash(taus, a, arrays), "a_max": A_MAX,
            "check_max_error": max(chk["max_rel_error"].values()),
            "jkr_edge_error": max(chk["jkr_edge_error"].values()),
            "checks": json.dumps(chk),
            "settings": json.dumps({"solver": group["settings"], "n_a": int(a.size)}),
            "build_s": res["build_s"]}
