"""``mesh`` objects in scene files, the writer and the programmatic constructor."""

from __future__ import annotations

import numpy as np
import pytest

from teletwin.errors import SceneError
from teletwin.geometry import SE3, SO3
from teletwin.scene import load_scene, mug_mesh, parse_scene, scene_to_mapping

_CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
_CUBE_F = [
    [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
    [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
]  # fmt: skip


def _scene(obj: dict) -> dict:
    return {"objects": {"thing": obj}}


def test_a_procedural_mesh_object_has_its_pose_centroid_and_rim_edges() -> None:
    s = parse_scene(
        _scene(
            {
                "kind": "mesh", "shape": "mug", "dimensions": {"radius": 0.035},
                "position": [0.5, 0.1, 0.4], "rpy_deg": [0, 0, 90], "fixed": False,
            }
        )
    )  # fmt: skip
    obj = s.objects["thing"]
    assert obj.parameter_names() == [
        f"thing.{k}" for k in ("position.x", "position.y", "position.z", "roll", "pitch", "yaw")
    ]
    (geom,) = s.geoms()
    assert geom.shape == "mesh" and geom.mesh == mug_mesh(radius=0.035)
    # The handle (+x of the object) turned 90° points along world +y.
    c = s.feature("thing.centroid").p_world
    local = obj.mesh.centroid_m  # type: ignore[union-attr]
    np.testing.assert_allclose(c, [0.5 - local[1], 0.1 + local[0], 0.4 + local[2]], atol=1e-12)
    assert local[0] > 0.001  # the handle pulls the centroid towards +x
    # Edges: the mug's sharp edges, moved with the pose; their normals rotated too.
    edges = s.edges()
    assert len(edges) == len(obj.mesh.sharp_edges()[0])  # type: ignore[union-attr]
    top = [e for e in edges if np.isclose(e.a_world[2], 0.5) and np.isclose(e.b_world[2], 0.5)]
    assert len(top) == 2 * 64  # the rim's outer and inner circles


def test_mesh_objects_round_trip_through_the_writer() -> None:
    s = parse_scene(
        {
            "objects": {
                "mug": {"kind": "mesh", "shape": "bracket", "dimensions": {"width": 0.05}},
                "cube": {"kind": "mesh", "vertices": _CUBE_V.tolist(), "faces": _CUBE_F},
            }
        }
    )
    back = parse_scene(scene_to_mapping(s))
    assert back.objects["mug"].mesh == s.objects["mug"].mesh
    assert back.objects["mug"].mesh.recipe["width"] == 0.05  # type: ignore[union-attr]
    assert back.objects["cube"].mesh == s.objects["cube"].mesh
    assert back.objects["cube"].mesh.volume_m3 == pytest.approx(1.0)  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("obj", "match"),
    [
        ({"kind": "mesh", "shape": "vase"}, r"thing\.shape: 'vase' is not one of \['bottle'"),
        ({"kind": "mesh", "shape": "mug", "dimensions": {"radius": "4cm"}}, r"expected a numb"),
        ({"kind": "mesh", "shape": "mug", "dimensions": {"wall": 0.05}}, r"need wall < radius"),
        (
            {"kind": "mesh", "shape": "mug", "vertices": [[0, 0, 0]], "faces": [[0, 0, 0]]},
            r"give shape: \(and dimensions:\) or vertices: and faces:",
        ),
        ({"kind": "mesh", "vertices": [[0, 0, 0]]}, r"a mesh needs shape: .* or both vertices"),
        (
            {"kind": "mesh", "vertices": _CUBE_V.tolist(), "faces": [[0, 1, 9]]},
            r"faces index vertices 0…9; valid: 0…7",
        ),
        ({"kind": "mesh", "vertices": _CUBE_V.tolist(), "faces": [[0, 1]]}, r"three vertex"),
        ({"kind": "mesh", "shape": "mug", "size": [1, 1, 1]}, r"thing\.size: a mesh has no size"),
        ({"kind": "box", "size": [1, 1, 1], "shape": "mug"}, r"only a mesh object \(kind: mesh"),
        ({"kind": "mesh", "dimensions": {"radius": 0.04}}, r"dimensions: only with shape"),
    ],
)
def test_mesh_fields_are_parsed_strictly(obj: dict, match: str) -> None:
    with pytest.raises(SceneError, match=match):
        parse_scene(_scene(obj), source="s.yaml")


def test_with_mesh_object_adds_a_reconstructed_surface_to_the_twin() -> None:
    twin = load_scene("unknown-object")
    T = SE3.from_rotation_and_translation(SO3.from_z_radians(0.3), np.array([0.55, 0.05, 0.4]))
    out = twin.with_mesh_object("found", _CUBE_V * 0.05, np.array(_CUBE_F), T_world_object=T)
    assert "found" not in twin.objects  # a new scene; the old one unchanged
    obj = out.objects["found"]
    assert obj.kind == "mesh" and not obj.fixed
    assert out.value("found.yaw") == pytest.approx(0.3)
    assert out.value("found.position.z") == pytest.approx(0.4)
    np.testing.assert_allclose(
        out.feature("found.centroid").p_world, T.apply(np.full(3, 0.025)), atol=1e-12
    )
    # World-frame vertices without a pose: the object sits at the identity.
    at_origin = twin.with_mesh_object("found", _CUBE_V, np.array(_CUBE_F))
    assert at_origin.value("found.position.x") == 0.0
    moved = out.with_values({"found.position.x": 0.6})
    assert moved.feature("found.centroid").p_world[0] > out.feature("found.centroid").p_world[0]
    with pytest.raises(SceneError, match=r"table: already a box in this scene"):
        twin.with_mesh_object("table", _CUBE_V, np.array(_CUBE_F))
    with pytest.raises(SceneError, match=r"found\.mass_kg: must be a positive finite number"):
        twin.with_mesh_object("found", _CUBE_V, np.array(_CUBE_F), mass_kg=0.0)
    with pytest.raises(SceneError, match=r"mesh faces must be \(F ≥ 1, 3\)"):
        twin.with_mesh_object("found", _CUBE_V, np.zeros((0, 3), dtype=int))
    assert sorted(out.without_object("found").objects) == sorted(twin.objects)
