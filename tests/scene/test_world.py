"""Worlds: the hidden errors of the real site, validated when the world is loaded."""

from pathlib import Path

import pytest

from teletwin.errors import SceneError
from teletwin.scene import load_scene, load_world


def _world(tmp_path: Path, errors: str) -> Path:
    path = tmp_path / "w.yaml"
    path.write_text(f"scene: smoke-lever\nerrors:\n{errors}")
    return path


def test_builtin_world_carries_the_papers_error() -> None:
    w = load_world("smoke-lever")
    # 4.5 cm along the line of sight and 1.0 cm across it, turned by 3° (Oyama §4.2).
    assert w.errors["lever.yaw"] == pytest.approx(0.05236)
    assert w.true_value("lever.position.x") == pytest.approx(0.66 + 0.04003)


@pytest.mark.parametrize(
    ("errors", "match"),
    [
        # The lever base is 0.08 m deep: −0.2 m of error leaves −0.12 m.
        (
            "  lever.size.x: -0.2\n",
            r"errors\.lever\.size\.x: -0\.2 m makes it -0\.12 m \(nominal "
            r"0\.08 m\); a size must stay > 0 m",
        ),
        ("  lever.radius: -0.012\n", r"errors\.lever\.radius: -0\.012 m makes it 0 m"),
        ("  fan.radius: -1\n", r"errors\.fan\.radius"),
    ],
)
def test_an_error_that_makes_a_size_not_positive_is_refused(
    tmp_path: Path, errors: str, match: str
) -> None:
    path = _world(tmp_path, errors)
    with pytest.raises(SceneError, match=match) as info:
        load_world(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("errors", "match"),
    [
        ("  lever.yaw: '0.1'\n", r"errors\.lever\.yaw \(m or rad\): expected a number, got '0.1'"),
        ("  lever.yaw: true\n", r"errors\.lever\.yaw \(m or rad\): expected a number, got True"),
        ("  lever.yawn: 0.1\n", r"errors: unknown parameter 'lever.yawn'; nearest valid names"),
        ("  lever.position.x: 1.0e308\n  lever.position.x: 1.0e308\n", r"appears twice"),
    ],
)
def test_errors_are_strict_numbers_of_known_parameters(
    tmp_path: Path, errors: str, match: str
) -> None:
    with pytest.raises(SceneError, match=match):
        load_world(_world(tmp_path, errors))


def test_the_scene_model_refuses_a_non_positive_size_from_any_path() -> None:
    # Not only a world: a calibration or any with_values call that shrinks a size below 0.
    scene = load_scene("smoke-lever")
    with pytest.raises(SceneError, match=r"calibration: lever\.size\.z must be > 0 m, got -0\.01"):
        scene.with_values({"lever.size.z": -0.01}, where="calibration")
    with pytest.raises(SceneError, match=r"box\.size\.y must be > 0 m, got 0 m"):
        scene.with_offsets({"box.size.y": -0.24})


def test_world_top_level_keys_are_checked(tmp_path: Path) -> None:
    path = tmp_path / "w.yaml"
    path.write_text("scene: smoke-lever\nerorrs: {lever.yaw: 0.1}\n")
    with pytest.raises(SceneError, match=r"unknown field\(s\) \['erorrs'\]; valid: \['descr"):
        load_world(path)


def _unmodelled_world(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "w.yaml"
    path.write_text(f"scene: space-ball\nunmodelled:\n{body}")
    return path


def test_unmodelled_objects_are_in_the_true_scene_only(tmp_path: Path) -> None:
    path = _unmodelled_world(
        tmp_path,
        "  mug: {kind: mesh, shape: mug, position: [0.45, 0.1, 0.4], fixed: false}\n"
        "  crate: {kind: box, position: [0.7, 0.2, 0.45], size: [0.1, 0.1, 0.1]}\n",
    )
    w = load_world(path)
    assert sorted(w.unmodelled) == ["crate", "mug"]
    assert "mug" not in w.scene.objects and "crate" not in w.scene.objects
    true = w.true_scene()
    assert true.objects["mug"].kind == "mesh" and not true.objects["mug"].fixed
    assert true.value("mug.position.x") == pytest.approx(0.45)
    assert true.value("crate.size.x") == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ("  ball: {kind: sphere, radius: 0.03}\n", r"unmodelled\.ball: the scene already has"),
        ("  mug: {kind: mesh, shape: mug, colour: [1, 0, 0]}\n", r"unmodelled\.mug: unknown fiel"),
        ("  mug: {kind: mesh}\n", r"unmodelled\.mug: a mesh needs shape: \['bottle', 'bracket'"),
        ("  - mug\n", r"unmodelled: must map object names to object fields"),
        ("  robot: {kind: sphere, radius: 0.03}\n", r"unmodelled: name 'robot' must be an id"),
    ],
)
def test_unmodelled_objects_are_parsed_strictly(tmp_path: Path, body: str, match: str) -> None:
    with pytest.raises(SceneError, match=match):
        load_world(_unmodelled_world(tmp_path, body))


def test_builtin_unknown_object_world_has_a_mug_the_design_data_lacks() -> None:
    import numpy as np

    from teletwin.scene import inverse_kinematics

    w = load_world("unknown-object")
    assert sorted(w.scene.objects) == ["blue_box", "table"]
    assert list(w.unmodelled) == ["mug"]
    true = w.true_scene()
    mug = true.objects["mug"]
    centroid = true.feature("mug.centroid").p_world
    cam = true.camera("rgbd")
    distance = float(np.linalg.norm(centroid - cam.position_world))
    assert 0.6 <= distance <= 1.0  # the 0.6–1.0 m
    p_cam = cam.to_camera(true.T_world_object("mug").apply(mug.mesh.vertices_m))
    uv = cam.intrinsics.project_camera(p_cam)
    assert np.all((uv >= 0) & (uv < [640, 480]))  # all of it in the sensor's image
    # On the table top (z = 0.40) and graspable from above at its centroid.
    assert true.value("mug.position.z") == pytest.approx(0.40)
    assert inverse_kinematics(true.robot, centroid + np.array([0, 0, 0.02]), np.pi / 2) is not None
