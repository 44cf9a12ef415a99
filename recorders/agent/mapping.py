"""A 2D occupancy map of the floor, built from depth as the agent moves.

Grid convention: cell ``[iy, ix]`` covers world x in ``[ox + ix*res, ox + (ix+1)*res)`` and y in
``[oy + iy*res, oy + (iy+1)*res)`` where ``(ox, oy) = origin_xy`` (metres, z-up world frame).
Per cell the map counts depth points that fell on the floor (``free_hits``), points between
``obstacle_min_m`` and the top of the agent above the floor (``obstacle_hits``) and any point at all
(``seen_hits``); failed moves mark ``collision`` cells. Only observations feed it (RGB-D and the
camera pose), never simulator ground truth.

File format (``explore_map.npz``, written by :meth:`OccupancyMap.save` beside each recording):
``format_version`` int; ``origin_xy`` float64 [2] (world x, y of the corner of cell [0, 0], m);
``resolution_m`` float; ``floor_z`` and ``camera_height_m`` float (NaN if unknown);
``free_hits``, ``obstacle_hits``, ``seen_hits`` uint16 [H, W] point counts; ``collision``,
``free``, ``obstacle``, ``seen`` bool [H, W] (the derived layers, for other tools);
``config_json`` the :class:`MapConfig` as JSON.
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splatr_data.errors import CorruptFileError, FormatVersionError, NotFoundError
from splatr_data.types import Observation

log = logging.getLogger(__name__)

MAP_FORMAT_VERSION = 1


@dataclass(frozen=True)
class MapConfig:
    """How depth becomes a floor map. Lengths in metres."""

    resolution_m: float = 0.05
    #: side of the square grid, centred on the first camera position
    size_m: float = 24.0
    #: points within this height of the floor are floor (free)
    floor_tol_m: float = 0.05
    #: points from this height above the floor up to the agent's top are obstacles
    obstacle_min_m: float = 0.10
    #: the agent's top is the camera height plus this
    above_camera_m: float = 0.15
    max_depth_m: float = 8.0
    #: back-project every n-th pixel in each direction
    pixel_stride: int = 1
    #: obstacle points a cell needs before it counts as an obstacle
    obstacle_min_hits: int = 1
    #: floor height in the world frame; None = estimate it from the first views
    floor_z: float | None = None


@dataclass(frozen=True)
class AgentPose:
    """Where the camera is and where it looks: ``heading_rad`` is the yaw of the optical axis in
    the xy plane (counter-clockwise from +x), ``pitch_down_deg`` is positive when looking down."""

    x: float
    y: float
    z: float
    heading_rad: float
    pitch_down_deg: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


def pose_from_T(T_world_cam: np.ndarray) -> AgentPose:
    """Agent pose from a camera-to-world 4x4 (OpenCV camera axes: z forward)."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    fwd = T[:3, 2]
    heading = math.atan2(fwd[1], fwd[0])
    pitch = math.degrees(math.asin(float(np.clip(-fwd[2], -1.0, 1.0))))
    return AgentPose(float(T[0, 3]), float(T[1, 3]), float(T[2, 3]), heading, pitch)


@functools.lru_cache(maxsize=8)
def _pixel_rays(h: int, w: int, stride: int, K: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame ray slopes of every ``stride``-th pixel centre: x/z [1, w'] and y/z [h', 1]."""
    fx, fy, cx, cy = K
    rx = ((np.arange(0, w, stride) + 0.5 - cx) / fx).astype(np.float32)[None, :]
    ry = ((np.arange(0, h, stride) + 0.5 - cy) / fy).astype(np.float32)[:, None]
    rx.setflags(write=False)
    ry.setflags(write=False)
    return rx, ry


def backproject_depth(
    depth_m: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    *,
    stride: int = 1,
    max_depth_m: float = np.inf,
) -> np.ndarray:
    """World points [N, 3] (float32) of the valid depth pixels (depth > 0, finite,
    <= ``max_depth_m``), in row-major pixel order.

    Pixel centres are at ``u + 0.5``; depth is metres along the optical axis. A world coordinate
    is ``d * (R[i,0] x/z + R[i,1] y/z + R[i,2]) + t[i]``, computed per image row and column.
    """
    depth = np.asarray(depth_m)
    h, w = depth.shape
    rx, ry = _pixel_rays(
        h, w, stride, (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    )
    d = depth[::stride, ::stride].astype(np.float32, copy=False)
    ok = np.isfinite(d) & (d > 0) & (d <= max_depth_m)
    dv = d[ok]
    T = np.asarray(T_world_cam, dtype=np.float64)
    out = np.empty((dv.size, 3), np.float32)
    for i in range(3):
        R = T[i, :3].astype(np.float32)
        coef = (R[0] * rx + R[1] * ry) + R[2]
        out[:, i] = dv * coef[ok] + np.float32(T[i, 3])
    return out


def estimate_floor_z(z_world: np.ndarray, camera_z: float, *, bin_m: float = 0.02) -> float | None:
    """Height of the lowest large horizontal surface at least 0.4 m below the camera, or None.

    The floor is the lowest height bin holding at least 20 % of the fullest bin's points and at
    least 200 points; table tops and seats are large too, but higher.
    """
    z = np.asarray(z_world, dtype=np.float64)
    z = z[z < camera_z - 0.4]
    if z.size < 200:
        return None
    lo = float(z.min())
    edges = np.arange(lo, float(z.max()) + 2 * bin_m, bin_m)
    counts, edges = np.histogram(z, bins=edges)
    need = max(200, int(0.2 * counts.max()))
    idx = np.flatnonzero(counts >= need)
    if idx.size == 0:
        return None
    i = int(idx[0])
    sel = z[(z >= edges[i]) & (z < edges[i + 1])]
    return float(np.median(sel))


class OccupancyMap:
    """Counts of floor / obstacle / any points per cell, plus collision marks. See module doc."""

    def __init__(
        self,
        config: MapConfig,
        origin_xy: np.ndarray,
        shape: tuple[int, int],
        floor_z: float | None = None,
    ):
        self.config = config
        self.resolution_m = float(config.resolution_m)
        self.origin_xy = np.asarray(origin_xy, dtype=np.float64).reshape(2)
        self.shape = (int(shape[0]), int(shape[1]))
        self.floor_z = floor_z if floor_z is not None else config.floor_z
        self.camera_height_m: float | None = None
        self.free_hits = np.zeros(self.shape, np.uint16)
        self.obstacle_hits = np.zeros(self.shape, np.uint16)
        self.seen_hits = np.zeros(self.shape, np.uint16)
        self.collision = np.zeros(self.shape, bool)
        self.frames_integrated = 0
        #: bounding box [lo, hi) of cells with points, (iy, ix); None while empty
        self.seen_lo: np.ndarray | None = None
        self.seen_hi: np.ndarray | None = None

    @classmethod
    def centred_on(cls, xy: np.ndarray, config: MapConfig | None = None) -> OccupancyMap:
        """An empty map of ``config.size_m`` square centred on world point ``xy``."""
        config = config or MapConfig()
        n = math.ceil(config.size_m / config.resolution_m)
        origin = np.asarray(xy, dtype=np.float64) - n * config.resolution_m / 2.0
        return cls(config, origin, (n, n))

    # --- coordinates ----------------------------------------------------------------------------

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Integer cells [..., 2] as (iy, ix) of world points [..., 2] (x, y); may be outside."""
        xy = np.asarray(xy, dtype=np.float64)
        ij = np.floor((xy - self.origin_xy) / self.resolution_m).astype(np.int64)
        return ij[..., ::-1]

    def cell_to_world(self, cells: np.ndarray) -> np.ndarray:
        """World xy [..., 2] of cell centres given (iy, ix) [..., 2]."""
        c = np.asarray(cells, dtype=np.float64)[..., ::-1]
        return self.origin_xy + (c + 0.5) * self.resolution_m

    def inside(self, cells: np.ndarray) -> np.ndarray:
        c = np.asarray(cells)
        return (
            (c[..., 0] >= 0)
            & (c[..., 0] < self.shape[0])
            & (c[..., 1] >= 0)
            & (c[..., 1] < self.shape[1])
        )

    # --- layers ---------------------------------------------------------------------------------

    @property
    def obstacle(self) -> np.ndarray:
        """Cells that block the agent: enough obstacle points, or a failed move into them."""
        return (self.obstacle_hits >= self.config.obstacle_min_hits) | self.collision

    @property
    def free(self) -> np.ndarray:
        """Observed floor that is not an obstacle."""
        return (self.free_hits > 0) & ~self.obstacle

    @property
    def seen(self) -> np.ndarray:
        """Cells any depth point fell in (explored)."""
        return self.seen_hits > 0

    def obstacle_in(self, win: tuple[slice, slice]) -> np.ndarray:
        """:attr:`obstacle` of a window of the grid (cheaper than slicing the full layer)."""
        return (self.obstacle_hits[win] >= self.config.obstacle_min_hits) | self.collision[win]

    def free_in(self, win: tuple[slice, slice]) -> np.ndarray:
        return (self.free_hits[win] > 0) & ~self.obstacle_in(win)

    def seen_in(self, win: tuple[slice, slice]) -> np.ndarray:
        return self.seen_hits[win] > 0

    def recompute_bbox(self) -> None:
        """Recompute the bounding box of seen cells (after editing the layers directly)."""
        ys, xs = np.nonzero(self.seen_hits)
        if ys.size:
            self.seen_lo = np.array([ys.min(), xs.min()])
            self.seen_hi = np.array([ys.max() + 1, xs.max() + 1])
        else:
            self.seen_lo = self.seen_hi = None

    def seen_bbox(self) -> tuple[np.ndarray, np.ndarray] | None:
        """[lo, hi) cell bounds (iy, ix) of everything seen, None while nothing is."""
        if self.seen_lo is None and self.seen_hits.any():
            self.recompute_bbox()
        return None if self.seen_lo is None else (self.seen_lo, self.seen_hi)

    # --- updates --------------------------------------------------------------------------------

    def integrate(self, obs: Observation) -> bool:
        """Add one RGB-D view. Returns False while the floor height is still unknown."""
        cfg = self.config
        pts = backproject_depth(
            obs.depth_m,
            obs.intrinsics.K,
            obs.T_world_cam,
            stride=cfg.pixel_stride,
            max_depth_m=cfg.max_depth_m,
        )
        cam_z = float(obs.T_world_cam[2, 3])
        if self.floor_z is None:
            self.floor_z = estimate_floor_z(pts[:, 2], cam_z)
            if self.floor_z is None:
                return False
            log.debug("floor estimated at z=%.3f m", self.floor_z)
        if self.camera_height_m is None:
            self.camera_height_m = cam_z - self.floor_z
        h = pts[:, 2] - self.floor_z
        res = self.resolution_m
        ix = np.floor((pts[:, 0] - self.origin_xy[0]) / res).astype(np.int64)
        iy = np.floor((pts[:, 1] - self.origin_xy[1]) / res).astype(np.int64)
        ok = (ix >= 0) & (ix < self.shape[1]) & (iy >= 0) & (iy < self.shape[0])
        if not ok.all():
            ix, iy, h = ix[ok], iy[ok], h[ok]
        if ix.size == 0:
            self.frames_integrated += 1
            return True
        top = self.camera_height_m + cfg.above_camera_m
        floor = np.abs(h) <= cfg.floor_tol_m
        obst = (h >= cfg.obstacle_min_m) & (h <= top)
        # count per cell inside the points' bounding box only (the grid is much larger)
        lo = np.array([iy.min(), ix.min()])
        hi = np.array([iy.max() + 1, ix.max() + 1])
        bw = int(hi[1] - lo[1])
        local = (iy - lo[0]) * bw + (ix - lo[1])
        nb = int(hi[0] - lo[0]) * bw
        box = (slice(int(lo[0]), int(hi[0])), slice(int(lo[1]), int(hi[1])))
        cap = np.iinfo(np.uint16).max
        for layer, sel in (
            (self.seen_hits, None),
            (self.free_hits, floor),
            (self.obstacle_hits, obst),
        ):
            idx = local if sel is None else local[sel]
            if idx.size == 0:
                continue
            add = np.bincount(idx, minlength=nb).reshape(hi[0] - lo[0], bw)
            layer[box] = np.minimum(layer[box] + add, cap).astype(np.uint16)
        self.seen_lo = lo if self.seen_lo is None else np.minimum(self.seen_lo, lo)
        self.seen_hi = hi if self.seen_hi is None else np.maximum(self.seen_hi, hi)
        self.frames_integrated += 1
        return True

    def mark_collision(self, xy_world: np.ndarray, radius_m: float) -> None:
        """Mark a disc of cells around ``xy_world`` as blocked (a move into it failed)."""
        c = self.world_to_cell(xy_world)
        r = math.ceil(radius_m / self.resolution_m)
        iy, ix = np.mgrid[-r : r + 1, -r : r + 1]
        disc = (iy**2 + ix**2) * self.resolution_m**2 <= radius_m**2
        cells = np.stack([iy[disc] + c[0], ix[disc] + c[1]], axis=1)
        cells = cells[self.inside(cells)]
        self.collision[cells[:, 0], cells[:, 1]] = True

    # --- stats ----------------------------------------------------------------------------------

    def free_area_m2(self) -> float:
        return float(self.free.sum()) * self.resolution_m**2

    def seen_area_m2(self) -> float:
        return float(self.seen.sum()) * self.resolution_m**2

    # --- persistence ----------------------------------------------------------------------------

    def save(self, path: Path) -> Path:
        """Write ``explore_map.npz``-style file (atomic): layers, origin, resolution, floor."""
        import io
        import json
        from dataclasses import asdict

        from splatr_data.io import atomic_write_bytes

        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            format_version=np.int64(MAP_FORMAT_VERSION),
            origin_xy=self.origin_xy,
            resolution_m=np.float64(self.resolution_m),
            floor_z=np.float64(np.nan if self.floor_z is None else self.floor_z),
            camera_height_m=np.float64(
                np.nan if self.camera_height_m is None else self.camera_height_m
            ),
            free_hits=self.free_hits,
            obstacle_hits=self.obstacle_hits,
            seen_hits=self.seen_hits,
            collision=self.collision,
            free=self.free,
            obstacle=self.obstacle,
            seen=self.seen,
            config_json=np.array(json.dumps(asdict(self.config))),
        )
        path = Path(path)
        atomic_write_bytes(path, buf.getvalue())
        return path

    @classmethod
    def load(cls, path: Path) -> OccupancyMap:
        """Read a map written by :meth:`save`."""
        import json
        import zipfile

        path = Path(path)
        if not path.exists():
            raise NotFoundError("exploration map not found", path)
        try:
            with np.load(path, allow_pickle=False) as z:
                version = int(z["format_version"])
                if version > MAP_FORMAT_VERSION:
                    raise FormatVersionError(
                        f"map format {version} is newer than this splatr reads "
                        f"({MAP_FORMAT_VERSION}); upgrade splatr",
                        path,
                    )
                cfg_d = json.loads(str(z["config_json"]))
                config = MapConfig(**cfg_d)
                free_hits = z["free_hits"]
                m = cls(config, z["origin_xy"], free_hits.shape)
                m.floor_z = None if np.isnan(z["floor_z"]) else float(z["floor_z"])
                ch = float(z["camera_height_m"])
                m.camera_height_m = None if np.isnan(ch) else ch
                m.free_hits[...] = free_hits
                m.obstacle_hits[...] = z["obstacle_hits"]
                m.seen_hits[...] = z["seen_hits"]
                m.collision[...] = z["collision"]
                m.recompute_bbox()
        except (KeyError, ValueError, zipfile.BadZipFile, OSError) as exc:
            raise CorruptFileError(f"not a splatr exploration map ({exc})", path) from exc
        return m
