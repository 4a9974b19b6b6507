"""teletwin values → Foxglove messages: timestamps, frames, clouds, scenes, cameras."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove.messages import CameraCalibration, FrameTransforms, PointCloud, SceneUpdate

from teletwin.errors import RecordError
from teletwin.geometry import SE3, SO3
from teletwin.record import (
    camera_calibration,
    frame_transforms,
    point_cloud,
    scene_update,
)
from teletwin.record.foxglove_messages import timestamp
from teletwin.scene import load_world


def test_timestamps_split_seconds_and_nanoseconds():
    t = timestamp(12.000000250)
    assert (t.sec, t.nsec) == (12, 250)
    with pytest.raises(RecordError, match="finite and >= 0"):
        timestamp(-1.0)
    with pytest.raises(RecordError):
        timestamp(float("nan"))


def test_each_frame_becomes_one_transform_with_its_schema():
    T = SE3.from_rotation_and_translation(SO3.from_z_radians(0.5), [1.0, 2.0, 3.0])
    msg = frame_transforms(1.0, {"a": T, "b": SE3.identity()})
    assert isinstance(msg, FrameTransforms)
    assert FrameTransforms.get_schema().name == "foxglove.FrameTransforms"
    # Encoded protobuf holds the child names and the translation as float64.
    data = msg.encode()
    assert b"world" in data and b"a" in data and np.float64(2.0).tobytes() in data


def test_a_cloud_packs_float32_xyz_and_rgba_bytes():
    pts = np.array([[0.5, -1.0, 2.0], [0.0, 0.0, 1.0]])
    rgb = np.array([[255, 0, 0], [0, 255, 0]], np.uint8)
    msg = point_cloud(0.0, pts, frame_id="world", rgb=rgb)
    assert isinstance(msg, PointCloud)
    packed = pts.astype("<f4").tobytes()[:12] + bytes([255, 0, 0, 255])
    assert packed in msg.encode()
    with pytest.raises(RecordError, match=r"\(N, 3\)"):
        point_cloud(0.0, np.zeros((4, 2)), frame_id="world")
    with pytest.raises(RecordError, match="colours"):
        point_cloud(0.0, pts, frame_id="world", rgb=rgb[:1])


def test_the_scene_and_the_cameras_of_a_mission():
    scene = load_world("smoke-lever").scene
    up = scene_update(0.0, scene.geoms())
    assert isinstance(up, SceneUpdate)
    data = up.encode()
    for name in {g.object for g in scene.geoms()}:
        assert f"twin/{name}".encode() in data
    cam = scene.camera("left")
    cal = camera_calibration(0.0, cam)
    assert isinstance(cal, CameraCalibration)
    assert np.float64(cam.intrinsics.fx).tobytes() in cal.encode()
    assert b"plumb_bob" in cal.encode() and b"camera/left" in cal.encode()


def test_a_mesh_solid_becomes_a_triangle_list_of_its_own_vertices():
    scene = load_world("unknown-object").true_scene()
    mug = scene.objects["mug"].mesh
    assert mug is not None
    data = scene_update(0.0, scene.geoms()).encode()
    without = scene_update(0.0, [g for g in scene.geoms() if g.object != "mug"]).encode()
    assert b"twin/mug" in data
    # Its vertices (object frame, float64) are in the message: a few of them, byte for byte.
    for k in (0, len(mug.vertices_m) // 2, len(mug.vertices_m) - 1):
        assert np.float64(mug.vertices_m[k, 0]).tobytes() in data
    # ≥ 24 bytes a vertex (three doubles) and an index a corner.
    assert len(data) - len(without) > 24 * len(mug.vertices_m) + mug.faces.size
