"""Pure numpy drawing helpers for report figures (no OpenCV needed)."""

from __future__ import annotations

import numpy as np

PALETTE = np.array(
    [
        [230, 25, 75],
        [60, 180, 75],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
        [0, 128, 128],
    ],
    dtype=np.uint8,
)


def color(i: int) -> tuple[int, int, int]:
    c = PALETTE[int(i) % len(PALETTE)]
    return int(c[0]), int(c[1]), int(c[2])


def to_rgb(image: np.ndarray) -> np.ndarray:
    """uint8 HxWx3 copy of an image (grey, RGBA and float [0, 1] accepted)."""
    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        arr = (np.clip(arr.astype(np.float64), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if arr.ndim == 2:
        arr = np.repeat(arr[..., None], 3, axis=2)
    return np.ascontiguousarray(arr[..., :3]).copy()


def colorize(
    values: np.ndarray, vmin: float | None = None, vmax: float | None = None
) -> np.ndarray:
    """A scalar field (e.g. depth in metres or a similarity) as a blue→yellow uint8 image.

    Non-finite values and, for depth, zeros are drawn black.
    """
    v = np.asarray(values, dtype=np.float64)
    valid = np.isfinite(v)
    if not valid.any():
        return np.zeros((*v.shape, 3), np.uint8)
    lo = float(np.min(v[valid])) if vmin is None else vmin
    hi = float(np.max(v[valid])) if vmax is None else vmax
    t = np.clip((np.where(valid, v, lo) - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    # a compact viridis-like ramp: dark blue -> teal -> yellow
    stops = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]])
    x = t * (len(stops) - 1)
    i0 = np.clip(np.floor(x).astype(int), 0, len(stops) - 2)
    f = (x - i0)[..., None]
    out = stops[i0] * (1 - f) + stops[i0 + 1] * f
    out[~valid] = 0
    return out.astype(np.uint8)


def overlay_mask(
    image: np.ndarray, mask: np.ndarray, rgb: tuple[int, int, int], alpha: float = 0.5
) -> np.ndarray:
    """Blend ``rgb`` into ``image`` where ``mask`` is true (mask resized by nearest if needed)."""
    out = to_rgb(image)
    m = resize_nearest(np.asarray(mask).astype(bool), out.shape[0], out.shape[1])
    col = np.array(rgb, dtype=np.float64)
    out[m] = (out[m] * (1 - alpha) + col * alpha).astype(np.uint8)
    return out


def resize_nearest(arr: np.ndarray, height: int, width: int) -> np.ndarray:
    """Nearest-neighbour resize of a 2D (or HxWxC) array."""
    h, w = arr.shape[:2]
    if (h, w) == (height, width):
        return arr
    rows = np.minimum((np.arange(height) * h / height).astype(int), h - 1)
    cols = np.minimum((np.arange(width) * w / width).astype(int), w - 1)
    return arr[rows][:, cols]


def draw_box(
    image: np.ndarray,
    box_uv: tuple[float, float, float, float],
    rgb: tuple[int, int, int],
    thickness: int = 2,
) -> np.ndarray:
    """Draw a box given as normalised (u0, v0, u1, v1) in [0, 1] (in place; returns image)."""
    h, w = image.shape[:2]
    u0, v0, u1, v1 = box_uv
    x0, x1 = sorted((round(u0 * (w - 1)), round(u1 * (w - 1))))
    y0, y1 = sorted((round(v0 * (h - 1)), round(v1 * (h - 1))))
    x0, x1 = np.clip([x0, x1], 0, w - 1)
    y0, y1 = np.clip([y0, y1], 0, h - 1)
    t = thickness
    image[y0 : y0 + t, x0 : x1 + 1] = rgb
    image[max(y1 - t + 1, 0) : y1 + 1, x0 : x1 + 1] = rgb
    image[y0 : y1 + 1, x0 : x0 + t] = rgb
    image[y0 : y1 + 1, max(x1 - t + 1, 0) : x1 + 1] = rgb
    return image


def draw_marker(
    image: np.ndarray, uv: tuple[float, float], rgb: tuple[int, int, int], radius: int = 4
) -> np.ndarray:
    """Draw a filled square marker at normalised pixel (u, v) (in place; returns image)."""
    h, w = image.shape[:2]
    x = round(float(uv[0]) * (w - 1))
    y = round(float(uv[1]) * (h - 1))
    if not (0 <= x < w and 0 <= y < h):
        return image
    image[max(y - radius, 0) : y + radius + 1, max(x - radius, 0) : x + radius + 1] = rgb
    image[max(y - radius + 2, 0) : y + radius - 1, max(x - radius + 2, 0) : x + radius - 1] = (
        255,
        255,
        255,
    )
    return image


def hstack(images: list[np.ndarray], gap: int = 4) -> np.ndarray:
    """Images side by side (resized to the first one's height), white gaps between."""
    if not images:
        raise ValueError("hstack needs at least one image")
    ims = [to_rgb(i) for i in images]
    h = ims[0].shape[0]
    ims = [resize_nearest(i, h, max(1, round(i.shape[1] * h / i.shape[0]))) for i in ims]
    sep = np.full((h, gap, 3), 255, np.uint8)
    out: list[np.ndarray] = []
    for i, im in enumerate(ims):
        if i:
            out.append(sep)
        out.append(im)
    return np.concatenate(out, axis=1)
