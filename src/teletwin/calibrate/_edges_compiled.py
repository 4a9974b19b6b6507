"""The compiled loops of the edge calibration (numba), imported on first use.

Kept apart from :mod:`~teletwin.calibrate.edges` so that importing it stays cheap (numba's
own import is ~0.5 s) and so that numba caches the machine code on disk (``cache=True``
caches module-level functions only). Each loop is documented where it is used:
:class:`teletwin.calibrate.edges._Projector` (the samples' pixels and ∂pixel/∂x, the same
maths as :class:`teletwin.calibrate.model.PosedPoints`) and
:func:`teletwin.calibrate.edges.search_along_normals` (the moving-edges search).
"""

from __future__ import annotations

import math

import numba
import numpy as np

njit = numba.njit(cache=True, nogil=True)


@njit
def project(local, frame, cam, poses, columns, Rc, tc, intr, dist, n, jacobian, uv, J):
    # Points local[i] (frame frame[i]'s coordinates) seen by camera cam[i]: pixels uv (M, 2)
    # and, if jacobian, ∂uv/∂x into J (M, 2, n) (left untouched where columns[f, k] < 0:
    # pose slot k of frame f is not estimated). Frame f's pose: poses[f] = x y z roll pitch
    # yaw, R = Rz(yaw) Ry(pitch) Rx(roll); the camera: T_camera_world = (Rc[c], tc[c]),
    # intr[c] = fx fy cx cy, dist[c] = k1 k2 p1 p2 k3. x_c = Rc (R p + t) + tc (Oyama eq. 6),
    # then eqs. 7-8 with OpenCV's lens distortion.
    F = poses.shape[0]
    R = np.empty((F, 3, 3))
    dR = np.empty((F, 3, 3, 3))
    for f in range(F):
        cr, sr = math.cos(poses[f, 3]), math.sin(poses[f, 3])
        cp, sp = math.cos(poses[f, 4]), math.sin(poses[f, 4])
        cy, sy = math.cos(poses[f, 5]), math.sin(poses[f, 5])
        R[f, 0, 0] = cy * cp
        R[f, 0, 1] = cy * sp * sr - sy * cr
        R[f, 0, 2] = cy * sp * cr + sy * sr
        R[f, 1, 0] = sy * cp
        R[f, 1, 1] = sy * sp * sr + cy * cr
        R[f, 1, 2] = sy * sp * cr - cy * sr
        R[f, 2, 0] = -sp
        R[f, 2, 1] = cp * sr
        R[f, 2, 2] = cp * cr
        # ∂R/∂roll
        dR[f, 0, 0, 0] = 0.0
        dR[f, 0, 0, 1] = cy * sp * cr + sy * sr
        dR[f, 0, 0, 2] = -cy * sp * sr + sy * cr
        dR[f, 0, 1, 0] = 0.0
        dR[f, 0, 1, 1] = sy * sp * cr - cy * sr
        dR[f, 0, 1, 2] = -sy * sp * sr - cy * cr
        dR[f, 0, 2, 0] = 0.0
        dR[f, 0, 2, 1] = cp * cr
        dR[f, 0, 2, 2] = -cp * sr
        # ∂R/∂pitch
        dR[f, 1, 0, 0] = -cy * sp
        dR[f, 1, 0, 1] = cy * cp * sr
        dR[f, 1, 0, 2] = cy * cp * cr
        dR[f, 1, 1, 0] = -sy * sp
        dR[f, 1, 1, 1] = sy * cp * sr
        dR[f, 1, 1, 2] = sy * cp * cr
        dR[f, 1, 2, 0] = -cp
        dR[f, 1, 2, 1] = -sp * sr
        dR[f, 1, 2, 2] = -sp * cr
        # ∂R/∂yaw
        dR[f, 2, 0, 0] = -sy * cp
        dR[f, 2, 0, 1] = -sy * sp * sr - cy * cr
        dR[f, 2, 0, 2] = -sy * sp * cr + cy * sr
        dR[f, 2, 1, 0] = cy * cp
        dR[f, 2, 1, 1] = cy * sp * sr - sy * cr
        dR[f, 2, 1, 2] = cy * sp * cr + sy * sr
        dR[f, 2, 2, 0] = 0.0
        dR[f, 2, 2, 1] = 0.0
        dR[f, 2, 2, 2] = 0.0
    q = np.empty(3)  # R p + t, world frame
    pc = np.empty(3)
    dpc = np.empty((3, 6))  # ∂x_c/∂pose
    for i in range(local.shape[0]):
        f, c = frame[i], cam[i]
        for a in range(3):
            q[a] = (
                R[f, a, 0] * local[i, 0] + R[f, a, 1] * local[i, 1] + R[f, a, 2] * local[i, 2]
                + poses[f, a]
            )  # fmt: skip
        for a in range(3):
            pc[a] = Rc[c, a, 0] * q[0] + Rc[c, a, 1] * q[1] + Rc[c, a, 2] * q[2] + tc[c, a]
        iz = 1.0 / pc[2]
        x, y = pc[0] * iz, pc[1] * iz
        k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
        r2 = x * x + y * y
        radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        fx, fy = intr[c, 0], intr[c, 1]
        uv[i, 0] = fx * xd + intr[c, 2]
        uv[i, 1] = fy * yd + intr[c, 3]
        if not jacobian:
            continue
        dradial = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r2 * r2
        d00 = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
        d01 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        d11 = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
        # ∂uv/∂x_c = diag(f) D ∂(x, y)/∂x_c
        a00, a01, a02 = fx * d00 * iz, fx * d01 * iz, -fx * (d00 * x + d01 * y) * iz
        a10, a11, a12 = fy * d01 * iz, fy * d11 * iz, -fy * (d01 * x + d11 * y) * iz
        for a in range(3):
            for k in range(3):
                dpc[a, k] = Rc[c, a, k]
            for k in range(3):
                s = 0.0
                for b in range(3):
                    db = (
                        dR[f, k, b, 0] * local[i, 0] + dR[f, k, b, 1] * local[i, 1]
                        + dR[f, k, b, 2] * local[i, 2]
                    )  # fmt: skip
                    s += Rc[c, a, b] * db
                dpc[a, 3 + k] = s
        for k in range(6):
            j = columns[f, k]
            if j < 0:
                continue
            J[i, 0, j] = a00 * dpc[0, k] + a01 * dpc[1, k] + a02 * dpc[2, k]
            J[i, 1, j] = a10 * dpc[0, k] + a11 * dpc[1, k] + a12 * dpc[2, k]


@njit
def along_normals(local, frame, cam, poses, columns, Rc, tc, intr, dist, n, normal, found,
                  inv_sigma, r, Jr, jacobian=True):  # fmt: skip
    # Point-to-line residuals r (M,) = normal · (π(x) − found) · inv_sigma and, if
    # jacobian, their Jacobian Jr (M, n) (left untouched in non-pose columns), π as in
    # project.
    m = local.shape[0]
    uv = np.empty((m, 2))
    J = np.zeros((m if jacobian else 0, 2, n))
    project(local, frame, cam, poses, columns, Rc, tc, intr, dist, n, jacobian, uv, J)
    for i in range(m):
        n0, n1 = normal[i, 0], normal[i, 1]
        r[i] = (n0 * (uv[i, 0] - found[i, 0]) + n1 * (uv[i, 1] - found[i, 1])) * inv_sigma
        if not jacobian:
            continue
        for j in range(n):
            Jr[i, j] = (n0 * J[i, 0, j] + n1 * J[i, 1, j]) * inv_sigma


@njit
def _bilinear(img, x, y):
    # Bilinear interpolation with the border repeated (cv2.BORDER_REPLICATE).
    h, w = img.shape
    x = min(max(x, 0.0), w - 1.0)
    y = min(max(y, 0.0), h - 1.0)
    x0 = min(int(x), w - 2) if w > 1 else 0
    y0 = min(int(y), h - 2) if h > 1 else 0
    fx, fy = x - x0, y - y0
    x1, y1 = min(x0 + 1, w - 1), min(y0 + 1, h - 1)
    top = img[y0, x0] * (1.0 - fx) + img[y0, x1] * fx
    bottom = img[y1, x0] * (1.0 - fx) + img[y1, x1] * fx
    return top * (1.0 - fy) + bottom * fy


@njit
def _bilinear_inside(img, x, y):
    # _bilinear where (x, y) and its right and lower neighbours are inside the image.
    x0, y0 = int(x), int(y)
    fx, fy = x - x0, y - y0
    top = img[y0, x0] * (1.0 - fx) + img[y0, x0 + 1] * fx
    bottom = img[y0 + 1, x0] * (1.0 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1.0 - fy) + bottom * fy


@njit
def search(grey, pixel, normal, group, n_groups, search_px, min_gradient, offset, ok):
    # The moving-edges search of search_along_normals (see there), one sample at a time:
    # the profile along the normal (mean of three lines 1 px apart along the edge), its
    # central difference g, each group's polarity from the sum of its samples' strongest
    # gradients, then each sample's strongest gradient of that polarity refined by a
    # parabola. Writes offset (N,) and ok (N,).
    n = pixel.shape[0]
    width = 2 * search_px + 1
    g = np.empty((n, width))
    profile = np.empty(width + 2)
    vote = np.zeros(n_groups)
    h, w = grey.shape
    reach = search_px + 2.5  # |k n ± t| ≤ search_px + 1 + 1, and a margin
    for i in range(n):
        px, py, nx, ny = pixel[i, 0], pixel[i, 1], normal[i, 0], normal[i, 1]
        inside = reach <= px <= w - 2 - reach and reach <= py <= h - 2 - reach
        for kk in range(width + 2):
            k = kk - search_px - 1.0
            s = 0.0
            for tau in (-1.0, 0.0, 1.0):
                u, v = px + k * nx - tau * ny, py + k * ny + tau * nx
                s += _bilinear_inside(grey, u, v) if inside else _bilinear(grey, u, v)
            profile[kk] = s / 3.0
        best, strongest = -1.0, 0.0
        for j in range(width):
            g[i, j] = 0.5 * (profile[j + 2] - profile[j])
            if abs(g[i, j]) > best:
                best, strongest = abs(g[i, j]), g[i, j]
        vote[group[i]] += strongest
    for i in range(n):
        polarity = 1.0 if vote[group[i]] >= 0.0 else -1.0
        b = 0
        for j in range(1, width):
            if g[i, j] * polarity > g[i, b] * polarity:
                b = j
        top = g[i, b] * polarity
        ok[i] = 0 < b < width - 1 and top >= min_gradient
        bc = min(max(b, 1), width - 2)
        s_m, s_0, s_p = g[i, bc - 1] * polarity, g[i, bc] * polarity, g[i, bc + 1] * polarity
        denom = s_m - 2.0 * s_0 + s_p
        delta = 0.5 * (s_m - s_p) / denom if denom < 0.0 else 0.0
        offset[i] = (b - search_px) + min(max(delta, -0.5), 0.5)


@njit
def match(grey, pixel, tip, sampled, origin, cam, scale, group, n_groups, search_px,
          min_gradient, found, normal, ok):  # fmt: skip
    # _match's search (edges.py): each sample's image normal from the projection of a point
    # 1 mm along its edge (``tip``), turned to the side of the normal it was sampled with;
    # its place in the level's stack of images ((pixel + ½) / scale − ½ + origin[cam]);
    # search; the edge found, full-resolution px. Writes found (M, 2), normal (M, 2), ok.
    m = pixel.shape[0]
    at = np.empty((m, 2))
    for i in range(m):
        t0, t1 = tip[i, 0] - pixel[i, 0], tip[i, 1] - pixel[i, 1]
        norm = max(math.sqrt(t0 * t0 + t1 * t1), 1e-12)
        n0, n1 = -t1 / norm, t0 / norm
        if n0 * sampled[i, 0] + n1 * sampled[i, 1] < 0.0:
            n0, n1 = -n0, -n1
        normal[i, 0], normal[i, 1] = n0, n1
        at[i, 0] = (pixel[i, 0] + 0.5) / scale - 0.5 + origin[cam[i], 0]
        at[i, 1] = (pixel[i, 1] + 0.5) / scale - 0.5 + origin[cam[i], 1]
    offset = np.empty(m)
    search(grey, at, normal, group, n_groups, search_px, min_gradient, offset, ok)
    for i in range(m):
        found[i, 0] = pixel[i, 0] + offset[i] * scale * normal[i, 0]
        found[i, 1] = pixel[i, 1] + offset[i] * scale * normal[i, 1]


# Why a compiled Marquardt loop (here and in _lm_compiled) stopped; calibrate.lm's
# COMPILED_STOPS words them as levenberg_marquardt does.
ITERATION_LIMIT, STEP_BELOW_XTOL, COST_BELOW_FTOL, AT_MINIMUM, NO_STEP, NOT_FINITE = range(6)


@njit
def stop_without_step(A, diag, g, cost):
    # No damping lowered the cost: a minimum when even the undamped Gauss–Newton step
    # predicts no decrease (levenberg_marquardt's test).
    try:
        gn = np.linalg.solve(A + 1e-12 * np.diag(diag), -g)
        predicted = float(-(g @ gn))
    except Exception:
        predicted = np.inf
    return AT_MINIMUM if predicted <= 1e-8 * max(cost, 1.0) else NO_STEP


@njit
def _limb_terms(limb, cam, n_pose, z, inv_sigma, r, J, jacobian):
    # The limb offsets z[n_pose + c] (px along the normal, one per camera; none when z has
    # n_pose entries): r_i += limb_i z[n_pose + cam_i] / σ, J[i, n_pose + cam_i] = limb_i / σ.
    if z.shape[0] == n_pose:
        return
    for i in range(r.shape[0]):
        if limb[i] != 0.0:
            r[i] += limb[i] * z[n_pose + cam[i]] * inv_sigma
            if jacobian:
                J[i, n_pose + cam[i]] = limb[i] * inv_sigma


@njit
def _prior_residuals(local, frame, cam, nominal, columns, Rc, tc, intr, dist, normal, found,
                     inv_sigma, limb, n_pose, sw, x_prior, prior, z, jacobian, r,
                     J):  # fmt: skip
    # r = [sw · along-normal residuals at z ; (z − x_prior) / prior] and, if jacobian, its
    # Jacobian J = [sw · ∂/∂z ; diag(1 / prior)] (the edge term of a pass with the design
    # data's prior, edges.py).
    m, n = local.shape[0], z.shape[0]
    poses = nominal.copy()
    for f in range(poses.shape[0]):
        for k in range(6):
            if columns[f, k] >= 0:
                poses[f, k] = z[columns[f, k]]
    re = np.empty(m)
    Je = np.zeros((m if jacobian else 0, n))
    along_normals(local, frame, cam, poses, columns, Rc, tc, intr, dist, n_pose, normal, found,
                  inv_sigma, re, Je, jacobian)  # fmt: skip
    _limb_terms(limb, cam, n_pose, z, inv_sigma, re, Je, jacobian)
    for i in range(m):
        r[i] = re[i] * sw[i]
    for j in range(n):
        r[m + j] = (z[j] - x_prior[j]) / prior[j]
    if jacobian:
        J[:, :] = 0.0
        for i in range(m):
            for j in range(n):
                J[i, j] = Je[i, j] * sw[i]
        for j in range(n):
            J[m + j, j] = 1.0 / prior[j]


@njit
def marquardt(local, frame, cam, nominal, columns, Rc, tc, intr, dist, normal, found,
              inv_sigma, limb, n_pose, sw, x_prior, prior, x_start, h, max_step,
              max_iterations, xtol, ftol):  # fmt: skip
    # calibrate.lm.levenberg_marquardt (linear loss, the Jacobian given, the step bounded
    # by max_step), step for step, on _prior_residuals: returns (x, cost, residuals,
    # iterations, evaluations, why it stopped).
    m, n = local.shape[0] + x_start.shape[0], x_start.shape[0]
    x = x_start.copy()
    r = np.empty(m)
    J = np.empty((m, n))
    r_new = np.empty(m)
    args = (local, frame, cam, nominal, columns, Rc, tc, intr, dist, normal, found, inv_sigma,
            limb, n_pose, sw, x_prior, prior)  # fmt: skip
    _prior_residuals(*args, x, False, r, J)
    evals = 1
    if not np.all(np.isfinite(r)):
        return x, np.inf, r, 0, evals, NOT_FINITE
    cost = float(np.sum(r * r))
    lam, nu = 1e-3, 2.0
    typical = np.maximum(h / 1e-7, np.abs(x))
    status = ITERATION_LIMIT
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 — `it` is returned
        _prior_residuals(*args, x, True, r_new, J)  # r_new: the same r, unused
        evals += 1
        A = J.T @ J
        g = J.T @ r
        diag = np.maximum(np.diag(A).copy(), 1e-12)
        improved = False
        while lam < 1e16:
            damped = A.copy()
            for j in range(n):
                damped[j, j] += lam * diag[j]
            try:
                dx = np.linalg.solve(damped, -g)
            except Exception:  # numba's LinAlgError: a singular system
                lam *= nu
                nu *= 2.0
                continue
            dx = dx / max(1.0, float(np.max(np.abs(dx) / max_step)))
            x_new = x + dx
            _prior_residuals(*args, x_new, False, r_new, J)
            evals += 1
            if np.all(np.isfinite(r_new)):
                cost_new = float(np.sum(r_new * r_new))
                if cost_new < cost:
                    rel = (cost - cost_new) / max(cost, 1e-300)
                    x = x_new
                    r[:] = r_new
                    cost = cost_new
                    lam = max(lam / 3.0, 1e-12)
                    nu = 2.0
                    improved = True
                    if np.all(np.abs(dx) < xtol * typical):
                        status = STEP_BELOW_XTOL
                    elif rel < ftol:
                        status = COST_BELOW_FTOL
                    break
            lam *= nu
            nu *= 2.0
        if not improved:
            status = stop_without_step(A, diag, g, cost)
            break
        if status != ITERATION_LIMIT:
            break
    return x, cost, r, it, evals, status


@njit
def edge_pass(grey, origin, scale, group, n_groups, search_px, min_gradient, local, tip,
              sampled, frame, cam, nominal, columns, Rc, tc, intr, dist, limb, n_pose, pixel,
              sigma_px, floor, tukey_c, mad_to_sigma, x, x_prior, prior, h, max_iterations,
              xtol, ftol):  # fmt: skip
    # One match-and-solve pass of calibrate_edges (edges.py) at x, the samples' pixels
    # there given: match (the search along the normals), the point-to-line residuals of
    # the samples that found an edge and their Jacobian, Tukey weights with the MAD scale
    # (≥ floor), then marquardt on them. Returns (rows that found an edge, their found
    # pixels, normals, residuals and Jacobian at x, weights, the robust scale, and
    # marquardt's x, cost, residuals, iterations, evaluations, stop).
    m, n = local.shape[0], x.shape[0]
    poses = nominal.copy()
    for f in range(poses.shape[0]):
        for k in range(6):
            if columns[f, k] >= 0:
                poses[f, k] = x[columns[f, k]]
    tip_px = np.empty((m, 2))
    project(tip, frame, cam, poses, columns, Rc, tc, intr, dist, n, False, tip_px,
            np.zeros((0, 2, n)))  # fmt: skip
    found, normal, ok = np.empty((m, 2)), np.empty((m, 2)), np.empty(m, dtype=np.bool_)
    match(grey, pixel, tip_px, sampled, origin, cam, scale, group, n_groups, search_px,
          min_gradient, found, normal, ok)  # fmt: skip
    rows = np.flatnonzero(ok)
    k = rows.size
    loc, fr, ca, li = local[rows], frame[rows], cam[rows], limb[rows]
    fo, no = found[rows], normal[rows]
    inv_sigma = 1.0 / sigma_px
    r_now, J_now = np.empty(k), np.zeros((k, n))
    along_normals(loc, fr, ca, poses, columns, Rc, tc, intr, dist, n_pose, no, fo, inv_sigma,
                  r_now, J_now)  # fmt: skip
    _limb_terms(li, ca, n_pose, x, inv_sigma, r_now, J_now, True)
    robust = floor
    if k > 0:
        robust = max(floor, mad_to_sigma * np.median(np.abs(r_now)))
    w = np.zeros(k)
    for i in range(k):
        u = r_now[i] / (tukey_c * robust)
        if abs(u) < 1.0:
            w[i] = (1.0 - u * u) ** 2
    z, cost, r, it, evals, status = marquardt(
        loc, fr, ca, nominal, columns, Rc, tc, intr, dist, no, fo, inv_sigma, li, n_pose,
        np.sqrt(w), x_prior, prior, x, h, prior, max_iterations, xtol, ftol,
    )  # fmt: skip
    return rows, fo, no, r_now, J_now, w, robust, z, cost, r, it, evals, status
