"""Markers in scene files: strict parsing, corner features that follow the object."""

import cv2
import numpy as np
import pytest

from teletwin.errors import SceneError
from teletwin.scene import FAMILIES, load_scene, parse_scene, save_scene

BOX = {"kind": "box", "position": [1.0, 0.0, 0.5], "rpy": [0.0, 0.0, 0.3], "size": [0.2, 0.3, 0.4]}
M = {"id": 3, "family": "DICT_4X4_50", "size_m": 0.1, "face": "-x", "offset": [0.02, -0.05]}


def _scene(markers, kind_fields=BOX, robot=None):
    data = {"objects": {"crate": {**kind_fields, "markers": markers}}}
    if robot is not None:
        data["robot"] = robot
    return parse_scene(data, source="s.yaml")


def test_corners_are_features_on_the_face_in_opencv_order() -> None:
    s = _scene([M])
    names = [f"crate.marker_3.corner_{k}" for k in range(4)]
    assert set(names) <= set(s.features())
    T = s.T_world_object("crate")
    local = T.inverse().apply(np.stack([s.feature(n).p_world for n in names]))
    # On the -x face, 0.5 mm proud (the plate), a 0.1 m square centred at the offset:
    # seen from outside (−x), face x is −y and face y is +z; corner 0 is top-left.
    assert np.allclose(local[:, 0], -0.1 - 0.0005)
    centre = local.mean(axis=0)
    assert np.allclose(centre[1:], [-0.02, -0.05])
    assert np.allclose(local[0, 1:] - centre[1:], [0.05, 0.05])  # left (+y seen from −x), up
    assert np.allclose(local[2, 1:] - centre[1:], [-0.05, -0.05])
    assert np.allclose(np.linalg.norm(np.diff(local, axis=0, append=local[:1]), axis=1), 0.1)


def test_corners_follow_the_objects_parameters() -> None:
    s = _scene([M])
    moved = s.with_values({"crate.position.y": 0.1, "crate.size.x": 0.3})
    a, b = (
        s.feature("crate.marker_3.corner_0").p_world,
        moved.feature("crate.marker_3.corner_0").p_world,
    )
    R = s.T_world_object("crate").rotation().as_matrix()
    # +0.1 m in world y, and the -x face 5 cm further out along the box's -x axis.
    assert np.allclose(b - a, [0.0, 0.1, 0.0] + R @ [-0.05, 0.0, 0.0])


@pytest.mark.parametrize(
    ("marker", "message"),
    [
        ({**M, "family": "DICT_4X4_5O"}, "unknown marker family 'DICT_4X4_5O'; valid: "),
        ({**M, "id": 50}, "id: 50 is not in DICT_4X4_50, whose ids are 0–49"),
        ({**M, "id": "3"}, "id: expected a whole number"),
        ({**M, "face": "x"}, r"face: expected one of \['\+x'"),
        ({**M, "size_m": 0.0}, "size_m: expected a positive finite number"),
        ({**M, "size": 0.1}, r"unknown field\(s\) \['size'\]"),
        ({**M, "offset": [0.12, 0.0]}, "overhangs the -x face"),
        ({k: v for k, v in M.items() if k != "family"}, r"missing \['family'\]"),
    ],
)
def test_bad_markers_are_refused_naming_file_and_field(marker, message) -> None:
    with pytest.raises(SceneError, match=message) as exc:
        _scene([marker])
    assert "s.yaml: objects.crate.markers[0]" in str(exc.value)


def test_duplicate_ids_wrong_kinds_and_reserved_names_are_refused() -> None:
    with pytest.raises(SceneError, match="DICT_4X4_50 id 3 is also on crate"):
        _scene([M, {**M, "offset": [-0.05, 0.1]}])
    cyl = {"kind": "cylinder", "position": [1, 0, 0.5], "radius": 0.1, "length": 0.3}
    with pytest.raises(SceneError, match="a cylinder has no flat face for markers"):
        _scene([M], kind_fields=cyl)
    with pytest.raises(SceneError, match="'camera' is reserved"):
        parse_scene({"objects": {"camera": BOX}})
    plate = {"id": 3, "family": "DICT_4X4_50", "size_m": 0.05, "position": [0.1, 0, 0.1]}
    with pytest.raises(SceneError, match="id 3 is also on crate"):
        _scene([M], robot={"markers": [plate]})
    with pytest.raises(SceneError, match=r"robot.markers\[0\]: unknown field\(s\) \['face'\]"):
        _scene([], robot={"markers": [{**plate, "face": "+x"}]})


def test_robot_markers_ride_on_the_base() -> None:
    plate = {"id": 7, "family": "apriltag_36h11", "size_m": 0.05, "position": [0.1, 0, 0.2],
             "rpy_deg": [90, 0, 90]}  # fmt: skip
    s = _scene([], robot={"base_position": [0.5, 0.0, 0.0], "markers": [plate]})
    c = np.stack([s.feature(f"robot.marker_7.corner_{k}").p_world for k in range(4)])
    assert np.allclose(c.mean(axis=0), [0.6, 0.0, 0.2])
    moved = s.with_values({"robot.base.yaw": np.pi / 2, "robot.base.position.y": 0.1})
    c2 = np.stack([moved.feature(f"robot.marker_7.corner_{k}").p_world for k in range(4)])
    assert np.allclose(c2.mean(axis=0), [0.5, 0.2, 0.2])


def test_families_are_opencvs_dictionaries() -> None:
    for family, (name, bits, n_ids) in FAMILIES.items():
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
        assert d.markerSize == bits, family
        assert d.bytesList.shape[0] == n_ids, family


def test_builtin_marker_world_and_round_trip(tmp_path) -> None:
    s = load_scene("smoke-lever-markers")
    plain = load_scene("smoke-lever")
    assert [(m.object, m.marker.marker_id) for m in s.markers()] == [
        ("lever", 0), ("box", 1), ("box", 2),
    ]  # fmt: skip
    # The same site otherwise: every parameter of smoke-lever, with the same value.
    assert {n: p.nominal for n, p in plain.parameters.items()} == {
        n: p.nominal for n, p in s.parameters.items()
    }
    assert not plain.markers()
    save_scene(s, tmp_path / "m.yaml")
    back = load_scene(tmp_path / "m.yaml")
    assert back.markers() and len(back.markers()) == 3
    for n, f in s.features().items():
        assert np.allclose(back.feature(n).p_world, f.p_world, atol=1e-8), n


def test_link_markers_follow_the_joint_angles() -> None:
    from teletwin.scene import forward_kinematics

    plate = {"id": 8, "family": "DICT_4X4_50", "size_m": 0.04, "link": "forearm",
             "position": [0.04, 0.0, 0.2], "rpy_deg": [90, 0, 90]}  # fmt: skip
    s = _scene([], robot={"markers": [plate]})
    q = np.array([0.3, 0.2, 0.7, -0.1])
    at_q = s.with_robot_q(q)
    forearm = forward_kinematics(s.robot, q).as_matrix()[2]
    c = np.mean([at_q.feature(f"robot.marker_8.corner_{k}").p_world for k in range(4)], axis=0)
    assert np.allclose(c, forearm[:3, :3] @ [0.04, 0.0, 0.2] + forearm[:3, 3])
    # Without a q the arm is in its home posture, where a site starts.
    home = forward_kinematics(s.robot, s.robot.home_q()).as_matrix()[2]
    c0 = np.mean([s.feature(f"robot.marker_8.corner_{k}").p_world for k in range(4)], axis=0)
    assert np.allclose(c0, home[:3, :3] @ [0.04, 0.0, 0.2] + home[:3, 3])
    (placed,) = at_q.markers()
    assert placed.body == "forearm" and placed.T_body_marker is not None
    with pytest.raises(SceneError, match=r"robot.markers\[0\].link: expected one of \['pedestal'"):
        _scene([], robot={"markers": [{**plate, "link": "elbow"}]})
    with pytest.raises(SceneError, match="must be finite"):
        s.with_robot_q([0.0, np.nan, 0.0, 0.0])
