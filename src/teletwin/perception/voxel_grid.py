"""A uniform voxel grid over a cloud, and the exact neighbour searches it serves (compiled).

Points are sorted by cell; cell ``(i, j, l)`` of side h (l along the axis the cloud spans most)
has the key ``(i·nj + j)·nl + l``, so the cells of one ``(i, j)`` column are one contiguous run
of points, found by a binary search over the column's occupied cells. **k-NN**
(:func:`knn_pca_normals`): all points within a radius ρ of the query are gathered — the columns
in order of their lower bound on the lateral distance, each over the run of its cells that the
ball reaches, stopping at the first column it cannot reach — and if there are at least k, the k
nearest of them are exactly the query's k nearest. ρ starts at 1.15 × the previous query's k-th
distance (queries run in cell order, so the previous one is a neighbour) and grows ×1.5 while
fewer than k are found. The k nearest are picked by bisection on d² over branch-free counts (a
quickselect's branches mispredict), and their scatter, its smallest eigenvector (the closed
form of ``normals.smallest_eigenvectors``), are computed in the same loop. **Radius counts**
(:func:`radius_counts_at_least`): cells of side r, 27 cells a point, stopping at k.

The compiled loops (numba) are the reason for this module: the same search written with NumPy
gathers spends its time on temporaries (a voxel brute force took 1.2–1.6 s for the distances
alone on 131,000 queries × 256 candidates), and SciPy's KD-tree spent 1.2 s on the k = 50
queries of PCL's table_scene_mug_stereo_textured.pcd, where PCL's whole NormalEstimation
takes 0.54 s. Kernels compile on first use (``cache=True`` keeps the machine code between
processes); nothing is compiled, and numba is not imported, at import time.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "VoxelGrid",
    "build_grid",
    "knn_pca_normals",
    "radius_counts_at_least",
    "search_columns",
    "smallest_eigenvector_kernel",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
_MAX_COLUMNS = 1 << 22  # dense column index: 32 MB of int64 at most
_SIDE_PER_KTH = 1.0  # cell side / median k-th neighbour distance (tuned on PCL's captures)


@dataclass(frozen=True)
class VoxelGrid:
    """Points sorted by cell, their coordinates permuted so that axis 2 (l) spans the most.

    Attributes:
        sorted_points: (N, 3) float64, metres, in cell order, axes ``perm`` of the input.
        order: (N,) index into the original points of each sorted point.
        perm: (3,) input axis of each grid axis.
        cell_of: (N, 3) int64 cell (i, j, l) of each sorted point.
        col_start: (ni·nj + 1,) first occupied cell of each column ``i·nj + j``.
        cell_l: (M,) l of each occupied cell (ascending within a column).
        cell_first: (M + 1,) first sorted point of each occupied cell.
        dims: (3,) cells along the grid axes.
        origin_m: (3,) corner of cell (0, 0, 0), metres, grid axes.
        side_m: cell side h, metres.
    """

    sorted_points: FloatArray
    order: IntArray
    perm: IntArray
    cell_of: IntArray
    col_start: IntArray
    cell_l: IntArray
    cell_first: IntArray
    dims: IntArray
    origin_m: FloatArray
    side_m: float

    @property
    def index(self) -> tuple[IntArray, IntArray, IntArray]:
        """(col_start, cell_l, cell_first), as the kernels take them."""
        return self.col_start, self.cell_l, self.cell_first


def build_grid(points: FloatArray, side_m: float) -> VoxelGrid | None:
    """Grid of cell side ``side_m`` over (N, 3) finite points; None past 2²² columns.

    Only the columns are dense (the two shorter axes); occupied cells are listed per column,
    so a deep cloud with a fine grid costs memory by its points, not by its volume.
    """
    lo = points.min(axis=0)
    perm = np.argsort(np.ptp(points, axis=0), kind="stable").astype(np.int64)
    cell = np.floor((points[:, perm] - lo[perm]) / side_m).astype(np.int64)
    dims = cell.max(axis=0) + 1
    columns = int(dims[0]) * int(dims[1])
    if columns > _MAX_COLUMNS or int(dims[2]) > _MAX_COLUMNS:
        return None
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    order = np.argsort(key, kind="stable")
    sk = key[order]
    first = np.flatnonzero(np.diff(sk)) + 1
    cell_first = np.concatenate([[0], first, [len(sk)]]).astype(np.int64)
    cell_key = sk[cell_first[:-1]]
    col_start = np.zeros(columns + 1, dtype=np.int64)
    np.cumsum(np.bincount(cell_key // dims[2], minlength=columns), out=col_start[1:])
    return VoxelGrid(
        sorted_points=np.ascontiguousarray(points[order][:, perm]),
        order=order,
        perm=perm,
        cell_of=np.ascontiguousarray(cell[order]),
        col_start=col_start,
        cell_l=np.ascontiguousarray(cell_key % dims[2]),
        cell_first=cell_first,
        dims=dims,
        origin_m=np.ascontiguousarray(lo[perm]),
        side_m=float(side_m),
    )


def _kernels():
    import numba

    njit = numba.njit(cache=True, fastmath=False, nogil=True)

    @njit
    def run(col_start, cell_l, cell_first, col, l0, l1):
        # Points of the cells l0 … l1 of column ``col``: one contiguous range (binary search
        # over the column's occupied cells, sorted by l).
        a, b = col_start[col], col_start[col + 1]
        lo, hi = a, b
        while lo < hi:
            mid = (lo + hi) // 2
            if cell_l[mid] < l0:
                lo = mid + 1
            else:
                hi = mid
        first = lo
        hi = b
        while lo < hi:
            mid = (lo + hi) // 2
            if cell_l[mid] <= l1:
                lo = mid + 1
            else:
                hi = mid
        return cell_first[first], cell_first[lo]

    @njit
    def gather(
        pts, col_start, cell_l, cell_first, dims, origin, h, q, cell, columns, bounds, r2, buf
    ):
        # Every point within √r2 of q, as (dx, dy, dz, d²) columns of buf (4, N): the columns
        # nearest first, each over the run of its cells that the ball reaches, up to the first
        # column the ball cannot reach.
        ni, nj = dims[0], dims[1]
        ci, cj, cl = cell[0], cell[1], cell[2]
        q0, q1, q2 = q[0], q[1], q[2]
        f0 = q0 - (origin[0] + ci * h)
        f1 = q1 - (origin[1] + cj * h)
        f2 = q2 - (origin[2] + cl * h)
        reach = columns[columns.shape[0] - 1, 0]
        size = 0
        for o in range(columns.shape[0] - 1):
            if bounds[o] * bounds[o] > r2:
                break
            di, dj = columns[o, 0], columns[o, 1]
            i, j = ci + di, cj + dj
            if i < 0 or j < 0 or i >= ni or j >= nj:
                continue
            g = 0.0
            if di > 0:
                e = di * h - f0
                g += e * e
            elif di < 0:
                e = (-di - 1) * h + f0
                g += e * e
            if dj > 0:
                e = dj * h - f1
                g += e * e
            elif dj < 0:
                e = (-dj - 1) * h + f1
                g += e * e
            room2 = r2 - g
            if room2 < 0:
                continue
            room = np.sqrt(room2)
            up = min(int((room + f2) / h), reach)  # cells l + m with m h − f2 ≤ room
            down = min(int((room - f2) / h) + 1, reach) if room >= f2 else 0
            lo, hi = run(col_start, cell_l, cell_first, i * nj + j, cl - down, cl + up)
            for s in range(lo, hi):
                d0 = pts[s, 0] - q0
                d1 = pts[s, 1] - q1
                d2 = pts[s, 2] - q2
                d = d0 * d0 + d1 * d1 + d2 * d2
                buf[0, size] = d0  # branch-free: written always, kept when within the ball
                buf[1, size] = d1
                buf[2, size] = d2
                buf[3, size] = d
                size += d <= r2
        return size

    @njit
    def keep_nearest(buf, size, k, r2, weight):
        # weight[0:size] = 1 for the k nearest rows of buf, else 0; returns the k-th d².
        # Bisection on d² over branch-free counts (a quickselect's branches mispredict):
        # the bracket (lo, hi] holds the k-th distance, count(d² ≤ hi) ≥ k > count(d² ≤ lo).
        d2 = buf[3]
        lo, hi = 0.0, r2
        c_hi = size
        for _ in range(64):
            if c_hi == k:
                break
            mid = 0.5 * (lo + hi)
            if not (lo < mid < hi):
                break
            c = 0
            for a in range(size):
                c += d2[a] <= mid
            if c >= k:
                hi, c_hi = mid, c
            else:
                lo = mid
        for a in range(size):
            weight[a] = buf[3, a] <= hi
        if c_hi > k:  # equal distances across the k-th: take the first of them, in order
            extra = c_hi - k
            for a in range(size - 1, -1, -1):
                if extra > 0 and lo < buf[3, a] <= hi:
                    weight[a] = 0.0
                    extra -= 1
        kth = 0.0
        for a in range(size):
            if weight[a] > 0 and buf[3, a] > kth:
                kth = buf[3, a]
        return kth

    @njit
    def knn_one(
        pts,
        col_start,
        cell_l,
        cell_first,
        dims,
        origin,
        h,
        q,
        cell,
        k,
        columns,
        bounds,
        guess,
        buf,
        weight,
    ):
        """Mark the k nearest of q (its cell given): weight[0:size] over buf's rows.

        ``columns`` (M + 1, 2) are (i, j) cell offsets nearest first, ``bounds`` their lower
        bounds (metres) on the lateral distance, and the last row a sentinel whose first
        entry is the search's reach S in cells. All points within a radius (first
        ``guess``, grown ×1.5 until it holds k) are gathered and the k nearest of them kept,
        so they are exactly q's k nearest. Returns (size, found, k-th distance): found is
        k, fewer (all points, when the grid has fewer within reach of a cell that covers it),
        or −1 when the radius would pass the reach S·h (the caller falls back).
        ``buf`` needs room for N rows.
        """
        ni, nj, nl = dims[0], dims[1], dims[2]
        reach = columns[columns.shape[0] - 1, 0]
        limit = reach * h
        whole = (
            cell[0] - reach <= 0
            and cell[1] - reach <= 0
            and cell[2] - reach <= 0
            and cell[0] + reach >= ni - 1
            and cell[1] + reach >= nj - 1
            and cell[2] + reach >= nl - 1
        )
        r = min(guess, limit)
        while True:
            size = gather(
                pts,
                col_start,
                cell_l,
                cell_first,
                dims,
                origin,
                h,
                q,
                cell,
                columns,
                bounds,
                r * r,
                buf,
            )
            if size >= k:
                return size, k, np.sqrt(keep_nearest(buf, size, k, r * r, weight))
            if r >= limit:
                if whole:
                    for a in range(size):
                        weight[a] = 1.0
                    return size, size, np.inf
                return size, -1, np.inf
            r = min(r * 1.5, limit)

    @njit
    def scatter(buf, weight, size):
        # Σ w (p − p̄)(p − p̄)ᵀ of the kept rows (coordinates relative to the query).
        n = sx = sy = sz = sxx = sxy = sxz = syy = syz = szz = 0.0
        for a in range(size):
            w = weight[a]
            x, y, z = buf[0, a], buf[1, a], buf[2, a]
            n += w
            sx += w * x
            sy += w * y
            sz += w * z
            sxx += w * x * x
            sxy += w * x * y
            sxz += w * x * z
            syy += w * y * y
            syz += w * y * z
            szz += w * z * z
        n = max(n, 1.0)
        return (
            sxx - sx * sx / n,
            sxy - sx * sy / n,
            sxz - sx * sz / n,
            syy - sy * sy / n,
            syz - sy * sz / n,
            szz - sz * sz / n,
        )

    @njit
    def smallest_eigvec(c00, c01, c02, c11, c12, c22, out):
        # As normals.smallest_eigenvectors, one matrix (PCL's eigen33 closed form).
        scale = max(abs(c00), abs(c01), abs(c02), abs(c11), abs(c12), abs(c22))
        if not scale > 0:
            return False
        a00, a01, a02 = c00 / scale, c01 / scale, c02 / scale
        a11, a12, a22 = c11 / scale, c12 / scale, c22 / scale
        m = (a00 + a11 + a22) / 3.0
        b00, b11, b22 = a00 - m, a11 - m, a22 - m
        qq = (b00 * b11 + b00 * b22 + b11 * b22 - a01 * a01 - a02 * a02 - a12 * a12) / 3.0
        det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
        det += a02 * (a01 * a12 - b11 * a02)
        p = np.sqrt(max(-qq, 0.0))
        cos3 = min(max(det / max(2.0 * p * p * p, 1e-300), -1.0), 1.0)
        lam0 = m + 2.0 * p * np.cos((np.arccos(cos3) + 2.0 * np.pi) / 3.0)
        d0, d1, d2 = a00 - lam0, a11 - lam0, a22 - lam0
        x0, y0, z0 = a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01
        x1, y1, z1 = a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02
        x2, y2, z2 = d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02
        n0 = x0 * x0 + y0 * y0 + z0 * z0
        n1 = x1 * x1 + y1 * y1 + z1 * z1
        n2 = x2 * x2 + y2 * y2 + z2 * z2
        if n0 >= n1 and n0 >= n2:
            x, y, z, nn = x0, y0, z0, n0
        elif n1 >= n2:
            x, y, z, nn = x1, y1, z1, n1
        else:
            x, y, z, nn = x2, y2, z2, n2
        length = np.sqrt(nn)
        if not length > 1e-6:
            return False
        out[0], out[1], out[2] = x / length, y / length, z / length
        return True

    @njit
    def normals_kernel(
        pts,
        cells,
        col_start,
        cell_l,
        cell_first,
        dims,
        origin,
        h,
        k,
        columns,
        bounds,
        guess0,
        out,
        status,
    ):
        # status: 1 normal set; 0 λ₀ repeated (out holds the scatter's 6 entries); −1 search
        # gave up (too far from its neighbours).
        n = pts.shape[0]
        buf = np.empty((4, n + 1))
        weight = np.empty(n)
        vec = np.empty(3)
        guess = guess0
        for t in range(n):
            size, found, kth = knn_one(
                pts,
                col_start,
                cell_l,
                cell_first,
                dims,
                origin,
                h,
                pts[t],
                cells[t],
                k,
                columns,
                bounds,
                guess,
                buf,
                weight,
            )
            if found < 0:
                status[t] = -1
                continue
            if found == k:
                guess = kth * 1.15  # the next query (the same or a nearby cell) is alike
            c = scatter(buf, weight, size)
            if smallest_eigvec(c[0], c[1], c[2], c[3], c[4], c[5], vec):
                out[t, 0], out[t, 1], out[t, 2] = vec[0], vec[1], vec[2]
                status[t] = 1
            else:
                for a in range(6):
                    out[t, a] = c[a]
                status[t] = 0
        return 0

    @njit
    def kth_kernel(
        pts,
        cells,
        col_start,
        cell_l,
        cell_first,
        dims,
        origin,
        h,
        k,
        columns,
        bounds,
        guess,
        which,
        kth,
    ):
        # Distance of the k-th neighbour of the points ``which`` (inf where not found).
        buf = np.empty((4, pts.shape[0] + 1))
        weight = np.empty(pts.shape[0])
        for w in range(which.shape[0]):
            t = which[w]
            _, found, far = knn_one(
                pts,
                col_start,
                cell_l,
                cell_first,
                dims,
                origin,
                h,
                pts[t],
                cells[t],
                k,
                columns,
                bounds,
                guess,
                buf,
                weight,
            )
            kth[w] = far if found == k else np.inf
        return 0

    @njit
    def counts_kernel(pts, cells, col_start, cell_l, cell_first, dims, r2, k, keep):
        # keep[t]: at least k other points within √r2; cells of side ≥ r, so 3×3×3 suffices.
        ni, nj = dims[0], dims[1]
        for t in range(pts.shape[0]):
            q0, q1, q2 = pts[t, 0], pts[t, 1], pts[t, 2]
            ci, cj, cl = cells[t, 0], cells[t, 1], cells[t, 2]
            count = -1  # the point itself is counted once
            for i in range(max(ci - 1, 0), min(ci + 1, ni - 1) + 1):
                for j in range(max(cj - 1, 0), min(cj + 1, nj - 1) + 1):
                    lo, hi = run(col_start, cell_l, cell_first, i * nj + j, cl - 1, cl + 1)
                    for s in range(lo, hi):
                        d0 = pts[s, 0] - q0
                        d1 = pts[s, 1] - q1
                        d2 = pts[s, 2] - q2
                        if d0 * d0 + d1 * d1 + d2 * d2 <= r2:
                            count += 1
                    if count >= k:
                        break
                if count >= k:
                    break
            keep[t] = count >= k
        return 0

    return normals_kernel, counts_kernel, kth_kernel, smallest_eigvec


@functools.cache
def _get():
    # Compiled once per process (numba caches the machine code on disk between processes).
    return _kernels()


def smallest_eigenvector_kernel():
    """The compiled one-matrix form of ``normals.smallest_eigenvectors``, for other kernels.

    Called as ``f(c00, c01, c02, c11, c12, c22, out3) -> bool``; False (out untouched) where
    the smallest eigenvalue is repeated and ``numpy.linalg.eigh`` has to decide.
    """
    return _get()[3]


def _kth_median(points: FloatArray, k: int) -> float:
    """Median k-th neighbour distance of 256 points spread over the cloud, metres."""
    n = len(points)
    span = np.maximum(np.ptp(points, axis=0), 1e-9)
    # A trial grid as if the points filled their box (coarse for a surface: it only has to
    # answer 256 queries).
    side = max(float(np.prod(span)) / n, 1e-30) ** (1.0 / 3.0)
    grid = _grid_within_memory(points, side)
    kth_kernel = _get()[2]  # type: ignore[index]
    sample = np.linspace(0, n - 1, min(n, 256)).astype(np.int64)
    kth = np.empty(len(sample))
    columns, bounds = search_columns(grid.side_m, min(int(np.max(grid.dims)), 12))
    kth_kernel(
        grid.sorted_points,
        grid.cell_of,
        *grid.index,
        grid.dims,
        grid.origin_m,
        grid.side_m,
        k,
        columns,
        bounds,
        side,
        sample,
        kth,
    )
    good = kth[np.isfinite(kth) & (kth > 0)]
    return float(np.median(good)) if len(good) else side


def _grid_within_memory(points: FloatArray, side_m: float) -> VoxelGrid:
    grid = build_grid(points, side_m)
    while grid is None:
        side_m *= 2.0
        grid = build_grid(points, side_m)
    return grid


def search_columns(side_m: float, shells: int) -> tuple[IntArray, FloatArray]:
    """(i, j) cell offsets within Chebyshev radius ``shells``, nearest first, and a sentinel.

    Returns (M + 1, 2) offsets and (M + 1,) lower bounds, metres, on the lateral distance
    from any point of a cell to any point of a cell in that column, ``h·√Σ max(|dₐ| − 1, 0)²``,
    ascending; the last row is ``(shells, shells)``: every cell beyond reach is at least
    ``shells·h`` away.
    """
    r = np.arange(-shells, shells + 1)
    off = np.stack(np.meshgrid(r, r, indexing="ij"), axis=-1).reshape(-1, 2)
    gap = np.maximum(np.abs(off) - 1, 0).astype(np.float64)
    lb = side_m * np.sqrt(np.einsum("ij,ij->i", gap, gap))
    order = np.lexsort((np.einsum("ij,ij->i", off, off), lb))
    offsets = np.vstack([off[order], [[shells, shells]]]).astype(np.int64)
    return offsets, np.append(lb[order], shells * side_m)


def knn_pca_normals(
    points: FloatArray, k: int, *, side_m: float | None = None, shells: int = 8
) -> tuple[FloatArray, BoolArray]:
    """PCA normals (N, 3) of the exact k nearest neighbours (the point included), unoriented.

    The normal is the eigenvector of the smallest eigenvalue of the neighbours' scatter
    (closed form; ``numpy.linalg.eigh`` where the smallest eigenvalue is repeated). Points
    whose k neighbours lie more than ``shells`` cells away are searched by SciPy's KD-tree.

    Args:
        points: (N, 3) finite, metres.
        k: neighbours, 3 ≤ k ≤ N.
        side_m: cell side; default the median k-th neighbour distance of a sample.

    Returns:
        Normals (N, 3) and (N,) True where defined (all, for k ≥ 3 distinct points).
    """
    from teletwin.perception.normals import smallest_eigenvectors

    n = len(points)
    kth = _kth_median(points, k)
    grid = _grid_within_memory(points, _SIDE_PER_KTH * kth if side_m is None else side_m)
    normals_kernel = _get()[0]  # type: ignore[index]
    columns, bounds = search_columns(grid.side_m, shells)
    out = np.zeros((n, 6))
    status = np.zeros(n, dtype=np.int8)
    normals_kernel(
        grid.sorted_points,
        grid.cell_of,
        *grid.index,
        grid.dims,
        grid.origin_m,
        grid.side_m,
        k,
        columns,
        bounds,
        kth,
        out,
        status,
    )
    flat = np.flatnonzero(status == 0)
    if len(flat):  # λ₀ repeated (a line, a point): eigh decides, as in smallest_eigenvectors
        c = out[flat]
        cov = np.stack([c[:, [0, 1, 2]], c[:, [1, 3, 4]], c[:, [2, 4, 5]]], axis=1)
        out[flat, :3] = smallest_eigenvectors(cov)
    far = np.flatnonzero(status < 0)
    if len(far):
        from scipy.spatial import KDTree

        tree = KDTree(grid.sorted_points, leafsize=16, balanced_tree=False, compact_nodes=False)
        _, nb = tree.query(grid.sorted_points[far], k=k)
        q = grid.sorted_points[np.asarray(nb).reshape(len(far), k)]
        q = q - q.mean(axis=1, keepdims=True)
        out[far, :3] = smallest_eigenvectors(np.einsum("nki,nkj->nij", q, q))
    out = out[:, :3]
    normals = np.empty_like(out)
    normals[np.ix_(grid.order, grid.perm)] = out  # back to the input's order and axes
    return normals, np.ones(n, dtype=bool)


def radius_counts_at_least(points: FloatArray, radius_m: float, k: int) -> BoolArray | None:
    """(N,) True where a point has at least k other points within ``radius_m`` (≤ counts).

    Cells of side r: every neighbour lies in the 3 × 3 × 3 block around a point's cell, and
    the count stops at k. None when that grid would need more than 2²⁴ cells.
    """
    grid = build_grid(points, radius_m * (1.0 + 1e-9))
    if grid is None:
        return None
    counts_kernel = _get()[1]  # type: ignore[index]
    keep = np.zeros(len(points), dtype=np.bool_)
    counts_kernel(grid.sorted_points, grid.cell_of, *grid.index, grid.dims, radius_m**2, k, keep)
    out = np.empty(len(points), dtype=bool)
    out[grid.order] = keep
    return out
