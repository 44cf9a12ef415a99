"""Masks: PNG bytes for tables, box-prompted GrabCut refinement (geometric profile), and the
pixel an agent should act at (the most central pixel of a mask).
"""

from __future__ import annotations

import io

import numpy as np
from scipy import ndimage


def mask_to_png(mask: np.ndarray) -> bytes:
    """A boolean [H, W] mask as 1-bit PNG bytes."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.asarray(mask, dtype=bool)).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def png_to_mask(data: bytes) -> np.ndarray:
    """Inverse of :func:`mask_to_png` → bool [H, W]."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("1"), dtype=bool)


def expand_box(
    bbox_px: tuple[int, int, int, int], margin_px: int, width: int, height: int
) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) grown by ``margin_px`` on every side and clipped to the image."""
    x0, y0, x1, y1 = bbox_px
    return (
        max(0, x0 - margin_px),
        max(0, y0 - margin_px),
        min(width, x1 + margin_px),
        min(height, y1 + margin_px),
    )


def central_pixel(mask: np.ndarray) -> tuple[float, float]:
    """(u, v) in [0, 1] of the mask pixel farthest from the mask's border (pixel centre).

    Raises ValueError on an empty mask.
    """
    if not mask.any():
        raise ValueError("empty mask")
    dist = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
    v, u = np.unravel_index(int(np.argmax(dist)), dist.shape)
    h, w = mask.shape
    return (float((u + 0.5) / w), float((v + 0.5) / h))


def grabcut_refine(
    rgb: np.ndarray,
    prior: np.ndarray,
    bbox_px: tuple[int, int, int, int],
    *,
    margin_px: int = 2,
    iters: int = 3,
    min_keep: float = 0.3,
) -> np.ndarray:
    """Refine ``prior`` (bool [H, W]) with OpenCV GrabCut seeded by the box ±``margin_px``.

    Pixels outside the box are background, the prior is probable foreground, the rest of the box
    probable background. GrabCut's result is kept only if it retains at least ``min_keep`` of the
    prior (a small or textureless crop can collapse); otherwise the prior is returned.
    """
    import cv2

    h, w = prior.shape
    x0, y0, x1, y1 = expand_box(bbox_px, margin_px, w, h)
    gc = np.full((h, w), cv2.GC_BGD, dtype=np.uint8)
    gc[y0:y1, x0:x1] = cv2.GC_PR_BGD
    gc[prior] = cv2.GC_PR_FGD
    inner = ndimage.binary_erosion(prior, iterations=2)
    gc[inner] = cv2.GC_FGD
    if not (gc == cv2.GC_PR_BGD).any() and not (gc == cv2.GC_BGD).any():
        return prior.copy()
    bgd = np.zeros((1, 65), np.float64)
    fgd = np.zeros((1, 65), np.float64)
    bgr = np.ascontiguousarray(rgb[..., ::-1])
    try:
        cv2.grabCut(bgr, gc, None, bgd, fgd, iters, cv2.GC_INIT_WITH_MASK)
    except cv2.error:
        return prior.copy()
    out = (gc == cv2.GC_FGD) | (gc == cv2.GC_PR_FGD)
    if (out & prior).sum() < min_keep * prior.sum():
        return prior.copy()
    # keep the component holding most of the prior
    labels, n = ndimage.label(out)
    if n > 1:
        counts = ndimage.sum(prior, labels, index=range(1, n + 1))
        out = labels == (1 + int(np.argmax(counts)))
    return out
