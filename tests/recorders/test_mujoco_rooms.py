"""Every room of the embedded world meets the issue's bar: furniture, >= 15 movable textured
objects, >= 2 openables, several surfaces; and one episode of each generates within the rules."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from recorders.mujoco_world import episode_spec, probe, rooms

ok, why = probe()
pytestmark = [pytest.mark.sim, pytest.mark.slow, pytest.mark.skipif(not ok, reason=why)]


@pytest.fixture(scope="module")
def world():
    from recorders.mujoco_world import MujocoWorld

    w = MujocoWorld()
    yield w
    w.close()


@pytest.mark.parametrize("room", ["livingroom", "kitchen", "study"])
def test_room_contents_and_one_episode(world, room):
    from recorders.mujoco_world.sim import box_iou

    assert room in {r.name for r in rooms()}
    spec = episode_spec(f"{room}__dev__0")
    obs = world.reset(spec, "walkthrough")
    built = world.room
    assert len(built.objects) >= 15
    assert len(built.openables) >= 2
    assert len(built.surfaces) >= 3
    m = built.model
    root = m.body_rootid
    textured = sum(
        1
        for o in built.objects
        if any(
            m.geom_matid[g] >= 0 and m.mat_texid[m.geom_matid[g]].max() >= 0
            for g in range(m.ngeom)
            if root[m.geom_bodyid[g]] == root[o.body]
        )
    )
    assert textured == len(built.objects)
    assert (obs.depth_m > 0).mean() > 0.99  # a closed room: every pixel hits something
    goal = {s.name: s for s in world.object_states()}
    world.reset(spec, "unshuffle")
    start = {s.name: s for s in world.object_states()}
    moved = [
        n
        for n in goal
        if goal[n].pickupable and box_iou(goal[n].box_corners, start[n].box_corners) < 0.5
    ]
    opened = [
        n for n in goal if goal[n].openable and abs(goal[n].openness - start[n].openness) > 0.2
    ]
    assert 1 <= len(moved) + len(opened) <= 5
    for n in goal:  # objects rest upright inside the room
        p = start[n].position
        assert 0 < p[0] < built.layout.size[0] and 0 < p[1] < built.layout.size[1]
        assert p[2] > -0.2
    assert np.isfinite(obs.T_world_cam).all()


def test_start_pose_lies_in_the_main_free_region(world):
    """kitchen__dev__3 drew a start in a pocket between furniture (generator v2): the explorer
    saw 7 m² of the room's 15 and stopped after 8 steps. The start now lies in the largest
    4-connected region of free cells, which the agent can leave by 0.25 m moves."""
    from scipy import ndimage

    spec = episode_spec("kitchen__dev__3")
    x0, y0, _, _ = world.episode(spec).agent_start
    g = world.settings.grid_m
    W, D = world.room.layout.size
    xs = np.arange(g, W - 0.2 + 1e-9, g)
    ys = np.arange(g, D - 0.2 + 1e-9, g)
    grid = np.array([[world.is_free(float(x), float(y)) for y in ys] for x in xs])
    labels, n = ndimage.label(grid)
    sizes = ndimage.sum(grid, labels, index=range(1, n + 1))
    i, j = int(np.argmin(np.abs(xs - x0))), int(np.argmin(np.abs(ys - y0)))
    assert n >= 2  # the room does have pockets
    assert labels[i, j] == 1 + int(np.argmax(sizes))
