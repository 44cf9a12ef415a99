"""Pure geometry of execution: poses, projection, pixels on an object, headings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splatr_data.types import CameraIntrinsics
from splatr_pipeline.execute.geometry import (
    agent_pose,
    backproject,
    best_heading,
    candidate_pixels,
    choose_horizon,
    in_view,
    project,
    wrap_deg,
)


def cam_pose(x: float, y: float, z: float, yaw_deg: float, horizon_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world for an agent at (x, y, z) looking along yaw, tilted down by horizon."""
    yaw, pit = math.radians(yaw_deg), math.radians(horizon_deg)
    fwd = np.array([math.cos(yaw) * math.cos(pit), math.sin(yaw) * math.cos(pit), -math.sin(pit)])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, (x, y, z)
    return T


INTR = CameraIntrinsics.from_vertical_fov(64, 48, 90.0)


def test_agent_pose_round_trip():
    p = agent_pose(cam_pose(1.0, 2.0, 1.5, 90.0, 30.0))
    assert (p.x, p.y, p.z) == pytest.approx((1.0, 2.0, 1.5))
    assert p.yaw_deg == pytest.approx(90.0)
    assert p.horizon_deg == pytest.approx(30.0)


def test_project_backproject_consistent():
    T = cam_pose(0.0, 0.0, 1.0, 30.0, 20.0)
    depth = np.full((48, 64), 2.0, np.float32)
    pts = backproject(depth, T, INTR)
    uv, z = project(pts.reshape(-1, 3), T, INTR)
    us, vs = np.meshgrid((np.arange(64) + 0.5) / 64, (np.arange(48) + 0.5) / 48)
    np.testing.assert_allclose(uv[:, 0], us.ravel(), atol=1e-9)
    np.testing.assert_allclose(uv[:, 1], vs.ravel(), atol=1e-9)
    np.testing.assert_allclose(z, 2.0)
    # the centre pixel looks along the optical axis
    centre = pts[24, 32]
    fwd = T[:3, 2]
    assert np.dot(centre - T[:3, 3], fwd) == pytest.approx(2.0, abs=1e-6)
    behind = T[:3, 3] - fwd
    assert not in_view(*project(behind[None], T, INTR))[0]


def test_candidate_pixels_lie_on_the_object_nearest_first():
    T = cam_pose(0.0, 0.0, 1.0, 0.0, 0.0)
    depth = np.full((48, 64), 4.0, np.float32)  # a far wall
    depth[20:30, 40:50] = 1.0  # a small object, right of centre
    target = backproject(depth, T, INTR)[25, 45] + T[:3, 2] * 0.02  # just inside its surface
    pix = candidate_pixels(depth, T, INTR, target, radius_m=0.1, limit=4)
    assert pix, "no pixel found on the object"
    for u, v in pix:
        assert 40 <= u * 64 < 50 and 20 <= v * 48 < 30
    assert abs(pix[0][0] * 64 - 45.5) <= 1.0 and abs(pix[0][1] * 48 - 25.5) <= 1.0
    # spread: no two candidates at the same spot
    assert len({(round(u, 3), round(v, 3)) for u, v in pix}) == len(pix)
    # out of reach: nothing
    assert candidate_pixels(depth, T, INTR, target, radius_m=0.1, max_range_m=0.5) == []
    # the object is gone (depth shows the wall): nothing under any pixel
    assert candidate_pixels(np.full((48, 64), 4.0, np.float32), T, INTR, target) == []


def test_headings_and_horizon():
    h, err = best_heading(np.zeros(2), np.array([0.0, 1.0]), 0.0, 90.0)
    assert h == pytest.approx(90.0) and err == pytest.approx(0.0)
    h, err = best_heading(np.zeros(2), np.array([1.0, 1.0]), 0.0, 90.0)
    assert err == pytest.approx(45.0)
    h, err = best_heading(np.zeros(2), np.array([1.0, 1.0]), 0.0, 30.0)
    assert err == pytest.approx(15.0)
    assert wrap_deg(190.0) == pytest.approx(-170.0) and wrap_deg(-180.0) == 180.0
    # an object on the floor 1 m ahead of a 1.5 m camera: look down (60 is closest to 56 deg)
    assert choose_horizon(np.array([0, 0, 1.5]), np.array([1.0, 0, 0]), (-30, 0, 30, 60)) == 60
    assert choose_horizon(np.array([0, 0, 1.5]), np.array([3.0, 0, 1.4]), (-30, 0, 30, 60)) == 0
