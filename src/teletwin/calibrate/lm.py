"""Levenberg–Marquardt with a numerical (or given) Jacobian and optional robust reweighting.

Minimises ``E = r(x)ᵀ r(x)`` for whitened residuals ``r = W^½ (y − f(p, x))`` (Oyama eq. 3)
by the Marquardt method, the Jacobian from finite differences of the drawing procedure
(Oyama §3.2) so any parameterisation works — or from ``jacobian`` when the model has one
(:meth:`MeasurementModel.jacobian`: analytic for poses, one vectorised call). With
``loss="cauchy"`` each residual *pair* (one clicked point, u and v) is reweighted by the
Cauchy influence of its normalised norm (IRLS), so a gross mis-click pulls the estimate
little. :func:`levenberg_marquardt_poses` is the same method, compiled, on a pose-only point
problem (:meth:`MeasurementModel.pose_problem`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from teletwin.calibrate.model import PoseProblem

__all__ = [
    "LMResult",
    "Loss",
    "levenberg_marquardt",
    "levenberg_marquardt_poses",
    "numerical_jacobian",
    "robust_weights",
]

FloatArray = npt.NDArray[np.float64]
Loss = Literal["linear", "cauchy"]
ResidualFn = Callable[[FloatArray], FloatArray]
JacobianFn = Callable[[FloatArray], FloatArray]


@dataclass(frozen=True)
class LMResult:
    """Outcome of one LM run.

    Attributes:
        x: (n,) the estimate.
        cost: E at x with the final weights (sum of squared, weighted whitened residuals).
        residuals: (m,) whitened residuals at x (unweighted).
        iterations: LM iterations taken.
        evaluations: residual evaluations, Jacobian columns included.
        converged: stopped by a tolerance, not by the iteration limit or a non-finite value.
        reason: why it stopped, in words.
    """

    x: FloatArray
    cost: float
    residuals: FloatArray
    iterations: int
    evaluations: int
    converged: bool
    reason: str


def numerical_jacobian(
    fun: ResidualFn,
    x: FloatArray,
    f0: FloatArray,
    *,
    step: FloatArray,
    central: bool = False,
) -> FloatArray:
    """(m, n) ∂r/∂x by forward (or central) differences with per-parameter ``step``."""
    J = np.empty((f0.shape[0], x.shape[0]))
    for j in range(x.shape[0]):
        xp = x.copy()
        xp[j] += step[j]
        if central:
            xm = x.copy()
            xm[j] -= step[j]
            J[:, j] = (fun(xp) - fun(xm)) / (2.0 * step[j])
        else:
            J[:, j] = (fun(xp) - f0) / step[j]
    return J


def robust_weights(r: FloatArray, *, loss: Loss, scale: float) -> FloatArray:
    """(m,) IRLS weights for whitened residuals grouped in (u, v) pairs.

    Cauchy: ``w = 1 / (1 + (e / scale)²)`` with ``e`` the pair's normalised norm.
    """
    if loss == "linear":
        return np.ones_like(r)
    e2 = (r.reshape(-1, 2) ** 2).sum(axis=1)
    w = 1.0 / (1.0 + e2 / scale**2)
    return np.repeat(w, 2)


def levenberg_marquardt(
    fun: ResidualFn,
    x0: npt.ArrayLike,
    *,
    step: npt.ArrayLike,
    loss: Loss = "linear",
    robust_scale: float = 3.0,
    jacobian: JacobianFn | None = None,
    max_step: npt.ArrayLike | None = None,
    max_iterations: int = 100,
    xtol: float = 1e-8,
    ftol: float = 1e-10,
) -> LMResult:
    """Marquardt's method on whitened residuals ``fun(x)``.

    Args:
        fun: x (n,) → whitened residuals (m,), m ≥ n.
        x0: start.
        step: (n,) finite-difference step per parameter (its unit: m or rad).
        loss: ``"linear"`` (least squares) or ``"cauchy"`` (robust, per clicked point).
        robust_scale: Cauchy scale in units of sigma.
        jacobian: x → (m, n) ∂fun/∂x; None for forward differences with ``step``.
        max_step: (n,) largest |Δx_j| of one iteration (a step is shrunk as a whole to fit):
            a trust region, so a degenerate fit walks off to infinity slowly enough for its
            estimate to stay finite and be judged (None: unbounded).
        xtol: stop when every |Δx_j| < xtol · max(step_j / 1e-7, |x_j|).
        ftol: stop when the relative decrease of E is below ftol.
    """
    x = np.array(x0, dtype=np.float64)
    h = np.asarray(step, dtype=np.float64)
    r = fun(x)
    evals = 1
    if not np.all(np.isfinite(r)):
        return LMResult(x, np.inf, r, 0, evals, False, "residuals not finite at the start")
    w = robust_weights(r, loss=loss, scale=robust_scale)
    cost = float(np.sum(w * r * r))
    lam = 1e-3
    nu = 2.0
    typical = np.maximum(h / 1e-7, np.abs(x))
    bound = None if max_step is None else np.asarray(max_step, dtype=np.float64)
    reason = "iteration limit"
    converged = False
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 — `it` is reported
        if jacobian is None:
            J = numerical_jacobian(fun, x, r, step=h)
            evals += x.size
        else:
            J = jacobian(x)
            evals += 1
        sw = np.sqrt(w)
        Jw = J * sw[:, None]
        rw = r * sw
        A = Jw.T @ Jw
        g = Jw.T @ rw
        diag = np.maximum(np.diag(A), 1e-12)
        idx = np.diag_indices_from(A)
        improved = False
        while lam < 1e16:
            try:
                # J is ∂r/∂x of the residuals themselves: the damped Gauss–Newton step
                # solves (JᵀJ + λ diag(JᵀJ)) Δx = −Jᵀr (Marquardt's scaling).
                damped = A.copy()
                damped[idx] += lam * diag
                dx = np.linalg.solve(damped, -g)
            except np.linalg.LinAlgError:
                lam *= nu
                nu *= 2.0
                continue
            if bound is not None:
                dx = dx / max(1.0, float(np.max(np.abs(dx) / bound)))
            x_new = x + dx
            r_new = fun(x_new)
            evals += 1
            if np.isfinite(r_new).all():
                w_new = robust_weights(r_new, loss=loss, scale=robust_scale)
                # Compare with the current weights so the step acceptance is consistent.
                cost_new_same_w = float(w @ (r_new * r_new))
                if cost_new_same_w < cost:
                    rel = (cost - cost_new_same_w) / max(cost, 1e-300)
                    x, r, w = x_new, r_new, w_new
                    cost = float(w @ (r * r))
                    lam = max(lam / 3.0, 1e-12)
                    nu = 2.0
                    improved = True
                    if (np.abs(dx) < xtol * typical).all():
                        reason, converged = "step below xtol", True
                    elif rel < ftol:
                        reason, converged = "cost decrease below ftol", True
                    break
            lam *= nu
            nu *= 2.0
        if not improved:
            # At a minimum when even the undamped Gauss–Newton step predicts no decrease;
            # otherwise (e.g. every trial step non-finite) this is a failure, not convergence.
            try:
                gn = np.linalg.solve(A + 1e-12 * np.diag(diag), -g)
                predicted = float(-g @ gn)
            except np.linalg.LinAlgError:
                predicted = np.inf
            converged = predicted <= 1e-8 * max(cost, 1.0)
            reason = "no step lowers the cost" + (" (at a minimum)" if converged else "")
            break
        if converged:
            break
    return LMResult(x, cost, r, it, evals, converged, reason)


# The compiled Marquardt loops' stops (_edges_compiled's codes, in order) as
# levenberg_marquardt words them, and whether that is converged.
COMPILED_STOPS = (
    ("iteration limit", False),
    ("step below xtol", True),
    ("cost decrease below ftol", True),
    ("no step lowers the cost (at a minimum)", True),
    ("no step lowers the cost", False),
    ("residuals not finite at the start", False),
)


def levenberg_marquardt_poses(
    problem: PoseProblem,
    x0: npt.ArrayLike,
    *,
    step: npt.ArrayLike,
    loss: Loss = "linear",
    robust_scale: float = 3.0,
    max_step: npt.ArrayLike | None = None,
    max_iterations: int = 100,
    xtol: float = 1e-8,
    ftol: float = 1e-10,
) -> LMResult:
    """:func:`levenberg_marquardt` on ``problem``'s whitened residuals with their analytic
    Jacobian, compiled (numba): the same steps, weights and stopping rules (estimates agree
    with the Python loop's to rounding), without its numpy calls on tiny arrays.

    Args:
        problem: the points and poses (:meth:`MeasurementModel.pose_problem`).
        x0, step, loss, robust_scale, max_step, max_iterations, xtol, ftol: as
            :func:`levenberg_marquardt`.
    """
    from teletwin.calibrate._lm_compiled import marquardt  # compiled on first use

    x_start = np.array(x0, dtype=np.float64).reshape(-1)
    h = np.asarray(step, dtype=np.float64).reshape(-1)
    bounded = max_step is not None
    bound = np.asarray(max_step if bounded else np.ones_like(x_start), dtype=np.float64)
    p = problem
    x, cost, r, it, evals, status = marquardt(
        p.local, p.frame, p.cam, p.nominal, p.columns, p.Rc, p.tc, p.intr, p.dist, p.y,
        p.sigma_px, x_start, h, loss == "cauchy", float(robust_scale), bounded,
        bound.reshape(-1), int(max_iterations), float(xtol), float(ftol),
    )  # fmt: skip
    reason, converged = COMPILED_STOPS[status]
    return LMResult(x, float(cost), r, int(it), int(evals), converged, reason)
