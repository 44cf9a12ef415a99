"""Shared test set-up: offline model hubs, paths to the shared real data, small synthetic scenes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

# torch's compiler stack must load before MuJoCo's GL libraries: the other order segfaults on this
# Mesa (torch._dynamo -> triton after EGL). The suite mixes both in one process, as `splatr eval`
# and `splatr demo` do (they call splatr_pipeline.evaluate.preload_torch for the same reason).
try:
    import torch
    import torch._dynamo  # noqa: F401
except ImportError:
    pass

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.fail(f"shared data folder not found at {SHARED} (it lies beside the repository)")
    return SHARED


def smooth_frame(i: int, height: int = 224, width: int = 224) -> tuple[np.ndarray, np.ndarray]:
    """A rendered-looking RGB-D frame: smooth shading, a box, a floor; changes with ``i``."""
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    rgb = np.stack(
        [
            120 + 60 * np.sin((xx + 3 * i) / 30),
            100 + 50 * np.cos(yy / 25),
            90 + 40 * np.sin((xx + yy + i) / 40),
        ],
        axis=-1,
    )
    y0, x0 = 60 + (i % 20), 80 + (i % 30)
    rgb[y0 : y0 + 60, x0 : x0 + 80] = (200, 60 + i % 50, 40)
    depth = 1.5 + 0.004 * yy + 0.001 * xx + 0.0005 * i
    depth[y0 : y0 + 60, x0 : x0 + 80] = 1.1
    return np.clip(rgb, 0, 255).astype(np.uint8), depth.astype(np.float32)


def pose(i: int) -> np.ndarray:
    """Camera-to-world pose of frame ``i``: a slow turn and walk."""
    a = 0.05 * i
    T = np.eye(4)
    T[:3, :3] = np.array([[np.cos(a), 0, np.sin(a)], [-np.sin(a), 0, np.cos(a)], [0, -1, 0]])
    T[:3, 3] = (0.01 * i, 0.02 * i, 1.5)
    return T
