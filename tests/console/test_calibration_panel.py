"""The calibration panel's buttons, on a stand-in for viser's GUI (no browser, no server)."""

import contextlib
from collections.abc import Callable
from typing import Any

import numpy as np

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


def _panel_with_blob_pairs() -> tuple[CalibrationPanel, _Gui, list, list]:
    """A panel whose six pairs put the real-image points in a 3 px blob (an untrusted fit)."""
    server = _Server()
    applied: list[CalibrationResult] = []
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
    )
    return panel, server.gui, applied, notes


def test_apply_shows_why_an_untrusted_estimate_is_refused_and_apply_anyway_overrides():
    panel, gui, applied, notes = _panel_with_blob_pairs()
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
