"""Recordings: bit-exact round trips, SIGKILL recovery, and clear errors on bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from splatr_data.errors import (
    CorruptFileError,
    FormatVersionError,
    IncompleteRecordingError,
    NotFoundError,
    OverwriteError,
    SchemaMismatchError,
)
from splatr_data.ground_truth import GroundTruthReader
from splatr_data.recording import (
    CHANNELS,
    RecordingReader,
    RecordingWriter,
    recover_recording,
)
from splatr_data.types import (
    Action,
    ActionKind,
    CameraIntrinsics,
    ObjectState,
    Observation,
    StepResult,
)
from tests.conftest import pose, smooth_frame

K224 = CameraIntrinsics.from_vertical_fov(224, 224, 90.0)


def _obj(i: int) -> ObjectState:
    corners = np.array([[x, y, z] for x in (0, 0.1) for y in (0, 0.1) for z in (0, 0.2)]) + i * 0.01
    return ObjectState(
        name="Mug_1",
        category="Mug",
        position=corners.mean(0),
        rotation_wxyz=np.array([1.0, 0, 0, 0]),
        box_corners=corners,
        pickupable=True,
        openable=False,
    )


def write_recording(path: Path, n: int, *, seg: bool = False, K=K224, **kw) -> list:
    frames = []
    with RecordingWriter(path, K, "walkthrough", with_seg=seg, expected_frames=n + 1, **kw) as w:
        for i in range(n):
            rgb, depth = smooth_frame(i, K.height, K.width)
            act = (
                None
                if i == 0
                else Action(ActionKind.ROTATE_LEFT if i % 3 else ActionKind.PICKUP, x=0.5, y=0.25)
            )
            s = (
                (np.arange(K.height * K.width).reshape(K.height, K.width) % 7).astype(np.int32)
                if seg
                else None
            )
            w.append(
                Observation(rgb, depth, K, pose(i)),
                step=i,
                action=act,
                result=StepResult(i % 5 != 0, "blocked" if i % 5 == 0 else ""),
                objects=[_obj(i)],
                seg=s,
                seg_names={1: "Mug_1"} if seg else None,
            )
            frames.append((rgb, depth, pose(i), act))
    return frames


def test_round_trip_200_frames_bit_exact(tmp_path):
    frames = write_recording(tmp_path / "rec", 200)
    r = RecordingReader(tmp_path / "rec")
    assert len(r) == 200
    assert r.intrinsics == K224
    np.testing.assert_allclose(r.intrinsics.K[0, 0], 112.0)
    for i in (0, 1, 57, 199):
        f = r[i]
        rgb, depth, T, act = frames[i]
        assert f.index == i and f.step == i and f.t_ns == i * 100_000_000
        assert np.array_equal(f.rgb, rgb)  # bit exact
        assert np.abs(f.depth_m - depth).max() <= 0.0005 + 1e-6  # within 1 mm (rounded to mm)
        assert np.array_equal(f.T_world_cam, T)
        assert f.action == act
        assert f.action_success == (i % 5 != 0)
    assert [f.index for f in r] == list(range(200))
    assert np.array_equal(r.poses()[123], pose(123))


def test_reader_hides_ground_truth_and_gt_reader_returns_it(tmp_path):
    write_recording(tmp_path / "rec", 5, seg=True)
    r = RecordingReader(tmp_path / "rec")
    frame = r[2]
    assert not hasattr(frame, "objects") and frame.seg is None
    gt = GroundTruthReader(tmp_path / "rec")
    states = gt.object_states(2)
    assert states[0].name == "Mug_1"
    np.testing.assert_allclose(states[0].box_corners, _obj(2).box_corners, atol=1e-6)
    assert gt.segmentation(3).shape == (224, 224) and gt.segmentation_names() == {1: "Mug_1"}


def test_mcap_channels_use_foxglove_schema_names(tmp_path):
    from mcap.reader import make_reader

    write_recording(tmp_path / "rec", 4)
    with open(tmp_path / "rec" / "events.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
    assert topics["/camera/rgb/compressed"] == "foxglove.CompressedImage"
    assert topics["/camera/calibration"] == "foxglove.CameraCalibration"
    assert topics["/tf"] == "foxglove.FrameTransform"
    assert topics["/agent/action"] == "splatr.AgentAction"
    assert topics["/ground_truth/objects"] == "splatr.GroundTruthObjects"
    assert all(n == 4 for n in counts.values())
    # the JPEG preview decodes to the frame
    import io

    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from PIL import Image

    with open(tmp_path / "rec" / "events.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=[CHANNELS["image"].topic]):
            img = CompressedImage.FromString(message.data)
            assert img.format == "jpeg" and img.frame_id == "camera"
            arr = np.asarray(Image.open(io.BytesIO(img.data)))
            assert arr.shape == (224, 224, 3)
            break


def test_refuses_to_overwrite(tmp_path):
    write_recording(tmp_path / "rec", 2)
    before = (tmp_path / "rec" / "events.mcap").read_bytes()
    with pytest.raises(OverwriteError, match="already exists"):
        write_recording(tmp_path / "rec", 3)
    assert (tmp_path / "rec" / "events.mcap").read_bytes() == before
    write_recording(tmp_path / "rec", 3, overwrite=True)
    assert len(RecordingReader(tmp_path / "rec")) == 3


WRITER_SCRIPT = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from splatr_data.recording import RecordingWriter
    from splatr_data.types import CameraIntrinsics, Observation
    from tests.conftest import smooth_frame, pose
    K = CameraIntrinsics.from_vertical_fov(64, 48, 90.0)
    w = RecordingWriter(sys.argv[1], K, "unshuffle", flush_every=10, expected_frames=8)
    i = 0
    while True:
        rgb, depth = smooth_frame(i, 48, 64)
        w.append(Observation(rgb, depth, K, pose(i)), step=i)
        i += 1
        if i % 10 == 0:
            print(i, flush=True)
        if i == 35:
            time.sleep(3600)   # frames 30..34 stay unflushed until the kill
    """
)


def test_sigkill_mid_write_keeps_flushed_frames(tmp_path):
    path = tmp_path / "rec"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER_SCRIPT, str(path)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    seen = []
    deadline = time.time() + 60
    while time.time() < deadline:
        line = proc.stdout.readline()
        if line:
            seen.append(int(line))
        if seen and seen[-1] >= 30:
            break
    time.sleep(0.5)  # frames 30..34 are appended but not flushed
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert seen[-1] == 30
    with pytest.raises(IncompleteRecordingError, match="not closed"):
        RecordingReader(path)
    partial = RecordingReader(path, allow_incomplete=True)
    assert len(partial) == 30
    n = recover_recording(path)
    assert n == 30
    r = RecordingReader(path)
    assert len(r) == 30 and r.complete
    for i in (0, 29):
        rgb, depth = smooth_frame(i, 48, 64)
        assert np.array_equal(r[i].rgb, rgb)
        assert np.array_equal(r[i].T_world_cam, pose(i))
    from mcap.reader import make_reader

    with open(path / "events.mcap", "rb") as f:  # the rewritten MCAP is complete (has a summary)
        assert make_reader(f).get_summary().statistics.message_count > 0


def test_truncated_mcap_is_a_corrupt_file(tmp_path):
    write_recording(tmp_path / "rec", 20)
    mcap = tmp_path / "rec" / "events.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError, match="events.mcap"):
        RecordingReader(tmp_path / "rec").actions()


def test_foreign_and_missing_files(tmp_path):
    with pytest.raises(NotFoundError, match="recording folder not found"):
        RecordingReader(tmp_path / "nothing")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "recording.json").write_bytes(b"\x89PNG\r\n\x1a\n...")
    with pytest.raises(CorruptFileError, match="recording.json"):
        RecordingReader(tmp_path / "foreign")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "recording.json").write_text(json.dumps({"kind": "something.else"}))
    with pytest.raises(CorruptFileError, match="not a splatr recording"):
        RecordingReader(tmp_path / "other")


def test_newer_format_version_is_refused(tmp_path):
    write_recording(tmp_path / "rec", 2)
    meta_path = tmp_path / "rec" / "recording.json"
    meta = json.loads(meta_path.read_text())
    meta["format_version"] = "99.0"
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(FormatVersionError, match=r"99\.0.*upgrade splatr"):
        RecordingReader(tmp_path / "rec")


def test_schema_mismatch_is_refused(tmp_path):
    write_recording(tmp_path / "rec", 2)
    meta_path = tmp_path / "rec" / "recording.json"
    meta = json.loads(meta_path.read_text())
    meta["intrinsics"]["width"] = 320  # arrays are 224 wide
    meta_path.write_text(json.dumps(meta))
    with pytest.raises(SchemaMismatchError, match="array rgb"):
        RecordingReader(tmp_path / "rec")
    with pytest.raises(SchemaMismatchError, match="expected"):
        with RecordingWriter(tmp_path / "rec2", K224, "walkthrough") as w:
            w.append(
                Observation(
                    np.zeros((10, 10, 3), np.uint8), np.zeros((10, 10), np.float32), K224, np.eye(4)
                ),
                step=0,
            )
