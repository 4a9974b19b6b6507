"""Markers rendered by the site: OpenCV finds them where the scene says, upright."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np

from teletwin.clock import SimClock
from teletwin.scene import Marker, load_world, parse_scene
from teletwin.sim import SimSite
from teletwin.sim.marker_mjcf import marker_texture
from teletwin.sim.mjcf import compile_world_parts

INTR = {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}


def test_texture_is_opencvs_marker_with_a_quiet_zone() -> None:
    m = Marker(5, "apriltag_36h11", 0.05, "+x")
    tex = marker_texture(m)
    cell = tex.shape[0] // 10  # 6 data cells + border + one quiet cell each side
    assert tex.shape == (10 * cell, 10 * cell)
    assert np.all(tex[:cell] == 255) and np.all(tex[cell : 2 * cell, cell:-cell] == 0)
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    _, ids, _ = cv2.aruco.ArucoDetector(d).detectMarkers(tex)
    assert ids is not None and ids.ravel().tolist() == [5]


def test_rendered_marker_is_upright_and_where_the_corners_project() -> None:
    # A camera 0.8 m in front of a box face carrying one marker; the corner order OpenCV
    # reports (decoded from the bits) must be the scene's corner_0 … corner_3.
    marker = {
        "id": 4,
        "family": "DICT_4X4_50",
        "size_m": 0.08,
        "face": "-x",
        "offset": [0.03, 0.02],
    }
    scene = parse_scene(
        {
            "name": "plate",
            "objects": {
                "crate": {"kind": "box", "position": [1.0, 0.3, 0.6], "rpy_deg": [0, 0, 20],
                          "size": [0.2, 0.3, 0.3], "markers": [marker]},
            },
            "cameras": {"c": {"intrinsics": INTR, "position": [0.2, 0.1, 0.8],
                              "look_at": [1.0, 0.3, 0.6]}},
        }
    )  # fmt: skip
    site = SimSite(scene, clock=SimClock())
    try:
        grey = cv2.cvtColor(site.render("c").rgb, cv2.COLOR_RGB2GRAY)
    finally:
        site.close()
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    corners, ids, _ = cv2.aruco.ArucoDetector(d, params).detectMarkers(grey)
    assert ids is not None and ids.ravel().tolist() == [4]
    cam = scene.camera("c")
    expected = cam.project(
        np.stack([scene.feature(f"crate.marker_4.corner_{k}").p_world for k in range(4)])
    ).pixels
    # cornerSubPix alone: within 1 px (its convex-corner bias is 0.3–0.7 px); a rotated or
    # mirrored texture would put corners 40 px (a side) away.
    assert np.abs(corners[0][0] - expected).max() < 1.0


def test_plates_do_not_touch_anything_and_plain_worlds_have_no_assets() -> None:
    compiled = compile_world_parts(load_world("smoke-lever-markers").true_scene())
    assert sorted(compiled.assets) == [
        "marker_DICT_4X4_50_0.png", "marker_apriltag_36h11_1.png", "marker_apriltag_36h11_2.png",
    ]  # fmt: skip
    assert compiled.xml.count('contype="0" conaffinity="0" mass="0"') == 3
    assert compile_world_parts(load_world("smoke-lever").true_scene()).assets == {}
