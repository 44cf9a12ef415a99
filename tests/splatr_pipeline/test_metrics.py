"""RoomR metrics on hand-built states, against values worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splatr_data.errors import ConfigError, DataError
from splatr_data.rotations import quat_wxyz_to_matrix
from splatr_data.types import ObjectState
from splatr_pipeline import geometry
from splatr_pipeline.metrics import (
    EnergyConfig,
    EpisodeMetrics,
    aggregate,
    compare_states,
    episode_metrics,
    object_energy,
)


def yaw_quat(deg: float) -> np.ndarray:
    h = math.radians(deg) / 2
    return np.array([math.cos(h), 0.0, 0.0, math.sin(h)])


def state(
    name: str,
    center=(0.0, 0.0, 0.5),
    half=(0.1, 0.1, 0.1),
    yaw_deg: float = 0.0,
    *,
    pickupable: bool = True,
    openable: bool = False,
    openness: float | None = None,
    broken: bool = False,
) -> ObjectState:
    q = yaw_quat(yaw_deg)
    box = geometry.OrientedBox(
        np.asarray(center, float), quat_wxyz_to_matrix(q), np.asarray(half, float)
    )
    return ObjectState(
        name=name,
        category=name.split("_")[0],
        position=np.asarray(center, float),
        rotation_wxyz=q,
        box_corners=box.corners(),
        pickupable=pickupable,
        openable=openable,
        openness=openness,
        broken=broken,
    )


def moved(s: ObjectState, delta) -> ObjectState:
    d = np.asarray(delta, float)
    return ObjectState(
        s.name,
        s.category,
        s.position + d,
        s.rotation_wxyz,
        s.box_corners + d,
        s.pickupable,
        s.openable,
        s.openness,
        s.broken,
    )


# --- per-object energy ---------------------------------------------------------------------


def test_identical_state_has_zero_energy():
    g = state("Mug_1")
    assert object_energy(g, g) == 0.0


def test_moved_one_metre_energy_from_corner_distance():
    # 0.2 m cube moved 1 m along x: IoU 0, nearest corners 0.8 m apart
    g = state("Mug_1")
    e = object_energy(g, moved(g, (1.0, 0.0, 0.0)))
    assert e == pytest.approx(0.5 * 1.0 + 0.5 * (0.8 / 2.0))


def test_moved_far_energy_saturates_at_one():
    g = state("Mug_1")
    assert object_energy(g, moved(g, (5.0, 0.0, 0.0))) == pytest.approx(1.0)


def test_moved_five_millimetres_counts_as_same_pose():
    g = state("Mug_1")
    c = moved(g, (0.005, 0.0, 0.0))
    assert compare_states(g, c).iou == 1.0
    assert object_energy(g, c) == 0.0


def test_partial_overlap_uses_iou_only():
    # 0.2 m cube shifted 0.15 m: IoU = 0.05 / 0.35; IoU > 0 so no distance term
    g = state("Mug_1")
    iou = 0.05 / 0.35
    assert object_energy(g, moved(g, (0.15, 0, 0))) == pytest.approx(0.5 * (1 - iou / 0.5))
    # shifted 0.02 m: IoU 0.18 / 0.22 > 0.5, not misplaced
    assert object_energy(g, moved(g, (0.02, 0, 0))) == 0.0


def test_rotated_only_object():
    # 0.2 x 0.1 x 0.1 box turned 90 deg about the vertical in place: IoU = 1/3
    g = state("Book_1", half=(0.1, 0.05, 0.05))
    c = state("Book_1", half=(0.1, 0.05, 0.05), yaw_deg=90.0)
    diff = compare_states(g, c)
    assert diff.position_dist_m == 0.0
    assert diff.rotation_dist_deg == pytest.approx(45.0)  # official measure: half the angle
    assert diff.iou == pytest.approx(1 / 3)
    assert object_energy(g, c) == pytest.approx(0.5 * (1 - (1 / 3) / 0.5))


def test_small_rotation_official_versus_geodesic():
    # a thin 1 m rod turned 15 deg about its centre: official distance 7.5 deg < 10 -> same pose;
    # with the geodesic angle the boxes are compared: overlap is a rhombus of area w^2 / sin(15)
    half = (0.5, 0.01, 0.01)
    g = state("Knife_1", half=half)
    c = state("Knife_1", half=half, yaw_deg=15.0)
    assert object_energy(g, c) == 0.0
    w = 0.02
    inter = (w * w / math.sin(math.radians(15))) * w
    vol = 1.0 * w * w
    iou = inter / (2 * vol - inter)
    geo = EnergyConfig(rotation="geodesic")
    assert compare_states(g, c, geo).rotation_dist_deg == pytest.approx(15.0)
    assert object_energy(g, c, geo) == pytest.approx(0.5 * (1 - iou / 0.5), rel=1e-6)


@pytest.mark.parametrize(("delta", "expected"), [(0.15, 0.0), (0.25, 1.0)])
def test_openness_change_of_an_openable(delta, expected):
    g = state("Drawer_1", pickupable=False, openable=True, openness=0.3)
    c = state("Drawer_1", pickupable=False, openable=True, openness=0.3 + delta)
    # a drawer's box moves as it opens; only openness counts
    c = moved(c, (0.3 * delta, 0, 0))
    assert object_energy(g, c) == expected


def test_openable_and_pickupable_uses_the_box():
    g = state("Laptop_1", openable=True, openness=0.0)
    c = state("Laptop_1", openable=True, openness=1.0)
    assert object_energy(g, c) == 0.0  # same box, openness ignored for pickupables


def test_broken_object_has_energy_one():
    g = state("Vase_1")
    assert object_energy(g, state("Vase_1", broken=True)) == 1.0
    assert object_energy(g, None) == 1.0


def test_openness_in_one_state_only_is_an_error():
    g = state("Drawer_1", pickupable=False, openable=True, openness=0.3)
    with pytest.raises(DataError):
        object_energy(g, state("Drawer_1", pickupable=False, openable=True, openness=None))


def test_bad_config_is_rejected():
    with pytest.raises(ConfigError):
        EnergyConfig(iou="voxel")  # type: ignore[arg-type]


def test_sampled_iou_option_is_the_official_estimate():
    g = state("Book_1", half=(0.1, 0.05, 0.05))
    c = state("Book_1", half=(0.1, 0.05, 0.05), yaw_deg=90.0)
    sampled = compare_states(g, c, EnergyConfig(iou="sampled")).iou
    # 13^3 cell centres of the turned box, 1 mm tolerance: 7/19, not the exact 1/3
    assert sampled == pytest.approx(geometry.iou_sampled(g.box_corners, c.box_corners))
    assert sampled != pytest.approx(1 / 3)
    assert abs(sampled - 1 / 3) < 0.05


# --- episode metrics -----------------------------------------------------------------------


def _scene():
    goal = [
        state("Mug_1", center=(0, 0, 0.5)),
        state("Apple_1", center=(2, 0, 0.5)),
        state("Drawer_1", center=(4, 0, 0.5), pickupable=False, openable=True, openness=0.0),
    ]
    return goal


def test_identical_episode():
    goal = _scene()
    m = episode_metrics(goal, goal, goal, episode_id="x")
    assert m.start_energy == 0.0 and m.end_energy == 0.0
    assert m.success == 1.0 and m.prop_fixed == 1.0 and m.prop_fixed_strict == 1.0
    assert m.prop_misplaced is None and m.energy_prop is None
    assert m.num_initially_misplaced == 0 and m.num_objects == 3


def test_fixed_one_but_misplaced_another():
    goal = _scene()
    start = [moved(goal[0], (1, 0, 0)), goal[1], goal[2]]
    end = [goal[0], moved(goal[1], (1, 0, 0)), goal[2]]
    m = episode_metrics(goal, start, end)
    e = 0.5 + 0.5 * 0.4
    assert m.start_energy == pytest.approx(e) and m.end_energy == pytest.approx(e)
    assert m.num_initially_misplaced == 1 and m.num_fixed == 1 and m.num_newly_misplaced == 1
    assert m.prop_fixed == 1.0
    assert m.prop_fixed_strict == 0.0
    assert m.success == 0.0
    assert m.prop_misplaced == 1.0
    assert m.energy_prop == pytest.approx(1.0)
    assert m.num_changed == 2  # both pickupables moved during the unshuffle phase


def test_partial_fix_and_broken_object():
    goal = _scene()
    opened = state("Drawer_1", center=(4, 0, 0.5), pickupable=False, openable=True, openness=0.9)
    start = [moved(goal[0], (1, 0, 0)), moved(goal[1], (1, 0, 0)), opened]
    end = [goal[0], state("Apple_1", center=(3, 0, 0.5), broken=True), opened]
    m = episode_metrics(goal, start, end)
    assert m.num_initially_misplaced == 3
    assert m.num_fixed == 1 and m.num_broken == 1 and m.num_newly_misplaced == 0
    assert m.prop_fixed == pytest.approx(1 / 3) and m.prop_fixed_strict == pytest.approx(1 / 3)
    assert m.prop_misplaced == pytest.approx(2 / 3)
    assert m.start_energy == pytest.approx(0.7 + 0.7 + 1.0)
    assert m.end_energy == pytest.approx(1.0 + 1.0)
    assert m.energy_prop == pytest.approx(2.0 / 2.4)
    assert m.object_energies_end["Apple_1"] == 1.0


def test_vanished_object_counts_as_broken():
    goal = _scene()
    m = episode_metrics(goal, goal, goal[1:])
    assert m.num_broken == 1 and m.end_energy == 1.0 and m.num_newly_misplaced == 1


def test_duplicate_names_rejected():
    goal = _scene()
    with pytest.raises(DataError):
        episode_metrics(goal, goal + goal[:1], goal)


def test_to_dict_round_trip_and_aggregate():
    goal = _scene()
    start = [moved(goal[0], (1, 0, 0)), goal[1], goal[2]]
    a = episode_metrics(goal, start, goal, episode_id="a")  # solved
    b = episode_metrics(goal, start, start, episode_id="b")  # nothing done
    c = episode_metrics(goal, goal, goal, episode_id="c")  # nothing to do
    assert EpisodeMetrics.from_dict(a.to_dict()) == a
    agg = aggregate([a, b, c])
    assert agg.n_episodes == 3
    assert agg.success == pytest.approx(2 / 3)
    assert agg.prop_fixed == pytest.approx((1 + 0 + 1) / 3)
    assert agg.prop_misplaced == pytest.approx(0.5) and agg.n_prop_misplaced == 2
    assert agg.energy_prop == pytest.approx(0.5) and agg.n_energy_prop == 2
    row = agg.table_row()
    assert row["success_pct"] == pytest.approx(200 / 3)
    with pytest.raises(ConfigError):
        aggregate([])


# --- box geometry ----------------------------------------------------------------------------


def test_exact_iou_matches_monte_carlo_for_tilted_boxes():
    rng = np.random.default_rng(3)
    from scipy.spatial.transform import Rotation

    for _ in range(3):
        boxes = []
        for _ in range(2):
            R = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
            boxes.append(
                geometry.OrientedBox(rng.normal(0, 0.05, 3), R, rng.uniform(0.05, 0.15, 3))
            )
        a, b = boxes
        exact = geometry.iou_exact(a.corners(), b.corners()[rng.permutation(8)])
        pts = rng.uniform(-0.4, 0.4, (400_000, 3))
        ia, ib = a.contains(pts), b.contains(pts)
        mc = (ia & ib).sum() / (ia | ib).sum()
        assert exact == pytest.approx(mc, abs=0.01)
        assert geometry.iou_exact(b, a) == pytest.approx(exact, abs=1e-9)


def test_touching_and_disjoint_boxes_have_zero_iou():
    g = state("Mug_1")
    assert geometry.iou_exact(g.box_corners, moved(g, (0.2, 0, 0)).box_corners) == 0.0
    assert geometry.iou_exact(g.box_corners, moved(g, (0.5, 0.5, 0)).box_corners) == 0.0


def test_degenerate_box_is_rejected():
    flat = np.zeros((8, 3))
    flat[:, :2] = np.random.default_rng(0).uniform(size=(8, 2))
    with pytest.raises(geometry.GeometryError):
        geometry.OrientedBox.from_corners(flat)


def test_rotation_measures_against_scipy():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(7)
    for _ in range(200):
        a, b = (Rotation.random(random_state=int(rng.integers(1 << 30))) for _ in range(2))
        qa, qb = np.roll(a.as_quat(), 1), np.roll(b.as_quat(), 1)  # xyzw -> wxyz
        rel = (a * b.inv()).as_rotvec()
        official = np.abs(rel).sum() * 180 / (2 * math.pi)
        assert geometry.official_rotation_distance_deg(qa, qb) == pytest.approx(official, abs=1e-9)
        assert geometry.geodesic_angle_deg(qa, qb) == pytest.approx(
            math.degrees(np.linalg.norm(rel)), abs=1e-6
        )
        assert quat_wxyz_to_matrix(qa) == pytest.approx(a.as_matrix(), abs=1e-12)
