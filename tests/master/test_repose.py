"""master.repose: a moved crate found by change detection and re-posed by ICP, known answers.

The same site as tests/master/test_change.py: a table, a 10 × 8 × 8 cm crate and a 6 cm
block, a Kinect 0.9 m away; the true crate is moved and turned, the frame is z-buffered and
passed through the Kinect v1 noise model.
"""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.camera import Camera, Intrinsics, add_kinect_noise, look_at
from teletwin.errors import MasterError
from teletwin.geometry import SE3, SO3
from teletwin.master.change import ChangeFinding, detect_changes
from teletwin.master.repose import repose_object
from teletwin.render import Mesh, render_depth

K = Intrinsics(580.0, 580.0, 319.5, 239.5, 640, 480)
CAMERA = Camera("kinect", K, look_at([0.55, -0.45, 0.55], [0.0, 0.0, 0.03]))


def _box(name: str, T: SE3, size: tuple[float, float, float]) -> Mesh:
    h = 0.5 * np.asarray(size)
    v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = [(a, b, c) for a, b, c, d in quads] + [(a, c, d) for a, b, c, d in quads]
    return Mesh(name, name, T.apply(v), np.asarray(f, dtype=np.int32), (1, 1, 1, 1))


CRATE_SIZE = (0.10, 0.08, 0.08)
T_CRATE = SE3.from_translation([0.05, 0.02, 0.04])
TABLE = _box("table", SE3.from_translation([0.0, 0.0, -0.01]), (1.2, 1.2, 0.02))
BLOCK = _box("block", SE3.from_translation([-0.12, 0.12, 0.03]), (0.06, 0.06, 0.06))
TWIN = [TABLE, _box("crate", T_CRATE, CRATE_SIZE), BLOCK]


@pytest.mark.parametrize(
    ("seed", "dx", "dy", "yaw_deg"),
    [(0, 0.03, -0.02, 8.0), (1, -0.04, 0.0, -6.0), (2, 0.0, 0.05, 3.0)],
)
def test_moved_crate_is_reposed_within_two_mm_and_one_degree(seed, dx, dy, yaw_deg) -> None:
    T_true = SE3.from_rotation_and_translation(
        SO3.from_z_radians(np.radians(yaw_deg)), T_CRATE.translation() + np.array([dx, dy, 0.0])
    )
    world = [TABLE, _box("crate", T_true, CRATE_SIZE), BLOCK]
    rng = np.random.default_rng(seed)
    frame = add_kinect_noise(render_depth(world, CAMERA).depth_m, rng)
    moved = detect_changes(frame, TWIN, CAMERA).of_kind("moved")
    assert [f.object for f in moved] == ["crate"]
    res = repose_object(moved[0], frame, CAMERA, TWIN, T_CRATE, rng)
    dt = np.linalg.norm(res.T_world_object.translation() - T_true.translation())
    dr = np.degrees(
        np.linalg.norm((res.T_world_object.rotation() @ T_true.rotation().inverse()).log())
    )
    # The goal: 2 mm / 1° after the update.
    assert dt < 2e-3 and dr < 1.0
    assert res.converged


def test_only_a_move_can_be_reposed() -> None:
    f = ChangeFinding("missing", "crate", np.zeros(3), 100, 0)
    with pytest.raises(MasterError, match="'moved'"):
        repose_object(f, np.zeros((480, 640)), CAMERA, TWIN, T_CRATE, np.random.default_rng(0))
    g = ChangeFinding("moved", "lever", np.zeros(3), 100, 1)
    with pytest.raises(MasterError, match="no mesh of 'lever'"):
        repose_object(g, np.zeros((480, 640)), CAMERA, TWIN, T_CRATE, np.random.default_rng(0))
