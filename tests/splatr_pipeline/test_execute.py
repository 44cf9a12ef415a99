"""Execution on the embedded world's tiny room: planted match lists, scored with the metrics.

The match lists are planted from ground truth (this is the test harness, not the pipeline): a
perfect list must fix the episode, an empty one must leave it as it was, a wrong pick must count
as a newly misplaced object. The recorded exploration is short (30 steps) to keep tests fast.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytestmark = pytest.mark.sim

from splatr_data.dataset import Dataset
from splatr_data.types import StepBudget

RECORD_BUDGET = StepBudget(30, 30)
EXEC_BUDGET = StepBudget(30, 400)


def _centre(o) -> list[float]:
    return np.asarray(o.box_corners).mean(axis=0).tolist()


def _match(i: int, kind: str, cur, goal) -> dict:
    return {
        "match_id": i,
        "kind": kind,
        "similarity": 1.0 - 0.01 * i,
        "current_centroid": cur,
        "goal_centroid": goal,
    }


@pytest.fixture(scope="module")
def world():
    from recorders.mujoco_world import MujocoWorld
    from recorders.protocol import WorldSettings

    w = MujocoWorld(WorldSettings())
    yield w
    w.close()


@pytest.fixture(scope="module")
def episode(world, tmp_path_factory):
    """A recorded tiny episode with at least one moved object and one untouched pickupable."""
    from recorders.mujoco_world import episode_spec
    from recorders.record import record_episode
    from splatr_pipeline.metrics import energies

    ds = Dataset.create(tmp_path_factory.mktemp("exec") / "ds")
    for i in range(8):
        spec = episode_spec(f"tiny__dev__{i}", RECORD_BUDGET)
        world.reset(spec, "unshuffle")
        start = world.object_states()
        world.reset(spec, "walkthrough")
        goal = world.object_states()
        e = energies(goal, start)
        moved = [o for o in goal if o.pickupable and e[o.name] > 0]
        still = [o for o in goal if o.pickupable and e[o.name] == 0]
        if moved and still:
            record_episode(world, spec, ds)
            return ds, spec.episode_id
    pytest.fail("no tiny dev episode among 0..7 has both a moved and an untouched object")


def _gt(ds, eid):
    ep = ds.episode(eid)
    goal = {o.name: o for o in ep.read_ground_truth("goal")}
    start = {o.name: o for o in ep.read_ground_truth("start")}
    return goal, start


def perfect_matches(ds, eid) -> list[dict]:
    from splatr_pipeline.metrics import energies

    goal, start = _gt(ds, eid)
    e = energies(list(goal.values()), list(start.values()))
    out = []
    for name, en in e.items():
        if en > 0:
            g, s = goal[name], start[name]
            kind = "open" if g.openable and not g.pickupable else "move"
            out.append(_match(len(out), kind, _centre(s), _centre(g)))
    return out


def test_perfect_match_list_fixes_the_episode(world, episode):
    from splatr_pipeline.execute.results import RESULT_TABLE
    from splatr_pipeline.execute.run import execute_episode

    ds, eid = episode
    matches = perfect_matches(ds, eid)
    r = execute_episode(ds, eid, world, budget=EXEC_BUDGET, matches=matches)
    assert r.success == 1.0, r.outcomes
    assert r.fixed_strict == 1.0 and r.misplaced == 0.0 and r.energy_remaining == 0.0
    assert r.start_misplaced == len(matches) and r.newly_misplaced == 0
    assert all(o["status"] in ("placed", "opened") for o in r.outcomes)
    # step accounting: exploration + execution within the unshuffle budget
    assert 0 < r.exploration_steps <= RECORD_BUDGET.unshuffle
    assert r.exploration_steps + r.execution_steps <= EXEC_BUDGET.unshuffle
    # results on disk: JSON, a schema-checked Parquet row, the action log as a recording
    from splatr_data.tables import read_table

    ep = ds.episode(eid)
    row = read_table(ep.results_dir / "result.parquet", RESULT_TABLE).to_pylist()[0]
    assert row["episode_id"] == eid and row["success"] == 1.0
    assert json.loads((ep.results_dir / "result.json").read_text())["success"] == 1.0
    log = ep.open_recording("execute")
    assert len(log) == r.execution_steps + 2  # reset frame + one per step + final frame
    kinds = [a.get("kind") for a in log.actions()]
    assert "pickup" in kinds and ("drop" in kinds or "put" in kinds)


def test_empty_match_list_moves_nothing(world, episode):
    from splatr_pipeline.execute.run import execute_episode

    ds, eid = episode
    r = execute_episode(ds, eid, world, budget=EXEC_BUDGET, matches=[])
    assert r.execution_steps == 0
    assert r.misplaced == 1.0 and r.fixed_strict == 0.0 and r.success == 0.0
    assert r.end_energy == pytest.approx(r.start_energy, abs=1e-6)


def test_wrong_pick_counts_as_newly_misplaced(world, episode):
    from splatr_pipeline.execute.run import execute_episode
    from splatr_pipeline.metrics import energies

    ds, eid = episode
    goal, start = _gt(ds, eid)
    e = energies(list(goal.values()), list(start.values()))
    still = next(o for o in start.values() if o.pickupable and e[o.name] == 0)
    # a false match: the untouched object taken to another object's place, the one farthest
    # from where it belongs (so that the drop's snap cannot return it to its own goal)
    spots = [_centre(o) for o in list(goal.values()) + list(start.values()) if o.pickupable]
    far = max(spots, key=lambda c: float(np.linalg.norm(np.subtract(c, _centre(still)))))
    assert np.linalg.norm(np.subtract(far, _centre(still))) > 1.0
    wrong = [_match(0, "move", _centre(still), far)]
    r = execute_episode(ds, eid, world, budget=EXEC_BUDGET, matches=wrong)
    assert r.outcomes[0]["picked"] and r.outcomes[0]["held_name"] == still.name
    assert r.newly_misplaced >= 1 and r.fixed_strict == 0.0
    row = next(o for o in r.objects if o["name"] == still.name)
    assert row["newly_misplaced"]


def test_budget_stops_execution(world, episode):
    from splatr_pipeline.execute.run import execute_episode

    ds, eid = episode
    ep = ds.episode(eid)
    explored = int(ep.open_recording("unshuffle").steps().max())
    tight = StepBudget(30, explored + 3)
    r = execute_episode(ds, eid, world, budget=tight, matches=perfect_matches(ds, eid))
    assert r.execution_steps <= 3 and r.stopped_by_budget
    assert any(o["status"] == "budget" for o in r.outcomes)


def test_report_of_an_executed_episode_is_valid(world, episode, tmp_path):
    from splatr_pipeline.execute.run import execute_episode
    from splatr_pipeline.report.collect import write_report
    from tests.splatr_pipeline.test_report import assert_valid_self_contained

    ds, eid = episode
    execute_episode(
        ds, eid, world, budget=EXEC_BUDGET, matches=perfect_matches(ds, eid), top_views=True
    )
    path = write_report(ds, eid, tmp_path / "report.html")
    doc = path.read_text(encoding="utf-8")
    assert_valid_self_contained(doc)
    assert "Top views" in doc and "Walkthrough" in doc and "Action timeline" in doc
