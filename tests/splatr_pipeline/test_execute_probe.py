"""Openness probes on the embedded world's tiny room.

The probe's evidence is built the way the pipeline builds it (sensor depth of the walkthrough and
of the unshuffle exploration inside a box, then the surfaces only one state has), but the box is
placed from ground truth: this is the test harness, not the pipeline. A probe at a drawer whose
openness changed must set it back within the challenge's tolerance; a probe at an unchanged
drawer must leave it within the tolerance.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytestmark = pytest.mark.sim

from splatr_data.dataset import Dataset
from splatr_data.types import StepBudget

BUDGET = StepBudget(250, 500)


@pytest.fixture(scope="module")
def world():
    from recorders.mujoco_world import MujocoWorld
    from recorders.protocol import WorldSettings

    w = MujocoWorld(WorldSettings())
    yield w
    w.close()


def _openables(world, spec):
    world.reset(spec, "walkthrough")
    goal = {o.name: o for o in world.object_states() if o.openable and not o.pickupable}
    world.reset(spec, "unshuffle")
    start = {o.name: o for o in world.object_states() if o.openable and not o.pickupable}
    return goal, start


@pytest.fixture(scope="module")
def episode(world, tmp_path_factory):
    """A recorded tiny episode with a drawer opened or closed (not the lowest one, which the
    agent cannot reach from every side) and an unchanged drawer."""
    from recorders.mujoco_world import episode_spec
    from recorders.record import record_episode

    for i in range(20):
        spec = episode_spec(f"tiny__dev__{i}", BUDGET)
        goal, start = _openables(world, spec)
        changed = [n for n in goal if abs(goal[n].openness - start[n].openness) > 0.3]
        still = [n for n in goal if abs(goal[n].openness - start[n].openness) < 0.01]
        if len(changed) == 1 and still and "bottom" not in changed[0]:
            ds = Dataset.create(tmp_path_factory.mktemp("probe") / "ds")
            record_episode(world, spec, ds)
            return ds, spec.episode_id, changed[0], still[0]
    pytest.fail("no tiny dev episode among 0..19 has one drawer changed and one unchanged")


def _probe(ds, eid, name: str, *, exclusive: bool, margin_m: float = 0.03) -> dict:
    """A probe row for the openable ``name``: evidence from the recordings inside the box of
    its goal and start states (ground truth places the box: harness only)."""
    from splatr_pipeline.perception.stages import _recording_points_in_boxes, exclusive_surfaces

    ep = ds.episode(eid)
    g = {o.name: o for o in ep.read_ground_truth("goal")}[name]
    s = {o.name: o for o in ep.read_ground_truth("start")}[name]
    corners = np.concatenate([g.box_corners, s.box_corners])
    box = np.stack([corners.min(0) - margin_m, corners.max(0) + margin_m])[None]
    (goal_pts,) = _recording_points_in_boxes(ep.open_recording("walkthrough"), box, 2, 0.01, 1024)
    (cur_pts,) = _recording_points_in_boxes(ep.open_recording("unshuffle"), box, 2, 0.01, 1024)
    if exclusive:
        goal_pts, cur_pts = exclusive_surfaces(goal_pts, cur_pts, 0.025)
    assert len(goal_pts) > 30 and len(cur_pts) > 30
    centre = corners.mean(0).tolist()
    return {
        "match_id": 0,
        "kind": "probe",
        "similarity": 0.0,
        "current_centroid": centre,
        "goal_centroid": centre,
        "pair_match_id": -1,
        "priority": 1.0,
        "current_points": cur_pts.tolist(),
        "goal_points": goal_pts.tolist(),
    }


def _part_openness(world) -> dict[str, float]:
    return {o.name: o.openness for o in world.object_states() if o.openable and not o.pickupable}


def test_probe_sets_a_changed_drawer_back(world, episode):
    from splatr_pipeline.execute.run import execute_episode

    ds, eid, changed, _ = episode
    start = {o.name: o.openness for o in ds.episode(eid).read_ground_truth("start")}
    r = execute_episode(ds, eid, world, matches=[_probe(ds, eid, changed, exclusive=True)])
    row = next(o for o in r.objects if o["name"] == changed)
    assert row["start_misplaced"] and not row["end_misplaced"], r.outcomes
    assert r.outcomes[0]["status"] == "opened"
    assert r.newly_misplaced == 0
    # the sweep operated that drawer only: its neighbours in the dresser are untouched
    end = _part_openness(world)
    moved = {n for n in end if n != changed and abs(end[n] - start[n]) > 1e-3}
    assert not moved, (moved, r.outcomes)


def test_probe_at_an_unchanged_drawer_leaves_it_in_tolerance(world, episode):
    from splatr_pipeline.execute.run import execute_episode

    ds, eid, _, still = episode
    # raw evidence: both states' surfaces of the drawer, alike (nothing changed there)
    probe = _probe(ds, eid, still, exclusive=False, margin_m=0.0)
    r = execute_episode(ds, eid, world, matches=[probe])
    row = next(o for o in r.objects if o["name"] == still)
    assert not row["end_misplaced"], r.outcomes
    assert r.newly_misplaced == 0
    assert r.outcomes[0]["status"] in ("already_goal", "restored", "opened"), r.outcomes


def test_a_move_at_something_not_pickable_gives_up_early(world, episode):
    from splatr_pipeline.execute.config import ExecuteConfig
    from splatr_pipeline.execute.run import execute_episode

    ds, eid, _, still = episode
    g = {o.name: o for o in ds.episode(eid).read_ground_truth("goal")}[still]
    centre = np.asarray(g.box_corners).mean(0).tolist()
    move = {
        "match_id": 0,
        "kind": "move",
        "similarity": 0.9,
        "current_centroid": centre,
        "goal_centroid": [centre[0], centre[1], centre[2] + 0.3],
    }
    cfg = ExecuteConfig(max_refused_pick_views=1)
    r = execute_episode(ds, eid, world, matches=[move], config=cfg)
    out = r.outcomes[0]
    assert out["status"] == "pick_failed" and not out["picked"], out
    # refused at its pixels, it stopped before trying every view
    assert out["pixels_tried"] >= 1 and out["views_tried"] < cfg.max_views
    assert r.newly_misplaced == 0


@pytest.mark.parametrize("eid, name", [("tiny__dev__13", "dresser_wood/bottom_level")])
def test_a_sweep_stays_on_the_drawer_it_moved(world, tmp_path, eid, name):
    """``tiny__dev__13``'s dresser has all three drawers open differently; the probe of the
    bottom one closes it without touching the middle one above (the session-3 sweep, which
    searched the evidence's height band at every step, set the middle drawer too)."""
    from recorders.mujoco_world import episode_spec
    from recorders.record import record_episode
    from splatr_pipeline.execute.run import execute_episode

    ds = Dataset.create(tmp_path / "ds")
    record_episode(world, episode_spec(eid, BUDGET), ds)
    start = {o.name: o.openness for o in ds.episode(eid).read_ground_truth("start")}
    r = execute_episode(ds, eid, world, matches=[_probe(ds, eid, name, exclusive=True)])
    row = next(o for o in r.objects if o["name"] == name)
    assert row["start_misplaced"] and not row["end_misplaced"], r.outcomes
    end = _part_openness(world)
    moved = {n for n in end if n != name and abs(end[n] - start[n]) > 1e-3}
    assert not moved, (moved, r.outcomes)
