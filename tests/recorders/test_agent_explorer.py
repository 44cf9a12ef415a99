"""The explorer and the navigator in a small analytic room (see agent_boxworld.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from recorders.agent import MAP_FILENAME, Navigator, OccupancyMap, explore
from recorders.protocol import WorldSettings
from splatr_data.types import ActionKind
from tests.recorders.agent_boxworld import living_room


def _run(settings: WorldSettings, budget: int = 250):
    w = living_room(settings)
    log = []
    ex, res = explore(w, budget, on_step=lambda o, a, r: log.append((a.kind, r.success)))
    return w, ex, res, log


def _floor_coverage(w, m: OccupancyMap) -> float:
    gt = w.free_floor_mask(m.origin_xy, m.shape, m.resolution_m)
    seen = ndimage.binary_closing(m.seen, iterations=1)
    return float((seen & gt).sum() / gt.sum())


@pytest.mark.parametrize("rotate_deg", [90.0, 30.0])
def test_explorer_covers_the_room_without_bumping_into_things(rotate_deg):
    settings = WorldSettings(width=96, height=96, rotate_deg=rotate_deg)
    w, ex, res, log = _run(settings)
    assert _floor_coverage(w, ex.map) > 0.9
    failed_moves = [k for k, ok in log if not ok and k.value.startswith("move")]
    assert len(failed_moves) <= 2
    kinds = {k for k, _ in log}
    assert {ActionKind.LOOK_DOWN, ActionKind.LOOK_UP, ActionKind.MOVE_AHEAD} <= kinds
    # it went places: visited both ends of the room
    assert ex.goals_chosen >= 2


def test_explorer_stops_by_itself_when_no_frontier_or_scan_spot_is_left():
    w, ex, res, log = _run(WorldSettings(width=64, height=64), budget=1000)
    assert res.finished and res.steps < 1000
    # scans were spread over the room, at least scan_spacing_m apart
    scans = np.array(ex._scans)
    assert len(scans) >= 4
    d = np.hypot(*(scans[:, None] - scans[None]).transpose(2, 0, 1))
    assert d[np.triu_indices(len(scans), 1)].min() >= ex.config.scan_spacing_m - 1e-6


def test_explorer_copes_with_a_camera_that_cannot_tilt():
    w = living_room(WorldSettings(width=64, height=64))
    w.pitch_range = (0.0, 0.0)
    log = []
    ex, res = explore(w, 250, on_step=lambda o, a, r: log.append((a.kind, r.success)))
    failed_looks = [k for k, ok in log if not ok and k.value.startswith("look")]
    assert len(failed_looks) <= 2
    assert _floor_coverage(w, ex.map) > 0.8


def test_explorer_respects_the_step_budget():
    w, ex, res, log = _run(WorldSettings(width=64, height=64), budget=12)
    assert res.steps == 12 == len(log)
    assert not res.finished


def test_explorer_is_deterministic():
    settings = WorldSettings(width=64, height=64)
    _, ex1, _, log1 = _run(settings)
    _, ex2, _, log2 = _run(settings)
    assert log1 == log2
    np.testing.assert_array_equal(ex1.map.seen_hits, ex2.map.seen_hits)
    np.testing.assert_array_equal(ex1.map.obstacle, ex2.map.obstacle)


def test_navigator_goes_to_view_a_table_top_point_from_a_saved_map(tmp_path):
    settings = WorldSettings(width=96, height=96)
    w, ex, _, _ = _run(settings)
    path = ex.map.save(tmp_path / MAP_FILENAME)
    w2 = living_room(settings)  # a fresh episode start, far from the table
    nav = Navigator.from_map_file(w2, path, max_total_steps=200)
    target = np.array([2.5, 1.9, 0.76])  # on the table top
    assert nav.go_to_view(target, max_steps=60)
    assert 0 < nav.steps_taken <= 60
    pose = nav.pose
    assert math.dist((pose.x, pose.y, pose.z), target) <= 1.4 + 1e-6
    x, y = nav.pixel_of(target)
    assert abs(x - 0.5) <= 0.3 and abs(y - 0.5) <= 0.3
    assert nav.in_view(target)


def test_navigator_gives_up_on_a_point_it_cannot_reach():
    settings = WorldSettings(width=64, height=64)
    w, ex, _, _ = _run(settings)
    nav = Navigator(living_room(settings), ex.map)
    assert not nav.go_to_view(np.array([9.0, 9.0, 0.5]), max_steps=30)
    assert nav.steps_taken <= 30
