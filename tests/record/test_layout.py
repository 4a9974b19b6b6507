"""The Foxglove layout shipped in foxglove/teletwin.json."""

from __future__ import annotations

import json
from pathlib import Path

from teletwin.record import teletwin_layout

SHIPPED = Path(__file__).resolve().parents[2] / "foxglove" / "teletwin.json"


def _topics(node) -> set[str]:
    """Every topic a layout names (topic keys, image topics, plot paths' topics)."""
    out: set[str] = set()
    if isinstance(node, dict):
        for k, v in node.items():
            if k == "topics" and isinstance(v, dict):
                out |= set(v)
            elif k in ("imageTopic", "topicToRender") and isinstance(v, str):
                out.add(v)
            elif k == "value" and isinstance(v, str) and v.startswith("/"):
                out.add(v.split(".")[0])
            out |= _topics(v)
    elif isinstance(node, list):
        for v in node:
            out |= _topics(v)
    return out


def test_the_shipped_layout_is_the_generated_one():
    # regenerate: python -c "from teletwin.record import teletwin_layout; ..." (README)
    assert json.loads(SHIPPED.read_text()) == json.loads(teletwin_layout().to_json())


def test_the_layout_shows_the_recorded_channels():
    layout = json.loads(SHIPPED.read_text())
    panels = set()

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.add(node["panelType"])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(layout)
    assert panels == {"ThreeDee", "Image", "Plot", "Log"}
    assert _topics(layout) == {
        "/twin/scene",
        "/site/rgbd/cloud",
        "/site/camera/left/image",
        "/master/force",
        "/link/stats",
        "/events",
    }
