"""Benchmark of the perception stages: detection/matching quality against ground truth (scoring
only, never inside a stage) and seconds per unshuffle frame. Prints one JSON document.

Episodes come from a dataset (``--dataset``, recorded with ``--segmentation``) with goal views from
the ``render`` stage (``--goal-views render``) or an *oracle* (``--goal-views oracle``: the
goal-state world rendered at the unshuffle poses; an ablation that isolates perception from
splat quality), or from the analytic box room (``--synthetic N``).

Foundation profile: ``--random-weights`` builds DINOv2 / CLIP / SAM of the real architectures
with random weights for timing only (its quality numbers mean nothing and are not reported).

    python bench/bench_perception.py --synthetic 10 --profile geometric
    python bench/bench_perception.py --dataset DS --goal-views oracle --profile geometric
    python bench/bench_perception.py --synthetic 2 --profile foundation --random-weights \\
        --device cuda --sam vit_h
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from splatr_data.dataset import Dataset
from splatr_data.ground_truth import GroundTruthReader  # scoring only
from splatr_data.tables import read_table
from splatr_data.types import EpisodeSpec
from splatr_pipeline.perception import stages, synthetic
from splatr_pipeline.perception.config import (
    DetectConfig,
    FeaturesConfig,
    RefineConfig,
)
from splatr_pipeline.perception.goal_views import write_oracle_goal_views
from splatr_pipeline.perception.masks import png_to_mask
from splatr_pipeline.perception.profiles import read_meta
from splatr_pipeline.perception.tables import MATCHES, nodes_spec

# --- ground truth (scoring only) ---------------------------------------------------------------

MOVE_M, OPEN_DELTA, BOX_MARGIN_M = 0.03, 0.2, 0.05


def changed_objects(goal: list, start: list) -> list[tuple]:
    """(goal state, start state) of every object that differs between goal and unshuffle start."""
    by_name = {o.name: o for o in goal}
    out = []
    for s in start:
        g = by_name.get(s.name)
        if g is None:
            continue
        moved = np.linalg.norm(np.subtract(s.position, g.position)) > MOVE_M
        rot = abs(float(np.dot(s.rotation_wxyz, g.rotation_wxyz))) < np.cos(np.radians(5))
        opened = (
            s.openness is not None
            and g.openness is not None
            and abs(s.openness - g.openness) > OPEN_DELTA
        )
        if moved or rot or opened:
            out.append((g, s))
    return out


def _inside_share(points: np.ndarray, corners: np.ndarray) -> float:
    from splatr_pipeline.geometry import OrientedBox

    try:
        box = OrientedBox.from_corners(np.asarray(corners))
    except Exception:
        return 0.0
    grown = OrientedBox(box.center, box.axes, box.half_extents + BOX_MARGIN_M)
    return float(grown.contains(points).mean()) if len(points) else 0.0


def score_episode(ep, dirs: dict[str, Path]) -> dict:
    """Recall/precision of changed objects per side, matching accuracy, false-positive nodes."""
    gt = GroundTruthReader(ep.recording_dir("unshuffle"))
    goal, start = ep.read_ground_truth("goal"), ep.read_ground_truth("start")
    changed = changed_objects(goal, start)
    names = {v: k for k, v in gt.segmentation_names().items()} if gt.has_segmentation else {}
    dim = int(read_meta(dirs["refine"])["descriptor_dim"])
    nodes = [
        n
        for n in read_table(dirs["refine"] / "nodes.parquet", nodes_spec(dim)).to_pylist()
        if n["kept"]
    ]
    hit: dict[int, str | None] = {}
    for n in nodes:
        pts = np.asarray(n["points"], np.float32).reshape(-1, 3)
        best, best_s = None, 0.0
        for g, s in changed:
            st = s if n["side"] == "current" else g
            share = _inside_share(pts, st.box_corners)
            if n["side"] == "current" and s.name in names:
                seg = gt.segmentation(n["best_frame"])
                m = png_to_mask(n["best_mask_png"])
                share = max(share, float((seg[m] == names[s.name]).mean()))
            if share > best_s:
                best, best_s = s.name, share
        hit[n["node_id"]] = best if best_s >= 0.3 else None
    res: dict = {"episode": ep.episode_id, "changed": len(changed)}
    for side in ("current", "goal"):
        side_nodes = [n for n in nodes if n["side"] == side]
        found = {hit[n["node_id"]] for n in side_nodes} - {None}
        res[f"recall_{side}"] = len(found) / len(changed) if changed else None
        tp = sum(hit[n["node_id"]] is not None for n in side_nodes)
        res[f"precision_{side}"] = tp / len(side_nodes) if side_nodes else None
        res[f"nodes_{side}"] = len(side_nodes)
    res["false_positive_nodes"] = sum(h is None for h in hit.values())
    rows = read_table(dirs["match"] / "matches.parquet", MATCHES).to_pylist()
    # probe rows are single nodes the executor tests for an openness change, not pairs
    probes = [m for m in rows if m["kind"] == "probe"]
    matches = [m for m in rows if m["kind"] != "probe"]
    res["probes"] = len(probes)
    res["probes_on_changed_objects"] = sum(
        hit.get(m["current_node_id"] if m["current_node_id"] is not None else m["goal_node_id"])
        is not None
        for m in probes
    )
    correct = {
        hit[m["current_node_id"]]
        for m in matches
        if hit.get(m["current_node_id"]) is not None
        and hit.get(m["current_node_id"]) == hit.get(m["goal_node_id"])
    }
    n_correct = sum(
        hit.get(m["current_node_id"]) is not None
        and hit.get(m["current_node_id"]) == hit.get(m["goal_node_id"])
        for m in matches
    )
    # per object: visibility (to tell missed-but-visible from never-seen) and what was found
    rec = ep.open_recording("unshuffle")
    K, poses = rec.intrinsics, rec.poses()
    objects = []
    for g, s in changed:
        cur_px = 0
        if s.name in names:
            cur_px = max(int((gt.segmentation(i) == names[s.name]).sum()) for i in range(len(rec)))
        goal_frames = _goal_visible_frames(g, K, poses)
        found = {n["side"] for n in nodes if hit[n["node_id"]] == s.name}
        objects.append(
            {
                "name": s.name,
                "category": s.category,
                "openable": bool(s.openable),
                "displacement_m": round(
                    float(np.linalg.norm(np.subtract(s.position, g.position))), 3
                ),
                "max_visible_px_current": cur_px,
                "goal_centre_in_view_frames": goal_frames,
                "found_current": "current" in found,
                "found_goal": "goal" in found,
                "matched": s.name in correct,
            }
        )
    vis_c = [o for o in objects if o["max_visible_px_current"] >= 20]
    vis_g = [o for o in objects if o["goal_centre_in_view_frames"] > 0]
    res["recall_current_visible"] = (
        sum(o["found_current"] for o in vis_c) / len(vis_c) if vis_c else None
    )
    res["recall_goal_visible"] = sum(o["found_goal"] for o in vis_g) / len(vis_g) if vis_g else None
    res["objects"] = objects
    openable = {s.name: bool(s.openable) for _, s in changed}
    ok_kind = [
        m
        for m in matches
        if hit.get(m["current_node_id"]) is not None
        and hit.get(m["current_node_id"]) == hit.get(m["goal_node_id"])
    ]
    res["kind_accuracy"] = (
        sum((m["kind"] == "open") == openable[hit[m["current_node_id"]]] for m in ok_kind)
        / len(ok_kind)
        if ok_kind
        else None
    )
    # a wrong "move" makes the agent carry something that was not misplaced (FixedStrict → 0)
    res["wrong_move_matches"] = sum(m["kind"] == "move" for m in matches if m not in ok_kind)
    res["matches"] = len(matches)
    res["match_accuracy"] = n_correct / len(matches) if matches else None
    res["objects_matched"] = len(correct) / len(changed) if changed else None
    return res


def _goal_visible_frames(g, K, poses) -> int:
    """Unshuffle frames whose view frustum holds the object's goal-state centre (no occlusion
    test: the goal state is not rendered here)."""
    from splatr_pipeline.perception.geometry import project

    n = 0
    for T in poses:
        uv, z = project(np.asarray(g.position)[None], K, T)
        u, v = uv[0]
        n += bool(0.3 < z[0] < 6 and 0 <= u < K.width and 0 <= v < K.height)
    return n


# --- goal views --------------------------------------------------------------------------------


def oracle_goal_views_mujoco(ep, out_dir: Path) -> Path:
    """Oracle goal views: the MuJoCo world in its walkthrough (goal) state at every unshuffle
    pose. For this benchmark's ablation only."""
    import math

    from recorders.mujoco_world.world import MujocoWorld
    from recorders.protocol import WorldSettings

    spec = ep.spec
    rec = ep.open_recording("unshuffle")
    world = MujocoWorld(WorldSettings(width=spec.width, height=spec.height, vfov_deg=spec.vfov_deg))
    try:
        world.reset(spec, "walkthrough")
        rgb, depth = [], []
        for T in rec.poses():
            z = T[:3, 2]
            world._pose = (  # teleport the camera without the collision check: poses were valid
                float(T[0, 3]),
                float(T[1, 3]),
                math.degrees(math.atan2(z[1], z[0])) % 360.0,
                math.degrees(math.asin(np.clip(z[2], -1, 1))),
            )
            world._invalidate()
            obs = world.observe()
            rgb.append(obs.rgb)
            depth.append(obs.depth_m)
    finally:
        world.close()
    write_oracle_goal_views(out_dir, np.stack(rgb), np.stack(depth))
    return out_dir


def render_dir_of(ep) -> Path:
    from splatr_pipeline.stages import current_stage_dir

    return current_stage_dir(ep, "render")


def upstream_dirs(ep) -> dict[str, Path]:
    """The episode's ``pointcloud`` / ``splat`` stage folders (the detect stage's 3D test), where
    a ``splatr process`` run made them."""
    from splatr_data.errors import NotFoundError
    from splatr_pipeline.stages import current_stage_dir

    out = {}
    for name in ("pointcloud", "splat"):
        with contextlib.suppress(NotFoundError):
            out[name] = current_stage_dir(ep, name)
    return out


# --- main --------------------------------------------------------------------------------------


def foundation_configs(args, weights: Path) -> dict:
    from splatr_pipeline.perception import testing

    weights.mkdir(parents=True, exist_ok=True)
    size = {"base": "base", "small": "small", "tiny": "tiny"}[args.dino]
    dino = weights / f"dinov2_{size}"
    if not dino.exists():
        testing.save_random_dinov2(dino, size)
    clip = weights / f"clip_{'tiny' if args.dino == 'tiny' else 'full'}"
    if not clip.exists():
        testing.save_random_clip(clip, "tiny" if args.dino == "tiny" else "full")
    sam_dir = weights / f"sam_{args.sam}_{'tiny' if args.dino == 'tiny' else 'full'}"
    sam = sam_dir / f"{'sam_vit_h_4b8939' if args.sam == 'vit_h' else 'sam_vit_b_01ec64'}.pth"
    if not sam.exists():
        testing.save_random_sam(sam_dir, args.sam, "tiny" if args.dino == "tiny" else "full")
    return {
        "features": FeaturesConfig(
            profile="foundation", dino_path=str(dino), allow_random_weights=True
        ),
        "detect": DetectConfig(clip_path=str(clip), allow_random_weights=True),
        "refine": RefineConfig(sam_variant=args.sam, sam_path=str(sam), allow_random_weights=True),
    }


def apply_overrides(configs: dict, sets: list[str]) -> dict:
    """``stage.field=value`` overrides (value parsed as JSON, else kept as a string), the same
    parsing and checks as ``splatr process --set``."""
    from splatr_pipeline.cli.options import parse_set
    from splatr_pipeline.overrides import apply_overrides as apply_to
    from splatr_pipeline.perception.config import CONFIGS

    out = dict(configs)
    for stage, over in parse_set(tuple(sets)).items():
        if stage not in CONFIGS:
            raise SystemExit(
                f"--set {stage}.…: no perception stage {stage!r} ({', '.join(CONFIGS)})"
            )
        out[stage] = apply_to(out.get(stage) or CONFIGS[stage](), over, f"stage {stage!r}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--profile", choices=["geometric", "foundation"], default="geometric")
    ap.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    ap.add_argument("--dataset", type=Path)
    ap.add_argument("--episodes", default="", help="comma-separated ids (default: all)")
    ap.add_argument("--goal-views", choices=["render", "oracle", "points"], default="render")
    ap.add_argument("--synthetic", type=int, default=0, help="N episodes of the analytic box room")
    ap.add_argument("--random-weights", action="store_true", help="foundation: timing only")
    ap.add_argument("--dino", choices=["base", "small", "tiny"], default="base")
    ap.add_argument("--sam", choices=["vit_h", "vit_b"], default="vit_h")
    ap.add_argument(
        "--weights-dir", type=Path, default=Path(tempfile.gettempdir()) / "splatr_random_weights"
    )
    ap.add_argument(
        "--from-stages",
        action="store_true",
        help="score the dataset's current stage outputs (of `splatr eval`/`process`) as they are,"
        " without running the perception stages again",
    )
    ap.add_argument("--work", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="STAGE.FIELD=VALUE",
        help="config override, e.g. detect.geo_depth_abs_m=0.02 (repeatable)",
    )
    args = ap.parse_args()

    if args.profile == "foundation" and not args.random_weights:
        configs: dict = {}  # real weights from their default places (fails with one line if absent)
    elif args.profile == "foundation":
        configs = foundation_configs(args, args.weights_dir)
    else:
        configs = {"features": FeaturesConfig(profile="geometric")}
    configs = apply_overrides(configs, args.set)
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_perception_"))
    jobs = []
    if args.synthetic:
        ds = Dataset.open_or_create(work / "synthetic_ds")
        for k in range(args.synthetic):
            eid = f"box__dev__{k}"
            ep = ds.episode(eid)
            ep.write_spec(EpisodeSpec(eid, "synthetic", "box", "dev", k, k))
            if not ep.has_recording("unshuffle"):
                synthetic.write_synthetic_episode(
                    ep, work / "render" / eid, seed=k, n_moved=1 + k % 3, n_frames=24
                )
            pc = work / "pointcloud" / eid
            if not (pc / "points.npz").is_file():
                synthetic.write_goal_cloud(pc, seed=k, n_frames=24)
            jobs.append((ep, work / "render" / eid, "oracle", {"pointcloud": pc}))
    if args.dataset:
        ds = Dataset.open(args.dataset)
        ids = [e for e in args.episodes.split(",") if e] or ds.episode_ids()
        for eid in ids:
            ep = ds.episode(eid)
            if args.goal_views == "oracle":
                rd = work / "oracle" / eid
                if not rd.exists():
                    oracle_goal_views_mujoco(ep, rd)
            elif args.goal_views == "points":
                rd = work / "points" / eid
                if not rd.exists():
                    from splatr_pipeline.perception.goal_views import point_splat_goal_views

                    un = ep.open_recording("unshuffle")
                    gv = point_splat_goal_views(
                        ep.open_recording("walkthrough"), un.poses(), un.intrinsics
                    )
                    write_oracle_goal_views(rd, gv._rgb, gv._depth, gv._alpha)
            else:
                rd = render_dir_of(ep)
            jobs.append((ep, rd, args.goal_views, upstream_dirs(ep)))

    per_episode = []
    for ep, rd, gv, up in jobs:
        n_frames = len(ep.open_recording("unshuffle"))
        t0 = time.perf_counter()
        if args.from_stages:
            from splatr_pipeline.stages import current_stage_dir

            dirs = {s: current_stage_dir(ep, s) for s in stages.CHAIN}
        else:
            dirs = stages.run_chain(
                ep, rd, work / "runs" / ep.episode_id, configs, device=args.device, upstream=up
            )
        stage_s = {s: round(read_meta(dirs[s])["seconds"], 3) for s in stages.CHAIN}
        wall = sum(stage_s.values()) if args.from_stages else time.perf_counter() - t0
        row = {
            "episode": ep.episode_id,
            "goal_views": gv,
            "frames": n_frames,
            "seconds": round(wall, 2),
            "seconds_per_frame": round(wall / max(n_frames, 1), 4),
            "stage_seconds": stage_s,
        }
        if not (args.profile == "foundation" and args.random_weights):
            row.update(score_episode(ep, dirs))
        per_episode.append(row)
        print(json.dumps(row), file=sys.stderr)

    def med(key):
        vals = [r[key] for r in per_episode if r.get(key) is not None]
        return round(statistics.median(vals), 4) if vals else None

    def mean(key):
        vals = [r[key] for r in per_episode if r.get(key) is not None]
        return round(float(np.mean(vals)), 4) if vals else None

    summary = {"episodes": len(per_episode), "seconds_per_frame_median": med("seconds_per_frame")}
    if per_episode and "wrong_move_matches" in per_episode[0]:
        summary["episodes_without_wrong_move"] = sum(
            r["wrong_move_matches"] == 0 for r in per_episode
        )
    if per_episode and "changed" in per_episode[0]:
        for k in (
            "recall_current",
            "recall_goal",
            "recall_current_visible",
            "recall_goal_visible",
            "precision_current",
            "precision_goal",
            "match_accuracy",
            "objects_matched",
            "false_positive_nodes",
            "kind_accuracy",
            "wrong_move_matches",
            "probes",
            "probes_on_changed_objects",
        ):
            summary[f"{k}_mean"] = mean(k)
        tot = sum(r["changed"] for r in per_episode)
        summary["changed_objects_total"] = tot
    doc = {
        "bench": "perception",
        "profile": args.profile,
        "random_weights": bool(args.random_weights),
        "note": "random weights: timing only" if args.random_weights else "",
        "overrides": args.set,
        "device": args.device,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count()},
        "summary": summary,
        "per_episode": per_episode,
    }
    text = json.dumps(doc, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
