"""Planning on the occupancy grid: obstacle inflation, fast-marching travel times (scikit-fmm),
frontiers, and the discrete move that best follows a travel-time field.

Pure functions on arrays; lengths in metres, grid cells ``[iy, ix]`` as in
:mod:`recorders.agent.mapping`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from splatr_data.errors import ConfigError


def inflate(obstacle: np.ndarray, radius_m: float, resolution_m: float) -> np.ndarray:
    """Cells whose centre is within ``radius_m`` of an obstacle cell's centre."""
    obstacle = np.asarray(obstacle, bool)
    if not obstacle.any():
        return obstacle.copy()
    dist = ndimage.distance_transform_edt(~obstacle) * resolution_m
    return dist <= radius_m


def travel_time(
    traversable: np.ndarray,
    goal: np.ndarray,
    resolution_m: float,
    speed: np.ndarray | None = None,
) -> np.ndarray:
    """Fast-marching travel time (metres at unit speed) from every cell to the nearest goal cell.

    Cells that are not traversable, or cannot reach a goal, get ``inf``. ``speed`` (same shape,
    > 0) slows travel through some cells, e.g. unknown ones. Goal cells get 0.
    """
    try:
        import skfmm
    except ImportError:
        raise ConfigError(
            "the exploring agent plans with scikit-fmm; install it with: pip install scikit-fmm"
        ) from None

    traversable = np.asarray(traversable, bool)
    goal = np.asarray(goal, bool) & traversable
    out = np.full(traversable.shape, np.inf)
    if not goal.any():
        return out
    if goal.all():
        out[:] = 0.0
        return out
    phi = np.ma.MaskedArray(np.where(goal, -1.0, 1.0), mask=~traversable)
    try:
        if speed is None:
            t = skfmm.distance(phi, dx=resolution_m)
        else:
            t = skfmm.travel_time(phi, np.asarray(speed, np.float64), dx=resolution_m)
    except ValueError:  # no zero contour reachable inside the mask
        return out
    vals = np.ma.getdata(t).astype(np.float64)
    ok = ~np.ma.getmaskarray(t) & traversable
    out[ok] = np.maximum(vals[ok], 0.0)
    out[goal] = 0.0
    return out


def frontier(free: np.ndarray, seen: np.ndarray, *, min_cells: int = 3) -> np.ndarray:
    """Free cells next to never-seen cells, in connected groups of at least ``min_cells``.

    Small holes in the seen layer (sparse far points) are closed first so that they do not
    become frontiers.
    """
    free = np.asarray(free, bool)
    seen_closed = ndimage.binary_closing(np.asarray(seen, bool), iterations=2) | free
    unknown = ~seen_closed
    f = free & ndimage.binary_dilation(unknown, structure=np.ones((3, 3), bool))
    if min_cells > 1 and f.any():
        labels, n = ndimage.label(f, structure=np.ones((3, 3), bool))
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        keep = sizes >= min_cells
        keep[0] = False
        f = keep[labels]
    return f


def disc(radius_m: float, resolution_m: float) -> np.ndarray:
    """Boolean structuring element of a disc."""
    r = max(math.ceil(radius_m / resolution_m), 0)
    iy, ix = np.mgrid[-r : r + 1, -r : r + 1]
    return (iy**2 + ix**2) * resolution_m**2 <= radius_m**2 + 1e-12


def segment_cells(c0: np.ndarray, c1: np.ndarray) -> np.ndarray:
    """Cells [K, 2] on the straight segment between two cells (inclusive), densely sampled."""
    c0 = np.asarray(c0, np.float64)
    c1 = np.asarray(c1, np.float64)
    n = int(np.ceil(np.abs(c1 - c0).max())) * 2 + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    return np.unique(np.round(c0 + t * (c1 - c0)).astype(np.int64), axis=0)


def sample_field(field: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Values of ``field`` at cells [..., 2]; ``inf`` outside the grid."""
    cells = np.asarray(cells, np.int64)
    h, w = field.shape
    ok = (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)
    out = np.full(cells.shape[:-1], np.inf)
    out[ok] = field[cells[..., 0][ok], cells[..., 1][ok]]
    return out


def segment_clear(blocked: np.ndarray, c0: np.ndarray, c1: np.ndarray) -> bool:
    """True when no cell on the segment c0 -> c1 (cells) is blocked or outside the grid."""
    cells = segment_cells(c0, c1)
    h, w = blocked.shape
    if (cells < 0).any() or (cells[:, 0] >= h).any() or (cells[:, 1] >= w).any():
        return False
    return not bool(blocked[cells[:, 0], cells[:, 1]].any())
