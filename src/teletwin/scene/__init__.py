"""The scene model: design data of the site with named, uncertain parameters."""

from teletwin.scene.loader import builtin_scene_names, load_scene, parse_scene
from teletwin.scene.model import Scene, SceneObject
from teletwin.scene.params import LOCAL_PARAMETERS, Parameter
from teletwin.scene.primitives import Edge, Feature, Geom, Joint
from teletwin.scene.robot import RobotSpec
from teletwin.scene.world import World, load_world, parse_world

__all__ = [
    "LOCAL_PARAMETERS",
    "Edge",
    "Feature",
    "Geom",
    "Joint",
    "Parameter",
    "RobotSpec",
    "Scene",
    "SceneObject",
    "World",
    "builtin_scene_names",
    "load_scene",
    "load_world",
    "parse_scene",
    "parse_world",
]
