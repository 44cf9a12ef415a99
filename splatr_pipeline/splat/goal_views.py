"""The render stage's output: goal views at every unshuffle pose, and the trained splat on disk.

``goal_views.zarr`` (Zarr v3, one chunk per frame) in the render stage's folder holds::

    rgb      uint8   [T, H, W, 3]   goal-state colour rendered from the splat
    depth_m  float32 [T, H, W]      expected depth (metres along the optical axis; 0 where alpha≈0)
    alpha    float32 [T, H, W]      accumulated opacity in [0, 1]
    attrs: frame_index (unshuffle frame of each row), intrinsics, format_version

This module imports no torch.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from splatr_data.errors import NotFoundError, SchemaMismatchError
from splatr_data.types import CameraIntrinsics
from splatr_pipeline.splat.ply import GaussianArrays, read_ply

GOAL_VIEWS_DIR = "goal_views.zarr"
GOAL_VIEWS_FORMAT = "1"
SPLAT_PLY = "splat.ply"


class GoalViews:
    """Random access to rendered goal views (rows align with ``frame_index``)."""

    def __init__(self, stage_dir: str | Path):
        import zarr

        self.path = Path(stage_dir) / GOAL_VIEWS_DIR
        if not (self.path / "zarr.json").is_file():
            raise NotFoundError("no goal views here; run `splatr process --stages render`",
                                self.path)  # fmt: skip
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            root = zarr.open_group(self.path, mode="r", zarr_format=3)
        try:
            self._rgb, self._depth, self._alpha = root["rgb"], root["depth_m"], root["alpha"]
        except KeyError as e:
            raise SchemaMismatchError(f"goal views lack array {e}", self.path) from None
        attrs = dict(root.attrs)
        self.frame_index: list[int] = [int(i) for i in attrs.get("frame_index", [])]
        self.intrinsics = CameraIntrinsics.from_dict(attrs["intrinsics"])
        self.attrs: dict[str, Any] = attrs
        if len(self.frame_index) != self._rgb.shape[0]:
            raise SchemaMismatchError("frame_index length differs from the arrays", self.path)

    def __len__(self) -> int:
        return int(self._rgb.shape[0])

    def rgb(self, i: int) -> np.ndarray:
        return np.asarray(self._rgb[i])

    def depth_m(self, i: int) -> np.ndarray:
        return np.asarray(self._depth[i])

    def alpha(self, i: int) -> np.ndarray:
        return np.asarray(self._alpha[i])


def read_goal_views(stage_dir: str | Path) -> GoalViews:
    """Open the render stage's ``goal_views.zarr`` inside ``stage_dir``."""
    return GoalViews(stage_dir)


def write_goal_views(
    stage_dir: Path,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    alpha: np.ndarray,
    frame_index: list[int],
    intrinsics: CameraIntrinsics,
    **attrs: Any,
) -> Path:
    """Write the arrays (one chunk per frame, zstd) and attributes; returns the Zarr path."""
    import zarr
    from zarr.codecs import BloscCodec

    path = Path(stage_dir) / GOAL_VIEWS_DIR
    T, H, W = depth_m.shape
    comp = [BloscCodec(cname="zstd", clevel=3, shuffle="shuffle")]
    root = zarr.open_group(path, mode="w", zarr_format=3)
    for name, arr, shape in (
        ("rgb", rgb.astype(np.uint8), (T, H, W, 3)),
        ("depth_m", depth_m.astype(np.float32), (T, H, W)),
        ("alpha", alpha.astype(np.float32), (T, H, W)),
    ):
        a = root.create_array(name, shape=shape, chunks=(1, *shape[1:]), dtype=arr.dtype,
                              compressors=comp)  # fmt: skip
        if T:
            a[:] = arr
    root.attrs.update(
        {
            "format_version": GOAL_VIEWS_FORMAT,
            "frame_index": [int(i) for i in frame_index],
            "intrinsics": intrinsics.to_dict(),
            **attrs,
        }
    )
    return path


def load_splat(stage_dir: str | Path) -> GaussianArrays:
    """The splat stage's Gaussians (from its ``splat.ply``; world frame, metres)."""
    p = Path(stage_dir) / SPLAT_PLY
    if not p.is_file():
        raise NotFoundError("no splat.ply here; run `splatr process --stages splat`", p)
    return read_ply(p)
