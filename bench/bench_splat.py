"""Goal-splat benchmark on recorded episodes: time to a held-out PSNR, final PSNR, size, speed.

For each walkthrough recording: fuse the point cloud (SplatR voxels), train with a preset,
report held-out PSNR/SSIM/depth error, seconds to reach ``--target`` dB (evaluations excluded
from the clock), Gaussians, peak GPU memory, and render ms/frame at the recording's resolution.
``--scaling`` adds, on the first room: time vs number of walkthrough frames, and time per step vs
Gaussian count (init voxel size, no densification). ``--png`` writes a held-out walkthrough
frame beside its render. ``--variant NAME:FIELD=VALUE,...`` (repeatable) trains every room once
per variant of the preset (values as JSON), e.g. a sweep of SH degree and depth weight; the point
clouds are fused once per room. Prints one JSON object (and writes it to ``--out``).

    python bench/bench_splat.py --walkthrough EP/walkthrough --preset demo --device cpu
    python bench/bench_splat.py --walkthrough A/walkthrough B/walkthrough --unshuffle A/unshuffle \
        --preset full --device cuda --scaling --out $OUT/bench.json
    python bench/bench_splat.py --walkthrough A/walkthrough --preset full --device cuda \
        --variant base: --variant sh3:sh_degree=3 --variant sh3d1:sh_degree=3,depth_weight=1.0
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from splatr_data.recording import RecordingReader
from splatr_pipeline.splat.pointcloud import fuse_frames
from splatr_pipeline.splat.train import (
    preset,
    split_holdout,
    train_splat,
    views_from_arrays,
)

_LOADED: dict[Path, tuple] = {}


def load(rec_dir: Path):
    """(reader, rgb, depth, poses), read once per recording."""
    if rec_dir not in _LOADED:
        rec = RecordingReader(rec_dir)
        _LOADED[rec_dir] = (rec, rec.rgb_all(), rec.depth_m_all(), rec.poses())
    return _LOADED[rec_dir]


_FUSED: dict[Path, tuple] = {}


def fuse(rec, rgb, dep, poses) -> tuple[np.ndarray, np.ndarray, float]:
    """The walkthrough point cloud and the seconds its (first) fusion took, fused once per room."""
    key = Path(rec.path)
    if key not in _FUSED:
        t0 = time.perf_counter()
        p, c, _ = fuse_frames(zip(rgb, dep, poses), rec.intrinsics)
        _FUSED[key] = (p, c, time.perf_counter() - t0)
    return _FUSED[key]


def parse_variant(text: str) -> tuple[str, dict]:
    """``NAME:FIELD=VALUE,FIELD=VALUE`` -> (name, overrides); values parsed as JSON if they can be."""
    name, _, body = text.partition(":")
    over: dict = {}
    for item in filter(None, body.split(",")):
        key, _, raw = item.partition("=")
        try:
            over[key] = json.loads(raw)
        except json.JSONDecodeError:
            over[key] = raw
    return name or "preset", over


def render_ms(g, poses, K, width, height, device, backend, reps: int = 3) -> dict:
    """Median ms per frame rendering every pose one at a time (RGB+ED, no grad)."""
    import torch

    from splatr_pipeline.splat.train import params_from_arrays, render

    if not device.startswith("cuda"):
        torch.set_num_threads(1)  # see TrainConfig.cpu_threads
    params = params_from_arrays(g, device)
    vm = torch.linalg.inv(torch.as_tensor(poses, dtype=torch.float64)).float().to(device)
    Ks = torch.as_tensor(K, dtype=torch.float32, device=device)[None]
    times = []
    with torch.no_grad():
        for r in range(reps + 1):
            for i in range(len(vm)):
                if device.startswith("cuda"):
                    torch.cuda.synchronize()
                t0 = time.perf_counter()
                render(params, vm[i : i + 1], Ks, width, height, backend)
                if device.startswith("cuda"):
                    torch.cuda.synchronize()
                if r:
                    times.append(1000 * (time.perf_counter() - t0))
    return {"render_ms_per_frame_median": statistics.median(times), "n_render_frames": len(vm)}


def write_png(path: Path, g, rec, rgb, poses, cfg, device, backend) -> None:
    """A held-out walkthrough frame (left) beside the splat's render at its pose (right)."""
    from PIL import Image

    from splatr_pipeline.splat.stages import render_goal_arrays

    _, held = split_holdout(len(rgb), cfg.holdout_every)
    i = held[len(held) // 2] if held else 0
    K = rec.intrinsics
    r, d, a = render_goal_arrays(g, poses[i : i + 1], K.K, K.width, K.height, device, backend)
    dvis = np.clip(d[0] / max(1e-6, float(np.percentile(d[0], 99))), 0, 1)
    dimg = (np.stack([dvis] * 3, -1) * 255).astype(np.uint8)
    strip = np.concatenate([rgb[i], r[0], dimg], axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(strip).resize((strip.shape[1] * 2, strip.shape[0] * 2), Image.NEAREST).save(
        path
    )


def run_room(rec_dir: Path, cfg, device: str, unshuffle: Path | None, png: Path | None) -> dict:
    rec, rgb, dep, poses = load(rec_dir)
    pts, cols, fuse_s = fuse(rec, rgb, dep, poses)
    views = views_from_arrays(rgb, dep, poses, rec.intrinsics.K, cfg.width, device)
    res = train_splat(pts, cols, views, cfg, device)
    m = res.metrics
    out = {
        "recording": str(rec_dir),
        "n_frames": len(rec),
        "n_points": len(pts),
        "pointcloud_seconds": fuse_s,
        **{k: v for k, v in m.items() if k != "config"},
        "history": res.history,
    }
    K = rec.intrinsics
    rposes = poses
    if unshuffle is not None:
        rposes = RecordingReader(unshuffle).poses()
    n_r = 40 if device.startswith("cuda") else 6
    reps = 3 if device.startswith("cuda") else 1
    out.update(render_ms(res.gaussians, rposes[:n_r], K.K, K.width, K.height, device,
                         m["backend"], reps))  # fmt: skip
    if png is not None:
        write_png(png, res.gaussians, rec, rgb, poses, cfg, device, m["backend"])
        out["png"] = str(png)
    return out


def scaling(rec_dir: Path, cfg, device: str) -> dict:
    rec, rgb, dep, poses = load(rec_dir)
    pts, cols, _ = fuse(rec, rgb, dep, poses)
    frames = []
    for frac in (0.25, 0.5, 1.0):
        n = max(8, int(len(rec) * frac))
        v = views_from_arrays(rgb[:n], dep[:n], poses[:n], rec.intrinsics.K, cfg.width, device)
        c = replace(cfg, eval_every=0, steps=min(cfg.steps, 1000))
        m = train_splat(pts, cols, v, c, device).metrics
        frames.append({"n_frames": n, "steps": m["steps"], "train_seconds": m["train_seconds"],
                       "heldout_psnr_db": m["heldout_psnr_db"], "n_gaussians": m["n_gaussians"]})  # fmt: skip
    gauss = []
    v = views_from_arrays(rgb, dep, poses, rec.intrinsics.K, cfg.width, device)
    for vox in (0.05, 0.03, 0.018):
        c = replace(cfg, eval_every=0, steps=min(cfg.steps, 300), init_voxel_m=vox,
                    strategy="none", max_init_gaussians=0)  # fmt: skip
        m = train_splat(pts, cols, v, c, device).metrics
        gauss.append({"init_voxel_m": vox, "n_gaussians": m["n_gaussians"], "steps": m["steps"],
                      "ms_per_step": 1000 * m["train_seconds"] / max(1, m["steps"]),
                      "heldout_psnr_db": m["heldout_psnr_db"],
                      "peak_cuda_mem_mb": m["peak_cuda_mem_mb"]})  # fmt: skip
    return {"vs_frames": frames, "vs_gaussians": gauss}


def save(info: dict, out: Path | None) -> str:
    """Write the results so far (a run cut short still leaves its finished rooms)."""
    text = json.dumps(info, indent=1, default=float)
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return text


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--walkthrough", type=Path, nargs="+", required=True)
    ap.add_argument("--unshuffle", type=Path, help="render-time poses (first room)")
    ap.add_argument("--preset", default="demo")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--steps", type=int)
    ap.add_argument("--backend")
    ap.add_argument("--eval-every", type=int)
    ap.add_argument("--scaling", action="store_true")
    ap.add_argument("--torch-compare-steps", type=int, default=0,
                    help="also train the first room with the torch backend for this many steps")  # fmt: skip
    ap.add_argument("--png", type=Path)
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:FIELD=VALUE,...")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    import torch

    over = {}
    if args.steps is not None:
        over["steps"] = args.steps
    if args.backend:
        over["backend"] = args.backend
    if args.eval_every is not None:
        over["eval_every"] = args.eval_every
    cfg = preset(args.preset, **over)
    info: dict = {
        "preset": args.preset,
        "device": args.device,
        "device_name": torch.cuda.get_device_name(0)
        if args.device == "cuda"
        else platform.processor() or platform.machine(),
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "rooms": [],
    }
    t0 = time.perf_counter()
    from splatr_pipeline.splat.train import resolve_train_settings

    resolve_train_settings(cfg, args.device)  # builds gsplat once, outside the timings
    info["setup_seconds"] = time.perf_counter() - t0
    variants = [parse_variant(v) for v in args.variant] or [("preset", {})]
    for name, over_v in variants:
        vcfg = replace(cfg, **over_v)
        for k, w in enumerate(args.walkthrough):
            un = args.unshuffle if k == 0 else None
            png = args.png if k == 0 and name == variants[0][0] else None
            room = run_room(w, vcfg, args.device, un, png)
            room.update(variant=name, overrides=over_v)
            info["rooms"].append(room)
            print(json.dumps({key: room[key] for key in (
                "variant", "recording", "heldout_psnr_db", "train_psnr_db", "train_seconds",
                "seconds_to_target_psnr", "n_gaussians", "render_ms_per_frame_median")}),
                flush=True)  # fmt: skip
            save(info, args.out)
    if args.scaling:
        info["scaling"] = scaling(args.walkthrough[0], cfg, args.device)
        save(info, args.out)
    if args.torch_compare_steps:
        c = replace(cfg, backend="torch", steps=args.torch_compare_steps, eval_every=0)
        r = run_room(args.walkthrough[0], c, args.device, None, None)
        r.pop("history", None)
        info["torch_backend_compare"] = r
        save(info, args.out)
    rooms = info["rooms"]
    info["summary"] = {
        "median_train_seconds": statistics.median(r["train_seconds"] for r in rooms),
        "median_heldout_psnr_db": statistics.median(r["heldout_psnr_db"] for r in rooms),
        "median_seconds_to_target": statistics.median(
            r["seconds_to_target_psnr"] if r["seconds_to_target_psnr"] is not None else float("inf")
            for r in rooms
        ),
    }
    if info["summary"]["median_seconds_to_target"] == float("inf"):
        info["summary"]["median_seconds_to_target"] = None
    text = save(info, args.out)
    print(text)


if __name__ == "__main__":
    main()
