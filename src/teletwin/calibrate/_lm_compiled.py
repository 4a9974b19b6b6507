"""The compiled Marquardt start of a pose-only point calibration (numba), imported on first use.

Kept apart from :mod:`~teletwin.calibrate.lm` so that importing it stays cheap (numba's own
import is ~0.5 s) and so that numba caches the machine code on disk (``cache=True`` caches
module-level functions only). :func:`marquardt` is
:func:`teletwin.calibrate.lm.levenberg_marquardt` step for step (the same damping, trust
region, IRLS weights and stopping rules) on the whitened point residuals of
:class:`teletwin.calibrate.model.MeasurementModel`, with the pixels and their Jacobian from
the edge calibration's projection loop (:func:`teletwin.calibrate._edges_compiled.project`,
Oyama eqs. 6-8): for a dozen points and six parameters the numpy calls of the Python loop
cost ~30 × its arithmetic.
"""

from __future__ import annotations

import numba
import numpy as np

from teletwin.calibrate._edges_compiled import (
    COST_BELOW_FTOL,
    ITERATION_LIMIT,
    NOT_FINITE,
    STEP_BELOW_XTOL,
    project,
    stop_without_step,
)

njit = numba.njit(cache=True, nogil=True)

# Why marquardt stopped (teletwin.calibrate.lm turns these into words).


@njit
def residuals(local, frame, cam, nominal, columns, Rc, tc, intr, dist, y, sigma_px, x,
              jacobian, uv, Jp, r, J):  # fmt: skip
    # Whitened residuals r (2M,) = (y − π(x)) / σ, u and v of each point in turn (Oyama
    # eq. 3's W^½), and, if jacobian, J (2M, n) = −∂π/∂x / σ. Frame f's pose: nominal[f]
    # with x[columns[f, k]] in the estimated slots.
    poses = nominal.copy()
    for f in range(nominal.shape[0]):
        for k in range(6):
            if columns[f, k] >= 0:
                poses[f, k] = x[columns[f, k]]
    n = x.shape[0]
    if jacobian:
        Jp[:, :, :] = 0.0
    project(local, frame, cam, poses, columns, Rc, tc, intr, dist, n, jacobian, uv, Jp)
    for i in range(local.shape[0]):
        r[2 * i] = (y[i, 0] - uv[i, 0]) / sigma_px[i]
        r[2 * i + 1] = (y[i, 1] - uv[i, 1]) / sigma_px[i]
        if jacobian:
            inv = 1.0 / sigma_px[i]
            for j in range(n):
                J[2 * i, j] = -(Jp[i, 0, j] * inv)
                J[2 * i + 1, j] = -(Jp[i, 1, j] * inv)


@njit
def _weights(r, robust, scale, w):
    # lm.robust_weights: Cauchy w = 1 / (1 + (e / scale)²) per (u, v) pair, or ones.
    for i in range(r.shape[0] // 2):
        if robust:
            e2 = r[2 * i] ** 2 + r[2 * i + 1] ** 2
            w[2 * i] = w[2 * i + 1] = 1.0 / (1.0 + e2 / scale**2)
        else:
            w[2 * i] = w[2 * i + 1] = 1.0


@njit
def marquardt(local, frame, cam, nominal, columns, Rc, tc, intr, dist, y, sigma_px, x_start,
              h, robust, scale, bounded, max_step, max_iterations, xtol, ftol):  # fmt: skip
    # lm.levenberg_marquardt with the analytic Jacobian, step for step: returns (x, cost,
    # residuals, iterations, evaluations, why it stopped).
    m, n = 2 * local.shape[0], x_start.shape[0]
    uv = np.empty((local.shape[0], 2))
    Jp = np.empty((local.shape[0], 2, n))
    J = np.empty((m, n))
    r = np.empty(m)
    r_new = np.empty(m)
    w = np.empty(m)
    w_new = np.empty(m)
    A = np.empty((n, n))
    g = np.empty(n)
    x = x_start.copy()
    args = (local, frame, cam, nominal, columns, Rc, tc, intr, dist, y, sigma_px)
    residuals(*args, x, False, uv, Jp, r, J)
    evals = 1
    if not np.all(np.isfinite(r)):
        return x, np.inf, r, 0, evals, NOT_FINITE
    _weights(r, robust, scale, w)
    cost = float(np.sum(w * r * r))
    lam, nu = 1e-3, 2.0
    typical = np.maximum(h / 1e-7, np.abs(x))
    status = ITERATION_LIMIT
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 — `it` is returned
        residuals(*args, x, True, uv, Jp, r_new, J)  # r_new: the same r, unused
        evals += 1
        # A = JᵀWJ, g = JᵀWr with the current IRLS weights.
        for a in range(n):
            s = 0.0
            for i in range(m):
                s += J[i, a] * w[i] * r[i]
            g[a] = s
            for b in range(a, n):
                s = 0.0
                for i in range(m):
                    s += J[i, a] * w[i] * J[i, b]
                A[a, b] = A[b, a] = s
        diag = np.maximum(np.diag(A).copy(), 1e-12)
        improved = False
        while lam < 1e16:
            # (JᵀWJ + λ diag(JᵀWJ)) Δx = −JᵀWr (Marquardt's scaling).
            damped = A.copy()
            for j in range(n):
                damped[j, j] += lam * diag[j]
            try:
                dx = np.linalg.solve(damped, -g)
            except Exception:  # numba's LinAlgError: a singular system
                lam *= nu
                nu *= 2.0
                continue
            if bounded:
                dx = dx / max(1.0, float(np.max(np.abs(dx) / max_step)))
            x_new = x + dx
            residuals(*args, x_new, False, uv, Jp, r_new, J)
            evals += 1
            if np.all(np.isfinite(r_new)):
                _weights(r_new, robust, scale, w_new)
                # Compared with the current weights so the step acceptance is consistent.
                cost_new_same_w = float(np.sum(w * r_new * r_new))
                if cost_new_same_w < cost:
                    rel = (cost - cost_new_same_w) / max(cost, 1e-300)
                    x = x_new
                    r[:] = r_new
                    w[:] = w_new
                    cost = float(np.sum(w * r * r))
                    lam = max(lam / 3.0, 1e-12)
                    nu = 2.0
                    improved = True
                    if np.all(np.abs(dx) < xtol * typical):
                        status = STEP_BELOW_XTOL
                    elif rel < ftol:
                        status = COST_BELOW_FTOL
                    break
            lam *= nu
            nu *= 2.0
        if not improved:
            status = stop_without_step(A, diag, g, cost)
            break
        if status != ITERATION_LIMIT:
            break
    return x, cost, r, it, evals, status
