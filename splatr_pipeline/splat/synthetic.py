"""A ray-cast synthetic room for tests and benchmarks without a simulator.

An axis-aligned box room (inside view) with axis-aligned box obstacles; every surface has a
smooth procedural colour. ``render_rgbd`` ray-casts exact RGB and depth (metres along the optical
axis) for OpenCV pinhole cameras; ``walkthrough_poses`` gives camera-to-world poses of an agent
turning on the spot at a few places, camera 1 m above the floor, z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from splatr_data.types import CameraIntrinsics


@dataclass(frozen=True)
class SyntheticRoom:
    size_m: tuple[float, float, float] = (3.0, 3.0, 2.2)
    #: obstacles as (min corner, max corner) in metres
    boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = field(
        default=(((0.4, 0.5, 0.0), (1.0, 1.1, 0.6)), ((2.0, 1.8, 0.0), (2.5, 2.6, 0.9)))
    )

    def colour(self, p: np.ndarray, surface: np.ndarray) -> np.ndarray:
        """Smooth colour [N,3] in [0,1] of world points p [N,3] on surface ids [N]."""
        base = np.array(
            [[0.8, 0.7, 0.6], [0.5, 0.6, 0.8], [0.7, 0.8, 0.5], [0.85, 0.5, 0.45]], np.float64
        )[surface % 4]
        f = 2.0 + (surface % 3)
        w = 0.18 * np.stack(
            [
                np.sin(f * p[:, 0] + 1.3 * p[:, 2]),
                np.sin(f * p[:, 1] - 0.7 * p[:, 0] + 1.0),
                np.cos(f * p[:, 2] + 0.9 * p[:, 1]),
            ],
            1,
        )
        return np.clip(base + w, 0.0, 1.0)

    def cast(self, origin: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ray distance t [N] and surface id [N] for unit-free direction vectors dirs [N,3]."""
        size = np.asarray(self.size_m)
        inv = 1.0 / np.where(np.abs(dirs) < 1e-12, 1e-12, dirs)
        # room: exit distance of the inside
        t1 = (0.0 - origin) * inv
        t2 = (size - origin) * inv
        tmax_axes = np.maximum(t1, t2)
        t_best = tmax_axes.min(1)
        axis = tmax_axes.argmin(1)
        side = (dirs[np.arange(len(dirs)), axis] > 0).astype(np.int64)
        surf = axis * 2 + side
        for bi, (lo, hi) in enumerate(self.boxes):
            lo_a, hi_a = np.asarray(lo), np.asarray(hi)
            a = (lo_a - origin) * inv
            b = (hi_a - origin) * inv
            tn = np.minimum(a, b).max(1)
            tf = np.maximum(a, b).min(1)
            hit = (tn <= tf) & (tn > 1e-6) & (tn < t_best)
            t_best = np.where(hit, tn, t_best)
            surf = np.where(hit, 6 + bi, surf)
        return t_best, surf

    def render_rgbd(
        self, T_world_cam: np.ndarray, K: CameraIntrinsics
    ) -> tuple[np.ndarray, np.ndarray]:
        """uint8 RGB [H,W,3] and float32 depth [H,W] (z along the optical axis)."""
        jj, ii = np.meshgrid(np.arange(K.width) + 0.5, np.arange(K.height) + 0.5)
        d_cam = np.stack([(jj - K.cx) / K.fx, (ii - K.cy) / K.fy, np.ones_like(jj)], -1).reshape(
            -1, 3
        )
        R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
        dirs = d_cam @ R.T
        tt, surf = self.cast(t, dirs)
        pts = t + dirs * tt[:, None]
        rgb = self.colour(pts, surf)
        depth = tt  # d_cam has z = 1, so the ray parameter is the z depth
        return (
            (rgb * 255 + 0.5).astype(np.uint8).reshape(K.height, K.width, 3),
            depth.astype(np.float32).reshape(K.height, K.width),
        )


def look_pose(position: np.ndarray, yaw_rad: float, pitch_rad: float = 0.0) -> np.ndarray:
    """Camera-to-world pose (OpenCV axes) at ``position`` looking along yaw (about z), pitch down."""
    fwd = np.array(
        [np.cos(yaw_rad) * np.cos(pitch_rad), np.sin(yaw_rad) * np.cos(pitch_rad),
         -np.sin(pitch_rad)]
    )  # fmt: skip
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, position
    return T


def walkthrough_poses(
    room: SyntheticRoom, n_spots: int = 3, n_yaw: int = 8, pitch_deg: float = 15.0, seed: int = 0
) -> list[np.ndarray]:
    """Poses turning on the spot at ``n_spots`` places, 1 m high, slight downward pitch."""
    rng = np.random.default_rng(seed)
    sx, sy, _ = room.size_m
    poses = []
    for s in range(n_spots):
        pos = np.array([sx * (0.3 + 0.4 * rng.random()), sy * (0.3 + 0.4 * rng.random()), 1.0])
        off = rng.random() * np.pi
        for k in range(n_yaw):
            pitch = np.radians(pitch_deg if (k + s) % 2 == 0 else pitch_deg * 2)
            poses.append(look_pose(pos, off + 2 * np.pi * k / n_yaw, pitch))
    return poses


def synthetic_views(
    n_spots: int = 3,
    n_yaw: int = 8,
    size: int = 64,
    seed: int = 0,
    room: SyntheticRoom | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, CameraIntrinsics]:
    """(rgb uint8 [T,H,W,3], depth [T,H,W], T_world_cam [T,4,4], intrinsics) at FOV 90."""
    room = room or SyntheticRoom()
    K = CameraIntrinsics.from_vertical_fov(size, size, 90.0)
    poses = walkthrough_poses(room, n_spots, n_yaw, seed=seed)
    rgbs, deps = zip(*(room.render_rgbd(T, K) for T in poses))
    return np.stack(rgbs), np.stack(deps), np.stack(poses), K
