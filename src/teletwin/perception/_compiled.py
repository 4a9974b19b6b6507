"""The compiled loops of perception (numba), imported only where a search or a filter runs.

Kept apart from the modules that use them so that importing those stays cheap (numba's own
import is ~0.5 s) and so that numba can cache the machine code on disk (``cache=True``): it
caches module-level functions, not closures. Each function is documented where it is used:
:mod:`~teletwin.perception.voxel_grid` (k-NN and radius searches over a voxel grid),
:mod:`~teletwin.perception.integral_normals` (PCL's depth-change map and window sums),
:mod:`~teletwin.perception.plane` and :mod:`~teletwin.perception.cylinder` (hypothesis
scores and MSAC costs, one pass per hypothesis, and the refinements' sums).
"""

from __future__ import annotations

import numba
import numpy as np

njit = numba.njit(cache=True, nogil=True)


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
def gather(pts, col_start, cell_l, cell_first, dims, origin, h, q, cell, columns, bounds, r2, buf):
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
    # As normals.smallest_eigenvectors, one matrix (PCL's eigen33 closed form). If out holds
    # a unit vector on entry (the previous point's normal: neighbours' windows overlap), the
    # smallest root y₀ of the cubic y³ − 3p²y − det (y = λ − m) comes from Newton's method
    # started at that vector's Rayleigh quotient (≥ λ₀), when it lies below the cubic's local
    # maximum at −p: there the cubic is increasing and concave, so the first step lands at
    # or below y₀ and the next rise to it, quadratically (2–3 steps instead of acos and cos,
    # a third of this function's time). Otherwise, or unconverged after 5 steps, the
    # trigonometric closed form.
    scale = max(abs(c00), abs(c01), abs(c02), abs(c11), abs(c12), abs(c22))
    if not scale > 0:
        return False
    inv = 1.0 / scale  # products by reciprocals, not quotients: the divisions were its cost
    a00, a01, a02 = c00 * inv, c01 * inv, c02 * inv
    a11, a12, a22 = c11 * inv, c12 * inv, c22 * inv
    m = (a00 + a11 + a22) * (1.0 / 3.0)
    b00, b11, b22 = a00 - m, a11 - m, a22 - m
    qq = (b00 * b11 + b00 * b22 + b11 * b22 - a01 * a01 - a02 * a02 - a12 * a12) * (1.0 / 3.0)
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
    det += a02 * (a01 * a12 - b11 * a02)
    p2 = max(-qq, 0.0)
    p = np.sqrt(p2)
    g0, g1, g2 = out[0], out[1], out[2]
    y = b00 * g0 * g0 + b11 * g1 * g1 + b22 * g2 * g2  # NaN when out holds no vector
    y += 2.0 * (a01 * g0 * g1 + a02 * g0 * g2 + a12 * g1 * g2)
    found = False
    if y < -p:
        for _ in range(5):
            step = ((y * y - 3.0 * p2) * y - det) / (3.0 * (y * y - p2))
            y -= step
            if abs(step) <= 1e-9 * p:  # one more step: the error is then ~ step²
                y -= ((y * y - 3.0 * p2) * y - det) / (3.0 * (y * y - p2))
                found = True
                break
    if not found:
        cos3 = min(max(det / max(2.0 * p * p * p, 1e-300), -1.0), 1.0)
        y = 2.0 * p * np.cos((np.arccos(cos3) + 2.0 * np.pi) / 3.0)
    lam0 = m + y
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
    inv = 1.0 / length
    out[0], out[1], out[2] = x * inv, y * inv, z * inv
    return True


@njit
def cell_candidates(
    pts, col_start, cell_l, cell_first, dims, h, cell, box_lo, reach2, columns, bounds, cand
):
    # Every point within √reach2 of the box of ``cell`` (corner box_lo, side h), as rows
    # (x, y, z) of cand (3, N); any query inside the box then finds there every point within
    # √reach2 of itself (the box is at least as near as the query).
    ni, nj = dims[0], dims[1]
    ci, cj, cl = cell[0], cell[1], cell[2]
    hi0, hi1, hi2 = box_lo[0] + h, box_lo[1] + h, box_lo[2] + h
    size = 0
    for o in range(columns.shape[0] - 1):
        g2 = bounds[o] * bounds[o]
        if g2 > reach2:
            break
        i, j = ci + columns[o, 0], cj + columns[o, 1]
        if i < 0 or j < 0 or i >= ni or j >= nj:
            continue
        m = int(np.sqrt(reach2 - g2) / h) + 1  # cells l ± m: their gap (m − 1) h ≤ the room
        lo, hi = run(col_start, cell_l, cell_first, i * nj + j, cl - m, cl + m)
        for s in range(lo, hi):
            x, y, z = pts[s, 0], pts[s, 1], pts[s, 2]
            e0 = max(box_lo[0] - x, 0.0, x - hi0)
            e1 = max(box_lo[1] - y, 0.0, y - hi1)
            e2 = max(box_lo[2] - z, 0.0, z - hi2)
            cand[0, size] = x  # branch-free: written always, kept when within reach
            cand[1, size] = y
            cand[2, size] = z
            size += e0 * e0 + e1 * e1 + e2 * e2 <= reach2
    return size


@njit
def within(cand, n_cand, q, r2, buf):
    # The candidates within √r2 of q as rows (dx, dy, dz, d²) of buf, in candidate order.
    q0, q1, q2 = q[0], q[1], q[2]
    size = 0
    for a in range(n_cand):
        d0 = cand[0, a] - q0
        d1 = cand[1, a] - q1
        d2 = cand[2, a] - q2
        d = d0 * d0 + d1 * d1 + d2 * d2
        buf[0, size] = d0
        buf[1, size] = d1
        buf[2, size] = d2
        buf[3, size] = d
        size += d <= r2
    return size


@njit
def normals_by_cell(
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
    # PCA normals of the k nearest, queries taken a cell at a time (status: 1 normal set; 0 λ₀
    # repeated, out holds the scatter's 6 entries; −1 beyond the search's reach). The cell's
    # candidates (all points within R of its box, R = 1.2 × the largest k-th distance of the
    # previous cell) are gathered once for its queries, and each query keeps the k nearest of
    # those within its radius (1.15 × the previous k-th distance, then R). A query with fewer
    # than k within R is searched alone (knn_one).
    n = pts.shape[0]
    buf = np.empty((4, n + 1))
    cand = np.empty((3, n + 1))
    weight = np.empty(n)
    vec = np.full(3, np.nan)  # smallest_eigvec's guess: none yet
    box = np.empty(3)
    guess = guess0
    most = 0.999 * bounds[bounds.shape[0] - 1]  # within the columns listed (exact up to it)
    reach = min(1.2 * guess0, most)
    for c in range(cell_first.shape[0] - 1):
        t0, t1 = cell_first[c], cell_first[c + 1]
        cell = cells[t0]
        for a in range(3):
            box[a] = origin[a] + cell[a] * h
        n_cand = cell_candidates(
            pts, col_start, cell_l, cell_first, dims, h, cell, box, reach * reach, columns, bounds,
            cand,
        )  # fmt: skip
        widest = 0.0
        for t in range(t0, t1):
            r = min(guess, reach)
            size = within(cand, n_cand, pts[t], r * r, buf)
            if size < k and r < reach:
                r = reach
                size = within(cand, n_cand, pts[t], r * r, buf)
            if size >= k:
                found, kth = k, np.sqrt(keep_nearest(buf, size, k, r * r, weight))
            else:
                size, found, kth = knn_one(
                    pts, col_start, cell_l, cell_first, dims, origin, h, pts[t], cell, k,
                    columns, bounds, 1.5 * reach, buf, weight,
                )  # fmt: skip
            if found < 0:
                status[t] = -1
                continue
            if found == k:
                guess = kth * 1.15  # the next query (the same or a nearby cell) is alike
                widest = max(widest, kth)
            sc = scatter(buf, weight, size)
            if smallest_eigvec(sc[0], sc[1], sc[2], sc[3], sc[4], sc[5], vec):
                out[t, 0], out[t, 1], out[t, 2] = vec[0], vec[1], vec[2]
                status[t] = 1
            else:
                for a in range(6):
                    out[t, a] = sc[a]
                status[t] = 0
        if widest > 0.0:
            reach = min(1.2 * widest, most)
    return 0


@njit
def brute_normals(pts, which, k, out, status):
    # The k nearest of the points ``which`` by a pass over all points each (for the few that
    # the grid search gave up on): d² of all, the k-th by partition, its scatter.
    n = pts.shape[0]
    buf = np.empty((4, n))
    weight = np.empty(n)
    d2 = np.empty(n)
    vec = np.full(3, np.nan)  # smallest_eigvec's guess: none yet
    for w in range(which.shape[0]):
        t = which[w]
        for s in range(n):
            e0, e1, e2 = pts[s, 0] - pts[t, 0], pts[s, 1] - pts[t, 1], pts[s, 2] - pts[t, 2]
            d2[s] = e0 * e0 + e1 * e1 + e2 * e2
        r2 = np.partition(d2, k - 1)[k - 1]
        size = 0
        for s in range(n):
            e0, e1, e2 = pts[s, 0] - pts[t, 0], pts[s, 1] - pts[t, 1], pts[s, 2] - pts[t, 2]
            buf[0, size], buf[1, size], buf[2, size] = e0, e1, e2
            buf[3, size] = e0 * e0 + e1 * e1 + e2 * e2
            size += buf[3, size] <= r2
        keep_nearest(buf, size, k, r2, weight)
        sc = scatter(buf, weight, size)
        if smallest_eigvec(sc[0], sc[1], sc[2], sc[3], sc[4], sc[5], vec):
            out[t, 0], out[t, 1], out[t, 2] = vec[0], vec[1], vec[2]
            status[t] = 1
        else:
            for a in range(6):
                out[t, a] = sc[a]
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


@njit
def depth_change_distance(z, factor):
    # PCL's depth-change map (0 at a jump |Δz| > 2 f (|z| + 1) to the right or below, and
    # at a missing pixel), then its two chamfer passes (steps 1 and 1.4 px) — in float32,
    # as PCL: the window side is the floor of this distance, and the order and precision
    # of the additions decide it where the distance is a whole number of pixels.
    h, w = z.shape
    one, diag = np.float32(1.0), np.float32(1.4)
    d = np.full((h, w), np.float32(w + h))
    for r in range(h - 1):
        for c in range(w - 1):
            a = z[r, c]
            limit = factor * (abs(a) + one) * np.float32(2.0)
            if not abs(a - z[r, c + 1]) <= limit:  # NaN is a jump too
                d[r, c] = 0.0
                d[r, c + 1] = 0.0
            if not abs(a - z[r + 1, c]) <= limit:
                d[r, c] = 0.0
                d[r + 1, c] = 0.0
    for r in range(1, h):  # from the top left; column 0 keeps its value (PCL's row end)
        for c in range(1, w):
            v = min(d[r - 1, c - 1] + diag, d[r - 1, c] + one, d[r, c - 1] + one)
            if c + 1 < w:
                v = min(v, d[r - 1, c + 1] + diag)
            if v < d[r, c]:
                d[r, c] = v
    for r in range(h - 2, -1, -1):  # from the bottom right; column w − 1 likewise
        for c in range(w - 2, -1, -1):
            v = min(d[r + 1, c + 1] + diag, d[r + 1, c] + one, d[r, c + 1] + one)
            if c >= 1:
                v = min(v, d[r + 1, c - 1] + diag)
            if v < d[r, c]:
                d[r, c] = v
    return d


@njit
def depth_image(h, w, rows, cols, z):
    # (h, w) float32 depth of each pixel, NaN where the cloud has no point.
    out = np.full((h, w), np.float32(np.nan))
    for t in range(rows.shape[0]):
        out[rows[t], cols[t]] = z[t]
    return out


@njit
def column_means(p):
    # (3,) mean of the rows of p (N, 3), summed in order (numpy's mean(axis=0) of an (N, 3)
    # array took 2.6 ms on 209,000 points, this 0.2).
    s0 = s1 = s2 = 0.0
    for t in range(p.shape[0]):
        s0 += p[t, 0]
        s1 += p[t, 1]
        s2 += p[t, 2]
    n = max(p.shape[0], 1)
    return np.array([s0 / n, s1 / n, s2 / n])


@njit
def integral_row(k, ring, down, at, p, mean):
    # Row k ≥ 1 of the (h + 1, w + 1, 10) integral images of 1, x, y, z, xx, xy, xz, yy, yz, zz
    # of p − mean, into ring[k % len(ring)], with numpy.cumsum's order of additions (down the
    # rows, then along them): down (w + 1, 10) holds each column's running sum over the rows
    # above, and each entry is that plus its left neighbour. at (h, w): pixel → point, or −1.
    w = at.shape[1]
    row = ring[k % ring.shape[0]]
    row[0, :] = 0.0
    v = np.empty(10)
    for c in range(1, w + 1):
        t = at[k - 1, c - 1]
        if t >= 0:
            x, y, zz = p[t, 0] - mean[0], p[t, 1] - mean[1], p[t, 2] - mean[2]
            v[0], v[1], v[2], v[3] = 1.0, x, y, zz
            v[4], v[5], v[6], v[7] = x * x, x * y, x * zz, y * y
            v[8], v[9] = y * zz, zz * zz
            for j in range(10):
                down[c, j] += v[j]
        for j in range(10):
            row[c, j] = row[c - 1, j] + down[c, j]


@njit
def window_normals(
    h, w, rows, cols, order, dist, smoothing, border, which, pts, mean, origin, ring, out, cov,
    ok, status,
):  # fmt: skip
    # For each point, in the pixel order ``order`` (row-major; empty: the points' own order,
    # already row-major): window side ⌊min(distance, smoothing)⌋ px, defined where that
    # minimum is > 2 px, the pixel is ≥ border px inside the image and ``which`` holds (ok);
    # window sums in 4 look-ups of the integral images, covariance Σppᵀ/n − p̄p̄ᵀ, its
    # smallest eigenvector, turned to face ``origin`` (out, (N, 3)). status 0 where λ₀ is
    # repeated: cov[t] (N, 6) then holds the covariance's 6 entries (the caller decides with
    # eigh and turns them). The integral images are made a row at a time, as the windows
    # reach them, into ``ring`` (R, w + 1, 10), row k in ring[k % R]: a window spans
    # ≤ smoothing + 1 rows, so R ≥ smoothing + 4 keeps every row a window still needs (the
    # 25 MB of whole images written once and read back was a third of this loop's time).
    # With R > h the ring is the whole integral image at the end. Returns −1 if R is short.
    n = rows.shape[0]
    at = np.full((h, w), -1, dtype=np.int64)
    for t in range(n):
        at[rows[t], cols[t]] = t
    nring = ring.shape[0]
    down = np.zeros((w + 1, 10))
    ring[0, :, :] = 0.0
    made = 0
    vec = np.full(3, np.nan)  # smallest_eigvec's guess: none yet
    s = np.empty(10)
    for q in range(n):
        t = order[q] if order.shape[0] > 0 else q
        r, c = rows[t], cols[t]
        smooth = min(np.float64(dist[r, c]), smoothing)
        good = (
            which[t]
            and smooth > 2.0
            and r >= border
            and r < h - border
            and c >= border
            and c < w - border
        )
        ok[t] = good
        status[t] = 1
        if not good:
            out[t, 0], out[t, 1], out[t, 2] = 0.0, 0.0, 0.0
            continue
        side = int(np.floor(smooth))
        half = side // 2
        r0, c0 = r - half, c - half
        r1, c1 = r0 + side, c0 + side
        while made < r1:
            made += 1
            integral_row(made, ring, down, at, pts, mean)
        if r0 <= made - nring:
            return -1
        a0, a1 = ring[r0 % nring], ring[r1 % nring]
        for k in range(10):
            s[k] = a1[c1, k] - a0[c1, k] - a1[c0, k] + a0[c0, k]
        m = max(s[0], 1.0)
        mx, my, mz = s[1] / m, s[2] / m, s[3] / m
        c00 = s[4] / m - mx * mx
        c01 = s[5] / m - mx * my
        c02 = s[6] / m - mx * mz
        c11 = s[7] / m - my * my
        c12 = s[8] / m - my * mz
        c22 = s[9] / m - mz * mz
        if smallest_eigvec(c00, c01, c02, c11, c12, c22, vec):
            e0, e1, e2 = origin[0] - pts[t, 0], origin[1] - pts[t, 1], origin[2] - pts[t, 2]
            sign = -1.0 if vec[0] * e0 + vec[1] * e1 + vec[2] * e2 < 0 else 1.0
            out[t, 0], out[t, 1], out[t, 2] = sign * vec[0], sign * vec[1], sign * vec[2]
        else:
            cov[t, 0], cov[t, 1], cov[t, 2] = c00, c01, c02
            cov[t, 3], cov[t, 4], cov[t, 5] = c11, c12, c22
            status[t] = 0
    if nring > h:
        while made < h:
            made += 1
            integral_row(made, ring, down, at, pts, mean)
    return 0


@njit
def unit_rows(nrm, out, ok):
    # fit_rules.unit_normals in one pass: each row over its length where that is finite and
    # > 1e-12 (ok), else zeros.
    for t in range(nrm.shape[0]):
        x, y, z = nrm[t, 0], nrm[t, 1], nrm[t, 2]
        length = np.sqrt(x * x + y * y + z * z)
        good = np.isfinite(length) and length > 1e-12
        ok[t] = good
        if good:
            out[t, 0], out[t, 1], out[t, 2] = x / length, y / length, z / length
        else:
            out[t, 0], out[t, 1], out[t, 2] = 0.0, 0.0, 0.0
    return 0


# --- plane and cylinder hypotheses (plane.py, cylinder.py): one pass per hypothesis ---------


# fdlibm's __ieee754_acos (Sun Microsystems, 1993), its polynomial pS / qS: within 1 ulp of
# the C library's acos and 2.2× faster inline (14 → 6.5 ns), which the normal-weighted plane
# and cylinder scores call once a point.
_PIO2_HI, _PIO2_LO = 1.57079632679489655800e00, 6.12323399573676603587e-17
_PS0, _PS1, _PS2 = (
    1.66666666666666657415e-01,
    -3.25565818622400915405e-01,
    2.01212532134862925881e-01,
)
_PS3, _PS4, _PS5 = (
    -4.00555345006794114027e-02,
    7.91534994289814532176e-04,
    3.47933107596021167570e-05,
)
_QS1, _QS2 = -2.40339491173441421878e00, 2.02094576023350569471e00
_QS3, _QS4 = -6.88283971605453293030e-01, 7.70381505559019352791e-02


@njit
def acos01(x):
    # acos(x), rad, for x in [0, 1] (x ≥ 1 gives 0, NaN NaN): x < 0.5 as π/2 − asin(x); above as
    # 2 asin(√((1 − x)/2)), √ split (Veltkamp) into a high part whose square is exact.
    if x < 0.5:
        z = x * x
        p = z * (_PS0 + z * (_PS1 + z * (_PS2 + z * (_PS3 + z * (_PS4 + z * _PS5)))))
        q = 1.0 + z * (_QS1 + z * (_QS2 + z * (_QS3 + z * _QS4)))
        return _PIO2_HI - (x - (_PIO2_LO - x * (p / q)))
    if x >= 1.0:
        return 0.0
    z = (1.0 - x) * 0.5
    s = np.sqrt(z)
    big = 134217729.0 * s  # 2²⁷ + 1
    hi = big - (big - s)
    c = (z - hi * hi) / (s + hi)
    p = z * (_PS0 + z * (_PS1 + z * (_PS2 + z * (_PS3 + z * (_PS4 + z * _PS5)))))
    q = 1.0 + z * (_QS1 + z * (_QS2 + z * (_QS3 + z * _QS4)))
    return 2.0 * (hi + ((p / q) * s + c))


@njit
def plane_residuals(params, pts, nrm, weight, out):
    # out (M, N): n·p + d, or with weight w PCL's normal-plane score w·θ + (1 − w)·|n·p + d|,
    # θ = acos|n·m| for the point's normal m.
    for h in range(params.shape[0]):
        a, b, c, d = params[h, 0], params[h, 1], params[h, 2], params[h, 3]
        for t in range(pts.shape[0]):
            e = a * pts[t, 0] + b * pts[t, 1] + c * pts[t, 2] + d
            if weight > 0.0:
                cos = abs(a * nrm[t, 0] + b * nrm[t, 1] + c * nrm[t, 2])
                e = weight * acos01(cos) + (1.0 - weight) * abs(e)
            out[h, t] = e
    return 0


@njit
def plane_costs(params, pts, nrm, weight, t2, out):
    # out (M,): MSAC cost Σ min(e², t²) of each plane, e as plane_residuals; a point whose
    # distance term alone reaches t costs t² whatever its angle (θ ≥ 0), so no acos there.
    lim = np.sqrt(t2)
    for h in range(params.shape[0]):
        a, b, c, d = params[h, 0], params[h, 1], params[h, 2], params[h, 3]
        cost = 0.0
        for t in range(pts.shape[0]):
            e = abs(a * pts[t, 0] + b * pts[t, 1] + c * pts[t, 2] + d)
            if weight > 0.0:
                e *= 1.0 - weight
                if e < lim:
                    cos = abs(a * nrm[t, 0] + b * nrm[t, 1] + c * nrm[t, 2])
                    e += weight * acos01(cos)
            cost += min(e * e, t2)
        out[h] = cost
    return 0


@njit
def plane_moments(pts, idx):
    # Mean (3,) and scatter Σ (p − p̄)(p − p̄)ᵀ / n (3, 3) of the points idx (all if empty).
    n = idx.shape[0] if idx.shape[0] > 0 else pts.shape[0]
    c = np.zeros(3)
    for s in range(n):
        t = idx[s] if idx.shape[0] > 0 else s
        for k in range(3):
            c[k] += pts[t, k]
    c /= n
    m = np.zeros((3, 3))
    for s in range(n):
        t = idx[s] if idx.shape[0] > 0 else s
        x, y, z = pts[t, 0] - c[0], pts[t, 1] - c[1], pts[t, 2] - c[2]
        m[0, 0] += x * x
        m[0, 1] += x * y
        m[0, 2] += x * z
        m[1, 1] += y * y
        m[1, 2] += y * z
        m[2, 2] += z * z
    m[1, 0], m[2, 0], m[2, 1] = m[0, 1], m[0, 2], m[1, 2]
    return c, m / n


@njit
def cylinder_residuals(params, pts, nrm, weight, out):
    # out (M, N): distance to the surface √(|v|² − (v·u)²) − r (v = p − a), or with weight w
    # PCL's w·θ + (1 − w)·|distance|, θ between the normal and the radial v − (v·u) u.
    for h in range(params.shape[0]):
        a0, a1, a2 = params[h, 0], params[h, 1], params[h, 2]
        u0, u1, u2, r = params[h, 3], params[h, 4], params[h, 5], params[h, 6]
        for t in range(pts.shape[0]):
            v0, v1, v2 = pts[t, 0] - a0, pts[t, 1] - a1, pts[t, 2] - a2
            along = v0 * u0 + v1 * u1 + v2 * u2
            e = np.sqrt(max(v0 * v0 + v1 * v1 + v2 * v2 - along * along, 0.0)) - r
            if weight > 0.0:
                e = weight * _radial_angle(v0, v1, v2, along, u0, u1, u2, nrm, t) + (
                    1.0 - weight
                ) * abs(e)
            out[h, t] = e
    return 0


@njit
def _radial_angle(v0, v1, v2, along, u0, u1, u2, nrm, t):
    w0, w1, w2 = v0 - along * u0, v1 - along * u1, v2 - along * u2
    norm = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    cos = abs(w0 * nrm[t, 0] + w1 * nrm[t, 1] + w2 * nrm[t, 2]) / max(norm, 1e-300)
    return acos01(cos)


@njit
def cylinder_costs(params, pts, nrm, weight, t2, out):
    # out (M,): MSAC cost Σ min(e², t²), e as cylinder_residuals (no acos where the distance
    # term alone reaches t).
    lim = np.sqrt(t2)
    for h in range(params.shape[0]):
        a0, a1, a2 = params[h, 0], params[h, 1], params[h, 2]
        u0, u1, u2, r = params[h, 3], params[h, 4], params[h, 5], params[h, 6]
        cost = 0.0
        for t in range(pts.shape[0]):
            v0, v1, v2 = pts[t, 0] - a0, pts[t, 1] - a1, pts[t, 2] - a2
            along = v0 * u0 + v1 * u1 + v2 * u2
            e = abs(np.sqrt(max(v0 * v0 + v1 * v1 + v2 * v2 - along * along, 0.0)) - r)
            if weight > 0.0:
                e *= 1.0 - weight
                if e < lim:
                    e += weight * _radial_angle(v0, v1, v2, along, u0, u1, u2, nrm, t)
            cost += min(e * e, t2)
        out[h] = cost
    return 0


@njit
def cylinder_radial_residuals(params, pts, out):
    # out (N,): |w| − r with w = v − (v·u) u, v = p − a (the refinement's residual).
    a0, a1, a2 = params[0], params[1], params[2]
    u0, u1, u2, r = params[3], params[4], params[5], params[6]
    for t in range(pts.shape[0]):
        v0, v1, v2 = pts[t, 0] - a0, pts[t, 1] - a1, pts[t, 2] - a2
        along = v0 * u0 + v1 * u1 + v2 * u2
        w0, w1, w2 = v0 - along * u0, v1 - along * u1, v2 - along * u2
        out[t] = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2) - r
    return 0


@njit
def abs_median(res):
    # numpy.median(numpy.abs(res)) without its copies (the refinement's scale, each iteration).
    return np.median(np.abs(res))


@njit
def cylinder_normal_equations(params, e1, e2, pts, res, scale, tukey_c, weights, jtwj, jtwr):
    # JᵀWJ (5, 5) and JᵀW e (5,) of the refinement, J the rows of
    # cylinder._residuals_and_jacobian (−t n̂·e₁, −t n̂·e₂, −n̂·e₁, −n̂·e₂, −1); the weights
    # (Tukey's biweight at tukey_c σ if tukey_c > 0, else Huber's at 3 σ; σ = scale) are
    # written to ``weights``.
    # The sums are scalars (the 20 entries kept in registers, not in the arrays: 4× faster),
    # each added in the points' order as before.
    a0, a1, a2 = params[0], params[1], params[2]
    u0, u1, u2 = params[3], params[4], params[5]
    f0, f1, f2, f3, f4 = e1[0], e1[1], e1[2], e2[0], e2[1]
    f5 = e2[2]
    g0 = g1 = g2 = g3 = g4 = 0.0
    h00 = h01 = h02 = h03 = h04 = h11 = h12 = h13 = h14 = 0.0
    h22 = h23 = h24 = h33 = h34 = h44 = 0.0
    for t in range(pts.shape[0]):
        a = abs(res[t]) / scale
        if tukey_c > 0.0:
            q = a / tukey_c
            wt = (1.0 - q * q) ** 2 if a < tukey_c else 0.0
        else:
            wt = 1.0 if a <= 3.0 else 3.0 / max(a, 1e-300)
        weights[t] = wt
        if wt == 0.0:
            continue
        v0, v1, v2 = pts[t, 0] - a0, pts[t, 1] - a1, pts[t, 2] - a2
        along = v0 * u0 + v1 * u1 + v2 * u2
        w0, w1, w2 = v0 - along * u0, v1 - along * u1, v2 - along * u2
        inv = 1.0 / max(np.sqrt(w0 * w0 + w1 * w1 + w2 * w2), 1e-300)
        n1 = (w0 * f0 + w1 * f1 + w2 * f2) * inv
        n2 = (w0 * f3 + w1 * f4 + w2 * f5) * inv
        r0, r1, r2, r3, r4 = -along * n1, -along * n2, -n1, -n2, -1.0
        e = res[t]
        wi = wt * r0
        g0 += wi * e
        h00 += wi * r0
        h01 += wi * r1
        h02 += wi * r2
        h03 += wi * r3
        h04 += wi * r4
        wi = wt * r1
        g1 += wi * e
        h11 += wi * r1
        h12 += wi * r2
        h13 += wi * r3
        h14 += wi * r4
        wi = wt * r2
        g2 += wi * e
        h22 += wi * r2
        h23 += wi * r3
        h24 += wi * r4
        wi = wt * r3
        g3 += wi * e
        h33 += wi * r3
        h34 += wi * r4
        wi = wt * r4
        g4 += wi * e
        h44 += wi * r4
    jtwr[0], jtwr[1], jtwr[2], jtwr[3], jtwr[4] = g0, g1, g2, g3, g4
    jtwj[0, 0], jtwj[0, 1], jtwj[0, 2], jtwj[0, 3], jtwj[0, 4] = h00, h01, h02, h03, h04
    jtwj[1, 1], jtwj[1, 2], jtwj[1, 3], jtwj[1, 4] = h11, h12, h13, h14
    jtwj[2, 2], jtwj[2, 3], jtwj[2, 4] = h22, h23, h24
    jtwj[3, 3], jtwj[3, 4], jtwj[4, 4] = h33, h34, h44
    for i in range(5):
        for j in range(i):
            jtwj[i, j] = jtwj[j, i]
    return 0
