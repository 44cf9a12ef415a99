"""numba kernels of the forward-only CPU rasterizer (see :mod:`splatr_pipeline.splat.rasterize_cpu`).

Imported only by ``rasterize_cpu`` (numba is optional). Each kernel mirrors one step of the torch
path in :mod:`splatr_pipeline.splat.rasterize`: ``project`` is ``project_gaussians`` for one
camera, ``bin_tiles`` lists the visible Gaussians per 16 px tile in depth order, ``composite``
runs gsplat's per-pixel front-to-back loop over each tile's list. Compiled on first use and cached
on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from splatr_pipeline.splat.rasterize import (
    ALPHA_MAX,
    ALPHA_THRESHOLD,
    RADIUS_SIGMAS,
    TRANSMITTANCE_MIN,
)

_F32_HALF = np.float32(0.5)
_F32_ALPHA_MAX = np.float32(ALPHA_MAX)
_F32_ALPHA_THR = np.float32(ALPHA_THRESHOLD)


@njit(parallel=True, cache=True, fastmath=False)
def project(
    means_cam, quats, scales, opac, R, fx, fy, cx, cy, width, height,
    near_plane, far_plane, eps2d, radius_clip, means2d, conics, depths, radii,
):  # fmt: skip
    """EWA projection of N Gaussians into one pinhole camera.

    means_cam [N,3] float32: the centres in the camera frame (world-to-camera applied by the
    caller, as the torch path's einsum, so that both round alike); scales [N,3], quats [N,4]
    wxyz, opac [N]; R [3,3] world-to-camera rotation; fx, fy, cx, cy float32. The pixel
    position and the Jacobian are computed in float32 in the torch path's order (a last-bit
    difference there moves pixels across the 1/255 alpha cut-off), the covariance in float64.
    Fills means2d [N,2] px, conics [N,3], depths [N] (camera z, m) and radii [N,2] int32
    (0 = culled); conics and radii must come zeroed (only visible Gaussians are written).
    """
    n = means_cam.shape[0]
    f32 = np.float32
    tan_fovx = f32(0.5 * width) / fx
    tan_fovy = f32(0.5 * height) / fy
    lim_x_pos = (f32(width) - cx) / fx + f32(0.3) * tan_fovx
    lim_x_neg = cx / fx + f32(0.3) * tan_fovx
    lim_y_pos = (f32(height) - cy) / fy + f32(0.3) * tan_fovy
    lim_y_neg = cy / fy + f32(0.3) * tan_fovy
    log_thr = math.log(ALPHA_THRESHOLD)
    jx2 = 1.0 + max(float(lim_x_pos) ** 2, float(lim_x_neg) ** 2)
    jy2 = 1.0 + max(float(lim_y_pos) ** 2, float(lim_y_neg) ** 2)
    for i in prange(n):
        x, y, z = means_cam[i, 0], means_cam[i, 1], means_cam[i, 2]
        depths[i] = z
        if not (z >= near_plane and z <= far_plane):
            means2d[i, 0] = fx * x + cx  # torch divides by 1 for out-of-range z
            means2d[i, 1] = fy * y + cy
            continue
        rz = f32(1.0) / z
        u = fx * x * rz + cx
        v = fy * y * rz + cy
        means2d[i, 0] = u
        means2d[i, 1] = v
        o = float(opac[i])
        if o < ALPHA_THRESHOLD:
            continue
        frz = float(rz)
        # cheap bound on the box before the covariance: the 2D σ along x is at most
        # |J row 0|·max scale (J's x/z is clamped to ±lim_x), likewise y; 1 % + 1 px of slack
        smax = max(float(scales[i, 0]), float(scales[i, 1]), float(scales[i, 2]))
        bx = RADIUS_SIGMAS * math.sqrt((fx * frz * smax) ** 2 * jx2 + eps2d) * 1.01 + 1.0
        by = RADIUS_SIGMAS * math.sqrt((fy * frz * smax) ** 2 * jy2 + eps2d) * 1.01 + 1.0
        if u + bx <= 0 or u - bx >= width or v + by <= 0 or v - by >= height:
            continue
        # rotation from the normalised quaternion (wxyz), M = R_q · diag(s), Σ = M Mᵀ
        qw, qx = float(quats[i, 0]), float(quats[i, 1])
        qy, qz = float(quats[i, 2]), float(quats[i, 3])
        qn = max(math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz), 1e-12)
        qw, qx, qy, qz = qw / qn, qx / qn, qy / qn, qz / qn
        r00 = 1 - 2 * (qy * qy + qz * qz)
        r01 = 2 * (qx * qy - qw * qz)
        r02 = 2 * (qx * qz + qw * qy)
        r10 = 2 * (qx * qy + qw * qz)
        r11 = 1 - 2 * (qx * qx + qz * qz)
        r12 = 2 * (qy * qz - qw * qx)
        r20 = 2 * (qx * qz - qw * qy)
        r21 = 2 * (qy * qz + qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        sx, sy, sz = float(scales[i, 0]), float(scales[i, 1]), float(scales[i, 2])
        # W = R_cw · M (camera-frame M); Σ_c = W Wᵀ
        m00, m01, m02 = r00 * sx, r01 * sy, r02 * sz
        m10, m11, m12 = r10 * sx, r11 * sy, r12 * sz
        m20, m21, m22 = r20 * sx, r21 * sy, r22 * sz
        w00 = R[0, 0] * m00 + R[0, 1] * m10 + R[0, 2] * m20
        w01 = R[0, 0] * m01 + R[0, 1] * m11 + R[0, 2] * m21
        w02 = R[0, 0] * m02 + R[0, 1] * m12 + R[0, 2] * m22
        w10 = R[1, 0] * m00 + R[1, 1] * m10 + R[1, 2] * m20
        w11 = R[1, 0] * m01 + R[1, 1] * m11 + R[1, 2] * m21
        w12 = R[1, 0] * m02 + R[1, 1] * m12 + R[1, 2] * m22
        w20 = R[2, 0] * m00 + R[2, 1] * m10 + R[2, 2] * m20
        w21 = R[2, 0] * m01 + R[2, 1] * m11 + R[2, 2] * m21
        w22 = R[2, 0] * m02 + R[2, 1] * m12 + R[2, 2] * m22
        tx = z * min(lim_x_pos, max(-lim_x_neg, x * rz))
        ty = z * min(lim_y_pos, max(-lim_y_neg, y * rz))
        j00, j02 = float(fx * rz), float(-fx * tx * rz * rz)
        j11, j12 = float(fy * rz), float(-fy * ty * rz * rz)
        # rows of J W (2x3): the 2D covariance is (J W)(J W)ᵀ
        a0, a1, a2 = j00 * w00 + j02 * w20, j00 * w01 + j02 * w21, j00 * w02 + j02 * w22
        b0, b1, b2 = j11 * w10 + j12 * w20, j11 * w11 + j12 * w21, j11 * w12 + j12 * w22
        ca = a0 * a0 + a1 * a1 + a2 * a2 + eps2d
        cb = a0 * b0 + a1 * b1 + a2 * b2
        cc = b0 * b0 + b1 * b1 + b2 * b2 + eps2d
        det = ca * cc - cb * cb
        if not det > 0:
            continue
        conics[i, 0] = cc / det
        conics[i, 1] = -cb / det
        conics[i, 2] = ca / det
        extend = min(RADIUS_SIGMAS, math.sqrt(2.0 * (math.log(o) - log_thr)))
        rx = math.ceil(extend * math.sqrt(max(ca, 0.0)))
        ry = math.ceil(extend * math.sqrt(max(cc, 0.0)))
        if rx <= radius_clip and ry <= radius_clip:
            continue
        frx, fry = f32(rx), f32(ry)  # the torch path tests these in float32
        if u + frx <= 0 or u - frx >= width or v + fry <= 0 or v - fry >= height:
            continue
        radii[i, 0] = rx
        radii[i, 1] = ry


@njit(cache=True, fastmath=False)
def _radix_argsort_f32(keys):
    """Stable argsort of float32 ``keys`` (two 16-bit LSD radix passes over order-preserving
    integer images of the floats; equal keys keep their order, as a stable sort)."""
    n = keys.shape[0]
    bits = np.ascontiguousarray(keys).view(np.uint32)
    k = np.empty(n, np.uint32)
    for i in range(n):
        b = bits[i]
        k[i] = (
            (b ^ np.uint32(0xFFFFFFFF))
            if b >= np.uint32(0x80000000)
            else (b | np.uint32(0x80000000))
        )
    idx = np.arange(n)
    tmp = np.empty(n, np.int64)
    for shift in (0, 16):
        hist = np.zeros(65537, np.int64)
        for i in range(n):
            hist[((k[i] >> shift) & 0xFFFF) + 1] += 1
        for d in range(1, 65537):
            hist[d] += hist[d - 1]
        for i in range(n):
            j = idx[i]
            d = (k[j] >> shift) & 0xFFFF
            tmp[hist[d]] = j
            hist[d] += 1
        idx, tmp = tmp, idx
    return idx


@njit(cache=True, fastmath=False)
def bin_tiles(means2d, conics, radii, depths, opac, colors, width, height, tile_size):
    """Visible Gaussians packed front to back, and their tile lists.

    A Gaussian covers the pixels whose centres lie in its box (the torch ``pixels`` rule); ties
    in depth keep index order (a stable sort, as the torch path). Returns, for the nv Gaussians
    with a non-empty box, in depth order: ``gauss`` [nv,8] float32 (u, v px; conic a, b, c;
    opacity; depth m; the sigma above which alpha < 1/255), ``box`` [nv,4] int32 (x0, x1, y0, y1 inclusive), ``cols`` [nv,Dc],
    ``order`` [nv] (their Gaussian ids); then tile ``offsets`` [n_tiles+1] and ``ids`` [M]
    (rows of ``gauss``, increasing within each tile: one run per tile, front to back).
    """
    n = means2d.shape[0]
    tw = (width + tile_size - 1) // tile_size
    th = (height + tile_size - 1) // tile_size
    vis = np.empty(n, np.int64)
    nv = 0
    for i in range(n):
        if radii[i, 0] <= 0 or radii[i, 1] <= 0:
            continue
        u, v = means2d[i, 0], means2d[i, 1]
        rx, ry = np.float32(radii[i, 0]), np.float32(radii[i, 1])
        if math.floor(u + rx - _F32_HALF) < max(math.ceil(u - rx - _F32_HALF), 0):
            continue
        if math.floor(v + ry - _F32_HALF) < max(math.ceil(v - ry - _F32_HALF), 0):
            continue
        vis[nv] = i
        nv += 1
    vis = vis[:nv]
    perm = _radix_argsort_f32(depths[vis])
    order = vis[perm]
    rank = np.empty(nv, np.int64)
    rank[perm] = np.arange(nv)
    dc = colors.shape[1]
    gauss = np.empty((nv, 8), np.float32)
    box = np.empty((nv, 4), np.int32)
    cols = np.empty((nv, dc), np.float32)
    # read in index order (sequential), write to depth-order rows: far fewer cache misses
    for j in range(nv):
        i = vis[j]
        k = rank[j]
        u, v = means2d[i, 0], means2d[i, 1]
        rx, ry = np.float32(radii[i, 0]), np.float32(radii[i, 1])
        box[k, 0] = min(max(math.ceil(u - rx - _F32_HALF), 0), width)
        box[k, 1] = min(max(math.floor(u + rx - _F32_HALF), -1), width - 1)
        box[k, 2] = min(max(math.ceil(v - ry - _F32_HALF), 0), height)
        box[k, 3] = min(max(math.floor(v + ry - _F32_HALF), -1), height - 1)
        gauss[k, 0], gauss[k, 1] = u, v
        gauss[k, 2], gauss[k, 3], gauss[k, 4] = conics[i, 0], conics[i, 1], conics[i, 2]
        gauss[k, 5], gauss[k, 6] = opac[i], depths[i]
        # alpha = o·exp(-sigma) < 1/255 for sigma above this (with slack)
        gauss[k, 7] = math.log(max(float(opac[i]), ALPHA_THRESHOLD) / ALPHA_THRESHOLD) + 1e-3
        for d in range(dc):
            cols[k, d] = colors[i, d]
    trange = np.empty((nv, 4), np.int32)  # tiles tx0, tx1, ty0, ty1 (inclusive)
    counts = np.zeros(tw * th + 1, np.int64)
    for k in range(nv):
        tx0, tx1 = box[k, 0] // tile_size, box[k, 1] // tile_size
        ty0, ty1 = box[k, 2] // tile_size, box[k, 3] // tile_size
        trange[k, 0], trange[k, 1], trange[k, 2], trange[k, 3] = tx0, tx1, ty0, ty1
        for ty in range(ty0, ty1 + 1):
            for tx in range(tx0, tx1 + 1):
                counts[ty * tw + tx + 1] += 1
    offsets = np.cumsum(counts)
    fill = offsets[:-1].copy()
    ids = np.empty(offsets[-1], np.int32)
    for k in range(nv):
        for ty in range(trange[k, 2], trange[k, 3] + 1):
            for tx in range(trange[k, 0], trange[k, 1] + 1):
                key = ty * tw + tx
                ids[fill[key]] = k
                fill[key] += 1
    return gauss, box, cols, order, offsets, ids


@njit(parallel=True, cache=True, fastmath=False)
def composite(
    gauss, box, cols, offsets, ids, tile_order, width, height, tile_size,
    with_color, with_depth, background, normalize_depth,
):  # fmt: skip
    """Front-to-back compositing per tile (gsplat's per-pixel rules; transmittance in float64).

    Inputs as :func:`bin_tiles` returns them. The output channels are the colours
    (``with_color``) then the depth (``with_depth``): out [H,W,D] with the background [D]
    composited under it (depth channel background 0) and, with ``normalize_depth``, the depth
    divided by alpha (expected depth); alpha [H,W]. Work is skipped only where it cannot change
    a pixel: finished pixels (a bit per pixel per row), and the exp where sigma already puts
    alpha under 1/255. ``tile_size`` ≤ 32.
    """
    tw = (width + tile_size - 1) // tile_size
    dc = cols.shape[1] if with_color else 0
    nd = dc + (1 if with_depth else 0)
    out = np.zeros((height, width, nd), np.float32)
    alpha_out = np.zeros((height, width), np.float32)
    P = tile_size * tile_size
    for k in prange(tile_order.shape[0]):
        tile = tile_order[k]
        ty0 = (tile // tw) * tile_size
        tx0 = (tile % tw) * tile_size
        T = np.ones(P, np.float64)
        acc = np.zeros((P, nd), np.float64)
        row_w = min(tx0 + tile_size, width) - tx0
        n_pix = (min(ty0 + tile_size, height) - ty0) * row_w
        row_done = np.zeros(tile_size, np.int64)  # bit x set: pixel (x, row) is finished
        n_done = 0
        for j in range(offsets[tile], offsets[tile + 1]):
            g = ids[j]
            x0 = max(box[g, 0], tx0)
            x1 = min(box[g, 1], tx0 + tile_size - 1)
            y0 = max(box[g, 2], ty0)
            y1 = min(box[g, 3], ty0 + tile_size - 1)
            u, v = gauss[g, 0], gauss[g, 1]
            ca, cb, cc = gauss[g, 2], gauss[g, 3], gauss[g, 4]
            o = gauss[g, 5]
            dg = gauss[g, 6]
            s_max = gauss[g, 7]  # the exp is skipped above this sigma
            c0 = cols[g, 0] if dc == 3 else np.float32(0)
            c1 = cols[g, 1] if dc == 3 else np.float32(0)
            c2 = cols[g, 2] if dc == 3 else np.float32(0)
            span = ((np.int64(1) << (x1 - x0 + 1)) - 1) << (x0 - tx0)
            for py in range(y0, y1 + 1):
                r = py - ty0
                bits = row_done[r]
                if (bits & span) == span:
                    continue
                dy = v - (np.float32(py) + _F32_HALF)
                row = r * tile_size - tx0
                for px in range(x0, x1 + 1):
                    if (bits >> (px - tx0)) & 1:
                        continue
                    p = row + px
                    dx = u - (np.float32(px) + _F32_HALF)
                    sigma = _F32_HALF * (ca * dx * dx + cc * dy * dy) + cb * dx * dy
                    if sigma < 0 or sigma > s_max:
                        continue
                    a = min(o * np.exp(-sigma), _F32_ALPHA_MAX)
                    if a < _F32_ALPHA_THR:
                        continue
                    next_T = T[p] * (1.0 - a)
                    if next_T <= TRANSMITTANCE_MIN:
                        bits |= np.int64(1) << (px - tx0)
                        n_done += 1
                        continue
                    w = a * T[p]
                    if dc == 3:
                        acc[p, 0] += w * c0
                        acc[p, 1] += w * c1
                        acc[p, 2] += w * c2
                    else:
                        for d in range(dc):
                            acc[p, d] += w * cols[g, d]
                    if with_depth:
                        acc[p, dc] += w * dg
                    T[p] = next_T
                row_done[r] = bits
            if n_done == n_pix:
                break
        for py in range(ty0, min(ty0 + tile_size, height)):
            for px in range(tx0, min(tx0 + tile_size, width)):
                p = (py - ty0) * tile_size + (px - tx0)
                al = 1.0 - T[p]
                alpha_out[py, px] = al
                for d in range(dc):
                    out[py, px, d] = acc[p, d] + (1.0 - al) * background[d]
                if with_depth:
                    dep = acc[p, dc]
                    if normalize_depth:
                        dep = dep / max(al, 1e-10)
                    out[py, px, dc] = dep
    return out, alpha_out
