"""The calibration panel (Oyama §3.2) in viser: the click mode, the pair list, the parameter
ticks, Estimate, Auto (model edges on the ticked cameras' real images, no clicks: issue 13),
Apply and — for an estimate that is not trusted — Apply anyway; after an estimate, the next
best point to click. The logic lives in
:class:`~teletwin.console.calibration.CalibrationWorkflow`; this module wires buttons to it
and shows its answers."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np

from teletwin.calibrate import CalibrationResult, Correspondence
from teletwin.console.calibration import (
    CalibrationWorkflow,
    min_pairs,
    next_best_markdown,
    result_markdown,
)
from teletwin.errors import ConsoleError
from teletwin.scene import Scene

__all__ = ["CalibrationPanel", "ClickKind", "default_parameters"]

ClickKind = Literal["real point", "model feature"]
_CLICK_KINDS: tuple[ClickKind, ClickKind] = ("real point", "model feature")


def default_parameters(scene: Scene) -> tuple[list[str], list[str]]:
    """(offered, ticked): the parameters with a prior sigma (the design data may be wrong in
    them), and those of the lever's pose ticked when there is a lever (smoke-lever)."""
    offered = [n for n, p in scene.parameters.items() if p.sigma > 0 and math.isfinite(p.sigma)]
    ticked = [
        n
        for n in offered
        if n.startswith("lever.")
        and n.split(".", 1)[1] in ("position.x", "position.y", "position.z", "yaw")
    ]
    return offered, ticked or offered[:4]


class CalibrationPanel:
    """GUI of the calibration workflow.

    Args:
        server: the ``viser.ViserServer``.
        workflow: the click/estimate logic.
        twin: returns the twin's current scene.
        apply: hands a result to the twin.
        notify: shows a message on the page (text, is_error).
        applied: called after a result was applied (the app shows the wireframe).
        changed: called when the marks on the camera view changed.
        rng: random generator of the estimate's starts.
        images: the current real images of the named cameras (those that have one), for
            Auto: camera → (H, W, 3) RGB uint8.
        record: records a result with the clicks it used and whether it was applied (the
            session's recording): each estimate when made, again when applied.
    """

    def __init__(
        self,
        server: Any,
        workflow: CalibrationWorkflow,
        *,
        twin: Callable[[], Scene],
        apply: Callable[[CalibrationResult], None],
        notify: Callable[[str, bool], None],
        changed: Callable[[], None],
        rng: np.random.Generator,
        applied: Callable[[], None] = lambda: None,
        images: Callable[[Sequence[str]], dict[str, np.ndarray]] = lambda _cams: {},
        record: Callable[[CalibrationResult, Sequence[Correspondence], bool], None] = (
            lambda _result, _clicks, _applied: None
        ),
    ) -> None:
        self.workflow = workflow
        self._twin = twin
        self._apply = apply
        self._notify = notify
        self._changed = changed
        self._on_applied = applied
        self._rng = rng
        self._images = images
        self._record = record
        self._clicks: tuple[Correspondence, ...] = ()  # those the shown estimate used
        self._lock = threading.Lock()
        gui = server.gui
        self._intro = gui.add_markdown(
            "Click a corner on the **real** image, then the same corner on the **virtual** "
            "image (the nearest visible model feature is taken). Order does not matter. "
            "Use *Look through camera* so the image fills the view."
        )
        self.next_click = gui.add_dropdown("Next click", _CLICK_KINDS, initial_value="real point")
        self.follow = gui.add_checkbox("Switch the view with the click", initial_value=True)
        offered, ticked = default_parameters(twin())
        with gui.add_folder("Parameters to estimate", expand_by_default=True):
            self.ticks = {n: gui.add_checkbox(n, initial_value=n in ticked) for n in offered}
        self.pairs_md = gui.add_markdown(workflow.pairs_markdown())
        self.delete_index = gui.add_number("Pair #", initial_value=1, min=1, step=1)
        row_delete = gui.add_button("Delete pair", color="red")
        row_clear = gui.add_button("Clear all pairs")
        self.estimate_button = gui.add_button("Estimate", color="blue")
        self.auto_button = gui.add_button("Auto (model edges, no clicks)", color="blue")
        with gui.add_folder("Cameras for Auto", expand_by_default=False):
            self.auto_cameras = {
                c: gui.add_checkbox(c, initial_value=True) for c in sorted(twin().cameras)
            }
        self.result_md = gui.add_markdown("_No estimate yet._")
        self.next_md = gui.add_markdown("")
        self.apply_button = gui.add_button("Apply to twin", color="green", disabled=True)
        # Enabled only for an estimate the solver does not trust: the operator's override.
        self.apply_anyway_button = gui.add_button("Apply anyway", color="red", disabled=True)
        self.align_md = gui.add_markdown("")
        row_delete.on_click(lambda _e: self._guard(self._delete))
        row_clear.on_click(lambda _e: self._guard(self._clear))
        self.estimate_button.on_click(lambda _e: self._guard(self.estimate))
        self.auto_button.on_click(lambda _e: self._guard(self.auto))
        self.apply_button.on_click(lambda _e: self._guard(self.apply))
        self.apply_anyway_button.on_click(lambda _e: self._guard(lambda: self.apply(anyway=True)))
        self.refresh()

    # ----------------------------------------------------------------- actions
    def _guard(self, action: Callable[[], None]) -> None:
        try:
            with self._lock:
                action()
        except ConsoleError as exc:
            self._notify(str(exc), True)
        self.refresh()
        self._changed()

    def click_kind(self) -> ClickKind:
        v = self.next_click.value
        return "model feature" if v == "model feature" else "real point"

    def click(self, camera: str, pixel: tuple[float, float], *, size: tuple[int, int]) -> None:
        """A click on ``camera``'s image at ``pixel``, read as the next click kind."""

        def act() -> None:
            if self.click_kind() == "real point":
                pair = self.workflow.click_real(camera, pixel, size=size)
                if pair is None:
                    self.next_click.value = "model feature"
            else:
                u, v = pixel
                w, h = size
                if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
                    raise ConsoleError(
                        f"the click at ({u:.0f}, {v:.0f}) is outside the {w}x{h} {camera} "
                        "image; click on the picture itself"
                    )
                pair = self.workflow.click_virtual(camera, pixel, self._twin())
                if pair is None:
                    self.next_click.value = "real point"
            if pair is not None:
                self.next_click.value = "real point"
                n = len(self.workflow.pairs)
                self._notify(
                    f"pair #{n}: {pair.feature} ↔ ({pair.pixel[0]:.1f}, "
                    f"{pair.pixel[1]:.1f}) on {pair.camera}",
                    False,
                )

        self._guard(act)

    def _delete(self) -> None:
        i = int(self.delete_index.value) - 1
        pair = self.workflow.delete(i)
        self._notify(f"deleted pair #{i + 1} ({pair.feature})", False)

    def _clear(self) -> None:
        self.workflow.clear()
        self.next_md.content = ""
        self.apply_button.disabled = True
        self.apply_anyway_button.disabled = True

    def parameters(self) -> list[str]:
        return [n for n, cb in self.ticks.items() if cb.value]

    def estimate(self) -> None:
        params = self.parameters()
        self.estimate_button.disabled = True
        self.result_md.content = (
            f"_Estimating {len(params)} parameter(s) from "
            f"{len(self.workflow.pairs)} pairs (8 starts)…_"
        )
        try:
            result = self.workflow.estimate(self._twin(), params, rng=self._rng)
        except ConsoleError:
            self.result_md.content = "_No estimate._"
            raise
        finally:
            self.estimate_button.disabled = False
        self._show(result, clicks=tuple(self.workflow.pairs))

    def auto(self) -> None:
        """Estimate the ticked parameters from the ticked cameras' current real images."""
        params = self.parameters()
        cams = [c for c, cb in self.auto_cameras.items() if cb.value]
        if not cams:
            raise ConsoleError("tick at least one camera under 'Cameras for Auto'")
        images = self._images(cams)
        missing = [c for c in cams if c not in images]
        self.auto_button.disabled = True
        self.result_md.content = (
            f"_Auto: registering the model's edges on {', '.join(sorted(images)) or 'no'} "
            f"image(s) for {len(params)} parameter(s)…_"
        )
        try:
            result = self.workflow.auto(self._twin(), params, images)
        except ConsoleError:
            self.result_md.content = "_No estimate._"
            self.next_md.content = ""
            raise
        finally:
            self.auto_button.disabled = False
        self._show(result, clicks=())
        if missing:
            self._notify(
                f"Auto: no real image yet from {', '.join(missing)}; used the others", False
            )

    def _show(self, result: CalibrationResult, *, clicks: tuple[Correspondence, ...]) -> None:
        self._clicks = clicks
        self.result_md.content = result_markdown(result)
        self.next_md.content = next_best_markdown(self.workflow.next_best)
        self.apply_button.disabled = False
        self.apply_anyway_button.disabled = result.trusted
        self._record(result, clicks, False)  # shown first: a recording that fails says so

    def show_recorded(self, recorded: tuple[float, CalibrationResult, bool] | None) -> None:
        """A replay: the estimate the recording holds at the playhead (its time, the
        result, whether it was applied), as the panel showed it live; no buttons."""
        if recorded is None:
            self.result_md.content = "_No estimate yet._"
            return
        t_s, result, applied = recorded
        self.result_md.content = (
            result_markdown(result)
            + f"\n\n_Recorded at {t_s:.1f} s; "
            + ("applied to the twin._" if applied else "not applied._")
        )

    def apply(self, *, anyway: bool = False) -> None:
        """Hand the estimate to the twin; one that is not trusted only ``anyway``."""
        result = self.workflow.result_to_apply(anyway=anyway)
        before = self.workflow.misalignment_px(self._twin())
        self._apply(result)
        self._record(result, self._clicks, True)
        self._on_applied()
        after = self.workflow.misalignment_px(self._twin())
        self.apply_button.disabled = True
        self.apply_anyway_button.disabled = True
        self._notify(
            ("untrusted estimate applied: " if not result.trusted else "")
            + f"twin updated: overlay off the clicks by {before:.1f} px → {after:.1f} px",
            False,
        )

    # ----------------------------------------------------------------- display
    def refresh(self) -> None:
        wf = self.workflow
        self.pairs_md.content = wf.pairs_markdown()
        need = min_pairs(len(self.parameters()))
        self.estimate_button.label = f"Estimate ({len(wf.pairs)}/{need} pairs)"
        off = wf.misalignment_px(self._twin())
        self.align_md.content = (
            ""
            if not math.isfinite(off)
            else f"Overlay off the clicked points: **{off:.1f} px** (RMS)"
        )
