"""Fiducial markers in a camera image → correspondences, with σ from the detection.

Oyama §5: "the use of markers for automatic matching is under consideration". OpenCV's
``cv2.aruco.ArucoDetector`` finds the scene's markers (one detector per family the scene
uses) and names them by id; each corner of a marker the scene knows becomes a
:class:`Correspondence` with the feature ``<object>.marker_<id>.corner_<k>``.

Corners: OpenCV's sub-pixel refinement (``CORNER_REFINE_SUBPIX``) starts them; then each
side of the black square is located to sub-pixel precision where it is sharpest — along
the side's normal, the intensity profile crosses halfway between the black border and the
white quiet zone — and a line is fitted through those edge points (in undistorted
coordinates, where a side is straight); adjacent lines intersect in the corner. A corner
lies where two long edges meet, so it is found from some 30–80 edge samples rather than
from the 5×5 window around the corner point that ``cornerSubPix`` uses (that window is
biased at a convex corner: 0.3–0.7 px on rendered 20–40 px markers, measured). Edge points
more than 3 robust σ off their side's line are dropped and the line refitted; a marker one
of whose sides has much less contrast than the others (its white quiet zone hidden by
something in front) is left out and counted — OpenCV still decodes such a marker, with a
corner on the occluder's edge.

σ of a corner: the line fits' residual spread propagated to their intersection
(``Cov = A⁻¹ diag(σ₁², σ₂²) A⁻ᵀ`` with the lines' unit normals as the rows of A), combined
with :data:`SIGMA_FLOOR_PX`, the spread left over on noise-free rendered images (the
texture's filtering and the renderer's sampling), measured on the smoke-lever-markers site:
see ``bench/calibration_markers.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from teletwin.calibrate.correspondences import Correspondence
from teletwin.camera import Intrinsics
from teletwin.errors import CalibrationError
from teletwin.scene import Marker, Scene, corner_feature_name

if TYPE_CHECKING:
    import cv2

__all__ = ["SIGMA_FLOOR_PX", "MarkerDetections", "detect_markers", "marker_correspondences"]

FloatArray = npt.NDArray[np.float64]

SIGMA_FLOOR_PX = 0.08
"""Corner σ not explained by the edge fits (rendering, texture filtering), px."""
_MIN_CONTRAST = 12.0  # grey levels between the black border and the quiet zone
_PROFILE_STEP_PX = 0.1
_MIN_EDGE_SAMPLES = 5
_OCCLUDED_CONTRAST = 0.7  # a side with less of the best side's contrast is occluded


@dataclass(frozen=True)
class MarkerDetections:
    """What the detector found in one camera image.

    Attributes:
        camera: the scene camera the image is from.
        points: four correspondences per known marker found, sigma from the detection.
        found: (family, id) of each known marker found, in detection order.
        unknown: markers of the scene's families whose id the scene does not have (ignored).
        ambiguous: known ids seen more than once in the image (all copies ignored).
        unrefined: known markers whose edges could not be located (ignored).
    """

    camera: str
    points: tuple[Correspondence, ...]
    found: tuple[tuple[str, int], ...]
    unknown: int
    ambiguous: int
    unrefined: int


def _detector(dictionary: str) -> cv2.aruco.ArucoDetector:
    import cv2  # on first use: importing teletwin.calibrate does not load OpenCV

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.minMarkerPerimeterRate = 0.02  # a 10 px marker in a 640 px image
    return cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params
    )


def detect_markers(grey: npt.NDArray[np.uint8], dictionary: str) -> list[tuple[int, FloatArray]]:
    """(id, (4, 2) corners in OpenCV order, px) of every marker of ``dictionary`` found."""
    corners, ids, _ = _detector(dictionary).detectMarkers(grey)
    if ids is None:
        return []
    return [
        (int(i), np.asarray(c, dtype=np.float64).reshape(4, 2))
        for c, i in zip(corners, ids.ravel(), strict=True)
    ]


def _sample(grey: npt.NDArray[np.floating], pts: FloatArray) -> FloatArray:
    """Bilinear samples of ``grey`` at (..., 2) pixel positions (u, v)."""
    import cv2  # on first use: importing teletwin.calibrate does not load OpenCV

    flat = pts.reshape(-1, 2).astype(np.float32)
    out = cv2.remap(
        grey, flat[:, 0:1], flat[:, 1:2], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return out.reshape(pts.shape[:-1]).astype(np.float64)


def _edge_points(
    grey: npt.NDArray[np.floating], a: FloatArray, b: FloatArray, half_width_px: float
) -> tuple[FloatArray, float]:
    """(K, 2) sub-pixel points of the black square's side from a to b (clockwise), and the
    side's median contrast between the black border and what lies outside it."""
    d = b - a
    length = float(np.linalg.norm(d))
    t = d / length
    n = np.array([t[1], -t[0]])  # outwards for OpenCV's clockwise corner order
    margin = max(1.5, 0.15 * length)
    if length - 2 * margin < 2.0:
        return np.zeros((0, 2)), 0.0
    s = np.arange(margin, length - margin, 1.0)
    o = np.arange(-half_width_px, half_width_px + 1e-9, _PROFILE_STEP_PX)
    grid = a + s[:, None, None] * t + o[None, :, None] * n
    prof = _sample(grey, grid)  # (S, O)
    k = max(2, len(o) // 5)
    inner, outer = prof[:, :k].mean(axis=1), prof[:, -k:].mean(axis=1)
    mid = 0.5 * (inner + outer)
    out = []
    for i in range(len(s)):
        if outer[i] - inner[i] < _MIN_CONTRAST:
            continue
        above = prof[i] >= mid[i]
        cross = np.flatnonzero(~above[:-1] & above[1:])
        if cross.size != 1:  # not one clean dark→light step: data cells or clutter
            continue
        j = int(cross[0])
        f = (mid[i] - prof[i, j]) / (prof[i, j + 1] - prof[i, j])
        out.append(a + s[i] * t + (o[j] + f * _PROFILE_STEP_PX) * n)
    return np.array(out).reshape(-1, 2), float(np.median(outer - inner))


def _undistort(intr: Intrinsics, px: FloatArray) -> FloatArray:
    xy = (px - [intr.cx, intr.cy]) / [intr.fx, intr.fy]
    if intr.has_distortion:
        xy = intr.undistort(xy)
    return xy * [intr.fx, intr.fy] + [intr.cx, intr.cy]


def _distort(intr: Intrinsics, px: FloatArray) -> FloatArray:
    if not intr.has_distortion:
        return px
    xy = (px - [intr.cx, intr.cy]) / [intr.fx, intr.fy]
    return intr.distort(xy) * [intr.fx, intr.fy] + [intr.cx, intr.cy]


def _fit_line(p: FloatArray) -> tuple[FloatArray, float, FloatArray, float, float, float]:
    """Total least squares: (unit normal, offset c with n·p = c, centroid, residual σ,
    Σ(s − s̄)² along the line, number of points)."""
    centre = p.mean(axis=0)
    vt = np.linalg.svd(p - centre, full_matrices=False)[2]
    normal = vt[1]
    res = (p - centre) @ normal
    along = (p - centre) @ vt[0]
    dof = max(len(p) - 2, 1)
    sigma = float(np.sqrt(np.sum(res**2) / dof))
    return normal, float(normal @ centre), centre, sigma, float(np.sum(along**2)), float(len(p))


def refine_corners(
    grey: npt.NDArray[np.floating], corners: FloatArray, intr: Intrinsics, *, cells: int
) -> tuple[FloatArray, FloatArray] | None:
    """Corners from edge-line fits: ((4, 2) px, (4,) σ px), or None if a side is not found.

    Args:
        grey: (H, W) float32 image.
        corners: (4, 2) initial corners, OpenCV order (clockwise in the image).
        cells: cells per side of the marker image, black border included.
    """
    side = float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))
    half_width = max(1.0, 0.75 * side / cells)
    lines = []
    contrast = []
    for k in range(4):
        pts, c = _edge_points(grey, corners[k], corners[(k + 1) % 4], half_width)
        if len(pts) < _MIN_EDGE_SAMPLES:
            return None
        contrast.append(c)
        line = _fit_line(_undistort(intr, pts))
        res = np.abs((_undistort(intr, pts) - line[2]) @ line[0])
        keep = res <= max(3.0 * 1.4826 * float(np.median(res)), 0.05)
        if keep.sum() < max(_MIN_EDGE_SAMPLES, len(pts) // 2):
            return None
        lines.append(_fit_line(_undistort(intr, pts[keep])))
    # The quiet zone is one white strip lit alike all round: a side whose outside is much
    # darker than the others' has something in front of it (an arm, a pipe), and its edge
    # is not where the marker's is.
    if min(contrast) < _OCCLUDED_CONTRAST * max(contrast):
        return None
    out = np.empty((4, 2))
    sigma = np.empty(4)
    for k in range(4):
        # Corner k is where side k−1 (from corner k−1) meets side k (from corner k).
        l1, l2 = lines[(k - 1) % 4], lines[k]
        A = np.stack([l1[0], l2[0]])
        if abs(np.linalg.det(A)) < 0.2:  # sides within 12° of parallel: no sharp corner
            return None
        c = np.linalg.solve(A, np.array([l1[1], l2[1]]))
        var = []
        for _, _, centre, s_r, s_ss, n_pts in (l1, l2):
            d = float(np.linalg.norm(c - centre))  # offset σ at the corner, not the centroid
            var.append(s_r**2 * (1.0 / n_pts + d * d / max(s_ss, 1e-12)))
        Ainv = np.linalg.inv(A)
        cov = Ainv @ np.diag(var) @ Ainv.T
        out[k] = c
        sigma[k] = float(np.sqrt(0.5 * np.trace(cov)))
    return _distort(intr, out), sigma


def marker_correspondences(
    image_rgb: npt.NDArray[np.uint8],
    camera_name: str,
    scene: Scene,
    *,
    sigma_floor_px: float = SIGMA_FLOOR_PX,
) -> MarkerDetections:
    """Find the scene's markers in one camera's image; their corners as correspondences.

    Args:
        image_rgb: (H, W, 3) uint8, the camera's real image.
        camera_name: the scene camera it was taken with (its intrinsics undistort the sides).
        scene: the model; its markers name the detections.
        sigma_floor_px: σ added in quadrature to each corner's fit σ.

    Raises:
        CalibrationError: unknown camera, an image of the wrong size, or a scene without
            markers.
    """
    import cv2  # on first use: importing teletwin.calibrate does not load OpenCV

    if camera_name not in scene.cameras:
        raise CalibrationError(f"unknown camera {camera_name!r}; valid: {sorted(scene.cameras)}")
    intr = scene.cameras[camera_name].intrinsics
    img = np.asarray(image_rgb)
    if img.dtype != np.uint8 or img.shape != (intr.height, intr.width, 3):
        raise CalibrationError(
            f"camera {camera_name!r}: expected a {intr.width}x{intr.height} RGB uint8 image, "
            f"got shape {img.shape} {img.dtype}"
        )
    known: dict[tuple[str, int], tuple[str, Marker]] = {
        (pm.marker.family, pm.marker.marker_id): (pm.object, pm.marker) for pm in scene.markers()
    }
    if not known:
        raise CalibrationError(f"scene {scene.name!r} has no markers (give objects markers:)")
    grey8 = np.asarray(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), dtype=np.uint8)
    grey = grey8.astype(np.float32)
    points: list[Correspondence] = []
    found: list[tuple[str, int]] = []
    unknown = ambiguous = unrefined = 0
    for family in sorted({f for f, _ in known}):
        marker0 = next(m for (f, _), (_, m) in known.items() if f == family)
        seen = detect_markers(grey8, marker0.dictionary)
        counts: dict[int, int] = {}
        for marker_id, _ in seen:
            counts[marker_id] = counts.get(marker_id, 0) + 1
        for marker_id, corners in seen:
            key = (family, marker_id)
            if key not in known:
                unknown += 1
                continue
            if counts[marker_id] > 1:
                ambiguous += 1
                continue
            obj, marker = known[key]
            refined = refine_corners(grey, corners, intr, cells=marker.bits + 2)
            if refined is None or not np.all(intr.inside(refined[0])):
                unrefined += 1
                continue
            px, sig = refined
            sig = np.sqrt(sig**2 + sigma_floor_px**2)
            for k in range(4):
                points.append(
                    Correspondence(
                        camera_name,
                        corner_feature_name(obj, marker_id, k),
                        (float(px[k, 0]), float(px[k, 1])),
                        float(sig[k]),
                    )
                )
            found.append(key)
    return MarkerDetections(camera_name, tuple(points), tuple(found), unknown, ambiguous, unrefined)
