"""Forward-only CPU rasterizer (numba): the ``"numba"`` backend of :func:`rasterization`.

Same inputs, outputs and rules as the torch backend (:func:`~splatr_pipeline.splat.rasterize.
rasterize_torch`): EWA projection with the 0.3 px low-pass, opacity-aware 3σ boxes, 16 px tiles,
front-to-back compositing with alpha clamped to 0.999, alphas under 1/255 skipped, a pixel done
once its transmittance would fall to 1e-4; "ED" depth is sum(w·z) / sum(w). No gradients: it is
for inference renders (the render stage's goal views, benches) on CPU, 14-90× faster than the
torch path there (``docs/splat/README.md``). Needs ``numba`` (the ``gpu`` extra); :func:`has_numba` probes it.

Per camera: projection (parallel over Gaussians), binning into tiles in depth order (serial),
compositing (parallel over tiles, busiest first). The kernels live in ``_cpu_kernels`` and are
compiled once per machine (cached on disk by numba).
"""

from __future__ import annotations

import importlib.util
import logging
import os
import threading
from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np

from splatr_data.errors import ConfigError, DeviceError

if TYPE_CHECKING:
    from torch import Tensor

log = logging.getLogger(__name__)

BACKEND_NAME = "numba"


@cache
def has_numba() -> bool:
    """True when numba is installed (its kernels compile on first use)."""
    return importlib.util.find_spec("numba") is not None


_LAUNCH_LOCK = threading.Lock()  # the workqueue layer must not be entered by two threads


@cache
def _kernels() -> Any:
    """The compiled kernels module; first picks numba's ``workqueue`` threading layer.

    numba's default here is OpenMP, whose threads spin between parallel loops: on a CPU shared
    with other busy processes a spinning thread takes the core the working one needs (a small
    224² frame took 32 ms with two threads instead of 3 ms with one). The workqueue layer's
    threads sleep instead. Left alone when ``NUMBA_THREADING_LAYER`` is set or numba already
    launched its threads; kernel launches are serialised by a lock (workqueue is not
    thread-safe).
    """
    import numba

    if "NUMBA_THREADING_LAYER" not in os.environ:
        try:
            numba.threading_layer()  # raises until the first parallel launch
        except ValueError:
            numba.config.THREADING_LAYER = "workqueue"
    from splatr_pipeline.splat import _cpu_kernels

    return _cpu_kernels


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
    proj_out: tuple[np.ndarray, ...] | None = None,
    means_cam: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray | int]]:
    """One camera, numpy in and out: (render [H,W,D], alpha [H,W], projection arrays).

    means/scales [N,3] float32 (world metres), quats [N,4] wxyz, opacities [N] in [0,1], colors
    [N,Dc] post-activation (ignored for "D"/"ED"); viewmat [4,4] world-to-camera; K [3,3] px.
    ``proj_out``: (means2d [N,2], conics [N,3], depths [N], radii [N,2] int32) to fill, the
    last and second zeroed (e.g. rows of per-camera arrays); allocated when None.
    ``means_cam`` [N,3] float32: the centres already in the camera frame (computed here in
    float32 when None; :func:`rasterize_numba` passes the torch path's own einsum).
    """
    import numba

    k = _kernels()
    if not 1 <= tile_size <= 32:
        raise ConfigError(f"the numba rasterizer takes tile_size 1..32, got {tile_size}")
    vm = np.asarray(viewmat, np.float64)
    K32 = np.asarray(K, np.float32)
    if means_cam is None:
        vm32 = vm.astype(np.float32)
        means_cam = np.ascontiguousarray(means @ vm32[:3, :3].T + vm32[:3, 3], np.float32)
    n = len(means)
    if proj_out is None:
        proj_out = (np.empty((n, 2), np.float32), np.zeros((n, 3), np.float32),
                    np.empty(n, np.float32), np.zeros((n, 2), np.int32))  # fmt: skip
    m2, con, dep, radii = proj_out
    with _LAUNCH_LOCK:
        k.project(
            means_cam, quats, scales, opacities, np.ascontiguousarray(vm[:3, :3]), K32[0, 0],
            K32[1, 1], K32[0, 2], K32[1, 2], int(width), int(height), float(near_plane),
            float(far_plane), float(eps2d), float(radius_clip), m2, con, dep, radii,
        )  # fmt: skip
    with_color = render_mode in ("RGB", "RGB+D", "RGB+ED")
    with_depth = render_mode != "RGB"
    if colors is None or not with_color:
        colors = np.zeros((len(means), 0), np.float32)
    gauss, box, cols, _, offsets, ids = k.bin_tiles(
        m2, con, radii, dep, opacities, colors, int(width), int(height), int(tile_size)
    )
    # every tile (empty ones get the background), dealt busiest first round-robin so that the
    # threads' equal contiguous shares of the parallel loop hold about equal work
    busiest = np.argsort(-np.diff(offsets), kind="stable")
    n_thr = numba.get_num_threads()
    order = np.concatenate([busiest[t::n_thr] for t in range(n_thr)])
    n_out = colors.shape[1] + int(with_depth)
    bg = np.zeros(n_out, np.float64)
    if background is not None and with_color:
        bg[: colors.shape[1]] = background
    with _LAUNCH_LOCK:
        out, alpha = k.composite(
            gauss, box, cols, offsets, ids, order, int(width), int(height), int(tile_size),
            with_color, with_depth, bg, render_mode in ("ED", "RGB+ED"),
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
    vm_t = viewmats.detach().cpu()
    vms = vm_t.double().numpy()
    Kn = Ks.detach().cpu().float().numpy()
    # camera-frame centres exactly as project_gaussians computes them (same rounding)
    with torch.no_grad():
        m_t = means.detach().cpu()
        R_cw, t_cw = vm_t[:, :3, :3].to(m_t.dtype), vm_t[:, :3, 3].to(m_t.dtype)
        mean_c = (torch.einsum("cij,nj->cni", R_cw, m_t) + t_cw[:, None, :]).float().numpy()
    bgs = None if backgrounds is None else backgrounds.detach().cpu().double().numpy()
    N = len(mn)
    m2 = np.empty((C, N, 2), np.float32)
    con = np.zeros((C, N, 3), np.float32)
    dep = np.empty((C, N), np.float32)
    radii = np.zeros((C, N, 2), np.int32)
    renders, alphas, n_pairs = [], [], 0
    for c in range(C):
        op = op_all if op_all.ndim == 1 else np.ascontiguousarray(op_all[c])
        col = col_all if col_all.ndim == 2 else np.ascontiguousarray(col_all[c])
        r, a, p = render_numpy(
            mn, qt, sc, op, col, vms[c], Kn[c], width, height, near_plane=near_plane,
            far_plane=far_plane, radius_clip=radius_clip, eps2d=eps2d, tile_size=tile_size,
            background=None if bgs is None else bgs[c], render_mode=render_mode,
            proj_out=(m2[c], con[c], dep[c], radii[c]), means_cam=mean_c[c],
        )  # fmt: skip
        renders.append(r)
        alphas.append(a[..., None])
        n_pairs += int(p["n_pairs"])
    op_meta = opacities.detach() if opacities.dim() == 2 else opacities.detach().expand(C, -1)
    meta = {
        "means2d": torch.from_numpy(m2),
        "radii": torch.from_numpy(radii),
        "depths": torch.from_numpy(dep),
        "conics": torch.from_numpy(con),
        "opacities": op_meta,
        "width": width,
        "height": height,
        "tile_size": tile_size,
        "n_cameras": C,
        "gaussian_ids": None,
        "n_pairs": n_pairs,  # Gaussian-tile pairs
    }
    return torch.from_numpy(np.stack(renders)), torch.from_numpy(np.stack(alphas)), meta
