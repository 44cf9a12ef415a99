"""Oriented 3D boxes and rotations: the geometry behind the RoomR metrics.

Pure functions on numpy arrays, in any right-handed metric frame (splatr's world is z-up,
metres). Boxes are given as their 8 corners in any order, as simulators report them; they are
fitted once into an :class:`OrientedBox` (centre, orthonormal axes, half extents).

IoU comes two ways: :func:`iou_exact` intersects the two boxes as convex polytopes (the vertices
of the intersection are the corners of each box inside the other plus the crossings of each box's
edges with the other's faces; their convex hull is the intersection), and :func:`iou_sampled`
is the estimate the official ai2thor-rearrangement code uses (n^3 cell-centred points of the
second box, the share that falls inside the first).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from splatr_data.errors import SplatrError


class GeometryError(SplatrError, ValueError):
    """A box or rotation is degenerate (e.g. corners that do not span a 3D box)."""


# corner k of a box has local signs (bit0 -> x, bit1 -> y, bit2 -> z)
_SIGNS = np.array([[1 if k & 1 else -1, 1 if k & 2 else -1, 1 if k & 4 else -1] for k in range(8)])
# the 12 edges join corners that differ in one bit
_EDGES = np.array([(a, a | (1 << b)) for a in range(8) for b in range(3) if not a & (1 << b)])


@dataclass(frozen=True)
class OrientedBox:
    """A box: ``center`` [3], ``axes`` [3, 3] (columns: unit axes, det +1), ``half_extents`` [3]."""

    center: np.ndarray
    axes: np.ndarray
    half_extents: np.ndarray

    @classmethod
    def from_corners(cls, corners: np.ndarray, *, rel_tol: float = 1e-3) -> OrientedBox:
        """Fit a box to its 8 corners, given in any order.

        The three edges at corner 0 are the triple of difference vectors whose subset sums
        reproduce all 8 corners best; raises :class:`GeometryError` if no triple does (within
        ``rel_tol`` of the box diagonal) or if an edge is shorter than 1e-8 m.
        """
        c = np.asarray(corners, dtype=np.float64).reshape(-1, 3)
        if c.shape != (8, 3) or not np.all(np.isfinite(c)):
            raise GeometryError(f"a box needs 8 finite corners, got shape {c.shape}")
        diffs = c[1:] - c[0]
        diag = float(np.linalg.norm(c.max(0) - c.min(0)))
        if diag < 1e-8:
            raise GeometryError("box corners coincide")
        best_err, best = math.inf, None
        for i, j, k in itertools.combinations(range(7), 3):
            edges = diffs[[i, j, k]]  # [3, 3] rows
            pred = c[0] + ((_SIGNS + 1) // 2) @ edges  # [8, 3]
            dist = np.linalg.norm(pred[:, None, :] - c[None, :, :], axis=-1)
            err = float(dist.min(axis=1).max())
            if err < best_err:
                best_err, best = err, edges
        assert best is not None
        lengths = np.linalg.norm(best, axis=1)
        if best_err > rel_tol * diag or lengths.min() < 1e-8:
            raise GeometryError(f"corners do not form a box (fit error {best_err:.3g} m)")
        # nearest rotation to the edge directions (polar decomposition); keep det +1
        u, _, vt = np.linalg.svd((best / lengths[:, None]).T)
        axes = u @ vt
        if np.linalg.det(axes) < 0:
            axes[:, 2] *= -1
        center = c.mean(axis=0)
        half = np.abs((c - center) @ axes).max(axis=0)
        return cls(center=center, axes=axes, half_extents=half)

    @property
    def volume(self) -> float:
        return float(np.prod(2.0 * self.half_extents))

    def corners(self) -> np.ndarray:
        """The 8 corners [8, 3]; corner k has local signs given by the bits of k."""
        return self.center + (_SIGNS * self.half_extents) @ self.axes.T

    def local(self, points: np.ndarray) -> np.ndarray:
        """Coordinates of ``points`` [N, 3] in the box frame (origin at the centre)."""
        return (np.asarray(points, dtype=np.float64) - self.center) @ self.axes

    def contains(self, points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Whether each point [N, 3] lies inside the box grown by ``tol`` metres."""
        return np.all(np.abs(self.local(points)) <= self.half_extents + tol, axis=-1)


def as_box(box: OrientedBox | np.ndarray) -> OrientedBox:
    return box if isinstance(box, OrientedBox) else OrientedBox.from_corners(box)


def _edge_face_crossings(a: OrientedBox, b: OrientedBox, tol: float) -> np.ndarray:
    """Points where the edges of ``a`` cross the faces of ``b`` (inside ``b``'s face)."""
    ca = b.local(a.corners())  # a's corners in b's frame
    p0, p1 = ca[_EDGES[:, 0]], ca[_EDGES[:, 1]]  # [12, 3]
    d = p1 - p0
    out = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            plane = sign * b.half_extents[axis]
            denom = d[:, axis]
            ok = np.abs(denom) > 1e-15
            t = np.where(ok, (plane - p0[:, axis]) / np.where(ok, denom, 1.0), -1.0)
            hit = ok & (t >= 0.0) & (t <= 1.0)
            pts = p0[hit] + t[hit, None] * d[hit]
            inside = np.all(np.abs(pts) <= b.half_extents + tol, axis=1)
            out.append(pts[inside])
    local = np.concatenate(out, axis=0) if out else np.zeros((0, 3))
    return b.center + local @ b.axes.T


def intersection_volume(a: OrientedBox | np.ndarray, b: OrientedBox | np.ndarray) -> float:
    """Exact volume (m^3) of the intersection of two oriented boxes."""
    from scipy.spatial import ConvexHull, QhullError

    a, b = as_box(a), as_box(b)
    tol = 1e-9 * max(1.0, float(np.abs(np.concatenate([a.center, b.center])).max()))
    pts = [
        a.corners()[b.contains(a.corners(), tol)],
        b.corners()[a.contains(b.corners(), tol)],
        _edge_face_crossings(a, b, tol),
        _edge_face_crossings(b, a, tol),
    ]
    p = np.concatenate(pts, axis=0)
    if len(p) < 4:
        return 0.0
    p = np.unique(np.round(p, 12), axis=0)
    if len(p) < 4 or np.linalg.matrix_rank(p[1:] - p[0], tol=1e-10) < 3:
        return 0.0  # touching: a face, an edge or a point in common
    try:
        vol = float(ConvexHull(p).volume)
    except QhullError:
        return 0.0
    return min(vol, a.volume, b.volume)


def iou_exact(a: OrientedBox | np.ndarray, b: OrientedBox | np.ndarray) -> float:
    """Intersection over union of two oriented boxes, computed exactly."""
    a, b = as_box(a), as_box(b)
    inter = intersection_volume(a, b)
    union = a.volume + b.volume - inter
    return inter / union if union > 0 else 0.0


def uniform_cell_centres(n: int) -> np.ndarray:
    """The n^3 centres of a regular n x n x n grid of cells of the unit cube, [n^3, 3] in [0, 1]."""
    t = (np.arange(n) + 0.5) / n
    return np.stack(np.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)


def iou_sampled(
    a: OrientedBox | np.ndarray, b: OrientedBox | np.ndarray, n: int = 13, tol_m: float = 1e-3
) -> float:
    """IoU estimated as the official code does: the share of ``b``'s n^3 cell centres inside
    ``a`` (grown by ``tol_m``) times ``b``'s volume is the intersection. Not symmetric."""
    a, b = as_box(a), as_box(b)
    pts = b.center + ((uniform_cell_centres(n) * 2.0 - 1.0) * b.half_extents) @ b.axes.T
    share = float(a.contains(pts, tol_m).mean())
    inter = b.volume * share
    union = a.volume + b.volume - inter
    return inter / union if union > 0 else 0.0


def min_corner_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance (m) between any corner of box ``a`` [8, 3] and any corner of ``b``."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1).min())


# --- rotations -------------------------------------------------------------------------------


def quat_multiply_wxyz(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of quaternions (w, x, y, z): the rotation b, then a."""
    w1, x1, y1, z1 = np.asarray(a, dtype=np.float64)
    w2, x2, y2, z2 = np.asarray(b, dtype=np.float64)
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_to_rotation_vector(q: np.ndarray) -> np.ndarray:
    """Axis times angle (radians, angle in [0, pi]) of a quaternion (w, x, y, z)."""
    q = np.asarray(q, dtype=np.float64)
    n = float(np.linalg.norm(q))
    if n < 1e-12:
        raise GeometryError("zero quaternion")
    q = q / n
    if q[0] < 0:
        q = -q
    v = q[1:]
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return 2.0 * v  # small-angle limit
    return v / s * (2.0 * math.atan2(s, q[0]))


def _relative_quat(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """The quaternion of R_a R_b^T."""
    qb = np.asarray(q_b, dtype=np.float64) * np.array([1.0, -1.0, -1.0, -1.0])
    return quat_multiply_wxyz(np.asarray(q_a, dtype=np.float64), qb / np.linalg.norm(qb))


def geodesic_angle_deg(q_a: np.ndarray, q_b: np.ndarray) -> float:
    """The angle (degrees, in [0, 180]) of the rotation taking orientation ``q_b`` to ``q_a``."""
    return math.degrees(float(np.linalg.norm(quat_to_rotation_vector(_relative_quat(q_a, q_b)))))


def official_rotation_distance_deg(q_a: np.ndarray, q_b: np.ndarray) -> float:
    """The rotation "angle" the challenge's pose comparison uses (allenact's
    ``angle_between_rotations``): the L1 norm of the rotation vector of R_a R_b^T, times
    180 / (2 pi). About one principal axis this is half the true angle in degrees. The value
    is the same in Unity's frame and in splatr's (the frame change permutes the axes)."""
    rel = quat_to_rotation_vector(_relative_quat(q_a, q_b))
    return float(np.abs(rel).sum() * 180.0 / (2.0 * math.pi))
