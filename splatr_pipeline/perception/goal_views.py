"""Access to the goal views (the splat rendered at each unshuffle pose) for perception.

The ``render`` stage's reader is ``splatr_pipeline.splat.render.read_goal_views(dir)``. For tests
and ablations an *oracle* goal view can stand in: images of the goal-state world itself at the
unshuffle poses, saved with :func:`write_oracle_goal_views` as ``oracle_goal_views.npz``. It is
clearly named and is never produced by a pipeline stage.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import numpy as np

from splatr_data.errors import NotFoundError

ORACLE_FILE = "oracle_goal_views.npz"


class GoalViews(Protocol):
    """Rendered goal views aligned with unshuffle frame index ``i``."""

    def __len__(self) -> int: ...
    def rgb(self, i: int) -> np.ndarray: ...  # uint8 [H, W, 3]
    def depth_m(self, i: int) -> np.ndarray: ...  # float32 [H, W], 0 = no surface
    def alpha(self, i: int) -> np.ndarray: ...  # float32 [H, W] in [0, 1]


class ArrayGoalViews:
    """Goal views held as arrays [T, H, W(, 3)]."""

    def __init__(self, rgb: np.ndarray, depth_m: np.ndarray, alpha: np.ndarray | None = None):
        self._rgb = np.asarray(rgb, dtype=np.uint8)
        self._depth = np.asarray(depth_m, dtype=np.float32)
        self._alpha = (
            (self._depth > 0).astype(np.float32) if alpha is None else np.asarray(alpha, np.float32)
        )

    def __len__(self) -> int:
        return len(self._rgb)

    def rgb(self, i: int) -> np.ndarray:
        return self._rgb[i]

    def depth_m(self, i: int) -> np.ndarray:
        return self._depth[i]

    def alpha(self, i: int) -> np.ndarray:
        return self._alpha[i]


def write_oracle_goal_views(
    folder: Path, rgb: np.ndarray, depth_m: np.ndarray, alpha: np.ndarray | None = None
) -> Path:
    """Save oracle goal views (tests/ablations only) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    alpha = (np.asarray(depth_m) > 0).astype(np.float32) if alpha is None else alpha
    path = folder / ORACLE_FILE
    np.savez_compressed(path, rgb=rgb, depth_m=depth_m, alpha=alpha, oracle=True)
    return path


def open_goal_views(render_dir: Path) -> GoalViews:
    """Goal views of a ``render`` stage folder (or an oracle folder, see module docstring)."""
    render_dir = Path(render_dir)
    oracle = render_dir / ORACLE_FILE
    if oracle.is_file():
        with np.load(oracle) as z:
            return ArrayGoalViews(z["rgb"], z["depth_m"], z["alpha"])
    try:
        from splatr_pipeline.splat.render import read_goal_views
    except ImportError as exc:
        raise NotFoundError(f"no goal-view reader available ({exc})", render_dir) from None
    return read_goal_views(render_dir)
