"""Seeded variants of the unknown-object world: shapes, places, colours for 20 seeds."""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.errors import SceneError
from teletwin.scene import UNKNOWN_OBJECT_SHAPES, inverse_kinematics, unknown_object_world

SEEDS = range(20)


@pytest.fixture(scope="module")
def worlds():
    return [unknown_object_world(s) for s in SEEDS]


def test_twenty_seeds_cover_every_shape_closed_and_unknown_to_the_design(worlds) -> None:
    names = [next(iter(w.unmodelled)) for w in worlds]
    assert {n: names.count(n) for n in UNKNOWN_OBJECT_SHAPES} == {
        "mug": 7,
        "bottle": 7,
        "bracket": 6,
    }
    for w, name in zip(worlds, names, strict=True):
        obj = w.unmodelled[name]
        assert obj.mesh is not None and obj.mesh.is_closed
        assert name not in w.scene.objects  # the master's design data does not have it
        assert not obj.fixed
    # Colours and places differ between seeds.
    assert len({w.unmodelled[n].rgba for w, n in zip(worlds, names, strict=True)}) == 20


def test_every_variant_is_in_view_in_reach_on_the_table_and_clear_of_the_box(worlds) -> None:
    for w in worlds:
        true = w.true_scene()
        name = next(iter(w.unmodelled))
        obj = true.objects[name]
        assert obj.mesh is not None
        v = true.T_world_object(name).apply(obj.mesh.vertices_m)
        assert v[:, 2].min() == pytest.approx(0.40, abs=1e-9)  # standing on the table top
        cam = true.camera("rgbd")
        c = true.feature(f"{name}.centroid").p_world
        assert 0.6 <= np.linalg.norm(c - cam.position_world) <= 1.0
        uv = cam.intrinsics.project_camera(cam.to_camera(v))
        assert np.all((uv >= 10) & (uv < [630, 470]))
        assert inverse_kinematics(true.robot, c + np.array([0, 0, 0.02]), np.pi / 2) is not None
        # Footprints apart: the object's vertices ≥ 1 cm from the box's (half-diagonal) disc.
        box = true.T_world_object("blue_box").translation()
        half_diag = 0.5 * np.hypot(0.08, 0.08)
        assert np.min(np.linalg.norm(v[:, :2] - box[:2], axis=1)) > half_diag + 0.01


def test_a_seed_gives_the_same_world_and_a_negative_seed_is_refused() -> None:
    a, b = unknown_object_world(7), unknown_object_world(7)
    oa, ob = a.unmodelled["bottle"], b.unmodelled["bottle"]
    assert oa == ob
    with pytest.raises(SceneError, match=r"seed must be ≥ 0, got -1"):
        unknown_object_world(-1)
