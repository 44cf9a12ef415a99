"""The agent in the embedded MuJoCo world (tiny room): exploration, saved map, navigation to
objects so that a pickup at the returned pixel succeeds. Object positions come from ground truth
here only to name targets, as the execution stage would from its matches."""

from __future__ import annotations

import numpy as np
import pytest

from recorders.agent import MAP_FILENAME, Navigator, explore
from recorders.protocol import WorldSettings
from splatr_data.types import Action, ActionKind


def _mujoco_ok() -> bool:
    try:
        from recorders.mujoco_world import probe
    except ImportError:
        return False
    return probe()[0]


pytestmark = [
    pytest.mark.sim,
    pytest.mark.skipif(not _mujoco_ok(), reason="embedded MuJoCo world not runnable here"),
]


@pytest.fixture(scope="module")
def world():
    from recorders.mujoco_world import MujocoWorld

    w = MujocoWorld(WorldSettings(with_segmentation=True))
    yield w
    w.close()


def test_explore_then_navigate_to_each_object_and_pick_it_up(world, tmp_path):
    from recorders.mujoco_world import episode_spec

    spec = episode_spec("tiny__dev__0")
    obs = world.reset(spec, "walkthrough")
    ex, res = explore(world, 250, obs=obs)
    assert res.finished and res.steps < 250
    path = ex.map.save(tmp_path / MAP_FILENAME)
    objects = [o for o in world.object_states() if o.pickupable]
    assert objects
    for o in objects:
        world.reset(spec, "walkthrough")
        nav = Navigator.from_map_file(world, path)
        centre = np.asarray(o.box_corners).mean(axis=0)
        assert nav.go_to_view(centre, max_steps=80), o.name
        assert nav.steps_taken <= 80
        x, y = nav.pixel_of(centre)
        seg = world.segmentation()
        u = min(int(x * seg.shape[1]), seg.shape[1] - 1)
        v = min(int(y * seg.shape[0]), seg.shape[0] - 1)
        assert world.segmentation_names().get(int(seg[v, u])) == o.name
        r = world.step(Action(ActionKind.PICKUP, x=x, y=y))
        assert r.success, r.message
        assert world.held_object == o.name


def test_exploration_is_deterministic_in_the_world(world):
    from recorders.mujoco_world import episode_spec

    spec = episode_spec("tiny__dev__1")
    runs = []
    for _ in range(2):
        obs = world.reset(spec, "unshuffle")
        log = []
        ex, _ = explore(
            world, 60, obs=obs, on_step=lambda o, a, r, log=log: log.append((a, r.success))
        )
        runs.append((log, ex.map.seen_hits.copy(), world.observe().T_world_cam.copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])
    np.testing.assert_array_equal(runs[0][2], runs[1][2])
