"""Planner on synthetic grids: fast-marching travel times, inflation, frontiers, nav_action."""

from __future__ import annotations

import math

import numpy as np
import pytest

from recorders.agent.mapping import AgentPose, MapConfig, OccupancyMap
from recorders.agent.navigation import MOVES, NavConfig, nav_action
from recorders.agent.planner import frontier, inflate, segment_clear, travel_time
from recorders.protocol import WorldSettings
from splatr_data.types import ActionKind

RES = 0.05


def test_travel_time_goes_around_a_wall_through_its_gap():
    trav = np.ones((60, 60), bool)
    trav[30, :50] = False  # wall along y = 30 with a gap at x >= 50
    goal = np.zeros_like(trav)
    goal[50, 10] = True
    t = travel_time(trav, goal, RES)
    start = (10, 10)
    # straight line is 40 cells = 2 m; through the gap it is ~2 * hypot(40, 20) cells
    via_gap = 2 * math.hypot(40, 20) * RES
    assert t[start] > 2.0 + 0.5
    assert t[start] == pytest.approx(via_gap, rel=0.1)
    assert np.isinf(t[30, 5])  # inside the wall
    assert t[goal].max() == 0.0


def test_travel_time_is_inf_where_the_goal_cannot_be_reached():
    trav = np.ones((40, 40), bool)
    trav[20, :] = False  # a full wall
    goal = np.zeros_like(trav)
    goal[30, 20] = True
    t = travel_time(trav, goal, RES)
    assert np.isinf(t[5, 5])
    assert np.isfinite(t[35, 5])
    assert np.isinf(travel_time(trav, np.zeros_like(trav), RES)).all()


def test_slow_cells_are_avoided_when_a_fast_detour_exists():
    trav = np.ones((40, 80), bool)
    speed = np.ones(trav.shape)
    speed[:, 30:50] = 0.05  # a slow band between start and goal...
    speed[35:, 30:50] = 1.0  # ...with a fast lane at the bottom
    goal = np.zeros_like(trav)
    goal[5, 70] = True
    t = travel_time(trav, goal, RES, speed)
    straight_slow = 20 * RES / 0.05
    assert t[5, 10] < straight_slow  # goes down to the lane instead


def test_inflate_radius():
    obst = np.zeros((21, 21), bool)
    obst[10, 10] = True
    infl = inflate(obst, 0.2, RES)
    assert infl[10, 14] and not infl[10, 15]
    assert infl[10, 6] and not infl[10, 5]
    assert infl.sum() == pytest.approx(math.pi * 4**2, rel=0.25)


def test_frontier_is_free_next_to_unseen_and_ignores_tiny_holes():
    seen = np.zeros((40, 40), bool)
    seen[:, :20] = True
    free = seen.copy()
    seen[10, 5] = free[10, 5] = False  # a one-cell hole in the middle of seen floor
    f = frontier(free, seen)
    assert f[:, 19].all()  # the boundary column
    assert not f[:, :18].any()  # nothing around the hole
    assert not f[:, 20:].any()


def test_segment_clear():
    blocked = np.zeros((10, 10), bool)
    blocked[5, 5] = True
    assert not segment_clear(blocked, np.array([5, 0]), np.array([5, 9]))
    assert segment_clear(blocked, np.array([0, 0]), np.array([0, 9]))
    assert not segment_clear(blocked, np.array([0, 0]), np.array([0, 12]))  # leaves the grid


def _known_room(width_m=4.0, depth_m=3.0, wall_x_m=2.0, gap_y_m=(2.2, 3.0)) -> OccupancyMap:
    """A fully known room with an inner wall at x = wall_x that has a gap."""
    m = OccupancyMap(
        MapConfig(resolution_m=RES), np.zeros(2), (int(depth_m / RES), int(width_m / RES))
    )
    m.floor_z, m.camera_height_m = 0.0, 1.5
    m.seen_hits[:] = 1
    m.free_hits[:] = 1
    m.obstacle_hits[[0, -1], :] = 5
    m.obstacle_hits[:, [0, -1]] = 5
    ix = int(wall_x_m / RES)
    iy0, iy1 = int(gap_y_m[0] / RES), int(gap_y_m[1] / RES)
    m.obstacle_hits[:iy0, ix] = 5
    m.obstacle_hits[iy1:, ix] = 5
    return m


def _simulate(m: OccupancyMap, pose: AgentPose, goal: np.ndarray, settings: WorldSettings, n=80):
    """Apply nav_action's decisions kinematically; return poses visited and the final status."""
    cfg = NavConfig()
    poses = [pose]
    for _ in range(n):
        d = nav_action(m, pose, goal, settings, cfg)
        if d.status != "move":
            return poses, d.status
        k = d.action.kind
        if k in MOVES:
            a = pose.heading_rad + math.radians(MOVES[k])
            xy = pose.xy + settings.grid_m * np.array([math.cos(a), math.sin(a)])
            pose = AgentPose(xy[0], xy[1], pose.z, pose.heading_rad, pose.pitch_down_deg)
        else:
            sign = 1 if k == ActionKind.ROTATE_LEFT else -1
            h = pose.heading_rad + sign * math.radians(settings.rotate_deg)
            pose = AgentPose(pose.x, pose.y, pose.z, h, pose.pitch_down_deg)
        poses.append(pose)
    return poses, "budget"


@pytest.mark.parametrize("rotate_deg", [90.0, 30.0])
def test_nav_action_reaches_the_goal_through_the_gap_without_touching_obstacles(rotate_deg):
    m = _known_room()
    settings = WorldSettings(rotate_deg=rotate_deg)
    goal = np.zeros(m.shape, bool)
    gc = m.world_to_cell(np.array([3.25, 0.5]))
    goal[gc[0] - 3 : gc[0] + 4, gc[1] - 3 : gc[1] + 4] = True
    start = AgentPose(0.5, 0.5, 1.5, math.pi / 2, 30.0)
    poses, status = _simulate(m, start, goal, settings, n=120)
    assert status == "arrived"
    end = poses[-1]
    assert math.hypot(end.x - 3.25, end.y - 0.5) <= 0.25
    # every position keeps the agent radius from the walls, and the path went through the gap
    dist_to_obstacle = inflate(m.obstacle, NavConfig().agent_radius_m - 0.01, RES)
    for p in poses:
        c = m.world_to_cell(p.xy)
        assert not dist_to_obstacle[c[0], c[1]], (p.x, p.y)
    crossing = [p for p in poses if abs(p.x - 2.0) < 0.2]
    assert crossing and all(p.y > 2.2 for p in crossing)


def test_nav_action_says_unreachable_for_a_closed_room():
    m = _known_room(gap_y_m=(3.0, 3.0))  # no gap
    goal = np.zeros(m.shape, bool)
    gc = m.world_to_cell(np.array([3.25, 0.5]))
    goal[gc[0], gc[1]] = True
    d = nav_action(m, AgentPose(0.5, 0.5, 1.5, 0.0, 30.0), goal, WorldSettings(), NavConfig())
    assert d.status == "unreachable"


def test_lattice_plan_finds_the_fewest_actions_and_keeps_clear():
    from recorders.agent.navigation import goal_travel_time, lattice_plan

    m = _known_room()
    settings = WorldSettings()
    cfg = NavConfig(allow_strafe=False)
    goal = np.zeros(m.shape, bool)
    gc = m.world_to_cell(np.array([3.25, 0.5]))
    goal[gc[0] - 3 : gc[0] + 4, gc[1] - 3 : gc[1] + 4] = True
    start = AgentPose(0.5, 0.5, 1.5, math.pi / 2, 30.0)
    field, blocked, win = goal_travel_time(m, goal, start.xy, cfg)
    off = np.array([win[0].start, win[1].start])
    plan = lattice_plan(m, start, goal[win], field, blocked, off, m.free_in(win), settings, cfg)
    assert plan
    pose, visited = start, []
    for a in plan:
        if a.kind == ActionKind.MOVE_AHEAD:
            xy = pose.xy + 0.25 * np.array([math.cos(pose.heading_rad), math.sin(pose.heading_rad)])
            pose = AgentPose(xy[0], xy[1], pose.z, pose.heading_rad, pose.pitch_down_deg)
            visited.append(pose)
        else:
            sign = 1 if a.kind == ActionKind.ROTATE_LEFT else -1
            pose = AgentPose(pose.x, pose.y, pose.z, pose.heading_rad + sign * math.pi / 2, 30.0)
    c = m.world_to_cell(pose.xy)
    assert goal[c[0], c[1]]
    for p in visited:
        c = m.world_to_cell(p.xy) - off
        assert not blocked[c[0], c[1]]
    # the gap is at y in [2.2, 3.0]: up ~8 moves, across ~11, down ~8, plus a few turns
    moves = sum(a.kind == ActionKind.MOVE_AHEAD for a in plan)
    assert 20 <= moves <= 30 and len(plan) - moves <= 4


def test_an_agent_one_radius_from_two_walls_leaves_the_corner():
    """Standing exactly one agent radius from two walls (where the world lets it stand and slide
    along either), every move runs along a wall at that distance: those cells must be free."""
    m = _known_room(gap_y_m=(0.0, 3.0))  # no inner wall
    r_cells = round(NavConfig().agent_radius_m / RES)
    x, y = m.cell_to_world(np.array([[r_cells, r_cells]]))[0]  # row 0 / column 0 are the walls
    goal = np.zeros(m.shape, bool)
    gc = m.world_to_cell(np.array([2.0, 1.5]))
    goal[gc[0] - 2 : gc[0] + 3, gc[1] - 2 : gc[1] + 3] = True
    poses, status = _simulate(m, AgentPose(x, y, 1.5, 0.0, 30.0), goal, WorldSettings(), n=60)
    assert status == "arrived", (status, poses[-1])
