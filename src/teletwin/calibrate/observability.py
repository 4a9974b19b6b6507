"""Which parameter combinations the clicked points cannot determine, named in words.

The whitened Jacobian is scaled by the parameters' prior sigma so that metres and radians
compare; its SVD ``J_s = U S Vᵀ`` gives the posterior sigma along each right-singular
direction as ``1 / s_i`` in units of prior sigma. A direction with ``s_i / s_max`` below
``rtol`` is numerically unobservable: moving the parameters along it leaves every drawn
point where it was. Such parameters get an infinite sigma — never a small one from a
pseudo-inverse.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["Covariance", "Unobservable", "analyse"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Unobservable:
    """A combination of parameters the data cannot tell apart.

    Attributes:
        weights: parameter name → component of the unit direction (in prior-sigma units).
        singular_ratio: s_i / s_max of that direction.
        text: the combination in words.
    """

    weights: dict[str, float]
    singular_ratio: float
    text: str


@dataclass(frozen=True)
class Covariance:
    """Posterior covariance of the estimate, (n, n) in the parameters' units (m, rad).

    ``sigma`` is ``inf`` for parameters that take part in an unobservable combination.
    ``basis`` (n, rank) spans the observable directions in prior-sigma units: the estimate
    ``x0 + sigma_prior · (basis @ z)`` changes the drawn points for every ``z ≠ 0``.
    """

    matrix: FloatArray
    sigma: FloatArray
    unobservable: tuple[Unobservable, ...]
    rank: int
    basis: FloatArray


def _describe(names: Sequence[str], v: FloatArray) -> tuple[dict[str, float], str]:
    order = np.argsort(-np.abs(v))
    big = [int(i) for i in order if abs(v[i]) >= 0.1]
    weights = {names[i]: round(float(v[i]), 3) for i in big}
    if len(big) == 1:
        return weights, f"{names[big[0]]} does not change any clicked point"
    lead = big[0]
    sign = np.sign(v[lead])
    parts = [f"{'+' if s > 0 else '−'}{abs(s):.2f}·{names[i]}" for i in big for s in [v[i] * sign]]
    frames = list(dict.fromkeys(_frame(names[i]) for i in big))
    mixed = ""
    if len(frames) > 1:
        # A camera mount against an object (or the robot base): the images see only where
        # things are relative to the camera, so moving both together changes nothing.
        mixed = f" (moving {' and '.join(frames[:-1])} looks the same as moving {frames[-1]})"
    text = (
        f"{' '.join(parts)} (in prior-sigma units) moves no clicked point: "
        f"{', '.join(names[i] for i in big)} cannot be told apart from these points{mixed}; "
        "add points on other faces or another camera, or fix one of them"
    )
    return weights, text


def _frame(name: str) -> str:
    """What a parameter moves, in words: ``camera left``, ``the robot base``, ``lever``."""
    head, _, rest = name.partition(".")
    if head == "camera":
        return f"camera {rest.partition('.')[0]}"
    if head == "robot" and rest.startswith("base."):
        return "the robot base"
    return head


def analyse(
    J_whitened: FloatArray,
    names: Sequence[str],
    sigma_prior: FloatArray,
    *,
    residual_scale: float = 1.0,
    rtol: float = 1e-6,
) -> Covariance:
    """Covariance ``s² (JᵀWJ)⁻¹`` on the observable subspace, and the unobservable rest.

    Args:
        J_whitened: (m, n) Jacobian of the whitened residuals W^½(y − f).
        sigma_prior: (n,) prior sigma, used only to make the units comparable.
        residual_scale: s = sqrt(E / (m − n)), the residual scaling of the covariance.
        rtol: relative singular value below which a direction is unobservable.
    """
    D = np.asarray(sigma_prior, dtype=np.float64)
    Js = J_whitened * D[None, :]
    _, s, Vt = np.linalg.svd(Js, full_matrices=False)
    s_max = float(s[0]) if s.size else 0.0
    ok = s > rtol * max(s_max, 1e-300)
    rank = int(ok.sum())
    V = Vt.T
    Vr = V[:, ok]
    cov_scaled = (Vr / s[ok] ** 2) @ Vr.T
    cov = residual_scale**2 * (D[:, None] * cov_scaled * D[None, :])
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    found: list[Unobservable] = []
    for k in np.flatnonzero(~ok):
        v = V[:, k]
        weights, text = _describe(names, v)
        found.append(Unobservable(weights, float(s[k] / max(s_max, 1e-300)), text))
        sigma[np.abs(v) >= 0.1] = np.inf
    return Covariance(cov, sigma, tuple(found), rank, Vr)
