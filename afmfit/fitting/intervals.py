"""Confidence intervals of a fit: Student-t quantile, sandwich covariance, profile likelihood
and the calibration widening (the profile of t across fits: :mod:`afmfit.fitting.tprofile`).

Method: docs/method/fitting-engine.md ("Intervals"). The t factor is numpy's
(:mod:`afmfit.fitting.student_t`); scipy is imported inside the functions that need it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .schema import PARAM_KEY
from .student_t import t_quantile

#: a fitted parameter's row key (SI) in the batch's rows


def _tq(dof: int, level: float) -> float:
    """Two-sided Student-t quantile for `level` with `dof` degrees of freedom."""
    return t_quantile(max(int(dof), 1), 0.5 + 0.5 * level)


#: the largest lag-1 autocorrelation the prewhitening of :func:`sandwich_covariance` takes
#: (a variance inflation up to (1 + ρ)/(1 − ρ) ≈ 400)
HAC_RHO_MAX = 0.995


def lag1(x: np.ndarray) -> float:
    """Lag-1 autocorrelation of `x` about zero (residuals), 0 for fewer than 3 points."""
    den = float(x @ x) if x.size >= 3 else 0.0
    return float(x[1:] @ x[:-1]) / den if den > 0 else 0.0


def hac_lags(rfit: np.ndarray) -> int:
    """Bartlett lags of the Newey–West sum for residuals `rfit` in the order measured
    (Andrews 1991, AR(1) plug-in): floor(1.1447 (α n)^(1/3)), α = 4ρ²/(1 − ρ²)², at most
    n/3."""
    n = rfit.size
    rho = min(max(lag1(rfit), -HAC_RHO_MAX), HAC_RHO_MAX)
    alpha = 4.0 * rho * rho / (1.0 - rho * rho) ** 2
    return int(min(1.1447 * (alpha * n) ** (1.0 / 3.0), n // 3))


def _newey_west(G: np.ndarray, lags: int) -> np.ndarray:
    """Σ_l w_l (G_lᵀ G_0 + G_0ᵀ G_l), Bartlett weights w_l = 1 − l/(lags + 1), w_0 = 1/2."""
    meat = G.T @ G
    for lag in range(1, lags + 1):
        C = G[lag:].T @ G[:-lag]
        meat += (1.0 - lag / (lags + 1.0)) * (C + C.T)
    return meat


def sandwich_covariance(J: np.ndarray, rfit: np.ndarray, n: int, dof: int):
    """Sandwich covariance of θ from the Jacobian `J` and residuals `rfit` at the optimum, the
    points in the order measured: ``(JᵀJ)⁺ M (JᵀJ)⁺ · n/dof``.

    M is ``Jᵀ diag(r²) J`` (HC1: the noise may differ from point to point) unless the
    residuals' lag-1 autocorrelation ρ exceeds 2/√n (white noise's 95 % band). Then the noise
    of neighbouring points is correlated, as on every real curve of tests/data (its baselines:
    0.38–0.98), and M is the long-run one, prewhitened (Andrews & Monahan 1992): the scores
    G_i = J_i r_i less ρ G_{i−1}, their Newey–West sum (:func:`hac_lags`), recoloured by
    1/(1 − ρ)². With independent points assumed, the interval of E held the true E of 30.5 %
    of curves with ρ = 0.9 noise, now of 85.5 % (benchmarks/correlated_noise.py); the plain
    Newey–West sum undercovers there, its lags cut short by the window.

    Parameters
    ----------
    J : ndarray, shape (n, p)
        Residual Jacobian in θ (non-finite entries are treated as 0).
    rfit : ndarray, shape (n,)
        Scaled residuals, in the order measured.
    n, dof : int
        Number of points and degrees of freedom.

    Returns
    -------
    cov : ndarray, shape (p, p)
    cond : float
        Condition number of JᵀJ (inf when singular or not finite).
    inflation : ndarray, shape (p,)
        Each parameter's variance over the one of independent, equal errors
        (``s² (JᵀJ)⁺``, s² = Σr²/dof): how much the noise's correlation and unevenness widen
        its interval, squared.
    """
    with np.errstate(all="ignore"):
        JTJ = J.T @ J
    if not np.all(np.isfinite(JTJ)):
        # never hand NaN/inf to LAPACK (it prints to stderr): no interval from this J
        cond, pinv = np.inf, np.full(JTJ.shape, np.nan)
        J = np.where(np.isfinite(J), J, 0.0)
    else:
        try:  # one SVD for the condition number and the pseudo-inverse
            U, sv, Vt = np.linalg.svd(JTJ)
            cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
            keep = sv > 1e-15 * sv[0]
            pinv = (Vt[keep].T / sv[keep]) @ U[:, keep].T
        except np.linalg.LinAlgError:
            cond, pinv = np.inf, np.full(JTJ.shape, np.nan)
    # in contact the residual noise is (1 + S/k) x the baseline's, S = dF/dδ (the deflection
    # noise enters the tip position z = h - d too): one s² for all points would make E's
    # interval ~10 % too narrow
    G = J * rfit[:, None]
    rho = min(lag1(rfit), HAC_RHO_MAX)
    if rfit.size >= 4 and rho > 2.0 / math.sqrt(rfit.size):
        white = rfit[1:] - rho * rfit[:-1]
        meat = _newey_west(G[1:] - rho * G[:-1], hac_lags(white)) / (1.0 - rho) ** 2
    else:
        meat = G.T @ G
    cov = pinv @ meat @ pinv * (n / dof)
    with np.errstate(all="ignore"):
        iid = np.diag(pinv) * float(rfit @ rfit) / dof
        inflation = np.where(iid > 0, np.diag(cov) / iid, 1.0)
    return cov, cond, inflation


def _profile_interval(prob, theta, j, lb, ub, rss_min, thresh, h0, max_expand=12):
    """Profile-likelihood limits of θ_j: where RSS_prof(θ_j) − RSS_min = thresh (scaled)."""
    from scipy.optimize import brentq

    notes: list[str] = []
    cache = {"theta": theta.copy()}

    def g(v):
        th0 = cache["theta"].copy()
        th0[j] = v
        th, cost, _ = prob.solve(th0, lb, ub, hold=(j,), tol=1e-9)
        cache["theta"] = th
        return 2.0 * cost - rss_min - thresh

    limits = []
    for sign in (-1.0, 1.0):
        cache["theta"] = theta.copy()
        a, h = theta[j], h0
        b = None
        for _ in range(max_expand):
            v = theta[j] + sign * h
            if v <= lb[j] or v >= ub[j]:
                v = lb[j] if sign < 0 else ub[j]
                if g(v) < 0:
                    notes.append("profile interval reaches the parameter bound")
                    limits.append(v)
                    b = None
                    break
                b = v
                break
            if g(v) > 0:
                b = v
                break
            a = v
            h *= 2.0
        else:
            notes.append("profile interval: no crossing found; open-ended")
            limits.append(theta[j] + sign * h)
            continue
        if b is None:
            continue
        cache["theta"] = theta.copy()
        lo_, hi_ = sorted((a, b))
        root = brentq(g, lo_, hi_, xtol=1e-4 * h0, rtol=1e-10) if lo_ != hi_ else lo_
        limits.append(root)
    return min(limits), max(limits), notes


def calibration_intervals(prepared, model, res, solve, fixed, settings, window):
    """Propagate the calibration errors (force scale, tip radius) into the intervals of `res`.

    Each solved parameter is re-fitted (contact held) with the force scaled by 1 % and r by
    1 %; the sensitivities of ln p times the relative errors (``k_err`` and ``invols_err`` in
    quadrature for the force, ``r_err``) are added in quadrature to the statistical standard
    error in log space, and the interval of `res` is widened by that factor.

    Parameters
    ----------
    prepared : Prepared
        The curve.
    model : ForceModel or callable
        The main fit's force model.
    res : FitResult
        The main fit's result (its values, bounds and intervals; read, not changed).
    solve : list of str
        The parameters reported.
    fixed : dict
        The fixed model parameters.
    settings : dict
        The batch settings (``k_err``, ``invols_err``, ``r_err``: relative errors).
    window : dict
        ``delta_max``, ``delta_min`` [m].

    Returns
    -------
    info : dict or None
        Sensitivities, errors and widening per parameter; None without calibration errors.
    widened : dict
        The widened intervals by row key (``"interval_E_Pa"``...), to replace `res`'s.
    """
    from .modelfit import fit_model  # modelfit imports this module

    eF = math.hypot(settings.get("k_err") or 0.0, settings.get("invols_err") or 0.0)
    er = settings.get("r_err") or 0.0
    if eF == 0 and er == 0:
        return None, {}
    h = 0.01
    start = {p: getattr(res, PARAM_KEY[p]) for p in solve}
    if any(v is None for v in start.values()):
        return None, {}
    # from the main fit, within its bounds
    bnd = {p: tuple(v) for p, v in (res.fit_bounds or {}).items() if p in start}
    base = fit_model(prepared, model, start, fixed, contact_point_m=res.contact_point_m,
                       bounds=bnd or None, **window)
    out = {"force_scale_rel_err": eF, "r_rel_err": er, "method": "refit (contact held), "
           "1 % steps; added in quadrature in log space", "parameters": {}}
    scaled = dataclasses.replace(prepared, force_N=prepared.force_N * (1 + h))
    fF = fit_model(scaled, model, start, fixed, contact_point_m=res.contact_point_m,
                     bounds=bnd or None, **window)
    fr = None
    if er and "r" in fixed:
        fixed_r = dict(fixed, r=fixed["r"] * (1 + h))
        fr = fit_model(prepared, model, start, fixed_r, contact_point_m=res.contact_point_m,
                         bounds=bnd or None, **window)
    q = _tq(max(res.n_points - len(solve) - 1, 1), 0.95)
    widened = {}
    for p in solve:
        v0 = base.values[p]
        sF = math.log(fF.values[p] / v0) / math.log1p(h)
        sr = math.log(fr.values[p] / v0) / math.log1p(h) if fr is not None else 0.0
        cal = math.hypot(sF * eF, sr * er)
        key = "interval_" + PARAM_KEY[p]
        iv = getattr(res, key)
        v = getattr(res, PARAM_KEY[p])
        info = {"S_force": sF, "S_r": sr, "se_log_calibration": cal}
        if iv and iv[0] and iv[0] > 0 and v:
            se_stat = math.log(iv[1] / iv[0]) / (2 * q)
            se_tot = math.hypot(se_stat, cal)
            w = se_tot / se_stat if se_stat > 0 else 1.0
            new = [float(v * (iv[0] / v) ** w), float(v * (iv[1] / v) ** w)]
            info.update(se_log_statistical=se_stat, interval_statistical=list(iv),
                        widening=w)
            widened[key] = new
        out["parameters"][p] = info
    return out, widened


