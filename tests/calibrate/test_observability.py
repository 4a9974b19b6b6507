"""The observability report names what a set of images cannot separate."""

import numpy as np

from teletwin.calibrate import calibrate, simulate_clicks
from teletwin.scene import load_world

BOX = ("box.position.x", "box.position.y", "box.position.z")
LEFT = ("camera.left.position.x", "camera.left.position.y", "camera.left.position.z")


def _clicks(cameras, features):
    w = load_world("smoke-lever")
    corr = simulate_clicks(
        w.true_scene(),
        cameras=cameras,
        features=features,
        sigma_px=0.5,
        click_sigma_px=0.0,
        rng=np.random.default_rng(0),
    )
    return w, corr


def test_one_camera_cannot_tell_its_shift_from_the_objects() -> None:
    w, corr = _clicks(["left"], "box.*")
    r = calibrate(w.scene, corr.points, [*BOX, *LEFT], rng=np.random.default_rng(0), starts=2)
    # Moving the camera and the box by the same vector changes no pixel: three directions.
    assert len(r.unobservable) == 3
    for u in r.unobservable:
        assert "moving camera left looks the same as moving box" in u.text
        assert set(u.weights) <= {*BOX, *LEFT}
        assert any(n in u.weights for n in BOX) and any(n in u.weights for n in LEFT)
    assert all(np.isinf(r.sigma[n]) for n in (*BOX, *LEFT))
    assert not r.trusted


def test_a_second_fixed_object_separates_them() -> None:
    # The fan and the pipe are design data held fixed: they pin the camera, then the box.
    w, corr = _clicks(["left"], ["box.*", "fan.*", "pipe_b.*"])
    r = calibrate(w.scene, corr.points, [*BOX, *LEFT], rng=np.random.default_rng(0), starts=2)
    assert r.unobservable == ()
    for n in (*BOX, *LEFT):
        # Noise-free clicks: the truth (the world moves only the lever) to 0.1 mm.
        assert abs(r.estimate[n] - w.true_value(n)) < 1e-4, n
