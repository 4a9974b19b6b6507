"""Named parameters, feature geometry, worlds."""

from pathlib import Path

import numpy as np
import pytest

from teletwin.errors import SceneError
from teletwin.scene import load_scene, load_world
from teletwin.scene.visibility import visible_features


@pytest.fixture
def box_scene(make_scene):
    return make_scene(
        {
            "crate": {
                "kind": "box",
                "position": [1.0, 0.0, 0.5],
                "rpy": [0, 0, 0.0],
                "size": [0.2, 0.4, 0.6],
            },
            "knob": {
                "kind": "button",
                "parent": "crate",
                "face": "-x",
                "position": [-0.1, 0.05, 0.1],
                "radius": 0.02,
                "length": 0.01,
            },
        },
        camera_at=[0.0, 0.0, 0.5],
        look_at=[1.0, 0.0, 0.5],
        f_px=500.0,
    )


def test_parameter_names_follow_the_schema() -> None:
    s = load_scene("smoke-lever")
    for name in (
        "lever.position.x",
        "lever.yaw",
        "lever.size.z",
        "lever.length",
        "lever.radius",
        "pipe_a.radius",
        "pipe_a.length",
        "fan.radius",
        "box.size.y",
    ):
        assert name in s.parameters
    assert s.parameters["lever.position.x"].sigma == 0.05
    assert s.parameters["lever.yaw"].unit == "rad"


def test_box_corners_and_button_on_face(box_scene) -> None:
    s = box_scene
    f = s.features()
    np.testing.assert_allclose(f["crate.corner_pxpypz"].p_world, [1.1, 0.2, 0.8])
    np.testing.assert_allclose(f["crate.corner_mxmymz"].p_world, [0.9, -0.2, 0.2])
    # The button sits on the -x face (x = 0.9) and protrudes 1 cm towards -x.
    np.testing.assert_allclose(f["knob.center"].p_world, [0.89, 0.05, 0.6], atol=1e-12)
    # Moving the box moves its button with it.
    moved = s.with_offsets({"crate.position.y": 0.1})
    np.testing.assert_allclose(moved.feature("knob.center").p_world, [0.89, 0.15, 0.6], atol=1e-12)


def test_lever_handle_geometry() -> None:
    s = load_scene("smoke-lever")
    root = s.feature("lever.handle_root").p_world
    tip = s.feature("lever.handle_tip").p_world
    # Handle 0.25 m, vertical at angle 0.
    np.testing.assert_allclose(tip - root, [0.0, 0.0, 0.25], atol=1e-12)
    # Pulled 60°: the tip swings towards the robot (world -x, the hinge face's side), down.
    pulled = s.with_joint("lever", np.radians(60.0))
    t60 = pulled.feature("lever.handle_tip").p_world
    np.testing.assert_allclose(t60 - root, [-0.25 * np.sin(np.radians(60)), 0, 0.125], atol=1e-12)
    hinge = s.joints()[0]
    assert hinge.kind == "hinge" and hinge.object == "lever"
    # The hinge axis is horizontal.
    axis = hinge.T_world_joint.rotation().as_matrix()[:, 2]
    assert abs(axis[2]) < 1e-12


def test_visibility_hides_back_corners(box_scene) -> None:
    s = box_scene
    seen = {f.name for f in visible_features(s.features(), s.camera("c"))}
    # The camera looks along +x at the box's -x face, level with its centre: only the
    # four corners of that face are seen.
    corners = {n for n in seen if n.startswith("crate.corner")}
    assert corners == {
        "crate.corner_mxpypz",
        "crate.corner_mxpymz",
        "crate.corner_mxmypz",
        "crate.corner_mxmymz",
    }
    assert "knob.center" in seen


def test_unknown_parameter_lists_nearest() -> None:
    s = load_scene("smoke-lever")
    with pytest.raises(SceneError, match=r"nearest valid names: \['lever.position.x'"):
        s.with_values({"lever.postion.x": 1.0})
    with pytest.raises(SceneError, match=r"unknown feature 'lever\.handle_top'"):
        s.feature("lever.handle_top")


def test_default_world_has_the_paper_error() -> None:
    w = load_world("smoke-lever")
    truth, model = w.true_scene(), w.scene
    cams = [model.camera("left").position_world, model.camera("right").position_world]
    mid = np.mean(cams, axis=0)
    p_model = model.T_world_object("lever").translation()
    p_true = truth.T_world_object("lever").translation()
    los = (p_model - mid) / np.linalg.norm(p_model - mid)
    e = p_true - p_model
    along = e @ los
    across = np.linalg.norm(e - along * los)
    # Oyama §4.2: 1.0 cm across and 4.5 cm along the line of sight; plus 3° of yaw.
    assert along == pytest.approx(0.045, abs=1e-3)
    assert across == pytest.approx(0.010, abs=1e-3)
    assert np.degrees(w.errors["lever.yaw"]) == pytest.approx(3.0, abs=0.01)


def test_world_file_with_unknown_parameter(tmp_path: Path) -> None:
    p = tmp_path / "w.yaml"
    p.write_text("scene: smoke-lever\nerrors:\n  lever.position.q: 0.01\n")
    with pytest.raises(SceneError, match=r"w.yaml: errors: unknown parameter 'lever.position.q'"):
        load_world(p)
