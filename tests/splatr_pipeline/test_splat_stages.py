"""pointcloud → splat → render through the stage runner on a tiny synthetic episode (CPU)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("torch")

from splatr_data.dataset import Dataset
from splatr_data.recording import RecordingWriter
from splatr_data.types import (
    CameraIntrinsics,
    EpisodeSpec,
    Observation,
)
from splatr_pipeline.splat.goal_views import load_splat, read_goal_views
from splatr_pipeline.splat.ply import read_ply
from splatr_pipeline.splat.stages import SplatConfig
from splatr_pipeline.splat.synthetic import SyntheticRoom, look_pose, walkthrough_poses
from splatr_pipeline.stages import ProcessOptions, run_stages

GOAL = SyntheticRoom()
SHUFFLED = SyntheticRoom(boxes=(((1.6, 0.4, 0.0), (2.2, 1.0, 0.6)), GOAL.boxes[1]))
K48 = CameraIntrinsics.from_vertical_fov(48, 48, 90.0)
UNSHUFFLE_POSES = [look_pose(np.array([1.5, 2.2, 1.0]), a, np.radians(35)) for a in (4.4, 4.8)]


def record(path, room, poses, stage):
    with RecordingWriter(path, K48, stage, expected_frames=len(poses)) as w:
        for i, T in enumerate(poses):
            rgb, depth = room.render_rgbd(T, K48)
            w.append(Observation(rgb, depth, K48, T), step=i)


@pytest.fixture
def episode(tmp_path):
    ds = Dataset.create(tmp_path / "ds")
    ep = ds.episode("synth__dev__0")
    ep.write_spec(EpisodeSpec("synth__dev__0", "synthetic", "synth", "dev", 0, seed=0))
    record(ep.recording_dir("walkthrough"), GOAL, walkthrough_poses(GOAL, 2, 5, seed=1),
           "walkthrough")  # fmt: skip
    record(ep.recording_dir("unshuffle"), SHUFFLED, UNSHUFFLE_POSES, "unshuffle")
    for s in ("walkthrough", "unshuffle"):
        ep.register_recording(s)
    return ds, ep


def test_presets_per_device():
    assert SplatConfig.for_options(device="cpu").preset == "demo"
    assert SplatConfig.for_options(device="cuda").preset == "full"
    full = SplatConfig.for_options(device="cuda")
    assert full.steps == 7000 and full.width == 0 and full.backend == "auto"
    assert SplatConfig.for_options(preset="tiny").train_config().steps == 60


def test_an_override_for_no_stage_is_refused(episode):
    from splatr_data.errors import ConfigError

    ds, ep = episode
    with pytest.raises(ConfigError, match="exceute"):
        run_stages(ds, ep.episode_id, ProcessOptions(overrides={"exceute": {"probes": False}}))
    assert not (ep.dir / "stages").exists()  # refused before any stage ran


def test_stages_end_to_end(episode):
    ds, ep = episode
    opts = ProcessOptions(
        stages=["render"], device="cpu", preset="tiny", show_progress=False,
        overrides={"splat": {"steps": 20, "width": 48}},
    )  # fmt: skip
    runs = run_stages(ds, ep.episode_id, opts)
    assert [r.stage for r in runs] == ["pointcloud", "splat", "render"]
    assert not any(r.cached for r in runs)
    pc_dir, splat_dir, render_dir = (r.path for r in runs)
    info = json.loads((pc_dir / "pointcloud.json").read_text())
    assert info["n_frames"] == 10 and 0 < info["n_points"] < info["n_raw_points"]
    assert (pc_dir / "points.ply").read_bytes().startswith(b"ply\n")

    m = json.loads((splat_dir / "metrics.json").read_text())
    assert m["steps"] == 20 and m["preset"] == "tiny" and m["heldout_psnr_db"] > 24
    assert np.array_equal(read_ply(splat_dir / "splat.ply").means, load_splat(splat_dir).means)
    assert json.loads((splat_dir / "normalization.json").read_text())["scale"] == 1.0
    assert (splat_dir / "splat.pt").stat().st_size > 0

    gv = read_goal_views(render_dir)
    assert len(gv) == 2 and gv.frame_index == [0, 1]
    assert gv.rgb(0).shape == (48, 48, 3) and gv.rgb(0).dtype == np.uint8
    assert gv.depth_m(1).dtype == np.float32 and gv.alpha(1).shape == (48, 48)
    # the render shows the goal room, not what the unshuffle camera saw
    for i, T in enumerate(UNSHUFFLE_POSES):
        goal_rgb, goal_d = GOAL.render_rgbd(T, K48)
        shuf_rgb, _ = SHUFFLED.render_rgbd(T, K48)
        moved = np.abs(goal_rgb.astype(int) - shuf_rgb.astype(int)).sum(-1) > 30
        assert moved.sum() > 50, "the shuffled box must be in view"
        err_goal = np.abs(gv.rgb(i).astype(int) - goal_rgb)[moved].mean()
        err_shuf = np.abs(gv.rgb(i).astype(int) - shuf_rgb)[moved].mean()
        assert err_goal < 0.5 * err_shuf
        valid = gv.alpha(i) > 0.5
        assert valid.mean() > 0.9
        assert np.median(np.abs(gv.depth_m(i) - goal_d)[valid]) < 0.05

    again = run_stages(ds, ep.episode_id, opts)
    assert all(r.cached for r in again)
