"""Point clouds of regions and their comparison: back-projection, voxel down-sampling, nearest-
neighbour overlap ("nnratio"), shape statistics. World frame z up, metres; cameras OpenCV with
``T_world_cam`` camera-to-world.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from splatr_data.types import CameraIntrinsics


def backproject(
    mask: np.ndarray,
    depth_m: np.ndarray,
    intrinsics: CameraIntrinsics,
    T_world_cam: np.ndarray,
    max_depth_m: float = np.inf,
) -> np.ndarray:
    """World points float32 [N, 3] of the pixels in ``mask`` with valid depth (pixel centres)."""
    sel = mask & (depth_m > 0) & (depth_m < max_depth_m) & np.isfinite(depth_m)
    v, u = np.nonzero(sel)
    z = depth_m[v, u].astype(np.float64)
    x = (u + 0.5 - intrinsics.cx) / intrinsics.fx * z
    y = (v + 0.5 - intrinsics.cy) / intrinsics.fy * z
    pts_cam = np.stack([x, y, z], axis=1)
    T = np.asarray(T_world_cam, dtype=np.float64)
    return (pts_cam @ T[:3, :3].T + T[:3, 3]).astype(np.float32)


def project(
    points_world: np.ndarray, intrinsics: CameraIntrinsics, T_world_cam: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (u, v) float [N, 2] and camera depth [N] of world points."""
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    p = np.asarray(points_world, dtype=np.float64) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * p[:, 0] / z + intrinsics.cx
        v = intrinsics.fy * p[:, 1] / z + intrinsics.cy
    return np.stack([u, v], axis=1), z


def voxel_downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point (the mean) per occupied voxel of side ``voxel_m``."""
    if len(points) == 0 or voxel_m <= 0:
        return points
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    sums = np.zeros((len(counts), 3), dtype=np.float64)
    np.add.at(sums, inv, points)
    return (sums / counts[:, None]).astype(np.float32)


def cap_points(points: np.ndarray, max_points: int, seed: int = 0) -> np.ndarray:
    """A deterministic random subset of at most ``max_points`` points."""
    if len(points) <= max_points:
        return points
    idx = np.random.default_rng(seed).choice(len(points), max_points, replace=False)
    return points[np.sort(idx)]


def nn_ratio(a: np.ndarray, b: np.ndarray, radius_m: float, tree_b: cKDTree | None = None) -> float:
    """Share of the points of ``a`` that have a point of ``b`` within ``radius_m`` (SplatR's
    spatial similarity). 0 when either cloud is empty."""
    if len(a) == 0 or len(b) == 0:
        return 0.0
    tree = tree_b if tree_b is not None else cKDTree(b)
    d, _ = tree.query(a, k=1, distance_upper_bound=radius_m)
    return float(np.isfinite(d).mean())


def overlap(a: np.ndarray, b: np.ndarray, radius_m: float) -> float:
    """Symmetric overlap: the larger of the two directed nn-ratios."""
    return max(nn_ratio(a, b, radius_m), nn_ratio(b, a, radius_m))


def gap(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance between a point of ``a`` and a point of ``b`` (m); inf if one is empty."""
    if len(a) == 0 or len(b) == 0:
        return float("inf")
    d, _ = cKDTree(b).query(a, k=1)
    return float(d.min())


def shape_stats(points: np.ndarray) -> np.ndarray:
    """float32 [4]: the three PCA extents (2·std along principal axes, descending, m) and the
    vertical extent (z range between the 5th and 95th percentile, m)."""
    if len(points) < 3:
        return np.zeros(4, dtype=np.float32)
    c = points - points.mean(0)
    ev = np.linalg.eigvalsh(np.cov(c.T.astype(np.float64)))[::-1]
    ext = 2.0 * np.sqrt(np.maximum(ev, 0.0))
    z = np.percentile(points[:, 2], [5, 95])
    return np.array([*ext, z[1] - z[0]], dtype=np.float32)


def shape_similarity(a: np.ndarray, b: np.ndarray, floor_m: float = 0.01) -> float:
    """Similarity in [0, 1] of two ``shape_stats`` vectors: exp(−mean |log ratio|)."""
    a = np.maximum(np.asarray(a, dtype=np.float64), floor_m)
    b = np.maximum(np.asarray(b, dtype=np.float64), floor_m)
    return float(np.exp(-np.mean(np.abs(np.log(a / b)))))
