"""Virtual image, wireframe and superimposition."""

from dataclasses import replace

import numpy as np
import pytest

from teletwin.errors import RenderError
from teletwin.render import (
    KEY_RGB,
    alpha_blend,
    chroma_key,
    draw_wireframe,
    render_virtual,
    scene_meshes,
    visible_segments,
)
from teletwin.scene import load_scene


@pytest.fixture
def front_box(make_scene):
    return make_scene(
        {
            "crate": {
                "kind": "box",
                "position": [1.0, 0.0, 0.5],
                "size": [0.2, 0.4, 0.3],
                "color": [0.8, 0.2, 0.2],
            }
        },
        camera_at=[0.0, 0.0, 0.5],
        look_at=[1.0, 0.0, 0.5],
        f_px=500.0,
    )


def test_hidden_edges_of_a_box_are_removed(front_box) -> None:
    s = front_box
    # Looking straight at the -x face: only its 4 edges face the camera.
    assert len(visible_segments(s, s.camera("c"))) == 4
    assert len(visible_segments(s, s.camera("c"), hidden=False)) == 12


def test_wireframe_lands_on_projected_corners(front_box) -> None:
    s = front_box
    cam = s.camera("c")
    img = draw_wireframe(np.zeros((480, 640, 3), np.uint8), s, cam, colors=(255, 255, 255))
    for name in ("crate.corner_mxpypz", "crate.corner_mxmymz"):
        u, v = np.round(cam.project(s.feature(name).p_world[None]).pixels[0]).astype(int)
        assert img[v, u].max() > 100, name
    assert img.sum() > 0 and (img.max(axis=2) > 0).mean() < 0.02  # thin lines only
    with pytest.raises(RenderError, match="camera 'c' is 640x480"):
        draw_wireframe(np.zeros((10, 10, 3), np.uint8), s, cam)


def test_virtual_image_covers_the_object_and_keeps_the_key_for_background(front_box) -> None:
    s = front_box
    cam = s.camera("c")
    img = render_virtual(s, cam)
    key = np.all(img == KEY_RGB, axis=2)
    # The -x face spans 0.4 m × 0.3 m at 0.9 m with f = 500: about 222 × 167 px.
    covered = (~key).sum()
    assert covered == pytest.approx(222 * 167, rel=0.05)
    assert tuple(img[240, 320]) != KEY_RGB


def test_key_colour_never_appears_on_a_surface(front_box) -> None:
    s = front_box
    meshes = [replace(m, rgba=(0.0, 0.0, 1.0, 1.0)) for m in scene_meshes(s)]
    keyed = render_virtual(s, s.camera("c"), meshes=meshes)
    grey = render_virtual(s, s.camera("c"), meshes=meshes, background=(9, 9, 9))
    surface = ~np.all(grey == (9, 9, 9), axis=2)
    assert surface.sum() > 10_000
    assert not np.any(np.all(keyed[surface] == KEY_RGB, axis=1))


def test_chroma_key_and_alpha_blend() -> None:
    virtual = np.zeros((4, 4, 3), np.uint8)
    virtual[:] = KEY_RGB
    virtual[0, 0] = (10, 20, 30)
    real = np.full((4, 4, 3), 200, np.uint8)
    out = chroma_key(virtual, real)
    assert tuple(out[0, 0]) == (10, 20, 30) and tuple(out[1, 1]) == (200, 200, 200)
    mix = alpha_blend(np.zeros_like(real), real, opacity=0.25)
    assert tuple(mix[2, 2]) == (150, 150, 150)
    with pytest.raises(RenderError, match="opacity"):
        alpha_blend(real, real, opacity=1.5)
    with pytest.raises(RenderError, match="both be"):
        chroma_key(virtual, real[:2])


def test_smoke_lever_renders_every_object() -> None:
    s = load_scene("smoke-lever")
    img = render_virtual(s, s.camera("left"), background=(0, 0, 0))
    # The lever (red) and the button (green) are drawn where they project.
    for feat in ("lever.base_corner_pxpypz", "fan_button.center"):
        assert feat in s.features()
    u, v = np.round(
        s.camera("left").project(s.feature("fan_button.center").p_world[None]).pixels[0]
    ).astype(int)
    r, g, b = img[v, u]
    assert g > r and g > b
