"""Exploration coverage of the explorer in the embedded world; prints JSON.

For each dev episode the walkthrough stage is explored once per step budget (default 250 =
official and 1000 = SplatR's), with the explorer settings ``splatr record`` uses for that budget,
and two shares are scored with simulator ground truth (here in the bench only; the agent never
sees it):

- ``floor``: share of the room's free floor (5 cm cells inside the room, not under a furniture
  footprint) on which the agent's depth points have landed (its map's floor layer);
- ``objects``: share of movable (pickupable) objects seen with at least ``--min-pixels`` pixels
  in one frame, from the instance segmentation.

    python bench/bench_exploration.py --episodes livingroom__dev__0-3,kitchen__dev__0-2,... \\
        [--checkpoints 250,1000] [--min-pixels 20]
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

DEFAULT_EPISODES = (
    "livingroom__dev__0-3,kitchen__dev__0-2,study__dev__0-2"  # 10 dev episodes over 3 rooms
)


def gt_free_floor(world, m) -> np.ndarray:
    """Ground truth: cells of map ``m`` inside the room and outside every furniture footprint."""
    xmin, ymin, xmax, ymax = world.room_bounds()
    iy, ix = np.mgrid[0 : m.shape[0], 0 : m.shape[1]]
    x = m.origin_xy[0] + (ix + 0.5) * m.resolution_m
    y = m.origin_xy[1] + (iy + 0.5) * m.resolution_m
    free = (x > xmin) & (x < xmax) & (y > ymin) & (y < ymax)
    for f in np.asarray(world.room.footprints).reshape(-1, 4):
        free &= ~((x >= f[0]) & (x <= f[2]) & (y >= f[1]) & (y <= f[3]))
    return free


def run_episode(world, spec, checkpoints: list[int], min_pixels: int) -> dict:
    """One exploration per step budget in ``checkpoints`` (as ``splatr record`` would run it,
    with ``ExplorerConfig.for_budget``), each scored when it ends."""
    from recorders.agent import Explorer, ExplorerConfig

    out = {"episode_id": spec.episode_id, "room": spec.room}
    for cp in sorted(checkpoints):
        obs = world.reset(spec, "walkthrough")
        movable = {o.name for o in world.object_states() if o.pickupable}
        names = world.segmentation_names()
        best_px: dict[str, int] = {}

        def look(seg: np.ndarray, names=names, movable=movable, best_px=best_px) -> None:
            ids, counts = np.unique(seg, return_counts=True)
            for i, c in zip(ids.tolist(), counts.tolist()):
                n = names.get(int(i))
                if n in movable and c > best_px.get(n, 0):
                    best_px[n] = c

        out["movable_objects"] = len(movable)
        ex = Explorer(world.settings, ExplorerConfig.for_budget(cp))
        action = result = None
        look(world.segmentation())
        t0 = time.perf_counter()
        step = 0
        while step < cp:
            action = ex.act(obs, action, result)
            if action is None:
                break
            result = world.step(action)
            obs = world.observe()
            look(world.segmentation())
            step += 1
        m = copy.deepcopy(ex.map)
        if not ex.finished:
            m.integrate(obs)  # the newest view, not yet seen by act()
        gt = gt_free_floor(world, m)
        observed = (m.free_hits > 0) & gt
        seen_obj = sum(1 for n in movable if best_px.get(n, 0) >= min_pixels)
        out[f"within_{cp}"] = {
            "floor": float(observed.sum() / max(gt.sum(), 1)),
            "objects": seen_obj / max(len(movable), 1),
            "steps_used": step,
            "covered_before_budget": ex.finished,
            "wall_s": time.perf_counter() - t0,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--episodes", default=DEFAULT_EPISODES)
    ap.add_argument("--checkpoints", default="250,1000")
    ap.add_argument("--min-pixels", type=int, default=20)
    args = ap.parse_args()

    from recorders.episodes import resolve_episodes
    from recorders.mujoco_world import MujocoWorld, probe
    from recorders.protocol import WorldSettings
    from splatr_data.types import StepBudget

    checkpoints = [int(c) for c in args.checkpoints.split(",")]
    specs = resolve_episodes("mujoco", args.episodes, StepBudget.named("splatr"))
    world = MujocoWorld(WorldSettings(with_segmentation=True))
    rows = [run_episode(world, s, checkpoints, args.min_pixels) for s in specs]
    world.close()
    summary = {}
    for cp in checkpoints:
        key = f"within_{cp}"
        summary[key] = {
            "floor_median": statistics.median(r[key]["floor"] for r in rows),
            "floor_mean": statistics.fmean(r[key]["floor"] for r in rows),
            "objects_median": statistics.median(r[key]["objects"] for r in rows),
            "objects_mean": statistics.fmean(r[key]["objects"] for r in rows),
        }
    print(
        json.dumps(
            {
                "bench": "exploration",
                "world": "mujoco",
                "probe": probe()[1],
                "episodes": len(rows),
                "min_pixels": args.min_pixels,
                "summary": summary,
                "per_episode": rows,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
