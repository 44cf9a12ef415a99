"""Throughput of ``splatr record`` in the embedded world; prints JSON.

Records the given episodes (both stages) into a fresh dataset through
:func:`recorders.record.record_episode`, and reports frames per second at the spec's resolution
(224 x 224 by default), the share of wall time spent in the simulator (reset, step, render,
ground truth), in IO (writing the recording) and in the agent (mapping, planning), and the wall
time of each episode. The world's room build (once per room) is timed separately.

    python bench/bench_record.py [--episodes livingroom__dev__0,kitchen__dev__0] \\
        [--budget official] [--segmentation] [--grid docs/world/walkthrough_grid.png]

``--grid`` also writes a PNG grid of walkthrough frames of the first episode.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def frame_grid(reader, path: Path, cols: int = 6, rows: int = 4, tile: int = 224) -> Path:
    """A PNG of ``cols x rows`` frames evenly spaced over a recording, with step labels."""
    from PIL import Image, ImageDraw

    n = len(reader)
    k = min(cols * rows, n)
    idx = [round(i * (n - 1) / max(k - 1, 1)) for i in range(k)]
    img = Image.new("RGB", (cols * tile, rows * tile), (0, 0, 0))
    draw = ImageDraw.Draw(img)
    for j, i in enumerate(idx):
        f = reader[i]
        im = Image.fromarray(f.rgb).resize((tile, tile))
        x, y = (j % cols) * tile, (j // cols) * tile
        img.paste(im, (x, y))
        label = f"step {f.step}" + (f" {f.action.kind.value}" if f.action else " start")
        draw.rectangle((x, y, x + 7 * len(label) + 6, y + 14), fill=(0, 0, 0))
        draw.text((x + 3, y + 1), label, fill=(255, 255, 255))
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path, optimize=True)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--episodes", default="livingroom__dev__0,kitchen__dev__0,study__dev__0")
    ap.add_argument("--budget", default="official", choices=["official", "splatr"])
    ap.add_argument("--segmentation", action="store_true")
    ap.add_argument(
        "--sync-io", action="store_true", help="write frames in the loop, not in a worker thread"
    )
    ap.add_argument(
        "--per-episode",
        action="store_true",
        help="complete each episode before the next starts (no overlap of the last stage's close)",
    )
    ap.add_argument("--out", type=Path, default=None, help="dataset folder (default: temporary)")
    ap.add_argument(
        "--grid", type=Path, default=None, help="write a PNG grid of walkthrough frames"
    )
    args = ap.parse_args()

    from recorders.episodes import resolve_episodes
    from recorders.mujoco_world import MujocoWorld, probe
    from recorders.protocol import WorldSettings
    from recorders.record import PendingStages, record_episode
    from splatr_data.dataset import Dataset
    from splatr_data.types import StepBudget

    specs = resolve_episodes("mujoco", args.episodes, StepBudget.named(args.budget))
    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_record_")
        out = Path(tmp.name) / "ds"
    else:
        out = args.out
    ds = Dataset.create(out, exist_ok=True)
    s0 = specs[0]
    world = MujocoWorld(
        WorldSettings(
            width=s0.width,
            height=s0.height,
            vfov_deg=s0.vfov_deg,
            with_segmentation=args.segmentation,
        )
    )
    build_s = {}
    results = []
    pending = None if args.per_episode else PendingStages()
    t_loop = 0.0
    for spec in specs:
        if spec.room not in build_s:
            t = time.perf_counter()
            world.episode(spec)  # builds the room and generates the episode (not recording)
            build_s[spec.room] = time.perf_counter() - t
        t = time.perf_counter()
        results.append(
            record_episode(
                world, spec, ds, overwrite=True, background_io=not args.sync_io, pending=pending
            )
        )
        t_loop += time.perf_counter() - t
    if pending is not None:
        t = time.perf_counter()
        pending.wait()  # the last stages' recordings finish closing; counted as IO of them
        t_loop += time.perf_counter() - t
    rows = []
    for spec, res in zip(specs, results):
        tot = res.totals()
        rows.append(
            {
                "episode_id": spec.episode_id,
                "frames": res.frames,
                "frames_per_stage": {k: v.frames for k, v in res.stages.items()},
                "covered_before_budget": {k: v.finished for k, v in res.stages.items()},
                "wall_s": res.wall_s,
                "frames_per_s": res.frames / res.wall_s,
                "sim_s": tot["sim_s"],
                "io_s": tot["io_s"],
                "io_busy_s": tot["io_busy_s"],
                "agent_s": tot["agent_s"],
                "sim_share_of_sim_plus_io": tot["sim_s"] / (tot["sim_s"] + tot["io_s"]),
                "shares_of_wall": {k: tot[k] / res.wall_s for k in ("sim_s", "io_s", "agent_s")},
            }
        )
    world.close()
    if args.grid is not None:
        frame_grid(ds.episode(specs[0].episode_id).open_recording("walkthrough"), args.grid)
    frames = sum(r["frames"] for r in rows)
    wall = t_loop
    sim = sum(r["sim_s"] for r in rows)
    io = sum(r["io_s"] for r in rows)
    agent = sum(r["agent_s"] for r in rows)
    io_busy = sum(r["io_busy_s"] for r in rows)
    print(
        json.dumps(
            {
                "bench": "record",
                "world": "mujoco",
                "probe": probe()[1],
                "cpus": os.cpu_count(),
                "resolution": [s0.width, s0.height],
                "budget": args.budget,
                "segmentation": args.segmentation,
                "background_io": not args.sync_io,
                "pipelined_episodes": pending is not None,
                "wall_s": wall,
                "episodes": len(rows),
                "frames": frames,
                "frames_per_s": frames / wall,
                "median_episode_frames_per_s": statistics.median(r["frames_per_s"] for r in rows),
                "median_episode_wall_s": statistics.median(r["wall_s"] for r in rows),
                "sim_share_of_sim_plus_io": sim / (sim + io),
                "shares_of_wall": {"sim": sim / wall, "io": io / wall, "agent": agent / wall},
                "io_worker_busy_share_of_wall": io_busy / wall,
                "room_build_and_episode_generation_s": build_s,
                "per_episode": rows,
            },
            indent=2,
        )
    )
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
