"""Surface of a TSDF: marching cubes (scikit-image, Lewiner et al. 2003) at F = 0, world frame.

Only cubes whose eight corners have all been observed (W > 0) are meshed, so the boundary
between the fused band and never-seen space (inside the object, outside every frustum) does
not become a false surface. Faces are wound counter-clockwise seen from outside (free space,
F > 0), the convention of :class:`teletwin.render.Mesh`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from skimage.measure import marching_cubes

from teletwin.errors import PerceptionError
from teletwin.perception.tsdf import TsdfField

__all__ = ["TsdfMesh", "extract_mesh"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class TsdfMesh:
    """A triangle mesh extracted from a TSDF.

    Attributes:
        vertices_world_m: (V, 3) float64, metres, world frame.
        faces: (F, 3) int32 vertex indices, counter-clockwise seen from free space.
        normals_world: (V, 3) unit outward normals (towards free space).
    """

    vertices_world_m: FloatArray
    faces: npt.NDArray[np.int32]
    normals_world: FloatArray

    def __post_init__(self) -> None:
        for name, dtype in (
            ("vertices_world_m", np.float64),
            ("faces", np.int32),
            ("normals_world", np.float64),
        ):
            a = np.array(getattr(self, name), dtype=dtype)
            a.flags.writeable = False
            object.__setattr__(self, name, a)

    @property
    def area_m2(self) -> float:
        tri = self.vertices_world_m[self.faces]
        return float(
            0.5
            * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
        )


def _observed_cubes(weight: npt.NDArray[np.float32]) -> npt.NDArray[np.bool_]:
    """(nx, ny, nz) mask for ``marching_cubes``: True at (i, j, k) when the cube with corners
    (i−1 … i, j−1 … j, k−1 … k) has all eight corners observed (W > 0).

    scikit-image reads the mask at a cube's upper corner (checked in the tests: a mask at
    index 3 alone meshes the crossing between voxels 2 and 3).
    """
    cube = weight > 0
    cube[1:] &= cube[:-1].copy()
    cube[:, 1:] &= cube[:, :-1].copy()
    cube[:, :, 1:] &= cube[:, :, :-1].copy()
    cube[0], cube[:, 0], cube[:, :, 0] = False, False, False
    return cube


def extract_mesh(field: TsdfField) -> TsdfMesh:
    """The zero level set of ``field`` as a :class:`TsdfMesh` in world coordinates.

    Raises:
        PerceptionError: the field holds no surface (nothing observed, or no sign change
            among observed voxels).
    """
    if min(field.shape) < 2:
        raise PerceptionError(f"extract_mesh: the volume {field.shape} needs ≥ 2 voxels per axis")
    mask = _observed_cubes(field.weight)
    observed = field.tsdf[field.weight > 0]
    if not mask.any() or observed.size == 0 or observed.min() >= 0 or observed.max() <= 0:
        raise PerceptionError(
            f"extract_mesh: no surface in the volume ({field.n_frames} frames fused, "
            f"{int(np.count_nonzero(field.weight))} voxels observed); integrate frames that "
            "see a surface inside the box"
        )
    # The corners of masked cubes were never observed: give marching cubes a value that
    # cannot create a crossing (it only reads cubes where the mask is True anyway).
    verts, faces, normals, _ = marching_cubes(
        np.array(field.tsdf),  # the field is read-only; the Cython kernel wants a writable buffer
        level=0.0,
        spacing=(field.voxel_m,) * 3,
        mask=mask,
        gradient_direction="descent",
        allow_degenerate=False,
    )
    if len(faces) == 0:
        raise PerceptionError("extract_mesh: marching cubes found no surface in observed cubes")
    # With "descent", faces wind counter-clockwise seen from the positive (free) side and
    # the normals point down the gradient, i.e. inwards: turn them out.
    n = -np.asarray(normals, dtype=np.float64)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return TsdfMesh(
        vertices_world_m=np.asarray(verts, dtype=np.float64) + field.origin_world_m,
        faces=np.asarray(faces, dtype=np.int32),
        normals_world=n,
    )
