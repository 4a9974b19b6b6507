"""The scene model: design data of the site with named, uncertain parameters."""

from teletwin.scene.fields import check_keys, shown
from teletwin.scene.loader import builtin_scene_names, load_scene, parse_scene
from teletwin.scene.model import Scene, SceneObject
from teletwin.scene.params import LOCAL_PARAMETERS, Parameter
from teletwin.scene.primitives import Edge, Feature, Geom, Joint
from teletwin.scene.robot import RobotSpec, forward_kinematics, inverse_kinematics
from teletwin.scene.visibility import visible_features
from teletwin.scene.world import World, load_world, parse_world
from teletwin.scene.yaml_file import read_text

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
    "check_keys",
    "forward_kinematics",
    "inverse_kinematics",
    "load_scene",
    "load_world",
    "parse_scene",
    "parse_world",
    "read_text",
    "shown",
    "visible_features",
]
