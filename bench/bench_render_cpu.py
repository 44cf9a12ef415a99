"""CPU render benchmark: the torch rasterizer vs the forward-only numba one (no-grad goal renders).

Median ms per frame (one camera per call, RGB+ED, the render stage's near plane) at ``--width``²
on (a) random scenes of ``--sizes`` Gaussians and (b) real room splats: every ``--room``
walkthrough recording is fused into a point cloud (SplatR voxels) and initialised as a splat
(one Gaussian per ``--init-voxel`` voxel, as the splat stage does before training), rendered at
its unshuffle poses when the recording has them (else the walkthrough's); ``--splat PLY:REC``
adds a trained splat rendered at the poses of recording REC. Also reports the parity of the two
backends on the frames both rendered (max |difference| of RGB, alpha and depth where alpha >
1e-3, and the fraction of pixels differing by more than 1e-4); the speed-up is taken on those
frames too. CPU times (this process) beside wall times: on a CPU shared with
other jobs the one-thread CPU time is what a free core would take. Prints one JSON object (and
writes it to ``--out``).

    python bench/bench_render_cpu.py
    python bench/bench_render_cpu.py --sizes 20000 100000 --room .cache/splat_bench/rooms/*/walkthrough
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_ROOMS = sorted((ROOT / ".cache" / "splat_bench" / "rooms").glob("*/walkthrough"))


def random_scene(n: int, width: int, seed: int = 0):
    """n Gaussians filling a 4 m cube 1–5 m in front of one camera (a 90° pinhole)."""
    import torch

    g = torch.Generator().manual_seed(seed)
    means = (torch.rand(n, 3, generator=g) - 0.5) * 4.0 + torch.tensor([0.0, 0.0, 3.0])
    quats = torch.randn(n, 4, generator=g)
    scales = torch.rand(n, 3, generator=g) * 0.03 + 0.005
    opac = torch.rand(n, generator=g) * 0.9 + 0.05
    cols = torch.rand(n, 3, generator=g)
    f = width / 2 / math.tan(math.radians(45))
    K = torch.tensor([[f, 0, width / 2], [0, f, width / 2], [0, 0, 1.0]])
    return (means, quats, scales, opac, cols), torch.eye(4)[None], K


def time_backend(gauss, vms, K, width, height, backend, n_frames, reps=1) -> tuple:
    """Median wall and CPU (this process) ms per frame over the first ``n_frames`` cameras
    (after one warm-up render), and the renders."""
    import torch

    from splatr_pipeline.splat.rasterize import rasterization

    kw = {"render_mode": "RGB+ED", "near_plane": 0.05, "backend": backend}
    with torch.no_grad():
        rasterization(*gauss, vms[:1], K[None], width, height, **kw)  # warm-up (JIT, caches)
        times, cpu, outs = [], [], []
        for r in range(reps):
            for i in range(min(n_frames, len(vms))):
                t0, c0 = time.perf_counter(), time.process_time()
                rc, ra, _ = rasterization(*gauss, vms[i : i + 1], K[None], width, height, **kw)
                times.append(1000 * (time.perf_counter() - t0))
                cpu.append(1000 * (time.process_time() - c0))
                if r == 0:
                    outs.append((rc[0], ra[0, ..., 0]))
    return statistics.median(times), statistics.median(cpu), outs


def parity(a: list, b: list) -> dict:
    """Differences between two backends' renders of the same frames."""
    rgb = max(float((x[0][..., :3] - y[0][..., :3]).abs().max()) for x, y in zip(a, b))
    alpha = max(float((x[1] - y[1]).abs().max()) for x, y in zip(a, b))
    depth = max(
        float(((x[0][..., 3] - y[0][..., 3]).abs() * (y[1] > 1e-3)).max()) for x, y in zip(a, b)
    )
    bad = sum(
        int(((x[0] - y[0]).abs().amax(-1) > 1e-4).logical_or((x[1] - y[1]).abs() > 1e-4).sum())
        for x, y in zip(a, b)
    )
    n_pix = sum(x[1].numel() for x in a)
    return {"max_abs_rgb": rgb, "max_abs_alpha": alpha, "max_abs_depth_m_alpha_gt_1e-3": depth,
            "frac_pixels_over_1e-4": bad / n_pix}  # fmt: skip


def compare(gauss, vms, K, width, height, args) -> dict:
    import torch

    n_t = min(args.torch_frames, len(vms))
    t_ms, t_cpu, t_out = time_backend(gauss, vms, K, width, height, "torch", n_t)
    n_ms, n_cpu, n_out = time_backend(gauss, vms, K, width, height, "numba", args.frames,
                                      args.reps)  # fmt: skip
    out = {"n_gaussians": len(gauss[0]), "torch_ms_median": t_ms, "torch_frames": n_t,
           "numba_ms_median": n_ms, "numba_frames": min(args.frames, len(vms)),
           "torch_cpu_ms_median": t_cpu, "numba_cpu_ms_median": n_cpu}  # fmt: skip
    # speed-up on the frames both rendered (frames differ in cost)
    s_ms, s_cpu, _ = time_backend(gauss, vms, K, width, height, "numba", n_t, args.reps)
    out.update({"numba_ms_median_torch_frames": s_ms, "speedup": t_ms / s_ms,
                "speedup_cpu": t_cpu / s_cpu})  # fmt: skip
    if args.numba_one_thread:
        import numba

        prev = numba.get_num_threads()
        numba.set_num_threads(1)
        w1, c1, _ = time_backend(gauss, vms, K, width, height, "numba", args.frames, args.reps)
        out["numba_1thread_ms_median"], out["numba_1thread_cpu_ms_median"] = w1, c1
        numba.set_num_threads(prev)
    out["parity_vs_torch"] = parity(n_out[:n_t], t_out)
    out["mean_alpha"] = float(torch.stack([o[1] for o in n_out]).mean())
    return out


def room_splat(rec_dir: Path, init_voxel_m: float):
    """A pointcloud-initialised splat of a recorded room (the splat stage's init, no training)."""
    from splatr_data.recording import RecordingReader
    from splatr_pipeline.splat.pointcloud import fuse_frames
    from splatr_pipeline.splat.train import TrainConfig, init_gaussians

    rec = RecordingReader(rec_dir)
    poses = rec.poses()
    pts, cols, _ = fuse_frames(
        ((rec.rgb(i), rec.depth_m(i), poses[i]) for i in range(len(rec))), rec.intrinsics
    )
    cfg = TrainConfig(init_voxel_m=init_voxel_m, max_init_gaussians=0)
    return init_gaussians(pts, cols, cfg, np.random.default_rng(0)), rec


def tensors(g):
    import torch

    from splatr_pipeline.splat.train import SH_C0

    t = torch.from_numpy
    return (t(g.means), t(g.quats_wxyz), torch.exp(t(g.log_scales)),
            torch.sigmoid(t(g.opacity_logit)), torch.clamp_min(0.5 + SH_C0 * t(g.f_dc), 0.0))  # fmt: skip


def render_poses(src) -> tuple:
    """World-to-camera matrices of about 24 poses spread over a recording, K, width, height."""
    import torch

    poses = src.poses()[:: max(1, len(src) // 24)]
    vms = torch.linalg.inv(torch.as_tensor(poses, dtype=torch.float64)).float()
    K = torch.as_tensor(src.intrinsics.K, dtype=torch.float32)
    return vms, K, src.intrinsics.width, src.intrinsics.height


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="*", default=[20_000, 100_000, 300_000])
    ap.add_argument("--width", type=int, default=224)
    ap.add_argument("--room", type=Path, nargs="*", default=DEFAULT_ROOMS[:1])
    ap.add_argument("--init-voxel", type=float, default=0.018, help="m; TrainConfig's default")
    ap.add_argument("--splat", nargs="*", default=[], help="PLY:RECORDING pairs (trained splats)")
    ap.add_argument("--frames", type=int, default=24, help="numba frames per scene")
    ap.add_argument("--torch-frames", type=int, default=3, help="torch frames per scene (slow)")
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--torch-threads", type=int, default=1, help="RenderConfig.cpu_threads")
    ap.add_argument("--numba-one-thread", action="store_true", help="also time numba on 1 thread")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    import numba
    import torch

    from splatr_data.recording import RecordingReader
    from splatr_pipeline.splat.ply import read_ply

    torch.set_num_threads(args.torch_threads)
    info: dict = {
        "machine": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_avg_1m_start": os.getloadavg()[0],
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "numba": numba.__version__,
        "numba_threads": None,  # read after the first render (reading it launches the threads)
        "numba_threading_layer": None,
        "width": args.width,
        "random": [],
        "rooms": [],
    }
    t0 = time.perf_counter()
    gauss, vm, K = random_scene(64, 32)
    time_backend(gauss, vm, K, 32, 32, "numba", 1)
    info["numba_first_call_seconds"] = time.perf_counter() - t0  # compile or load the disk cache
    info["numba_threading_layer"] = numba.threading_layer()
    info["numba_threads"] = numba.get_num_threads()
    for n in args.sizes:
        gauss, vm, K = random_scene(n, args.width)
        r = {"scene": f"random {n}", **compare(gauss, vm, K, args.width, args.width, args)}
        info["random"].append(r)
        print(json.dumps({k: r[k] for k in ("scene", "torch_ms_median", "numba_ms_median")}),
              file=sys.stderr, flush=True)  # fmt: skip
    for rec_dir in args.room:
        g, rec = room_splat(rec_dir, args.init_voxel)
        un = rec_dir.parent / "unshuffle"
        which = "unshuffle" if (un / "recording.json").is_file() else "walkthrough"
        vms, K, w, h = render_poses(RecordingReader(un) if which == "unshuffle" else rec)
        r = {"scene": f"{rec_dir.parent.name} pointcloud init ({args.init_voxel} m voxels), "
                      f"{which} poses", **compare(tensors(g), vms, K, w, h, args)}  # fmt: skip
        info["rooms"].append(r)
        print(json.dumps({k: r[k] for k in ("scene", "n_gaussians", "torch_ms_median",
                                             "numba_ms_median")}), file=sys.stderr, flush=True)  # fmt: skip
    for spec in args.splat:
        ply, rec_path = spec.split(":", 1)
        vms, K, w, h = render_poses(RecordingReader(Path(rec_path)))
        r = {"scene": f"trained {ply} at {rec_path} poses",
             **compare(tensors(read_ply(Path(ply))), vms, K, w, h, args)}  # fmt: skip
        info["rooms"].append(r)
    info["load_avg_1m_end"] = os.getloadavg()[0]
    text = json.dumps(info, indent=1)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
