"""A tiny analytic world of axis-aligned boxes, ray-cast with numpy: for tests and benchmarks of
perception where no simulator runs. Not a world backend; it renders RGB, depth (metres along the
optical axis) and instance ids for OpenCV cameras (``T_world_cam`` camera-to-world, z-up world).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from splatr_data.types import CameraIntrinsics


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``lo``..``hi`` (world, m) of one colour (uint8 RGB) and instance id."""

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    rgb: tuple[int, int, int]
    instance: int
    movable: bool = False

    def moved(self, dx: float, dy: float, dz: float = 0.0) -> Box:
        d = np.array([dx, dy, dz])
        return replace(self, lo=tuple(np.add(self.lo, d)), hi=tuple(np.add(self.hi, d)))


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-world pose of an OpenCV camera at ``eye`` looking at ``target`` (z-up world)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def render(
    boxes: list[Box], intrinsics: CameraIntrinsics, T_world_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb uint8 [H, W, 3], depth_m float32 [H, W], instance int32 [H, W]; 0 = nothing hit).

    Faces are shaded by their normal (fixed light) and a fine checker so that colour varies.
    """
    K = intrinsics
    v, u = np.mgrid[0 : K.height, 0 : K.width].astype(np.float64)
    d_cam = np.stack([(u + 0.5 - K.cx) / K.fx, (v + 0.5 - K.cy) / K.fy, np.ones_like(u)], -1)
    R, o = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d = d_cam.reshape(-1, 3) @ R.T
    n = len(d)
    best_t = np.full(n, np.inf)
    best_i = np.full(n, -1)
    best_axis = np.zeros(n, int)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
    for k, b in enumerate(boxes):
        lo, hi = np.asarray(b.lo), np.asarray(b.hi)
        t1, t2 = (lo - o) * inv, (hi - o) * inv
        tmin3 = np.where(np.isnan(np.minimum(t1, t2)), -np.inf, np.minimum(t1, t2))
        tmax3 = np.where(np.isnan(np.maximum(t1, t2)), np.inf, np.maximum(t1, t2))
        tmin, tmax = tmin3.max(1), tmax3.min(1)
        inside = np.all((o > lo) & (o < hi))
        t = np.where(inside, tmax, tmin)
        hit = (tmax >= np.maximum(tmin, 1e-6)) & (t > 1e-6) & (t < best_t)
        best_t[hit] = t[hit]
        best_i[hit] = k
        best_axis[hit] = np.where(inside, tmax3.argmin(1), tmin3.argmax(1))[hit]
    depth = np.where(np.isfinite(best_t), best_t, 0.0)
    rgb = np.zeros((n, 3))
    inst = np.zeros(n, np.int32)
    pts = o + d * depth[:, None]
    shade = np.array([0.8, 0.65, 1.0])[best_axis]
    checker = (
        np.floor(pts[:, 0] / 0.1) + np.floor(pts[:, 1] / 0.1) + np.floor(pts[:, 2] / 0.1)
    ) % 2
    for k, b in enumerate(boxes):
        sel = best_i == k
        rgb[sel] = np.asarray(b.rgb, float) * shade[sel, None] * (0.9 + 0.1 * checker[sel, None])
        inst[sel] = b.instance
    return (
        np.clip(rgb, 0, 255).astype(np.uint8).reshape(K.height, K.width, 3),
        depth.astype(np.float32).reshape(K.height, K.width),
        inst.reshape(K.height, K.width),
    )


def room(seed: int = 0) -> list[Box]:
    """Goal-state room: floor, walls, a table, a shelf, a cabinet, and small movable boxes."""
    rng = np.random.default_rng(seed)
    out = [
        Box("floor", (-2.5, -2.5, -0.1), (2.5, 2.5, 0.0), (150, 140, 120), 1),
        Box("wall_n", (-2.5, 2.5, 0.0), (2.5, 2.6, 2.5), (200, 200, 190), 2),
        Box("wall_s", (-2.5, -2.6, 0.0), (2.5, -2.5, 2.5), (190, 200, 200), 3),
        Box("wall_e", (2.5, -2.5, 0.0), (2.6, 2.5, 2.5), (200, 190, 200), 4),
        Box("wall_w", (-2.6, -2.5, 0.0), (-2.5, 2.5, 2.5), (195, 195, 205), 5),
        Box("table", (-0.6, 0.8, 0.0), (0.6, 1.6, 0.7), (120, 80, 50), 6),
        Box("shelf", (1.6, -1.0, 0.0), (2.2, 1.0, 0.5), (90, 90, 110), 7),
        Box("cabinet", (-2.2, -1.2, 0.0), (-1.7, -0.2, 0.8), (170, 150, 110), 8),
        Box("cabinet_door", (-1.7, -1.1, 0.1), (-1.68, -0.3, 0.7), (160, 120, 80), 9, True),
    ]
    palette = [
        (220, 30, 30),
        (30, 180, 40),
        (40, 60, 220),
        (230, 200, 20),
        (200, 40, 200),
        (20, 200, 200),
    ]
    spots = [
        (-0.4, 1.0, 0.7),
        (0.0, 1.3, 0.7),
        (0.35, 0.95, 0.7),
        (1.75, -0.6, 0.5),
        (1.8, 0.5, 0.5),
        (1.9, 0.0, 0.5),
    ]
    for j, (x, y, z) in enumerate(spots):
        s = rng.uniform(0.1, 0.18, 3)
        out.append(
            Box(f"obj{j}", (x, y, z), (x + s[0], y + s[1], z + s[2]), palette[j], 10 + j, True)
        )
    return out


def shuffled(
    goal: list[Box], seed: int, n_moved: int = 2, open_door: bool = True
) -> tuple[list[Box], list[str]]:
    """Unshuffle-state room: ``n_moved`` objects moved to the floor or another surface, and the
    cabinet door pulled out by 0.12 m. Returns the boxes and the names of changed objects."""
    rng = np.random.default_rng(seed)
    objs = [b for b in goal if b.name.startswith("obj")]
    moved = list(rng.choice(len(objs), n_moved, replace=False))
    targets = [(-1.0, 0.3, 0.0), (0.8, -1.2, 0.0), (-0.3, -1.5, 0.0), (1.0, 1.8, 0.0)]
    out, names = [], []
    k = 0
    for b in goal:
        if b.name.startswith("obj") and objs.index(b) in moved:
            x, y, z = targets[k % len(targets)]
            k += 1
            out.append(b.moved(x - b.lo[0], y - b.lo[1], z - b.lo[2]))
            names.append(b.name)
        elif b.name == "cabinet_door" and open_door:
            out.append(b.moved(0.12, 0.0))
            names.append(b.name)
        else:
            out.append(b)
    return out, names


def tour(n: int = 24, height_m: float = 1.3) -> list[np.ndarray]:
    """Camera poses of a walk around the room centre, looking at points on the surfaces."""
    poses = []
    for i in range(n):
        a = 2 * np.pi * i / n
        eye = np.array([0.3 * np.cos(a), 0.3 * np.sin(a) - 0.2, height_m])
        target = np.array([2.0 * np.cos(a), 2.0 * np.sin(a), 0.35])
        poses.append(look_at(eye, target))
    return poses


def write_synthetic_episode(
    episode,
    render_dir,
    *,
    seed: int = 0,
    n_frames: int = 24,
    size: int = 224,
    with_ground_truth: bool = True,
    n_moved: int = 2,
) -> list[str]:
    """Record an unshuffle tour of the shuffled box room into ``episode`` (an EpisodeStore) and
    write *oracle* goal views (the goal-state room at the same poses) into ``render_dir``.

    With ``with_ground_truth`` the recording also holds instance segmentation and object states
    (for scoring); without, it holds none. Returns the names of the changed objects.
    """
    from pathlib import Path

    from splatr_data.recording import RecordingWriter
    from splatr_data.types import Observation
    from splatr_pipeline.perception.goal_views import write_oracle_goal_views

    K = CameraIntrinsics.from_vertical_fov(size, size, 90.0)
    goal = room(seed)
    cur, changed = shuffled(goal, seed + 1, n_moved=n_moved)
    poses = tour(n_frames)
    names = {b.instance: b.name for b in cur}
    g_rgb, g_depth = [], []
    with RecordingWriter(
        episode.recording_dir("unshuffle"),
        K,
        "unshuffle",
        with_seg=with_ground_truth,
        expected_frames=n_frames,
    ) as w:
        for i, T in enumerate(poses):
            rgb, depth, inst = render(cur, K, T)
            objects = [_state(b) for b in cur] if with_ground_truth else None
            w.append(
                Observation(rgb, depth, K, T),
                step=i,
                objects=objects,
                seg=inst if with_ground_truth else None,
                seg_names=names if with_ground_truth else None,
            )
            gr, gd, _ = render(goal, K, T)
            g_rgb.append(gr)
            g_depth.append(gd)
    write_oracle_goal_views(Path(render_dir), np.stack(g_rgb), np.stack(g_depth))
    if with_ground_truth:
        episode.write_ground_truth("goal", [_state(b) for b in goal])
        episode.write_ground_truth("start", [_state(b) for b in cur])
    return changed


def _state(b: Box):
    from splatr_data.types import ObjectState

    openable = b.name == "cabinet_door"
    return ObjectState(
        b.name,
        b.name.rstrip("0123456789"),
        np.add(b.lo, b.hi) / 2,
        np.array([1.0, 0.0, 0.0, 0.0]),
        _corners(b),
        b.movable and not openable,
        openable,
        # the door slides out: openness = how far out, over its 0.12 m travel
        openness=(b.lo[0] + 1.7) / 0.12 if openable else None,
    )


def _corners(b: Box) -> np.ndarray:
    lo, hi = np.asarray(b.lo), np.asarray(b.hi)
    return np.array([[(hi if k & m else lo)[a] for a, m in enumerate((1, 2, 4))] for k in range(8)])


def write_goal_cloud(
    out_dir,
    *,
    seed: int = 0,
    n_frames: int = 24,
    size: int = 224,
    voxel_m: float = 0.018,
    height_m: float = 1.1,
):
    """A walkthrough of the goal-state room fused into a voxel cloud, written in the
    ``pointcloud`` stage's layout (``points.npz``: points [N, 3] float32 world m, colors [N, 3]
    in [0, 1]); the tour is lower than the unshuffle tour so the views differ. Returns the dir."""
    from pathlib import Path

    from splatr_pipeline.perception import geometry

    K = CameraIntrinsics.from_vertical_fov(size, size, 90.0)
    goal = room(seed)
    pts, cols = [], []
    for T in tour(n_frames, height_m=height_m):
        rgb, depth, _ = render(goal, K, T)
        ok = depth > 0
        pts.append(geometry.backproject(ok, depth, K, T))
        cols.append(rgb[ok].astype(np.float32) / 255.0)
    p, c = np.concatenate(pts), np.concatenate(cols)
    keys = np.floor(p / voxel_m).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    sums = np.zeros((len(counts), 6))
    np.add.at(sums, inv, np.concatenate([p, c], axis=1))
    mean = sums / counts[:, None]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        out / "points.npz",
        points=mean[:, :3].astype(np.float32),
        colors=mean[:, 3:].astype(np.float32),
    )
    return out
