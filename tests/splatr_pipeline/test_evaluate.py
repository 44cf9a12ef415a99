"""The eval table's failure analysis: the first stage that went wrong for each misplaced object."""

from __future__ import annotations

import numpy as np

from splatr_data.types import ObjectState
from splatr_pipeline.evaluate import CAUSES, EvalTable, analyse_episode
from splatr_pipeline.execute.results import EpisodeResult


def obj(name: str, centre, *, openable: bool = False, pickupable: bool = True) -> ObjectState:
    c = np.asarray(centre, float)
    h = np.array([0.05, 0.05, 0.05])
    corners = c + (np.array(list(np.ndindex(2, 2, 2))) * 2 - 1) * h
    return ObjectState(
        name,
        name,
        c,
        np.array([1.0, 0, 0, 0]),
        corners,
        pickupable,
        openable,
        0.0 if openable else None,
    )


def result(objects, outcomes) -> EpisodeResult:
    return EpisodeResult(
        episode_id="tiny__dev__0",
        world="mujoco",
        profile="geometric",
        budget_name="official",
        budget_steps=500,
        exploration_steps=100,
        execution_steps=50,
        stopped_by_budget=False,
        n_matches=len(outcomes),
        n_placed=0,
        n_opened=0,
        fixed_strict=0.0,
        fixed=0.0,
        success=0.0,
        misplaced=1.0,
        energy_remaining=1.0,
        start_misplaced=1,
        end_misplaced=1,
        newly_misplaced=0,
        start_energy=1.0,
        end_energy=1.0,
        seconds=1.0,
        objects=objects,
        outcomes=outcomes,
    )


def orow(name: str, *, end=True, new=False) -> dict:
    return {
        "name": name,
        "category": name,
        "start_misplaced": not new,
        "end_misplaced": end,
        "newly_misplaced": new,
        "start_energy": 0.0 if new else 1.0,
        "end_energy": 1.0 if end else 0.0,
    }


def node(nid: int, side: str, centre) -> dict:
    return {"node_id": nid, "side": side, "centroid": list(centre), "kept": True}


def match(mid: int, cur: int, goal: int, cc, gc, kind: str = "move") -> dict:
    return {
        "match_id": mid,
        "kind": kind,
        "current_node_id": cur,
        "goal_node_id": goal,
        "current_centroid": list(cc),
        "goal_centroid": list(gc),
    }


def test_causes_by_stage():
    goal = [
        obj("a", (0, 0, 0.5)),
        obj("b", (1, 0, 0.5)),
        obj("c", (2, 0, 0.5)),
        obj("d", (3, 0, 0.5)),
        obj("e", (4, 0, 0.5)),
        obj("f", (5, 0, 0.5)),
        obj("drawer", (6, 0, 0.5), openable=True, pickupable=False),
    ]
    start = [
        obj("a", (0, 1, 0.5)),
        obj("b", (1, 1, 0.5)),
        obj("c", (2, 1, 0.5)),
        obj("d", (3, 1, 0.5)),
        obj("e", (4, 0, 0.5)),
        obj("f", (5, 1, 0.5)),
        obj("drawer", (6, 0, 0.5), openable=True, pickupable=False),
    ]
    nodes = [
        # a: only the goal side was found -> missed detection
        node(1, "goal", (0, 0, 0.5)),
        # b: both found, matched to the wrong partners -> wrong match
        node(2, "current", (1, 1, 0.5)),
        node(3, "goal", (1, 0, 0.5)),
        # c: right match, pick failed
        node(4, "current", (2, 1, 0.5)),
        node(5, "goal", (2, 0, 0.5)),
        # f: right match, picked, place failed
        node(8, "current", (5, 1, 0.5)),
        node(9, "goal", (5, 0, 0.5)),
    ]
    matches = [
        match(0, 2, 5, (1, 1, 0.5), (2, 0, 0.5)),
        match(1, 4, 5, (2, 1, 0.5), (2, 0, 0.5)),
        match(2, 8, 9, (5, 1, 0.5), (5, 0, 0.5)),
    ]
    outcomes = [
        {"match_id": 0, "status": "placed", "picked": True, "held_name": "b"},
        {
            "match_id": 1,
            "status": "pick_failed",
            "picked": False,
            "held_name": None,
            "message": "nothing there",
        },
        {"match_id": 2, "status": "placed", "picked": True, "held_name": "f"},
    ]
    rows = [
        orow("a"),
        orow("b"),
        orow("c"),
        orow("d", end=False),
        orow("e", new=True),
        orow("f"),
        orow("drawer"),
    ]
    out = analyse_episode(result(rows, outcomes), goal, start, nodes, matches)
    causes = {f.object_name: f.cause for f in out}
    assert causes == {
        "a": "missed detection",
        "b": "wrong match",
        "c": "failed pick",
        "e": "wrong match",  # newly misplaced
        "f": "failed place",
        "drawer": "openness",
    }
    assert "d" not in causes  # fixed objects have no failure
    assert set(causes.values()) <= set(CAUSES)


def test_markdown_table_has_the_papers_columns():
    t = EvalTable(
        world="mujoco",
        profile="geometric",
        budget_name="official",
        budget={"walkthrough": 250, "unshuffle": 500},
        n_episodes=2,
        fixed_strict_pct=50.0,
        success_pct=50.0,
        misplaced=0.5,
        energy_remaining=0.4,
        fixed_pct=60.0,
        counts={"episodes": 2},
        seconds_per_stage={"splat": 12.0},
        failures={c: 0 for c in CAUSES},
    )
    md = t.markdown()
    for col in ("%FixedStrict", "%Success", "Misplaced", "Energy Remaining", "%Fixed"):
        assert col in md
    assert "| 2 | 50.00 | 50.00 | 0.500 | 0.400 | 60.00 |" in md
    assert "250/500" in md


def test_execute_settings_are_checked_and_typed():
    import pytest

    from splatr_data.errors import ConfigError
    from splatr_pipeline.execute.config import ExecuteConfig, execute_config

    cfg = execute_config({"probe_openness": [0.0, 1.0], "probes": False})
    assert cfg.probe_openness == (0.0, 1.0) and cfg.probes is False
    assert execute_config(None) == ExecuteConfig()
    with pytest.raises(ConfigError, match="probe_nope"):
        execute_config({"probe_nope": 1})


def test_cli_refuses_an_unknown_execute_setting_in_one_line(tmp_path):
    import contextlib
    import io

    from splatr_pipeline.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["execute", str(tmp_path), "--set", "execute.probe_nope=1"])
    assert code == 2
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    assert len(lines) == 1 and "probe_nope" in lines[0], err.getvalue()
