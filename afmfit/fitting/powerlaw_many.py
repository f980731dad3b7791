"""The power law ``F = a δ^b`` of many curves in one pass of numpy calls.

What :func:`afmfit.fitting.fits.powerlaw` (the reference, curve by curve) gives each curve,
computed for a batch of curves at once: their points concatenated, every per-curve sum an
``np.add.reduceat`` over the curve's own stretch of the arrays. A sum over one curve's points
is therefore the same to the last bit whatever curves share the batch (``reduceat`` reduces
each stretch on its own), so a curve's row does not depend on its neighbours: a curve fitted
alone (:class:`PowerLawRequest` ``.solve()``, a batch of one) gets the bits it gets in any
batch of :func:`afmfit.fitting.many.fit_many` (tests/test_powerlaw_many.py).

The steps are those of the reference: the fit in scaled variables by variable projection
(Newton in b, :func:`afmfit.reference_powerlaw._variable_projection`) from the log-log line,
the sandwich standard errors of its residuals in the order measured
(:func:`afmfit.fitting.intervals.sandwich_covariance`: HC1, or prewhitened Newey–West when the
residuals are correlated) and the contact point's error (a and b re-fitted at the contact ±
its standard error, half the change added in quadrature). The sums differ from the
reference's BLAS dot products in their rounding only: a and b agree to ~1e-12, their errors to
~1e-9 (tests/test_powerlaw_many.py, on real curves). A curve whose Newton iterations do not
settle, or whose normal matrix is singular or not finite, is handed to the reference, which
falls back to Levenberg–Marquardt: the batch never decides what the reference would not.

Why: a curve's power law was ~280 numpy and builtin calls of arrays of ~100 points (0.3–0.5 ms,
10 % of a curve's fit); the arithmetic is a few percent of that (benchmarks/stage_costs.py).
SI units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from afmfit import reference
from afmfit.errors import InputError

from .intervals import HAC_RHO_MAX

__all__ = ["PowerLawRequest", "powerlaw_many"]

#: Newton steps of the variable projection before a curve is handed to the reference
_VP_MAX_ITER = 40


@dataclass(frozen=True)
class PowerLawRequest:
    """One curve's power law as :func:`powerlaw_many` takes it: what the curve's fit, run as
    steps, hands over (see :mod:`afmfit.fitting.steps`).

    `delta`: the depth ``z0 − z`` of every point of the segment [m], `f` its force [N];
    `delta_max` the deepest δ fitted [m]; `contact_se_m` the contact point's standard error
    [m] (None or not > 0: no contact error); `label` names the curve in errors.
    """

    delta: np.ndarray
    f: np.ndarray
    delta_max: float
    contact_se_m: float | None
    label: str

    def solve(self):
        """This curve's power law alone: ``(PowerLawFit, δ_max used [m])``; raises what
        :func:`afmfit.fitting.fits.powerlaw` raises."""
        got = powerlaw_many([self])[0]
        if isinstance(got, Exception):
            raise got
        return got


def powerlaw_many(requests) -> list:
    """The power laws of many curves.

    Parameters
    ----------
    requests : sequence of PowerLawRequest

    Returns
    -------
    list
        Per request ``(afmfit.reference.PowerLawFit, δ_max used [m])``, or the exception
        (InputError: fewer than 3 usable points; what the reference raised) in its place.
    """
    with np.errstate(all="ignore"):
        return _powerlaw_many(list(requests))


class _Windows:
    """Several curves' fit windows concatenated: `delta` [m], `f` [N] and the scaled
    ``x = δ/δ_max``, ``y = F/max|F|``, ``ln x``; `off` the start of each curve's points,
    `n` their numbers, `d0`, `f0` the scales."""

    def __init__(self, deltas, fs):
        self.n = np.array([d.size for d in deltas])
        self.off = np.concatenate(([0], np.cumsum(self.n)[:-1]))
        self.delta = np.concatenate(deltas)
        self.f = np.concatenate(fs)
        self.d0 = np.maximum.reduceat(self.delta, self.off)
        self.f0 = np.maximum.reduceat(np.abs(self.f), self.off)
        self.x = self.delta / self.per_point(self.d0)
        self.y = self.f / self.per_point(self.f0)
        self.lx = np.log(self.x)

    def per_point(self, v):
        return np.repeat(v, self.n)

    def sums(self, *columns):
        """Each column's sum over each curve's points: shape (len(columns), curves)."""
        return np.add.reduceat(np.array(columns), self.off, axis=1)


def _powerlaw_many(requests: list) -> list:
    out: list = [None] * len(requests)
    main_d, main_f = [], []
    todo = []  # indices of the requests fitted
    sides = {}  # request index -> its windows with the contact at z0 - se, z0 + se
    for i, rq in enumerate(requests):
        delta, f, dmax = rq.delta, rq.f, float(rq.delta_max)
        m = (delta > 0) & (delta <= dmax)
        n_in = int(m.sum())
        if n_in < 3:
            out[i] = InputError(
                f"{rq.label}: only {n_in} points with 0 < δ ≤ {dmax:.3g} m for the power law; "
                "need at least 3")
            continue
        if int((m & (f > 0)).sum()) < 3:
            out[i] = InputError(f"{rq.label}: fewer than 3 points with a positive force in "
                                f"0 < δ ≤ {dmax:.3g} m for the power law")
            continue
        todo.append(i)
        main_d.append(delta[m])
        main_f.append(f[m])
        se = rq.contact_se_m
        if se is None or not (math.isfinite(se) and se > 0):
            continue
        pair = []
        for dl in (delta - se, delta + se):  # δ with the contact at z0 - se, z0 + se
            ms = (dl > 0) & (dl <= dmax)
            if int((ms & (f > 0)).sum()) < 3:
                break
            pair.append((dl[ms], f[ms]))
        if len(pair) == 2:
            sides[i] = pair
    if not todo:
        return out
    win = _Windows(main_d, main_f)
    fits = _main_fits(win)
    robust = _robust_se(win, fits)
    done = {}
    for j, i in enumerate(todo):
        fit = fits[j]
        if fit is None:  # the reference: its Levenberg–Marquardt, or its exception
            try:
                fit = _reference_fit(main_d[j], main_f[j])
            except Exception as exc:  # noqa: BLE001 - what the reference raises, alone
                out[i] = exc
                continue
        elif robust[j] is not None:
            fit = fit._replace(se_a=robust[j][0], se_b=robust[j][1])
        done[i] = fit
        out[i] = (fit, float(main_d[j].max()))
    sided = [i for i in todo if i in sides and i in done]
    if sided:
        refits = _refits([w for i in sided for w in sides[i]],
                         np.repeat([done[i].b for i in sided], 2))
        for k, i in enumerate(sided):
            lo, hi = refits[2 * k], refits[2 * k + 1]
            if lo is None or hi is None:
                continue
            fit = done[i]
            da, db = 0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1])
            if not (math.isfinite(da) and math.isfinite(db)):
                continue
            fit = fit._replace(se_a=math.hypot(fit.se_a, da), se_b=math.hypot(fit.se_b, db))
            out[i] = (fit, out[i][1])
    return out


def _reference_fit(delta, f):
    """The reference's fit and its sandwich errors (:func:`afmfit.fitting.fits.powerlaw`
    without the contact error), for a curve the batch hands over."""
    from .fits import _robust_errors

    return _robust_errors(reference.powerlaw_fit(delta, f), delta, f)


def _newton_terms(N, D, N1, D1h, N2, D2a, D2b):
    """(d1, d2): the first two b-derivatives of φ = N²/D, the part of |y|² the fit at b
    explains, from the sums of :func:`_vp` (N = x^b·y, D = x^b·x^b, N1, D1/2, N2, and D2/2
    in two parts). Operators only: floats and arrays of them give the same bits."""
    D1 = 2.0 * D1h
    D2 = 2.0 * (D2a + D2b)
    DD = D * D
    d1 = 2.0 * N * N1 / D - N * N * D1 / DD
    d2 = (2.0 * N1 * N1 / D + 2.0 * N * N2 / D - 4.0 * N * N1 * D1 / DD
          - N * N * D2 / DD + 2.0 * N * N * D1 * D1 / (DD * D))
    return d1, d2


def _vp(win: _Windows, b0: np.ndarray):
    """Variable projection of every curve of `win` from its `b0`, the steps of
    :func:`afmfit.reference_powerlaw._variable_projection`: (A, b, converged) per curve, A
    and b in the scaled variables. A few curves take their Newton steps in Python floats
    (:func:`_vp_scalar`: the same operations, the same bits as in a larger batch)."""
    b = np.array(b0, dtype=float)
    x, y, lx = win.x, win.y, win.lx
    lx2 = lx * lx
    cols = np.empty((7, x.size))
    u, lu, ul2 = np.empty(x.size), np.empty(x.size), np.empty(x.size)

    def sums(b):
        np.power(x, win.per_point(b), out=u)
        np.multiply(u, lx, out=lu)
        np.multiply(u, lx2, out=ul2)
        for k, (p, q) in enumerate(((u, y), (u, u), (lu, y), (lu, u), (ul2, y), (ul2, u),
                                    (lu, lu))):
            np.multiply(p, q, out=cols[k])
        return np.add.reduceat(cols, win.off, axis=1)

    if b.size <= _SCALAR_CURVES:
        return _vp_scalar(sums, b)
    live = np.isfinite(b)
    ok = np.zeros(b.size, dtype=bool)
    for _ in range(_VP_MAX_ITER):
        if not live.any():
            break
        N, D, N1, D1h, N2, D2a, D2b = sums(b)
        d1, d2 = _newton_terms(N, D, N1, D1h, N2, D2a, D2b)
        live &= (D > 0) & (N > 0) & (d2 < 0) & np.isfinite(d1)
        step = np.minimum(np.maximum(-d1 / d2, -0.5), 0.5)
        b = np.where(live, b + step, b)
        live &= (b >= -50.0) & (b <= 50.0)
        settled = live & (np.abs(step) <= 1e-13 * np.maximum(np.abs(b), 1e-300))
        ok |= settled
        live &= ~settled
    S = sums(b)
    return S[0] / S[1], b, ok


#: batches of at most this many curves take their Newton steps in Python floats (fewer calls
#: than numpy's on arrays this short; the same operations, so the same bits)
_SCALAR_CURVES = 4


def _vp_scalar(sums, b: np.ndarray):
    """:func:`_vp` of a few curves, their Newton steps in Python floats."""
    bs = b.tolist()
    live = [math.isfinite(v) for v in bs]
    ok = [False] * len(bs)
    for _ in range(_VP_MAX_ITER):
        if not any(live):
            break
        S = sums(np.array(bs)).T.tolist()
        for k, (N, D, N1, D1h, N2, D2a, D2b) in enumerate(S):
            if not live[k]:
                continue
            live[k] = False
            if not (D > 0 and N > 0):
                continue
            d1, d2 = _newton_terms(N, D, N1, D1h, N2, D2a, D2b)
            if not (d2 < 0 and math.isfinite(d1)):
                continue
            step = min(max(-d1 / d2, -0.5), 0.5)
            bs[k] += step
            if not -50.0 <= bs[k] <= 50.0:
                continue
            if abs(step) <= 1e-13 * max(abs(bs[k]), 1e-300):
                ok[k] = True
                continue
            live[k] = True
    b = np.array(bs)
    S = sums(b)
    return S[0] / S[1], b, np.array(ok)


def _main_fits(win: _Windows) -> list:
    """Each curve's :func:`afmfit.reference.powerlaw_fit` (a, b and their independent-error
    standard errors), or None where the batch cannot settle it."""
    # the start: the log-log line through the points of positive force
    pos = win.y > 0
    u = np.where(pos, win.lx, 0.0)
    v = np.where(pos, np.log(np.where(pos, win.y, 1.0)), 0.0)
    n_pos, su, sv = win.sums(pos.astype(float), u, v)
    du = np.where(pos, u - win.per_point(su / n_pos), 0.0)
    dv = np.where(pos, v - win.per_point(sv / n_pos), 0.0)
    suu, suv = win.sums(du * du, du * dv)
    A, b, ok = _vp(win, suv / suu)
    # the independent-error covariance of (A, b) in the scaled variables, as the reference
    xb = win.x ** win.per_point(b)
    r = win.per_point(A) * xb - win.y
    sxx, sxl, sll, rr = win.sums(xb * xb, xb * xb * win.lx, xb * xb * win.lx * win.lx, r * r)
    h00, h01, h11 = sxx, A * sxl, A * A * sll
    det = h00 * h11 - h01 * h01
    s2 = rr / np.maximum(win.n - 2, 1)
    c00, c01, c11 = s2 * h11 / det, -s2 * h01 / det, s2 * h00 / det
    d0, f0 = win.d0, win.f0
    a = A * f0 * d0 ** (-b)
    g0, g1 = f0 * d0 ** (-b), -a * np.log(d0)
    var_a = g0 * g0 * c00 + 2.0 * g0 * g1 * c01 + g1 * g1 * c11
    ok &= (det != 0) & np.isfinite(det) & np.isfinite(A)
    return [reference.PowerLawFit(a=float(a[k]), b=float(b[k]),
                                  se_a=math.sqrt(max(float(var_a[k]), 0.0)),
                                  se_b=math.sqrt(max(float(c11[k]), 0.0)))
            if ok[k] else None for k in range(b.size)]


def _robust_se(win: _Windows, fits: list) -> list:
    """Each fit's (se(a), se(b)) from the sandwich covariance of its residuals in the order
    measured, as :func:`afmfit.fitting.fits._robust_errors` makes them; None where it keeps
    the independent-error ones (or the fit is None)."""
    K = len(fits)
    a = np.array([f.a if f is not None else np.nan for f in fits])
    b = np.array([f.b if f is not None else np.nan for f in fits])
    use = np.isfinite(a) & np.isfinite(b) & (a > 0)
    if not use.any():
        return [None] * K
    delta, f, n = win.delta, win.f, win.n
    xb = delta ** win.per_point(np.where(use, b, 1.0))
    J0 = xb
    J1 = win.per_point(a) * xb * np.log(delta)
    r = win.per_point(a) * xb - f
    h00, h01, h11 = win.sums(J0 * J0, J0 * J1, J1 * J1)
    H = _sym2(h00, h01, h11)
    use &= np.isfinite(H).all(axis=(1, 2))
    H = np.where(use[:, None, None], H, np.eye(2))
    try:
        U, sv, Vt = np.linalg.svd(H)
    except np.linalg.LinAlgError:
        return [None] * K
    keep = sv > 1e-15 * sv[:, :1]
    inv_sv = np.where(keep, 1.0 / np.where(keep, sv, 1.0), 0.0)
    pinv = np.einsum("kji,kj,klj->kil", Vt, inv_sv, U)  # Σ_j v_j u_jᵀ / s_j
    G0, G1 = J0 * r, J1 * r
    rr, = win.sums(r * r)
    rho = np.where((n >= 3) & (rr > 0),
                   _lag_sums(win, [(r, r)], 1)[0] / np.where(rr > 0, rr, 1.0), 0.0)
    rho = np.minimum(rho, HAC_RHO_MAX)
    white = (n >= 4) & (rho > 2.0 / np.sqrt(n))
    m00, m01, m11 = win.sums(G0 * G0, G0 * G1, G1 * G1)
    if white.any():
        w00, w01, w11 = _prewhitened_meat(win, r, G0, G1, np.where(white, rho, 0.0))
        m00, m01, m11 = (np.where(white, w, m) for w, m in
                         ((w00, m00), (w01, m01), (w11, m11)))
    meat = _sym2(m00, m01, m11)
    dof = np.maximum(n - 2, 1)
    cov = pinv @ meat @ pinv * (n / dof)[:, None, None]
    se = np.sqrt(np.clip(np.stack([cov[:, 0, 0], cov[:, 1, 1]], -1), 0.0, None))
    use &= np.isfinite(se).all(axis=1)
    return [(float(se[k, 0]), float(se[k, 1])) if use[k] else None for k in range(K)]


def _sym2(m00, m01, m11) -> np.ndarray:
    """The symmetric 2 x 2 matrices [[m00, m01], [m01, m11]], shape (K, 2, 2)."""
    out = np.empty((m00.size, 2, 2))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = m00, m01, m01, m11
    return out


def _stretch_sums(P: np.ndarray, lo, hi) -> np.ndarray:
    """Per row of `P` (shape (rows, m + 1), its last column 0) and per curve k the sum of
    ``P[:, lo[k]:hi[k]]`` (0 where the stretch is empty): one ``reduceat`` over index pairs,
    each stretch reduced on its own (the pairs between are sums the result drops)."""
    idx = np.empty(2 * lo.size, dtype=np.intp)
    idx[0::2], idx[1::2] = lo, np.maximum(hi, lo)
    got = np.add.reduceat(P, np.minimum(idx, P.shape[1] - 1), axis=1)[:, ::2]
    return np.where(hi > lo, got, 0.0)


def _lag_sums(win, pairs, lag: int) -> np.ndarray:
    """Per curve of `win` (a :class:`_Windows` or :class:`_Sub`) and per pair (X, Y) of
    `pairs`: ``Σ_i X[i]·Y[i − lag]`` over the curve's own points (0 where it has too few);
    shape (len(pairs), curves)."""
    P = np.zeros((len(pairs), pairs[0][0].size - lag + 1))
    for k, (X, Y) in enumerate(pairs):
        np.multiply(X[lag:], Y[:-lag], out=P[k, :-1])  # P[k, j] = X[j + lag] Y[j]
    return _stretch_sums(P, win.off, win.off + win.n - lag)  # j = i - lag


def _prewhitened_meat(win: _Windows, r, G0, G1, rho):
    """(M00, M01, M11) of :func:`afmfit.fitting.intervals.sandwich_covariance`'s correlated
    branch per curve: the scores prewhitened by ρ, their Newey–West sum over
    :func:`~afmfit.fitting.intervals.hac_lags` of the prewhitened residuals, recoloured by
    1/(1 − ρ)²; the curves' second point onwards (the first has no predecessor)."""
    rho_p = win.per_point(rho)
    wr, g0, g1 = (v - rho_p * _previous(v) for v in (r, G0, G1))
    first = win.off + 1
    n1 = win.n - 1
    # the sums over each curve's points first .. last: a window of one point fewer
    sub = _Sub(win, first, n1)
    ww, = sub.sums(wr * wr)
    rho_w = np.where((n1 >= 3) & (ww > 0),
                     _lag_sums(sub, [(wr, wr)], 1)[0] / np.where(ww > 0, ww, 1.0), 0.0)
    rho_w = np.clip(rho_w, -HAC_RHO_MAX, HAC_RHO_MAX)
    alpha = 4.0 * rho_w * rho_w / (1.0 - rho_w * rho_w) ** 2
    lags = np.minimum(1.1447 * (alpha * n1) ** (1.0 / 3.0), n1 // 3).astype(int)
    lags = np.where(rho > 0, lags, 0)
    m00, m01, m11 = sub.sums(g0 * g0, g0 * g1, g1 * g1)
    for lag in range(1, int(lags.max(initial=0)) + 1):
        w = 1.0 - lag / (lags + 1.0)
        c00, c11, c01, c10 = _lag_sums(sub, [(g0, g0), (g1, g1), (g0, g1), (g1, g0)], lag)
        c01 = c01 + c10
        on = lag <= lags
        m00 = np.where(on, m00 + w * (2.0 * c00), m00)
        m01 = np.where(on, m01 + w * c01, m01)
        m11 = np.where(on, m11 + w * (2.0 * c11), m11)
    scale = (1.0 - rho) ** 2
    return m00 / scale, m01 / scale, m11 / scale


def _previous(v: np.ndarray) -> np.ndarray:
    """v shifted one point on (v[i - 1] at i; 0 at the first point, never used)."""
    out = np.empty_like(v)
    out[0] = 0.0
    out[1:] = v[:-1]
    return out


class _Sub:
    """Each curve's points `first` … its last, of a :class:`_Windows` (sums only)."""

    def __init__(self, win: _Windows, first, n):
        self.off, self.n = first, n
        self._stop = win.off + win.n

    def sums(self, *columns):
        P = np.zeros((len(columns), columns[0].size + 1))
        P[:, :-1] = columns
        return _stretch_sums(P, self.off, self._stop)


def _refits(windows, b_start) -> list:
    """(a, b) of :func:`afmfit.reference_powerlaw.powerlaw_refit` for each window (δ, F)
    from its `b_start`, the reference's fresh fit where that does not settle; None where
    neither gives one (the contact error is then left out, as the reference does)."""
    win = _Windows([d for d, _ in windows], [f for _, f in windows])
    good = (win.d0 > 0) & (win.f0 > 0)
    A, b, ok = _vp(win, np.where(good, b_start, np.nan))
    ok &= good
    a = A * win.f0 * win.d0 ** (-b)
    out = []
    for k, (d, f) in enumerate(windows):
        if ok[k]:
            out.append((float(a[k]), float(b[k])))
            continue
        try:
            out.append(tuple(reference.powerlaw_fit(d, f)[:2]))
        except (ArithmeticError, ValueError, np.linalg.LinAlgError):
            out.append(None)
    return out
