"""The occupancy map from synthetic depth: back-projection, floor estimate, layers, file format."""

from __future__ import annotations

import math

import numpy as np
import pytest

from recorders.agent.mapping import (
    MapConfig,
    OccupancyMap,
    backproject_depth,
    estimate_floor_z,
    pose_from_T,
)
from recorders.protocol import WorldSettings
from splatr_data.errors import CorruptFileError, FormatVersionError, NotFoundError
from splatr_data.types import CameraIntrinsics
from tests.recorders.agent_boxworld import Box, BoxWorld, living_room, room_boxes


def _look_down_T(height: float, pitch_deg: float) -> np.ndarray:
    """Camera at (0, 0, height) looking along +x, pitched down."""
    p = math.radians(pitch_deg)
    fwd = np.array([math.cos(p), 0.0, -math.sin(p)])
    right = np.array([0.0, -1.0, 0.0])
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = right, down, fwd, [0, 0, height]
    return T


def test_backprojected_floor_depth_lands_on_the_floor():
    intr = CameraIntrinsics.from_vertical_fov(32, 24, 90.0)
    T = _look_down_T(1.5, 45.0)
    # depth of the plane z = 0 seen from T: along each pixel ray with unit z_cam
    v, u = np.mgrid[0:24, 0:32]
    rays = np.stack(
        [(u + 0.5 - intr.cx) / intr.fx, (v + 0.5 - intr.cy) / intr.fy, np.ones(u.shape)], -1
    )
    dz = (rays @ T[:3, :3].T)[..., 2]
    depth = np.where(dz < 0, -1.5 / dz, 0.0).astype(np.float32)
    pts = backproject_depth(depth, intr.K, T)
    assert len(pts) == int((dz < 0).sum()) > 0
    np.testing.assert_allclose(pts[:, 2], 0.0, atol=1e-5)
    assert (pts[:, 0] > 0).all()  # in front of the camera
    far = backproject_depth(depth, intr.K, T, max_depth_m=2.0)
    assert 0 < len(far) < len(pts)


def test_pose_from_T_heading_and_pitch():
    pose = pose_from_T(_look_down_T(1.2, 30.0))
    assert pose.heading_rad == pytest.approx(0.0, abs=1e-9)
    assert pose.pitch_down_deg == pytest.approx(30.0)
    assert pose.z == pytest.approx(1.2)


def test_floor_estimate_prefers_the_lowest_large_surface():
    rng = np.random.default_rng(0)
    floor = rng.normal(0.02, 0.003, 3000)
    table = rng.normal(0.75, 0.003, 5000)  # larger than the floor in this view
    noise = rng.uniform(0.1, 1.4, 300)
    z = np.concatenate([floor, table, noise])
    assert estimate_floor_z(z, camera_z=1.5) == pytest.approx(0.02, abs=0.01)
    assert estimate_floor_z(table[:100], camera_z=1.5) is None  # too few points


def test_map_from_one_view_matches_the_room():
    w = living_room(WorldSettings(width=96, height=96))
    w.heading_deg, w.pitch_deg = 30.0, 30.0  # look across the room toward the table
    m = OccupancyMap.centred_on(w.xy, MapConfig())
    assert m.integrate(w.observe())
    assert m.floor_z == pytest.approx(0.0, abs=0.01)
    assert m.camera_height_m == pytest.approx(1.5, abs=0.01)
    gt_free = w.free_floor_mask(m.origin_xy, m.shape, m.resolution_m)
    free = m.free
    assert free.sum() > 200
    assert (free & ~gt_free).sum() / free.sum() < 0.01  # floor cells really are floor
    # the table's footprint is an obstacle, floor in front of it is free
    lo, hi = m.world_to_cell(np.array([2.0, 1.5])), m.world_to_cell(np.array([3.0, 2.3]))
    table = (slice(lo[0], hi[0]), slice(lo[1], hi[1]))
    seen_table = m.seen[table]
    assert seen_table.sum() > 20
    assert m.obstacle[table][seen_table].mean() > 0.9
    f = m.world_to_cell(np.array([1.6, 1.4]))
    assert m.free[f[0], f[1]]
    assert (m.seen >= m.free).all()


def test_low_clutter_below_the_obstacle_band_is_not_an_obstacle():
    rug = Box((1.5, 0.5, 0.0), (2.5, 1.5, 0.04))  # 4 cm high: floor
    w = BoxWorld(
        room_boxes(4.0, 3.0, [rug]),
        start_xy=(0.5, 1.0),
        settings=WorldSettings(width=64, height=64),
    )
    w.pitch_deg = 30.0
    m = OccupancyMap.centred_on(w.xy)
    m.integrate(w.observe())
    lo, hi = m.world_to_cell(np.array([1.5, 0.5])), m.world_to_cell(np.array([2.5, 1.5]))
    rug = (slice(lo[0], hi[0]), slice(lo[1], hi[1]))
    assert m.free[rug].sum() > 30
    assert not m.obstacle[rug].any()


def test_collision_marks_block_cells():
    m = OccupancyMap.centred_on(np.zeros(2), MapConfig(size_m=4.0))
    m.mark_collision(np.array([0.5, 0.0]), radius_m=0.05)
    c = m.world_to_cell(np.array([0.5, 0.0]))
    assert m.obstacle[c[0], c[1]]
    assert m.obstacle.sum() <= 9


def test_map_file_round_trip_and_errors(tmp_path):
    w = living_room(WorldSettings(width=48, height=48))
    w.pitch_deg = 30.0
    m = OccupancyMap.centred_on(w.xy)
    m.integrate(w.observe())
    m.mark_collision(np.array([1.0, 1.0]), 0.05)
    p = m.save(tmp_path / "explore_map.npz")
    back = OccupancyMap.load(p)
    np.testing.assert_array_equal(back.free, m.free)
    np.testing.assert_array_equal(back.obstacle, m.obstacle)
    np.testing.assert_array_equal(back.seen_hits, m.seen_hits)
    np.testing.assert_allclose(back.origin_xy, m.origin_xy)
    assert back.resolution_m == m.resolution_m and back.floor_z == m.floor_z
    assert back.config == m.config
    with np.load(p) as z:  # the documented keys other tools read
        assert {"free", "obstacle", "seen", "origin_xy", "resolution_m", "floor_z"} <= set(z.files)
        np.testing.assert_array_equal(z["obstacle"], m.obstacle)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(CorruptFileError):
        OccupancyMap.load(bad)
    with pytest.raises(NotFoundError):
        OccupancyMap.load(tmp_path / "missing.npz")
    d = dict(np.load(p))
    d["format_version"] = np.int64(99)
    np.savez(tmp_path / "future.npz", **d)
    with pytest.raises(FormatVersionError):
        OccupancyMap.load(tmp_path / "future.npz")
