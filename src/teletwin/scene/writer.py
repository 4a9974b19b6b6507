"""Write a scene back to YAML (a calibrated twin saved for later); round-trips through
:func:`teletwin.scene.parse_scene`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from teletwin.scene.model import Scene

__all__ = ["save_scene", "scene_to_mapping"]


def _r(v: float) -> float:
    return float(round(v, 9))


def scene_to_mapping(scene: Scene) -> dict[str, Any]:
    objects: dict[str, Any] = {}
    for o in scene.objects.values():
        v = o.values
        d: dict[str, Any] = {"kind": o.kind}
        d["position"] = [_r(v["position.x"]), _r(v["position.y"]), _r(v["position.z"])]
        if "roll" in v:
            d["rpy"] = [_r(v["roll"]), _r(v["pitch"]), _r(v["yaw"])]
        if "size.x" in v:
            d["size"] = [_r(v["size.x"]), _r(v["size.y"]), _r(v["size.z"])]
        for k in ("radius", "length"):
            if k in v:
                d[k] = _r(v[k])
        d["color"] = [_r(c) for c in o.rgba]
        d["mass_kg"] = o.mass_kg
        d["friction"] = o.friction
        d["stiffness_n_per_m"] = o.stiffness_n_per_m
        d["sigma"] = {k: _r(s) for k, s in o.sigma.items()}
        if o.parent is not None:
            d["parent"], d["face"] = o.parent, o.face
        if o.kind in ("lever", "button"):
            d["joint_range"] = [_r(o.joint_range[0]), _r(o.joint_range[1])]
        if not o.fixed:
            d["fixed"] = False
        objects[o.name] = d
    cameras: dict[str, Any] = {}
    for c in scene.cameras.values():
        i = c.intrinsics
        roll, pitch, yaw = c.T_world_camera.rotation().as_rpy_radians()
        cameras[c.name] = {
            "intrinsics": {
                "fx": i.fx,
                "fy": i.fy,
                "cx": i.cx,
                "cy": i.cy,
                "width": i.width,
                "height": i.height,
            },
            "distortion": [float(x) for x in i.distortion],
            "position": [_r(x) for x in c.position_world],
            "rpy": [_r(float(roll)), _r(float(pitch)), _r(float(yaw))],
        }
    r = scene.robot
    robot = {
        "base_position": [_r(x) for x in r.T_world_base.translation()],
        "base_yaw": _r(float(r.T_world_base.rotation().as_rpy_radians()[2])),
    }
    return {"name": scene.name, "robot": robot, "cameras": cameras, "objects": objects}


def save_scene(scene: Scene, path: str | Path) -> None:
    text = yaml.safe_dump(scene_to_mapping(scene), sort_keys=False, default_flow_style=None)
    Path(path).write_text(f"# written by teletwin from {scene.source}\n" + text)
