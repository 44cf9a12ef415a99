"""Episode-stage recordings: an MCAP event log beside Zarr v3 dense arrays.

Layout of one recording folder (e.g. ``episodes/<id>/walkthrough/``)::

    recording.json     format version, stage, camera, frame count, completeness (written atomically)
    events.mcap        Foxglove-readable event log (see CHANNELS), zstd chunks, log time = sim clock
    arrays.zarr/       rgb uint8 [T,H,W,3]; depth_mm uint16 [T,H,W] (0 = invalid); one chunk per frame;
                       T_world_cam float64 [T,4,4]; step int64 [T]; t_ns int64 [T];
                       seg int32 [T,H,W] (optional, ground truth, scoring only)

The writer streams: frames are buffered at most ``flush_every`` at a time, then written to Zarr,
the MCAP chunk is closed and ``recording.json`` records how many frames are durable. A writer
killed with SIGKILL leaves every frame up to its last flush; :func:`recover_recording` trims the
arrays to that count and rewrites a complete MCAP from the readable prefix of the old one.

Ground truth (object states, segmentation) is written here but only
:mod:`splatr_data.ground_truth` reads it back; :class:`RecordingReader` never exposes it.
"""

from __future__ import annotations

import io
import json
import logging
import os
import shutil
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from splatr_data import FORMAT_VERSION
from splatr_data.errors import (
    CorruptFileError,
    IncompleteRecordingError,
    NotFoundError,
    OverwriteError,
    SchemaMismatchError,
)
from splatr_data.io import atomic_write_json, check_version, read_json
from splatr_data.rotations import matrix_to_quat_wxyz
from splatr_data.types import (
    Action,
    CameraIntrinsics,
    Frame,
    ObjectState,
    Observation,
    StepResult,
)

log = logging.getLogger(__name__)

RECORDING_KIND = "splatr.recording"
META_FILE = "recording.json"
MCAP_FILE = "events.mcap"
ZARR_DIR = "arrays.zarr"

#: Simulation clock: one agent step is 100 ms of log time (worlds are stepped, not real-time).
STEP_NS = 100_000_000

CAMERA_FRAME = "camera"
WORLD_FRAME = "world"


@dataclass(frozen=True)
class Channel:
    topic: str
    schema_name: str
    encoding: str  # "protobuf" or "json"


#: MCAP channels: Foxglove well-known schemas where one fits, our own JSON schemas otherwise.
CHANNELS = {
    "image": Channel("/camera/rgb/compressed", "foxglove.CompressedImage", "protobuf"),
    "calibration": Channel("/camera/calibration", "foxglove.CameraCalibration", "protobuf"),
    "pose": Channel("/tf", "foxglove.FrameTransform", "protobuf"),
    "action": Channel("/agent/action", "splatr.AgentAction", "json"),
    "ground_truth": Channel("/ground_truth/objects", "splatr.GroundTruthObjects", "json"),
}

ACTION_SCHEMA = {
    "title": "splatr.AgentAction",
    "description": "The action that led to a frame (null kind for the first frame) and its outcome.",
    "type": "object",
    "properties": {
        "frame": {"type": "integer"},
        "step": {"type": "integer"},
        "kind": {"type": ["string", "null"]},
        "x": {"type": ["number", "null"]},
        "y": {"type": ["number", "null"]},
        "openness": {"type": ["number", "null"]},
        "point_world": {"type": ["array", "null"], "items": {"type": "number"}},
        "success": {"type": "boolean"},
        "message": {"type": "string"},
    },
    "required": ["frame", "step", "kind", "success"],
}

GROUND_TRUTH_SCHEMA = {
    "title": "splatr.GroundTruthObjects",
    "description": "Ground-truth object states at a frame (world frame, metres). Metrics only.",
    "type": "object",
    "properties": {
        "frame": {"type": "integer"},
        "step": {"type": "integer"},
        "held_object": {"type": ["string", "null"]},
        "objects": {"type": "array", "items": {"type": "object"}},
    },
    "required": ["frame", "objects"],
}

# OpenCV camera axes (x right, y down, z forward) -> Foxglove's optical frame uses the same axes.


def _jpeg(rgb: np.ndarray, quality: int) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def _zarr_codecs(kind: str) -> dict[str, Any]:
    """Lossless codecs per array kind.

    Images: channels-first transpose + delta along rows + zstd: rendered images are smooth, so
    neighbouring-pixel differences are mostly near zero (a PNG-like predictor, still bit-exact).
    """
    import warnings

    import numcodecs.zarr3 as nz3
    from zarr.codecs import BloscCodec, TransposeCodec

    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore"
        )  # numcodecs.zarr3 codecs warn that they are not in the v3 spec
        if kind == "rgb":
            return {
                "filters": [TransposeCodec(order=(0, 3, 1, 2)), nz3.Delta(dtype="uint8")],
                "compressors": [BloscCodec(cname="zstd", clevel=3, shuffle="noshuffle")],
            }
        if kind in ("depth", "seg"):
            dtype = "uint16" if kind == "depth" else "int32"
            return {
                "filters": [nz3.Delta(dtype=dtype)],
                "compressors": [BloscCodec(cname="zstd", clevel=3, shuffle="shuffle")],
            }
    return {"compressors": [BloscCodec(cname="zstd", clevel=3, shuffle="shuffle")]}


class _ChunkWriter:
    """Writes a Zarr v3 array's chunks straight to its store folder, frames in order.

    It applies exactly the codec chain ``_zarr_codecs`` declares (transpose, delta, Blosc), so
    zarr reads the chunks back as usual; it only skips zarr's per-call async machinery, which
    cost ~2 ms a chunk here against ~0.5 ms for the encoding itself (bench/bench_io.py). Rows are
    buffered per chunk (chunks of several frames are rewritten whole at each flush).
    """

    def __init__(self, array_dir: Path, kind: str):
        from numcodecs import Blosc, Delta

        self.dir = array_dir
        meta = json.loads((array_dir / "zarr.json").read_text())
        enc = meta["chunk_key_encoding"]
        if (
            enc.get("name") != "default"
            or enc.get("configuration", {}).get("separator", "/") != "/"
        ):
            raise RuntimeError(f"unexpected chunk key encoding {enc} in {array_dir}")
        self.chunk_shape = tuple(meta["chunk_grid"]["configuration"]["chunk_shape"])
        self.dtype = np.dtype(meta["data_type"]).newbyteorder("<")
        self.fill = meta.get("fill_value", 0) or 0
        self.transpose = (0, 3, 1, 2) if kind == "rgb" else None
        self.delta = Delta(dtype=self.dtype.str) if kind in ("rgb", "depth", "seg") else None
        shuffle = Blosc.NOSHUFFLE if kind == "rgb" else Blosc.SHUFFLE
        self.blosc = Blosc(cname="zstd", clevel=3, shuffle=shuffle)
        self.suffix = "/".join("0" * (len(self.chunk_shape) - 1))
        self._buffers: dict[int, np.ndarray] = {}
        self._dirty: set[int] = set()
        self._made: set[Path] = set()

    def put(self, index: int, row: np.ndarray) -> None:
        c, k = divmod(index, self.chunk_shape[0])
        buf = self._buffers.get(c)
        if buf is None:
            buf = self._buffers[c] = np.full(self.chunk_shape, self.fill, dtype=self.dtype)
        buf[k] = row
        self._dirty.add(c)

    def flush(self) -> None:
        for c in sorted(self._dirty):
            x = self._buffers[c]
            if self.transpose is not None:
                x = x.transpose(self.transpose)
            x = np.ascontiguousarray(x)
            data = self.blosc.encode(self.delta.encode(x) if self.delta is not None else x)
            path = self.dir / "c" / str(c) / self.suffix if self.suffix else self.dir / "c" / str(c)
            if path.parent not in self._made:
                path.parent.mkdir(parents=True, exist_ok=True)
                self._made.add(path.parent)
            if self.chunk_shape[0] == 1:
                # written once, before recording.json counts its frame durable
                path.write_bytes(data)
            else:
                tmp = path.with_name(f".{path.name}.tmp")
                tmp.write_bytes(data)
                os.replace(tmp, path)  # a rewritten multi-frame chunk is never half-written
        self._dirty.clear()
        last = max(self._buffers, default=-1)
        for c in list(self._buffers):  # keep only the chunk that later frames still fill
            if self.chunk_shape[0] == 1 or c < last:
                del self._buffers[c]


@dataclass
class _Pending:
    rgb: list[np.ndarray] = field(default_factory=list)
    depth_mm: list[np.ndarray] = field(default_factory=list)
    seg: list[np.ndarray] = field(default_factory=list)
    pose: list[np.ndarray] = field(default_factory=list)
    step: list[int] = field(default_factory=list)
    t_ns: list[int] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.rgb)


def depth_m_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres (float) -> uint16 millimetres, rounding; invalid/negative/inf -> 0, clipped at 65.535 m."""
    d = np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(np.rint(d * 1000.0), 0, 65535).astype(np.uint16)


class RecordingWriter:
    """Streams frames of one stage into a recording folder. Use as a context manager.

    ``expected_frames`` pre-sizes the arrays (the step budget + 1 is a good value); they grow by
    doubling if exceeded and are trimmed to the frame count on close.
    """

    def __init__(
        self,
        path: str | Path,
        intrinsics: CameraIntrinsics,
        stage: str,
        *,
        with_seg: bool = False,
        flush_every: int = 16,
        overwrite: bool = False,
        expected_frames: int = 256,
        jpeg_quality: int = 80,
        preview_every: int = 1,
        extra_meta: dict[str, Any] | None = None,
    ):
        import zarr
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        if self.path.exists() and any(self.path.iterdir()):
            if not overwrite:
                raise OverwriteError(
                    "recording already exists; pass overwrite to replace it", self.path
                )
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.intrinsics = intrinsics
        self.stage = stage
        self.with_seg = with_seg
        self.flush_every = max(1, int(flush_every))
        self.jpeg_quality = jpeg_quality
        self.preview_every = max(1, int(preview_every))
        self._n = 0
        self._flushed = 0
        self._capacity = max(1, int(expected_frames))
        self._pending = _Pending()
        self._seg_names: dict[int, str] = {}
        self._closed = False
        self._meta: dict[str, Any] = {
            "kind": RECORDING_KIND,
            "format_version": FORMAT_VERSION,
            "stage": stage,
            "intrinsics": intrinsics.to_dict(),
            "depth_unit": "mm",
            "with_seg": with_seg,
            "step_ns": STEP_NS,
            "complete": False,
            "flushed_frames": 0,
            "num_frames": 0,
            "channels": {k: c.__dict__ for k, c in CHANNELS.items()},
            **(extra_meta or {}),
        }
        atomic_write_json(self.path / META_FILE, self._meta)

        H, W = intrinsics.height, intrinsics.width
        root = zarr.open_group(self.path / ZARR_DIR, mode="w", zarr_format=3)
        root.attrs["format_version"] = FORMAT_VERSION
        cap = self._capacity
        layout = {
            "rgb": ((H, W, 3), (1, H, W, 3), "uint8", "rgb"),
            "depth_mm": ((H, W), (1, H, W), "uint16", "depth"),
            "T_world_cam": ((4, 4), (1024, 4, 4), "float64", "table"),
            "step": ((), (4096,), "int64", "table"),
            "t_ns": ((), (4096,), "int64", "table"),
        }
        if with_seg:
            layout["seg"] = ((H, W), (1, H, W), "int32", "seg")
        self._arrays = {
            name: root.create_array(
                name, shape=(cap, *shape), chunks=chunks, dtype=dtype, **_zarr_codecs(kind)
            )
            for name, (shape, chunks, dtype, kind) in layout.items()
        }
        self._chunk_writers = {
            name: _ChunkWriter(self.path / ZARR_DIR / name, kind)
            for name, (_, _, _, kind) in layout.items()
        }

        self._mcap_file = open(self.path / MCAP_FILE, "wb")  # noqa: SIM115 (closed in close())
        self._mcap = Writer(self._mcap_file, compression=CompressionType.ZSTD, chunk_size=4 << 20)
        self._mcap.start(profile="", library=f"splatr {FORMAT_VERSION}")
        self._channel_ids = self._register_channels()

    # -- setup -----------------------------------------------------------------------------

    def _register_channels(self) -> dict[str, int]:
        from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
        from mcap_protobuf.schema import register_schema

        ids = {}
        proto = {"image": CompressedImage, "calibration": CameraCalibration, "pose": FrameTransform}
        for key, cls in proto.items():
            sid = register_schema(self._mcap, cls)
            ids[key] = self._mcap.register_channel(
                topic=CHANNELS[key].topic, message_encoding="protobuf", schema_id=sid
            )
        for key, schema in (("action", ACTION_SCHEMA), ("ground_truth", GROUND_TRUTH_SCHEMA)):
            sid = self._mcap.register_schema(
                name=CHANNELS[key].schema_name,
                encoding="jsonschema",
                data=json.dumps(schema).encode(),
            )
            ids[key] = self._mcap.register_channel(
                topic=CHANNELS[key].topic, message_encoding="json", schema_id=sid
            )
        return ids

    # -- writing ---------------------------------------------------------------------------

    def __len__(self) -> int:
        return self._n

    def append(
        self,
        obs: Observation,
        *,
        step: int,
        action: Action | None = None,
        result: StepResult | None = None,
        objects: list[ObjectState] | None = None,
        held_object: str | None = None,
        seg: np.ndarray | None = None,
        seg_names: dict[int, str] | None = None,
        t_ns: int | None = None,
    ) -> int:
        """Append one frame; returns its index. ``objects``/``seg`` are ground truth (own channel)."""
        if self._closed:
            raise RuntimeError("append() on a closed RecordingWriter")
        K = self.intrinsics
        if obs.rgb.shape != (K.height, K.width, 3) or obs.rgb.dtype != np.uint8:
            raise SchemaMismatchError(
                f"rgb frame has shape {obs.rgb.shape} {obs.rgb.dtype}, expected "
                f"({K.height}, {K.width}, 3) uint8",
                self.path,
            )
        if obs.depth_m.shape != (K.height, K.width):
            raise SchemaMismatchError(
                f"depth frame has shape {obs.depth_m.shape}, expected ({K.height}, {K.width})",
                self.path,
            )
        if self.with_seg and seg is None:
            raise SchemaMismatchError(
                "recording was opened with_seg but a frame has no seg", self.path
            )
        i = self._n
        t = int(step) * STEP_NS if t_ns is None else int(t_ns)
        T = np.asarray(obs.T_world_cam, dtype=np.float64)
        p = self._pending
        p.rgb.append(np.ascontiguousarray(obs.rgb))
        p.depth_mm.append(depth_m_to_mm(obs.depth_m))
        p.pose.append(T)
        p.step.append(int(step))
        p.t_ns.append(t)
        if self.with_seg:
            p.seg.append(np.asarray(seg, dtype=np.int32))
            if seg_names:
                self._seg_names.update({int(k): str(v) for k, v in seg_names.items()})
        self._write_events(i, step, t, obs, T, action, result, objects, held_object)
        self._n += 1
        if len(p) >= self.flush_every:
            self.flush()
        return i

    def _write_events(self, i, step, t, obs, T, action, result, objects, held_object) -> None:
        from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
        from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform

        K = self.intrinsics

        def stamp(msg):
            msg.timestamp.FromNanoseconds(t)
            return msg

        def put(key: str, data: bytes) -> None:
            self._mcap.add_message(
                channel_id=self._channel_ids[key], log_time=t, publish_time=t, data=data, sequence=i
            )

        if i % self.preview_every == 0:
            img = stamp(CompressedImage(frame_id=CAMERA_FRAME, format="jpeg"))
            img.data = _jpeg(obs.rgb, self.jpeg_quality)
            put("image", img.SerializeToString())
        cal = stamp(CameraCalibration(frame_id=CAMERA_FRAME, width=K.width, height=K.height))
        cal.distortion_model = "plumb_bob"
        cal.D.extend([0.0] * 5)
        cal.K.extend(K.K.reshape(-1).tolist())
        cal.R.extend(np.eye(3).reshape(-1).tolist())
        cal.P.extend(np.hstack([K.K, np.zeros((3, 1))]).reshape(-1).tolist())
        put("calibration", cal.SerializeToString())
        tf = stamp(FrameTransform(parent_frame_id=WORLD_FRAME, child_frame_id=CAMERA_FRAME))
        tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in T[:3, 3])
        qw, qx, qy, qz = (float(v) for v in matrix_to_quat_wxyz(T[:3, :3]))
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = qx, qy, qz, qw
        put("pose", tf.SerializeToString())
        act = {"frame": i, "step": int(step), "kind": None, "success": True, "message": ""}
        if action is not None:
            act.update(action.to_dict())
        if result is not None:
            act["success"] = bool(result.success)
            act["message"] = result.message
        put("action", json.dumps(act).encode())
        if objects is not None:
            gt = {
                "frame": i,
                "step": int(step),
                "held_object": held_object,
                "objects": [o.to_dict() for o in objects],
            }
            put("ground_truth", json.dumps(gt).encode())

    def _ensure_capacity(self, n: int) -> None:
        if n <= self._capacity:
            return
        cap = self._capacity
        while cap < n:
            cap *= 2
        for arr in self._arrays.values():
            arr.resize((cap, *arr.shape[1:]))
        self._capacity = cap

    def flush(self) -> None:
        """Make every appended frame durable (against a killed process; no fsync)."""
        p = self._pending
        if len(p):
            a, b = self._flushed, self._flushed + len(p)
            self._ensure_capacity(b)
            rows = {
                "rgb": p.rgb,
                "depth_mm": p.depth_mm,
                "T_world_cam": p.pose,
                "step": p.step,
                "t_ns": p.t_ns,
            }
            if self.with_seg:
                rows["seg"] = p.seg
            for name, values in rows.items():
                writer = self._chunk_writers[name]
                for k, v in enumerate(values):
                    writer.put(a + k, v)
                writer.flush()
            self._pending = _Pending()
            self._flushed = b
        self._mcap.flush()
        self._meta["flushed_frames"] = self._flushed
        self._meta["capacity"] = self._capacity
        if self._seg_names:
            self._meta["seg_names"] = {str(k): v for k, v in sorted(self._seg_names.items())}
        atomic_write_json(self.path / META_FILE, self._meta)

    def close(self) -> None:
        if self._closed:
            return
        self.flush()
        self._mcap.finish()
        self._mcap_file.close()
        for arr in self._arrays.values():
            arr.resize((self._n, *arr.shape[1:]))
        self._meta.update(complete=True, num_frames=self._n, flushed_frames=self._n)
        self._meta.pop("capacity", None)
        atomic_write_json(self.path / META_FILE, self._meta)
        self._closed = True

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()


# ------------------------------------------------------------------------------------------------


def read_recording_meta(path: Path, *, allow_incomplete: bool = False) -> dict[str, Any]:
    """Read and check ``recording.json``: kind, format version, completeness."""
    path = Path(path)
    if not path.is_dir():
        raise NotFoundError("recording folder not found", path)
    meta = read_json(path / META_FILE, "recording metadata")
    if not isinstance(meta, dict) or meta.get("kind") != RECORDING_KIND:
        raise CorruptFileError(
            f"not a splatr recording (kind {meta.get('kind')!r})", path / META_FILE
        )
    check_version(
        str(meta.get("format_version", "")), FORMAT_VERSION, path / META_FILE, "recording"
    )
    if not meta.get("complete") and not allow_incomplete:
        raise IncompleteRecordingError(
            f"recording was not closed ({meta.get('flushed_frames', 0)} frames flushed); "
            "run `splatr dataset recover` to keep them",
            path,
        )
    return meta


def _open_arrays(path: Path, meta: dict[str, Any], n: int, mode: str = "r") -> dict[str, Any]:
    import zarr

    zpath = path / ZARR_DIR
    if not (zpath / "zarr.json").is_file():
        raise NotFoundError("recording arrays not found", zpath)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numcodecs.zarr3 codecs are not in the v3 spec
            root = zarr.open_group(zpath, mode=mode, zarr_format=3)
            arrays = {n: root[n] for n in ("rgb", "depth_mm", "T_world_cam", "step", "t_ns")}
            if "seg" in root:
                arrays["seg"] = root["seg"]
    except (KeyError, ValueError, json.JSONDecodeError, OSError) as exc:
        raise CorruptFileError(f"unreadable Zarr arrays ({exc})", zpath) from None
    K = CameraIntrinsics.from_dict(meta["intrinsics"])
    expected = {
        "rgb": ((K.height, K.width, 3), "uint8"),
        "depth_mm": ((K.height, K.width), "uint16"),
        "T_world_cam": ((4, 4), "float64"),
        "step": ((), "int64"),
        "t_ns": ((), "int64"),
    }
    for name, (shape, dtype) in expected.items():
        a = arrays[name]
        if tuple(a.shape[1:]) != shape or str(a.dtype) != dtype or a.shape[0] < n:
            raise SchemaMismatchError(
                f"array {name} is {a.dtype}{list(a.shape)}, expected {dtype}[{n}+, "
                f"{', '.join(map(str, shape))}]",
                zpath / name,
            )
    return arrays


def _iter_mcap_messages(path: Path, topics: list[str], *, tolerate_truncation: bool):
    """Yield (topic, log_time, data) from an MCAP file, streaming (works without a summary)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel as McapChannel
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        try:
            reader = StreamReader(f, skip_magic=False, emit_chunks=False)
            for rec in reader.records:
                if isinstance(rec, McapChannel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id)
                    if topic in topics:
                        yield topic, rec.log_time, rec.data
        except (McapError, EOFError, ValueError, Exception) as exc:
            if tolerate_truncation:
                log.info("stopped reading %s at a damaged or truncated record: %s", path, exc)
                return
            raise CorruptFileError(
                f"truncated or damaged MCAP ({exc.__class__.__name__}: {exc})", path
            ) from None


class RecordingReader:
    """Random access and iteration over a recording's frames (no ground truth).

    ``allow_incomplete`` reads the flushed prefix of a recording whose writer died.
    """

    def __init__(self, path: str | Path, *, allow_incomplete: bool = False):
        self.path = Path(path)
        self.meta = read_recording_meta(self.path, allow_incomplete=allow_incomplete)
        self.complete = bool(self.meta.get("complete"))
        self._n = int(
            self.meta["num_frames"] if self.complete else self.meta.get("flushed_frames", 0)
        )
        self.stage = self.meta["stage"]
        self.intrinsics = CameraIntrinsics.from_dict(self.meta["intrinsics"])
        self._arrays = _open_arrays(self.path, self.meta, self._n)
        self._poses = np.asarray(self._arrays["T_world_cam"][: self._n])
        self._steps = np.asarray(self._arrays["step"][: self._n])
        self._t_ns = np.asarray(self._arrays["t_ns"][: self._n])
        self._actions: list[dict[str, Any]] | None = None

    def __len__(self) -> int:
        return self._n

    def _check(self, i: int) -> int:
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError(f"frame {i} out of range for {self._n} frames in {self.path}")
        return i

    def rgb(self, i: int) -> np.ndarray:
        return np.asarray(self._arrays["rgb"][self._check(i)])

    def depth_m(self, i: int) -> np.ndarray:
        return np.asarray(self._arrays["depth_mm"][self._check(i)]).astype(np.float32) / 1000.0

    def rgb_all(self) -> np.ndarray:
        return np.asarray(self._arrays["rgb"][: self._n])

    def depth_m_all(self) -> np.ndarray:
        return np.asarray(self._arrays["depth_mm"][: self._n]).astype(np.float32) / 1000.0

    def poses(self) -> np.ndarray:
        """Camera-to-world poses, float64 [T, 4, 4]."""
        return self._poses.copy()

    def steps(self) -> np.ndarray:
        return self._steps.copy()

    def actions(self) -> list[dict[str, Any]]:
        """Per-frame action records (``kind`` None for frames after a reset), from the MCAP log."""
        if self._actions is None:
            by_frame: dict[int, dict[str, Any]] = {}
            topic = CHANNELS["action"].topic
            for _, _, data in _iter_mcap_messages(
                self.path / MCAP_FILE, [topic], tolerate_truncation=not self.complete
            ):
                rec = json.loads(data)
                if rec["frame"] < self._n:
                    by_frame[rec["frame"]] = rec
            if len(by_frame) != self._n:
                raise CorruptFileError(
                    f"MCAP holds actions for {len(by_frame)} of {self._n} frames",
                    self.path / MCAP_FILE,
                )
            self._actions = [by_frame[i] for i in range(self._n)]
        return self._actions

    def __getitem__(self, i: int) -> Frame:
        i = self._check(i)
        rec = self.actions()[i]
        action = Action.from_dict(rec) if rec.get("kind") else None
        return Frame(
            index=i,
            step=int(self._steps[i]),
            t_ns=int(self._t_ns[i]),
            rgb=self.rgb(i),
            depth_m=self.depth_m(i),
            intrinsics=self.intrinsics,
            T_world_cam=self._poses[i].copy(),
            action=action,
            action_success=bool(rec.get("success", True)),
            action_message=rec.get("message", ""),
        )

    def __iter__(self) -> Iterator[Frame]:
        for i in range(self._n):
            yield self[i]


def recover_recording(path: str | Path) -> int:
    """Finalize a recording whose writer died: keep every flushed frame, rewrite a complete MCAP.

    Returns the number of frames kept. A complete recording is left as it is.
    """
    from mcap.writer import CompressionType, Writer

    path = Path(path)
    meta = read_recording_meta(path, allow_incomplete=True)
    if meta.get("complete"):
        return int(meta["num_frames"])
    n = int(meta.get("flushed_frames", 0))
    arrays = _open_arrays(path, meta, n, mode="r+")
    old = path / MCAP_FILE
    tmp = path / f".{MCAP_FILE}.recover.tmp"
    # Copy schemas, channels and messages of durable frames into a fresh, finished MCAP.
    from mcap.records import Channel as McapChannel
    from mcap.records import Message, Schema
    from mcap.stream_reader import StreamReader

    seen_frames: set[int] = set()
    with open(old, "rb") as f_in, open(tmp, "wb") as f_out:
        w = Writer(f_out, compression=CompressionType.ZSTD)
        w.start(profile="", library=f"splatr {FORMAT_VERSION} (recovered)")
        schema_map: dict[int, int] = {}
        chan_map: dict[int, int] = {}
        action_chan: int | None = None
        try:
            for rec in StreamReader(f_in, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Schema):
                    schema_map[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, McapChannel):
                    chan_map[rec.id] = w.register_channel(
                        rec.topic,
                        rec.message_encoding,
                        schema_map.get(rec.schema_id, 0),
                        rec.metadata,
                    )
                    if rec.topic == CHANNELS["action"].topic:
                        action_chan = rec.id
                elif isinstance(rec, Message) and rec.sequence < n and rec.channel_id in chan_map:
                    if rec.channel_id == action_chan:
                        seen_frames.add(rec.sequence)
                    w.add_message(
                        chan_map[rec.channel_id],
                        rec.log_time,
                        rec.data,
                        rec.publish_time,
                        rec.sequence,
                    )
        except Exception as exc:
            log.info("MCAP of %s ends in a damaged record (%s); kept what came before", path, exc)
        w.finish()
    if len(seen_frames) < n:
        tmp.unlink(missing_ok=True)
        raise CorruptFileError(
            f"MCAP holds events for {len(seen_frames)} of {n} flushed frames; cannot recover", old
        )
    os.replace(tmp, old)
    for arr in arrays.values():
        arr.resize((n, *arr.shape[1:]))
    meta.update(complete=True, num_frames=n, flushed_frames=n, recovered=True)
    meta.pop("capacity", None)
    atomic_write_json(path / META_FILE, meta)
    return n
