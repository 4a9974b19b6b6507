"""The calibration panel's buttons, on a stand-in for viser's GUI (no browser, no server)."""

import contextlib
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from teletwin.calibrate import CalibrationResult
from teletwin.console.calibration import CalibrationWorkflow
from teletwin.console.calibration_panel import CalibrationPanel
from teletwin.scene import load_world, visible_features

NOMINAL = load_world("smoke-lever").scene
SIZE = (640, 480)


class _Handle:
    """A GUI element: what the panel reads and writes of viser's handles."""

    def __init__(self, label: str = "", value: Any = None, disabled: bool = False) -> None:
        self.label, self.value, self.disabled, self.content = label, value, disabled, ""
        self.clicked: Callable[[Any], None] = lambda _e: None

    def on_click(self, fn: Callable[[Any], None]) -> None:
        self.clicked = fn

    def on_update(self, fn: Callable[[Any], None]) -> None:
        del fn

    def click(self) -> None:
        assert not self.disabled, f"{self.label!r} is disabled"
        self.clicked(None)


class _Gui:
    def __init__(self) -> None:
        self.buttons: dict[str, _Handle] = {}

    def add_markdown(self, content: str) -> _Handle:
        h = _Handle()
        h.content = content
        return h

    def add_dropdown(self, label: str, options: Any, *, initial_value: Any) -> _Handle:
        return _Handle(label, initial_value)

    def add_checkbox(self, label: str, *, initial_value: bool) -> _Handle:
        return _Handle(label, initial_value)

    def add_number(self, label: str, *, initial_value: float, **_kw: Any) -> _Handle:
        return _Handle(label, initial_value)

    def add_button(self, label: str, *, disabled: bool = False, **_kw: Any) -> _Handle:
        self.buttons[label] = h = _Handle(label, disabled=disabled)
        return h

    def add_folder(self, label: str, **_kw: Any) -> contextlib.nullcontext:
        return contextlib.nullcontext()


class _Server:
    def __init__(self) -> None:
        self.gui = _Gui()


def _panel_with_blob_pairs() -> tuple[CalibrationPanel, _Gui, list, list, list]:
    """A panel whose six pairs put the real-image points in a 3 px blob (an untrusted fit),
    and what it applied, notified and recorded."""
    server = _Server()
    applied: list[CalibrationResult] = []
    recorded: list[tuple[CalibrationResult, list, bool]] = []
    notes: list[tuple[str, bool]] = []
    wf = CalibrationWorkflow(sigma_px=0.5)
    rng = np.random.default_rng(1)
    for cam in ("left", "right"):
        feats = {n: NOMINAL.feature(n) for n in NOMINAL.features() if "base_corner" in n}
        for f in visible_features(feats, NOMINAL.camera(cam))[:3]:
            uv = rng.normal([300.0, 200.0], 3.0)
            wf.click_real(cam, (float(uv[0]), float(uv[1])), size=SIZE)
            px = NOMINAL.camera(cam).project_pixels(f.p_world[None])[0]
            wf.click_virtual(cam, (float(px[0]), float(px[1])), NOMINAL)
    panel = CalibrationPanel(
        server,
        wf,
        twin=lambda: NOMINAL,
        apply=applied.append,
        notify=lambda text, is_error: notes.append((text, is_error)),
        changed=lambda: None,
        rng=np.random.default_rng(0),
        record=lambda r, clicks, was_applied: recorded.append((r, list(clicks), was_applied)),
    )
    return panel, server.gui, applied, notes, recorded


def test_apply_shows_why_an_untrusted_estimate_is_refused_and_apply_anyway_overrides():
    panel, gui, applied, notes, recorded = _panel_with_blob_pairs()
    apply, anyway = gui.buttons["Apply to twin"], gui.buttons["Apply anyway"]
    assert apply.disabled and anyway.disabled  # nothing estimated yet
    gui.buttons["Estimate"].click()
    result = panel.workflow.result
    assert result is not None and not result.trusted
    assert "**Not trusted**" in panel.result_md.content
    assert not apply.disabled and not anyway.disabled
    apply.click()
    assert applied == []  # the twin was not touched
    text, is_error = notes[-1]
    assert is_error and text.startswith("the estimate is not trusted")
    assert "lever.position.x: the estimate is" in text
    anyway.click()
    assert applied == [result]
    assert notes[-1][0].startswith("untrusted estimate applied: twin updated")
    assert apply.disabled and anyway.disabled
    # recorded when estimated, with its six pairs, and again when applied (anyway)
    pairs = list(panel.workflow.pairs)
    assert len(pairs) == 6
    assert recorded == [(result, pairs, False), (result, pairs, True)]


def _auto_panel(images: dict[str, np.ndarray]) -> tuple[CalibrationPanel, _Gui, list, list]:
    server = _Server()
    asked: list[list[str]] = []
    notes: list[tuple[str, bool]] = []

    def real(cams):
        asked.append(list(cams))
        return {c: images[c] for c in cams if c in images}

    panel = CalibrationPanel(
        server,
        CalibrationWorkflow(),
        twin=lambda: NOMINAL,
        apply=lambda _r: None,
        notify=lambda text, is_error: notes.append((text, is_error)),
        changed=lambda: None,
        rng=np.random.default_rng(0),
        images=real,
    )
    return panel, server.gui, asked, notes


@pytest.fixture(scope="module")
def site_images() -> dict[str, np.ndarray]:
    from teletwin.clock import SimClock
    from teletwin.sim import SimSite

    clock = SimClock()
    site = SimSite(load_world("smoke-lever"), clock=clock, seed=0)
    try:
        clock.advance(0.5)
        site.step()
        return {c: site.render(c).rgb for c in ("left", "right")}
    finally:
        site.close()


def test_auto_estimates_from_the_ticked_cameras_images_and_shows_the_next_best_point(
    site_images,
):
    panel, gui, asked, notes = _auto_panel(site_images)
    auto = gui.buttons["Auto (model edges, no clicks)"]
    assert sorted(panel.auto_cameras) == ["left", "right"]
    panel.auto_cameras["right"].value = False  # the operator unticks a camera
    auto.click()
    assert asked == [["left"]]  # only the ticked camera's image was asked for
    result = panel.workflow.result
    assert result is not None and result.trusted and notes == []
    assert "_Auto, edges:" in panel.result_md.content and "1 camera(s)" in result.solver
    nb = panel.workflow.next_best
    assert nb is not None and nb.camera == "left"  # the only camera Auto looked through
    assert panel.next_md.content.startswith("**Next best point** (boxed on the left image)")
    # trusted: Apply is offered, Apply anyway is not
    assert not gui.buttons["Apply to twin"].disabled and gui.buttons["Apply anyway"].disabled
    assert not auto.disabled  # ready for another run


def test_auto_says_what_is_missing(site_images):
    panel, gui, _, notes = _auto_panel({"left": site_images["left"]})
    auto = gui.buttons["Auto (model edges, no clicks)"]
    auto.click()  # right has no image yet: Auto uses the left one and says so
    assert panel.workflow.result is not None
    assert notes[-1] == ("Auto: no real image yet from right; used the others", False)
    for cb in panel.auto_cameras.values():
        cb.value = False
    auto.click()
    assert notes[-1] == ("tick at least one camera under 'Cameras for Auto'", True)
    panel, gui, _, notes = _auto_panel({})
    gui.buttons["Auto (model edges, no clicks)"].click()
    text, is_error = notes[-1]
    assert is_error and text.startswith("Auto needs a real image")
    assert panel.result_md.content == "_No estimate._" and panel.next_md.content == ""
