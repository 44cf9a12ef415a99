"""AI2-THOR events and metadata to splatr's types: the one place Unity's conventions are converted.

Unity is left-handed with y up; splatr's world is right-handed with z up. A point maps as
(x, y, z)_unity -> (x, z, y)_world, i.e. ``p_world = S @ p_unity`` with the axis swap ``S``
(det -1). A Unity rotation matrix ``R_u`` (Euler angles applied z, then x, then y:
``R_u = Ry @ Rx @ Rz`` with the usual matrices) becomes ``S @ R_u @ S``, a proper rotation
(det +1) in the world frame. Camera poses are camera-to-world with OpenCV camera axes
(x right, y down, z forward); Unity's camera looks along its local +z with y up.

Works on plain metadata dicts (``event.metadata``), so it runs without a simulator.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from splatr_data.errors import CorruptFileError
from splatr_data.rotations import matrix_to_quat_wxyz
from splatr_data.types import CameraIntrinsics, ObjectState, Observation

#: the axis swap (x, y, z)_unity -> (x, z, y)_world; its own inverse
S = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
#: Unity camera axes (x right, y up, z forward) to OpenCV camera axes (x right, y down, z forward)
UNITY_CAM_TO_CV = np.diag([1.0, -1.0, 1.0])


def vec3(d: Mapping[str, Any]) -> np.ndarray:
    """A Unity ``{x, y, z}`` mapping as a float64 array (still in Unity's frame)."""
    return np.array([float(d["x"]), float(d["y"]), float(d["z"])], dtype=np.float64)


def unity_to_world(points: np.ndarray) -> np.ndarray:
    """Points [..., 3] from Unity (left-handed, y up) to splatr's world (right-handed, z up)."""
    return np.asarray(points, dtype=np.float64)[..., [0, 2, 1]]


def world_to_unity(points: np.ndarray) -> np.ndarray:
    return np.asarray(points, dtype=np.float64)[..., [0, 2, 1]]


def _rx(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def unity_euler_to_matrix(euler_deg: Mapping[str, Any] | np.ndarray) -> np.ndarray:
    """Unity's rotation matrix (in Unity coordinates) of Euler angles in degrees: z, then x,
    then y about the fixed axes."""
    e = vec3(euler_deg) if isinstance(euler_deg, Mapping) else np.asarray(euler_deg, float)
    return _ry(e[1]) @ _rx(e[0]) @ _rz(e[2])


def unity_rotation_to_world(R_unity: np.ndarray) -> np.ndarray:
    """A rotation matrix from Unity coordinates to world coordinates (det stays +1)."""
    return S @ np.asarray(R_unity, dtype=np.float64) @ S


def world_rotation_from_euler(euler_deg: Mapping[str, Any]) -> np.ndarray:
    """World-frame rotation matrix of a Unity Euler rotation."""
    return unity_rotation_to_world(unity_euler_to_matrix(euler_deg))


def box_corners_unity(obj: Mapping[str, Any]) -> tuple[np.ndarray, str]:
    """An object's 8 box corners in Unity's frame and which box they come from: the oriented
    box, else the axis-aligned box's corners, else the axis-aligned box's centre and size."""
    oobb = obj.get("objectOrientedBoundingBox")
    if oobb and oobb.get("cornerPoints"):
        return np.asarray(oobb["cornerPoints"], dtype=np.float64).reshape(8, 3), "oriented"
    aabb = obj.get("axisAlignedBoundingBox") or {}
    if aabb.get("cornerPoints"):
        return np.asarray(aabb["cornerPoints"], dtype=np.float64).reshape(8, 3), "axis_aligned"
    if aabb.get("center") and aabb.get("size"):
        c, half = vec3(aabb["center"]), vec3(aabb["size"]) / 2.0
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return c + signs * half, "axis_aligned"
    raise CorruptFileError(f"object {obj.get('name')!r} has no bounding box")


def object_state(obj: Mapping[str, Any]) -> ObjectState:
    """One entry of ``metadata["objects"]`` as a world-frame :class:`ObjectState`."""
    try:
        corners_u, _ = box_corners_unity(obj)
        R = world_rotation_from_euler(obj["rotation"])
        openable = bool(obj["openable"])
        return ObjectState(
            name=str(obj["name"]),
            category=str(obj["objectType"]),
            position=unity_to_world(vec3(obj["position"])),
            rotation_wxyz=matrix_to_quat_wxyz(R),
            box_corners=unity_to_world(corners_u),
            pickupable=bool(obj["pickupable"]),
            openable=openable,
            openness=float(obj["openness"])
            if openable and obj.get("openness") is not None
            else None,
            broken=bool(obj.get("isBroken", False)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptFileError(f"object {obj.get('name')!r}: bad metadata ({exc})") from None


def counts_for_metrics(obj: Mapping[str, Any]) -> bool:
    """The challenge scores the objects that are openable or have an oriented box."""
    return bool(obj.get("openable")) or obj.get("objectOrientedBoundingBox") is not None


def object_states(metadata: Mapping[str, Any], *, scored_only: bool = True) -> list[ObjectState]:
    """World-frame states of the objects in an event's metadata, sorted by name."""
    objs: Iterable[Mapping[str, Any]] = metadata.get("objects") or []
    if scored_only:
        objs = [o for o in objs if counts_for_metrics(o)]
    return [object_state(o) for o in sorted(objs, key=lambda o: o["name"])]


def camera_pose(metadata: Mapping[str, Any]) -> np.ndarray:
    """Camera-to-world 4x4 (OpenCV camera axes, z-up world) of the agent's camera."""
    agent = metadata["agent"]
    yaw = float(agent["rotation"]["y"])
    horizon = float(agent["cameraHorizon"])  # degrees, positive looks down
    R_unity_cam = _ry(yaw) @ _rx(horizon)
    T = np.eye(4)
    T[:3, :3] = S @ R_unity_cam @ UNITY_CAM_TO_CV
    T[:3, 3] = unity_to_world(vec3(metadata["cameraPosition"]))
    return T


def intrinsics(width: int, height: int, vfov_deg: float) -> CameraIntrinsics:
    """AI2-THOR's ``fieldOfView`` is Unity's vertical field of view."""
    return CameraIntrinsics.from_vertical_fov(width, height, vfov_deg)


def observation(event: Any) -> Observation:
    """An ``ai2thor.server.Event`` as an :class:`Observation` (depth in metres, 0 if invalid)."""
    md = event.metadata
    rgb = np.ascontiguousarray(event.frame, dtype=np.uint8)
    h, w = rgb.shape[:2]
    depth = getattr(event, "depth_frame", None)
    if depth is None:
        depth_m = np.zeros((h, w), dtype=np.float32)
    else:
        depth_m = np.nan_to_num(
            np.asarray(depth, dtype=np.float32), nan=0.0, posinf=0.0, neginf=0.0
        )
    return Observation(
        rgb=rgb,
        depth_m=depth_m,
        intrinsics=intrinsics(w, h, float(md.get("fov", 90.0))),
        T_world_cam=camera_pose(md),
    )


def instance_ids(metadata: Mapping[str, Any]) -> dict[str, int]:
    """A stable id (1..N, 0 is background) for every object name, by sorted name."""
    names = sorted(str(o["name"]) for o in metadata.get("objects") or [])
    return {n: i + 1 for i, n in enumerate(names)}


def segmentation(event: Any, ids: Mapping[str, int]) -> np.ndarray:
    """Instance ids [H, W] int32 from an event's instance masks (objectId -> mask)."""
    md = event.metadata
    id_to_name = {o["objectId"]: o["name"] for o in md.get("objects") or []}
    h, w = np.asarray(event.frame).shape[:2]
    out = np.zeros((h, w), dtype=np.int32)
    for object_id, mask in (getattr(event, "instance_masks", None) or {}).items():
        name = id_to_name.get(object_id)
        if name is not None and name in ids:
            out[np.asarray(mask, dtype=bool)] = ids[name]
    return out
