"""The console's calibration workflow: clicks, pairing, refusals that say what to do, estimate."""

import numpy as np
import pytest

from teletwin.console.calibration import (
    CalibrationWorkflow,
    min_pairs,
    next_best_markdown,
    result_markdown,
)
from teletwin.errors import ConsoleError
from teletwin.scene import load_world
from teletwin.scene.visibility import visible_features

LEVER_POSE = ("lever.position.x", "lever.position.y", "lever.position.z", "lever.yaw")
WORLD = load_world("smoke-lever")
NOMINAL = WORLD.scene
TRUTH = WORLD.true_scene()
SIZE = (640, 480)


def _pixel(scene, cam, name):
    return tuple(scene.camera(cam).project_pixels(scene.feature(name).p_world[None])[0])


def _corners(cam="left"):
    feats = {n: TRUTH.feature(n) for n in NOMINAL.features() if n.startswith("lever.base_corner")}
    return [f.name for f in visible_features(feats, TRUTH.camera(cam))]


def test_a_click_then_the_nearest_visible_feature_make_a_pair():
    wf = CalibrationWorkflow()
    name = _corners()[0]
    assert wf.click_real("left", (300.0, 200.0), size=SIZE) is None
    u, v = _pixel(NOMINAL, "left", name)
    pair = wf.click_virtual("left", (u + 2.0, v - 1.0), NOMINAL)
    assert pair is not None and pair.feature == name and pair.pixel == (300.0, 200.0)
    assert wf.pending_real is None and wf.pending_feature is None


def test_the_order_of_the_two_clicks_does_not_matter():
    name = _corners()[1]
    a, b = CalibrationWorkflow(), CalibrationWorkflow()
    a.click_real("left", (10.0, 20.0), size=SIZE)
    pa = a.click_virtual("left", _pixel(NOMINAL, "left", name), NOMINAL)
    assert b.click_virtual("left", _pixel(NOMINAL, "left", name), NOMINAL) is None
    pb = b.click_real("left", (10.0, 20.0), size=SIZE)
    assert pa == pb


def test_clicks_outside_the_image_or_far_from_any_feature_are_refused():
    wf = CalibrationWorkflow()
    with pytest.raises(ConsoleError, match="outside the 640x480 left image"):
        wf.click_real("left", (700.0, 10.0), size=SIZE)
    with pytest.raises(ConsoleError, match="no visible model feature within 40 px"):
        wf.click_virtual("left", (5.0, 470.0), NOMINAL)
    assert wf.pairs == [] and wf.pending_real is None


def test_a_feature_on_the_other_camera_is_refused():
    wf = CalibrationWorkflow()
    wf.click_real("right", (100.0, 100.0), size=SIZE)
    with pytest.raises(ConsoleError, match="click the point on the left real image"):
        wf.click_virtual("left", _pixel(NOMINAL, "left", _corners()[0]), NOMINAL)


def test_delete_and_refusal_of_a_missing_pair():
    wf = CalibrationWorkflow()
    wf.click_real("left", (1.0, 1.0), size=SIZE)
    wf.click_virtual("left", _pixel(NOMINAL, "left", _corners()[0]), NOMINAL)
    with pytest.raises(ConsoleError, match="numbered 1 to 1"):
        wf.delete(3)
    wf.delete(0)
    assert wf.pairs == []


def test_estimate_with_too_few_pairs_says_how_many_are_needed():
    wf = CalibrationWorkflow()
    with pytest.raises(ConsoleError, match="tick at least one"):
        wf.estimate(NOMINAL, [], rng=np.random.default_rng(0))
    with pytest.raises(ConsoleError, match="at least 3 point pairs for 4 parameter"):
        wf.estimate(NOMINAL, LEVER_POSE, rng=np.random.default_rng(0))
    assert min_pairs(4) == 3 and min_pairs(7) == 4


def test_six_clicked_corners_calibrate_the_lever_and_align_the_overlay():
    wf = CalibrationWorkflow(sigma_px=0.5)
    rng = np.random.default_rng(3)
    for cam in ("left", "right"):
        for name in _corners(cam)[:3]:
            # a careful click: the true corner with 0.3 px of hand scatter
            uv = np.asarray(_pixel(TRUTH, cam, name)) + rng.normal(0.0, 0.3, 2)
            wf.click_real(cam, (float(uv[0]), float(uv[1])), size=SIZE)
            wf.click_virtual(cam, _pixel(NOMINAL, cam, name), NOMINAL)
    assert len(wf.pairs) == 6
    before = wf.misalignment_px(NOMINAL)
    result = wf.estimate(NOMINAL, LEVER_POSE, rng=rng)
    after = wf.misalignment_px(result.apply(NOMINAL))
    # design data is 4.5 cm off along the line of sight: several pixels; stereo clicks at
    # 0.3 px scatter bring it under a pixel
    assert before > 3.0
    assert result.rms_px_after < 1.0 < result.rms_px_before
    assert after < 1.0
    text = result_markdown(result)
    assert "RMS" in text and "lever.position.x" in text and "±" in text


def test_markers_follow_the_pairs():
    wf = CalibrationWorkflow()
    name = _corners()[0]
    wf.click_real("left", (100.0, 100.0), size=SIZE)
    pending = wf.markers("left", NOMINAL, virtual=False)
    assert [m.kind for m in pending] == ["pending"]
    wf.click_virtual("left", _pixel(NOMINAL, "left", name), NOMINAL)
    real = wf.markers("left", NOMINAL, virtual=False)
    virt = wf.markers("left", NOMINAL, virtual=True)
    assert real[0].pixel == (100.0, 100.0) and real[0].label == "1"
    assert virt[0].kind == "feature"
    assert virt[0].pixel == pytest.approx(_pixel(NOMINAL, "left", name))
    assert wf.markers("right", NOMINAL, virtual=False) == []


def _blob_workflow() -> CalibrationWorkflow:
    """Six pairs whose real-image points lie in a 3 px blob: the fit runs off to kilometres."""
    wf = CalibrationWorkflow(sigma_px=0.5)
    rng = np.random.default_rng(1)
    for cam in ("left", "right"):
        for name in _corners(cam)[:3]:
            uv = rng.normal([300.0, 200.0], 3.0)
            wf.click_real(cam, (float(uv[0]), float(uv[1])), size=SIZE)
            wf.click_virtual(cam, _pixel(NOMINAL, cam, name), NOMINAL)
    return wf


def test_apply_refuses_an_untrusted_estimate_naming_its_problems_unless_confirmed():
    # Issue 10: Apply handed any estimate to the twin, even one kilometres away.
    wf = _blob_workflow()
    with pytest.raises(ConsoleError, match="press Estimate first"):
        wf.result_to_apply()
    result = wf.estimate(NOMINAL, LEVER_POSE, rng=np.random.default_rng(0))
    assert not result.trusted
    with pytest.raises(ConsoleError, match="the estimate is not trusted") as refused:
        wf.result_to_apply()
    message = str(refused.value)
    assert "lever.position.x: the estimate is" in message and "'Apply anyway'" in message
    assert all(p in message for p in result.problems)
    assert wf.result_to_apply(anyway=True) is result  # the operator confirmed it
    text = result_markdown(result)
    assert "**Not trusted**" in text and f"- {result.problems[0]}" in text


def test_apply_takes_a_trusted_estimate_at_once():
    wf = CalibrationWorkflow(sigma_px=0.5)
    rng = np.random.default_rng(3)
    for cam in ("left", "right"):
        for name in _corners(cam)[:3]:
            uv = np.asarray(_pixel(TRUTH, cam, name)) + rng.normal(0.0, 0.3, 2)
            wf.click_real(cam, (float(uv[0]), float(uv[1])), size=SIZE)
            wf.click_virtual(cam, _pixel(NOMINAL, cam, name), NOMINAL)
    result = wf.estimate(NOMINAL, LEVER_POSE, rng=rng)
    assert result.trusted and wf.result_to_apply() is result
    assert "Not trusted" not in result_markdown(result)


# --------------------------------------------------------------------------- Auto (issue 13)
@pytest.fixture(scope="module")
def real_images() -> dict[str, np.ndarray]:
    """The simulated site's left and right images of the true scene (the arm at its start)."""
    from teletwin.clock import SimClock
    from teletwin.sim import SimSite

    clock = SimClock()
    site = SimSite(WORLD, clock=clock, seed=0)
    try:
        clock.advance(0.5)
        site.step()
        return {c: site.render(c).rgb for c in ("left", "right")}
    finally:
        site.close()


def test_auto_finds_the_lever_from_the_real_images_without_a_click(real_images):
    wf = CalibrationWorkflow()
    result = wf.auto(NOMINAL, LEVER_POSE, real_images)
    assert wf.pairs == [] and wf.result is result and result.trusted
    # The design data is 4.5 cm and 3° off; the model's edges on both noise-free MuJoCo
    # images find the lever to a millimetre and a few tenths of a degree (seed 0 here: under
    # 0.5 mm, the bench calibration_auto gives the spread over seeds).
    for name in LEVER_POSE[:3]:
        assert abs(result.estimate[name] - TRUTH.value(name)) < 1.5e-3, name
    assert abs(np.degrees(result.estimate["lever.yaw"] - TRUTH.value("lever.yaw"))) < 0.3
    assert wf.result_to_apply() is result  # trusted: Apply takes it at once
    text = result_markdown(result)
    assert "_Auto, edges:" in text and "Not trusted" not in text


def test_auto_marks_the_next_best_point_on_its_camera(real_images):
    wf = CalibrationWorkflow()
    result = wf.auto(NOMINAL, LEVER_POSE, real_images)
    nb = wf.next_best
    assert nb is not None and nb.camera in real_images and nb.feature.startswith("lever.")
    # The largest σ relative to its prior is the one it reduces, by a click at 1 px.
    assert nb.target in LEVER_POSE and nb.sigma_after < nb.sigma_before
    marks = [m for m in wf.markers(nb.camera, NOMINAL, virtual=False) if m.kind == "next"]
    assert [m.pixel for m in marks] == [nb.pixel]
    # It is drawn where the estimate puts the feature, i.e. on the real image's feature.
    at = result.apply(NOMINAL)
    assert nb.pixel == pytest.approx(_pixel(at, nb.camera, nb.feature), abs=1e-6)
    other = next(c for c in real_images if c != nb.camera)
    assert all(m.kind != "next" for m in wf.markers(other, NOMINAL, virtual=False))
    line = next_best_markdown(nb)
    assert f"`{nb.feature}`" in line and f"camera **{nb.camera}**" in line
    wf.clear()
    assert wf.next_best is None and next_best_markdown(None) == ""


def test_auto_with_one_camera_has_a_larger_sigma_along_the_line_of_sight(real_images):
    stereo = CalibrationWorkflow().auto(NOMINAL, LEVER_POSE, real_images)
    left = CalibrationWorkflow().auto(NOMINAL, LEVER_POSE, {"left": real_images["left"]})
    # One camera sees depth only through the lever's size: x (mostly along the line of
    # sight) is less certain than with two (measured: 1.8 mm against 0.86 mm).
    assert left.sigma["lever.position.x"] > 1.5 * stereo.sigma["lever.position.x"]


def test_auto_refuses_without_a_parameter_an_image_or_an_edge(real_images):
    wf = CalibrationWorkflow()
    with pytest.raises(ConsoleError, match="tick at least one parameter"):
        wf.auto(NOMINAL, [], real_images)
    with pytest.raises(ConsoleError, match="Auto needs a real image"):
        wf.auto(NOMINAL, LEVER_POSE, {})
    black = {"left": np.zeros_like(real_images["left"])}
    with pytest.raises(ConsoleError, match="Auto \\(model edges\\) refused: edges: no edge"):
        wf.auto(NOMINAL, LEVER_POSE, black)
    assert wf.result is None and wf.next_best is None


def test_estimate_from_clicks_also_names_the_next_best_point():
    wf = CalibrationWorkflow(sigma_px=0.5)
    rng = np.random.default_rng(3)
    for name in _corners("left")[:3]:
        uv = np.asarray(_pixel(TRUTH, "left", name)) + rng.normal(0.0, 0.3, 2)
        wf.click_real("left", (float(uv[0]), float(uv[1])), size=SIZE)
        wf.click_virtual("left", _pixel(NOMINAL, "left", name), NOMINAL)
    wf.estimate(NOMINAL, LEVER_POSE, rng=rng)
    nb = wf.next_best
    assert nb is not None and nb.sigma_after < nb.sigma_before
