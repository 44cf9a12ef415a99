"""Point cloud back-projection and splat training on a ray-cast synthetic room (CPU, seconds)."""

from __future__ import annotations

import numpy as np
import pytest

from splatr_pipeline.splat.pointcloud import backproject, fuse_frames, voxel_downsample
from splatr_pipeline.splat.synthetic import SyntheticRoom, synthetic_views
from splatr_pipeline.splat.train import split_holdout, voxel_downsample_np


def test_backprojected_points_lie_on_the_room_surfaces():
    room = SyntheticRoom()
    rgb, dep, T, K = synthetic_views(1, 2, 32, room=room)
    p, c = backproject(rgb[0], dep[0], K, T[0])
    assert len(p) == 32 * 32 and c.min() >= 0 and c.max() <= 1
    size = np.asarray(room.size_m)
    on_wall = (np.abs(p) < 1e-3) | (np.abs(p - size) < 1e-3)
    on_box = np.zeros(len(p), bool)
    for lo, hi in room.boxes:
        inside = np.all((p > np.asarray(lo) - 1e-3) & (p < np.asarray(hi) + 1e-3), axis=1)
        on_box |= inside
    assert np.all(on_wall.any(1) | on_box)
    # colours: the point's colour is the recorded pixel's colour
    assert np.allclose(c[0], rgb[0, 0, 0] / 255.0)


def test_voxel_downsample_numpy_matches_open3d():
    pytest.importorskip("open3d")
    rng = np.random.default_rng(0)
    p = rng.random((5000, 3)).astype(np.float32)
    c = rng.random((5000, 3)).astype(np.float32)
    a = voxel_downsample(p, c, 0.1, use_open3d=True)
    b = voxel_downsample_np(p, c, 0.1)
    assert len(a[0]) == len(b[0])
    sa, sb = np.lexsort(a[0].T), np.lexsort(b[0].T)
    assert np.allclose(a[0][sa], b[0][sb], atol=1e-5)
    assert np.allclose(a[1][sa], b[1][sb], atol=1e-5)


def test_holdout_split():
    tr, ho = split_holdout(20, 8)
    assert ho == [4, 12] and sorted(tr + ho) == list(range(20)) and not set(tr) & set(ho)
    assert split_holdout(5, 0) == (list(range(5)), [])


def test_training_reaches_psnr_floor_and_improves():
    pytest.importorskip("torch")
    from splatr_pipeline.splat.train import preset, train_splat, views_from_arrays

    rgb, dep, T, K = synthetic_views(2, 4, 40, seed=1)
    pts, cols, _ = fuse_frames(zip(rgb, dep, T), K, use_open3d=False)
    views = views_from_arrays(rgb, dep, T, K.K)
    before = train_splat(pts, cols, views, preset("tiny", steps=0, width=40)).metrics
    res = train_splat(pts, cols, views, preset("tiny", steps=30, width=40))
    m = res.metrics
    assert m["steps"] == 30 and m["backend"] == "torch" and m["device"] == "cpu"
    assert m["n_heldout_views"] == 2 and m["n_gaussians"] == len(res.gaussians) > 1000
    assert m["heldout_psnr_db"] >= 26.0
    assert m["train_psnr_db"] > before["train_psnr_db"] + 1.0
    assert m["heldout_depth_abs_err_m"] < 0.1


@pytest.mark.sim
def test_training_on_a_recorded_embedded_episode_reaches_a_psnr_floor(tmp_path):
    """The tiny room's walkthrough, recorded by the MuJoCo world (64², 60 steps), fits to a
    held-out PSNR floor with the CPU test preset: the world's static lighting makes every view
    of a surface agree, which a splat can fit."""
    pytest.importorskip("torch")
    pytest.importorskip("mujoco")
    from dataclasses import replace

    from recorders.mujoco_world.episodes import episode_spec
    from recorders.mujoco_world.world import MujocoWorld
    from recorders.protocol import WorldSettings
    from recorders.record import record_stage
    from splatr_data.dataset import Dataset
    from splatr_data.types import StepBudget
    from splatr_pipeline.splat.train import preset, train_splat, views_from_recording

    spec = replace(episode_spec("tiny__dev__0"), budget=StepBudget(60, 1), width=64, height=64)
    world = MujocoWorld(WorldSettings(width=64, height=64))
    try:
        ep = Dataset.create(tmp_path / "ds").episode(spec.episode_id)
        ep.write_spec(spec)
        record_stage(world, spec, ep, "walkthrough")
    finally:
        world.close()
    rec = ep.open_recording("walkthrough")
    pts, cols, _ = fuse_frames(zip(rec.rgb_all(), rec.depth_m_all(), rec.poses()), rec.intrinsics,
                               use_open3d=False)  # fmt: skip
    m = train_splat(pts, cols, views_from_recording(rec), preset("tiny")).metrics
    assert m["n_heldout_views"] >= 5 and m["steps"] == 60
    assert m["heldout_psnr_db"] >= 27.0, m["heldout_psnr_db"]
