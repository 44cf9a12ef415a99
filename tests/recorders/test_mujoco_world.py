"""The embedded MuJoCo world on its tiny room: conventions, actions, episodes, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("mujoco")

from recorders.mujoco_world import episode_spec, episode_specs, probe
from recorders.protocol import World, WorldSettings
from splatr_data.errors import UnknownEpisodeError, WorldError
from splatr_data.types import Action, ActionKind

ok, why = probe()
pytestmark = [pytest.mark.sim, pytest.mark.skipif(not ok, reason=why)]

EP = "tiny__dev__0"


@pytest.fixture(scope="module")
def world():
    from recorders.mujoco_world import MujocoWorld

    w = MujocoWorld(WorldSettings(with_segmentation=True))
    yield w
    w.close()


@pytest.fixture()
def walk(world):
    world.reset(episode_spec(EP), "walkthrough")
    return world


def _state_by_name(world):
    return {s.name: s for s in world.object_states()}


def _project(T_world_cam: np.ndarray, K: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    pc = T_world_cam[:3, :3].T @ (p - T_world_cam[:3, 3])
    uv = K @ (pc / pc[2])
    return float(uv[0]), float(uv[1]), float(pc[2])


def _face(world, target: np.ndarray, dist: float = 1.0) -> None:
    """Put the agent on a free spot about ``dist`` from ``target`` (xy), looking at it."""
    from recorders.mujoco_world.world import CAMERA_HEIGHT_M

    for k in range(72):
        a = 2 * math.pi * k / 72
        x, y = target[0] + dist * math.cos(a), target[1] + dist * math.sin(a)
        if world.is_free(x, y):
            yaw = math.degrees(math.atan2(target[1] - y, target[0] - x))
            pitch = math.degrees(math.atan2(target[2] - CAMERA_HEIGHT_M, dist))
            world.set_agent_pose(x, y, yaw, max(-60.0, pitch))
            return
    raise AssertionError("no free spot near the target")


def test_protocol_and_observation(walk):
    assert isinstance(walk, World)
    obs = walk.observe()
    assert obs.rgb.shape == (224, 224, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth_m.shape == (224, 224) and obs.depth_m.dtype == np.float32
    assert obs.intrinsics.fx == pytest.approx(112.0)  # vfov 90 at 224 px
    R = obs.T_world_cam[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert obs.T_world_cam[2, 3] == pytest.approx(1.5)
    assert obs.rgb.std() > 5  # a textured room, not a blank image


def test_depth_is_metric_along_the_optical_axis(walk):
    """Floor pixels: rendered depth equals the analytic ray-plane depth at pixel centres."""
    walk.set_agent_pose(0.5, 1.9, 0.0, -60.0)
    obs = walk.observe()
    seg = walk.segmentation()
    K, T = obs.intrinsics, obs.T_world_cam
    v, u = np.mgrid[0:224, 0:224]
    rays = np.stack([(u + 0.5 - K.cx) / K.fx, (v + 0.5 - K.cy) / K.fy, np.ones_like(u, float)], -1)
    dz = (rays @ T[:3, :3].T)[..., 2]
    z_floor = np.where(dz < 0, -T[2, 3] / np.where(dz < 0, dz, -1), np.inf)
    hit = T[:3, 3] + z_floor[..., None] * (rays @ T[:3, :3].T)
    inside = np.all((hit[..., :2] > 0.1) & (hit[..., :2] < 2.9), axis=-1)
    floor = (seg == 0) & inside & (np.abs(obs.depth_m - z_floor) < 0.05)
    floor[1:-1, 1:-1] &= floor[:-2, 1:-1] & floor[2:, 1:-1] & floor[1:-1, :-2] & floor[1:-1, 2:]
    assert floor.sum() > 2000
    assert np.abs(obs.depth_m[floor] - z_floor[floor]).max() < 2e-3


def test_pose_convention_projects_bodies_onto_their_segmentation(walk):
    names = {v: k for k, v in walk.segmentation_names().items()}
    hits = 0
    for s in walk.object_states():
        if not s.pickupable:
            continue
        centre = s.box_corners.mean(0)
        _face(walk, centre)
        obs = walk.observe()
        u, v, z = _project(obs.T_world_cam, obs.intrinsics.K, centre)
        assert z > 0 and 0 <= u < 224 and 0 <= v < 224
        seg = walk.segmentation()
        patch = seg[int(v) - 1 : int(v) + 2, int(u) - 1 : int(u) + 2]
        hits += int(names[s.name] in patch)
    assert hits >= 3  # 4 objects; one may be hidden behind a drawer handle


def test_move_into_a_wall_fails_and_leaves_the_pose(walk):
    walk.set_agent_pose(0.5, 1.9, 180.0, 0.0)  # wall at x = 0, body radius 0.2
    before = walk.agent_pose
    r = walk.step(Action(ActionKind.MOVE_AHEAD))
    assert r.success
    r = walk.step(Action(ActionKind.MOVE_AHEAD))
    assert not r.success and "blocked" in r.message
    assert walk.agent_pose[:2] == pytest.approx((before[0] - 0.25, before[1]))
    assert walk.step(Action(ActionKind.MOVE_BACK)).success
    assert walk.agent_pose[:2] == pytest.approx(before[:2])


def test_rotate_and_look_limits(walk):
    walk.set_agent_pose(1.0, 1.9, 0.0, 0.0)
    assert walk.step(Action(ActionKind.ROTATE_LEFT)).success
    assert walk.agent_pose[2] == pytest.approx(90.0)
    assert walk.step(Action(ActionKind.LOOK_UP)).success
    assert not walk.step(Action(ActionKind.LOOK_UP)).success  # +60 > +30
    for _ in range(3):
        assert walk.step(Action(ActionKind.LOOK_DOWN)).success  # 30 -> -60
    assert not walk.step(Action(ActionKind.LOOK_DOWN)).success
    assert walk.agent_pose[3] == pytest.approx(-60.0)


def _pixel_of(world, name: str) -> tuple[float, float]:
    ids = {v: k for k, v in world.segmentation_names().items()}
    ys, xs = np.nonzero(world.segmentation() == ids[name])
    assert xs.size > 0, f"{name} not in view"
    i = np.argmin((xs - xs.mean()) ** 2 + (ys - ys.mean()) ** 2)
    return (xs[i] + 0.5) / 224, (ys[i] + 0.5) / 224


def test_pickup_then_snap_drop_restores_the_goal_pose(walk):
    goal = _state_by_name(walk)["storage_box"]
    _face(walk, goal.box_corners.mean(0), dist=0.9)
    x, y = _pixel_of(walk, "storage_box")
    r = walk.step(Action(ActionKind.PICKUP, x=x, y=y))
    assert r.success, r.message
    assert walk.held_object == "storage_box"
    ids = {v: k for k, v in walk.segmentation_names().items()}
    assert not (walk.segmentation() == ids["storage_box"]).any()  # hidden while held
    assert not walk.step(Action(ActionKind.PICKUP, x=0.5, y=0.9)).success  # hands full
    r = walk.step(Action(ActionKind.DROP))
    assert r.success and "snap" in r.message, r.message
    assert walk.held_object is None
    after = _state_by_name(walk)["storage_box"]
    np.testing.assert_allclose(after.position, goal.position, atol=0.01)
    np.testing.assert_allclose(after.box_corners, goal.box_corners, atol=0.01)


def test_pickup_out_of_reach_and_not_pickupable(walk):
    goal = _state_by_name(walk)["storage_box"]
    _face(walk, goal.box_corners.mean(0), dist=2.2)
    x, y = _pixel_of(walk, "storage_box")
    before = walk._data.qpos.copy()
    r = walk.step(Action(ActionKind.PICKUP, x=x, y=y))
    assert not r.success and "reach" in r.message
    np.testing.assert_array_equal(walk._data.qpos, before)
    _face(walk, _state_by_name(walk)["dresser_wood/top_level"].box_corners.mean(0), dist=0.9)
    x, y = _pixel_of(walk, "dresser_wood")
    r = walk.step(Action(ActionKind.PICKUP, x=x, y=y))
    assert not r.success and "not pickupable" in r.message


def test_put_on_a_surface_point(walk):
    box = _state_by_name(walk)["storage_box"]
    _face(walk, box.box_corners.mean(0), dist=0.9)
    x, y = _pixel_of(walk, "storage_box")
    assert walk.step(Action(ActionKind.PICKUP, x=x, y=y)).success
    table = next(s for s in walk.room.surfaces if s.name == "low_table")
    p = ((table.lo + table.hi) / 2).tolist()
    from recorders.mujoco_world.sim import support_below

    ztop = support_below(walk.room, walk._data, p[0], p[1], 1.0)
    _face(walk, np.array([p[0], p[1], ztop]), dist=0.8)
    r = walk.step(Action(ActionKind.PUT, point_world=(p[0], p[1], ztop)))
    assert r.success, r.message
    assert walk.held_object is None
    s = _state_by_name(walk)["storage_box"]
    assert np.hypot(*(s.box_corners.mean(0)[:2] - np.array(p))) < 0.1
    assert s.box_corners[:, 2].min() == pytest.approx(ztop, abs=0.03)


def test_open_sets_openness(walk):
    name = "dresser_wood/middle_level"
    _face(walk, _state_by_name(walk)[name].box_corners.mean(0), dist=0.75)
    x, y = _pixel_of(walk, name)
    r = walk.step(Action(ActionKind.OPEN, x=x, y=y, openness=0.8))
    assert r.success, r.message
    assert _state_by_name(walk)[name].openness == pytest.approx(0.8, abs=0.02)
    x, y = _pixel_of(walk, name)
    assert walk.step(Action(ActionKind.OPEN, x=x, y=y, openness=0.0)).success
    assert _state_by_name(walk)[name].openness == pytest.approx(0.0, abs=0.02)
    r = walk.step(Action(ActionKind.OPEN, x=x, y=y))  # no openness given
    assert not r.success and "openness" in r.message
    _face(walk, _state_by_name(walk)["storage_box"].box_corners.mean(0), dist=0.9)
    x, y = _pixel_of(walk, "storage_box")
    r = walk.step(Action(ActionKind.OPEN, x=x, y=y, openness=1.0))
    assert not r.success and "not openable" in r.message


def test_episode_changes_follow_the_roomr_rules(world):
    from recorders.mujoco_world.sim import box_iou

    for i in range(3):
        spec = episode_spec(f"tiny__dev__{i}")
        world.reset(spec, "walkthrough")
        goal = _state_by_name(world)
        world.reset(spec, "unshuffle")
        start = _state_by_name(world)
        changed = 0
        for n, g in goal.items():
            s = start[n]
            if g.openable:
                d = abs(s.openness - g.openness)
                assert d > 0.2 or d < 1e-6
                changed += d > 0.2
            else:
                iou = box_iou(g.box_corners, s.box_corners)
                assert iou < 0.5 or np.abs(g.box_corners - s.box_corners).max() < 0.01
                changed += iou < 0.5
        assert 1 <= changed <= 5
        assert changed == len(world.episode(spec).changes)


def test_same_id_gives_identical_states_and_frames(world):
    import mujoco

    from recorders.mujoco_world import MujocoWorld
    from recorders.mujoco_world.episodes import generate

    spec = episode_spec("tiny__dev__5")
    a = world.reset(spec, "unshuffle")
    qa = world._data.qpos.copy()
    # regenerate from scratch twice (not from the cache): identical states
    eps = [
        generate(
            world.room, mujoco.MjData(world.room.model), spec, lambda x, y: world.is_free(x, y)
        )
        for _ in range(2)
    ]
    for ep in eps:
        np.testing.assert_array_equal(ep.goal_qpos, world.episode(spec).goal_qpos)
        np.testing.assert_array_equal(ep.start_qpos, qa)
    other = MujocoWorld(WorldSettings())
    try:
        b = other.reset(spec, "unshuffle")
        np.testing.assert_array_equal(qa, other._data.qpos)
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
    finally:
        other.close()
    world.reset(episode_spec("tiny__dev__6"), "unshuffle")
    assert not np.array_equal(world._data.qpos, qa)


def test_generating_an_episode_leaves_the_current_state_alone(walk):
    before = walk._data.qpos.copy()
    walk.episode(episode_spec("tiny__dev__11"))
    np.testing.assert_array_equal(walk._data.qpos, before)


def test_failed_action_leaves_world_unchanged(walk):
    before = (walk._data.qpos.copy(), walk.agent_pose)
    for a in (
        Action(ActionKind.DROP),
        Action(ActionKind.PUT, x=0.5, y=0.5),
        Action(ActionKind.OPEN, x=0.5, y=0.5, openness=1.5),
    ):
        assert not walk.step(a).success
    np.testing.assert_array_equal(walk._data.qpos, before[0])
    assert walk.agent_pose == before[1]


def test_top_view_and_bounds(walk):
    img = walk.render_top_view(128, 96)
    assert img.shape == (96, 128, 3) and img.std() > 5
    assert walk.room_bounds() == (0.0, 0.0, 3.0, 3.0)
    with pytest.raises(WorldError):
        walk.set_agent_pose(0.05, 0.05, 0.0, 0.0)


@pytest.mark.parametrize(
    "token", ["nope", "tiny__train__1", "attic__dev__1", "tiny__dev__x", "tiny__dev__5-2"]
)
def test_unknown_episode_ids_are_one_line_errors(token):
    with pytest.raises(UnknownEpisodeError) as exc:
        episode_specs(token)
    assert "\n" not in str(exc.value) and token in str(exc.value)


def test_episode_ids_and_ranges():
    specs = episode_specs("kitchen__test__3-5")
    assert [s.episode_id for s in specs] == [
        "kitchen__test__3",
        "kitchen__test__4",
        "kitchen__test__5",
    ]
    assert len({s.seed for s in specs}) == 3
    assert episode_spec("kitchen__test__3").seed == specs[0].seed
    assert episode_spec("kitchen__dev__3").seed != specs[0].seed


def _moved_object(world, spec) -> str:
    return next(c.name for c in world.episode(spec).changes if c.kind == "move")


def test_unshuffle_pickup_and_snap_drop_at_the_goal_fixes_the_object(world):
    from recorders.mujoco_world.sim import box_iou

    spec = next(
        s
        for s in (episode_spec(f"tiny__dev__{i}") for i in range(20))
        if any(c.kind == "move" for c in world.episode(s).changes)
    )
    world.reset(spec, "walkthrough")
    name = _moved_object(world, spec)
    goal = _state_by_name(world)[name]
    world.reset(spec, "unshuffle")
    start = _state_by_name(world)[name]
    assert box_iou(goal.box_corners, start.box_corners) < 0.5
    _face(world, start.box_corners.mean(0), dist=0.9)
    x, y = _pixel_of(world, name)
    assert world.step(Action(ActionKind.PICKUP, x=x, y=y)).success
    # away from the goal (not in view): a drop falls in front of the agent, no snap
    _face(world, goal.box_corners.mean(0), dist=0.9)
    x0, y0, yaw, pitch = world.agent_pose
    world.set_agent_pose(x0, y0, yaw + 180.0, pitch)
    before = world._data.qpos.copy()
    r = world.step(Action(ActionKind.DROP))
    if r.success:
        assert "snap" not in r.message
        dropped = _state_by_name(world)[name]
        assert box_iou(goal.box_corners, dropped.box_corners) < 0.5
        assert np.hypot(*(dropped.position[:2] - np.array([x0, y0]))) < 1.0
        _face(world, dropped.box_corners.mean(0), dist=0.5)  # maybe on the floor: come close
        x, y = _pixel_of(world, name)
        assert world.step(Action(ActionKind.PICKUP, x=x, y=y)).success
    else:  # nothing to drop onto there: the world is unchanged and the object still held
        np.testing.assert_array_equal(world._data.qpos, before)
    assert world.held_object == name
    _face(world, goal.box_corners.mean(0), dist=0.9)
    r = world.step(Action(ActionKind.DROP))
    assert r.success and "snap" in r.message, r.message
    fixed = _state_by_name(world)[name]
    assert box_iou(goal.box_corners, fixed.box_corners) > 0.9
    np.testing.assert_allclose(fixed.position, goal.position, atol=0.01)


def test_an_open_drawer_blocks_the_way_but_never_traps_the_agent(walk):
    name = "dresser_wood/top_level"
    drawer = _state_by_name(walk)[name]
    _face(walk, drawer.box_corners.mean(0), dist=0.75)
    x, y = _pixel_of(walk, name)
    assert walk.step(Action(ActionKind.OPEN, x=x, y=y, openness=1.0)).success
    opened = _state_by_name(walk)[name].box_corners
    cx, cy = opened[:, :2].mean(0)
    front = opened[:, 1].min()  # the dresser faces -y; the open drawer sticks out below
    assert not walk.is_free(cx, front - 0.1)
    # the agent may stand where the drawer now is (it opened it) and still walks away
    x0, y0 = walk.agent_pose[:2]
    for _ in range(4):
        walk.step(Action(ActionKind.MOVE_BACK))
    assert np.hypot(walk.agent_pose[0] - x0, walk.agent_pose[1] - y0) > 0.2


def test_same_id_is_identical_across_processes(world):
    """A fresh process (its own model build, GL context, caches) gives the same bytes."""
    import hashlib
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import hashlib\n"
        "from recorders.mujoco_world import MujocoWorld, episode_spec\n"
        "w = MujocoWorld(); o = w.reset(episode_spec('tiny__dev__7'), 'unshuffle')\n"
        "print(*(hashlib.sha256(a.tobytes()).hexdigest() for a in (w._data.qpos, o.rgb, o.depth_m)))\n"
    )
    repo = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=repo, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    o = world.reset(episode_spec("tiny__dev__7"), "unshuffle")
    here = [hashlib.sha256(a.tobytes()).hexdigest() for a in (world._data.qpos, o.rgb, o.depth_m)]
    assert out.stdout.split()[-3:] == here


def test_closed_world_says_so_and_can_be_reset_again():
    from recorders.mujoco_world import MujocoWorld

    w = MujocoWorld()
    w.reset(episode_spec(EP), "walkthrough")
    w.close()
    with pytest.raises(WorldError, match="reset"):
        w.observe()
    assert w.reset(episode_spec(EP), "unshuffle").rgb.shape == (224, 224, 3)
    w.close()
