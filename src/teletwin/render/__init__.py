"""Master-side drawing: virtual image, depth image, wireframe overlay, chroma key and blend."""

from teletwin.render.depth import DepthRender, render_depth
from teletwin.render.edges import EdgeSamples, visible_edge_samples
from teletwin.render.mesh import Mesh, geom_mesh, scene_meshes
from teletwin.render.superimpose import alpha_blend, chroma_key
from teletwin.render.virtual import KEY_RGB, render_virtual
from teletwin.render.wireframe import PALETTE, draw_wireframe, visible_segments

__all__ = [
    "KEY_RGB",
    "PALETTE",
    "DepthRender",
    "EdgeSamples",
    "Mesh",
    "alpha_blend",
    "chroma_key",
    "draw_wireframe",
    "geom_mesh",
    "render_depth",
    "render_virtual",
    "scene_meshes",
    "visible_edge_samples",
    "visible_segments",
]
