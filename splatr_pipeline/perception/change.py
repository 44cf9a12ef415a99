"""Change detection as pure array functions: per-patch similarity maps or per-pixel depth and
colour residuals in, regions (connected components with a side) out.

Images are [H, W] or [H, W, 3] in pixel units of the recorded frame; depth in metres along the
optical axis (0 = invalid). ``residual_m = observed - rendered``: negative where the observed
surface is nearer than the goal (something is there now: side "current"), positive where it is
farther (something was there in the goal: side "goal").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

SIDES = ("current", "goal")
FOUR_CONNECTED = ndimage.generate_binary_structure(2, 1)


@dataclass
class Region:
    """One changed region of one frame. ``bbox_px`` is (x0, y0, x1, y1), x1/y1 exclusive."""

    frame: int
    side: str
    mask: np.ndarray  # bool [H, W]
    bbox_px: tuple[int, int, int, int]
    score: float  # strength of the change in [0, 1]
    area_px: int
    median_residual_m: float


def rgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """uint8 sRGB [H, W, 3] → CIELAB float32 (L in [0, 100]), D65."""
    import cv2

    return cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2Lab)


def geometric_change_maps(
    obs_rgb: np.ndarray,
    obs_depth_m: np.ndarray,
    goal_rgb: np.ndarray,
    goal_depth_m: np.ndarray,
    goal_alpha: np.ndarray,
    *,
    min_alpha: float = 0.6,
    blur_sigma_px: float = 0.8,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel ``(residual_m, delta_e, valid)`` of an observed frame against its goal render.

    ``valid`` is where both depths are positive and the splat covers the pixel
    (alpha >= ``min_alpha``); residual and ΔE are 0 elsewhere. Both images are blurred by
    ``blur_sigma_px`` before the colour difference so sub-pixel misalignment counts less.
    """
    valid = (obs_depth_m > 0) & (goal_depth_m > 0) & (goal_alpha >= min_alpha)
    valid &= np.isfinite(obs_depth_m) & np.isfinite(goal_depth_m)
    residual = np.where(valid, obs_depth_m - goal_depth_m, 0.0).astype(np.float32)
    a, b = obs_rgb, goal_rgb
    if blur_sigma_px > 0:
        a = ndimage.gaussian_filter(a.astype(np.float32), (blur_sigma_px, blur_sigma_px, 0))
        b = ndimage.gaussian_filter(b.astype(np.float32), (blur_sigma_px, blur_sigma_px, 0))
    lab_a = rgb_to_lab(np.clip(a, 0, 255))
    lab_b = rgb_to_lab(np.clip(b, 0, 255))
    delta_e = np.where(valid, np.linalg.norm(lab_a - lab_b, axis=-1), 0.0).astype(np.float32)
    return residual, delta_e, valid


def geometric_changed_masks(
    residual_m: np.ndarray,
    delta_e: np.ndarray,
    valid: np.ndarray,
    goal_depth_m: np.ndarray,
    *,
    depth_abs_m: float,
    depth_rel: float,
    delta_e_threshold: float,
    align_px: int,
    open_px: int,
) -> dict[str, np.ndarray]:
    """Boolean change masks per side from the geometric maps.

    Misalignment of a pixel or two between a render and an observation makes depth edges look
    like changes, so the observed depth (``goal + residual``) is compared with the range of the
    rendered depth over a (2·``align_px``+1)² neighbourhood: "current" where it is nearer than
    the neighbourhood's nearest by more than thr = abs + rel·depth, "goal" where it is farther
    than its farthest. Where the colour also differs by more than ``delta_e_threshold``, half
    of thr suffices. A binary opening of radius ``open_px`` removes thin bands.
    """
    obs = goal_depth_m + residual_m
    size = 2 * align_px + 1
    g_lo = ndimage.minimum_filter(np.where(valid, goal_depth_m, np.inf), size)
    g_hi = ndimage.maximum_filter(np.where(valid, goal_depth_m, -np.inf), size)
    thr = depth_abs_m + depth_rel * goal_depth_m
    thr = np.where(delta_e > delta_e_threshold, 0.5 * thr, thr)
    out = {
        "current": valid & (obs < g_lo - thr),
        "goal": valid & (obs > g_hi + thr),
    }
    if open_px > 0:
        st = ndimage.iterate_structure(FOUR_CONNECTED, open_px)
        out = {k: ndimage.binary_opening(v, structure=st) for k, v in out.items()}
    return out


CLOUD_USES = ("off", "or", "only")


def combine_masks(
    render: dict[str, np.ndarray], cloud: dict[str, np.ndarray], use: dict[str, str]
) -> dict[str, np.ndarray]:
    """Per side: the render-residual mask, the 3D mask, or their union (see ``CLOUD_USES``).
    A pixel claimed by both sides keeps the 3D test's side."""
    out = {}
    for side in SIDES:
        how = use.get(side, "off")
        if how not in CLOUD_USES:
            raise ValueError(f"cloud use {how!r} for side {side}; expected one of {CLOUD_USES}")
        if how == "off":
            out[side] = render[side]
        elif how == "only":
            out[side] = cloud[side]
        else:
            out[side] = render[side] | cloud[side]
    for side, other in (("current", "goal"), ("goal", "current")):
        if use.get(other, "off") != "off":
            out[side] = out[side] & ~(cloud[other] & ~cloud[side])
    return out


def patch_cosine_similarity(tokens_a: np.ndarray, tokens_b: np.ndarray) -> np.ndarray:
    """Cosine similarity per patch of two token grids [..., gh, gw, D] → [..., gh, gw]."""
    a = tokens_a.astype(np.float32)
    b = tokens_b.astype(np.float32)
    num = (a * b).sum(-1)
    den = np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)
    return (num / np.maximum(den, 1e-8)).astype(np.float32)


def upsample_patch_mask(mask: np.ndarray, height: int, width: int) -> np.ndarray:
    """Nearest-neighbour upsampling of a patch grid mask [gh, gw] to pixels [H, W]."""
    gh, gw = mask.shape
    ys = np.minimum((np.arange(height) * gh) // height, gh - 1)
    xs = np.minimum((np.arange(width) * gw) // width, gw - 1)
    return mask[ys[:, None], xs[None, :]]


def components(mask: np.ndarray) -> list[np.ndarray]:
    """4-connected components of a boolean mask, as boolean masks of the same shape."""
    labels, n = ndimage.label(mask, structure=FOUR_CONNECTED)
    return [labels == i for i in range(1, n + 1)]


def bbox_of(mask: np.ndarray) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of a non-empty boolean mask, x1/y1 exclusive."""
    ys, xs = np.nonzero(mask)
    return int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1


def side_from_depth(
    mask: np.ndarray, obs_depth_m: np.ndarray, goal_depth_m: np.ndarray, min_abs_m: float
) -> tuple[str | None, float]:
    """Side of a region from the median of observed − rendered depth over its valid pixels.

    Returns (None, median) when the median is within ``min_abs_m`` of 0 or no pixel is valid.
    """
    sel = mask & (obs_depth_m > 0) & (goal_depth_m > 0)
    if not sel.any():
        return None, 0.0
    med = float(np.median(obs_depth_m[sel] - goal_depth_m[sel]))
    if abs(med) < min_abs_m:
        return None, med
    return ("current" if med < 0 else "goal"), med


def regions_from_patch_similarity(
    frame: int,
    similarity: np.ndarray,
    obs_depth_m: np.ndarray,
    goal_depth_m: np.ndarray,
    *,
    threshold: float,
    min_bbox_side_px: int,
    min_side_depth_m: float,
) -> list[Region]:
    """Foundation-profile regions: patches with cosine < ``threshold``, 4-connected, in pixels.

    The score of a region is 1 − its mean similarity, clipped to [0, 1].
    """
    h, w = obs_depth_m.shape
    out = []
    for comp in components(similarity < threshold):
        pix = upsample_patch_mask(comp, h, w)
        x0, y0, x1, y1 = bbox_of(pix)
        if min(x1 - x0, y1 - y0) <= min_bbox_side_px:
            continue
        side, med = side_from_depth(pix, obs_depth_m, goal_depth_m, min_side_depth_m)
        if side is None:
            continue
        score = float(np.clip(1.0 - similarity[comp].mean(), 0.0, 1.0))
        out.append(Region(frame, side, pix, (x0, y0, x1, y1), score, int(pix.sum()), med))
    return out


def regions_from_geometric(
    frame: int,
    residual_m: np.ndarray,
    delta_e: np.ndarray,
    valid: np.ndarray,
    goal_depth_m: np.ndarray,
    *,
    depth_abs_m: float,
    depth_rel: float,
    delta_e_threshold: float,
    align_px: int,
    open_px: int,
    min_area_px: int,
    min_bbox_side_px: int,
    max_area_frac: float,
    cloud_masks: dict[str, np.ndarray] | None = None,
    cloud_use: dict[str, str] | None = None,
) -> list[Region]:
    """Geometric-profile regions: signed depth/colour change masks split by side, 4-connected.

    ``cloud_masks`` (from :func:`cloud_changed_masks`) join per side as ``cloud_use[side]``
    says: "off" (render residual only), "or" (either test), "only" (the 3D test replaces the
    render residual on that side).

    The score is the median |residual| over the region relative to the threshold there,
    squashed to [0, 1] (0.5 at the threshold).
    """
    masks = geometric_changed_masks(
        residual_m,
        delta_e,
        valid,
        goal_depth_m,
        depth_abs_m=depth_abs_m,
        depth_rel=depth_rel,
        delta_e_threshold=delta_e_threshold,
        align_px=align_px,
        open_px=open_px,
    )
    if cloud_masks is not None:
        masks = combine_masks(masks, cloud_masks, cloud_use or {})
    h, w = residual_m.shape
    max_area = max_area_frac * h * w
    out = []
    for side in SIDES:
        for comp in components(masks[side]):
            area = int(comp.sum())
            if area < min_area_px or area > max_area:
                continue
            x0, y0, x1, y1 = bbox_of(comp)
            if min(x1 - x0, y1 - y0) <= min_bbox_side_px:
                continue
            res = residual_m[comp]
            thr = depth_abs_m + depth_rel * float(np.median(goal_depth_m[comp]))
            ratio = float(np.median(np.abs(res))) / max(thr, 1e-6)
            score = float(ratio / (1.0 + ratio))
            out.append(
                Region(frame, side, comp, (x0, y0, x1, y1), score, area, float(np.median(res)))
            )
    return out


# --- 3D change test against the goal's own geometry ------------------------------------------


@dataclass
class GoalCloud:
    """The goal state's geometry as world points (m, z up): the walkthrough's fused voxel cloud
    or the splat's Gaussian means, with a KD-tree for nearest-point queries. ``reach_m`` [N] is
    how far each point stands for surface around it (0 for a voxel cloud; a Gaussian's scale);
    ``colors`` [N, 3] in [0, 1] where known (the walkthrough's own pixels)."""

    points: np.ndarray  # float32 [N, 3]
    reach_m: np.ndarray  # float32 [N]
    tree: object  # scipy.spatial.cKDTree
    colors: np.ndarray | None = None

    @classmethod
    def build(
        cls,
        points: np.ndarray,
        reach_m: np.ndarray | None = None,
        colors: np.ndarray | None = None,
    ) -> GoalCloud:
        from scipy.spatial import cKDTree

        pts = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
        reach = np.zeros(len(pts), np.float32) if reach_m is None else np.asarray(reach_m)
        cols = None if colors is None else np.asarray(colors, np.float32).reshape(-1, 3)
        return cls(pts, reach.astype(np.float32), cKDTree(pts), cols)


@dataclass
class CloudMaps:
    """Per-pixel maps of one observed frame against the goal cloud (see
    :func:`cloud_change_maps`); all [H, W]."""

    dist_m: np.ndarray  # observed point → nearest goal point (less its reach), m; 0 = no depth
    cloud_z_m: np.ndarray  # z-buffer of the goal points (holes filled); inf = none projects
    carve_m: np.ndarray  # largest margin of a goal point in front of the observed surface
    carve_rgb: np.ndarray  # uint8 [H, W, 3]: colour of the nearest carved goal point (0: none)

    @property
    def carved(self) -> np.ndarray:
        return self.carve_m > 0


def cloud_change_maps(
    obs_depth_m: np.ndarray,
    intrinsics,
    T_world_cam: np.ndarray,
    cloud: GoalCloud,
    *,
    max_depth_m: float = 6.0,
    align_px: int = 1,
    query_cap_m: float = 0.5,
) -> CloudMaps:
    """Compare one observed depth frame (m along the optical axis, OpenCV camera, pose
    camera-to-world) with the goal cloud, no rendered depth involved.

    - ``dist_m``: distance of each observed pixel's world point to the nearest goal point
      (less that point's reach), capped at ``query_cap_m``.
    - ``cloud_z_m``: nearest camera depth of the goal points per pixel, holes filled by a
      (2·``align_px``+1)² minimum filter.
    - ``carve_m``: per pixel, the largest margin by which a goal point projecting there lies in
      front of the observed surface (the observed depth's minimum over the same neighbourhood,
      so silhouettes do not count): > 0 means the camera now sees through where the goal had
      a surface; ``carve_rgb`` the cloud colour of the nearest such point.
    """
    h, w = obs_depth_m.shape
    K = intrinsics
    T = np.asarray(T_world_cam, dtype=np.float64)
    depth = np.asarray(obs_depth_m, dtype=np.float64)
    ok = (depth > 0) & np.isfinite(depth) & (depth < max_depth_m)
    v, u = np.nonzero(ok)
    z = depth[v, u]
    pc = np.stack([(u + 0.5 - K.cx) / K.fx * z, (v + 0.5 - K.cy) / K.fy * z, z], axis=1)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    d, idx = cloud.tree.query(pw, k=1, distance_upper_bound=query_cap_m, workers=-1)
    found = np.isfinite(d)
    d = np.where(found, d - cloud.reach_m[np.minimum(idx, len(cloud.points) - 1)], query_cap_m)
    dist = np.zeros((h, w), np.float32)
    dist[v, u] = np.maximum(d, 0.0)

    # goal points in this camera
    Tcw = np.linalg.inv(T)
    p = cloud.points.astype(np.float64) @ Tcw[:3, :3].T + Tcw[:3, 3]
    zc = p[:, 2]
    keep = np.nonzero((zc > 0.05) & (zc < max_depth_m))[0]
    p, zc = p[keep], zc[keep]
    uu = np.floor(K.fx * p[:, 0] / zc + K.cx).astype(np.int64)
    vv = np.floor(K.fy * p[:, 1] / zc + K.cy).astype(np.int64)
    inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
    uu, vv, zc, keep = uu[inside], vv[inside], zc[inside], keep[inside]
    flat = vv * w + uu
    zbuf = np.full(h * w, np.inf)
    np.minimum.at(zbuf, flat, zc)
    size = 2 * align_px + 1
    cloud_z = ndimage.minimum_filter(zbuf.reshape(h, w), size).astype(np.float32)

    # observed depth's nearest over the neighbourhood; invalid pixels never carve
    obs_lo = ndimage.minimum_filter(np.where(ok, depth, 0.0), size)
    obs_lo = np.where(ndimage.minimum_filter(ok.astype(np.uint8), size) > 0, obs_lo, 0.0)
    lo = obs_lo.reshape(-1)[flat]
    margin = lo - zc
    sel = (lo > 0) & (margin > 0)
    carve = np.zeros(h * w)
    np.maximum.at(carve, flat[sel], margin[sel])
    carve_rgb = np.zeros((h * w, 3), np.uint8)
    if cloud.colors is not None and sel.any():
        f_s, z_s, k_s = flat[sel], zc[sel], keep[sel]
        order = np.lexsort((z_s, f_s))  # per pixel, nearest carved point first
        f_o = f_s[order]
        first = np.r_[True, f_o[1:] != f_o[:-1]]
        carve_rgb[f_o[first]] = np.clip(cloud.colors[k_s[order][first]] * 255.0, 0, 255)
    return CloudMaps(
        dist, cloud_z, carve.reshape(h, w).astype(np.float32), carve_rgb.reshape(h, w, 3)
    )


def cloud_changed_masks(
    obs_depth_m: np.ndarray,
    maps: CloudMaps,
    *,
    tol_m: float,
    tol_rel: float,
    carve_abs_m: float,
    carve_rel: float,
    close_px: int,
    open_px: int,
    behind_tol_m: float = 0.03,
) -> dict[str, np.ndarray]:
    """Change masks per side from :func:`cloud_change_maps`.

    "current": the observed point is farther than ``tol_m + tol_rel·depth`` from every goal point
    and not behind the goal's own surface on that ray (``cloud_z`` ≥ observed − behind_tol:
    the goal geometry exists there and the new point stands in what was free space).
    "goal": a goal point lies more than ``carve_abs_m + carve_rel·depth`` in front of the
    observed surface (it is gone now); goal points are sparse on screen, so the pixels are
    closed by ``close_px``. Both masks are opened by ``open_px`` afterwards.
    """
    z = obs_depth_m
    dist_m, cloud_z_m, carve_m = maps.dist_m, maps.cloud_z_m, maps.carve_m
    thr = tol_m + tol_rel * z
    cur = (z > 0) & (dist_m > thr) & np.isfinite(cloud_z_m) & (cloud_z_m >= z - behind_tol_m)
    gthr = carve_abs_m + carve_rel * z
    goal = (z > 0) & (carve_m > gthr)
    if close_px > 0:
        goal = ndimage.binary_closing(goal, structure=FOUR_CONNECTED, iterations=close_px)
        goal &= z > 0
    out = {"current": cur, "goal": goal}
    if open_px > 0:
        st = ndimage.iterate_structure(FOUR_CONNECTED, open_px)
        out = {k: ndimage.binary_opening(v, structure=st) for k, v in out.items()}
    return out
