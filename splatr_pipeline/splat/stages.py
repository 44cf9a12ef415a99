"""The offline stages ``pointcloud`` → ``splat`` → ``render`` (registered in splatr_pipeline.stages).

Outputs (each in the stage's cache folder):

- pointcloud: ``points.ply`` (coloured points, world metres), ``points.npz`` (``points`` float32
  [N,3], ``colors`` float32 [N,3] in [0,1]), ``pointcloud.json`` (counts, voxel sizes).
- splat: ``splat.ply`` (standard 3DGS PLY), ``splat.pt`` (torch checkpoint: the same parameters,
  the config, the normalisation), ``normalization.json`` (``T_splat_world`` 4x4 and ``scale``;
  identity here), ``metrics.json`` (held-out PSNR/SSIM, depth error, Gaussians, steps, seconds,
  device, backend), ``history.json`` (periodic held-out PSNR when ``eval_every`` > 0).
- render: ``goal_views.zarr`` (see :mod:`splatr_pipeline.splat.goal_views`), ``render.json``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from splatr_data.errors import ConfigError, CorruptFileError, NotFoundError
from splatr_data.io import atomic_write_json
from splatr_pipeline.splat.train import PRESETS, TrainConfig

log = logging.getLogger(__name__)

WALKTHROUGH = "recording:walkthrough"
UNSHUFFLE = "recording:unshuffle"


# ---------------------------------------------------------------------------------------------
# pointcloud
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PointCloudConfig:
    """Back-projection and voxel sizes (SplatR: 0.015 m per frame, 0.018 m global)."""

    frame_voxel_m: float = 0.015
    global_voxel_m: float = 0.018
    min_depth_m: float = 0.05
    max_depth_m: float = 10.0
    stride: int = 1  # use every stride-th pixel in both directions
    voxel_backend: str = "auto"  # "auto" (open3d if installed) | "open3d" | "numpy"


def run_pointcloud(ctx: Any) -> None:
    from splatr_data.recording import RecordingReader
    from splatr_pipeline.splat.pointcloud import fuse_frames, write_points_ply

    cfg: PointCloudConfig = ctx.config
    if cfg.voxel_backend not in ("auto", "open3d", "numpy"):
        raise ConfigError(f"voxel_backend must be auto, open3d or numpy, not {cfg.voxel_backend}")
    use_o3d = {"auto": None, "open3d": True, "numpy": False}[cfg.voxel_backend]
    rec = RecordingReader(ctx.input_dir(WALKTHROUGH))
    poses = rec.poses()
    t0 = time.perf_counter()
    bar = ctx.progress(len(rec), "pointcloud")

    def frames():
        for i in range(len(rec)):
            yield rec.rgb(i), rec.depth_m(i), poses[i]
            bar.update(1)

    pts, cols, n_raw = fuse_frames(
        frames(), rec.intrinsics, frame_voxel_m=cfg.frame_voxel_m,
        global_voxel_m=cfg.global_voxel_m, min_depth_m=cfg.min_depth_m,
        max_depth_m=cfg.max_depth_m, stride=cfg.stride, use_open3d=use_o3d,
    )  # fmt: skip
    bar.close()
    if len(pts) == 0:
        raise CorruptFileError("walkthrough has no valid depth pixels", ctx.input_dir(WALKTHROUGH))
    out = Path(ctx.out_dir)
    np.savez(out / "points.npz", points=pts, colors=cols)
    write_points_ply(out / "points.ply", pts, cols)
    atomic_write_json(
        out / "pointcloud.json",
        {
            "n_points": len(pts),
            "n_raw_points": n_raw,
            "n_frames": len(rec),
            "bounds_min_m": pts.min(0).tolist(),
            "bounds_max_m": pts.max(0).tolist(),
            "seconds": time.perf_counter() - t0,
            "frame": "world (z up, metres)",
        },
    )


def read_pointcloud(stage_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(points [N,3] float32 world metres, colors [N,3] float32 in [0,1]) of a pointcloud stage."""
    p = Path(stage_dir) / "points.npz"
    if not p.is_file():
        raise NotFoundError("no points.npz; run `splatr process --stages pointcloud`", p)
    with np.load(p) as z:
        return z["points"], z["colors"]


# ---------------------------------------------------------------------------------------------
# splat
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SplatConfig(TrainConfig):
    """Training settings (see :class:`TrainConfig`) plus the preset they came from."""

    preset: str = "custom"

    @classmethod
    def from_preset(cls, name: str, **overrides: Any) -> SplatConfig:
        if name not in PRESETS:
            raise ConfigError(f"unknown splat preset {name!r}; presets: {', '.join(PRESETS)}")
        base = dataclasses.asdict(PRESETS[name])
        base.update(overrides)
        return cls(**base, preset=name)

    @classmethod
    def for_options(cls, profile: str = "auto", preset: str = "auto", device: str = "cpu"):
        """``preset`` "auto": ``full`` on CUDA, ``demo`` on CPU."""
        if preset == "auto":
            preset = "full" if device.startswith("cuda") else "demo"
        return cls.from_preset(preset)

    def train_config(self) -> TrainConfig:
        d = dataclasses.asdict(self)
        d.pop("preset")
        return TrainConfig(**d)


def run_splat(ctx: Any) -> None:
    import torch

    from splatr_data.recording import RecordingReader
    from splatr_pipeline.splat.ply import write_ply
    from splatr_pipeline.splat.train import train_splat, views_from_recording

    cfg: SplatConfig = ctx.config
    tcfg = cfg.train_config() if isinstance(cfg, SplatConfig) else cfg
    rec = RecordingReader(ctx.input_dir(WALKTHROUGH))
    pts, cols = read_pointcloud(ctx.input_dir("pointcloud"))
    views = views_from_recording(rec, tcfg.width, ctx.device)
    bar = ctx.progress(tcfg.steps, "splat")
    result = train_splat(pts, cols, views, tcfg, ctx.device, progress=bar)
    bar.close()
    out = Path(ctx.out_dir)
    g = result.gaussians
    write_ply(out / "splat.ply", g)
    normalization = {"T_splat_world": np.eye(4).tolist(), "scale": 1.0,
                     "note": "splat coordinates are world coordinates (z up, metres)"}  # fmt: skip
    torch.save(
        {
            "format_version": "1",
            "means": torch.from_numpy(g.means),
            "quats_wxyz": torch.from_numpy(g.quats_wxyz),
            "log_scales": torch.from_numpy(g.log_scales),
            "opacity_logit": torch.from_numpy(g.opacity_logit),
            "f_dc": torch.from_numpy(g.f_dc),
            "config": dataclasses.asdict(cfg),
            "normalization": normalization,
        },
        out / "splat.pt",
    )
    atomic_write_json(out / "normalization.json", normalization)
    metrics = dict(result.metrics)
    metrics["preset"] = getattr(cfg, "preset", "custom")
    metrics["n_walkthrough_frames"] = len(rec)
    atomic_write_json(out / "metrics.json", metrics)
    atomic_write_json(out / "history.json", result.history)
    log.info(
        "splat: %d Gaussians, held-out PSNR %s dB in %.1f s (%s, %s)",
        metrics["n_gaussians"], metrics["heldout_psnr_db"], metrics["train_seconds"],
        metrics["device"], metrics["backend"],
    )  # fmt: skip


def read_splat_metrics(stage_dir: str | Path) -> dict[str, Any]:
    p = Path(stage_dir) / "metrics.json"
    if not p.is_file():
        raise NotFoundError("no splat metrics.json", p)
    return json.loads(p.read_text())


# ---------------------------------------------------------------------------------------------
# render
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RenderConfig:
    """Goal renders at every unshuffle pose, at the recording's resolution."""

    backend: str = "auto"  # "auto" (gsplat on CUDA, numba on CPU) | "torch" | "gsplat" | "numba"
    batch: int = 4
    near_plane: float = 0.05
    min_alpha: float = 1e-3  # depth is 0 where the rendered alpha is below this
    cpu_threads: int = 1  # torch CPU threads while rendering on CPU (0 = torch's default)


def render_goal_arrays(
    g: Any, T_world_cam: np.ndarray, K: np.ndarray, width: int, height: int, device: str,
    backend: str = "auto", batch: int = 4, near_plane: float = 0.05, min_alpha: float = 1e-3,
    progress: Any = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """Render GaussianArrays ``g`` at camera-to-world poses: uint8 rgb, depth_m, alpha.

    ``backend`` "auto" picks :func:`~splatr_pipeline.splat.rasterize.resolve_render_backend`'s
    choice (the forward-only numba rasterizer on CPU when numba is installed)."""
    import torch

    from splatr_pipeline.splat.rasterize import resolve_render_backend
    from splatr_pipeline.splat.train import params_from_arrays, render

    backend = resolve_render_backend(backend, device)
    log.debug("render: %d Gaussians with the %s backend on %s", len(g), backend, device)
    params = params_from_arrays(g, device)
    vm = torch.linalg.inv(torch.as_tensor(T_world_cam, dtype=torch.float64)).float().to(device)
    Ks = torch.as_tensor(K, dtype=torch.float32, device=device)[None].expand(len(vm), 3, 3)
    T = len(vm)
    rgb = np.zeros((T, height, width, 3), np.uint8)
    dep = np.zeros((T, height, width), np.float32)
    alp = np.zeros((T, height, width), np.float32)
    with torch.no_grad():
        for i in range(0, T, batch):
            r, d, a, _ = render(params, vm[i : i + batch], Ks[i : i + batch], width, height,
                                backend, near_plane)  # fmt: skip
            rgb[i : i + batch] = (r.clamp(0, 1) * 255 + 0.5).to(torch.uint8).cpu().numpy()
            a_np = a.cpu().numpy()
            d_np = d.cpu().numpy()
            d_np[a_np < min_alpha] = 0.0
            dep[i : i + batch], alp[i : i + batch] = d_np, a_np
            if progress is not None:
                progress.update(len(r))
    return rgb, dep, alp


def run_render(ctx: Any) -> None:
    from splatr_data.recording import RecordingReader
    from splatr_pipeline.splat.goal_views import load_splat, write_goal_views
    from splatr_pipeline.splat.rasterize import resolve_render_backend
    from splatr_pipeline.splat.train import cpu_threads

    cfg: RenderConfig = ctx.config
    backend = resolve_render_backend(cfg.backend, ctx.device)
    rec = RecordingReader(ctx.input_dir(UNSHUFFLE))
    g = load_splat(ctx.input_dir("splat"))
    K = rec.intrinsics
    t0 = time.perf_counter()
    bar = ctx.progress(len(rec), "render")
    with cpu_threads(cfg.cpu_threads, ctx.device):
        rgb, dep, alp = render_goal_arrays(
            g, rec.poses(), K.K, K.width, K.height, ctx.device, backend, cfg.batch,
            cfg.near_plane, cfg.min_alpha, progress=bar,
        )  # fmt: skip
    bar.close()
    secs = time.perf_counter() - t0
    write_goal_views(Path(ctx.out_dir), rgb, dep, alp, list(range(len(rec))), K,
                     n_gaussians=len(g))  # fmt: skip
    atomic_write_json(
        Path(ctx.out_dir) / "render.json",
        {"n_frames": len(rec), "seconds": secs, "ms_per_frame": 1000 * secs / max(1, len(rec)),
         "device": ctx.device, "backend": backend, "n_gaussians": len(g)},
    )  # fmt: skip
    log.info("render: %d frames in %.1f s with the %s backend", len(rec), secs, backend)
