"""Physics helpers on a built room: poses, boxes, rays, placement on surfaces, settling.

Pure numpy where possible; MuJoCo calls take the model ``m`` and data ``d`` explicitly.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from splatr_data.rotations import quat_wxyz_to_matrix, yaw_quat_wxyz

from .build import BuiltRoom, ObjectInfo, OpenableInfo, Surface

_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
#: rays see collision proxies (group 0) and structure (group 2)
RAY_GROUPS = np.array([1, 0, 1, 0, 0, 0], np.uint8)


def box_corners(center: np.ndarray, half: np.ndarray, pos: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World corners [8, 3] of a box given in a body frame (centre, half) at pose (pos, R)."""
    return pos + (center + _SIGNS * half) @ R.T


def object_corners(d: Any, info: ObjectInfo | OpenableInfo) -> np.ndarray:
    return box_corners(
        info.box_center, info.box_half, d.xpos[info.body], d.xmat[info.body].reshape(3, 3)
    )


def _box_frame(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(origin corner, axes [3,3] as rows, lengths [3]) of a box from its 8 corners (_SIGNS order)."""
    o = corners[0]
    axes = np.stack([corners[4] - o, corners[2] - o, corners[1] - o])
    lengths = np.linalg.norm(axes, axis=1)
    return o, axes / np.maximum(lengths[:, None], 1e-12), lengths


def _inside(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    o, axes, lengths = _box_frame(corners)
    local = (points - o) @ axes.T
    return np.all((local >= -1e-9) & (local <= lengths + 1e-9), axis=1)


def box_iou(a: np.ndarray, b: np.ndarray, n: int = 13) -> float:
    """3D IoU of two oriented boxes (corners [8, 3]) by sampling n^3 points in each."""
    t = (np.arange(n) + 0.5) / n
    grid = np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3)

    def samples(c: np.ndarray) -> tuple[np.ndarray, float]:
        o, axes, lengths = _box_frame(c)
        return o + (grid * lengths) @ axes, float(np.prod(lengths))

    pa, va = samples(a)
    pb, vb = samples(b)
    if va <= 0 or vb <= 0:
        return 0.0
    inter = 0.5 * (va * _inside(pa, b).mean() + vb * _inside(pb, a).mean())
    union = va + vb - inter
    return float(inter / union) if union > 0 else 0.0


def ray(
    m: Any, d: Any, origin: np.ndarray, direction: np.ndarray, exclude_body: int = -1
) -> tuple[float, int]:
    """Distance to the first geom along a unit ray (-1 if none) and that geom's id."""
    import mujoco

    geomid = np.array([-1], np.int32)
    dist = mujoco.mj_ray(
        m,
        d,
        np.asarray(origin, float),
        np.asarray(direction, float),
        RAY_GROUPS,
        1,
        exclude_body,
        geomid,
    )
    return float(dist), int(geomid[0])


def settle(room: BuiltRoom, d: Any, max_s: float = 1.5, chunk: int = 50, tol: float = 2e-3) -> None:
    """Step physics until the movable objects rest (max |qvel| < tol) or ``max_s`` passes."""
    import mujoco

    m = room.model
    d.qvel[:] = 0.0
    dofs = np.concatenate([np.arange(o.dof_adr, o.dof_adr + 6) for o in room.objects])
    steps = int(max_s / m.opt.timestep)
    done = 0
    while done < steps:
        mujoco.mj_step(m, d, nstep=chunk)
        done += chunk
        if np.abs(d.qvel[dofs]).max() < tol:
            break
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)


def set_free_pose(d: Any, info: ObjectInfo, pos: np.ndarray, quat: np.ndarray) -> None:
    d.qpos[info.qpos_adr : info.qpos_adr + 3] = pos
    d.qpos[info.qpos_adr + 3 : info.qpos_adr + 7] = quat / np.linalg.norm(quat)
    d.qvel[info.dof_adr : info.dof_adr + 6] = 0.0


def park(d: Any, info: ObjectInfo) -> None:
    set_free_pose(d, info, info.park_pos, np.array([1.0, 0, 0, 0]))


def support_below(
    room: BuiltRoom,
    d: Any,
    x: float,
    y: float,
    z0: float,
    exclude_body: int = -1,
    static_only: bool = True,
    geoms: frozenset[int] | None = None,
) -> float | None:
    """Height of the first surface below (x, y, z0); None if none, not static or not in ``geoms``."""
    dist, gid = ray(room.model, d, np.array([x, y, z0]), np.array([0.0, 0.0, -1.0]), exclude_body)
    if dist < 0 or gid < 0:
        return None
    if static_only and not room.static_body_mask[room.model.geom_bodyid[gid]]:
        return None
    if geoms is not None and gid not in geoms:
        return None
    return z0 - dist


def try_place(
    room: BuiltRoom,
    d: Any,
    info: ObjectInfo,
    surface: Surface,
    rng: np.random.Generator,
    placed: list[tuple[np.ndarray, float]],
    attempts: int = 40,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Sample an upright pose for ``info`` on ``surface`` clear of ``placed`` (xyz, radius).

    Returns (pos, quat) of the body, or None. The object must be parked (out of the way).
    """
    half = info.box_half
    r_obj = float(np.linalg.norm(half[:2]))
    for _ in range(attempts):
        x = (
            rng.uniform(surface.lo[0], surface.hi[0])
            if surface.hi[0] > surface.lo[0]
            else ((surface.lo[0] + surface.hi[0]) / 2)
        )
        y = (
            rng.uniform(surface.lo[1], surface.hi[1])
            if surface.hi[1] > surface.lo[1]
            else ((surface.lo[1] + surface.hi[1]) / 2)
        )
        z0 = float(surface.ray_z[rng.integers(len(surface.ray_z))])
        yaw = rng.uniform(0.0, 2 * math.pi)
        z = support_below(room, d, x, y, z0, geoms=surface.geoms or None)
        if z is None:
            continue
        q = yaw_quat_wxyz(yaw)
        R = quat_wxyz_to_matrix(q)
        # box centre above (x, y): the body origin is offset by the box centre
        c_world = R @ info.box_center
        pos = np.array([x - c_world[0], y - c_world[1], 0.0])
        foot = box_corners(info.box_center, half * np.array([0.85, 0.85, 1.0]), pos, R)[::2, :2]
        ok = True
        for fx, fy in foot:
            zf = support_below(room, d, fx, fy, z0, geoms=surface.geoms or None)
            if zf is None or abs(zf - z) > 0.015:
                ok = False
                break
        if not ok:
            continue
        for p, r in placed:
            if abs(p[2] - z) < 0.15 and np.hypot(p[0] - x, p[1] - y) < r + r_obj + 0.03:
                ok = False
                break
        if not ok:
            continue
        up, _ = ray(room.model, d, np.array([x, y, z + 0.005]), np.array([0.0, 0.0, 1.0]))
        if 0 <= up < 2 * half[2] + 0.03:
            continue
        pos[2] = z - info.collision_bottom + 0.003
        placed.append((np.array([x, y, z]), r_obj))
        return pos, q
    return None
