"""The 3D view's robots: a pose within the drawing tolerance is not sent again."""

import numpy as np
import pytest

from teletwin.console.image_plane import ImagePlane
from teletwin.console.robot_view import robot_pose
from teletwin.console.scene_view import SceneView
from teletwin.scene import load_world


@pytest.fixture(scope="module")
def view():
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    scene = load_world("smoke-lever").scene
    planes = {c: ImagePlane(scene.camera(c)) for c in ("left", "right")}
    yield SceneView(server, scene, planes), scene.robot
    server.stop()


def test_jitter_below_the_tolerance_is_not_sent(view):
    sv, spec = view
    q = np.array([0.1, 0.4, -0.6, 0.3])
    assert sv.draw_robot("ghost", robot_pose(spec, q, 0.05))
    finger = sv._robots["ghost"][4]
    x_sent = finger.position.copy()
    # 1e-6 rad of joint jitter: well under 0.2 mm at the fingers
    assert not sv.draw_robot("ghost", robot_pose(spec, q + 1e-6, 0.05))
    assert finger.position == pytest.approx(x_sent, abs=0.0)
    # 2 mrad at the shoulder moves the fingers by about a millimetre: sent
    assert sv.draw_robot("ghost", robot_pose(spec, q + np.array([0.002, 0, 0, 0]), 0.05))
    assert np.linalg.norm(finger.position - x_sent) > 2e-4


def test_a_changed_opening_is_sent_and_none_hides(view):
    sv, spec = view
    q = np.array([0.0, 0.5, -0.5, 0.0])
    sv.draw_robot("phantom", robot_pose(spec, q, 0.08))
    assert sv.draw_robot("phantom", robot_pose(spec, q, 0.04))  # fingers 2 cm closer each
    assert sv.draw_robot("phantom", None)
    assert not any(n.visible for n in sv._robots["phantom"])
    assert not sv.draw_robot("phantom", None)  # already hidden
    assert sv.draw_robot("phantom", robot_pose(spec, q, 0.04))
    assert all(n.visible for n in sv._robots["phantom"])


def test_the_twin_draws_a_mesh_object_with_its_own_triangles(view):
    sv, _ = view
    scene = load_world("unknown-object").true_scene()
    sv.set_twin(scene)
    nodes = {n.name: n for n in sv._twin_nodes}
    assert len(nodes) == len(scene.geoms())  # table, box, mug: one node each
    (mug,) = [n for name, n in nodes.items() if name.endswith("_mug")]
    truth = scene.objects["mug"].mesh
    assert truth is not None
    assert np.asarray(mug.vertices).shape == truth.vertices_m.shape
    assert np.asarray(mug.faces).shape == truth.faces.shape
