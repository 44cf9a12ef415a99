"""Parity and speed of our torch rasterizer against gsplat's CUDA rasterizer (GPU machine only).

Builds gsplat's extension (timed), renders the same random scene with both backends in
``RGB+ED`` mode, and compares images, expected depth, alphas and gradients of a random linear
loss w.r.t. every Gaussian parameter. Then times forward+backward of both backends at 224².
Prints one JSON object (and writes it to ``--out`` if given).

    python bench/splat_parity.py --out $OUT/parity.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def random_scene(n: int, width: int, height: int, n_cams: int, seed: int, device: str):
    import torch

    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g) * torch.tensor([1.0, 0.7, 0.6])
    quats = torch.randn(n, 4, generator=g)
    scales = torch.exp(torch.randn(n, 3, generator=g) * 0.4 - 3.3)
    opac = torch.rand(n, generator=g) * 0.9 + 0.05
    cols = torch.rand(n, 3, generator=g)
    f = (height / 2) / math.tan(math.radians(45))
    K = torch.tensor([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
    vms = []
    for c in range(n_cams):
        a = 0.3 * c
        R = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
        vm = torch.eye(4)
        vm[:3, :3] = R
        vm[:3, 3] = torch.tensor([0.1 * c, -0.05 * c, 3.0])
        vms.append(vm)
    out = [means, quats, scales, opac, cols, torch.stack(vms), K[None].repeat(n_cams, 1, 1)]
    return [t.to(device) for t in out]


def compare(n: int, width: int, height: int, n_cams: int, seed: int) -> dict:
    import torch

    from splatr_pipeline.splat.rasterize import rasterization

    base = random_scene(n, width, height, n_cams, seed, "cuda")
    g = torch.Generator(device="cuda").manual_seed(seed + 1)
    wts = torch.rand(n_cams, height, width, 5, device="cuda", generator=g)
    res = {}
    for backend in ("torch", "gsplat"):
        params = [t.clone().requires_grad_(True) for t in base[:5]]
        rc, ra, _ = rasterization(
            *params, base[5], base[6], width, height, render_mode="RGB+ED", backend=backend
        )
        loss = (rc[..., :3] * wts[..., :3]).sum() + (rc[..., 3] * wts[..., 3]).sum() * 0.1
        loss = loss + (ra[..., 0] * wts[..., 4]).sum()
        grads = torch.autograd.grad(loss, params)
        res[backend] = (rc.detach(), ra.detach(), [gr.detach() for gr in grads])
    (c1, a1, g1), (c2, a2, g2) = res["torch"], res["gsplat"]
    mask = (a2[..., 0] > 0.5) & (a1[..., 0] > 0.5)
    names = ("means", "quats", "scales", "opacities", "colors")
    cos = {
        k: float(torch.nn.functional.cosine_similarity(x.flatten(), y.flatten(), dim=0))
        for k, x, y in zip(names, g1, g2)
    }
    rel = {k: float((x - y).norm() / y.norm().clamp_min(1e-20)) for k, x, y in zip(names, g1, g2)}
    return {
        "n_gaussians": n,
        "width": width,
        "height": height,
        "n_cameras": n_cams,
        "rgb_max_abs_diff": float((c1[..., :3] - c2[..., :3]).abs().max()),
        "alpha_max_abs_diff": float((a1 - a2).abs().max()),
        "depth_max_abs_diff_alpha_gt_0.5_m": float((c1[..., 3] - c2[..., 3]).abs()[mask].max()),
        "depth_max_abs_diff_all_m": float((c1[..., 3] - c2[..., 3]).abs().max()),
        "depth_range_m": [float(c2[..., 3][mask].min()), float(c2[..., 3][mask].max())],
        "grad_cosine": cos,
        "grad_rel_err": rel,
    }


def time_backend(backend: str, n: int, size: int, reps: int = 20) -> dict:
    import torch

    from splatr_pipeline.splat.rasterize import rasterization

    base = random_scene(n, size, size, 1, 7, "cuda")
    params = [t.clone().requires_grad_(True) for t in base[:5]]

    def step():
        rc, ra, _ = rasterization(
            *params, base[5], base[6], size, size, render_mode="RGB+ED", backend=backend
        )
        (rc.sum() + ra.sum()).backward()

    for _ in range(3):
        step()
    torch.cuda.synchronize()
    torch.cuda.reset_peak_memory_stats()
    fw, fb = [], []
    for _ in range(reps):
        s, m, e = (torch.cuda.Event(enable_timing=True) for _ in range(3))
        s.record()
        with torch.no_grad():
            rasterization(
                *params, base[5], base[6], size, size, render_mode="RGB+ED", backend=backend
            )
        m.record()
        step()
        e.record()
        torch.cuda.synchronize()
        fw.append(s.elapsed_time(m))
        fb.append(m.elapsed_time(e))
    fw.sort()
    fb.sort()
    return {
        "backend": backend,
        "n_gaussians": n,
        "size": size,
        "forward_ms_median": fw[len(fw) // 2],
        "fwd_bwd_ms_median": fb[len(fb) // 2],
        "peak_mem_mb": torch.cuda.max_memory_allocated() / 2**20,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    import torch

    info: dict = {
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "device": torch.cuda.get_device_name(0),
        "env": {k: os.environ.get(k) for k in ("TORCH_CUDA_ARCH_LIST", "MAX_JOBS")},
    }
    t0 = time.time()
    try:
        import gsplat
        from gsplat.cuda._backend import _C

        info["gsplat"] = gsplat.__version__
        info["gsplat_built"] = _C is not None
    except Exception as e:
        info["gsplat_built"] = False
        info["gsplat_error"] = f"{type(e).__name__}: {e}"
    info["gsplat_build_s"] = time.time() - t0
    if info["gsplat_built"]:
        info["parity"] = [compare(2000, 100, 75, 2, 0), compare(300, 64, 48, 1, 3)]
    sizes = [(20_000, 224), (100_000, 224)]
    info["timing"] = [time_backend("torch", n, s) for n, s in sizes]
    if info["gsplat_built"]:
        info["timing"] += [time_backend("gsplat", n, s) for n, s in sizes]
    text = json.dumps(info, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
