"""The replay panel (viser): a time slider, play and pause, the speed.

Thin viser layer over :class:`~teletwin.console.replay.ReplaySession`: the slider scrubs
(:meth:`~teletwin.console.replay.ReplaySession.seek`), the buttons play and pause, and
:meth:`ReplayPanel.follow` (the console's redraw, ten times a second) moves the slider with
the playhead while it plays.
"""

from __future__ import annotations

from typing import Any

from teletwin.console.replay import ReplaySession

__all__ = ["ReplayPanel"]

_STEP_S = 0.01


class ReplayPanel:
    """The replay's controls at the top of the console's panel.

    Args:
        server: the viser server.
        replay: the replay shown.
    """

    def __init__(self, server: Any, replay: ReplaySession) -> None:
        self.replay = replay
        gui = server.gui
        with gui.add_folder("Replay", order=-10):
            self.info = gui.add_markdown(
                f"**{replay.path.name}** — {replay.config.mission}, "
                f"{replay.end_s - replay.start_s:.1f} s recorded"
            )
            self.slider = gui.add_slider(
                "Time (s)",
                min=round(replay.start_s, 2),
                max=max(round(replay.end_s, 2), round(replay.start_s, 2) + _STEP_S),
                step=_STEP_S,
                initial_value=round(replay.t_s, 2),
            )
            self.play = gui.add_button("Play")
            self.pause = gui.add_button("Pause")
            self.speed = gui.add_dropdown(
                "Speed", options=("0.25", "0.5", "1", "2", "4"), initial_value="1"
            )
        self.slider.on_update(lambda _e: self._scrubbed())
        self.play.on_click(lambda _e: self.replay.play())
        self.pause.on_click(lambda _e: self.replay.pause())
        self.speed.on_update(lambda _e: self.replay.set_speed(float(self.speed.value)))

    def _scrubbed(self) -> None:
        # The slider also moves when follow() sets it: only a real move seeks.
        if abs(float(self.slider.value) - self.replay.t_s) > 1.5 * _STEP_S * max(
            1.0, self.replay.speed
        ):
            self.replay.seek(float(self.slider.value))

    def follow(self) -> None:
        """Put the slider where the playhead is (while playing)."""
        if self.replay.playing:
            self.slider.value = round(self.replay.t_s, 2)
