"""Weight-free region descriptors (geometric profile): colour histograms as unit vectors.

The histogram is taken in HSV over the region's pixels and stored as sqrt(p) / ||sqrt(p)||, so the
cosine of two descriptors is the Bhattacharyya coefficient of the histograms — the same cosine
rule the foundation profile applies to CLIP embeddings.
"""

from __future__ import annotations

import numpy as np


def colour_histogram(rgb: np.ndarray, mask: np.ndarray, bins: tuple[int, int, int]) -> np.ndarray:
    """Unit-norm sqrt-HSV histogram float32 [prod(bins)] of the masked pixels of uint8 ``rgb``.

    Hue bins are spread over saturated pixels only; near-grey pixels (S < 0.15) go to a hue-free
    share so that hue noise of dark or grey surfaces does not scatter them.
    """
    import cv2

    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL).astype(np.float32) / 255.0
    px = hsv[mask]
    nh, ns, nv = bins
    hist = np.zeros((nh, ns, nv), dtype=np.float64)
    if len(px):
        h = np.minimum((px[:, 0] * nh).astype(int), nh - 1)
        s = np.minimum((px[:, 1] * ns).astype(int), ns - 1)
        v = np.minimum((px[:, 2] * nv).astype(int), nv - 1)
        grey = px[:, 1] < 0.15
        h = np.where(grey, 0, h)
        np.add.at(hist, (h, s, v), 1.0)
    p = hist.reshape(-1)
    if p.sum() == 0:
        p[:] = 1.0
    q = np.sqrt(p / p.sum())
    return (q / np.linalg.norm(q)).astype(np.float32)


def cosine_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cosine similarity [len(a), len(b)] of row vectors."""
    a = np.asarray(a, dtype=np.float32).reshape(len(a), -1)
    b = np.asarray(b, dtype=np.float32).reshape(len(b), -1)
    an = a / np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-8)
    bn = b / np.maximum(np.linalg.norm(b, axis=1, keepdims=True), 1e-8)
    return an @ bn.T
