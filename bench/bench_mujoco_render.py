"""Benchmark the embedded MuJoCo world: room build time, episode generation, and the render cost
of one 224x224 RGB+depth(+segmentation) frame along a random walk. Prints JSON (medians).

    python bench/bench_mujoco_render.py [--rooms livingroom,kitchen,study,tiny] [--frames 60]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--rooms", default="livingroom,kitchen,study,tiny")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--size", type=int, default=224)
    args = ap.parse_args()

    from recorders.mujoco_world import MujocoWorld, episode_spec, gl, probe
    from recorders.mujoco_world.world import get_room
    from recorders.protocol import WorldSettings
    from splatr_data.types import Action, ActionKind

    ok, why = probe()
    out: dict = {
        "bench": "mujoco_render",
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "gl_backend": gl.selected_backend(),
        "probe": why,
        "size": args.size,
        "rooms": {},
    }
    if not ok:
        print(json.dumps(out, indent=2))
        return
    settings = WorldSettings(width=args.size, height=args.size, with_segmentation=True)
    world = MujocoWorld(settings)
    rng = np.random.default_rng(0)
    kinds = [
        ActionKind.MOVE_AHEAD,
        ActionKind.ROTATE_LEFT,
        ActionKind.ROTATE_RIGHT,
        ActionKind.LOOK_DOWN,
        ActionKind.LOOK_UP,
        ActionKind.MOVE_BACK,
    ]
    for name in args.rooms.split(","):
        t0 = time.perf_counter()
        room = get_room(name)
        build_s = time.perf_counter() - t0
        spec = episode_spec(f"{name}__dev__0")
        t0 = time.perf_counter()
        world.reset(spec, "walkthrough")
        gen_s = time.perf_counter() - t0
        rgbd, seg, step = [], [], []
        for _ in range(args.frames):
            t = time.perf_counter()
            world.step(Action(kinds[int(rng.integers(len(kinds)))]))
            step.append(time.perf_counter() - t)
            t = time.perf_counter()
            world.observe()
            rgbd.append(time.perf_counter() - t)
            t = time.perf_counter()
            world.segmentation()
            seg.append(time.perf_counter() - t)
        ms = lambda xs: round(1000 * statistics.median(xs), 2)  # noqa: E731
        out["rooms"][name] = {
            "build_s": round(build_s, 2),
            "mesh_vertices": int(room.model.nmeshvert),
            "bodies": int(room.model.nbody),
            "episode_generation_s": round(gen_s, 2),
            "rgb_depth_ms_median": ms(rgbd),
            "segmentation_ms_median": ms(seg),
            "frame_rgb_depth_seg_ms_median": ms([a + b for a, b in zip(rgbd, seg)]),
            "move_or_turn_step_ms_median": ms(step),
            "frames": args.frames,
        }
    world.close()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
