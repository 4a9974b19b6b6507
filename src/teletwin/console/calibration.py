"""The console's calibration workflow (Oyama §3.2), without any browser.

The operator clicks a point on the real image, then the corresponding feature on the virtual
image — the nearest visible model feature to the click is chosen (Oyama §3.2 (3)); the order
of the two clicks does not matter (§3.2 (4)). The pairs are listed and can be deleted; the
operator ticks the parameters to estimate (§3.2 (5)) and runs the multi-start estimate
(§3.2 (6)); Apply hands the result to the twin — an estimate the solver does not trust
(:attr:`~teletwin.calibrate.CalibrationResult.problems`) only when the operator confirms it.
*Auto* needs no clicks (issue 13): it registers the model's visible edges on the current real
images of the chosen cameras. After either, the *next best point* — the feature, in which
camera, whose click would most reduce the largest σ — is marked on the image.
Every refusal is a :class:`ConsoleError` whose message says what to do.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.calibrate import (
    CalibrationResult,
    Correspondence,
    NextBest,
    calibrate,
    calibrate_edges,
    next_best_point,
)
from teletwin.console.display import Marker
from teletwin.errors import CalibrationError, ConsoleError
from teletwin.render import visible_edge_samples
from teletwin.scene import Scene, visible_features

__all__ = [
    "CalibrationWorkflow",
    "PendingFeature",
    "min_pairs",
    "next_best_markdown",
    "result_markdown",
]

_PICK_RADIUS_PX = 40.0


def min_pairs(n_parameters: int) -> int:
    """Fewest point pairs for ``n_parameters``: two equations each, one spare for the residual
    scale, and never fewer than three points (a pose needs them, Oyama §3.1)."""
    return max(3, math.ceil((n_parameters + 1) / 2))


@dataclass(frozen=True)
class PendingFeature:
    """A model feature picked on the virtual image, waiting for its real-image point."""

    camera: str
    feature: str
    pixel: tuple[float, float]


class CalibrationWorkflow:
    """Clicks → point pairs → estimate → result, for one twin.

    Args:
        sigma_px: the pixel sigma given to every click (a careful mouse click), px.
        pick_radius_px: a virtual-image click further than this from every visible feature
            picks nothing.
    """

    def __init__(self, *, sigma_px: float = 1.0, pick_radius_px: float = _PICK_RADIUS_PX):
        self.sigma_px = sigma_px
        self.pick_radius_px = pick_radius_px
        self.pairs: list[Correspondence] = []
        self.pending_real: tuple[str, tuple[float, float]] | None = None
        self.pending_feature: PendingFeature | None = None
        self.result: CalibrationResult | None = None
        # Where one more click would most reduce the largest σ of the last result.
        self.next_best: NextBest | None = None

    # ----------------------------------------------------------------- clicks
    def click_real(
        self, camera: str, pixel: tuple[float, float], *, size: tuple[int, int]
    ) -> Correspondence | None:
        """A click on the real image; returns the new pair if a feature was waiting.

        Args:
            size: (width, height) of that camera's image, px.

        Raises:
            ConsoleError: the click lies outside the image.
        """
        u, v = pixel
        w, h = size
        if not (
            math.isfinite(u) and math.isfinite(v) and -0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5
        ):
            raise ConsoleError(
                f"the click at ({u:.0f}, {v:.0f}) is outside the {w}x{h} {camera} image; "
                "click on the picture itself"
            )
        self.pending_real = (camera, (float(u), float(v)))
        return self._pair()

    def click_virtual(
        self, camera: str, pixel: tuple[float, float], scene: Scene
    ) -> Correspondence | None:
        """A click on the virtual image: pick the nearest visible feature of ``scene``.

        Returns the new pair if a real-image point was waiting.

        Raises:
            ConsoleError: no visible feature near the click.
        """
        cam = scene.camera(camera)
        seen = visible_features(scene.features(), cam)
        if not seen:
            raise ConsoleError(f"no model feature is visible from camera {camera!r}")
        uv = cam.project(np.stack([f.p_world for f in seen])).pixels
        d = np.linalg.norm(uv - np.asarray(pixel, dtype=np.float64), axis=1)
        k = int(np.nanargmin(d))
        if not d[k] <= self.pick_radius_px:
            raise ConsoleError(
                f"no visible model feature within {self.pick_radius_px:.0f} px of "
                f"({pixel[0]:.0f}, {pixel[1]:.0f}) on the {camera} virtual image; "
                "click closer to a corner of the model"
            )
        self.pending_feature = PendingFeature(
            camera, seen[k].name, (float(uv[k, 0]), float(uv[k, 1]))
        )
        return self._pair()

    def _pair(self) -> Correspondence | None:
        if self.pending_real is None or self.pending_feature is None:
            return None
        cam, uv = self.pending_real
        feat = self.pending_feature
        if cam != feat.camera:
            self.pending_real = None
            raise ConsoleError(
                f"the feature was picked on the {feat.camera} image but the point on the "
                f"{cam} image; click the point on the {feat.camera} real image"
            )
        pair = Correspondence(cam, feat.feature, uv, self.sigma_px)
        self.pairs.append(pair)
        self.pending_real = None
        self.pending_feature = None
        return pair

    def delete(self, index: int) -> Correspondence:
        """Remove pair ``index`` (0-based).

        Raises:
            ConsoleError: no such pair.
        """
        if not 0 <= index < len(self.pairs):
            raise ConsoleError(
                f"there is no pair #{index + 1}; pairs are numbered 1 to {len(self.pairs)}"
            )
        return self.pairs.pop(index)

    def clear(self) -> None:
        self.pairs.clear()
        self.pending_real = None
        self.pending_feature = None
        self.result = None
        self.next_best = None

    # ----------------------------------------------------------------- estimate
    def estimate(
        self,
        scene: Scene,
        parameters: Sequence[str],
        *,
        rng: np.random.Generator,
        starts: int = 8,
    ) -> CalibrationResult:
        """Run the multi-start estimate of ``parameters`` from the pairs (Oyama §3.2 (6)).

        Raises:
            ConsoleError: no parameter ticked, too few pairs, or the solver refused (its
                message, written for people, is passed on).
        """
        if not parameters:
            raise ConsoleError("tick at least one parameter to estimate")
        need = min_pairs(len(parameters))
        if len(self.pairs) < need:
            raise ConsoleError(
                f"Estimate needs at least {need} point pairs for {len(parameters)} "
                f"parameter(s); you have {len(self.pairs)}. Click more corners (a point on "
                "the real image, then the matching corner on the virtual image)."
            )
        try:
            result = calibrate(scene, self.pairs, list(parameters), starts=starts, rng=rng)
        except CalibrationError as exc:
            raise ConsoleError(f"calibration refused: {exc}") from exc
        self.result = result
        self.next_best = self._next_best(scene, self.pairs, result, cameras=None)
        return result

    def auto(
        self,
        scene: Scene,
        parameters: Sequence[str],
        images: Mapping[str, npt.NDArray[np.uint8]],
    ) -> CalibrationResult:
        """Estimate ``parameters`` from the real ``images`` alone: the model's visible edges
        are registered on them (:func:`teletwin.calibrate.calibrate_edges`); no pair is used.

        Args:
            images: camera name → its current (H, W, 3) RGB real image.

        Raises:
            ConsoleError: no parameter ticked, no image, or the solver refused (no edge
                found, a parameter edges cannot move, an image of the wrong size).
        """
        if not parameters:
            raise ConsoleError("tick at least one parameter to estimate")
        if not images:
            raise ConsoleError(
                "Auto needs a real image: tick a camera whose image has arrived from the site"
            )
        try:
            result = calibrate_edges(scene, images, list(parameters), sampler=visible_edge_samples)
        except CalibrationError as exc:
            raise ConsoleError(f"Auto (model edges) refused: {exc}") from exc
        self.result = result
        self.next_best = self._next_best(scene, (), result, cameras=sorted(images))
        return result

    def _next_best(
        self,
        scene: Scene,
        points: Sequence[Correspondence],
        result: CalibrationResult,
        *,
        cameras: Sequence[str] | None,
    ) -> NextBest | None:
        try:
            return next_best_point(scene, points, result, cameras=cameras, sigma_px=self.sigma_px)
        except CalibrationError:
            return None  # a hint, not a result: an estimate shows without it

    def result_to_apply(self, *, anyway: bool = False) -> CalibrationResult:
        """The estimate to hand to the twin.

        Args:
            anyway: the operator confirmed an estimate that is not trusted.

        Raises:
            ConsoleError: no estimate yet, or it is not trusted and ``anyway`` is False; the
                message names its problems.
        """
        result = self.result
        if result is None:
            raise ConsoleError("press Estimate first; there is no result to apply")
        if not result.trusted and not anyway:
            raise ConsoleError(
                "the estimate is not trusted, so the twin keeps its data: "
                + "; ".join(result.problems)
                + ". Check the pairs and estimate again, or press 'Apply anyway'."
            )
        return result

    # ----------------------------------------------------------------- display
    def misalignment_px(self, scene: Scene) -> float:
        """RMS distance (px) between the clicked points and their features as ``scene`` draws
        them: how far the overlay is off the image (NaN without pairs)."""
        if not self.pairs:
            return math.nan
        d2 = []
        for p in self.pairs:
            uv = scene.camera(p.camera).project_pixels(scene.feature(p.feature).p_world[None])[0]
            d2.append(float(np.sum((uv - np.asarray(p.pixel)) ** 2)))
        return float(np.sqrt(np.mean(d2)))

    def markers(self, camera: str, scene: Scene, *, virtual: bool) -> list[Marker]:
        """Marks for ``camera``'s view: clicked points on the real image, chosen features
        (as ``scene`` draws them) on the virtual one, and whatever waits for its partner."""
        out: list[Marker] = []
        flagged = set(self.result.outliers) if self.result is not None else set()
        cam = scene.camera(camera)
        for i, p in enumerate(self.pairs):
            if p.camera != camera:
                continue
            if virtual:
                uv = cam.project_pixels(scene.feature(p.feature).p_world[None])[0]
                out.append(Marker((float(uv[0]), float(uv[1])), "feature", str(i + 1)))
            else:
                kind = "outlier" if i in flagged else "real"
                out.append(Marker(p.pixel, kind, str(i + 1)))
        if self.pending_real is not None and self.pending_real[0] == camera:
            out.append(Marker(self.pending_real[1], "pending", "?"))
        if self.pending_feature is not None and self.pending_feature.camera == camera:
            out.append(Marker(self.pending_feature.pixel, "feature", "?"))
        nb = self.next_best
        if nb is not None and nb.camera == camera:
            out.append(Marker(nb.pixel, "next", "next"))
        return out

    def pairs_markdown(self) -> str:
        if not self.pairs:
            return "_No point pairs yet._"
        flagged = set(self.result.outliers) if self.result is not None else set()
        rows = ["| # | camera | feature | pixel |", "|---|---|---|---|"]
        for i, p in enumerate(self.pairs):
            mark = " ⚠" if i in flagged else ""
            rows.append(
                f"| {i + 1}{mark} | {p.camera} | {p.feature} | "
                f"({p.pixel[0]:.1f}, {p.pixel[1]:.1f}) |"
            )
        return "\n".join(rows)


def next_best_markdown(nb: NextBest | None) -> str:
    """The next best point as a line for the panel (empty without one)."""
    if nb is None:
        return ""
    k, unit = (1000.0, "mm") if nb.unit == "m" else (180.0 / math.pi, "°")
    return (
        f"**Next best point** (boxed on the {nb.camera} image): click `{nb.feature}` "
        f"in camera **{nb.camera}** near ({nb.pixel[0]:.0f}, {nb.pixel[1]:.0f}) — "
        f"σ of {nb.target} {k * nb.sigma_before:.3g} → {k * nb.sigma_after:.3g} {unit}"
    )


def result_markdown(result: CalibrationResult) -> str:
    """RMS before/after, estimates ± sigma, flagged mis-clicks, unobservable combinations."""
    lines = [
        f"**RMS** {result.rms_px_before:.2f} px → **{result.rms_px_after:.2f} px**"
        + ("" if result.converged else " (solver did not converge)"),
        "",
        "| parameter | nominal | estimate ± σ |",
        "|---|---|---|",
    ]
    for p in result.parameters:
        scale, unit = (1000.0, "mm") if p.unit == "m" else (180.0 / math.pi, "°")
        sig = "unobservable" if not math.isfinite(p.sigma) else f"{scale * p.sigma:.2f} {unit}"
        est = f"{scale * p.estimate:.1f} {unit} ± {sig}"
        lines.append(f"| {p.name} | {scale * p.nominal:.1f} {unit} | {est} |")
    if result.solver.startswith("edges:"):
        lines += ["", f"_Auto, {result.solver}_"]
    if result.outliers:
        nums = ", ".join(f"#{i + 1}" for i in result.outliers)
        lines += ["", f"**Probable mis-clicks** (left out): {nums} — delete and click again."]
    for u in result.unobservable:
        lines += ["", f"**Unobservable:** {u.text}"]
    if not result.trusted:
        lines += ["", "**Not trusted** (Apply refuses it; *Apply anyway* overrides):"]
        lines += [f"- {p}" for p in result.problems]
    return "\n".join(lines)
