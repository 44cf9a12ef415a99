"""Access to the goal views (the splat rendered at each unshuffle pose) for perception.

The ``render`` stage's reader is ``splatr_pipeline.splat.render.read_goal_views(dir)``. For tests
and ablations an *oracle* goal view can stand in: images of the goal-state world itself at the
unshuffle poses, saved with :func:`write_oracle_goal_views` as ``oracle_goal_views.npz``. It is
clearly named and is never produced by a pipeline stage.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from splatr_data.errors import NotFoundError

ORACLE_FILE = "oracle_goal_views.npz"


class GoalViews(Protocol):
    """Rendered goal views, indexed by unshuffle frame index ``i``; ``frames`` lists the
    unshuffle frames that have a view."""

    frames: list[int]

    def __len__(self) -> int: ...
    def rgb(self, i: int) -> np.ndarray: ...  # uint8 [H, W, 3]
    def depth_m(self, i: int) -> np.ndarray: ...  # float32 [H, W], 0 = no surface
    def alpha(self, i: int) -> np.ndarray: ...  # float32 [H, W] in [0, 1]


class ArrayGoalViews:
    """Goal views held as arrays [T, H, W(, 3)]."""

    def __init__(self, rgb: np.ndarray, depth_m: np.ndarray, alpha: np.ndarray | None = None):
        self._rgb = np.asarray(rgb, dtype=np.uint8)
        self._depth = np.asarray(depth_m, dtype=np.float32)
        self._alpha = (
            (self._depth > 0).astype(np.float32) if alpha is None else np.asarray(alpha, np.float32)
        )
        self.frames = list(range(len(self._rgb)))

    def __len__(self) -> int:
        return len(self._rgb)

    def rgb(self, i: int) -> np.ndarray:
        return self._rgb[i]

    def depth_m(self, i: int) -> np.ndarray:
        return self._depth[i]

    def alpha(self, i: int) -> np.ndarray:
        return self._alpha[i]


def write_oracle_goal_views(
    folder: Path, rgb: np.ndarray, depth_m: np.ndarray, alpha: np.ndarray | None = None
) -> Path:
    """Save oracle goal views (tests/ablations only) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    alpha = (np.asarray(depth_m) > 0).astype(np.float32) if alpha is None else alpha
    path = folder / ORACLE_FILE
    np.savez_compressed(path, rgb=rgb, depth_m=depth_m, alpha=alpha, oracle=True)
    return path


def open_goal_views(render_dir: Path) -> GoalViews:
    """Goal views of a ``render`` stage folder (or an oracle folder, see module docstring)."""
    render_dir = Path(render_dir)
    oracle = render_dir / ORACLE_FILE
    if oracle.is_file():
        with np.load(oracle) as z:
            return ArrayGoalViews(z["rgb"], z["depth_m"], z["alpha"])
    try:
        from splatr_pipeline.splat.goal_views import read_goal_views
    except ImportError as exc:
        raise NotFoundError(f"no goal-view reader available ({exc})", render_dir) from None
    return FrameIndexedGoalViews(read_goal_views(render_dir))


class FrameIndexedGoalViews:
    """Goal views whose rows hold the unshuffle frames ``views.frame_index`` (the render stage's
    layout), addressed by unshuffle frame index."""

    def __init__(self, views: object):
        self._views = views
        index = list(getattr(views, "frame_index", None) or range(len(views)))
        self._row = {int(f): r for r, f in enumerate(index)}
        self.frames = sorted(self._row)

    def __len__(self) -> int:
        return len(self.frames)

    def _r(self, i: int) -> int:
        if i not in self._row:
            raise NotFoundError(f"no goal view for unshuffle frame {i}")
        return self._row[i]

    def rgb(self, i: int) -> np.ndarray:
        return np.asarray(self._views.rgb(self._r(i)))

    def depth_m(self, i: int) -> np.ndarray:
        return np.asarray(self._views.depth_m(self._r(i)), dtype=np.float32)

    def alpha(self, i: int) -> np.ndarray:
        return np.asarray(self._views.alpha(self._r(i)), dtype=np.float32)


def point_splat_goal_views(
    walkthrough: object,
    poses: np.ndarray,
    intrinsics: object,
    *,
    voxel_m: float = 0.015,
    frame_stride: int = 1,
    max_depth_m: float = 8.0,
) -> ArrayGoalViews:
    """Goal views rendered from the walkthrough recording alone: its frames back-projected into
    one coloured voxel cloud (the goal state), z-buffered at each pose of ``poses`` with a
    footprint of one voxel. A stand-in for the splat render (benchmarks, ablations, tests); it
    needs no simulator and no ground truth. Alpha is 1 where some point landed, else 0.
    """
    from splatr_pipeline.perception.geometry import backproject

    K = intrinsics
    wposes = walkthrough.poses()
    pts_l, col_l = [], []
    for i in range(0, len(walkthrough), frame_stride):
        d = walkthrough.depth_m(i)
        m = (d > 0) & (d < max_depth_m)
        pts_l.append(backproject(m, d, K, wposes[i]))
        col_l.append(walkthrough.rgb(i)[m].astype(np.float32))
    pts = np.concatenate(pts_l)
    col = np.concatenate(col_l)
    keys = np.floor(pts / voxel_m).astype(np.int64)
    _, first, inv = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    n = len(first)
    cnt = np.bincount(inv, minlength=n).astype(np.float32)
    P = np.stack([np.bincount(inv, pts[:, k], n) for k in range(3)], 1) / cnt[:, None]
    C = np.stack([np.bincount(inv, col[:, k], n) for k in range(3)], 1) / cnt[:, None]
    H, W = K.height, K.width
    rgb = np.zeros((len(poses), H, W, 3), np.uint8)
    depth = np.zeros((len(poses), H, W), np.float32)
    alpha = np.zeros((len(poses), H, W), np.float32)
    for t, T in enumerate(poses):
        Tcw = np.linalg.inv(T)
        pc = P @ Tcw[:3, :3].T + Tcw[:3, 3]
        z = pc[:, 2]
        ok = (z > 0.05) & (z < max_depth_m)
        pc, z, c = pc[ok], z[ok], C[ok]
        u = K.fx * pc[:, 0] / z + K.cx
        v = K.fy * pc[:, 1] / z + K.cy
        keep = (u > -8) & (u < W + 8) & (v > -8) & (v < H + 8)
        u, v, z, c = u[keep], v[keep], z[keep], c[keep]
        order = np.argsort(-z)  # far to near: with repeated indices the last (nearest) wins
        u, v, z, c = u[order], v[order], z[order], c[order]
        half = np.clip(np.round(0.6 * voxel_m * K.fx / z), 0, 6).astype(int)  # footprint, px
        zbuf = np.full(H * W, np.inf, np.float32)
        cbuf = np.zeros((H * W, 3), np.float32)
        for rad in range(int(half.max()) + 1 if len(half) else 0):
            sel = np.nonzero(half >= rad)[0]
            for dy in range(-rad, rad + 1):
                for dx in range(-rad, rad + 1):
                    if max(abs(dx), abs(dy)) != rad:
                        continue  # ring ``rad`` only: rings inside were done before
                    x = np.floor(u[sel]).astype(int) + dx
                    y = np.floor(v[sel]).astype(int) + dy
                    inside = (x >= 0) & (x < W) & (y >= 0) & (y < H)
                    idx = y[inside] * W + x[inside]
                    zs, cs = z[sel][inside], c[sel][inside]
                    tmp = np.full(H * W, np.inf, np.float32)
                    tmp[idx] = zs
                    src = np.full(H * W, -1, np.int64)
                    src[idx] = np.arange(len(idx))
                    better = tmp < zbuf
                    zbuf[better] = tmp[better]
                    cbuf[better] = cs[src[better]]
        hit = np.isfinite(zbuf)
        depth[t] = np.where(hit, zbuf, 0).reshape(H, W)
        alpha[t] = hit.reshape(H, W)
        rgb[t] = np.clip(cbuf, 0, 255).astype(np.uint8).reshape(H, W, 3)
    return ArrayGoalViews(rgb, depth, alpha)
