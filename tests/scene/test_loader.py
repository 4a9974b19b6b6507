"""Scene files: validation errors name the file and the field; built-in scenes."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from teletwin.errors import SceneError
from teletwin.scene import builtin_scene_names, load_scene, parse_scene
from teletwin.scene.writer import save_scene

MINIMAL = {
    "objects": {
        "crate": {"kind": "box", "position": [1.0, 0.0, 0.5], "size": [0.2, 0.3, 0.4]},
    }
}


def _write(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / "scene.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_smoke_lever_matches_the_design() -> None:
    s = load_scene("smoke-lever")
    assert {"lever", "box", "fan_button", "fan", "pipe_a", "pipe_b"} <= set(s.objects)
    left, right = s.camera("left"), s.camera("right")
    # Stereo pair: baseline 0.12 m, 640x480, f ≈ 525 px.
    assert np.linalg.norm(left.position_world - right.position_world) == pytest.approx(0.12)
    assert (left.intrinsics.width, left.intrinsics.height, left.intrinsics.fx) == (640, 480, 525)
    # The lever is about 1.0 m in front of the pair, its handle about 0.25 m long.
    mid = 0.5 * (left.position_world + right.position_world)
    lever = s.T_world_object("lever").translation()
    assert 0.9 < np.linalg.norm(lever - mid) < 1.1
    assert s.value("lever.length") == pytest.approx(0.25)
    assert "smoke-lever" in builtin_scene_names()


@pytest.mark.parametrize(
    ("patch", "match"),
    [
        ({"kind": "cone"}, r"objects\.crate\.kind: 'cone' is not one of"),
        ({"size": [0.2, 0.3]}, r"objects\.crate\.size: expected 3 numbers"),
        ({"size": [0.2, -0.3, 0.4]}, r"objects\.crate\.size: sizes must be > 0"),
        ({"colour": [1, 0, 0]}, r"objects\.crate: unknown field\(s\) \['colour'\]"),
        ({"color": [0, 0, 1]}, r"chroma key"),
        ({"sigma": {"radius": 0.1}}, r"sigma\.radius: not a parameter of a box"),
        ({"mass_kg": "heavy"}, r"mass_kg: expected a number"),
        ({"radius": 0.1}, r"crate\.radius: a box has no radius"),
        # Strict types: what used to crash (TypeError) or be read as something else.
        ({"color": 5}, r"crate\.color: expected 3 or 4 numbers, got 5"),
        ({"color": "red"}, r"crate\.color: expected 3 or 4 numbers, got 'red'"),
        ({"kind": ["box"]}, r"crate\.kind: \['box'\] is not one of"),
        ({"fixed": "false"}, r"crate\.fixed: expected true or false \(unquoted\), got 'false'"),
        ({"fixed": 0}, r"crate\.fixed: expected true or false"),
        ({"size": ["0.2", 0.3, 0.4]}, r"crate\.size: expected 3 numbers, got \['0.2', 0.3, 0.4\]"),
        ({"position": [1, True, 0]}, r"crate\.position: expected 3 numbers"),
        ({"mass_kg": "2.5"}, r"crate\.mass_kg: expected a number, got '2.5'"),
        ({"mass_kg": float("inf")}, r"crate\.mass_kg: expected a positive finite number"),
    ],
)
def test_errors_name_file_and_field(tmp_path: Path, patch: dict, match: str) -> None:
    data = {"objects": {"crate": {**MINIMAL["objects"]["crate"], **patch}}}
    path = _write(tmp_path, data)
    with pytest.raises(SceneError, match=match) as info:
        load_scene(path)
    assert str(path) in str(info.value)
    assert len(str(info.value)) < 400


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"name": 5}, r"name: expected a string, got 5"),
        ({"nmae": "x"}, r"top level: unknown field\(s\) \['nmae'\]; valid: \['cameras'"),
        (
            {"cameras": {"c": {"intrinsics": {}, "positon": [0, 0, 1]}}},
            r"cameras\.c: unknown "
            r"field\(s\) \['positon'\]; valid: \['distortion', 'intrinsics', 'look_at'",
        ),
        ({"cameras": {"c": {"intrinsics": {"f": 1}}}}, r"cameras\.c\.intrinsics: unknown field"),
        ({"cameras": {5: {}}}, r"cameras: name 5 must be an identifier"),
        ({"robot": {"forearm_m": "0.4"}}, r"robot\.forearm_m: expected a number, got '0.4'"),
        ({"robot": {"base_yaw": True}}, r"robot\.base_yaw: expected a number, got True"),
        ({"robot": {"base_yaw": 10**400}}, r"robot\.base_yaw: expected a finite number"),
        ({"robot": {"hand": 0.2}}, r"robot: unknown field\(s\) \['hand'\]; valid: "),
    ],
)
def test_top_level_camera_and_robot_fields_are_strict(data: dict, match: str) -> None:
    with pytest.raises(SceneError, match=match):
        parse_scene({**MINIMAL, **data}, source="s.yaml")


def test_camera_size_must_be_whole_pixels() -> None:
    intr = {"fx": 525, "fy": 525, "cx": 319.5, "cy": 239.5, "width": 640.5, "height": 480}
    cam = {"intrinsics": intr, "position": [0, 0, 1], "look_at": [1, 0, 0.5]}
    with pytest.raises(SceneError, match=r"intrinsics\.width: expected a positive whole number"):
        parse_scene({**MINIMAL, "cameras": {"c": cam}}, source="s.yaml")


def test_quoted_false_does_not_bolt_the_ball_down(tmp_path: Path) -> None:
    ball = "objects:\n  ball: {kind: sphere, position: [1, 0, 0.5], radius: 0.1, fixed: %s}\n"
    (tmp_path / "a.yaml").write_text(ball % "false")
    assert load_scene(tmp_path / "a.yaml").objects["ball"].fixed is False
    (tmp_path / "b.yaml").write_text(ball % "'false'")
    with pytest.raises(SceneError, match=r"b.yaml: objects\.ball\.fixed: expected true or false"):
        load_scene(tmp_path / "b.yaml")


def test_unknown_scene_lists_builtins() -> None:
    with pytest.raises(SceneError, match="smoke-lever"):
        load_scene("no-such-scene")


def test_button_needs_a_box_parent(tmp_path: Path) -> None:
    data = {
        "objects": {
            "crate": MINIMAL["objects"]["crate"],
            "b": {"kind": "button", "parent": "crat", "face": "-x", "radius": 0.02, "length": 0.01},
        }
    }
    with pytest.raises(SceneError, match=r"b\.parent: 'crat' is not a box; boxes: \['crate'\]"):
        load_scene(_write(tmp_path, data))


def test_yaml_exponent_without_sign_is_a_number(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(
        "objects:\n  crate: {kind: box, position: [1, 0, 0.5], size: [0.2, 0.3, 0.4], "
        "stiffness_n_per_m: 2.0e4}\n"
    )
    assert load_scene(path).objects["crate"].stiffness_n_per_m == 2.0e4


def test_writer_round_trips(tmp_path: Path) -> None:
    s = load_scene("smoke-lever").with_values({"lever.position.x": 0.7, "lever.yaw": 3.0})
    save_scene(s, tmp_path / "out.yaml")
    back = load_scene(tmp_path / "out.yaml")
    for name, p in s.parameters.items():
        assert back.parameters[name].nominal == pytest.approx(p.nominal, abs=1e-9), name
    f0, f1 = s.features(), back.features()
    for name in f0:
        np.testing.assert_allclose(f1[name].p_world, f0[name].p_world, atol=1e-8)
    for cam in s.cameras:
        np.testing.assert_allclose(
            back.cameras[cam].T_world_camera.as_matrix(),
            s.cameras[cam].T_world_camera.as_matrix(),
            atol=1e-8,
        )


def test_parse_scene_rejects_empty() -> None:
    with pytest.raises(SceneError, match="objects: required"):
        parse_scene({"objects": {}})


def test_numpy_numbers_from_python_callers_are_numbers() -> None:
    crate = {
        "kind": "box",
        "position": np.array([1.0, 0.0, 0.5]),
        "size": [np.float32(0.2), np.int64(1), 0.4],
        "mass_kg": np.int64(3),
        "fixed": np.bool_(True),
    }
    obj = parse_scene({"objects": {"crate": crate}}).objects["crate"]
    assert obj.values["size.y"] == 1.0 and obj.mass_kg == 3.0 and obj.fixed is True
    with pytest.raises(SceneError, match=r"crate\.mass_kg: expected a number, got np\.True_"):
        parse_scene({"objects": {"crate": {**crate, "mass_kg": np.bool_(True)}}})
