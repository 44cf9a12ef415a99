"""Pure geometry for execution: agent pose from a camera pose, projection of world points into a
view, choosing the pixel to act on, and choosing viewpoints that see a target.

Frames: world right-handed z-up (metres); camera OpenCV (x right, y down, z forward);
``T_world_cam`` is camera-to-world. Normalised pixels (u, v) are in [0, 1] of width/height,
like the action space's ``x, y``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from splatr_data.types import CameraIntrinsics


@dataclass(frozen=True)
class AgentPose:
    """Where the agent's camera is: position (m), heading (deg, CCW from +x) and horizon
    (deg, positive = looking down, like AI2-THOR's horizon)."""

    x: float
    y: float
    z: float
    yaw_deg: float
    horizon_deg: float


def agent_pose(T_world_cam: np.ndarray) -> AgentPose:
    """Decompose a camera-to-world pose into position, heading and horizon."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    fwd = T[:3, 2]
    yaw = math.degrees(math.atan2(fwd[1], fwd[0]))
    horizon = math.degrees(math.asin(float(np.clip(-fwd[2], -1.0, 1.0))))
    return AgentPose(float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), yaw, horizon)


def wrap_deg(a: float) -> float:
    """Angle in (-180, 180]."""
    a = (a + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


def project(
    points_world: np.ndarray, T_world_cam: np.ndarray, intr: CameraIntrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """Project world points [N, 3] into the view: normalised pixels [N, 2] and depth z [N] (m).

    Points behind the camera get z <= 0; callers filter them.
    """
    P = np.atleast_2d(np.asarray(points_world, dtype=np.float64))
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, dtype=np.float64))
    pc = P @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = pc[:, 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    px = intr.fx * pc[:, 0] / zs + intr.cx
    py = intr.fy * pc[:, 1] / zs + intr.cy
    uv = np.stack([px / intr.width, py / intr.height], axis=1)
    return uv, z


def backproject(depth_m: np.ndarray, T_world_cam: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """World points [H, W, 3] of every pixel of a depth image (NaN where depth is 0/invalid)."""
    h, w = depth_m.shape
    sx, sy = w / intr.width, h / intr.height
    fx, fy, cx, cy = intr.fx * sx, intr.fy * sy, intr.cx * sx, intr.cy * sy
    us, vs = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    z = np.where((depth_m > 0) & np.isfinite(depth_m), depth_m, np.nan).astype(np.float64)
    pc = np.stack([(us - cx) / fx * z, (vs - cy) / fy * z, z], axis=-1)
    T = np.asarray(T_world_cam, dtype=np.float64)
    return pc @ T[:3, :3].T + T[:3, 3]


def in_view(uv: np.ndarray, z: np.ndarray, margin: float = 0.02) -> np.ndarray:
    """Which projected points fall inside the image (with a margin) and in front of the camera."""
    uv = np.atleast_2d(uv)
    return (
        (z > 0.05)
        & (uv[:, 0] >= margin)
        & (uv[:, 0] <= 1 - margin)
        & (uv[:, 1] >= margin)
        & (uv[:, 1] <= 1 - margin)
    )


def candidate_pixels(
    depth_m: np.ndarray,
    T_world_cam: np.ndarray,
    intr: CameraIntrinsics,
    target_world: np.ndarray,
    *,
    radius_m: float = 0.12,
    max_range_m: float | None = None,
    limit: int = 8,
    min_sep: float = 0.03,
) -> list[tuple[float, float]]:
    """Pixels (normalised) whose observed 3D point lies within ``radius_m`` of the target, best
    first (closest to the target's centre), spread at least ``min_sep`` apart (normalised).

    This is the "is the object under the pixel" test: a pixel whose observed surface is far from
    the perceived object centre shows something else (an occluder, the table behind).
    """
    pts = backproject(depth_m, T_world_cam, intr)
    d = np.linalg.norm(pts - np.asarray(target_world, dtype=np.float64)[None, None, :], axis=-1)
    ok = np.isfinite(d) & (d < radius_m)
    if max_range_m is not None:
        cam = np.asarray(T_world_cam)[:3, 3]
        rng = np.linalg.norm(pts - cam, axis=-1)
        ok &= np.isfinite(rng) & (rng <= max_range_m)
    if not ok.any():
        return []
    h, w = depth_m.shape
    ys, xs = np.nonzero(ok)
    order = np.argsort(d[ys, xs], kind="stable")
    return spread_pixels(
        (((xs[i] + 0.5) / w, (ys[i] + 0.5) / h) for i in order), limit=limit, min_sep=min_sep
    )


def spread_pixels(
    uvs: Iterable[tuple[float, float]], *, limit: int, min_sep: float = 0.03
) -> list[tuple[float, float]]:
    """The first ``limit`` of ``uvs`` (normalised pixels, best first) that each lie at least
    ``min_sep`` (L1, normalised) from every pixel kept before them."""
    picked: list[tuple[float, float]] = []
    for u, v in uvs:
        if len(picked) >= limit:
            break
        if all(abs(u - pu) + abs(v - pv) >= min_sep for pu, pv in picked):
            picked.append((float(u), float(v)))
    return picked


def choose_horizon(
    cam_xyz: np.ndarray,
    target_world: np.ndarray,
    horizons_deg: tuple[float, ...],
) -> float:
    """The allowed horizon that puts the target nearest the image's vertical centre."""
    dx = float(np.linalg.norm(np.asarray(target_world[:2]) - np.asarray(cam_xyz[:2])))
    dz = float(cam_xyz[2] - target_world[2])
    want = math.degrees(math.atan2(dz, max(dx, 1e-6)))
    return min(horizons_deg, key=lambda h: abs(h - want))


def heading_to(cam_xy: np.ndarray, target_xy: np.ndarray) -> float:
    """Heading (deg, CCW from +x) from a position to a target."""
    d = np.asarray(target_xy, dtype=np.float64) - np.asarray(cam_xy, dtype=np.float64)
    return math.degrees(math.atan2(d[1], d[0]))


def best_heading(
    cam_xy: np.ndarray, target_xy: np.ndarray, start_yaw_deg: float, rotate_deg: float
) -> tuple[float, float]:
    """Among headings reachable by rotations of ``rotate_deg`` from ``start_yaw_deg``, the one
    closest to facing the target; returns (heading, absolute angular error) in degrees."""
    want = heading_to(cam_xy, target_xy)
    n = max(1, round(360.0 / rotate_deg))
    best = min(
        (wrap_deg(start_yaw_deg + k * rotate_deg) for k in range(n)),
        key=lambda h: abs(wrap_deg(want - h)),
    )
    return best, abs(wrap_deg(want - best))
