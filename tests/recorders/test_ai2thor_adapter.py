"""The AI2-THOR adapter on a real event's metadata (iTHOR_Kitchen_Val_09, 67 objects), and RoomR
energies of perturbed real objects against values worked out by hand."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from recorders.ai2thor_world import adapter
from splatr_data.errors import CorruptFileError
from splatr_data.rotations import quat_wxyz_to_matrix
from splatr_data.types import ObjectState
from splatr_pipeline import geometry
from splatr_pipeline.metrics import object_energy

FIXTURE = (
    Path(__file__).resolve().parents[2]
    / ".."
    / "shared"
    / "fixtures"
    / "ai2thor"
    / "instance_segmentation_metadata.json"
)

pytestmark = pytest.mark.skipif(not FIXTURE.is_file(), reason="AI2-THOR fixture not in ../shared")


@pytest.fixture(scope="module")
def metadata() -> dict:
    return json.loads(FIXTURE.read_text())


def test_every_object_maps(metadata):
    objs = metadata["objects"]
    assert len(objs) == 67
    states = adapter.object_states(metadata, scored_only=False)
    assert len(states) == 67 and len({s.name for s in states}) == 67
    for s, o in zip(states, sorted(objs, key=lambda o: o["name"])):
        p = o["position"]
        # (x, y, z)_unity -> (x, z, y)_world: Unity's up axis becomes z
        assert s.position == pytest.approx([p["x"], p["z"], p["y"]])
        assert s.box_corners.shape == (8, 3)
        assert s.category == o["objectType"]
        assert s.pickupable == o["pickupable"] and s.openable == o["openable"]
        assert s.broken == o["isBroken"]
        assert (s.openness is not None) == o["openable"]
        assert np.linalg.norm(s.rotation_wxyz) == pytest.approx(1.0)
        assert ObjectState.from_dict(s.to_dict()).name == s.name


def test_rotations_stay_proper(metadata):
    for o in metadata["objects"]:
        R = adapter.world_rotation_from_euler(o["rotation"])
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert pytest.approx(np.eye(3), abs=1e-12) == R @ R.T
        q = adapter.object_state(o).rotation_wxyz
        assert quat_wxyz_to_matrix(q) == pytest.approx(R, abs=1e-9)


def test_a_yaw_turns_about_world_up():
    # Unity yaw +90 turns the forward axis (+z_unity, +y_world) to +x: clockwise seen from above
    R = adapter.world_rotation_from_euler({"x": 0, "y": 90, "z": 0})
    assert R @ np.array([0.0, 1.0, 0.0]) == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    assert R @ np.array([0.0, 0.0, 1.0]) == pytest.approx([0.0, 0.0, 1.0], abs=1e-12)


def test_oriented_boxes_agree_with_rotations_and_positions(metadata):
    with_box = [o for o in metadata["objects"] if o["objectOrientedBoundingBox"] is not None]
    assert len(with_box) == 36
    for o in with_box:
        s = adapter.object_state(o)
        R = quat_wxyz_to_matrix(s.rotation_wxyz)
        local = (s.box_corners - s.box_corners.mean(0)) @ R
        # in the object's own frame (converted rotation) its converted box is axis-aligned
        assert np.ptp(np.abs(local), axis=0).max() < 1e-3, o["name"]
        box = geometry.OrientedBox.from_corners(s.box_corners)
        assert np.linalg.det(box.axes) == pytest.approx(1.0)
        # the pivot lies in or at the box (pivots sit at the base of some objects)
        assert box.contains(s.position[None], tol=0.05)[0], o["name"]


def test_null_oriented_box_falls_back_to_the_axis_aligned_box(metadata):
    without = [o for o in metadata["objects"] if o["objectOrientedBoundingBox"] is None]
    assert len(without) == 31
    for o in without:
        s = adapter.object_state(o)
        expected = np.asarray(o["axisAlignedBoundingBox"]["cornerPoints"])[:, [0, 2, 1]]
        assert s.box_corners == pytest.approx(expected)
    # and to centre/size when the corner points are missing too
    o = copy.deepcopy(without[0])
    corners = np.asarray(o["axisAlignedBoundingBox"]["cornerPoints"])[:, [0, 2, 1]]
    o["axisAlignedBoundingBox"]["cornerPoints"] = None
    s = adapter.object_state(o)
    assert np.sort(s.box_corners, axis=0) == pytest.approx(np.sort(corners, axis=0), abs=1e-6)
    o["axisAlignedBoundingBox"] = None
    with pytest.raises(CorruptFileError):
        adapter.object_state(o)


def test_scored_objects_are_openables_and_boxed_objects(metadata):
    scored = adapter.object_states(metadata)
    n_open_without_box = sum(
        1 for o in metadata["objects"] if o["openable"] and o["objectOrientedBoundingBox"] is None
    )
    assert len(scored) == 36 + n_open_without_box
    assert {s.category for s in scored} >= {"Fridge", "Drawer", "Cabinet", "Mug", "Apple"}
    assert not {"Floor", "Window", "StoveKnob"} & {s.category for s in scored}


def test_camera_pose_sees_the_visible_objects(metadata):
    T = adapter.camera_pose(metadata)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    cam = metadata["cameraPosition"]
    assert T[:3, 3] == pytest.approx([cam["x"], cam["z"], cam["y"]])
    # agent yaw 90, horizon 0: optical axis along +x, image down is world -z
    assert T[:3, 2] == pytest.approx([1, 0, 0], abs=1e-12)
    assert T[:3, 1] == pytest.approx([0, 0, -1], abs=1e-12)
    K = adapter.intrinsics(metadata["screenWidth"], metadata["screenHeight"], metadata["fov"]).K
    W, H = metadata["screenWidth"], metadata["screenHeight"]
    T_cam_world = np.linalg.inv(T)
    visible = [o for o in metadata["objects"] if o["visible"]]
    assert len(visible) >= 10
    for o in visible:
        corners = adapter.object_state(o).box_corners
        pc = corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        assert (pc[:, 2] > 0).any(), o["name"]  # some of it in front of the camera
        uv = (pc @ K.T)[:, :2] / np.maximum(pc[:, 2:3], 1e-6)
        front = pc[:, 2] > 0
        lo, hi = uv[front].min(0), uv[front].max(0)
        # its projected box overlaps the image
        assert lo[0] < W and lo[1] < H and hi[0] > 0 and hi[1] > 0, o["name"]


def test_intrinsics_from_vertical_fov():
    K = adapter.intrinsics(224, 224, 90.0).K
    assert K[0, 0] == pytest.approx(112.0) and K[1, 1] == pytest.approx(112.0)
    assert K[:2, 2] == pytest.approx([112.0, 112.0])


# --- RoomR energy of perturbed real objects --------------------------------------------------


def _perturbed(s: ObjectState, *, delta=(0.0, 0.0, 0.0), yaw_deg: float = 0.0) -> ObjectState:
    """``s`` turned by ``yaw_deg`` about the vertical through its box centre, then moved."""
    c = s.box_corners.mean(0)
    h = math.radians(yaw_deg)
    Rz = np.array([[math.cos(h), -math.sin(h), 0], [math.sin(h), math.cos(h), 0], [0, 0, 1]])
    R = Rz @ quat_wxyz_to_matrix(s.rotation_wxyz)
    d = np.asarray(delta, float)
    return ObjectState(
        s.name,
        s.category,
        Rz @ (s.position - c) + c + d,
        adapter.matrix_to_quat_wxyz(R),
        (s.box_corners - c) @ Rz.T + c + d,
        s.pickupable,
        s.openable,
        s.openness,
        s.broken,
    )


def _upright_pickupables(metadata) -> list[ObjectState]:
    out = []
    for o in metadata["objects"]:
        if not o["pickupable"] or o["objectOrientedBoundingBox"] is None:
            continue
        s = adapter.object_state(o)
        axes = geometry.OrientedBox.from_corners(s.box_corners).axes
        if np.abs(axes[2]).max() > math.cos(math.radians(0.5)):  # one box axis is vertical
            out.append(s)
    return out


def test_energy_of_lifted_real_objects(metadata):
    objs = _upright_pickupables(metadata)
    assert len(objs) >= 15
    for s in objs:
        box = geometry.OrientedBox.from_corners(s.box_corners)
        k = int(np.argmax(np.abs(box.axes[2])))
        up = box.axes[:, k] * np.sign(box.axes[2, k])
        # lifted 1 m: boxes apart (height < 1 m); the nearest corners are a top corner of the
        # goal box and the same corner's bottom twin in the lifted box
        d = float(np.linalg.norm(np.array([0, 0, 1.0]) - 2 * box.half_extents[k] * up))
        e = object_energy(s, _perturbed(s, delta=(0, 0, 1.0)))
        assert e == pytest.approx(0.5 + 0.5 * d / 2.0, abs=1e-6), s.name
        # moved 5 mm: the same pose
        assert object_energy(s, _perturbed(s, delta=(0.005, 0, 0))) == 0.0


def test_energy_of_real_objects_turned_a_quarter(metadata):
    for s in _upright_pickupables(metadata):
        box = geometry.OrientedBox.from_corners(s.box_corners)
        vertical = int(np.argmax(np.abs(box.axes[2])))
        a, b = (box.half_extents[k] for k in range(3) if k != vertical)
        m = min(a, b)
        # turned 90 deg about its vertical axis: footprints (2a x 2b) overlap in a 2m x 2m square
        iou = m * m / (2 * a * b - m * m)
        expected = 0.5 * max(1 - iou / 0.5, 0.0)
        assert object_energy(s, _perturbed(s, yaw_deg=90.0)) == pytest.approx(expected, abs=1e-3), (
            s.name
        )


@pytest.mark.parametrize(("delta", "expected"), [(0.15, 0.0), (0.25, 1.0)])
def test_energy_of_a_real_openable(metadata, delta, expected):
    fridge = next(o for o in metadata["objects"] if o["objectType"] == "Fridge")
    goal = adapter.object_state(fridge)
    changed = dict(fridge, openness=fridge["openness"] + delta)
    assert object_energy(goal, adapter.object_state(changed)) == expected


def test_energy_of_a_broken_real_object(metadata):
    mug = next(o for o in metadata["objects"] if o["objectType"] == "Mug")
    assert (
        object_energy(adapter.object_state(mug), adapter.object_state(dict(mug, isBroken=True)))
        == 1.0
    )


def _official_angle(a: dict, b: dict) -> float:
    """The challenge's rotation measure, from its definition on Unity Euler angles."""
    from scipy.spatial.transform import Rotation

    ra = Rotation.from_euler("xyz", [a[k] for k in "xyz"], degrees=True)
    rb = Rotation.from_euler("xyz", [b[k] for k in "xyz"], degrees=True)
    return float(np.abs((ra * rb.inv()).as_rotvec()).sum() * 180 / (2 * math.pi))


def test_rotation_measure_matches_the_challenges_for_yaw_changes(metadata):
    rng = np.random.default_rng(5)
    upright = [
        o
        for o in metadata["objects"]
        if abs(math.sin(math.radians(o["rotation"]["x"]))) < 1e-3
        and abs(math.sin(math.radians(o["rotation"]["z"]))) < 1e-3
    ]
    assert len(upright) >= 30
    for o in upright:
        turned = dict(o["rotation"], y=o["rotation"]["y"] + float(rng.uniform(-170, 170)))
        ours = geometry.official_rotation_distance_deg(
            adapter.object_state(o).rotation_wxyz,
            adapter.object_state(dict(o, rotation=turned)).rotation_wxyz,
        )
        assert ours == pytest.approx(_official_angle(o["rotation"], turned), abs=0.05), o["name"]


def test_exact_and_sampled_iou_agree_on_real_boxes(metadata):
    rng = np.random.default_rng(11)
    diffs = []
    for s in _upright_pickupables(metadata):
        for _ in range(3):
            size = np.ptp(s.box_corners, axis=0)
            c = _perturbed(
                s, delta=rng.uniform(-0.5, 0.5, 3) * size, yaw_deg=float(rng.uniform(0, 90))
            )
            exact = geometry.iou_exact(s.box_corners, c.box_corners)
            sampled = geometry.iou_sampled(s.box_corners, c.box_corners)
            diffs.append(abs(exact - sampled))
    assert len(diffs) >= 45
    assert float(np.mean(diffs)) < 0.03 and float(np.max(diffs)) < 0.12
