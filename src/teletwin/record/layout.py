"""The Foxglove layout shipped in ``foxglove/teletwin.json``, built with the SDK's layouts.

Left, the 3D view in the world frame: the twin (``/twin/scene``), the phantom, the ghost and
the site's measured end effector (``/tf``), the RGB-D cloud. Right, top to bottom: the
camera image, the grasp force per finger (virtual and measured), the link's delays and
drops, the session's log (``/events``).
"""

from __future__ import annotations

import foxglove.layouts as fl

__all__ = ["teletwin_layout"]


def _series(path: str, label: str) -> fl.PlotSeries:
    return fl.PlotSeries(value=path, label=label)


def teletwin_layout(*, camera: str = "left") -> fl.Layout:
    """The layout, showing camera ``camera``'s image."""
    three_d = fl.ThreeDeePanel(
        title="twin, phantom, ghost, cloud",
        config=fl.ThreeDeeConfig(
            follow_tf="world",
            topics={
                "/twin/scene": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                "/site/rgbd/cloud": fl.BaseRendererPointCloudTopicSettings(visible=True),
            },
        ),
    )
    image = fl.ImagePanel(
        title=f"camera {camera}",
        config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(image_topic=f"/site/camera/{camera}/image")
        ),
    )
    force = fl.PlotPanel(
        title="grasp force per finger, N",
        config=fl.PlotConfig(
            paths=[
                _series("/master/force.virtual_finger_n[0]", "virtual 1"),
                _series("/master/force.virtual_finger_n[1]", "virtual 2"),
                _series("/master/force.measured_finger_n[0]", "measured 1"),
                _series("/master/force.measured_finger_n[1]", "measured 2"),
            ],
            show_legend=True,
        ),
    )
    link = fl.PlotPanel(
        title="link: τ estimate, s; commands dropped",
        config=fl.PlotConfig(
            paths=[
                _series("/link/stats.tau_s", "τ estimate"),
                _series("/link/stats.delay_s", "τ set"),
                _series("/link/stats.watchdog_trips", "watchdog trips"),
            ],
            show_legend=True,
        ),
    )
    log = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render="/events"))
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=3, content=image),
            fl.SplitItem(proportion=2, content=force),
            fl.SplitItem(proportion=2, content=link),
            fl.SplitItem(proportion=2, content=log),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=3, content=three_d),
                fl.SplitItem(proportion=2, content=right),
            ],
        )
    )
