"""Back-project posed RGB-D frames into a voxelised, coloured world point cloud.

SplatR's settings: voxel 0.015 m per frame, then 0.018 m over the whole walkthrough. Voxel
downsampling uses open3d when it is installed (``open3d-cpu``) and an equivalent numpy routine
otherwise (mean point and colour per voxel).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np

from splatr_data.types import CameraIntrinsics

log = logging.getLogger(__name__)


def backproject(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    K: CameraIntrinsics,
    T_world_cam: np.ndarray,
    *,
    min_depth_m: float = 0.05,
    max_depth_m: float = 10.0,
    stride: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """World points [N,3] (metres) and colours [N,3] in [0,1] of the valid depth pixels."""
    d = depth_m[::stride, ::stride]
    c = rgb[::stride, ::stride]
    ii, jj = np.nonzero((d > min_depth_m) & (d < max_depth_m) & np.isfinite(d))
    z = d[ii, jj].astype(np.float64)
    u = jj * stride + 0.5 * stride
    v = ii * stride + 0.5 * stride
    p_cam = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], 1)
    p_world = p_cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    return p_world.astype(np.float32), (c[ii, jj].astype(np.float32) / 255.0)


def voxel_downsample(
    points: np.ndarray, colors: np.ndarray, voxel_m: float, *, use_open3d: bool | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Mean point and colour per voxel of size ``voxel_m`` (open3d if available)."""
    if voxel_m <= 0 or len(points) == 0:
        return points, colors
    if use_open3d is None or use_open3d:
        try:
            import open3d as o3d
        except ImportError:
            if use_open3d:
                raise
            o3d = None
        if o3d is not None:
            pc = o3d.geometry.PointCloud()
            pc.points = o3d.utility.Vector3dVector(points.astype(np.float64))
            pc.colors = o3d.utility.Vector3dVector(colors.astype(np.float64))
            down = pc.voxel_down_sample(voxel_m)
            return (
                np.asarray(down.points, dtype=np.float32),
                np.asarray(down.colors, dtype=np.float32),
            )
    from splatr_pipeline.splat.train import voxel_downsample_np

    return voxel_downsample_np(points, colors, voxel_m)


def fuse_frames(
    frames: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]],
    K: CameraIntrinsics,
    *,
    frame_voxel_m: float = 0.015,
    global_voxel_m: float = 0.018,
    min_depth_m: float = 0.05,
    max_depth_m: float = 10.0,
    stride: int = 1,
    use_open3d: bool | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Fuse (rgb, depth_m, T_world_cam) frames; returns points, colours, raw point count."""
    pts_all, col_all = [], []
    n_raw = 0
    for rgb, depth, T in frames:
        p, c = backproject(rgb, depth, K, T, min_depth_m=min_depth_m, max_depth_m=max_depth_m,
                           stride=stride)  # fmt: skip
        n_raw += len(p)
        p, c = voxel_downsample(p, c, frame_voxel_m, use_open3d=use_open3d)
        pts_all.append(p)
        col_all.append(c)
    if not pts_all:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32), 0
    p, c = voxel_downsample(np.concatenate(pts_all), np.concatenate(col_all), global_voxel_m,
                            use_open3d=use_open3d)  # fmt: skip
    return p, c, n_raw


def write_points_ply(path, points: np.ndarray, colors: np.ndarray) -> None:
    """A plain coloured point-cloud PLY (x y z float, red green blue uchar)."""
    n = len(points)
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"),
                   ("b", "u1")])  # fmt: skip
    rec = np.empty(n, dt)
    rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
    c8 = np.clip(colors * 255 + 0.5, 0, 255).astype(np.uint8)
    rec["r"], rec["g"], rec["b"] = c8[:, 0], c8[:, 1], c8[:, 2]
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())
