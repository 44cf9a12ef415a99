"""Datasets: manifest with provenance, verify catching one flipped byte, CLI errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from splatr_data.dataset import Dataset
from splatr_data.errors import NotFoundError, OverwriteError
from splatr_data.types import EpisodeSpec
from splatr_data.verify import dataset_info, verify_dataset
from tests.splatr_data.test_recording import write_recording


def make_dataset(root, n_frames=6):
    ds = Dataset.create(root)
    ep = ds.episode("room__dev__1")
    ep.write_spec(EpisodeSpec("room__dev__1", "mujoco", "room", "dev", 1, seed=7))
    for stage in ("walkthrough", "unshuffle"):
        write_recording(ep.recording_dir(stage), n_frames)
        ep.register_recording(stage)
    ds.add_provenance("test", {"a": 1})
    return ds


def splatr(*args):
    return subprocess.run(
        [sys.executable, "-m", "splatr_pipeline", *args], capture_output=True, text=True
    )


def test_manifest_and_info(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    m = ds.manifest()
    assert set(m["episodes"]["room__dev__1"]["artifacts"]) == {
        "episodes/room__dev__1/spec.json",
        "episodes/room__dev__1/unshuffle",
        "episodes/room__dev__1/walkthrough",
    }
    art = m["artifacts"]["episodes/room__dev__1/walkthrough"]
    assert art["kind"] == "recording" and art["size"] > 0 and len(art["content_hash"]) == 64
    prov = m["provenance"][0]
    assert prov["command"] == "test" and prov["splatr_version"] and prov["host"] and prov["time"]
    info = dataset_info(ds)
    assert info["episodes"][0]["recordings"]["walkthrough"]["frames"] == 6
    assert json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())["layout"]["recording"]


def test_create_refuses_existing_data(tmp_path):
    make_dataset(tmp_path / "ds")
    with pytest.raises(OverwriteError):
        Dataset.create(tmp_path / "ds")
    (tmp_path / "stuff").mkdir()
    (tmp_path / "stuff" / "thesis.tex").write_text("precious")
    with pytest.raises(OverwriteError, match="not a splatr dataset"):
        Dataset.create(tmp_path / "stuff")
    assert (tmp_path / "stuff" / "thesis.tex").read_text() == "precious"
    with pytest.raises(NotFoundError):
        Dataset.open(tmp_path / "missing")


def test_verify_catches_one_flipped_byte(tmp_path):
    ds = make_dataset(tmp_path / "ds")
    assert verify_dataset(ds).ok
    ok = splatr("dataset", "verify", str(tmp_path / "ds"))
    assert ok.returncode == 0 and "ok:" in ok.stdout
    chunk = sorted((tmp_path / "ds/episodes/room__dev__1/unshuffle/arrays.zarr/rgb/c").rglob("*"))[
        -1
    ]
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x01
    chunk.write_bytes(bytes(data))
    report = verify_dataset(Dataset.open(tmp_path / "ds"))
    assert not report.ok and any(str(chunk) in p and "sha256" in p for p in report.problems)
    bad = splatr("dataset", "verify", str(tmp_path / "ds"))
    assert bad.returncode == 2
    assert "FAIL" in bad.stderr and "sha256" in bad.stderr
    assert bad.stderr.strip().splitlines()[-1].startswith("error: ")
    assert "Traceback" not in bad.stderr


def test_cli_info_and_one_line_errors(tmp_path):
    make_dataset(tmp_path / "ds")
    out = splatr("dataset", "info", str(tmp_path / "ds"), "--json")
    assert out.returncode == 0
    assert json.loads(out.stdout)["episodes"][0]["episode_id"] == "room__dev__1"
    missing = splatr("dataset", "info", str(tmp_path / "nope"))
    assert missing.returncode == 2
    assert missing.stderr.strip() == f"error: {tmp_path / 'nope'}: dataset folder not found"
    version = splatr("--version")
    assert version.returncode == 0 and "splatr, version" in version.stdout


def test_push_pull_round_trip(tmp_path):
    make_dataset(tmp_path / "ds")
    out = splatr("dataset", "push", str(tmp_path / "ds"), f"file://{tmp_path / 'remote'}")
    assert out.returncode == 0, out.stderr
    again = splatr("dataset", "push", str(tmp_path / "ds"), f"file://{tmp_path / 'remote'}")
    assert again.returncode == 2 and "exists" in again.stderr
    pulled = splatr("dataset", "pull", f"file://{tmp_path / 'remote'}", str(tmp_path / "copy"))
    assert pulled.returncode == 0, pulled.stderr
    assert verify_dataset(Dataset.open(tmp_path / "copy")).ok
