"""The perception stages as ``run(ctx)`` functions for the stage runner.

``ctx`` provides ``.episode`` (``open_recording``), ``.config`` (this stage's config dataclass),
``.device``, ``.out_dir`` (write outputs here) and ``.input_dir(stage)``. Inputs: the unshuffle
recording (no ground truth) and the ``render`` stage's goal views. Outputs per stage folder:

- features: ``frames.parquet`` (FRAMES), ``perception.json``, and ``similarity.npz`` (foundation:
  ``similarity`` float32 [T, gh, gw], optional ``tokens.npz``) or ``maps.npz`` (geometric:
  ``residual_m`` float16 [T, H, W], ``delta_e`` float16, ``valid`` bool); ``frames`` int32 [T].
- detect: ``regions.parquet`` (regions_spec(dim)), ``perception.json``.
- nodes: ``nodes.parquet`` (nodes_spec(dim)) before mask refinement.
- refine: ``nodes.parquet`` with refined masks, central pixels, duplicates marked.
- match: ``matches.parquet`` (MATCHES).
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from splatr_pipeline.perception import change, descriptors, geometry, masks, matching
from splatr_pipeline.perception.goal_views import open_goal_views
from splatr_pipeline.perception.profiles import (
    inherit_profile,
    read_meta,
    resolve_profile,
    write_meta,
)
from splatr_pipeline.perception.tables import FRAMES, MATCHES, nodes_spec, regions_spec

log = logging.getLogger(__name__)


def _hash(cfg: Any) -> str:
    from splatr_data.cache import config_hash

    return config_hash(asdict(cfg))


def _frames(n_obs: int, goal: Any, stride: int) -> np.ndarray:
    """Unshuffle frames with a goal view, every ``stride``-th."""
    have = [f for f in goal.frames if 0 <= f < n_obs]
    return np.asarray(have[:: max(1, stride)], dtype=np.int32)


def _goal_depth(goal: Any, i: int, min_alpha: float) -> np.ndarray:
    """Rendered depth with pixels the splat barely covers set to 0 (invalid)."""
    d = np.asarray(goal.depth_m(i), dtype=np.float32)
    return np.where(np.asarray(goal.alpha(i)) >= min_alpha, d, 0.0).astype(np.float32)


# --- features ---------------------------------------------------------------------------------


def run_features(ctx: Any) -> None:
    cfg = ctx.config
    t0 = time.perf_counter()
    rec = ctx.episode.open_recording("unshuffle")
    goal = open_goal_views(ctx.input_dir("render"))
    frames = _frames(len(rec), goal, cfg.frame_stride)
    # an explicit profile is taken as asked (each stage then fails on its own missing model);
    # "auto" looks for every foundation model at its default place
    profile = (
        cfg.profile
        if cfg.profile in ("foundation", "geometric")
        else resolve_profile(cfg.profile, dino_model=cfg.dino_model, dino_path=cfg.dino_path)
    )
    out = Path(ctx.out_dir)
    rows = []
    models: dict[str, Any] = {}
    if profile == "foundation":
        from splatr_pipeline.perception.models import dinov2_patch_tokens, load_dinov2

        net, info = load_dinov2(
            cfg.dino_model, cfg.dino_path, device=ctx.device, allow_random=cfg.allow_random_weights
        )
        models["dinov2"] = info.to_dict()
        sims, tok_obs, tok_goal = [], [], []
        for s in range(0, len(frames), cfg.batch_size):
            idx = frames[s : s + cfg.batch_size]
            a = dinov2_patch_tokens(net, np.stack([rec.rgb(int(i)) for i in idx]), cfg.short_side)
            b = dinov2_patch_tokens(net, np.stack([goal.rgb(int(i)) for i in idx]), cfg.short_side)
            a_np, b_np = a.cpu().numpy(), b.cpu().numpy()
            sims.append(change.patch_cosine_similarity(a_np, b_np))
            if cfg.save_tokens:
                tok_obs.append(a_np.astype(np.float16))
                tok_goal.append(b_np.astype(np.float16))
        sim = np.concatenate(sims) if sims else np.zeros((0, 1, 1), np.float32)
        np.savez_compressed(out / "similarity.npz", similarity=sim, frames=frames)
        if cfg.save_tokens:
            np.savez_compressed(
                out / "tokens.npz", observed=np.concatenate(tok_obs), goal=np.concatenate(tok_goal)
            )
        for k, f in enumerate(frames):
            valid = (rec.depth_m(int(f)) > 0) & (
                np.asarray(goal.alpha(int(f))) >= cfg.geo_min_alpha
            )
            rows.append(
                {
                    "frame": int(f),
                    "profile": profile,
                    "grid_h": sim.shape[1],
                    "grid_w": sim.shape[2],
                    "mean_similarity": float(sim[k].mean()),
                    "changed_fraction": float((sim[k] < 0.35).mean()),
                    "valid_fraction": float(valid.mean()),
                }
            )
    else:
        res_l, de_l, va_l = [], [], []
        for f in frames:
            i = int(f)
            r, de, va = change.geometric_change_maps(
                rec.rgb(i),
                rec.depth_m(i),
                goal.rgb(i),
                np.asarray(goal.depth_m(i), np.float32),
                np.asarray(goal.alpha(i), np.float32),
                min_alpha=cfg.geo_min_alpha,
                blur_sigma_px=cfg.geo_blur_sigma_px,
            )
            res_l.append(r.astype(np.float16))
            de_l.append(de.astype(np.float16))
            va_l.append(va)
            rows.append(
                {
                    "frame": i,
                    "profile": profile,
                    "grid_h": r.shape[0],
                    "grid_w": r.shape[1],
                    "mean_similarity": None,
                    "changed_fraction": float((np.abs(r) > 0.05).mean()),
                    "valid_fraction": float(va.mean()),
                }
            )
        h, w = rec.intrinsics.height, rec.intrinsics.width
        np.savez_compressed(
            out / "maps.npz",
            residual_m=np.stack(res_l) if res_l else np.zeros((0, h, w), np.float16),
            delta_e=np.stack(de_l) if de_l else np.zeros((0, h, w), np.float16),
            valid=np.stack(va_l) if va_l else np.zeros((0, h, w), bool),
            frames=frames,
        )
    from splatr_data.tables import write_table

    extra = {
        "profile": profile,
        **{f"model.{k}": v["model_id"] + "@" + v["revision"] for k, v in models.items()},
    }
    write_table(out / "frames.parquet", FRAMES, rows, config_hash=_hash(cfg), extra_metadata=extra)
    write_meta(
        out,
        "features",
        profile,
        asdict(cfg),
        models=models,
        frames=len(frames),
        seconds=time.perf_counter() - t0,
    )


# --- detect -----------------------------------------------------------------------------------


def _masked_crop(rgb: np.ndarray, mask: np.ndarray, bbox: tuple[int, int, int, int], margin: int):
    from PIL import Image

    h, w = mask.shape
    x0, y0, x1, y1 = masks.expand_box(bbox, margin, w, h)
    crop = rgb[y0:y1, x0:x1].copy()
    crop[~mask[y0:y1, x0:x1]] = 127
    return Image.fromarray(crop)


def goal_cloud(ctx: Any, cfg: Any) -> change.GoalCloud | None:
    """The goal geometry for the 3D change test (``DetectConfig.geo_cloud``): the walkthrough's
    fused cloud (``pointcloud`` stage) or the splat's Gaussian means; None when off."""
    from splatr_data.errors import ConfigError

    if cfg.geo_cloud == "off":
        return None
    if cfg.geo_cloud == "pointcloud":
        from splatr_pipeline.splat.stages import read_pointcloud

        pts, cols = read_pointcloud(ctx.input_dir("pointcloud"))
        return change.GoalCloud.build(pts, colors=cols)
    if cfg.geo_cloud == "splat":
        from splatr_pipeline.splat.goal_views import load_splat

        g = load_splat(ctx.input_dir("splat"))
        keep = g.opacities >= cfg.geo_cloud_min_opacity
        reach = np.exp(g.log_scales[keep]).max(axis=1)
        return change.GoalCloud.build(g.means[keep], reach)
    raise ConfigError(f"detect.geo_cloud must be off, pointcloud or splat, not {cfg.geo_cloud!r}")


def run_detect(ctx: Any) -> None:
    cfg = ctx.config
    t0 = time.perf_counter()
    feat_dir = ctx.input_dir("features")
    fmeta = read_meta(feat_dir)
    profile = inherit_profile(cfg.profile, feat_dir)
    min_alpha = fmeta["config"]["geo_min_alpha"]
    rec = ctx.episode.open_recording("unshuffle")
    goal = open_goal_views(ctx.input_dir("render"))
    regions: list[change.Region] = []
    carve_rgb: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # frame -> (colours, carved)
    if profile == "foundation":
        with np.load(feat_dir / "similarity.npz") as z:
            sim, frames = z["similarity"], z["frames"]
        for k, f in enumerate(frames):
            i = int(f)
            regions += change.regions_from_patch_similarity(
                i,
                sim[k],
                rec.depth_m(i),
                _goal_depth(goal, i, min_alpha),
                threshold=cfg.similarity_threshold,
                min_bbox_side_px=cfg.min_bbox_side_px,
                min_side_depth_m=cfg.min_side_depth_m,
            )
    else:
        with np.load(feat_dir / "maps.npz") as z:
            res, de, valid, frames = z["residual_m"], z["delta_e"], z["valid"], z["frames"]
        cloud = goal_cloud(ctx, cfg)
        poses = rec.poses()
        use = {"current": cfg.geo_cloud_current, "goal": cfg.geo_cloud_goal}
        for k, f in enumerate(frames):
            i = int(f)
            cmasks = None
            if cloud is not None:
                obs_d = rec.depth_m(i)
                cmaps = change.cloud_change_maps(
                    obs_d,
                    rec.intrinsics,
                    poses[i],
                    cloud,
                    max_depth_m=cfg.geo_cloud_max_depth_m,
                    align_px=cfg.geo_cloud_align_px,
                )
                if cfg.geo_cloud_goal_colour:
                    carve_rgb[i] = (cmaps.carve_rgb, cmaps.carved)
                cmasks = change.cloud_changed_masks(
                    obs_d,
                    cmaps,
                    tol_m=cfg.geo_cloud_tol_m,
                    tol_rel=cfg.geo_cloud_tol_rel,
                    carve_abs_m=cfg.geo_cloud_carve_m,
                    carve_rel=cfg.geo_cloud_carve_rel,
                    close_px=cfg.geo_cloud_close_px,
                    open_px=cfg.geo_open_px,
                    behind_tol_m=cfg.geo_cloud_behind_tol_m,
                )
            regions += change.regions_from_geometric(
                i,
                res[k].astype(np.float32),
                de[k].astype(np.float32),
                valid[k],
                _goal_depth(goal, i, min_alpha),
                depth_abs_m=cfg.geo_depth_abs_m,
                depth_rel=cfg.geo_depth_rel,
                delta_e_threshold=cfg.geo_delta_e,
                align_px=cfg.geo_align_px,
                open_px=cfg.geo_open_px,
                min_area_px=cfg.geo_min_area_px,
                min_bbox_side_px=cfg.geo_min_bbox_side_px,
                max_area_frac=cfg.geo_max_area_frac,
                cloud_masks=cmasks,
                cloud_use=use,
            )

    def side_rgb(r: change.Region) -> np.ndarray:
        return rec.rgb(r.frame) if r.side == "current" else np.asarray(goal.rgb(r.frame))

    def region_colours(r: change.Region) -> tuple[np.ndarray, np.ndarray]:
        """Image and mask the descriptor is taken from: a goal region's pixels where goal
        points were carved take those points' walkthrough colours (what the object looked
        like to the sensor) when they cover a quarter of it; otherwise the render's."""
        rgb = side_rgb(r)
        if r.side == "goal" and profile != "foundation" and r.frame in carve_rgb:
            c_rgb, carved = carve_rgb[r.frame]
            use = r.mask & carved
            if use.sum() >= max(8, 0.25 * r.mask.sum()):
                return c_rgb, use
        return rgb, r.mask

    models: dict[str, Any] = {}
    labels = [""] * len(regions)
    label_scores: list[float | None] = [None] * len(regions)
    kept = [True] * len(regions)
    reasons = [""] * len(regions)
    if profile == "foundation":
        from splatr_pipeline.perception.models import load_clip

        clip = load_clip(
            cfg.clip_model,
            cfg.clip_pretrained,
            cfg.clip_path,
            device=ctx.device,
            allow_random=cfg.allow_random_weights,
        )
        models["clip"] = clip.info.to_dict()
        names = list(cfg.object_labels) + list(cfg.background_labels)
        text = clip.encode_texts([f"a photo of a {n}" for n in names])
        descs = []
        for s in range(0, len(regions), cfg.batch_size):
            batch = regions[s : s + cfg.batch_size]
            crops = [_masked_crop(side_rgb(r), r.mask, r.bbox_px, 2) for r in batch]
            descs.append(clip.encode_images(crops))
        desc = np.concatenate(descs) if descs else np.zeros((0, text.shape[1]), np.float32)
        logits = desc @ text.T
        for j in range(len(regions)):
            best = int(np.argmax(logits[j]))
            labels[j], label_scores[j] = names[best], float(logits[j, best])
            if cfg.clip_filter and names[best] in cfg.background_labels:
                kept[j], reasons[j] = False, f"background label {names[best]!r}"
        dim = int(desc.shape[1])
    else:
        dim = int(np.prod(cfg.geo_hist_bins))
        desc = np.zeros((len(regions), dim), np.float32)
        for j, r in enumerate(regions):
            img, m = region_colours(r)
            desc[j] = descriptors.colour_histogram(img, m, tuple(cfg.geo_hist_bins))
    rows = [
        {
            "region_id": j,
            "frame": r.frame,
            "side": r.side,
            "bbox_px": list(r.bbox_px),
            "area_px": r.area_px,
            "score": r.score,
            "median_residual_m": r.median_residual_m,
            "mask_png": masks.mask_to_png(r.mask),
            "label": labels[j],
            "label_score": label_scores[j],
            "kept": kept[j],
            "drop_reason": reasons[j],
            "descriptor": desc[j].tolist(),
        }
        for j, r in enumerate(regions)
    ]
    from splatr_data.tables import write_table

    write_table(
        Path(ctx.out_dir) / "regions.parquet",
        regions_spec(dim),
        rows,
        config_hash=_hash(cfg),
        extra_metadata={"profile": profile, "descriptor_dim": dim},
    )
    write_meta(
        ctx.out_dir,
        "detect",
        profile,
        asdict(cfg),
        models=models,
        descriptor_dim=dim,
        regions=len(regions),
        kept=int(sum(kept)),
        seconds=time.perf_counter() - t0,
    )


# --- nodes ------------------------------------------------------------------------------------


class _Node:
    """A node being built: running-mean descriptor, merged points, best view."""

    def __init__(
        self,
        side: str,
        region_id: int,
        frame: int,
        desc: np.ndarray,
        pts: np.ndarray,
        bbox: list[int],
        mask_png: bytes,
        view_score: float,
    ):
        self.side = side
        self.desc = desc.astype(np.float64)
        self.points = pts
        self.count = 1
        self.region_ids = [region_id]
        self.frames = [frame]
        self.best = (view_score, frame, bbox, mask_png)
        self._tree = None
        self._extent = None

    def extent(self) -> tuple[np.ndarray, float]:
        """(centroid, size) of the points, cached until the next merge."""
        if self._extent is None:
            self._extent = (self.points.mean(0), _size(self.points))
        return self._extent

    def tree(self):
        from scipy.spatial import cKDTree

        if self._tree is None:
            self._tree = cKDTree(self.points) if len(self.points) else None
        return self._tree

    def merge(self, region_id, frame, desc, pts, bbox, mask_png, view_score, voxel_m, max_points):
        self.desc = (self.desc * self.count + desc) / (self.count + 1)
        self.count += 1
        self.region_ids.append(region_id)
        self.frames.append(frame)
        self.points = geometry.cap_points(
            geometry.voxel_downsample(np.concatenate([self.points, pts]), voxel_m), max_points
        )
        self._tree = None
        self._extent = None
        if view_score > self.best[0]:
            self.best = (view_score, frame, bbox, mask_png)


def _size(points: np.ndarray) -> float:
    """Diagonal of the 5–95 percentile box of a cloud (m): a size robust to stray points."""
    lo, hi = np.percentile(points, [5, 95], axis=0)
    return float(np.linalg.norm(hi - lo))


def _view_score(bbox: list[int], area: int, width: int, height: int) -> float:
    """Prefer large views not cut by the image border."""
    x0, y0, x1, y1 = bbox
    cut = x0 <= 0 or y0 <= 0 or x1 >= width or y1 >= height
    return area * (0.3 if cut else 1.0)


def node_support(
    built: list[_Node],
    regions: list[dict[str, Any]],
    rec: Any,
    goal: Any,
    frames: list[int],
    min_alpha: float,
    *,
    dilate_px: int = 2,
    tol_m: float = 0.05,
    n_points: int = 400,
    goal_depth: Any = None,
) -> list[float]:
    """Per node: the share of frames that see its points (in view, on that side's surface) in
    which they also fall in a changed region of its side. A real change is detected wherever it
    is visible; render noise comes and goes."""
    from scipy import ndimage

    K, poses = rec.intrinsics, rec.poses()
    changed: dict[tuple[int, str], np.ndarray] = {}
    for r in regions:
        key = (r["frame"], r["side"])
        m = masks.png_to_mask(r["mask_png"])
        changed[key] = changed[key] | m if key in changed else m
    changed = {k: ndimage.binary_dilation(v, iterations=dilate_px) for k, v in changed.items()}
    n = len(built)
    seen = np.zeros(n)
    hit = np.zeros(n)
    samples = [geometry.cap_points(b.points, n_points) for b in built]
    owner = np.concatenate([np.full(len(p), k) for k, p in enumerate(samples)])
    pts = np.concatenate(samples)
    is_cur = np.array([b.side == "current" for b in built])[owner]
    need = np.maximum(5, 0.2 * np.array([len(p) for p in samples]))
    for f in frames:
        obs_d = rec.depth_m(f)
        goal_d = goal_depth(f) if goal_depth is not None else _goal_depth(goal, f, min_alpha)
        uv, z = geometry.project(pts, K, poses[f])
        u = np.floor(uv[:, 0]).astype(int)
        v = np.floor(uv[:, 1]).astype(int)
        ok = (z > 0.05) & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
        uo, vo = np.where(ok, u, 0), np.where(ok, v, 0)
        surf = np.where(is_cur, obs_d[vo, uo], goal_d[vo, uo])
        on = ok & (np.abs(surf - z) < tol_m + 0.02 * z)
        n_ok = np.bincount(owner[ok], minlength=n)
        n_on = np.bincount(owner[on], minlength=n)
        look = (n_ok >= need) & (n_on >= need)
        seen += look
        inside = np.zeros(len(pts))
        for side, sel in (("current", is_cur), ("goal", ~is_cur)):
            m = changed.get((f, side))
            if m is not None:
                inside[sel] = m[vo[sel], uo[sel]]
        share = np.bincount(owner[on], weights=inside[on], minlength=n) / np.maximum(n_on, 1)
        hit += look & (share >= 0.3)
    return [float(h / s) if s else 0.0 for h, s in zip(hit, seen)]


def walkthrough_consistency(
    built: list[_Node], walkthrough: Any, *, tol_m: float = 0.03, n_points: int = 300
) -> list[float]:
    """Check nodes against the walkthrough's own depth (the goal state as the agent saw it, the
    data the splat was trained on; not ground truth). For each node point and walkthrough view
    that sees its pixel: *confirmed* when the view's surface is at the point (±tol), *carved*
    when the view sees beyond it. A goal-side node must be confirmed (the object was there), a
    current-side node carved (it was not). Returns the fitting share per node; 1.0 when fewer
    than 20 point-views decide (no evidence either way)."""
    K, poses = walkthrough.intrinsics, walkthrough.poses()
    samples = [geometry.cap_points(n.points, n_points) for n in built]
    owner = np.concatenate([np.full(len(p), k) for k, p in enumerate(samples)])
    pts = np.concatenate(samples)
    confirmed = np.zeros(len(built))
    carved = np.zeros(len(built))
    for f in range(len(walkthrough)):
        d = walkthrough.depth_m(f)
        uv, z = geometry.project(pts, K, poses[f])
        u = np.floor(uv[:, 0]).astype(int)
        v = np.floor(uv[:, 1]).astype(int)
        ok = (z > 0.1) & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
        if not ok.any():
            continue
        dz = d[v[ok], u[ok]]
        good = dz > 0
        tol = tol_m + 0.01 * z[ok]
        conf = good & (np.abs(dz - z[ok]) < tol)
        carv = good & (dz > z[ok] + tol)
        confirmed += np.bincount(owner[ok][conf], minlength=len(built))
        carved += np.bincount(owner[ok][carv], minlength=len(built))
    out = []
    for k, n in enumerate(built):
        total = confirmed[k] + carved[k]
        if total < 20:
            out.append(1.0)
        elif n.side == "goal":
            out.append(float(confirmed[k] / total))
        else:
            out.append(float(carved[k] / total))
    return out


def _other_side_points(
    n: _Node, rec: Any, goal: Any, poses: np.ndarray, min_alpha: float, cfg: Any
) -> np.ndarray:
    """World points [M, 3] of the other side's surface under the node's best-view mask: the
    goal render's depth for a current node, the observed depth for a goal node (perception
    inputs only)."""
    if cfg.other_max_points <= 0:
        return np.zeros((0, 3), np.float32)
    _, f, _, mpng = n.best
    mask = masks.png_to_mask(mpng)
    depth = _goal_depth(goal, f, min_alpha) if n.side == "current" else rec.depth_m(f)
    pts = geometry.backproject(mask, depth, rec.intrinsics, poses[f], cfg.max_depth_m)
    pts = geometry.voxel_downsample(pts, cfg.voxel_m)
    return geometry.cap_points(pts, cfg.other_max_points)


def _recording_points_in_boxes(
    rec: Any, boxes: np.ndarray, stride: int, voxel_m: float, max_points: int
) -> list[np.ndarray]:
    """Per box [K, 2, 3] (lo, hi; world, m): the recording's depth points inside it over all
    frames (every ``stride``-th pixel), voxel down-sampled and capped."""
    K, poses = rec.intrinsics, rec.poses()
    if len(boxes) == 0:
        return []
    h, w = K.height, K.width
    vs, us = np.mgrid[0:h:stride, 0:w:stride]
    us, vs = us.ravel(), vs.ravel()
    x_dir = (us + 0.5 - K.cx) / K.fx
    y_dir = (vs + 0.5 - K.cy) / K.fy
    lo_all, hi_all = boxes[:, 0].min(0), boxes[:, 1].max(0)
    found: list[list[np.ndarray]] = [[] for _ in boxes]
    for f in range(len(rec)):
        z = rec.depth_m(f)[vs, us].astype(np.float64)
        ok = z > 0
        if not ok.any():
            continue
        pc = np.stack([x_dir[ok] * z[ok], y_dir[ok] * z[ok], z[ok]], axis=1)
        T = poses[f]
        pw = pc @ T[:3, :3].T + T[:3, 3]
        pw = pw[np.all((pw >= lo_all) & (pw <= hi_all), axis=1)]
        if not len(pw):
            continue
        inside = np.all((pw[:, None] >= boxes[None, :, 0]) & (pw[:, None] <= boxes[None, :, 1]), -1)
        for k in np.nonzero(inside.any(0))[0]:
            found[k].append(pw[inside[:, k]].astype(np.float32))
    out = []
    for parts in found:
        if not parts:
            out.append(np.zeros((0, 3), np.float32))
            continue
        pts = geometry.voxel_downsample(np.concatenate(parts), voxel_m)
        out.append(geometry.cap_points(pts, max_points))
    return out


def change_score(a: np.ndarray, b: np.ndarray, tol_m: float, min_points: int) -> float | None:
    """How much two sensor clouds of one box differ: the larger share, either way, of points
    with no point of the other within ``tol_m``; None when a side has too few points."""
    if len(a) < min_points or len(b) < min_points:
        return None
    return 1.0 - min(geometry.nn_ratio(a, b, tol_m), geometry.nn_ratio(b, a, tol_m))


def box_evidence(
    built: list[_Node], others: list[np.ndarray], rec: Any, walkthrough: Any, cfg: Any
) -> tuple[list[np.ndarray], list[np.ndarray], list[float | None]]:
    """Per node: (walkthrough points, exploration points, change score) inside its box, the
    bounds of its points and ``others`` inflated by ``evidence_margin_m`` (see NodesConfig)."""
    boxes = []
    for n, o in zip(built, others):
        pts = np.concatenate([n.points, o]) if len(o) else n.points
        lo, hi = np.percentile(pts, 2, axis=0), np.percentile(pts, 98, axis=0)
        boxes.append([lo - cfg.evidence_margin_m, hi + cfg.evidence_margin_m])
    boxes = np.asarray(boxes, np.float64).reshape(-1, 2, 3)
    args = (boxes, cfg.evidence_stride_px, cfg.voxel_m, cfg.evidence_max_points)
    goal = _recording_points_in_boxes(walkthrough, *args)
    cur = _recording_points_in_boxes(rec, *args)
    scores = [
        change_score(g, c, cfg.evidence_tol_m, cfg.evidence_min_points) for g, c in zip(goal, cur)
    ]
    return goal, cur, scores


def run_nodes(ctx: Any) -> None:
    from splatr_data.tables import read_table, write_table

    cfg = ctx.config
    t0 = time.perf_counter()
    det_dir = ctx.input_dir("detect")
    dmeta = read_meta(det_dir)
    profile = inherit_profile(cfg.profile, det_dir)
    dim = int(dmeta["descriptor_dim"])
    fmeta = read_meta(ctx.input_dir("features"))
    min_alpha = fmeta["config"]["geo_min_alpha"]
    geo = profile == "geometric"
    delta = cfg.geo_delta if geo else cfg.delta
    tau = cfg.geo_tau if geo else cfg.tau
    radius = cfg.geo_nn_radius_m if geo else cfg.nn_radius_m
    min_views = cfg.geo_min_views if geo else cfg.min_views
    gate = cfg.geo_centroid_gate if geo else 0.0

    regions = read_table(det_dir / "regions.parquet", regions_spec(dim)).to_pylist()
    regions = [r for r in regions if r["kept"]]
    rec = ctx.episode.open_recording("unshuffle")
    goal = open_goal_views(ctx.input_dir("render"))
    K, poses = rec.intrinsics, rec.poses()
    W, H = K.width, K.height

    @functools.lru_cache(maxsize=4)
    def goal_depth(f: int) -> np.ndarray:
        d = _goal_depth(goal, f, min_alpha)
        d.flags.writeable = False
        return d

    built: list[_Node] = []
    # per side: node indices and their (centroid, size), kept in step with the nodes so that
    # the centroid gate is one vector operation per region
    gate_idx: dict[str, list[int]] = {"current": [], "goal": []}
    gate_c: dict[str, np.ndarray] = {k: np.zeros((0, 3)) for k in gate_idx}
    gate_s: dict[str, np.ndarray] = {k: np.zeros(0) for k in gate_idx}
    for r in regions:
        f = r["frame"]
        side = r["side"]
        mask = masks.png_to_mask(r["mask_png"])
        depth = rec.depth_m(f) if side == "current" else goal_depth(f)
        pts = geometry.backproject(mask, depth, K, poses[f], cfg.max_depth_m)
        pts = geometry.cap_points(geometry.voxel_downsample(pts, cfg.voxel_m), cfg.max_points)
        if len(pts) < 3:
            continue
        d = np.asarray(r["descriptor"], np.float64)
        vs = _view_score(r["bbox_px"], r["area_px"], W, H)
        c_r, size_r = pts.mean(0), _size(pts)
        cands = gate_idx.setdefault(side, [])
        if gate > 0 and cands:
            dist = np.linalg.norm(gate_c[side] - c_r, axis=1)
            near = dist <= gate * 0.5 * (size_r + gate_s[side]) + 0.05
            cands = [cands[i] for i in np.nonzero(near)[0]]
        best, best_s = None, -np.inf
        for i in cands:
            n = built[i]
            vis = float(d @ n.desc / max(np.linalg.norm(d) * np.linalg.norm(n.desc), 1e-8))
            spa = geometry.nn_ratio(pts, n.points, radius, n.tree()) if delta < 1 else 0.0
            s = delta * vis + (1 - delta) * spa
            if s > best_s:
                best, best_s = i, s
        if best is not None and best_s > tau:
            n = built[best]
            n.merge(
                r["region_id"],
                f,
                d,
                pts,
                r["bbox_px"],
                r["mask_png"],
                vs,
                cfg.voxel_m,
                cfg.max_points,
            )
            j = gate_idx[side].index(best)
            gate_c[side][j], gate_s[side][j] = n.extent()
        else:
            built.append(_Node(side, r["region_id"], f, d, pts, r["bbox_px"], r["mask_png"], vs))
            c_n, s_n = built[-1].extent()
            gate_idx[side].append(len(built) - 1)
            gate_c[side] = np.vstack([gate_c.get(side, np.zeros((0, 3))), c_n[None]])
            gate_s[side] = np.append(gate_s.get(side, np.zeros(0)), s_n)

    min_support = cfg.geo_min_support if geo else cfg.min_support
    # the costly checks run only on nodes seen often enough (the rest are dropped anyway)
    viewed = [k for k, n in enumerate(built) if len(set(n.frames)) >= min_views]
    cand = [built[k] for k in viewed]
    support = [0.0] * len(built)
    for k in viewed:
        support[k] = 1.0
    if min_support > 0 and cand:
        stride = int(fmeta["config"].get("frame_stride", 1))
        frames = [int(f) for f in _frames(len(rec), goal, stride)]
        sup = node_support(
            cand,
            regions,
            rec,
            goal,
            frames,
            min_alpha,
            dilate_px=2,
            tol_m=cfg.support_tol_m,
            goal_depth=goal_depth,
        )
        for k, v in zip(viewed, sup):
            support[k] = v
    wt_score = [1.0] * len(built)
    # the walkthrough recording, opened once for the consistency check and the box evidence
    walk = (
        ctx.episode.open_recording("walkthrough")
        if ctx.episode.has_recording("walkthrough")
        else None
    )
    if geo and cfg.geo_walkthrough_check and cand and walk is not None:
        wt = walkthrough_consistency(cand, walk, tol_m=cfg.geo_walkthrough_tol_m)
        for k, v in zip(viewed, wt):
            wt_score[k] = v
    keep = [
        len(set(n.frames)) >= min_views
        and support[k] >= min_support
        and wt_score[k] >= cfg.geo_walkthrough_min_score
        for k, n in enumerate(built)
    ]
    empty = np.zeros((0, 3), np.float32)
    # the other side and the box evidence only for the nodes kept (the others are many)
    others = [
        _other_side_points(n, rec, goal, poses, min_alpha, cfg) if keep[k] else empty
        for k, n in enumerate(built)
    ]
    ev_goal, ev_cur = [empty] * len(built), [empty] * len(built)
    ev_score: list[float | None] = [None] * len(built)
    live = [k for k in range(len(built)) if keep[k]]
    if cfg.evidence and live and walk is not None:
        g, c, sc = box_evidence([built[k] for k in live], [others[k] for k in live], rec, walk, cfg)
        for i, k in enumerate(live):
            ev_goal[k], ev_cur[k], ev_score[k] = g[i], c[i], sc[i]
    rows = []
    for k, n in enumerate(built):
        n_views = len(set(n.frames))
        _, bf, bbox, mpng = n.best
        other = others[k]
        kept = keep[k]
        rows.append(
            {
                "node_id": k,
                "side": n.side,
                "descriptor": n.desc.astype(np.float32).tolist(),
                "merge_count": n.count,
                "n_views": n_views,
                "region_ids": n.region_ids,
                "frames": n.frames,
                "best_frame": bf,
                "best_bbox_px": list(bbox),
                "best_mask_png": mpng,
                "refined_mask_png": mpng,
                "pixel": list(masks.central_pixel(masks.png_to_mask(mpng))),
                "centroid": np.median(n.points, axis=0).tolist(),
                "shape": geometry.shape_stats(n.points).tolist(),
                "points": n.points.tolist(),
                "other_points": other.tolist(),
                "goal_evidence": ev_goal[k].tolist(),
                "current_evidence": ev_cur[k].tolist(),
                "change_score": ev_score[k],
                "kept": kept,
                "drop_reason": ""
                if kept
                else (
                    f"seen in {n_views} < {min_views} frames"
                    if n_views < min_views
                    else f"support {support[k]:.2f} < {min_support}"
                    if support[k] < min_support
                    else f"walkthrough consistency {wt_score[k]:.2f}"
                ),
                "duplicate_of": -1,
            }
        )
    write_table(
        Path(ctx.out_dir) / "nodes.parquet",
        nodes_spec(dim),
        rows,
        config_hash=_hash(cfg),
        extra_metadata={"profile": profile, "stage": "nodes"},
    )
    write_meta(
        ctx.out_dir,
        "nodes",
        profile,
        asdict(cfg),
        descriptor_dim=dim,
        nodes=len(rows),
        kept=int(sum(r["kept"] for r in rows)),
        seconds=time.perf_counter() - t0,
    )


# --- refine -----------------------------------------------------------------------------------


def run_refine(ctx: Any) -> None:
    from splatr_data.tables import read_table, write_table

    cfg = ctx.config
    t0 = time.perf_counter()
    nodes_dir = ctx.input_dir("nodes")
    nmeta = read_meta(nodes_dir)
    profile = inherit_profile(cfg.profile, nodes_dir)
    dim = int(nmeta["descriptor_dim"])
    spec = nodes_spec(dim)
    rows = read_table(nodes_dir / "nodes.parquet", spec).to_pylist()
    rec = ctx.episode.open_recording("unshuffle")
    goal = open_goal_views(ctx.input_dir("render"))
    models: dict[str, Any] = {}
    predictor = None
    if profile == "foundation" and any(r["kept"] for r in rows):
        from splatr_pipeline.perception.models import load_sam

        predictor, info = load_sam(
            cfg.sam_variant, cfg.sam_path, device=ctx.device, allow_random=cfg.allow_random_weights
        )
        models["sam"] = info.to_dict()
    for r in rows:
        if not r["kept"]:
            continue
        f = r["best_frame"]
        rgb = rec.rgb(f) if r["side"] == "current" else np.asarray(goal.rgb(f))
        prior = masks.png_to_mask(r["best_mask_png"])
        h, w = prior.shape
        box = masks.expand_box(tuple(r["best_bbox_px"]), cfg.box_margin_px, w, h)
        if predictor is not None:
            predictor.set_image(np.ascontiguousarray(rgb))
            out, _, _ = predictor.predict(
                box=np.array(box, dtype=np.float32), multimask_output=False
            )
            refined = out[0].astype(bool)
            if not refined.any():
                refined = prior
        else:
            refined = masks.grabcut_refine(
                rgb,
                prior,
                tuple(r["best_bbox_px"]),
                margin_px=cfg.box_margin_px,
                iters=cfg.geo_grabcut_iters,
            )
        r["refined_mask_png"] = masks.mask_to_png(refined)
        r["pixel"] = list(masks.central_pixel(refined))
    prune_duplicates(rows, profile, cfg)
    write_table(
        Path(ctx.out_dir) / "nodes.parquet",
        spec,
        rows,
        config_hash=_hash(cfg),
        extra_metadata={"profile": profile, "stage": "refine"},
    )
    write_meta(
        ctx.out_dir,
        "refine",
        profile,
        asdict(cfg),
        models=models,
        descriptor_dim=dim,
        kept=int(sum(r["kept"] for r in rows)),
        seconds=time.perf_counter() - t0,
    )


def prune_duplicates(rows: list[dict[str, Any]], profile: str, cfg: Any) -> None:
    """Mark same-side duplicates in place (``kept`` False, ``duplicate_of``): foundation by
    descriptor cosine > ``duplicate_cosine``; geometric by point-cloud overlap >
    ``geo_duplicate_overlap``. The node with more merged regions survives."""
    live = sorted((r for r in rows if r["kept"]), key=lambda r: (-r["merge_count"], r["node_id"]))
    pts = {r["node_id"]: np.asarray(r["points"], np.float32).reshape(-1, 3) for r in live}
    survivors: list[dict[str, Any]] = []
    for r in live:
        dup = None
        for s in survivors:
            if s["side"] != r["side"]:
                continue
            if profile == "foundation":
                a, b = np.asarray(r["descriptor"]), np.asarray(s["descriptor"])
                same = (
                    float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-8))
                    > cfg.duplicate_cosine
                )
            else:
                close = (
                    np.linalg.norm(np.subtract(r["centroid"], s["centroid"]))
                    < cfg.geo_duplicate_max_centroid_m
                )
                same = close and (
                    geometry.overlap(pts[r["node_id"]], pts[s["node_id"]], 0.03)
                    > cfg.geo_duplicate_overlap
                )
            if same:
                dup = s
                break
        if dup is None:
            survivors.append(r)
        else:
            r["kept"], r["duplicate_of"] = False, dup["node_id"]
            r["drop_reason"] = f"duplicate of node {dup['node_id']}"


# --- match ------------------------------------------------------------------------------------


def sensor_colour_descriptors(
    rows: list[dict],
    rec: Any,
    bins: tuple[int, int, int],
    *,
    tol_m: float = 0.03,
    stride: int = 2,
    n_points: int = 300,
    min_pixels: int = 20,
) -> list[np.ndarray | None]:
    """Per node: the colour histogram of its points as a recording's camera saw them (the
    frame that confirms most of them: sensor depth at their depth ± ``tol_m``), over the
    confirmed pixels; None where fewer than ``min_pixels`` are confirmed. Goal nodes take the
    walkthrough (real images of the goal state, not the splat's renders), current nodes the
    exploration, so both sides' colours come from the same kind of image."""
    if not rows:
        return []
    K, poses = rec.intrinsics, rec.poses()
    samples = [
        geometry.cap_points(np.asarray(r["points"], np.float32).reshape(-1, 3), n_points)
        for r in rows
    ]
    owner = np.concatenate([np.full(len(p), k) for k, p in enumerate(samples)])
    pts = np.concatenate(samples)
    frames = list(range(0, len(rec), max(1, stride)))
    counts = np.zeros((len(frames), len(rows)))

    def confirmed(f: int, p: np.ndarray):
        uv, z = geometry.project(p, K, poses[f])
        u = np.floor(uv[:, 0]).astype(int)
        v = np.floor(uv[:, 1]).astype(int)
        ok = (z > 0.1) & (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
        d = np.zeros(len(p))
        d[ok] = rec.depth_m(f)[v[ok], u[ok]]
        ok &= (d > 0) & (np.abs(d - z) < tol_m + 0.01 * z)
        return ok, u, v

    for i, f in enumerate(frames):
        ok, _, _ = confirmed(f, pts)
        counts[i] = np.bincount(owner[ok], minlength=len(rows))
    out: list[np.ndarray | None] = []
    for k in range(len(rows)):
        i = int(np.argmax(counts[:, k]))
        if counts[i, k] < min_pixels:
            out.append(None)
            continue
        f = frames[i]
        ok, u, v = confirmed(f, np.asarray(rows[k]["points"], np.float32).reshape(-1, 3))
        mask = np.zeros((K.height, K.width), bool)
        mask[v[ok], u[ok]] = True
        if mask.sum() < min_pixels:
            out.append(None)
            continue
        out.append(descriptors.colour_histogram(rec.rgb(f), mask, bins))
    return out


def similarity_matrix(cur: list[dict], gol: list[dict], profile: str, cfg: Any) -> np.ndarray:
    """[len(cur), len(gol)]: descriptor cosine (foundation); colour·w + shape·(1−w) (geometric)."""
    if not cur or not gol:
        return np.zeros((len(cur), len(gol)), np.float32)
    cos = descriptors.cosine_matrix(
        np.array([r["descriptor"] for r in cur]), np.array([r["descriptor"] for r in gol])
    )
    if profile == "foundation":
        return cos
    shp = np.array(
        [[geometry.shape_similarity(a["shape"], b["shape"]) for b in gol] for a in cur], np.float32
    )
    w = cfg.geo_colour_weight
    return (w * cos + (1 - w) * shp).astype(np.float32)


def _side_evidence(r: dict, side: str) -> np.ndarray:
    """A node's surface in the goal (``side`` "goal") or now ("current"): the sensor depth in
    its box (nodes stage ``*_evidence``) where there is some, else its own points (its side)
    or ``other_points`` (the other side)."""
    ev = np.asarray(r.get(f"{side}_evidence") or [], np.float32).reshape(-1, 3)
    if len(ev):
        return ev
    key = "points" if r["side"] == side else "other_points"
    return np.asarray(r.get(key) or [], np.float32).reshape(-1, 3)


def exclusive_surfaces(
    goal_pts: np.ndarray, cur_pts: np.ndarray, tol_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The goal points with no current point within ``tol_m`` and the current points with no
    goal point within it: what changed, on each side (the rest of the box is the same in
    both states and tells the states apart no better than chance)."""
    from scipy.spatial import cKDTree

    if len(goal_pts) == 0 or len(cur_pts) == 0:
        return goal_pts, cur_pts
    dg, _ = cKDTree(cur_pts).query(goal_pts, k=1, distance_upper_bound=tol_m)
    dc, _ = cKDTree(goal_pts).query(cur_pts, k=1, distance_upper_bound=tol_m)
    return goal_pts[~np.isfinite(dg)], cur_pts[~np.isfinite(dc)]


def probe_rows(
    cur: list[dict], gol: list[dict], pairs: list[dict], max_points: int, tol_m: float
) -> list[dict[str, Any]]:
    """One "probe" row per kept node that no "open" pair explains (see ``MatchConfig.probes``),
    numbered after ``pairs``. A node of a "move" pair names it in ``pair_match_id``; its
    evidence is the node's own surface and the other side's surface under its best view."""
    in_open = {m["current_node_id"] for m in pairs if m["kind"] == "open"} | {
        m["goal_node_id"] for m in pairs if m["kind"] == "open"
    }
    moved = {("current", m["current_node_id"]): m["match_id"] for m in pairs if m["kind"] == "move"}
    moved |= {("goal", m["goal_node_id"]): m["match_id"] for m in pairs if m["kind"] == "move"}
    rows = []
    for r in cur + gol:
        nid = int(r["node_id"])
        if nid in in_open:
            continue
        is_cur = r["side"] == "current"
        g_pts, c_pts = exclusive_surfaces(
            _side_evidence(r, "goal"), _side_evidence(r, "current"), tol_m
        )
        rows.append(
            {
                "match_id": len(pairs) + len(rows),
                "kind": "probe",
                "similarity": 0.0,
                "displacement_m": 0.0,
                "overlap": 0.0,
                "gap_m": 0.0,
                "current_node_id": nid if is_cur else -1,
                "goal_node_id": -1 if is_cur else nid,
                "current_centroid": r["centroid"],
                "goal_centroid": r["centroid"],
                "current_frame": r["best_frame"],
                "current_pixel": r["pixel"],
                "current_bbox": r["best_bbox_px"],
                "goal_frame": r["best_frame"],
                "goal_pixel": r["pixel"],
                "goal_bbox": r["best_bbox_px"],
                "pair_match_id": moved.get((r["side"], nid), -1),
                "priority": float(r["n_views"]),
                "current_points": geometry.cap_points(c_pts, max_points).tolist(),
                "goal_points": geometry.cap_points(g_pts, max_points).tolist(),
            }
        )
    return rows


def run_match(ctx: Any) -> None:
    from splatr_data.errors import ConfigError
    from splatr_data.tables import read_table, write_table

    cfg = ctx.config
    t0 = time.perf_counter()
    ref_dir = ctx.input_dir("refine")
    rmeta = read_meta(ref_dir)
    profile = inherit_profile(cfg.profile, ref_dir)
    rows = read_table(
        ref_dir / "nodes.parquet", nodes_spec(int(rmeta["descriptor_dim"]))
    ).to_pylist()

    def changed(r: dict, least: float) -> bool:
        c = r.get("change_score")
        return c is None or c >= least

    cur = [r for r in rows if r["kept"] and r["side"] == "current" and changed(r, cfg.min_change)]
    gol = [r for r in rows if r["kept"] and r["side"] == "goal" and changed(r, cfg.min_change)]
    if cfg.method not in matching.MATCHERS:
        raise ConfigError(f"unknown matcher {cfg.method!r}; expected {sorted(matching.MATCHERS)}")
    dim = int(rmeta["descriptor_dim"])
    if profile == "geometric" and cfg.geo_sensor_colour and int(np.prod(cfg.geo_hist_bins)) == dim:
        # colours from sensor images on both sides (a goal node's own descriptor is taken from
        # splat renders, blurry where the splat is untrained)
        for side_rows, stage in ((cur, "unshuffle"), (gol, "walkthrough")):
            if not side_rows or not ctx.episode.has_recording(stage):
                continue
            got = sensor_colour_descriptors(
                side_rows, ctx.episode.open_recording(stage), tuple(cfg.geo_hist_bins)
            )
            for r, dsc in zip(side_rows, got):
                if dsc is not None:
                    r["descriptor"] = dsc.tolist()
    sim = similarity_matrix(cur, gol, profile, cfg)
    thr = cfg.geo_min_similarity if profile == "geometric" else cfg.min_similarity
    pairs = matching.MATCHERS[cfg.method](sim, thr)
    out = []
    cap = cfg.evidence_max_points

    def evidence(*clouds: np.ndarray) -> list:
        return geometry.cap_points(np.concatenate(clouds), cap).tolist()

    def open_evidence(a: dict, b: dict) -> tuple[list, list]:
        g, c = exclusive_surfaces(
            np.concatenate([_side_evidence(a, "goal"), _side_evidence(b, "goal")]),
            np.concatenate([_side_evidence(a, "current"), _side_evidence(b, "current")]),
            cfg.evidence_tol_m,
        )
        return evidence(g), evidence(c)

    for k, (i, j, s) in enumerate(pairs):
        a, b = cur[i], gol[j]
        pa_ = np.asarray(a["points"], np.float32).reshape(-1, 3)
        pb_ = np.asarray(b["points"], np.float32).reshape(-1, 3)
        disp = float(np.linalg.norm(np.asarray(a["centroid"]) - np.asarray(b["centroid"])))
        ov = geometry.overlap(pa_, pb_, cfg.overlap_radius_m)
        gap = geometry.gap(pa_, pb_)
        kind = matching.match_kind(
            disp,
            gap,
            open_max_displacement_m=cfg.open_max_displacement_m,
            open_max_gap_m=cfg.open_max_gap_m,
        )
        if kind == "open":
            ev_g, ev_c = open_evidence(a, b)
        else:  # a move: the two nodes' own points (where to pick, where it goes)
            ev_g = geometry.cap_points(pb_, cfg.move_max_points).tolist()
            ev_c = geometry.cap_points(pa_, cfg.move_max_points).tolist()
        out.append(
            {
                "match_id": k,
                "kind": kind,
                "similarity": s,
                "displacement_m": disp,
                "overlap": ov,
                "gap_m": gap,
                "current_node_id": a["node_id"],
                "goal_node_id": b["node_id"],
                "current_centroid": a["centroid"],
                "goal_centroid": b["centroid"],
                "current_frame": a["best_frame"],
                "current_pixel": a["pixel"],
                "current_bbox": a["best_bbox_px"],
                "goal_frame": b["best_frame"],
                "goal_pixel": b["pixel"],
                "goal_bbox": b["best_bbox_px"],
                "pair_match_id": -1,
                "priority": 0.0,
                # open: what changed in the two nodes' boxes, either side; move: node points
                "current_points": ev_c,
                "goal_points": ev_g,
            }
        )
    if cfg.probes:
        out += probe_rows(
            [r for r in cur if changed(r, cfg.probe_min_change)],
            [r for r in gol if changed(r, cfg.probe_min_change)],
            out,
            cap,
            cfg.evidence_tol_m,
        )
    write_table(
        Path(ctx.out_dir) / "matches.parquet",
        MATCHES,
        out,
        config_hash=_hash(cfg),
        extra_metadata={"profile": profile},
    )
    write_meta(
        ctx.out_dir,
        "match",
        profile,
        asdict(cfg),
        matches=len(out),
        current_nodes=len(cur),
        goal_nodes=len(gol),
        seconds=time.perf_counter() - t0,
    )


# --- direct runner (tests, benchmarks) ---------------------------------------------------------

CHAIN = ("features", "detect", "nodes", "refine", "match")
RUNS = {
    "features": run_features,
    "detect": run_detect,
    "nodes": run_nodes,
    "refine": run_refine,
    "match": run_match,
}
INPUTS = {
    "features": ("render",),
    "detect": ("render", "features", "pointcloud", "splat"),
    "nodes": ("render", "features", "detect"),
    "refine": ("render", "nodes"),
    "match": ("refine",),
}


def run_chain(
    episode: Any,
    render_dir: Path,
    work_dir: Path,
    configs: dict[str, Any] | None = None,
    *,
    device: str = "cpu",
    upstream: dict[str, Path] | None = None,
) -> dict[str, Path]:
    """Run the five perception stages in order into ``work_dir/<stage>`` without the stage cache
    (tests and benchmarks; ``splatr process`` uses the registry runner). ``upstream``: folders
    of the ``pointcloud`` / ``splat`` stages (or files in their layout) where the detect stage's
    3D test needs them. Returns stage folders."""
    import shutil

    from splatr_pipeline.perception.config import CONFIGS
    from splatr_pipeline.stages import StageContext

    configs = configs or {}
    dirs: dict[str, Path] = {"render": Path(render_dir)}
    dirs.update({k: Path(v) for k, v in (upstream or {}).items()})
    for name in CHAIN:
        out = Path(work_dir) / name
        if out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True)
        cfg = configs.get(name) or CONFIGS[name]()
        ctx = StageContext(
            episode=episode,
            config=cfg,
            device=device,
            out_dir=out,
            inputs={k: dirs[k] for k in INPUTS[name] if k in dirs},
            show_progress=False,
        )
        RUNS[name](ctx)
        dirs[name] = out
    return dirs
