"""The scripted operator's eye: edge matching puts clicks where features appear."""

import numpy as np

from teletwin.clock import SimClock
from teletwin.master.eye import click_features
from teletwin.scene import load_world
from teletwin.sim import SimSite


def test_clicks_land_on_the_true_corners_in_the_image() -> None:
    world = load_world("smoke-lever")
    truth, model = world.true_scene(), world.scene
    cam = model.camera("left")
    site = SimSite(world, clock=SimClock())
    real = site.render("left").rgb  # the real site, as its camera sees it
    site.close()
    feats = [n for n in model.features() if n.startswith("lever.base_corner")]
    clicks = click_features(
        real,
        model,
        cam,
        features=feats,
        rng=np.random.default_rng(0),
        scatter_px=0.0,
        misclick_prob=0.0,
    )
    assert len(clicks) >= 5
    errors = []
    for c in clicks:
        true_px = truth.camera("left").project(truth.feature(c.feature).p_world[None]).pixels[0]
        predicted = cam.project(model.feature(c.feature).p_world[None]).pixels[0]
        errors.append(np.linalg.norm(np.array(c.pixel) - true_px))
        # The design data is several pixels off; the click is not.
        assert np.linalg.norm(predicted - true_px) > 2.0
    assert np.median(errors) < 1.0


def test_nothing_is_clicked_on_a_blank_image() -> None:
    world = load_world("smoke-lever")
    blank = np.full((480, 640, 3), 128, np.uint8)
    feats = [n for n in world.scene.features() if n.startswith("lever.")]
    assert (
        click_features(
            blank,
            world.scene,
            world.scene.camera("left"),
            features=feats,
            rng=np.random.default_rng(0),
        )
        == []
    )
