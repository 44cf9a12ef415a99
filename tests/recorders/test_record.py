"""Recording episodes: record_episode into a dataset, read back, resume; ``splatr record``."""

from __future__ import annotations

import numpy as np
import pytest

from recorders.agent import MAP_FILENAME, OccupancyMap
from recorders.protocol import WorldSettings
from recorders.record import episode_complete, record_episode
from splatr_data.dataset import Dataset
from splatr_data.errors import OverwriteError
from splatr_data.ground_truth import GroundTruthReader
from splatr_data.types import STAGES, EpisodeSpec, StepBudget
from splatr_data.verify import verify_dataset
from tests.recorders.agent_boxworld import living_room


def _spec(budget: StepBudget | None = None) -> EpisodeSpec:
    budget = budget or StepBudget(30, 40)
    return EpisodeSpec("box__dev__0", "boxworld", "box", "dev", 0, 0, budget, 64, 64)


def test_record_episode_writes_both_stages_and_reads_back(tmp_path):
    world = living_room(WorldSettings(width=64, height=64, with_segmentation=True))
    ds = Dataset.create(tmp_path / "ds")
    calls = []
    res = record_episode(world, _spec(), ds, progress=lambda *a: calls.append(a))
    assert set(res.stages) == set(STAGES)
    ep = ds.episode("box__dev__0")
    for stage in STAGES:
        st = res.stages[stage]
        rd = ep.open_recording(stage)
        assert len(rd) == st.frames == st.steps + 1
        assert st.steps <= getattr(_spec().budget, stage)
        assert st.sim_s > 0 and st.io_s > 0 and st.wall_s >= st.sim_s + st.io_s
        # frames are the world's observations, poses the agent's path
        f0 = rd[0]
        assert f0.action is None and f0.rgb.shape == (64, 64, 3)
        acts = rd.actions()
        assert [a["kind"] for a in acts[1:4]] == ["look_down", "rotate_left", "rotate_left"]
        assert np.isfinite(rd.poses()).all()
        # ground truth on its own channel, one state list per frame; segmentation beside it
        gt = GroundTruthReader(ep.recording_dir(stage))
        assert gt.frames_with_states() == list(range(len(rd)))
        assert [o.name for o in gt.object_states(0)] == ["box_1", "box_2", "box_3"]
        assert gt.has_segmentation and gt.segmentation(3).shape == (64, 64)
        assert set(np.unique(gt.segmentation(3))) <= {0, 1, 2, 3}
        assert gt.segmentation_names()[1] == "box_1"
        # the exploration map was saved beside the recording
        m = OccupancyMap.load(ep.recording_dir(stage) / MAP_FILENAME)
        assert m.free.sum() > 100
    assert {o.name for o in ep.read_ground_truth("goal")} == {"box_1", "box_2", "box_3"}
    assert len(ep.read_ground_truth("start")) == 3
    assert calls[0] == ("walkthrough", 0, 30) and calls[-1][0] == "unshuffle"
    report = verify_dataset(Dataset.open(tmp_path / "ds"))
    assert report.ok, report.problems


def test_record_is_deterministic_and_resumes(tmp_path):
    spec = _spec(StepBudget(20, 20))
    ds1 = Dataset.create(tmp_path / "a")
    ds2 = Dataset.create(tmp_path / "b")
    record_episode(living_room(WorldSettings(width=64, height=64)), spec, ds1)
    record_episode(living_room(WorldSettings(width=64, height=64)), spec, ds2)
    for stage in STAGES:
        r1 = ds1.episode(spec.episode_id).open_recording(stage)
        r2 = ds2.episode(spec.episode_id).open_recording(stage)
        assert r1.actions() == r2.actions()
        np.testing.assert_array_equal(r1.poses(), r2.poses())
    assert episode_complete(ds1, spec.episode_id) and episode_complete(ds1, spec)
    other = EpisodeSpec(**{**spec.__dict__, "budget": StepBudget(25, 20)})
    assert not episode_complete(ds1, other)  # asked with another budget: not this recording
    with pytest.raises(OverwriteError):
        record_episode(living_room(WorldSettings(width=64, height=64)), other, ds1)
    # resume: a complete episode is skipped; a stage whose map is missing is recorded again
    again = record_episode(living_room(WorldSettings(width=64, height=64)), spec, ds1)
    assert again.skipped and again.frames == 0
    (ds1.episode(spec.episode_id).recording_dir("unshuffle") / MAP_FILENAME).unlink()
    assert not episode_complete(ds1, spec.episode_id)
    part = record_episode(living_room(WorldSettings(width=64, height=64)), spec, ds1)
    assert part.stages["walkthrough"].skipped and not part.stages["unshuffle"].skipped
    assert episode_complete(ds1, spec.episode_id)
    assert verify_dataset(ds1).ok


def test_cli_unknown_episode_is_one_line_exit_2(tmp_path, capsys):
    from splatr_pipeline.cli import main

    rc = main(
        [
            "record",
            "--world",
            "mujoco",
            "--episodes",
            "nosuchroom__dev__0",
            "--out",
            str(tmp_path / "ds"),
        ]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "nosuchroom" in err
    rc = main(["record", "--world", "nope", "--episodes", "x", "--out", str(tmp_path / "ds")])
    assert rc == 2


def _mujoco_ok() -> bool:
    try:
        from recorders.mujoco_world import probe
    except ImportError:
        return False
    return probe()[0]


@pytest.mark.sim
@pytest.mark.skipif(not _mujoco_ok(), reason="embedded MuJoCo world not runnable here")
def test_cli_records_a_tiny_room_episode_and_the_dataset_verifies(tmp_path, capsys):
    from splatr_pipeline.cli import main

    out = tmp_path / "ds"
    args = [
        "record",
        "--world",
        "mujoco",
        "--episodes",
        "tiny__dev__0",
        "--out",
        str(out),
        "--segmentation",
        "--json",
    ]
    assert main(args) == 0
    ds = Dataset.open(out)
    assert ds.episode_ids() == ["tiny__dev__0"]
    ep = ds.episode("tiny__dev__0")
    rd = ep.open_recording("walkthrough")
    assert 20 < len(rd) <= 251
    assert GroundTruthReader(ep.recording_dir("walkthrough")).has_segmentation
    assert verify_dataset(ds).ok
    capsys.readouterr()
    assert main(args) == 0  # resume: nothing to do
    assert "already recorded" in capsys.readouterr().err
    assert main(["dataset", "verify", str(out)]) == 0
    # the same episode with another budget is refused (one line) unless --overwrite is given
    capsys.readouterr()
    assert main([*args, "--budget", "splatr"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--overwrite" in err


def test_pipelined_episodes_are_all_registered_after_wait(tmp_path):
    """Stages close in the background while the next records; after ``wait`` every recording is
    closed, has its map and sits in the manifest (no update lost between the threads)."""
    from recorders.record import PendingStages

    world = living_room(WorldSettings(width=64, height=64))
    ds = Dataset.create(tmp_path / "ds")
    specs = [
        EpisodeSpec(f"box__dev__{i}", "boxworld", "box", "dev", i, i, StepBudget(12, 12), 64, 64)
        for i in range(3)
    ]
    with PendingStages() as pending:
        results = [record_episode(world, s, ds, pending=pending) for s in specs]
    manifest = ds.manifest()
    for spec, res in zip(specs, results):
        assert episode_complete(ds, spec)
        for stage in STAGES:
            rel = ds.episode(spec.episode_id).recording_dir(stage).relative_to(ds.root).as_posix()
            assert manifest["artifacts"][rel]["kind"] == "recording"
            st = res.stages[stage]
            assert st.io_busy_s > 0 and st.io_s >= 0
    assert verify_dataset(Dataset.open(tmp_path / "ds")).ok


def test_background_writer_error_reaches_the_caller(tmp_path):
    """A recording that cannot be opened in the worker raises in the loop, naming the folder."""
    world = living_room(WorldSettings(width=64, height=64))
    ds = Dataset.create(tmp_path / "ds")
    spec = _spec(StepBudget(8, 8))
    blocker = ds.episode(spec.episode_id).recording_dir("walkthrough")
    blocker.parent.mkdir(parents=True, exist_ok=True)
    blocker.write_text("a file where the recording folder goes")
    with pytest.raises((OSError, FileExistsError, NotADirectoryError)):
        record_episode(world, spec, ds)
    assert blocker.read_text() == "a file where the recording folder goes"
