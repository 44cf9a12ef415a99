"""Perception stages end to end on recorded episodes of the analytic box room (oracle goal
views), both profiles; and proof that no perception stage can read ground truth."""

from __future__ import annotations

import ast
import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from splatr_data.dataset import Dataset
from splatr_data.errors import ModelWeightsError
from splatr_data.tables import read_table
from splatr_data.types import EpisodeSpec
from splatr_pipeline.perception import stages, synthetic, testing
from splatr_pipeline.perception.config import (
    DetectConfig,
    FeaturesConfig,
    NodesConfig,
    RefineConfig,
)
from splatr_pipeline.perception.tables import MATCHES, nodes_spec

PKG = Path(stages.__file__).parent
SIZE, FRAMES = 160, 24
BIAS = 0.05


def _episode(root: Path, eid: str, *, with_gt: bool):
    ds = Dataset.open_or_create(root / "ds")
    ep = ds.episode(eid)
    ep.write_spec(EpisodeSpec(eid, "synthetic", "box", "dev", 0, 0, width=SIZE, height=SIZE))
    changed = synthetic.write_synthetic_episode(
        ep, root / f"render_{eid}", seed=0, n_frames=FRAMES, size=SIZE, with_ground_truth=with_gt
    )
    return ep, root / f"render_{eid}", changed


def _goal_cloud(root: Path) -> dict[str, Path]:
    """The detect stage's 3D test needs the goal cloud (a fused walkthrough of the goal room)."""
    return {
        "pointcloud": synthetic.write_goal_cloud(root / "pc", seed=0, n_frames=FRAMES, size=SIZE)
    }


@pytest.fixture(scope="module")
def geometric_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("geo")
    ep, render, changed = _episode(root, "box__dev__0", with_gt=True)
    dirs = stages.run_chain(ep, render, root / "work", upstream=_goal_cloud(root))
    dirs["pointcloud"] = root / "pc"
    return ep, dirs, changed


def _centre(name: str, boxes) -> np.ndarray:
    b = next(b for b in boxes if b.name == name)
    return (np.asarray(b.lo) + np.asarray(b.hi)) / 2


def test_geometric_profile_finds_and_matches_the_moved_objects(geometric_run):
    _, dirs, changed = geometric_run
    goal = synthetic.room(0)
    cur, _ = synthetic.shuffled(goal, 1)
    matches = read_table(dirs["match"] / "matches.parquet", MATCHES).to_pylist()
    moved = [n for n in changed if n.startswith("obj")]
    assert len(moved) == 2
    found = set()
    for m in matches:
        if m["kind"] != "move":
            continue
        for name in moved:
            near_now = np.linalg.norm(np.subtract(m["current_centroid"], _centre(name, cur))) < 0.15
            near_goal = np.linalg.norm(np.subtract(m["goal_centroid"], _centre(name, goal))) < 0.15
            if near_now and near_goal:
                found.add(name)
    assert found == set(moved), matches
    for m in matches:
        assert 0 <= m["current_pixel"][0] <= 1 and 0 <= m["goal_pixel"][1] <= 1
        assert m["kind"] == "probe" or m["similarity"] > 0.45
    # the opened cabinet door is a current-side node in place
    nodes = read_table(dirs["refine"] / "nodes.parquet", nodes_spec(128)).to_pylist()
    door = _centre("cabinet_door", cur)
    assert any(
        n["kept"]
        and n["side"] == "current"
        and np.linalg.norm(np.subtract(n["centroid"], door)) < 0.3
        for n in nodes
    )
    assert (
        pq.read_schema(dirs["match"] / "matches.parquet").metadata[b"splatr.profile"]
        == b"geometric"
    )


def test_no_perception_stage_reads_ground_truth(geometric_run, tmp_path):
    """The same episode recorded without any ground truth (no seg array, no GT channel, no
    ground_truth folder) gives byte-identical perception tables."""
    ep_gt, dirs_gt, _ = geometric_run
    assert (ep_gt.recording_dir("unshuffle") / "arrays.zarr" / "seg").exists()
    ep, render, _ = _episode(tmp_path, "box__dev__0", with_gt=False)
    assert not (ep.recording_dir("unshuffle") / "arrays.zarr" / "seg").exists()
    assert not (ep.dir / "ground_truth").exists()
    dirs = stages.run_chain(ep, render, tmp_path / "work", upstream=_goal_cloud(tmp_path))
    for stage, table in [("detect", "regions"), ("refine", "nodes"), ("match", "matches")]:
        a = pq.read_table(dirs_gt[stage] / f"{table}.parquet")
        b = pq.read_table(dirs[stage] / f"{table}.parquet")
        assert a.num_rows > 0 and a.equals(b), stage


def test_perception_package_never_imports_ground_truth():
    for py in PKG.glob("*.py"):
        tree = ast.parse(py.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
            assert not any("ground_truth" in n for n in names), f"{py.name} imports {names}"
    code = (
        "import sys, splatr_pipeline.perception.stages, splatr_pipeline.perception.models,"
        " splatr_pipeline.perception.profiles;"
        "print('splatr_data.ground_truth' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_foundation_profile_runs_end_to_end_on_random_weights(geometric_run, tmp_path):
    ep, dirs_geo, _ = geometric_run
    dino = testing.save_random_dinov2(tmp_path / "dino", "tiny")
    clip = testing.save_random_clip(tmp_path / "clip", "tiny")
    sam = testing.save_random_sam(tmp_path / "sam", "vit_b", "tiny")
    cfgs = {
        "features": FeaturesConfig(
            profile="foundation", dino_path=str(dino), allow_random_weights=True, short_side=224
        ),
        "detect": DetectConfig(clip_path=str(clip), allow_random_weights=True),
        "nodes": NodesConfig(),
        "refine": RefineConfig(sam_variant="vit_b", sam_path=str(sam), allow_random_weights=True),
    }
    dirs = stages.run_chain(ep, dirs_geo["render"], tmp_path / "work", cfgs)
    meta = (dirs["features"] / "perception.json").read_text()
    assert '"profile": "foundation"' in meta and '"random_weights": true' in meta
    with np.load(dirs["features"] / "similarity.npz") as z:
        assert z["similarity"].shape == (FRAMES, 16, 16)  # 160 px → 224 short side → 16²
    read_table(dirs["match"] / "matches.parquet", MATCHES)  # schema holds
    bad = {
        **cfgs,
        "features": dataclasses.replace(cfgs["features"], allow_random_weights=False),
    }
    with pytest.raises(ModelWeightsError, match="random test weights"):
        stages.run_chain(ep, dirs_geo["render"], tmp_path / "work2", bad)


def test_the_opened_door_is_listed_as_an_openness_candidate(geometric_run):
    """A node no move explains (the cabinet door opened: a change on one side only) is listed
    for the executor as an "open" pair or a "probe" with both states' surfaces as evidence."""
    _, dirs, _ = geometric_run
    cur, _ = synthetic.shuffled(synthetic.room(0), 1)
    door = _centre("cabinet_door", cur)
    matches = read_table(dirs["match"] / "matches.parquet", MATCHES).to_pylist()
    near = [
        m
        for m in matches
        if m["kind"] in ("open", "probe")
        and np.linalg.norm(np.subtract(m["current_centroid"], door)) < 0.3
    ]
    assert near, [(m["kind"], m["current_centroid"]) for m in matches]
    m = near[0]
    assert len(m["current_points"]) > 10 and len(m["goal_points"]) > 10
    # the evidence is what changed: no goal point lies on the current surface
    g = np.asarray(m["goal_points"])
    c = np.asarray(m["current_points"])
    d = np.linalg.norm(g[:, None] - c[None], axis=-1).min(1)
    assert (d >= 0.025 - 1e-6).all()
    probes = [x for x in matches if x["kind"] == "probe"]
    ids = [x["match_id"] for x in matches]
    assert ids == list(range(len(matches)))
    moves = {x["match_id"] for x in matches if x["kind"] == "move"}
    assert all(p["pair_match_id"] == -1 or p["pair_match_id"] in moves for p in probes)


def test_change_score_and_exclusive_surfaces():
    rng = np.random.default_rng(0)
    table = rng.uniform(0, 1, (400, 3)) * np.array([1, 1, 0])  # a plane, seen in both states
    obj = rng.uniform(0, 0.1, (100, 3)) + np.array([0.5, 0.5, 0.05])  # only in the goal
    goal, now = np.concatenate([table, obj]), table + 0.001
    assert stages.change_score(table, table + 0.001, 0.025, 30) == pytest.approx(0.0)
    assert stages.change_score(goal, now, 0.025, 30) == pytest.approx(0.2, abs=0.02)
    assert stages.change_score(goal, now[:10], 0.025, 30) is None  # too few points to tell
    g_only, c_only = stages.exclusive_surfaces(goal, now, 0.025)
    assert len(c_only) == 0 and 90 <= len(g_only) <= 100
    assert np.all(g_only[:, 2] > 0.04)


def test_cloud_change_test_survives_a_biased_render(geometric_run, tmp_path):
    """An untrained splat renders surfaces ~2 cm (up to ~5 cm) in front of the sensor's. With
    the goal views biased 5 cm nearer, the render-residual test alone keeps false goal nodes;
    the 3D test against the goal cloud (a walkthrough of the goal room fused into voxels) still
    finds the moved objects on both sides and keeps no false goal node."""
    from splatr_pipeline.perception.goal_views import open_goal_views, write_oracle_goal_views

    ep, dirs_geo, changed = geometric_run
    gv = open_goal_views(dirs_geo["render"])
    idx = list(gv.frames)
    rgb = np.stack([np.asarray(gv.rgb(i)) for i in idx])
    depth = np.stack([np.asarray(gv.depth_m(i)) for i in idx])
    biased = tmp_path / "biased"
    write_oracle_goal_views(biased, rgb, np.where(depth > 0, depth - BIAS, 0.0))
    cloud = dirs_geo["pointcloud"]
    goal_boxes = synthetic.room(0)
    cur_boxes, _ = synthetic.shuffled(goal_boxes, 1)
    moved = [n for n in changed if n.startswith("obj")]

    def kept_nodes(detect_cfg):
        d = stages.run_chain(
            ep,
            biased,
            tmp_path / detect_cfg.geo_cloud,
            {"detect": detect_cfg},
            upstream={"pointcloud": cloud},
        )
        rows = read_table(d["refine"] / "nodes.parquet", nodes_spec(128)).to_pylist()
        return [r for r in rows if r["kept"]]

    def explained(node):
        boxes = cur_boxes if node["side"] == "current" else goal_boxes
        return any(
            np.linalg.norm(np.subtract(node["centroid"], _centre(b.name, boxes))) < 0.3
            for b in boxes
            if b.name in changed
        )

    on = kept_nodes(DetectConfig())  # the default: the 3D test on both sides
    for side, boxes in (("current", cur_boxes), ("goal", goal_boxes)):
        for name in moved:
            c = _centre(name, boxes)
            assert any(
                n["side"] == side and np.linalg.norm(np.subtract(n["centroid"], c)) < 0.15
                for n in on
            ), (side, name)
    assert all(explained(n) for n in on if n["side"] == "goal")
    off = kept_nodes(DetectConfig(geo_cloud="off"))
    false_goal = [n for n in off if n["side"] == "goal" and not explained(n)]
    assert len(false_goal) >= 3  # the render test alone: false goal nodes on the tables


def test_the_3d_test_without_a_goal_cloud_fails_naming_the_input(geometric_run, tmp_path):
    from splatr_data.errors import NotFoundError

    ep, dirs_geo, _ = geometric_run
    with pytest.raises(NotFoundError, match="pointcloud"):
        stages.run_chain(ep, dirs_geo["render"], tmp_path / "w")
    # with the test off the render residual alone runs as before
    stages.run_chain(
        ep, dirs_geo["render"], tmp_path / "w", {"detect": DetectConfig(geo_cloud="off")}
    )
