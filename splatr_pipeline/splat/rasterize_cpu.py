"""Forward-only CPU rasterizer (numba): the ``"numba"`` backend of :func:`rasterization`.

Same inputs, outputs and rules as the torch backend (:func:`~splatr_pipeline.splat.rasterize.
rasterize_torch`): EWA projection with the 0.3 px low-pass, opacity-aware 3σ boxes, 16 px tiles,
front-to-back compositing with alpha clamped to 0.999, alphas under 1/255 skipped, a pixel done
once its transmittance would fall to 1e-4; "ED" depth is sum(w·z) / sum(w). No gradients: it is
for inference renders (the render stage, goal views, benches) on CPU, 20-100× faster than the
torch path there. Needs ``numba`` (the ``gpu`` extra); :func:`has_numba` probes it.

Per camera: projection (parallel over Gaussians), binning into tiles in depth order (serial),
compositing (parallel over tiles, busiest first). The kernels live in ``_cpu_kernels`` and are
compiled once per machine (cached on disk by numba).
"""

from __future__ import annotations

import importlib.util
import logging
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np

from splatr_data.errors import ConfigError, DeviceError

if TYPE_CHECKING:
    from torch import Tensor

log = logging.getLogger(__name__)

BACKEND_NAME = "numba"
PROJECT_CHUNK = 8192  # Gaussians per work item of the parallel projection


@cache
def has_numba() -> bool:
    """True when numba is installed (its kernels compile on first use)."""
    return importlib.util.find_spec("numba") is not None


def _np32(t: Any) -> np.ndarray:
    return np.ascontiguousarray(t.detach().cpu().numpy(), dtype=np.float32)


def render_numpy(
    means: np.ndarray,
    quats: np.ndarray,
    scales: np.ndarray,
    opacities: np.ndarray,
    colors: np.ndarray | None,
    viewmat: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    *,
    near_plane: float = 0.01,
    far_plane: float = 1e10,
    radius_clip: float = 0.0,
    eps2d: float = 0.3,
    tile_size: int = 16,
    background: np.ndarray | None = None,
    render_mode: str = "RGB",
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray | int]]:
    """One camera, numpy in and out: (render [H,W,D], alpha [H,W], projection arrays).

    means/scales [N,3] float32 (world metres), quats [N,4] wxyz, opacities [N] in [0,1], colors
    [N,Dc] post-activation (ignored for "D"/"ED"); viewmat [4,4] world-to-camera; K [3,3] px.
    """
    import numba

    from splatr_pipeline.splat import _cpu_kernels as k

    if not 1 <= tile_size <= 32:
        raise ConfigError(f"the numba rasterizer takes tile_size 1..32, got {tile_size}")
    vm = np.asarray(viewmat, np.float64)
    Kd = np.asarray(K, np.float64)
    # dynamic scheduling (small chunks): on a shared CPU a thread that loses its core no
    # longer holds up the others at the end of each parallel loop
    with numba.parallel_chunksize(PROJECT_CHUNK):
        m2, con, dep, radii = k.project(
            means, quats, scales, opacities, np.ascontiguousarray(vm[:3, :3]),
            np.ascontiguousarray(vm[:3, 3]), Kd[0, 0], Kd[1, 1], Kd[0, 2], Kd[1, 2],
            int(width), int(height), float(near_plane), float(far_plane), float(eps2d),
            float(radius_clip),
        )  # fmt: skip
    boxes, offsets, ids = k.bin_tiles(m2, radii, dep, int(width), int(height), int(tile_size))
    counts = np.diff(offsets)
    order = np.argsort(-counts, kind="stable")  # busiest tiles first; empty ones get the bg
    with_color = render_mode in ("RGB", "RGB+D", "RGB+ED")
    with_depth = render_mode != "RGB"
    if colors is None or not with_color:
        colors = np.zeros((len(means), 0), np.float32)
    n_out = colors.shape[1] + int(with_depth)
    bg = np.zeros(n_out, np.float64)
    if background is not None and with_color:
        bg[: colors.shape[1]] = background
    with numba.parallel_chunksize(1):
        out, alpha = k.composite(
            m2, con, opacities, colors, dep, boxes, offsets, ids, order, int(width),
            int(height), int(tile_size), with_color, with_depth, bg,
            render_mode in ("ED", "RGB+ED"),
        )  # fmt: skip
    proj = {"means2d": m2, "conics": con, "depths": dep, "radii": radii, "n_pairs": len(ids)}
    return out, alpha, proj


def rasterize_numba(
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
    **_: Any,
) -> tuple[Tensor, Tensor, dict[str, Any]]:
    """``rasterization()`` on CPU without autograd; returns float32 CPU tensors like the torch path.

    Raises ConfigError when called with inputs that need gradients (train with "torch").
    """
    import torch

    from splatr_pipeline.splat.rasterize import RENDER_MODES

    if render_mode not in RENDER_MODES:
        raise ConfigError(f"render_mode must be one of {RENDER_MODES}, got {render_mode!r}")
    if sh_degree is not None:
        raise ConfigError("the numba rasterizer takes post-activation colours (sh_degree=None)")
    if not has_numba():
        raise DeviceError("the numba backend needs numba: pip install numba")
    if means.device.type != "cpu":
        raise DeviceError("the numba backend renders CPU tensors; use gsplat or torch on CUDA")
    tensors = (means, quats, scales, opacities, colors)
    if torch.is_grad_enabled() and any(t.requires_grad for t in tensors):
        raise ConfigError(
            "the numba backend is forward-only; render under torch.no_grad() or use backend='torch'"
        )
    C = viewmats.shape[0]
    mn, qt, sc = _np32(means), _np32(quats), _np32(scales)
    op_all, col_all = _np32(opacities), _np32(colors)
    vms = viewmats.detach().cpu().double().numpy()
    Kn = Ks.detach().cpu().double().numpy()
    bgs = None if backgrounds is None else backgrounds.detach().cpu().double().numpy()
    renders, alphas, projs = [], [], []
    for c in range(C):
        op = op_all if op_all.ndim == 1 else np.ascontiguousarray(op_all[c])
        col = col_all if col_all.ndim == 2 else np.ascontiguousarray(col_all[c])
        r, a, p = render_numpy(
            mn, qt, sc, op, col, vms[c], Kn[c], width, height, near_plane=near_plane,
            far_plane=far_plane, radius_clip=radius_clip, eps2d=eps2d, tile_size=tile_size,
            background=None if bgs is None else bgs[c], render_mode=render_mode,
        )  # fmt: skip
        renders.append(r)
        alphas.append(a[..., None])
        projs.append(p)

    def stack(key: str) -> Tensor:
        return torch.from_numpy(np.stack([p[key] for p in projs]))

    op_meta = op_all if op_all.ndim == 2 else np.repeat(op_all[None], C, axis=0)
    meta = {
        "means2d": stack("means2d"),
        "radii": stack("radii"),
        "depths": stack("depths"),
        "conics": stack("conics"),
        "opacities": torch.from_numpy(op_meta),
        "width": width,
        "height": height,
        "tile_size": tile_size,
        "n_cameras": C,
        "gaussian_ids": None,
        "n_pairs": sum(int(p["n_pairs"]) for p in projs),  # Gaussian-tile pairs
    }
    return torch.from_numpy(np.stack(renders)), torch.from_numpy(np.stack(alphas)), meta
