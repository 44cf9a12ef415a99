"""Differentiable Gaussian rasterization with one entry point and pluggable backends.

``rasterization()`` is shaped like gsplat's (``means, quats (wxyz), scales, opacities, colors,
viewmats (world-to-camera), Ks, width, height, ...``) and returns ``(render_colors [C,H,W,D(+1)],
render_alphas [C,H,W,1], meta)``. Backends:

- ``"torch"``: our own pure-PyTorch implementation (CPU and CUDA): EWA projection with gsplat's
  low-pass filter (``eps2d`` = 0.3 added to the 2D covariance) and opacity-aware 3σ boxes, 16 px
  tiles, front-to-back compositing per tile with alpha clamped to 0.999, alphas under 1/255
  skipped and a pixel finished once its transmittance would fall to 1e-4 (gsplat's rules).
  "ED" depth is sum(w·z) / sum(w), z the camera-frame depth of the Gaussian centre.
- ``"gsplat"``: gsplat's CUDA rasterizer (imported lazily; JIT-compiles on first use).
- ``"numba"``: a forward-only CPU twin of the torch backend compiled with numba
  (:mod:`splatr_pipeline.splat.rasterize_cpu`); no gradients, for inference renders. Pick it with
  :func:`resolve_render_backend`.

``rasterize_dense_reference()`` is a brute-force, per-Gaussian sequential compositor over every
pixel (no tiles, no cumprod) used by tests to check the tiled compositor.

Camera conventions: OpenCV axes (x right, y down, z forward), pixel centres at (j + 0.5, i + 0.5),
``viewmats`` are world-to-camera 4x4 (the inverse of ``T_world_cam``).
"""

from __future__ import annotations

import importlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from splatr_data.errors import ConfigError, DeviceError

if TYPE_CHECKING:
    from torch import Tensor

log = logging.getLogger(__name__)

ALPHA_THRESHOLD = 1.0 / 255.0  # gsplat: alphas below this are skipped
ALPHA_MAX = 0.999  # gsplat: alpha clamp
TRANSMITTANCE_MIN = 1e-4  # gsplat: a pixel is done once T would fall to this (exclusive)
RADIUS_SIGMAS = 3.33  # gsplat: box half-size in standard deviations (before opacity-aware cut)
RENDER_MODES = ("RGB", "D", "ED", "RGB+D", "RGB+ED")

# ---------------------------------------------------------------------------------------------
# Projection
# ---------------------------------------------------------------------------------------------


@dataclass
class Projected:
    """Per-camera projected Gaussians. Shapes: C cameras, N Gaussians."""

    means2d: Tensor  # [C, N, 2] pixels
    conics: Tensor  # [C, N, 3] inverse 2D covariance (a, b, c) of [[a, b], [b, c]]
    depths: Tensor  # [C, N] camera-frame z of the centre, metres
    radii: Tensor  # [C, N, 2] int32 box half-size in pixels; 0 = culled
    opacities: Tensor  # [C, N]


def quat_to_rotmat(quats: Tensor) -> Tensor:
    """Unit rotation matrices [..., 3, 3] from quaternions [..., 4] in wxyz order (normalised)."""
    import torch

    q = quats / quats.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def project_gaussians(
    means: Tensor,
    quats: Tensor,
    scales: Tensor,
    opacities: Tensor,
    viewmats: Tensor,
    Ks: Tensor,
    width: int,
    height: int,
    near_plane: float = 0.01,
    far_plane: float = 1e10,
    eps2d: float = 0.3,
    radius_clip: float = 0.0,
) -> Projected:
    """EWA-project 3D Gaussians into C pinhole cameras, the way gsplat's fused projection does."""
    import torch

    R_cw = viewmats[:, :3, :3]  # [C, 3, 3]
    t_cw = viewmats[:, :3, 3]  # [C, 3]
    mean_c = torch.einsum("cij,nj->cni", R_cw, means) + t_cw[:, None, :]  # [C, N, 3]

    rot = quat_to_rotmat(quats)  # [N, 3, 3]
    M = rot * scales[:, None, :]
    covar = M @ M.transpose(-1, -2)  # [N, 3, 3]
    covar_c = torch.einsum("cij,njk,clk->cnil", R_cw, covar, R_cw)  # [C, N, 3, 3]

    x, y, z = mean_c.unbind(-1)
    fx, fy = Ks[:, 0, 0, None], Ks[:, 1, 1, None]
    cx, cy = Ks[:, 0, 2, None], Ks[:, 1, 2, None]
    tan_fovx, tan_fovy = 0.5 * width / fx, 0.5 * height / fy
    lim_x_pos = (width - cx) / fx + 0.3 * tan_fovx
    lim_x_neg = cx / fx + 0.3 * tan_fovx
    lim_y_pos = (height - cy) / fy + 0.3 * tan_fovy
    lim_y_neg = cy / fy + 0.3 * tan_fovy
    in_range = (z >= near_plane) & (z <= far_plane)
    z_safe = torch.where(in_range, z, torch.ones_like(z))
    rz = 1.0 / z_safe
    tx = z_safe * torch.minimum(lim_x_pos, torch.maximum(-lim_x_neg, x * rz))
    ty = z_safe * torch.minimum(lim_y_pos, torch.maximum(-lim_y_neg, y * rz))
    zero = torch.zeros_like(z)
    J = torch.stack(
        [fx * rz, zero, -fx * tx * rz * rz, zero, fy * rz, -fy * ty * rz * rz], dim=-1
    ).reshape(*z.shape, 2, 3)
    cov2d = J @ covar_c @ J.transpose(-1, -2)  # [C, N, 2, 2]
    means2d = torch.stack([fx * x * rz + cx, fy * y * rz + cy], dim=-1)

    a = cov2d[..., 0, 0] + eps2d
    b = 0.5 * (cov2d[..., 0, 1] + cov2d[..., 1, 0])
    c = cov2d[..., 1, 1] + eps2d
    det = a * c - b * b
    ok = in_range & (det > 0)
    det_safe = torch.where(ok, det, torch.ones_like(det))
    conics = torch.stack([c / det_safe, -b / det_safe, a / det_safe], dim=-1)

    opac = opacities.expand_as(z) if opacities.dim() == 1 else opacities
    with torch.no_grad():
        extend = torch.full_like(z, RADIUS_SIGMAS)
        opac_d = opac.detach()
        ok = ok & (opac_d >= ALPHA_THRESHOLD)
        extend = torch.minimum(
            extend, torch.sqrt(2.0 * torch.log(opac_d.clamp_min(ALPHA_THRESHOLD) / ALPHA_THRESHOLD))
        )
        rx = torch.ceil(extend * torch.sqrt(a.detach().clamp_min(0)))
        ry = torch.ceil(extend * torch.sqrt(c.detach().clamp_min(0)))
        ok = ok & ~((rx <= radius_clip) & (ry <= radius_clip))
        m2 = means2d.detach()
        ok = ok & ~(
            (m2[..., 0] + rx <= 0)
            | (m2[..., 0] - rx >= width)
            | (m2[..., 1] + ry <= 0)
            | (m2[..., 1] - ry >= height)
        )
        radii = torch.stack([rx, ry], dim=-1) * ok[..., None]
        radii = radii.to(torch.int32)
    return Projected(means2d=means2d, conics=conics, depths=z, radii=radii, opacities=opac)


# ---------------------------------------------------------------------------------------------
# Tiled compositor
# ---------------------------------------------------------------------------------------------


@dataclass
class TileIntersections:
    """Gaussian-tile pairs sorted by (camera, tile, depth); ``offsets`` index the first pair."""

    flat_ids: Tensor  # [M] index into C*N flattened arrays
    tile_keys: Tensor  # [M] camera * n_tiles + tile
    offsets: Tensor  # [C * n_tiles] start of each tile's run
    counts: Tensor  # [C * n_tiles]
    tile_w: int
    tile_h: int


def intersect_tiles(proj: Projected, width: int, height: int, tile_size: int) -> TileIntersections:
    """Which tiles each visible Gaussian's box touches, sorted front to back per tile."""
    import torch

    C, N = proj.depths.shape
    tile_w = math.ceil(width / tile_size)
    tile_h = math.ceil(height / tile_size)
    dev = proj.depths.device
    with torch.no_grad():
        radii = proj.radii.reshape(-1, 2).float()
        vis = (radii > 0).all(-1)
        flat_vis = vis.nonzero().squeeze(-1)
        m2 = proj.means2d.detach().reshape(-1, 2)[flat_vis]
        r = radii[flat_vis]
        tx0 = torch.floor((m2[:, 0] - r[:, 0]) / tile_size).clamp(0, tile_w).long()
        ty0 = torch.floor((m2[:, 1] - r[:, 1]) / tile_size).clamp(0, tile_h).long()
        tx1 = torch.ceil((m2[:, 0] + r[:, 0]) / tile_size).clamp(0, tile_w).long()
        ty1 = torch.ceil((m2[:, 1] + r[:, 1]) / tile_size).clamp(0, tile_h).long()
        nx, ny = tx1 - tx0, ty1 - ty0
        n_per = nx * ny
        rep = torch.repeat_interleave(torch.arange(len(flat_vis), device=dev), n_per)
        start = torch.cumsum(n_per, 0) - n_per
        local = torch.arange(len(rep), device=dev) - start[rep]
        nx_r = nx[rep].clamp_min(1)
        tile_x = tx0[rep] + local % nx_r
        tile_y = ty0[rep] + local // nx_r
        flat_ids = flat_vis[rep]
        cam = flat_ids // N
        n_tiles = tile_w * tile_h
        tile_keys = cam * n_tiles + tile_y * tile_w + tile_x
        depth = proj.depths.detach().reshape(-1)[flat_ids]
        order = torch.argsort(depth, stable=True)
        order = order[torch.argsort(tile_keys[order], stable=True)]
        flat_ids, tile_keys = flat_ids[order], tile_keys[order]
        counts = torch.bincount(tile_keys, minlength=C * n_tiles)
        offsets = torch.cumsum(counts, 0) - counts
    return TileIntersections(flat_ids, tile_keys, offsets, counts, tile_w, tile_h)


def _composite_tiles(
    proj: Projected,
    colors_flat: Tensor,
    isect: TileIntersections,
    tile_ids: Tensor,
    K: int,
    tile_size: int,
) -> tuple[Tensor, Tensor]:
    """Composite the Gaussians of ``tile_ids`` (each with ≤ K) at every pixel of those tiles.

    Returns colors [T, P, D] and alphas [T, P] with P = tile_size².
    """
    import torch

    dev = colors_flat.device
    n_tiles = isect.tile_w * isect.tile_h
    ar = torch.arange(K, device=dev)
    cnt = isect.counts[tile_ids]
    valid = ar[None, :] < cnt[:, None]  # [T, K]
    idx = (isect.offsets[tile_ids][:, None] + ar[None, :]).clamp_max(len(isect.flat_ids) - 1)
    g = isect.flat_ids[idx]  # [T, K]

    m2 = proj.means2d.reshape(-1, 2)[g]  # [T, K, 2]
    con = proj.conics.reshape(-1, 3)[g]  # [T, K, 3]
    opac = proj.opacities.reshape(-1)[g] * valid  # [T, K]
    col = colors_flat[g]  # [T, K, D]

    local = tile_ids % n_tiles
    ty, tx = local // isect.tile_w, local % isect.tile_w
    p = torch.arange(tile_size, device=dev, dtype=m2.dtype) + 0.5
    px = (tx[:, None] * tile_size).to(m2.dtype) + p[None, :]  # [T, ts]
    py = (ty[:, None] * tile_size).to(m2.dtype) + p[None, :]
    px = px[:, None, :].expand(-1, tile_size, -1).reshape(len(tile_ids), 1, -1)  # [T,1,P]
    py = py[:, :, None].expand(-1, -1, tile_size).reshape(len(tile_ids), 1, -1)

    dx = m2[..., 0:1] - px  # [T, K, P]
    dy = m2[..., 1:2] - py
    sigma = 0.5 * (con[..., 0:1] * dx * dx + con[..., 2:3] * dy * dy) + con[..., 1:2] * dx * dy
    alpha = (opac[..., None] * torch.exp(-sigma)).clamp_max(ALPHA_MAX)
    use = (sigma >= 0) & (alpha >= ALPHA_THRESHOLD)
    alpha = torch.where(use, alpha, torch.zeros_like(alpha))
    one_minus = 1.0 - alpha
    T_incl = torch.cumprod(one_minus, dim=1)
    T_excl = torch.cat([torch.ones_like(T_incl[:, :1]), T_incl[:, :-1]], dim=1)
    keep = (T_incl > TRANSMITTANCE_MIN).detach()
    w = alpha * T_excl * keep  # [T, K, P]
    out = torch.einsum("tkp,tkd->tpd", w, col)
    return out, w.sum(1)


def composite_tiled(
    proj: Projected,
    colors: Tensor,
    width: int,
    height: int,
    tile_size: int = 16,
    backgrounds: Tensor | None = None,
    chunk_elems: int | None = None,
) -> tuple[Tensor, Tensor, TileIntersections]:
    """Front-to-back alpha compositing per tile. colors [C, N, D]. Returns [C,H,W,D], [C,H,W,1]."""
    import torch

    C, N = proj.depths.shape
    D = colors.shape[-1]
    dev = colors.device
    isect = intersect_tiles(proj, width, height, tile_size)
    n_tiles = isect.tile_w * isect.tile_h
    P = tile_size * tile_size
    if chunk_elems is None:
        chunk_elems = 2**22 if dev.type == "cpu" else 2**26
    colors_flat = colors.reshape(C * N, D)

    counts = isect.counts.cpu()
    order = torch.argsort(counts, descending=True)
    nonempty = int((counts > 0).sum())
    outs, alphas, ids = [], [], []
    i = 0
    while i < nonempty:
        K = int(counts[order[i]])
        n = max(1, chunk_elems // (K * P))
        tids = order[i : min(i + n, nonempty)].to(dev)
        o, a = _composite_tiles(proj, colors_flat, isect, tids, K, tile_size)
        outs.append(o)
        alphas.append(a)
        ids.append(tids)
        i += len(tids)
    total = C * n_tiles
    img = torch.zeros(total, P, D, device=dev, dtype=colors.dtype)
    alp = torch.zeros(total, P, device=dev, dtype=colors.dtype)
    if outs:
        all_ids = torch.cat(ids)
        img = img.index_copy(0, all_ids, torch.cat(outs))
        alp = alp.index_copy(0, all_ids, torch.cat(alphas))
    ts, th, tw = tile_size, isect.tile_h, isect.tile_w
    img = (
        img.reshape(C, th, tw, ts, ts, D).permute(0, 1, 3, 2, 4, 5).reshape(C, th * ts, tw * ts, D)
    )
    alp = alp.reshape(C, th, tw, ts, ts).permute(0, 1, 3, 2, 4).reshape(C, th * ts, tw * ts)
    img = img[:, :height, :width]
    alp = alp[:, :height, :width, None]
    if backgrounds is not None:
        img = img + (1.0 - alp) * backgrounds[:, None, None, :]
    return img, alp, isect


def composite_pixels(
    proj: Projected,
    colors: Tensor,
    width: int,
    height: int,
    backgrounds: Tensor | None = None,
) -> tuple[Tensor, Tensor, int]:
    """Front-to-back compositing over (Gaussian, pixel) pairs inside each Gaussian's box.

    Same result as :func:`composite_tiled` (pixels outside a Gaussian's opacity-aware box get
    alpha < 1/255 and are skipped by either), but the work is proportional to the box areas
    rather than tiles × the longest tile list. Transmittance is a segmented cumulative sum of
    log(1 − alpha) per pixel, in float64. colors [C, N, D]. Returns [C,H,W,D], [C,H,W,1], pairs.
    """
    import torch

    C, N = proj.depths.shape
    D = colors.shape[-1]
    dev, dt = colors.device, colors.dtype
    n_pix = C * height * width
    with torch.no_grad():
        radii = proj.radii.reshape(-1, 2)
        vis = (radii > 0).all(-1).nonzero().squeeze(-1)
        depth = proj.depths.detach().reshape(-1)[vis]
        order = torch.argsort(depth, stable=True)
        vis = vis[order]
        vis = vis[torch.argsort(vis // N, stable=True)]  # by camera, then depth
        m2 = proj.means2d.detach().reshape(-1, 2)[vis]
        r = radii[vis].to(m2.dtype)
        x0 = torch.ceil(m2[:, 0] - r[:, 0] - 0.5).clamp(0, width).long()
        x1 = torch.floor(m2[:, 0] + r[:, 0] - 0.5).clamp(-1, width - 1).long()
        y0 = torch.ceil(m2[:, 1] - r[:, 1] - 0.5).clamp(0, height).long()
        y1 = torch.floor(m2[:, 1] + r[:, 1] - 0.5).clamp(-1, height - 1).long()
        nx = (x1 - x0 + 1).clamp_min(0)
        ny = (y1 - y0 + 1).clamp_min(0)
        n_per = nx * ny
        rep = torch.repeat_interleave(torch.arange(len(vis), device=dev), n_per)
        start = torch.cumsum(n_per, 0) - n_per
        local = torch.arange(len(rep), device=dev) - start[rep]
        nxr = nx[rep]
        px = x0[rep] + local % nxr
        py = y0[rep] + local // nxr
        g = vis[rep]
        pix = (g // N) * (height * width) + py * width + px
        o2 = torch.argsort(pix, stable=True)  # by pixel, then depth (pairs were depth-ordered)
        g, pix, px, py = g[o2], pix[o2], px[o2], py[o2]
        counts = torch.bincount(pix, minlength=n_pix)
        seg_start = (torch.cumsum(counts, 0) - counts)[pix]
    m2g = proj.means2d.reshape(-1, 2)[g]
    con = proj.conics.reshape(-1, 3)[g]
    dx = m2g[:, 0] - (px.to(dt) + 0.5)
    dy = m2g[:, 1] - (py.to(dt) + 0.5)
    sigma = 0.5 * (con[:, 0] * dx * dx + con[:, 2] * dy * dy) + con[:, 1] * dx * dy
    alpha = (proj.opacities.reshape(-1)[g] * torch.exp(-sigma)).clamp_max(ALPHA_MAX)
    use = (sigma >= 0) & (alpha >= ALPHA_THRESHOLD)
    alpha = torch.where(use, alpha, torch.zeros_like(alpha))
    la = torch.log1p(-alpha.double())
    cum_excl = torch.cumsum(la, 0) - la
    log_T_excl = cum_excl - cum_excl[seg_start]
    keep = (log_T_excl + la).detach() > math.log(TRANSMITTANCE_MIN)
    w = alpha * torch.exp(log_T_excl).to(dt) * keep
    cols = colors.reshape(C * N, D)[g]
    img = torch.zeros(n_pix, D, device=dev, dtype=dt).index_add(0, pix, w[:, None] * cols)
    alp = torch.zeros(n_pix, device=dev, dtype=dt).index_add(0, pix, w)
    img = img.reshape(C, height, width, D)
    alp = alp.reshape(C, height, width, 1)
    if backgrounds is not None:
        img = img + (1.0 - alp) * backgrounds[:, None, None, :]
    return img, alp, len(g)


def _prepare_colors(colors: Tensor, proj: Projected, render_mode: str) -> Tensor:
    import torch

    C = proj.depths.shape[0]
    if colors.dim() == 2:
        colors = colors[None].expand(C, -1, -1)
    if render_mode in ("RGB+D", "RGB+ED"):
        return torch.cat([colors, proj.depths[..., None]], dim=-1)
    if render_mode in ("D", "ED"):
        return proj.depths[..., None]
    return colors


def _finish(render: Tensor, alphas: Tensor, render_mode: str) -> Tensor:
    import torch

    if render_mode in ("ED", "RGB+ED"):
        return torch.cat([render[..., :-1], render[..., -1:] / alphas.clamp(min=1e-10)], dim=-1)
    return render


def _check_args(render_mode: str, sh_degree: Any) -> None:
    if render_mode not in RENDER_MODES:
        raise ConfigError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
    if sh_degree is not None:
        raise ConfigError("the torch rasterizer takes post-activation colours (sh_degree=None)")


def rasterize_torch(
    means: Tensor,
    quats: Tensor,
    scales: Tensor,
    opacities: Tensor,
    colors: Tensor,
    viewmats: Tensor,
    Ks: Tensor,
    width: int,
    height: int,
    near_plane: float = 0.01,
    far_plane: float = 1e10,
    radius_clip: float = 0.0,
    eps2d: float = 0.3,
    sh_degree: int | None = None,
    packed: bool = False,
    tile_size: int = 16,
    backgrounds: Tensor | None = None,
    render_mode: str = "RGB",
    chunk_elems: int | None = None,
    compositor: str = "pixels",
    **_: Any,
) -> tuple[Tensor, Tensor, dict[str, Any]]:
    """Pure-PyTorch twin of gsplat's ``rasterization`` (pinhole, classic mode, no SH)."""
    _check_args(render_mode, sh_degree)
    proj = project_gaussians(
        means, quats, scales, opacities, viewmats, Ks, width, height,
        near_plane, far_plane, eps2d, radius_clip,
    )  # fmt: skip
    cols = _prepare_colors(colors, proj, render_mode)
    bg = _bg(backgrounds, render_mode, cols)
    if compositor == "pixels":
        render, alphas, n_pairs = composite_pixels(proj, cols, width, height, backgrounds=bg)
    elif compositor == "tiles":
        render, alphas, isect = composite_tiled(
            proj, cols, width, height, tile_size, backgrounds=bg, chunk_elems=chunk_elems
        )
        n_pairs = len(isect.flat_ids) * tile_size * tile_size
    else:
        raise ConfigError(f"compositor must be 'pixels' or 'tiles', got {compositor!r}")
    meta = {
        "means2d": proj.means2d,
        "radii": proj.radii,
        "depths": proj.depths,
        "conics": proj.conics,
        "opacities": proj.opacities,
        "width": width,
        "height": height,
        "tile_size": tile_size,
        "n_cameras": viewmats.shape[0],
        "gaussian_ids": None,  # unpacked layout, as gsplat's meta with packed=False
        "n_pairs": n_pairs,
    }
    return _finish(render, alphas, render_mode), alphas, meta


def _bg(backgrounds: Tensor | None, render_mode: str, cols: Tensor) -> Tensor | None:
    import torch

    if backgrounds is None:
        return None
    if render_mode in ("RGB+D", "RGB+ED"):
        return torch.cat([backgrounds, torch.zeros_like(backgrounds[..., :1])], dim=-1)
    if render_mode in ("D", "ED"):
        return torch.zeros_like(backgrounds[..., :1])
    return backgrounds


def rasterize_dense_reference(
    means: Tensor,
    quats: Tensor,
    scales: Tensor,
    opacities: Tensor,
    colors: Tensor,
    viewmats: Tensor,
    Ks: Tensor,
    width: int,
    height: int,
    near_plane: float = 0.01,
    far_plane: float = 1e10,
    eps2d: float = 0.3,
    render_mode: str = "RGB",
    **_: Any,
) -> tuple[Tensor, Tensor]:
    """Brute force: every visible Gaussian at every pixel, one at a time in depth order.

    Same rules as the tiled compositor, written as gsplat's per-pixel loop. Tiny scenes only.
    """
    import torch

    _check_args(render_mode, None)
    proj = project_gaussians(
        means, quats, scales, opacities, viewmats, Ks, width, height, near_plane, far_plane, eps2d
    )
    cols = _prepare_colors(colors, proj, render_mode)
    C = proj.depths.shape[0]
    dev, dt = means.device, means.dtype
    jj, ii = torch.meshgrid(
        torch.arange(width, device=dev, dtype=dt) + 0.5,
        torch.arange(height, device=dev, dtype=dt) + 0.5,
        indexing="xy",
    )
    renders, alphas = [], []
    for ci in range(C):
        vis = (proj.radii[ci] > 0).all(-1)
        ids = vis.nonzero().squeeze(-1)
        ids = ids[torch.argsort(proj.depths[ci, ids].detach(), stable=True)]
        T = torch.ones(height, width, device=dev, dtype=dt)
        done = torch.zeros(height, width, dtype=torch.bool, device=dev)
        out = torch.zeros(height, width, cols.shape[-1], device=dev, dtype=dt)
        for g in ids.tolist():
            mx, my = proj.means2d[ci, g]
            a, b, c = proj.conics[ci, g]
            dx, dy = mx - jj, my - ii
            sigma = 0.5 * (a * dx * dx + c * dy * dy) + b * dx * dy
            alpha = torch.clamp(proj.opacities[ci, g] * torch.exp(-sigma), max=ALPHA_MAX)
            use = (sigma >= 0) & (alpha >= ALPHA_THRESHOLD) & ~done
            next_T = T * (1 - alpha)
            finishing = use & (next_T <= TRANSMITTANCE_MIN)
            done = done | finishing
            use = use & ~finishing
            out = out + torch.where(use[..., None], (alpha * T)[..., None] * cols[ci, g], 0.0)
            T = torch.where(use, next_T, T)
        renders.append(out)
        alphas.append((1 - T)[..., None])
    render, alpha = torch.stack(renders), torch.stack(alphas)
    return _finish(render, alpha, render_mode), alpha


# ---------------------------------------------------------------------------------------------
# gsplat backend and registry
# ---------------------------------------------------------------------------------------------


def has_gsplat(build: bool = False) -> bool:
    """True when CUDA is available and gsplat imports; with ``build`` also load (JIT) its kernels."""
    try:
        import torch

        if not torch.cuda.is_available():
            return False
        importlib.import_module("gsplat")
        if build:
            from gsplat.cuda._backend import _C

            return _C is not None
        return True
    except Exception as e:  # any import/build failure means "not available"
        log.debug("gsplat unavailable: %s", e)
        return False


def rasterize_gsplat(
    means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, colors: Tensor,
    viewmats: Tensor, Ks: Tensor, width: int, height: int, **kwargs: Any,
) -> tuple[Tensor, Tensor, dict[str, Any]]:  # fmt: skip
    """gsplat's CUDA ``rasterization`` with the same arguments (CUDA tensors only)."""
    if means.device.type != "cuda":
        raise DeviceError("the gsplat backend needs CUDA tensors; use backend='torch' on CPU")
    try:
        from gsplat import rasterization as _gs_rasterization
    except ImportError as e:  # pragma: no cover - depends on the install
        raise DeviceError(f"gsplat is not installed: {e}") from e
    kwargs.pop("chunk_elems", None)
    kwargs.pop("compositor", None)
    kwargs.setdefault("packed", False)
    return _gs_rasterization(
        means, quats, scales, opacities, colors, viewmats, Ks, width, height, **kwargs
    )


def rasterize_numba(*args: Any, **kwargs: Any) -> tuple[Tensor, Tensor, dict[str, Any]]:
    """The forward-only numba CPU backend (imported on first use; see ``rasterize_cpu``)."""
    from splatr_pipeline.splat.rasterize_cpu import rasterize_numba as _fn

    return _fn(*args, **kwargs)


RasterizeFn = Callable[..., "tuple[Tensor, Tensor, dict[str, Any]]"]
_BACKENDS: dict[str, RasterizeFn] = {
    "torch": rasterize_torch,
    "gsplat": rasterize_gsplat,
    "numba": rasterize_numba,
}


def register_backend(name: str, fn: RasterizeFn) -> None:
    """Add a rasterizer backend with ``rasterization``'s signature."""
    _BACKENDS[name] = fn


def backend_names() -> tuple[str, ...]:
    return tuple(_BACKENDS)


def resolve_backend(name: str, device: str) -> str:
    """``"auto"`` → gsplat on CUDA when it builds, else torch; other names are checked."""
    if name == "auto":
        return "gsplat" if device.startswith("cuda") and has_gsplat(build=True) else "torch"
    if name not in _BACKENDS:
        raise ConfigError(f"unknown rasterizer backend {name!r}; known: {backend_names()}")
    return name


def resolve_render_backend(name: str, device: str) -> str:
    """Backend for a no-grad render. ``"auto"``: gsplat on CUDA when it builds, else torch there;
    on CPU the numba backend when numba is installed, else torch (logged). Other names as
    :func:`resolve_backend`."""
    if name != "auto":
        return resolve_backend(name, device)
    if device.startswith("cuda"):
        return resolve_backend("auto", device)
    from splatr_pipeline.splat.rasterize_cpu import has_numba

    if has_numba():
        return "numba"
    log.info("numba is not installed: rendering with the (slower) torch rasterizer on CPU")
    return "torch"


def rasterization(
    means: Tensor,
    quats: Tensor,
    scales: Tensor,
    opacities: Tensor,
    colors: Tensor,
    viewmats: Tensor,
    Ks: Tensor,
    width: int,
    height: int,
    *,
    backend: str = "torch",
    **kwargs: Any,
) -> tuple[Tensor, Tensor, dict[str, Any]]:
    """Render N Gaussians into C cameras with the chosen backend (see module docstring).

    means [N,3] world metres; quats [N,4] wxyz; scales [N,3] metres; opacities [N] in [0,1];
    colors [N,D] or [C,N,D]; viewmats [C,4,4] world-to-camera; Ks [C,3,3] pixels.
    """
    fn = _BACKENDS.get(backend)
    if fn is None:
        raise ConfigError(f"unknown rasterizer backend {backend!r}; known: {backend_names()}")
    return fn(means, quats, scales, opacities, colors, viewmats, Ks, width, height, **kwargs)
