"""The compiled ray casts of the visible-edge sampler (numba), imported on first use.

Kept apart from :mod:`~teletwin.render.edges` so that importing it stays cheap (numba's own
import is ~0.5 s) and so that numba caches the machine code on disk (``cache=True`` caches
module-level functions only). Documented where it is used:
:func:`teletwin.render.edges.occluded`.
"""

from __future__ import annotations

import math

import numba
import numpy as np

njit = numba.njit(cache=True, nogil=True)

BOX, CYLINDER, SPHERE = 0, 1, 2


@njit
def _entry_box(o0, o1, o2, d0, d1, d2, h0, h1, h2):
    # Slab test: entry distance lo > 0 into the box |p_k| ≤ h_k, inf if none (a ray
    # starting inside enters nowhere). An axis the ray runs parallel to only bounds it.
    lo, hi = -np.inf, np.inf
    for o, d, h in ((o0, d0, h0), (o1, d1, h1), (o2, d2, h2)):
        if d == 0.0:
            if o < -h or o > h:
                return np.inf
            continue
        t1 = (-h - o) / d
        t2 = (h - o) / d
        if t1 > t2:
            t1, t2 = t2, t1
        lo = max(lo, t1)
        hi = min(hi, t2)
    if hi >= max(lo, 0.0) and lo > 0.0:
        return lo
    return np.inf


@njit
def _entry_cylinder(o0, o1, o2, d0, d1, d2, r, half):
    # Solid cylinder of axis z: the side's quadric, then the two caps' planes.
    best = np.inf
    a = d0 * d0 + d1 * d1
    b = 2.0 * (o0 * d0 + o1 * d1)
    c = o0 * o0 + o1 * o1 - r * r
    disc = b * b - 4.0 * a * c
    if disc >= 0.0 and a > 1e-15:
        t = (-b - math.sqrt(disc)) / (2.0 * a)
        if t > 0.0 and abs(o2 + t * d2) <= half:
            best = t
    if d2 != 0.0:
        for zc in (-half, half):
            tc = (zc - o2) / d2
            if tc > 0.0 and tc < best:
                px = o0 + tc * d0
                py = o1 + tc * d1
                if px * px + py * py <= r * r:
                    best = tc
    return best


@njit
def _entry_sphere(o0, o1, o2, d0, d1, d2, r):
    b = o0 * d0 + o1 * d1 + o2 * d2
    c = o0 * o0 + o1 * o1 + o2 * o2 - r * r
    disc = b * b - c
    if disc < 0.0:
        return np.inf
    t = -b - math.sqrt(disc)
    return t if t > 0.0 else np.inf


@njit
def solid_frames(pose, move, R_move, t_move):
    # Each solid's geom frame (R world ← geom, t) from its pose wxyz_xyz (K, 7) (SO3's
    # quaternion-to-matrix formula), moved by (R_move[m], t_move[m]) where move[k] = m ≥ 0.
    K = pose.shape[0]
    R = np.empty((K, 3, 3))
    t = np.empty((K, 3))
    for k in range(K):
        w, x, y, z = pose[k, 0], pose[k, 1], pose[k, 2], pose[k, 3]
        n = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = w / n, x / n, y / n, z / n
        G = np.empty((3, 3))
        G[0, 0] = 1 - 2 * (y * y + z * z)
        G[0, 1] = 2 * (x * y - w * z)
        G[0, 2] = 2 * (x * z + w * y)
        G[1, 0] = 2 * (x * y + w * z)
        G[1, 1] = 1 - 2 * (x * x + z * z)
        G[1, 2] = 2 * (y * z - w * x)
        G[2, 0] = 2 * (x * z - w * y)
        G[2, 1] = 2 * (y * z + w * x)
        G[2, 2] = 1 - 2 * (x * x + y * y)
        m = move[k]
        for a in range(3):
            if m < 0:
                t[k, a] = pose[k, 4 + a]
                for b in range(3):
                    R[k, a, b] = G[a, b]
                continue
            t[k, a] = t_move[m, a]
            for c in range(3):
                t[k, a] += R_move[m, a, c] * pose[k, 4 + c]
            for b in range(3):
                s = 0.0
                for c in range(3):
                    s += R_move[m, a, c] * G[c, b]
                R[k, a, b] = s
    return R, t


@njit
def hidden_by_solids(c, dirs, dist, limit, kind, R, t, size, radius, hidden):
    # For each ray c + s dirs[i] (world frame, unit directions) not yet hidden: whether a
    # solid k is entered at s < limit[i]. Solid k: kind (BOX, CYLINDER, SPHERE), geom frame
    # (R[k] world ← geom, t[k]), size as Geom.size; radius[k] bounds it (the cheap test
    # first: most solids are nowhere near a ray). Updates ``hidden`` in place.
    n = dirs.shape[0]
    for k in range(kind.shape[0]):
        e0, e1, e2 = t[k, 0] - c[0], t[k, 1] - c[1], t[k, 2] - c[2]
        cc = e0 * e0 + e1 * e1 + e2 * e2
        rad = radius[k]
        # the camera in the geom's frame: Rᵀ (c − t)
        o0 = -(R[k, 0, 0] * e0 + R[k, 1, 0] * e1 + R[k, 2, 0] * e2)
        o1 = -(R[k, 0, 1] * e0 + R[k, 1, 1] * e1 + R[k, 2, 1] * e2)
        o2 = -(R[k, 0, 2] * e0 + R[k, 1, 2] * e1 + R[k, 2, 2] * e2)
        for i in range(n):
            if hidden[i]:
                continue
            w0, w1, w2 = dirs[i, 0], dirs[i, 1], dirs[i, 2]
            along = w0 * e0 + w1 * e1 + w2 * e2
            if along <= -rad or along >= dist[i] + rad or cc - along * along > rad * rad:
                continue
            d0 = R[k, 0, 0] * w0 + R[k, 1, 0] * w1 + R[k, 2, 0] * w2
            d1 = R[k, 0, 1] * w0 + R[k, 1, 1] * w1 + R[k, 2, 1] * w2
            d2 = R[k, 0, 2] * w0 + R[k, 1, 2] * w1 + R[k, 2, 2] * w2
            if kind[k] == BOX:
                s = _entry_box(o0, o1, o2, d0, d1, d2, 0.5 * size[k, 0], 0.5 * size[k, 1],
                               0.5 * size[k, 2])  # fmt: skip
            elif kind[k] == CYLINDER:
                s = _entry_cylinder(o0, o1, o2, d0, d1, d2, size[k, 0], 0.5 * size[k, 2])
            else:
                s = _entry_sphere(o0, o1, o2, d0, d1, d2, size[k, 0])
            if s < limit[i]:
                hidden[i] = True


@njit
def _pixel(Rc, tc, intr, dist, p0, p1, p2):
    # Intrinsics.project_camera of the world point p: (u, v), with OpenCV's distortion.
    x = Rc[0, 0] * p0 + Rc[0, 1] * p1 + Rc[0, 2] * p2 + tc[0]
    y = Rc[1, 0] * p0 + Rc[1, 1] * p1 + Rc[1, 2] * p2 + tc[1]
    z = Rc[2, 0] * p0 + Rc[2, 1] * p1 + Rc[2, 2] * p2 + tc[2]
    x, y = x / z, y / z
    k1, k2, p1_, p2_, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    r2 = x * x + y * y
    radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2.0 * p1_ * x * y + p2_ * (r2 + 2.0 * x * x)
    yd = y * radial + p1_ * (r2 + 2.0 * y * y) + 2.0 * p2_ * x * y
    return intr[0] * xd + intr[2], intr[1] * yd + intr[3]


@njit
def sample_segments(a, b, obj, centre, centre_ok, Rc, tc, intr, dist, near, spacing, end_margin):
    # Samples along segments a[s] → b[s] (world) every ``spacing`` px of their projection,
    # end_margin px clear of the ends; segments with an end behind the near plane or too
    # short are dropped. Returns (kept segments' indices, each sample's kept segment, p
    # (N, 3) world, pixel (N, 2), unit normal (N, 2)): the tangent from the projection of
    # points ±min(¼, ½ px) of the segment around the sample (lens distortion bends edges),
    # the normal turned away from the projected centre of the segment's object obj[s]
    # (centre[o] when centre_ok[o], else the middle of its first kept segment), judged at
    # each segment's middle sample.
    S = a.shape[0]
    keep = np.zeros(S, dtype=np.bool_)
    ua, va, ub, vb = np.empty(S), np.empty(S), np.empty(S), np.empty(S)
    length, count = np.empty(S), np.zeros(S, dtype=np.intp)
    total = 0
    for s in range(S):
        za = Rc[2, 0] * a[s, 0] + Rc[2, 1] * a[s, 1] + Rc[2, 2] * a[s, 2] + tc[2]
        zb = Rc[2, 0] * b[s, 0] + Rc[2, 1] * b[s, 1] + Rc[2, 2] * b[s, 2] + tc[2]
        if not (za > near and zb > near):
            continue
        ua[s], va[s] = _pixel(Rc, tc, intr, dist, a[s, 0], a[s, 1], a[s, 2])
        ub[s], vb[s] = _pixel(Rc, tc, intr, dist, b[s, 0], b[s, 1], b[s, 2])
        length[s] = math.hypot(ub[s] - ua[s], vb[s] - va[s])
        usable = length[s] - 2.0 * end_margin
        if usable > 0.0:
            keep[s] = True
            count[s] = int(usable // spacing) + 1
            total += count[s]
    kept = np.flatnonzero(keep)
    seg = np.empty(total, dtype=np.intp)
    p = np.empty((total, 3))
    pixel = np.empty((total, 2))
    normal = np.empty((total, 2))
    centre_px = centre.copy()
    have = centre_ok.copy()
    i = 0
    for q in range(kept.shape[0]):
        s = kept[q]
        o = obj[s]
        if not have[o]:
            centre_px[o, 0] = 0.5 * (ua[s] + ub[s])
            centre_px[o, 1] = 0.5 * (va[s] + vb[s])
            have[o] = True
        n = count[s]
        usable = length[s] - 2.0 * end_margin
        eps = min(0.25, 0.5 / length[s])
        d0, d1, d2 = b[s, 0] - a[s, 0], b[s, 1] - a[s, 1], b[s, 2] - a[s, 2]
        first = i
        for j in range(n):
            t = (end_margin + (usable - (n - 1) * spacing) / 2.0 + spacing * j) / length[s]
            seg[i] = q
            p[i, 0], p[i, 1], p[i, 2] = a[s, 0] + t * d0, a[s, 1] + t * d1, a[s, 2] + t * d2
            pixel[i, 0], pixel[i, 1] = _pixel(Rc, tc, intr, dist, p[i, 0], p[i, 1], p[i, 2])
            tf, tb = min(t + eps, 1.0), max(t - eps, 0.0)
            fu, fv = _pixel(Rc, tc, intr, dist, a[s, 0] + tf * d0, a[s, 1] + tf * d1,
                            a[s, 2] + tf * d2)  # fmt: skip
            bu, bv = _pixel(Rc, tc, intr, dist, a[s, 0] + tb * d0, a[s, 1] + tb * d1,
                            a[s, 2] + tb * d2)  # fmt: skip
            tu, tv = fu - bu, fv - bv
            norm = math.hypot(tu, tv)
            normal[i, 0], normal[i, 1] = -tv / norm, tu / norm
            i += 1
        mid = first + n // 2
        side = (0.5 * (ua[s] + ub[s]) - centre_px[o, 0]) * normal[mid, 0] + (
            0.5 * (va[s] + vb[s]) - centre_px[o, 1]
        ) * normal[mid, 1]
        if side < 0.0:
            for k in range(first, i):
                normal[k, 0] = -normal[k, 0]
                normal[k, 1] = -normal[k, 1]
    return kept, seg, p, pixel, normal
