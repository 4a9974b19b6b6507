"""Master-side drawing: virtual image, wireframe overlay, chroma key and alpha blend."""

from teletwin.render.mesh import Mesh, geom_mesh, scene_meshes
from teletwin.render.superimpose import alpha_blend, chroma_key
from teletwin.render.virtual import KEY_RGB, render_virtual
from teletwin.render.wireframe import PALETTE, draw_wireframe, visible_segments

__all__ = [
    "KEY_RGB",
    "PALETTE",
    "Mesh",
    "alpha_blend",
    "chroma_key",
    "draw_wireframe",
    "geom_mesh",
    "render_virtual",
    "scene_meshes",
    "visible_segments",
]
