"""TSDF fusion: registered depth frames → a truncated signed distance volume over a box.

Curless and Levoy (1996), *A volumetric method for building complex models from range
images*, as in KinectFusion (Newcombe et al. 2011, eq. 6–7). Each voxel centre ``p`` is
projected into the frame; with ``z`` its depth in the sensor frame and ``D(u)`` the measured
depth at its (nearest) pixel, the projective signed distance is ``η = D(u) − z`` (positive in
front of the surface). Voxels with ``η ≥ −μ`` (μ the truncation distance) take

    f = min(1, η / μ),    F ← (W F + w f) / (W + w),    W ← min(W + w, W_max)

and the rest (occluded, or no valid depth) are left alone. The measurement weight follows
the Kinect v1 noise model (Nguyen et al. 2012): ``w = (σ_z(z_ref) / σ_z(D))²`` with σ_z
including disparity quantisation (:func:`teletwin.camera.sigma_z_total_m`) and z_ref = 0.4 m,
so w ∈ (0, 1] and a reading at 2 m counts about a fifth of one at 0.6 m.

:class:`TsdfVolume` is the accumulator (a lifecycle object; integration is in place and
vectorised over all voxels); :meth:`TsdfVolume.field` hands out a frozen :class:`TsdfField`
that the mesh extraction (:mod:`~teletwin.perception.tsdf_mesh`) and the distance query
(:mod:`~teletwin.perception.tsdf_distance`) read. Values are stored as float32 (the depth
itself is good to ~1 mm; a 2 mm voxel over 30 cm is 3.4 M voxels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from teletwin.camera import Intrinsics, sigma_z_total_m
from teletwin.errors import PerceptionError
from teletwin.geometry import SE3

__all__ = ["IntegrationStats", "TsdfField", "TsdfVolume", "kinect_weight"]

FloatArray = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

VOXEL_MIN_M = 0.0005
"""Smallest voxel edge accepted, metres (below this the depth noise dwarfs the voxel)."""
MAX_VOXELS = 64_000_000
"""Largest volume accepted (≈ 0.5 GB of float32 values and weights)."""
_Z_REF_M = 0.4
_LUT_STEP_M = 1e-4
_NO_DEPTH = -1e30
_LUT_MAX_M = 10.0
_CHUNK_VOXELS = 1 << 15
"""Voxels projected at once: the float32 temporaries of one chunk stay in a core's L2 cache."""


def kinect_weight(depth_m: npt.ArrayLike) -> FloatArray:
    """Measurement weight ``(σ_z(0.4 m) / σ_z(d))²`` of Kinect v1 depth d (metres), in (0, 1]."""
    d = np.asarray(depth_m, dtype=np.float64)
    ref = float(sigma_z_total_m(_Z_REF_M))
    return (ref / sigma_z_total_m(np.maximum(d, _Z_REF_M))) ** 2


def _ro(a: npt.ArrayLike, dtype: type = np.float64) -> npt.NDArray[np.generic]:
    out = np.array(a, dtype=dtype)
    out.flags.writeable = False
    return out


@dataclass(frozen=True, eq=False)
class TsdfField:
    """A frozen snapshot of a TSDF volume.

    Attributes:
        tsdf: (nx, ny, nz) float32 in [−1, 1], F / μ; 1 where never observed.
        weight: (nx, ny, nz) float32 accumulated weight W, 0 where never observed.
        origin_world_m: (3,) world position of the centre of voxel (0, 0, 0), metres.
        voxel_m: voxel edge, metres; voxel (i, j, k) is centred at origin + voxel·(i, j, k).
        truncation_m: μ, metres.
        n_frames: frames integrated so far.
    """

    tsdf: F32
    weight: F32
    origin_world_m: FloatArray
    voxel_m: float
    truncation_m: float
    n_frames: int

    def __post_init__(self) -> None:
        t = np.asarray(self.tsdf)
        if t.ndim != 3 or t.shape != np.asarray(self.weight).shape:
            raise PerceptionError(
                f"TsdfField: tsdf {t.shape} and weight {np.asarray(self.weight).shape} must be "
                "the same (nx, ny, nz) shape"
            )
        object.__setattr__(self, "tsdf", _ro(t, np.float32))
        object.__setattr__(self, "weight", _ro(self.weight, np.float32))
        object.__setattr__(self, "origin_world_m", _ro(self.origin_world_m))

    @property
    def shape(self) -> tuple[int, int, int]:
        s = self.tsdf.shape
        return (int(s[0]), int(s[1]), int(s[2]))

    @property
    def upper_world_m(self) -> FloatArray:
        """(3,) world position of the centre of the last voxel, metres."""
        return self.origin_world_m + self.voxel_m * (np.asarray(self.shape) - 1)


@dataclass(frozen=True)
class IntegrationStats:
    """What one :meth:`TsdfVolume.integrate` call did.

    Attributes:
        n_updated: voxels whose value changed (in front of or within μ behind the surface).
        n_near_surface: of those, voxels with |η| < μ (the band the surface is extracted from).
        n_valid_pixels: pixels with depth inside the accepted range, within the image region
            the box projects to (the only pixels read).
    """

    n_updated: int
    n_near_surface: int
    n_valid_pixels: int


class TsdfVolume:
    """A TSDF over the axis-aligned world box ``[lower, upper]``, fused frame by frame.

    Args:
        lower_world_m, upper_world_m: (3,) corners of the box, metres, world frame; voxel
            centres run from ``lower`` in steps of ``voxel_m`` up to at most ``upper``.
        voxel_m: voxel edge, metres (2–5 mm for objects at 0.6–1 m).
        truncation_m: μ, metres; 4 voxels when None. Must be ≥ one voxel.
        max_weight: cap on W so that a changed surface is overwritten after about
            ``max_weight`` frames instead of never.

    Raises:
        PerceptionError: a bound is not finite, ``upper`` is not above ``lower``, the voxel
            or truncation is out of range, or the volume would exceed :data:`MAX_VOXELS`.
    """

    def __init__(
        self,
        lower_world_m: npt.ArrayLike,
        upper_world_m: npt.ArrayLike,
        *,
        voxel_m: float = 0.003,
        truncation_m: float | None = None,
        max_weight: float = 100.0,
    ) -> None:
        lo = np.asarray(lower_world_m, dtype=np.float64).reshape(-1)
        hi = np.asarray(upper_world_m, dtype=np.float64).reshape(-1)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(np.r_[lo, hi])):
            raise PerceptionError(
                f"TsdfVolume: lower {lo} and upper {hi} must be 3 finite numbers each (m)"
            )
        if not np.all(hi > lo):
            raise PerceptionError(f"TsdfVolume: upper {hi} must exceed lower {lo} on every axis")
        if not (np.isfinite(voxel_m) and voxel_m >= VOXEL_MIN_M):
            raise PerceptionError(f"TsdfVolume: voxel_m={voxel_m} must be ≥ {VOXEL_MIN_M} m")
        mu = 4.0 * voxel_m if truncation_m is None else float(truncation_m)
        if not (np.isfinite(mu) and mu >= voxel_m):
            raise PerceptionError(
                f"TsdfVolume: truncation_m={truncation_m} must be ≥ voxel_m={voxel_m}"
            )
        if not max_weight > 0:
            raise PerceptionError(f"TsdfVolume: max_weight={max_weight} must be > 0")
        shape = np.floor((hi - lo) / voxel_m + 1e-9).astype(np.int64) + 1
        n = int(np.prod(shape))
        if n > MAX_VOXELS:
            raise PerceptionError(
                f"TsdfVolume: {shape.tolist()} = {n} voxels exceeds {MAX_VOXELS}; "
                "use a larger voxel or a smaller box"
            )
        self._shape = (int(shape[0]), int(shape[1]), int(shape[2]))
        self._origin = lo.copy()
        self._voxel = float(voxel_m)
        self._mu = mu
        self._max_weight = float(max_weight)
        self._tsdf = np.ones(n, dtype=np.float32)
        self._weight = np.zeros(n, dtype=np.float32)
        self._n_frames = 0
        self._lut = kinect_weight(np.arange(0.0, _LUT_MAX_M + 2 * _LUT_STEP_M, _LUT_STEP_M)).astype(
            np.float32
        )
        # Voxel index grids, flattened in C order (i slowest): the frame's affine map is
        # applied to them directly, so no (N, 3) centre array is ever stored.
        self._ijk = [np.arange(s, dtype=np.float32) for s in self._shape]

    @property
    def shape(self) -> tuple[int, int, int]:
        return self._shape

    @property
    def voxel_m(self) -> float:
        return self._voxel

    @property
    def truncation_m(self) -> float:
        return self._mu

    def field(self) -> TsdfField:
        """A frozen copy of the current volume."""
        return TsdfField(
            tsdf=self._tsdf.reshape(self._shape).copy(),
            weight=self._weight.reshape(self._shape).copy(),
            origin_world_m=self._origin,
            voxel_m=self._voxel,
            truncation_m=self._mu,
            n_frames=self._n_frames,
        )

    def integrate(
        self,
        depth_m: npt.ArrayLike,
        intrinsics: Intrinsics,
        T_world_sensor: SE3,
        *,
        min_depth_m: float = 0.3,
        max_depth_m: float = 4.0,
    ) -> IntegrationStats:
        """Fuse one depth frame (in place).

        Args:
            depth_m: (H, W) depth along the optical axis, metres, 0 = invalid; registered to
                ``intrinsics`` (pinhole, no distortion).
            intrinsics: the depth camera, with ``width × height`` = the image's size.
            T_world_sensor: pose of the depth camera in the world.
            min_depth_m, max_depth_m: depth readings outside this range are ignored.

        Raises:
            PerceptionError: the image is not (H, W) of the intrinsics' size, the camera is
                distorted, or the range is empty.
        """
        d = np.asarray(depth_m)
        if d.ndim != 2 or d.shape != (intrinsics.height, intrinsics.width):
            raise PerceptionError(
                f"integrate: depth is {d.shape}, intrinsics say "
                f"({intrinsics.height}, {intrinsics.width})"
            )
        if intrinsics.has_distortion:
            raise PerceptionError("integrate: undistort the depth first (distortion ≠ 0)")
        if not 0.0 < min_depth_m < max_depth_m:
            raise PerceptionError(
                f"integrate: need 0 < min_depth_m < max_depth_m, got {min_depth_m}, {max_depth_m}"
            )
        if max_depth_m > _LUT_MAX_M:
            raise PerceptionError(f"integrate: max_depth_m={max_depth_m} must be ≤ {_LUT_MAX_M} m")
        h, w = d.shape
        # Homogeneous projection of voxel (i, j, k): (U, V, Z) = P (o + v·ijk), pixels with the
        # nearest-pixel ½ folded in, so that int(U / Z) is the column (before the ROI shift).
        T = T_world_sensor.inverse().as_matrix()
        Kh = np.array(
            [
                [intrinsics.fx, 0.0, intrinsics.cx + 0.5],
                [0.0, intrinsics.fy, intrinsics.cy + 0.5],
                [0.0, 0.0, 1.0],
            ]
        )
        ni, nj, nk = self._shape
        corners = np.array(
            [[a, b, c] for a in (0, ni - 1) for b in (0, nj - 1) for c in (0, nk - 1)],
            dtype=np.float64,
        )
        P = Kh @ T[:3, :3]
        base = Kh @ (T[:3, :3] @ self._origin + T[:3, 3])
        step = P * self._voxel  # (3 rows U V Z, 3 axes i j k)
        cz = base[2] + corners @ step[2]
        behind = bool(cz.min() <= self._mu)
        # The image region the box can project to (the box's 8 corners bound it when all are in
        # front), with one pixel of border all round; the whole image otherwise.
        if behind:
            c0, c1, r0, r1 = 0, w, 0, h
        else:
            cu = (base[0] + corners @ step[0]) / cz
            cv = (base[1] + corners @ step[1]) / cz
            c0, c1 = int(np.clip(np.floor(cu.min()), 0, w)), int(np.clip(np.ceil(cu.max()), 0, w))
            r0, r1 = int(np.clip(np.floor(cv.min()), 0, h)), int(np.clip(np.ceil(cv.max()), 0, h))
        if c1 <= c0 or r1 <= r0:  # the box is outside the image
            self._n_frames += 1
            return IntegrationStats(n_updated=0, n_near_surface=0, n_valid_pixels=0)
        roi = np.asarray(d[r0:r1, c0:c1], dtype=np.float32)
        if not np.isfinite(roi).all():
            roi = np.where(np.isfinite(roi), roi, np.float32(0.0))
        # Masks as float32 arithmetic: numpy's boolean-mask assignment and ``where`` cost ~10×
        # a plain float op per pixel.
        valid_f = ((roi >= np.float32(min_depth_m)) & (roi <= np.float32(max_depth_m))).astype(
            np.float32
        )
        # A pixel of border, and −1e30 m for "no depth": η = D − z is hugely negative there, so
        # the one test η ≥ −μ rejects invalid pixels and voxels projecting outside the region.
        rh, rw = r1 - r0, c1 - c0
        pad = np.full((rh + 2, rw + 2), _NO_DEPTH, dtype=np.float32)
        pad[1:-1, 1:-1] = roi * valid_f + (valid_f - np.float32(1.0)) * np.float32(-_NO_DEPTH)
        pad_flat = pad.reshape(-1)
        # The measurement weight per pixel (kinect_weight at 0.1 mm steps, < 0.05 % off);
        # 0 on the border and at invalid pixels, so that those voxels keep their value.
        wpad = np.zeros((rh + 2, rw + 2), dtype=np.float32)
        idx = (roi * np.float32(1.0 / _LUT_STEP_M)).astype(np.int32)
        wpad[1:-1, 1:-1] = np.take(self._lut, idx, mode="clip") * valid_f
        wpad_flat = wpad.reshape(-1)
        n_valid = int(np.count_nonzero(valid_f))
        # Shift the projection into the bordered region: column c ↦ c − c0 + 1.
        base = base + np.array([(1 - c0) * base[2], (1 - r0) * base[2], 0.0])
        step = step + np.array([(1 - c0) * step[2], (1 - r0) * step[2], np.zeros(3)])
        h, w = rh, rw
        gi, gj, gk = self._ijk
        # The (j, k) part of each row, once per frame: small (nj·nk).
        jk = [
            (
                (gj * np.float32(step[r, 1]))[:, None] + (gk * np.float32(step[r, 2]))[None, :]
            ).reshape(-1)
            for r in range(3)
        ]
        mu = np.float32(self._mu)
        inv_mu = np.float32(1.0 / self._mu)
        cap = np.float32(self._max_weight)
        w2 = np.int32(w + 2)
        n_upd = n_near = 0
        per = max(1, _CHUNK_VOXELS // (nj * nk))
        for i0 in range(0, ni, per):
            i1 = min(ni, i0 + per)
            sl = slice(i0 * nj * nk, i1 * nj * nk)
            U, V, Z = (
                (
                    (gi[i0:i1] * np.float32(step[r, 0]) + np.float32(base[r]))[:, None]
                    + jk[r][None, :]
                ).reshape(-1)
                for r in range(3)
            )
            inv = np.float32(1.0) / (np.maximum(Z, np.float32(1e-3)) if behind else Z)
            U *= inv
            V *= inv
            np.clip(U, 0, w + 1, out=U)
            np.clip(V, 0, h + 1, out=V)
            flat = V.astype(np.int32)
            flat *= w2
            flat += U.astype(np.int32)
            eta = np.take(pad_flat, flat)
            eta -= Z
            ok = eta >= -mu
            if behind:
                ok &= mu < Z
            # Contiguous slices, no fancy indexing: voxels not updated get weight 0, and
            # F += (f − F) · w / (W + w) leaves them as they were.
            wm = np.take(wpad_flat, flat)
            wm *= ok.astype(np.float32)  # (a float mask: numpy's bool × float32 is 10× slower)
            eta *= inv_mu
            f = np.clip(eta, -1.0, 1.0, out=eta)
            n_upd += int(np.count_nonzero(ok))
            n_near += int(np.count_nonzero(ok & (f < 1.0)))
            W = self._weight[sl]
            F = self._tsdf[sl]
            W_new = W + wm
            np.maximum(W_new, np.float32(1e-30), out=inv)
            wm /= inv
            f -= F
            f *= wm
            F += f
            np.minimum(W_new, cap, out=W)
        self._n_frames += 1
        return IntegrationStats(n_updated=n_upd, n_near_surface=n_near, n_valid_pixels=n_valid)
