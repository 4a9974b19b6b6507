"""The display modes composite the twin over the real frame as the paper's superimposer does."""

import numpy as np
import pytest

from teletwin.console.display import Compositor, Marker, draw_markers
from teletwin.errors import ConsoleError
from teletwin.render import KEY_RGB, draw_wireframe, render_virtual
from teletwin.scene import load_scene

SCENE = load_scene("smoke-lever")
CAM = SCENE.camera("left")


@pytest.fixture(scope="module")
def real():
    rng = np.random.default_rng(0)
    k = CAM.intrinsics
    return rng.integers(0, 256, (k.height, k.width, 3), dtype=np.uint8)


def test_real_mode_is_the_frame(real):
    assert Compositor().compose("real", real, SCENE, CAM) is real


def test_chroma_key_shows_the_real_image_only_where_the_virtual_is_key_blue(real):
    virtual = render_virtual(SCENE, CAM)
    key = np.all(virtual == np.asarray(KEY_RGB, np.uint8), axis=2)
    assert 0.1 < key.mean() < 0.95  # the scene covers part of the image
    out = Compositor().compose("chroma", real, SCENE, CAM, opacity=1.0)
    assert np.array_equal(out[key], real[key])
    assert np.array_equal(out[~key], virtual[~key])
    # at opacity 0 the overlay is gone
    assert np.array_equal(Compositor().compose("chroma", real, SCENE, CAM, opacity=0.0), real)


def test_cached_wireframe_layer_matches_drawing_on_the_frame(real):
    # The premultiplied layer reproduces cv2's anti-aliased lines drawn on the frame itself
    # to within rounding (a couple of grey levels), at a fraction of the cost per frame.
    direct = draw_wireframe(real, SCENE, CAM, colors=(255, 214, 0))
    out = Compositor().compose("wireframe", real, SCENE, CAM, opacity=1.0)
    diff = np.abs(out.astype(int) - direct.astype(int))
    assert (direct != real).any(axis=2).sum() > 2000  # the wireframe draws many pixels
    assert np.percentile(diff, 99.9) <= 3
    assert np.array_equal(Compositor().compose("wireframe", real, SCENE, CAM, opacity=0.0), real)


def test_virtual_mode_replaces_the_key_with_a_dark_background(real):
    out = Compositor().compose("virtual", real, SCENE, CAM)
    assert not np.all(out == np.asarray(KEY_RGB, np.uint8), axis=2).any()


def test_a_new_twin_scene_is_drawn_anew(real):
    comp = Compositor()
    a = comp.compose("virtual", real, SCENE, CAM).copy()
    moved = SCENE.with_offsets({"lever.position.y": 0.05})
    b = comp.compose("virtual", real, moved, CAM)
    assert (a != b).any(axis=2).sum() > 500


def test_missing_frame_shows_black_and_bad_input_is_refused(real):
    comp = Compositor()
    assert comp.compose("real", None, SCENE, CAM).max() == 0
    with pytest.raises(ConsoleError, match="display mode"):
        comp.compose("xray", real, SCENE, CAM)  # type: ignore[arg-type]
    with pytest.raises(ConsoleError, match="opacity"):
        comp.compose("chroma", real, SCENE, CAM, opacity=1.5)
    with pytest.raises(ConsoleError, match="expected"):
        comp.compose("wireframe", real[:100], SCENE, CAM)


def test_markers_are_drawn_where_asked():
    img = np.zeros((100, 100, 3), np.uint8)
    out = draw_markers(img, [Marker((50.0, 40.0), "real", "1")])
    assert out[40, 50].any() and not out[90, 10].any()
    assert img.max() == 0  # the input is not modified
