"""The baselines of many segments at once: :func:`~afmfit.curves.preprocess.fit_baseline`'s
iterations (window fit ↔ contact estimate) run over the segments' points concatenated.

Each iteration's array work — the window's sums, the residuals, the first maximum, the last
point below a threshold, the first point past the margin — is one numpy call for every
segment still iterating; a sum over one segment's points is an ``np.add.reduceat`` over its own
stretch, a search a ``maximum``/``minimum.reduceat`` of indices, so a segment's baseline is
the same to the last bit whatever segments share the call (a batch of one included:
:meth:`BaselineRequest.solve`). The decisions between (window moved, cycle, tilt kept) are
:func:`fit_baseline`'s, in Python floats, segment by segment. The sums differ from the
reference's pairwise ``ndarray.sum`` in rounding only: the same windows, methods and contact
indices on every curve of tests/data and the shipped samples, the line and σ to ~1e-12
(tests/test_baseline_many.py). Segments of fewer than 3 points, or with non-finite values,
and the rare adhesion well before the contact estimate (a running mean) take the
reference's own code.

Why: a segment's baseline was ~40 numpy calls an iteration on arrays of a few hundred to a few
thousand points, 10 % of a JPK curve's fit (benchmarks/stage_costs.py). SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from afmfit.curves import preprocess as pp
from afmfit.curves.robust import median

__all__ = ["BaselineRequest", "fit_baseline_many"]


@dataclass(frozen=True)
class BaselineRequest:
    """One segment's :func:`~afmfit.curves.preprocess.fit_baseline` arguments: position `x`
    [m] and `force` [N] from far to near, `tilt`, `limit` (see there)."""

    x: np.ndarray
    force: np.ndarray
    tilt: bool = True
    limit: int | None = None

    def solve(self) -> pp.Baseline:
        """This segment's baseline alone (a batch of one)."""
        return fit_baseline_many([self])[0]


def fit_baseline_many(requests) -> list:
    """:func:`~afmfit.curves.preprocess.fit_baseline` of many segments.

    Parameters
    ----------
    requests : sequence of BaselineRequest

    Returns
    -------
    list of Baseline
        One per request, in order.
    """
    requests = list(requests)
    out: list = [None] * len(requests)
    batch = []
    for i, rq in enumerate(requests):
        x = np.asarray(rq.x, dtype=float)
        f = np.asarray(rq.force, dtype=float)
        if x.size < 3 or x.size != f.size or not (np.isfinite(x).all() and np.isfinite(f).all()):
            out[i] = pp.fit_baseline(x, f, tilt=rq.tilt, limit=rq.limit)
        else:
            batch.append((i, x, f, rq))
    if batch:
        with np.errstate(all="ignore"):
            for (i, *_), base in zip(batch, _Batch(batch).fit(), strict=True):
                out[i] = base
    return out


class _Segment:
    """One segment's iteration state (Python scalars)."""

    __slots__ = ("n", "cap", "tilt", "dx", "m", "seen", "it", "contact", "converged",
                 "done", "line")

    def __init__(self, n, cap, tilt, dx, m):
        self.n, self.cap, self.tilt, self.dx, self.m = n, cap, tilt, dx, m
        self.seen: dict[int, int] = {}
        self.it = 0
        self.contact = None
        self.converged = False
        self.done = False
        self.line = None  # (a, b, s, se, signif, method) of the window m


class _Batch:
    """The segments concatenated: `x`, `f`, `off` (first point), `n`, `local` (each point's
    index in its segment)."""

    def __init__(self, batch):
        xs = [x for _, x, _, _ in batch]
        self.rqs = [rq for *_, rq in batch]
        self.n = np.array([x.size for x in xs])
        self.off = np.concatenate(([0], np.cumsum(self.n)[:-1]))
        self.x = np.concatenate(xs)
        self.f = np.concatenate([f for _, _, f, _ in batch])
        self.local = np.arange(self.x.size) - np.repeat(self.off, self.n)
        self.K = self.n.size

    def per_point(self, v):
        return np.repeat(np.asarray(v), self.n)

    def window_sums(self, m, *columns):
        """Each column's sum over each segment's first `m` points, shape (columns, K)."""
        idx = np.empty(2 * self.K, dtype=np.intp)
        idx[0::2], idx[1::2] = self.off, self.off + m
        P = np.zeros((len(columns), self.x.size + 1))
        P[:, :-1] = columns
        return np.add.reduceat(P, idx, axis=1)[:, ::2]

    def first_index(self, mask):
        """Per segment the first local index where `mask` holds, or -1."""
        got = np.minimum.reduceat(np.where(mask, self.local, self.x.size), self.off)
        return np.where(got < self.x.size, got, -1)

    def last_index(self, mask):
        """Per segment the last local index where `mask` holds, or -1."""
        return np.maximum.reduceat(np.where(mask, self.local, -1), self.off)

    # ---- the steps of fit_baseline ----------------------------------------------------
    def fit(self) -> list:
        segs = self._start()
        while True:
            live = [k for k, s in enumerate(segs) if not s.done]
            if not live:
                break
            self._iterate(segs)
        return [self._result(s) for s in segs]

    def _start(self) -> list:
        """:func:`~afmfit.curves.preprocess._initial_window`, the cap and the point spacing."""
        x, f, n = self.x, self.f, self.n
        fmax = np.maximum.reduceat(f, self.off)
        imax = self.first_index(f == self.per_point(fmax))
        levels = [median(f[o:o + max(3, int(k) // 20)]) for o, k in zip(self.off, n, strict=True)]
        rise = fmax - np.array(levels)
        below = self.last_index((self.local <= self.per_point(imax))
                                & (f - self.per_point(levels) <= 0.1 * self.per_point(rise)))
        spacing = [median(np.abs(np.diff(x[o:o + k])), overwrite=True)
                   for o, k in zip(self.off, n, strict=True)]
        segs = []
        for k, rq in enumerate(self.rqs):
            nk = int(n[k])
            cap = nk if rq.limit is None else max(1, min(int(rq.limit), nk))
            if not float(rise[k]) > 0:
                m0 = nk
            else:
                knee = int(below[k]) + 1 if below[k] >= 0 else 0
                m0 = int(0.8 * knee)
            m = min(max(m0, min(pp.MIN_BASELINE_POINTS, nk)), cap)
            segs.append(_Segment(nk, cap, rq.tilt, spacing[k], m))
        return segs

    def _lines(self, segs, which) -> None:
        """:func:`~afmfit.curves.preprocess._window_fit` of segments `which` on their
        windows (every segment's sums are made; only theirs are kept)."""
        m = np.array([s.m for s in segs])
        x, f = self.x, self.f
        sx, sf = self.window_sums(m, x, f)
        xm, fm = sx / m, sf / m
        dx, df = x - self.per_point(xm), f - self.per_point(fm)
        sxx, sxf, sff = self.window_sums(m, dx * dx, dx * df, df * df)
        xm, fm, sxx, sxf, sff = (v.tolist() for v in (xm, fm, sxx, sxf, sff))
        a_all = [sxf[k] / sxx[k] if m[k] >= 3 and sxx[k] > 0 else 0.0 for k in range(self.K)]
        res = df - self.per_point(a_all) * dx
        srr, = self.window_sums(m, res * res)
        srr = srr.tolist()
        for k in which:
            mk, a = int(m[k]), a_all[k]
            s_line = math.sqrt(srr[k] / max(mk - 2, 1))
            se = s_line / math.sqrt(sxx[k]) if sxx[k] > 0 else math.inf
            if se > 0:
                signif = abs(a) / se
            else:
                signif = math.inf if a != 0 else 0.0
            if segs[k].tilt and signif > pp.TILT_SIGNIFICANCE:
                segs[k].line = (a, fm[k] - a * xm[k], s_line, se, signif, "offset+tilt")
            else:
                s_off = math.sqrt(sff[k] / (mk - 1)) if mk > 1 else 0.0
                segs[k].line = (0.0, fm[k], s_off, se, signif, "offset")

    def _iterate(self, segs) -> None:
        """One pass of the loop of :func:`~afmfit.curves.preprocess.fit_baseline` for the
        segments still iterating."""
        live = [k for k, s in enumerate(segs) if not s.done]
        for k in live:
            segs[k].it += 1
            segs[k].seen[segs[k].m] = segs[k].it
        self._lines(segs, live)
        a = [s.line[0] if s.line else 0.0 for s in segs]
        b = [s.line[1] if s.line else 0.0 for s in segs]
        sigma = [max(s.line[2], 1e-300) if s.line else 1.0 for s in segs]
        est = self._contact_estimates(a, b, sigma)
        x = self.x
        for k in live:
            s = segs[k]
            e = est[k]
            if e is None:
                s.contact, new_m = None, s.cap
            else:
                c, dep, start = e
                o = int(self.off[k])
                s.contact = c
                rise = abs(float(x[o + c] - x[o + dep]))
                margin = max(pp.MARGIN_FACTOR * rise, 3.0 * s.dx)
                edge = float(x[o + start]) + margin  # x decreases toward the sample
                beyond = np.flatnonzero(x[o:o + start + 1] <= edge)
                new_m = int(beyond[0]) if beyond.size else start
                new_m = min(new_m, max(start - 3, 0))
            new_m = min(max(new_m, min(pp.MIN_BASELINE_POINTS, s.n)), s.cap)
            if new_m == s.m:
                s.converged = s.done = True
            elif new_m in s.seen:  # a cycle: settle on the shorter window
                s.m = min(s.m, new_m)
                s.line = None  # refitted on it below
                s.done = True
            elif s.it >= pp.MAX_BASELINE_ITERATIONS:
                s.m = new_m
                s.line = None
                s.done = True
            else:
                s.m = new_m
        redo = [k for k in live if segs[k].line is None]
        if redo:
            self._lines(segs, redo)

    def _contact_estimates(self, a, b, sigma) -> list:
        """:func:`~afmfit.curves.preprocess._contact_estimate` of every segment."""
        x, f = self.x, self.f
        resid = f - (self.per_point(a) * x + self.per_point(b))
        thr = pp.BASELINE_THRESHOLD_SIGMA * np.array(sigma)
        rmax = np.maximum.reduceat(resid, self.off)
        imax = self.first_index(resid == self.per_point(rmax))
        upto = self.local <= self.per_point(imax)
        below = self.last_index(upto & (resid <= self.per_point(thr)))
        dep = below + 1
        near = self.last_index((self.local < self.per_point(dep))
                               & (resid <= self.per_point(sigma)))
        c = np.maximum(near, 0)
        low = np.minimum.reduceat(np.where(self.local < self.per_point(c), resid, np.inf),
                                  self.off)
        out = []
        for k in range(self.K):
            if not float(rmax[k]) > float(thr[k]):
                out.append(None)
                continue
            ck = int(c[k])
            if ck >= 5 and float(low[k]) < -float(thr[k]):  # an adhesion well: the reference
                o = int(self.off[k])
                seg = resid[o:o + int(self.n[k])]
                out.append(pp._contact_estimate(x[o:o + int(self.n[k])], seg, sigma[k],
                                                pp.BASELINE_THRESHOLD_SIGMA))
                continue
            out.append((ck, int(dep[k]), ck))
        return out

    @staticmethod
    def _result(s: _Segment) -> pp.Baseline:
        a, b, sd, se, signif, method = s.line
        m, contact, tilt = s.m, s.contact, s.tilt
        if not tilt:
            why = "offset only: tilt correction switched off"
        elif method == "offset+tilt":
            why = (f"tilt corrected: slope {a:.3g} N/m is {signif:.3g} standard errors from 0 "
                   f"(> {pp.TILT_SIGNIFICANCE:g})")
        else:
            why = (f"offset only: the slope is {signif:.3g} standard errors from 0 "
                   f"(<= {pp.TILT_SIGNIFICANCE:g}), not determined against the noise")
        if contact is None:
            why += "; no departure from the baseline found: the window is the whole segment"
        if m < pp.MIN_BASELINE_POINTS:
            why += f"; short baseline ({m} points)"
        if contact is not None and contact < m:
            why += (f"; the contact estimate (point {contact}) lies inside the {m}-point "
                    "minimum window: this segment has no usable baseline")
        if not s.converged:
            why += f"; the window did not settle in {s.it} iterations (the shorter one kept)"
        return pp.Baseline(a, b, sd, m, method=method, reason=why, contact_index=contact,
                           slope_se_N_per_m=se, tilt_significance=signif, iterations=s.it,
                           converged=s.converged)
