"""Pure perception functions: change maps, regions and sides, geometry, masks, matching."""

from __future__ import annotations

import numpy as np
import pytest

from splatr_data.types import CameraIntrinsics
from splatr_pipeline.perception import change, descriptors, geometry, masks, matching, synthetic

K = CameraIntrinsics.from_vertical_fov(160, 160, 90.0)


def _scene(move: bool):
    goal = synthetic.room(0)
    cur = [b.moved(0.0, -0.8, -0.7) if b.name == "obj1" and move else b for b in goal]
    T = synthetic.look_at([0.0, 0.0, 1.4], [0.0, 1.2, 0.5])
    return synthetic.render(cur, K, T), synthetic.render(goal, K, T), T


def test_no_change_gives_no_regions():
    (rgb, d, _), (grgb, gd, _), _ = _scene(move=False)
    res, de, valid = change.geometric_change_maps(rgb, d, grgb, gd, np.ones_like(gd))
    assert valid.all() and np.abs(res).max() < 1e-6 and de.max() < 1e-3
    regs = change.regions_from_geometric(
        0, res, de, valid, gd, depth_abs_m=0.04, depth_rel=0.03, delta_e_threshold=18,
        align_px=1, open_px=1, min_area_px=5, min_bbox_side_px=2, max_area_frac=0.5,
    )  # fmt: skip
    assert regs == []


def test_moved_object_gives_goal_and_current_regions_on_the_right_pixels():
    (rgb, d, inst), (grgb, gd, ginst), _ = _scene(move=True)
    res, de, valid = change.geometric_change_maps(rgb, d, grgb, gd, np.ones_like(gd))
    regs = change.regions_from_geometric(
        0, res, de, valid, gd, depth_abs_m=0.04, depth_rel=0.03, delta_e_threshold=18,
        align_px=1, open_px=1, min_area_px=5, min_bbox_side_px=2, max_area_frac=0.5,
    )  # fmt: skip
    obj = 11  # obj1's instance id
    sides = {r.side for r in regs}
    assert sides == {"current", "goal"}
    for r in regs:
        where = inst if r.side == "current" else ginst
        # most of a current region shows the object now; most of a goal region showed it before
        assert (where[r.mask] == obj).mean() > 0.6, r.side
        assert (r.median_residual_m < 0) == (r.side == "current")


def test_alpha_hides_uncovered_pixels():
    (rgb, d, _), (grgb, gd, _), _ = _scene(move=True)
    _, _, valid = change.geometric_change_maps(rgb, d, grgb, gd, np.zeros_like(gd))
    assert not valid.any()


def test_patch_similarity_regions_components_and_side():
    sim = np.ones((8, 8), np.float32)
    sim[1:3, 1:3] = 0.1  # region A (4 patches)
    sim[5, 5] = 0.2  # region B (1 patch): 12 px > 6 px bbox side → kept
    sim[2, 3] = 0.9  # not changed (threshold 0.35)
    obs = np.full((96, 96), 2.0, np.float32)
    goal = np.full((96, 96), 2.0, np.float32)
    obs[12:36, 12:36] = 1.5  # nearer now → current
    goal[60:72, 60:72] = 1.0  # nearer in the goal → goal side
    regs = change.regions_from_patch_similarity(
        3, sim, obs, goal, threshold=0.35, min_bbox_side_px=6, min_side_depth_m=0.01
    )
    assert [(r.side, r.bbox_px) for r in regs] == [
        ("current", (12, 12, 36, 36)),
        ("goal", (60, 60, 72, 72)),
    ]
    assert all(r.frame == 3 for r in regs) and regs[0].score == pytest.approx(0.9)
    # diagonal patches are not 4-connected
    diag = np.ones((4, 4), np.float32)
    diag[0, 0] = diag[1, 1] = 0.0
    assert len(change.components(diag < 0.35)) == 2
    # a region whose bbox side is <= 6 px is dropped
    small = change.regions_from_patch_similarity(
        0, sim, obs, goal, threshold=0.35, min_bbox_side_px=12, min_side_depth_m=0.01
    )
    assert [r.bbox_px for r in small] == [(12, 12, 36, 36)]


def test_cosine_similarity_of_token_grids():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(2, 4, 5, 16)).astype(np.float32)
    assert np.allclose(change.patch_cosine_similarity(a, a), 1.0, atol=1e-5)
    assert np.allclose(change.patch_cosine_similarity(a, -a), -1.0, atol=1e-5)
    assert change.patch_cosine_similarity(a, 3 * a).shape == (2, 4, 5)


def test_backproject_project_round_trip_and_nn_ratio():
    (_, d, _), _, T = _scene(move=False)
    m = np.zeros_like(d, bool)
    m[40:50, 30:60] = True
    pts = geometry.backproject(m, d, K, T)
    assert pts.shape == (300, 3)
    uv, z = geometry.project(pts, K, T)
    v, u = np.nonzero(m)
    assert np.allclose(uv[:, 0], u + 0.5, atol=1e-3) and np.allclose(z, d[m], atol=1e-4)
    assert geometry.nn_ratio(pts, pts + np.array([0.01, 0, 0]), 0.025) == 1.0
    assert geometry.nn_ratio(pts, pts + np.array([0, 0, 0.5]), 0.025) == 0.0
    assert len(geometry.voxel_downsample(pts, 0.05)) < len(pts)


def test_shape_and_colour_similarity_prefer_the_same_object():
    rng = np.random.default_rng(1)
    cube = rng.uniform(0, 0.1, (500, 3))
    slab = rng.uniform(0, 1, (500, 3)) * [0.6, 0.4, 0.02]
    s_same = geometry.shape_similarity(geometry.shape_stats(cube), geometry.shape_stats(cube + 2))
    s_diff = geometry.shape_similarity(geometry.shape_stats(cube), geometry.shape_stats(slab))
    assert s_same > 0.95 > s_diff
    red = np.zeros((8, 8, 3), np.uint8)
    red[..., 0] = 200
    blue = red[..., ::-1].copy()
    m = np.ones((8, 8), bool)
    h = descriptors.colour_histogram
    assert float(h(red, m, (8, 4, 4)) @ h(red, m, (8, 4, 4))) == pytest.approx(1.0)
    assert float(h(red, m, (8, 4, 4)) @ h(blue, m, (8, 4, 4))) < 0.1


def test_matchers_hungarian_beats_greedy_and_respect_threshold():
    sim = np.array([[0.9, 0.85], [0.84, 0.1]])
    assert matching.greedy(sim, 0.6) == [(0, 0, 0.9)]
    assert [(r, c) for r, c, _ in matching.hungarian(sim, 0.6)] == [(0, 1), (1, 0)]
    assert matching.hungarian(sim, 0.86) == [(0, 0, 0.9)]
    assert matching.hungarian(np.zeros((0, 3)), 0.6) == []
    kind = matching.match_kind
    assert kind(0.2, 0.01, open_max_displacement_m=0.6, open_max_gap_m=0.05) == "open"
    assert kind(0.2, 0.3, open_max_displacement_m=0.6, open_max_gap_m=0.05) == "move"
    assert kind(1.0, 0.01, open_max_displacement_m=0.6, open_max_gap_m=0.05) == "move"


def test_masks_png_round_trip_central_pixel_and_grabcut():
    m = np.zeros((40, 60), bool)
    m[10:30, 20:50] = True
    assert np.array_equal(masks.png_to_mask(masks.mask_to_png(m)), m)
    u, v = masks.central_pixel(m)
    assert 20 / 60 < u < 50 / 60 and 10 / 40 < v < 30 / 40
    assert m[int(v * 40), int(u * 60)]
    with pytest.raises(ValueError):
        masks.central_pixel(np.zeros((4, 4), bool))
    # GrabCut recovers a red object from a prior that spills onto the grey background
    rgb = np.full((40, 60, 3), 120, np.uint8)
    rgb[m] = (220, 20, 20)
    rgb += np.random.default_rng(0).integers(0, 8, rgb.shape, dtype=np.uint8)
    prior = np.zeros_like(m)
    prior[8:32, 18:53] = True
    out = masks.grabcut_refine(rgb, prior, (18, 8, 53, 32), margin_px=2, iters=3)
    iou = (out & m).sum() / (out | m).sum()
    assert iou > 0.9


def test_goal_views_are_addressed_by_unshuffle_frame():
    from splatr_data.errors import NotFoundError
    from splatr_pipeline.perception.goal_views import ArrayGoalViews, FrameIndexedGoalViews

    rgb = np.arange(3)[:, None, None, None] * np.ones((3, 4, 5, 3), np.uint8)
    rows = ArrayGoalViews(rgb, np.ones((3, 4, 5), np.float32))
    rows.frame_index = [4, 8, 12]  # the render stage's layout: row r holds unshuffle frame 4r+4
    views = FrameIndexedGoalViews(rows)
    assert views.frames == [4, 8, 12] and int(views.rgb(8)[0, 0, 0]) == 1
    assert views.alpha(12).dtype == np.float32
    with pytest.raises(NotFoundError):
        views.depth_m(5)


def _goal_cloud(tmp_path, size=160):
    from splatr_pipeline.splat.stages import read_pointcloud

    d = synthetic.write_goal_cloud(tmp_path / "pc", seed=0, n_frames=24, size=size)
    pts, cols = read_pointcloud(d)
    assert len(pts) == len(cols) > 1000 and (cols >= 0).all() and (cols <= 1).all()
    return change.GoalCloud.build(pts, colors=cols)


def _cloud_masks(depth, T, cloud, **kw):
    maps = change.cloud_change_maps(depth, K, T, cloud, align_px=1)
    args = dict(tol_m=0.02, tol_rel=0.0, carve_abs_m=0.02, carve_rel=0.0, close_px=2, open_px=1)
    return change.cloud_changed_masks(depth, maps, **{**args, **kw}), maps


def test_cloud_test_is_quiet_on_an_unchanged_room(tmp_path):
    """The goal cloud comes from other views (a lower tour): voxel quantisation and new view
    angles alone must not look like change."""
    cloud = _goal_cloud(tmp_path)
    (_, d, _), _, T = _scene(move=False)
    m, maps = _cloud_masks(d, T, cloud)
    dist, cloud_z = maps.dist_m, maps.cloud_z_m
    seen = np.abs(cloud_z - d) < 0.03  # surfaces the goal tour saw too
    assert seen.mean() > 0.7 and np.percentile(dist[seen], 99) < 0.02
    # the floor right below the camera is not in the goal cloud (never seen), but lies behind
    # the cloud's surfaces on no ray: no change either way
    assert (dist > 0.02).mean() > 0.05
    assert m["current"].sum() == 0 and m["goal"].sum() == 0


def test_cloud_test_finds_both_sides_of_a_move_without_the_render(tmp_path):
    cloud = _goal_cloud(tmp_path)
    (rgb, d, inst), (_, gd, ginst), T = _scene(move=True)
    m, maps = _cloud_masks(d, T, cloud)
    obj = 11  # obj1's instance id
    # current: the object where it stands now; goal: where it stood (now seen through)
    assert m["current"].sum() > 30 and (inst[m["current"]] == obj).mean() > 0.9
    assert m["goal"].sum() > 30 and (ginst[m["goal"]] == obj).mean() > 0.8
    assert (inst[m["goal"]] != obj).all()
    # the carved points carry the walkthrough's colours of the object that is gone
    colour = np.array(next(b.rgb for b in synthetic.room(0) if b.instance == obj))
    hit = maps.carved & (ginst == obj)
    assert hit.sum() > 30
    assert np.abs(maps.carve_rgb[hit].astype(float).mean(0) - colour).max() < 60
    # the render residual is not used: a goal render biased 3 cm nearer changes nothing, while
    # the residual test then paints large areas "goal"
    res, de, valid = change.geometric_change_maps(rgb, d, rgb, gd - 0.03, np.ones_like(gd))
    render_masks = change.geometric_changed_masks(
        res, de, valid, gd - 0.03, depth_abs_m=0.02, depth_rel=0.0, delta_e_threshold=18,
        align_px=1, open_px=1,
    )  # fmt: skip
    assert render_masks["goal"].mean() > 0.1 > 20 * m["goal"].mean()
    both = change.combine_masks(render_masks, m, {"current": "only", "goal": "only"})
    assert (both["goal"] == m["goal"]).all() and (both["current"] == m["current"]).all()


def test_cloud_test_ignores_surfaces_the_goal_never_saw_in_front_of(tmp_path):
    """An observed point behind the goal surface on its ray (a place the goal cloud hides) is
    not a "current" change; a point in front of it, off every goal point, is."""
    cloud = change.GoalCloud.build(
        np.stack(np.meshgrid(np.linspace(-1, 1, 101), [2.0], np.linspace(0, 2, 101)), -1)
        .reshape(-1, 3)
        .astype(np.float32)
    )  # a wall at y = 2
    T = synthetic.look_at([0.0, 0.0, 1.0], [0.0, 2.0, 1.0])
    far = np.full((160, 160), 2.5, np.float32)  # sees 0.5 m behind the wall
    near = np.full((160, 160), 1.5, np.float32)  # something 0.5 m in front of it
    m_far, _ = _cloud_masks(far, T, cloud)
    m_near, _ = _cloud_masks(near, T, cloud)
    wall_px = m_near["current"]
    assert wall_px.mean() > 0.2 and not m_far["current"].any()  # the wall covers ~1/4 of the view
    # seen through the wall: the wall's points are now gone ("goal")
    assert m_far["goal"].mean() > 0.2 and not m_near["goal"].any()


def test_splat_reach_widens_the_tolerance():
    pts = np.array([[0.0, 0.0, 0.0]], np.float32)
    tight = change.GoalCloud.build(pts)
    wide = change.GoalCloud.build(pts, reach_m=np.array([0.05], np.float32))
    T = synthetic.look_at([0.0, -1.04, 0.0], [0.0, 0.0, 0.0])
    d = np.zeros((160, 160), np.float32)
    d[80, 80] = 1.0  # a point 4 cm in front of the Gaussian's mean
    a = change.cloud_change_maps(d, K, T, tight, align_px=0).dist_m[80, 80]
    b = change.cloud_change_maps(d, K, T, wide, align_px=0).dist_m[80, 80]
    assert a == pytest.approx(0.04, abs=0.005) and b == 0.0
