"""Write a scene back to YAML (a calibrated twin saved for later); round-trips through
:func:`teletwin.scene.parse_scene`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from teletwin.scene.markers import Marker
from teletwin.scene.mesh_shape import MeshShape
from teletwin.scene.model import Scene

__all__ = ["save_scene", "scene_to_mapping"]


def _r(v: float) -> float:
    return float(round(v, 9))


def _marker(m: Marker) -> dict[str, Any]:
    d: dict[str, Any] = {"id": m.marker_id, "family": m.family, "size_m": _r(m.size_m)}
    if m.T_frame_marker is not None:
        d["link"] = m.link
        d["position"] = [_r(x) for x in m.T_frame_marker.translation()]
        rpy = m.T_frame_marker.rotation().as_rpy_radians()
        d["rpy_deg"] = [_r(float(np.degrees(a))) for a in rpy]
    else:
        d["face"], d["offset"] = m.face, [_r(x) for x in m.offset_m]
    return d


def _mesh(mesh: MeshShape) -> dict[str, Any]:
    """A procedural mesh as its recipe; any other as its vertices and faces."""
    recipe = dict(mesh.recipe)
    if "shape" in recipe:
        shape = recipe.pop("shape")
        return {"shape": shape, "dimensions": {k: _r(float(v)) for k, v in recipe.items()}}
    return {
        "vertices": [[float(x) for x in p] for p in mesh.vertices_m],
        "faces": [[int(i) for i in t] for t in mesh.faces],
    }


def _sigma_of(scene: Scene, prefix: str) -> dict[str, float]:
    return {
        k.removeprefix(f"{prefix}."): _r(v)
        for k, v in scene.mount_sigma.items()
        if k.startswith(f"{prefix}.")
    }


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
        if o.markers:
            d["markers"] = [_marker(m) for m in o.markers]
        if o.mesh is not None:
            d |= _mesh(o.mesh)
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
        if sigma := _sigma_of(scene, f"camera.{c.name}"):
            cameras[c.name]["sigma"] = sigma
    r = scene.robot
    robot = {
        "base_position": [_r(x) for x in r.T_world_base.translation()],
        "base_yaw": _r(float(r.T_world_base.rotation().as_rpy_radians()[2])),
    }
    if r.markers:
        robot["markers"] = [_marker(m) for m in r.markers]
    if sigma := _sigma_of(scene, "robot.base"):
        robot["sigma"] = sigma
    return {"name": scene.name, "robot": robot, "cameras": cameras, "objects": objects}


def save_scene(scene: Scene, path: str | Path) -> None:
    text = yaml.safe_dump(scene_to_mapping(scene), sort_keys=False, default_flow_style=None)
    Path(path).write_text(f"# written by teletwin from {scene.source}\n" + text)
