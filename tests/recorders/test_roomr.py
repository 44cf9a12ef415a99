"""RoomR 2023 loader on the real files: counts, ids, selectors, specs, recipes, unsafe pickles."""

from __future__ import annotations

import gzip
import json
import os
import pickle
from pathlib import Path

import pytest

from recorders.ai2thor_world import episode_spec, episode_specs, load_recipe, roomr
from splatr_data.errors import CorruptFileError, NotFoundError, UnknownEpisodeError
from splatr_data.types import EpisodeSpec, StepBudget

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
ROOMR_DIR = SHARED / "data" / "roomr" / "2023"
FIXTURES = SHARED / "fixtures" / "ai2thor"
RECIPES = Path(__file__).resolve().parents[2] / "datasets" / "roomr"

pytestmark = pytest.mark.skipif(not ROOMR_DIR.is_dir(), reason="RoomR data not in ../shared")


@pytest.mark.parametrize("split", roomr.SPLITS)
def test_every_episode_of_every_split_loads(split):
    eps = roomr.load_roomr_file(ROOMR_DIR / f"{split}.pkl.gz")
    assert len(eps) == roomr.SPLIT_SIZES[split]
    ids = [e.episode_id for e in eps]
    assert len(set(ids)) == len(ids)
    for e in eps:
        assert {p.name for p in e.target_poses} == {p.name for p in e.starting_poses}
        assert len(e.openable_data) == e.open_diff_count
        assert 1 <= e.object_rearrangement_count <= 5
        assert all(0.0 <= o.start_openness <= 1.0 for o in e.openable_data)
        if split != "combined":
            assert e.stage == split
    assert roomr.parse_episode_id(ids[0])[1] in ("train", "val", "test")


def test_combined_episodes_equal_their_originals():
    by_id = {
        e.episode_id: e
        for s in ("train", "val", "test")
        for e in roomr.load_roomr_file(ROOMR_DIR / f"{s}.pkl.gz")
    }
    combined = roomr.load_roomr_file(ROOMR_DIR / "combined.pkl.gz")
    stages = {e.stage for e in combined}
    assert stages == {"train", "val", "test"}
    assert all(by_id[e.episode_id] == e for e in combined)


def test_episode_ids_and_order():
    eps = roomr.load_split("val", ROOMR_DIR)
    assert eps[0].episode_id == "FloorPlan21__val__0"
    assert eps[49].episode_id == "FloorPlan21__val__49"
    assert eps[50].scene == "FloorPlan22"  # scenes by floor-plan number, not as strings
    assert eps[-1].episode_id == "FloorPlan425__val__49"


def test_selectors():
    d = ROOMR_DIR
    assert [e.episode_id for e in roomr.select("roomr:val:0", d)] == ["FloorPlan21__val__0"]
    ten = roomr.select("roomr:val:0-9", d)
    assert [e.index for e in ten] == list(range(10))
    assert len(roomr.select("roomr:val", d)) == 1000
    assert len(roomr.select("roomr:test:FloorPlan227", d)) == 50
    one = roomr.select("FloorPlan321__val__7", d)
    assert one[0].scene == "FloorPlan321" and one[0].index == 7
    assert len(roomr.select("roomr:val:0-9,roomr:val:3,roomr:val:10", d)) == 11

    s1 = roomr.select("roomr:val:sample26", d)
    assert len({e.episode_id for e in s1}) == 26
    assert [e.episode_id for e in s1] == [
        e.episode_id for e in roomr.select("roomr:val:sample26", d)
    ]
    assert len({e.scene for e in s1}) > 10  # spread over the split's scenes
    other = roomr.select("roomr:val:sample26s1", d)
    assert [e.episode_id for e in other] != [e.episode_id for e in s1]


@pytest.mark.parametrize(
    "bad",
    [
        "roomr:dev:0",
        "roomr:val:1000",
        "roomr:val:9-3",
        "roomr:val:sample2000",
        "roomr:val:Kitchen",
        "FloorPlan21__val__50",
    ],
)
def test_bad_selectors_raise(bad):
    with pytest.raises(UnknownEpisodeError):
        roomr.select(bad, ROOMR_DIR)


def test_missing_data_dir_names_what_to_do(tmp_path):
    with pytest.raises(NotFoundError) as info:
        roomr.select("roomr:val:0", tmp_path)
    assert "SPLATR_ROOMR_DIR" in str(info.value) and "fetch_roomr" in str(info.value)


def test_episode_specs_store_what_reset_needs():
    budget = StepBudget.named("splatr")
    (spec,) = episode_specs("roomr:val:0", budget, data_dir=ROOMR_DIR)
    assert spec.world == "ai2thor" and spec.episode_id == "FloorPlan21__val__0"
    assert (spec.room, spec.split, spec.index) == ("FloorPlan21", "val", 0)
    assert spec.budget == budget and (spec.width, spec.height, spec.vfov_deg) == (224, 224, 90.0)
    d = json.loads(json.dumps(spec.to_dict()))
    again = EpisodeSpec.from_dict(d)
    assert again == spec
    ep = roomr.select("roomr:val:0", ROOMR_DIR)[0]
    assert roomr.episode_from_spec(again) == ep
    # without world_params the episode is looked up by id
    bare = EpisodeSpec(spec.episode_id, "ai2thor", spec.room, spec.split, spec.index, spec.seed)
    assert roomr.episode_from_spec(bare, ROOMR_DIR) == ep
    assert episode_spec("FloorPlan21__val__0", data_dir=ROOMR_DIR) == EpisodeSpec.from_dict(
        {**spec.to_dict(), "budget": {"walkthrough": 250, "unshuffle": 500}}
    )
    with pytest.raises(UnknownEpisodeError):
        episode_spec("roomr:val:0-3", data_dir=ROOMR_DIR)


def test_default_lookup_finds_the_shared_data(monkeypatch):
    monkeypatch.setenv(roomr.ENV_DATA_DIR, str(ROOMR_DIR))
    assert episode_specs("roomr:val:0")[0].episode_id == "FloorPlan21__val__0"


def test_recipes_expand():
    expected = {
        "val-sample26": 26,
        "test-sample26": 26,
        "val-first10": 10,
        "val": 1000,
        "test": 1000,
        "train": 4000,
        "combined": 2800,
    }
    found = {p.stem for p in RECIPES.glob("*.json")}
    assert set(expected) <= found
    for name, n in expected.items():
        recipe = load_recipe(RECIPES / f"{name}.json")
        specs = episode_specs(name, data_dir=ROOMR_DIR)
        assert len(specs) == n, name
        if recipe.get("budget"):
            assert specs[0].budget == StepBudget.named(recipe["budget"])
    assert episode_specs(str(RECIPES / "val-sample26.json"), data_dir=ROOMR_DIR) == episode_specs(
        "roomr:val:sample26", StepBudget.named("official"), data_dir=ROOMR_DIR
    )


# --- unsafe and corrupt pickles ----------------------------------------------------------------


class _RunsShell:
    def __init__(self, cmd: str):
        self.cmd = cmd

    def __reduce__(self):
        return (os.system, (self.cmd,))


def _write_gz(path: Path, payload: bytes) -> Path:
    path.write_bytes(gzip.compress(payload))
    return path


def test_malicious_pickle_is_refused_not_run(tmp_path):
    marker = tmp_path / "pwned"
    evil = {"FloorPlan1": [_RunsShell(f"touch {marker}")]}
    f = _write_gz(tmp_path / "val.pkl.gz", pickle.dumps(evil))
    with pytest.raises(roomr.UnsafePickleError) as info:
        roomr.load_roomr_file(f)
    assert "posix.system" in str(info.value) or "os.system" in str(info.value)
    assert isinstance(info.value, CorruptFileError)
    assert not marker.exists()
    # pickle protocol 0 (GLOBAL opcode) and classes are refused too
    with pytest.raises(roomr.UnsafePickleError):
        roomr.load_plain_pickle(pickle.dumps(_RunsShell(f"touch {marker}"), protocol=0))
    with pytest.raises(roomr.UnsafePickleError):
        roomr.load_plain_pickle(pickle.dumps({"x": Path("/tmp")}))
    assert not marker.exists()


def test_corrupt_files_are_typed_errors(tmp_path):
    not_gz = tmp_path / "a.pkl.gz"
    not_gz.write_bytes(b"hello")
    with pytest.raises(CorruptFileError):
        roomr.load_roomr_file(not_gz)
    truncated = _write_gz(tmp_path / "b.pkl.gz", pickle.dumps({"FloorPlan1": [{}]})[:-3])
    with pytest.raises(CorruptFileError):
        roomr.load_roomr_file(truncated)
    wrong_shape = _write_gz(
        tmp_path / "c.pkl.gz", pickle.dumps({"FloorPlan1": [{"agent_position": 1}]})
    )
    with pytest.raises(CorruptFileError):
        roomr.load_roomr_file(wrong_shape)
    with pytest.raises(NotFoundError):
        roomr.load_roomr_file(tmp_path / "missing.pkl.gz")


def test_fixed_pose_fixture_parses_as_a_pose_list():
    items = json.loads((FIXTURES / "floorplan28-fixed-obj-poses.json").read_text())
    poses = roomr.pose_list_from_json(items)
    assert len(poses) == 62
    assert len({p.name for p in poses}) == 62
    counter = next(p for p in poses if p.name == "CounterTop_3c50ee19")
    assert counter.position == pytest.approx(
        (-1.937000036239624, 0.9778000116348267, -3.6736197471618652)
    )
    thor = counter.to_thor()
    assert thor["objectName"] == "CounterTop_3c50ee19" and set(thor["position"]) == {"x", "y", "z"}
