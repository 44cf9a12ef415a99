"""Train a 3D Gaussian splat from posed RGB-D views (the walkthrough), on any device.

Gaussians start one per voxel of the walkthrough point cloud (voxel colour, isotropic scale from
the 3 nearest neighbours, high opacity): with metric depth and exact poses that already renders
close to the recorded views, and training refines it. Loss = (1 − λ)·L1 + λ·D-SSIM on RGB
(λ = 0.2) + ``depth_weight``·L1 on expected depth (metres, valid pixels). Every
``holdout_every``-th view is held out and only evaluated. Colour is one RGB value per Gaussian
unless ``sh_degree`` > 0 adds view-dependent spherical harmonics (:mod:`.sh`), raised one degree
every ``sh_every`` steps as in 3DGS.

Densification: ``"default"`` is gsplat's ``DefaultStrategy`` (needs CUDA + gsplat), ``"mcmc"``
gsplat's ``MCMCStrategy``, ``"prune"`` our own opacity pruning (any device), ``"none"``.
The splat lives in the world frame (metres, z up): the normalisation transform is the identity.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from splatr_data.errors import ConfigError, DeviceError
from splatr_pipeline.splat import sh
from splatr_pipeline.splat.ply import SH_C0, GaussianArrays

if TYPE_CHECKING:
    import torch
    from torch import Tensor

log = logging.getLogger(__name__)

STRATEGIES = ("default", "mcmc", "prune", "none")


@dataclass(frozen=True)
class TrainConfig:
    """Splat training settings. ``width`` 0 = the recording's resolution (height keeps aspect)."""

    steps: int = 7000
    width: int = 0
    batch_size: int = 1
    backend: str = "auto"  # "auto" | "torch" | "gsplat"
    strategy: str = "auto"  # "auto" | one of STRATEGIES
    init_voxel_m: float = 0.018  # re-voxelise the point cloud to this before init (0 = as is)
    max_init_gaussians: int = 0  # 0 = no cap; else subsample the init cloud to this many
    init_opacity: float = 0.9
    init_scale_mult: float = 1.0
    ssim_lambda: float = 0.2
    depth_weight: float = 0.2
    holdout_every: int = 8
    lr_means: float = 1.6e-4  # times scene scale, decayed ×0.01 over the run
    lr_scales: float = 5e-3
    lr_quats: float = 1e-3
    lr_opacities: float = 5e-2
    lr_colors: float = 2.5e-3
    lr_sh_rest: float = 2.5e-3 / 20  # higher-order SH coefficients (3DGS: colour lr / 20)
    #: view-dependent colour: spherical-harmonics degree 0–3 (0 = one colour per Gaussian),
    #: raised by one every ``sh_every`` steps up to this (3DGS's schedule)
    sh_degree: int = 0
    sh_every: int = 1000
    near_plane: float = 0.05
    eval_every: int = 0  # 0 = evaluate at the end only
    target_psnr: float = 28.0
    max_seconds: float = 0.0  # 0 = no time limit; else stop training after this many seconds
    prune_every: int = 200
    prune_opacity: float = 0.005
    refine_start: int = 500
    refine_stop_frac: float = 0.7  # densify until this share of the steps
    reset_every: int = 0  # DefaultStrategy opacity reset period; 0 = never (short schedules)
    mcmc_cap_mult: float = 2.0
    seed: int = 0
    #: torch CPU threads while training on CPU (0 = torch's default). On a shared 2-core machine
    #: 1 thread ran 10 steps in 0.7 s where 2 threads took 15 s (OpenMP oversubscription).
    cpu_threads: int = 1


PRESETS: dict[str, TrainConfig] = {
    # CPU, 2 cores: ≤ 4 min per room. Coarser init, half resolution, no densification.
    "demo": TrainConfig(
        steps=200,
        width=112,
        backend="torch",
        strategy="prune",
        init_voxel_m=0.05,
        max_init_gaussians=40_000,
        init_scale_mult=0.6,
        prune_every=50,
        lr_colors=1e-2,
        lr_opacities=5e-2,
    ),
    # One GPU: 224², up to 7k steps, gsplat + DefaultStrategy.
    "full": TrainConfig(steps=7000, width=0, backend="auto", strategy="auto", eval_every=250),
    # Tests: seconds on a CPU.
    "tiny": TrainConfig(
        steps=60,
        width=64,
        backend="torch",
        strategy="prune",
        init_voxel_m=0.05,
        init_scale_mult=0.6,
        lr_colors=1e-2,
        holdout_every=4,
    ),
}


def preset(name: str, **overrides: Any) -> TrainConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown splat preset {name!r}; presets: {', '.join(PRESETS)}")
    cfg = PRESETS[name]
    if overrides:
        from dataclasses import replace

        cfg = replace(cfg, **overrides)
    return cfg


# ---------------------------------------------------------------------------------------------
# Views
# ---------------------------------------------------------------------------------------------


@dataclass
class Views:
    """Posed RGB-D views as tensors on one device at one resolution."""

    rgb: Tensor  # [T, H, W, 3] float in [0, 1]
    depth_m: Tensor  # [T, H, W] metres, 0 = invalid
    viewmats: Tensor  # [T, 4, 4] world-to-camera
    Ks: Tensor  # [T, 3, 3] pixels at this resolution
    width: int
    height: int

    def __len__(self) -> int:
        return self.rgb.shape[0]


def views_from_arrays(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    T_world_cam: np.ndarray,
    K: np.ndarray,
    width: int = 0,
    device: str = "cpu",
) -> Views:
    """Views from uint8 rgb [T,H,W,3], depth [T,H,W], camera-to-world [T,4,4], K [3,3].

    ``width`` > 0 resizes (area for RGB, nearest for depth) and scales K accordingly.
    """
    import torch
    import torch.nn.functional as F  # noqa: N812

    T, H, W = depth_m.shape
    rgb_t = torch.from_numpy(np.ascontiguousarray(rgb)).float().div_(255.0)
    dep_t = torch.from_numpy(np.ascontiguousarray(depth_m, dtype=np.float32))
    Kt = torch.as_tensor(K, dtype=torch.float32)
    if width and width != W:
        h = max(1, round(H * width / W))
        rgb_t = F.interpolate(rgb_t.permute(0, 3, 1, 2), size=(h, width), mode="area")
        rgb_t = rgb_t.permute(0, 2, 3, 1).contiguous()
        dep_t = F.interpolate(dep_t[:, None], size=(h, width), mode="nearest")[:, 0]
        Kt = Kt.clone()
        Kt[0] *= width / W
        Kt[1] *= h / H
        W, H = width, h
    T_wc = torch.as_tensor(T_world_cam, dtype=torch.float64)
    viewmats = torch.linalg.inv(T_wc).float()
    return Views(
        rgb=rgb_t.to(device),
        depth_m=dep_t.to(device),
        viewmats=viewmats.to(device),
        Ks=Kt[None].expand(T, 3, 3).contiguous().to(device),
        width=W,
        height=H,
    )


def views_from_recording(reader: Any, width: int = 0, device: str = "cpu") -> Views:
    """Views of every frame of a :class:`splatr_data.recording.RecordingReader`."""
    return views_from_arrays(
        reader.rgb_all(), reader.depth_m_all(), reader.poses(), reader.intrinsics.K, width, device
    )


def split_holdout(n: int, every: int) -> tuple[list[int], list[int]]:
    """(train, held-out) frame indices: every ``every``-th frame (starting at every//2) held out."""
    if every <= 1 or n < 2:
        return list(range(n)), []
    held = [i for i in range(n) if i % every == every // 2]
    held_set = set(held)
    return [i for i in range(n) if i not in held_set], held


# ---------------------------------------------------------------------------------------------
# Gaussians
# ---------------------------------------------------------------------------------------------


def voxel_downsample_np(
    points: np.ndarray, colors: np.ndarray, voxel_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Mean point and colour per occupied voxel.

    The grid is anchored half a voxel below the cloud's minimum, as open3d's ``voxel_down_sample``.
    """
    if voxel_m <= 0 or len(points) == 0:
        return points, colors
    ijk = np.floor((points - (points.min(0) - 0.5 * voxel_m)) / voxel_m).astype(np.int64)
    dims = ijk.max(0) + 1
    key = (ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]  # lexicographic (i, j, k)
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    n = len(counts)

    def mean(v: np.ndarray) -> np.ndarray:
        cols = [np.bincount(inv, weights=v[:, d], minlength=n) for d in range(v.shape[1])]
        return (np.stack(cols, 1) / counts[:, None]).astype(np.float32)

    return mean(points), mean(colors)


def init_gaussians(
    points: np.ndarray, colors: np.ndarray, cfg: TrainConfig, rng: np.random.Generator
) -> GaussianArrays:
    """One Gaussian per point: voxel colour, isotropic scale = mean distance to 3 neighbours."""
    from scipy.spatial import cKDTree

    pts, cols = voxel_downsample_np(points, colors, cfg.init_voxel_m)
    if cfg.max_init_gaussians and len(pts) > cfg.max_init_gaussians:
        keep = rng.choice(len(pts), cfg.max_init_gaussians, replace=False)
        pts, cols = pts[keep], cols[keep]
    if len(pts) < 4:
        raise ConfigError(f"point cloud has {len(pts)} points; at least 4 needed to init a splat")
    d, _ = cKDTree(pts).query(pts, k=4)
    dist = np.sqrt((d[:, 1:] ** 2).mean(1)).clip(1e-4, None) * cfg.init_scale_mult
    n = len(pts)
    if not 0 <= cfg.sh_degree <= sh.MAX_DEGREE:
        raise ConfigError(f"sh_degree must be 0..{sh.MAX_DEGREE}, not {cfg.sh_degree}")
    return GaussianArrays(
        means=pts.astype(np.float32),
        f_dc=((np.clip(cols, 0, 1) - 0.5) / SH_C0).astype(np.float32),
        f_rest=np.zeros((n, 3 * (sh.num_bases(cfg.sh_degree) - 1)), np.float32),
        opacity_logit=np.full(n, math.log(cfg.init_opacity / (1 - cfg.init_opacity)), np.float32),
        log_scales=np.repeat(np.log(dist)[:, None], 3, 1).astype(np.float32),
        quats_wxyz=np.tile(np.array([1, 0, 0, 0], np.float32), (n, 1)),
    )


def params_from_arrays(g: GaussianArrays, device: str) -> torch.nn.ParameterDict:
    import torch

    def p(a: np.ndarray) -> torch.nn.Parameter:
        return torch.nn.Parameter(torch.as_tensor(np.ascontiguousarray(a), device=device))

    params = torch.nn.ParameterDict(
        {
            "means": p(g.means),
            "scales": p(g.log_scales),
            "quats": p(g.quats_wxyz),
            "opacities": p(g.opacity_logit),
            "sh0": p(g.f_dc),
        }
    )
    n_rest = g.f_rest.shape[1] if g.f_rest.ndim == 2 else 0
    if n_rest:  # PLY order is channel-major [N, 3·(K−1)]; training uses [N, K−1, 3]
        sh.degree_of(n_rest // 3 + 1)  # validates the count
        params["shN"] = p(g.f_rest.reshape(len(g), 3, n_rest // 3).transpose(0, 2, 1))
    return params


def sh_degree_of(params: Any) -> int:
    """The SH degree the parameters hold (0 without higher-order coefficients)."""
    return sh.degree_of(1 + params["shN"].shape[1]) if "shN" in params else 0


def arrays_from_params(params: Any) -> GaussianArrays:
    def a(k: str) -> np.ndarray:
        return params[k].detach().float().cpu().numpy()

    n = a("means").shape[0]
    q = a("quats")
    q = q / np.linalg.norm(q, axis=1, keepdims=True).clip(1e-12, None)
    rest = a("shN").transpose(0, 2, 1).reshape(n, -1) if "shN" in params else np.zeros((n, 0))
    return GaussianArrays(
        means=a("means"),
        f_dc=a("sh0"),
        f_rest=np.ascontiguousarray(rest, np.float32),
        opacity_logit=a("opacities"),
        log_scales=a("scales"),
        quats_wxyz=q.astype(np.float32),
    )


def render(
    params: Any,
    viewmats: Tensor,
    Ks: Tensor,
    width: int,
    height: int,
    backend: str = "torch",
    near_plane: float = 0.05,
    sh_degree: int | None = None,
) -> tuple[Tensor, Tensor, Tensor, dict[str, Any]]:
    """Render RGB [C,H,W,3], expected depth [C,H,W] and alpha [C,H,W] from splat parameters.

    ``sh_degree`` (default: all the parameters hold) limits view-dependent colour; gsplat
    evaluates the SH itself, the other backends get per-camera colours from :mod:`.sh`.
    """
    import torch

    from splatr_pipeline.splat.rasterize import rasterization

    degree = sh_degree_of(params) if sh_degree is None else sh_degree
    extra: dict[str, Any] = {}
    if degree == 0:
        colors = torch.clamp_min(0.5 + SH_C0 * params["sh0"], 0.0)
    else:
        coeffs = torch.cat([params["sh0"][:, None], params["shN"]], dim=1)
        if backend == "gsplat":
            colors, extra["sh_degree"] = coeffs, degree
        else:
            colors = sh.view_colors(coeffs, params["means"], viewmats, degree)
    rc, ra, meta = rasterization(
        params["means"],
        params["quats"],
        torch.exp(params["scales"]),
        torch.sigmoid(params["opacities"]),
        colors,
        viewmats,
        Ks,
        width,
        height,
        near_plane=near_plane,
        render_mode="RGB+ED",
        packed=False,
        backend=backend,
        **extra,
    )
    return rc[..., :3], rc[..., 3], ra[..., 0], meta


def render_batched(
    params: Any, views_vm: Tensor, Ks: Tensor, width: int, height: int, backend: str, batch: int = 8
) -> tuple[Tensor, Tensor, Tensor]:
    """No-grad rendering of many cameras in batches; returns CPU tensors."""
    import torch

    outs: list[tuple[Tensor, Tensor, Tensor]] = []
    with torch.no_grad():
        for i in range(0, len(views_vm), batch):
            r, d, a, _ = render(params, views_vm[i : i + batch], Ks[i : i + batch], width, height,
                                backend)  # fmt: skip
            outs.append((r.clamp(0, 1).cpu(), d.cpu(), a.cpu()))
    return tuple(torch.cat([o[j] for o in outs]) for j in range(3))  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
# Losses and metrics
# ---------------------------------------------------------------------------------------------


def _gauss_window(size: int, sigma: float, device: Any) -> Tensor:
    import torch

    x = torch.arange(size, device=device, dtype=torch.float32) - size // 2
    g = torch.exp(-(x**2) / (2 * sigma**2))
    g = g / g.sum()
    return (g[:, None] * g[None, :]).expand(3, 1, size, size).contiguous()


def ssim(a: Tensor, b: Tensor) -> Tensor:
    """Mean SSIM of images [B,H,W,3] in [0,1] (11×11 Gaussian window σ=1.5, valid region)."""
    import torch.nn.functional as F  # noqa: N812

    x, y = a.permute(0, 3, 1, 2), b.permute(0, 3, 1, 2)
    w = _gauss_window(11, 1.5, a.device)
    mu_x, mu_y = F.conv2d(x, w, groups=3), F.conv2d(y, w, groups=3)
    sxx = F.conv2d(x * x, w, groups=3) - mu_x**2
    syy = F.conv2d(y * y, w, groups=3) - mu_y**2
    sxy = F.conv2d(x * y, w, groups=3) - mu_x * mu_y
    c1, c2 = 0.01**2, 0.03**2
    s = ((2 * mu_x * mu_y + c1) * (2 * sxy + c2)) / ((mu_x**2 + mu_y**2 + c1) * (sxx + syy + c2))
    return s.mean()


def psnr(a: Tensor, b: Tensor) -> float:
    """Mean over images of PSNR (dB) for [B,H,W,3] images in [0, 1]."""
    mse = ((a - b) ** 2).flatten(1).mean(1).clamp_min(1e-10)
    return float((-10 * mse.log10()).mean())


@dataclass
class EvalResult:
    psnr_db: float
    ssim: float
    depth_abs_err_m: float
    n_views: int


def evaluate(params: Any, views: Views, ids: list[int], backend: str) -> EvalResult | None:
    """Held-out PSNR / SSIM and mean |depth error| over valid pixels."""
    import torch

    if not ids:
        return None
    idx = torch.as_tensor(ids, device=views.rgb.device)
    rgb, dep, _ = render_batched(params, views.viewmats[idx], views.Ks[idx], views.width,
                                 views.height, backend)  # fmt: skip
    gt_rgb, gt_d = views.rgb[idx].cpu(), views.depth_m[idx].cpu()
    valid = gt_d > 0
    derr = (dep - gt_d).abs()[valid].mean() if valid.any() else torch.tensor(float("nan"))
    return EvalResult(psnr(rgb, gt_rgb), float(ssim(rgb, gt_rgb)), float(derr), len(ids))


# ---------------------------------------------------------------------------------------------
# Densification (our own, any device) and gsplat strategies
# ---------------------------------------------------------------------------------------------


def _keep_rows(params: Any, optimizers: dict[str, Any], mask: Tensor) -> None:
    """Keep rows ``mask`` of every parameter and its Adam state."""
    import torch

    for k in list(params.keys()):
        old = params[k]
        new = torch.nn.Parameter(old.data[mask].clone())
        opt = optimizers[k]
        state = opt.state.pop(old, None)
        if state is not None:
            for sk in ("exp_avg", "exp_avg_sq"):
                if sk in state:
                    state[sk] = state[sk][mask]
            opt.state[new] = state
        opt.param_groups[0]["params"] = [new]
        params[k] = new


class _PruneStrategy:
    """Remove Gaussians whose opacity fell under a threshold every ``every`` steps."""

    def __init__(self, every: int, min_opacity: float, stop: int):
        self.every, self.min_opacity, self.stop = every, min_opacity, stop

    def step_pre_backward(self, *a: Any, **k: Any) -> None:
        pass

    def step_post_backward(self, params: Any, optimizers: dict, step: int) -> None:
        import torch

        if self.every and 0 < step < self.stop and step % self.every == 0:
            with torch.no_grad():
                keep = torch.sigmoid(params["opacities"]) >= self.min_opacity
            if not bool(keep.all()):
                _keep_rows(params, optimizers, keep)


class _GsplatStrategy:
    def __init__(self, strategy: Any, scene_scale: float, params: Any, optimizers: dict):
        self.s = strategy
        self.s.check_sanity(params, optimizers)
        self.state = self.s.initialize_state(scene_scale=scene_scale)

    def step_pre_backward(self, params: Any, optimizers: dict, step: int, meta: dict) -> None:
        self.s.step_pre_backward(params, optimizers, self.state, step, meta)

    def step_post_backward(
        self, params: Any, optimizers: dict, step: int, meta: dict, lr: float
    ) -> None:
        from gsplat.strategy import MCMCStrategy

        if isinstance(self.s, MCMCStrategy):
            self.s.step_post_backward(params, optimizers, self.state, step, meta, lr=lr)
        else:
            self.s.step_post_backward(params, optimizers, self.state, step, meta, packed=False)


def _make_strategy(name: str, cfg: TrainConfig, scene_scale: float, params: Any, opts: dict):
    if name in ("prune", "none"):
        return _PruneStrategy(cfg.prune_every if name == "prune" else 0, cfg.prune_opacity,
                              cfg.steps)  # fmt: skip
    from gsplat.strategy import DefaultStrategy, MCMCStrategy

    stop = max(1, int(cfg.steps * cfg.refine_stop_frac))
    if name == "default":
        s = DefaultStrategy(
            refine_start_iter=min(cfg.refine_start, stop),
            refine_stop_iter=stop,
            reset_every=cfg.reset_every if cfg.reset_every > 0 else 10 * cfg.steps + 1,
            refine_every=100,
        )
    else:
        cap = int(len(params["means"]) * cfg.mcmc_cap_mult)
        s = MCMCStrategy(cap_max=cap, refine_start_iter=min(cfg.refine_start, stop),
                         refine_stop_iter=stop)  # fmt: skip
    return _GsplatStrategy(s, scene_scale, params, opts)


def resolve_train_settings(cfg: TrainConfig, device: str) -> tuple[str, str]:
    """(backend, strategy) for this device: gsplat + DefaultStrategy on CUDA when it builds."""
    from splatr_pipeline.splat.rasterize import has_gsplat, resolve_backend

    backend = resolve_backend(cfg.backend, device)
    if backend == "gsplat" and not device.startswith("cuda"):
        raise DeviceError("the gsplat backend needs device cuda")
    strategy = cfg.strategy
    if strategy == "auto":
        strategy = "default" if device.startswith("cuda") and has_gsplat(build=True) else "prune"
    if strategy not in STRATEGIES:
        raise ConfigError(f"unknown densification strategy {strategy!r}; known: {STRATEGIES}")
    if strategy in ("default", "mcmc") and not (
        device.startswith("cuda") and has_gsplat(build=True)
    ):
        raise DeviceError(f"strategy {strategy!r} needs CUDA and a working gsplat build")
    return backend, strategy


# ---------------------------------------------------------------------------------------------
# Trainer
# ---------------------------------------------------------------------------------------------


@dataclass
class TrainResult:
    gaussians: GaussianArrays
    metrics: dict[str, Any]
    history: list[dict[str, float]] = field(default_factory=list)


@contextmanager
def cpu_threads(n: int, device: str) -> Iterator[None]:
    """Temporarily limit torch's intra-op CPU threads (only on CPU, only when n > 0)."""
    import torch

    if n <= 0 or device.startswith("cuda"):
        yield
        return
    prev = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(prev)


def train_splat(
    points: np.ndarray,
    colors: np.ndarray,
    views: Views,
    cfg: TrainConfig,
    device: str = "cpu",
    progress: Any = None,
) -> TrainResult:
    """Initialise from a coloured point cloud (world metres, rgb in [0,1]) and fit ``views``."""
    with cpu_threads(cfg.cpu_threads, device):
        return _train_splat(points, colors, views, cfg, device, progress)


def _train_splat(
    points: np.ndarray,
    colors: np.ndarray,
    views: Views,
    cfg: TrainConfig,
    device: str,
    progress: Any,
) -> TrainResult:
    import torch

    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    backend, strategy_name = resolve_train_settings(cfg, device)
    train_ids, held_ids = split_holdout(len(views), cfg.holdout_every)
    if not train_ids:
        raise ConfigError("no training views")
    t_init = time.perf_counter()
    g0 = init_gaussians(points, colors, cfg, rng)
    params = params_from_arrays(g0, device)
    cam_centres = torch.linalg.inv(views.viewmats.double())[:, :3, 3]
    scene_scale = float((cam_centres - cam_centres.mean(0)).norm(dim=1).max()) * 1.1 or 1.0
    scene_scale = max(scene_scale, 0.5)
    lrs = {
        "means": cfg.lr_means * scene_scale,
        "scales": cfg.lr_scales,
        "quats": cfg.lr_quats,
        "opacities": cfg.lr_opacities,
        "sh0": cfg.lr_colors,
    }
    if "shN" in params:
        lrs["shN"] = cfg.lr_sh_rest
    optimizers = {
        k: torch.optim.Adam([{"params": [params[k]], "lr": lr, "name": k}], eps=1e-15)
        for k, lr in lrs.items()
    }
    strategy = _make_strategy(strategy_name, cfg, scene_scale, params, optimizers)
    gamma = 0.01 ** (1.0 / max(1, cfg.steps))
    init_s = time.perf_counter() - t_init

    history: list[dict[str, float]] = []
    train_s = 0.0
    seconds_to_target: float | None = None
    step_to_target: int | None = None
    tid = torch.as_tensor(train_ids, device=device)
    gen = torch.Generator(device="cpu").manual_seed(cfg.seed)
    done_steps = 0
    if device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    cuda = device.startswith("cuda")
    t0 = time.perf_counter()
    for step in range(cfg.steps):
        pick = tid[torch.randint(len(train_ids), (cfg.batch_size,), generator=gen).to(device)]
        degree = min(cfg.sh_degree, step // cfg.sh_every) if cfg.sh_every > 0 else cfg.sh_degree
        rgb, dep, _alpha, meta = render(
            params, views.viewmats[pick], views.Ks[pick], views.width, views.height, backend,
            cfg.near_plane, degree,
        )  # fmt: skip
        if isinstance(strategy, _GsplatStrategy):
            strategy.step_pre_backward(params, optimizers, step, meta)
        gt = views.rgb[pick]
        l1 = (rgb - gt).abs().mean()
        loss = (1 - cfg.ssim_lambda) * l1 + cfg.ssim_lambda * (1 - ssim(rgb, gt))
        if cfg.depth_weight > 0:
            gd = views.depth_m[pick]
            valid = (gd > 0).to(dep.dtype)  # masked mean without a host sync
            derr = ((dep - gd).abs() * valid).sum() / valid.sum().clamp_min(1.0)
            loss = loss + cfg.depth_weight * derr
        loss.backward()
        if isinstance(strategy, _GsplatStrategy):
            strategy.step_post_backward(
                params, optimizers, step, meta, optimizers["means"].param_groups[0]["lr"]
            )
        for opt in optimizers.values():
            opt.step()
            opt.zero_grad(set_to_none=True)
        if isinstance(strategy, _PruneStrategy):
            strategy.step_post_backward(params, optimizers, step)
        optimizers["means"].param_groups[0]["lr"] *= gamma
        done_steps = step + 1
        if progress is not None:
            progress.update(1)
        at_eval = bool(cfg.eval_every and held_ids and done_steps % cfg.eval_every == 0)
        # the GPU runs ahead of Python; the clock is read only at sync points
        if not cuda or at_eval or cfg.max_seconds or done_steps == cfg.steps:
            if cuda:
                torch.cuda.synchronize()
            now = time.perf_counter()
            train_s += now - t0
            t0 = now
        if at_eval:
            ev = evaluate(params, views, held_ids, backend)
            assert ev is not None
            history.append(
                {"step": done_steps, "train_s": train_s, "psnr_db": ev.psnr_db,
                 "n_gaussians": len(params["means"])}
            )  # fmt: skip
            if seconds_to_target is None and ev.psnr_db >= cfg.target_psnr:
                seconds_to_target, step_to_target = train_s, done_steps
            t0 = time.perf_counter()  # evaluation is off the clock
        if cfg.max_seconds and train_s >= cfg.max_seconds:
            break

    ev = evaluate(params, views, held_ids, backend)
    if ev is not None and seconds_to_target is None and ev.psnr_db >= cfg.target_psnr:
        seconds_to_target, step_to_target = train_s, done_steps
    tr_ev = evaluate(params, views, train_ids[:: max(1, len(train_ids) // 16)], backend)
    peak = torch.cuda.max_memory_allocated() / 2**20 if device.startswith("cuda") else None
    metrics: dict[str, Any] = {
        "heldout_psnr_db": ev.psnr_db if ev else None,
        "heldout_ssim": ev.ssim if ev else None,
        "heldout_depth_abs_err_m": ev.depth_abs_err_m if ev else None,
        "train_psnr_db": tr_ev.psnr_db if tr_ev else None,
        "n_heldout_views": len(held_ids),
        "n_train_views": len(train_ids),
        "n_gaussians_init": len(g0),
        "n_gaussians": len(params["means"]),
        "steps": done_steps,
        "train_seconds": train_s,
        "init_seconds": init_s,
        "seconds_to_target_psnr": seconds_to_target,
        "step_to_target_psnr": step_to_target,
        "target_psnr_db": cfg.target_psnr,
        "width": views.width,
        "height": views.height,
        "device": device,
        "backend": backend,
        "strategy": strategy_name,
        "sh_degree": cfg.sh_degree,
        "scene_scale_m": scene_scale,
        "peak_cuda_mem_mb": peak,
        "config": asdict(cfg),
    }
    return TrainResult(arrays_from_params(params), metrics, history)
