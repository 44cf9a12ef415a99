"""Ground truth of a recording: per-frame object states and instance segmentation.

For metrics, scoring and reports only. Perception stages must never import this module (a test
checks it); :class:`splatr_data.recording.RecordingReader` does not expose any of it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from splatr_data.errors import NotFoundError
from splatr_data.recording import (
    CHANNELS,
    MCAP_FILE,
    _iter_mcap_messages,
    _open_arrays,
    read_recording_meta,
)
from splatr_data.types import ObjectState


class GroundTruthReader:
    """Reads the ground-truth channel and the ``seg`` array of one recording folder."""

    def __init__(self, path: str | Path, *, allow_incomplete: bool = False):
        self.path = Path(path)
        self.meta = read_recording_meta(self.path, allow_incomplete=allow_incomplete)
        self.complete = bool(self.meta.get("complete"))
        self._n = int(self.meta["num_frames"] if self.complete else self.meta["flushed_frames"])
        self._arrays = _open_arrays(self.path, self.meta, self._n)
        self._states: dict[int, dict] | None = None

    def __len__(self) -> int:
        return self._n

    def _load(self) -> dict[int, dict]:
        if self._states is None:
            topic = CHANNELS["ground_truth"].topic
            self._states = {}
            for _, _, data in _iter_mcap_messages(
                self.path / MCAP_FILE, [topic], tolerate_truncation=not self.complete
            ):
                rec = json.loads(data)
                if rec["frame"] < self._n:
                    self._states[rec["frame"]] = rec
        return self._states

    def frames_with_states(self) -> list[int]:
        return sorted(self._load())

    def object_states(self, frame: int) -> list[ObjectState]:
        rec = self._load().get(frame)
        if rec is None:
            raise NotFoundError(f"no ground-truth object states for frame {frame}", self.path)
        return [ObjectState.from_dict(o) for o in rec["objects"]]

    def held_object(self, frame: int) -> str | None:
        rec = self._load().get(frame)
        return None if rec is None else rec.get("held_object")

    @property
    def has_segmentation(self) -> bool:
        return "seg" in self._arrays

    def segmentation(self, frame: int) -> np.ndarray:
        if "seg" not in self._arrays:
            raise NotFoundError(
                "recording has no segmentation (record with --segmentation)", self.path
            )
        if not 0 <= frame < self._n:
            raise IndexError(f"frame {frame} out of range for {self._n} frames in {self.path}")
        return np.asarray(self._arrays["seg"][frame])

    def segmentation_names(self) -> dict[int, str]:
        return {int(k): v for k, v in self.meta.get("seg_names", {}).items()}
