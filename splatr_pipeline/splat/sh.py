"""Real spherical harmonics for view-dependent splat colour (degrees 0–3, Inria 3DGS convention).

A Gaussian's colour seen from a camera is ``max(0.5 + Σ_k c_k · Y_k(d), 0)`` with ``d`` the unit
direction from the camera centre to the Gaussian (world frame) and ``c_k`` its coefficients:
``K = (degree + 1)²`` per colour channel, the DC term first. The basis, its signs and order are
those of the 3DGS PLY format (so exported splats look the same in common viewers) and of
gsplat's ``spherical_harmonics``; the torch path here lets every backend render them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from torch import Tensor

C0 = 0.28209479177387814
C1 = 0.4886025119029199
C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
      0.5462742152960396)  # fmt: skip
C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
      -0.4570457994644658, 1.445305721320277, -0.5900435899266435)  # fmt: skip
MAX_DEGREE = 3


def num_bases(degree: int) -> int:
    """Coefficients per channel for ``degree``: 1, 4, 9, 16."""
    return (degree + 1) ** 2


def degree_of(n_bases: int) -> int:
    """The SH degree whose basis count is ``n_bases`` (1, 4, 9 or 16)."""
    d = round(math.sqrt(n_bases)) - 1
    if num_bases(d) != n_bases or not 0 <= d <= MAX_DEGREE:
        raise ValueError(f"{n_bases} is not an SH basis count (1, 4, 9 or 16)")
    return d


def basis(degree: int, dirs: Tensor) -> Tensor:
    """The real SH basis ``[..., (degree+1)²]`` at directions ``dirs [..., 3]`` (normalised here)."""
    import torch

    if not 0 <= degree <= MAX_DEGREE:
        raise ValueError(f"SH degree must be 0..{MAX_DEGREE}, got {degree}")
    d = dirs / dirs.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    x, y, z = d.unbind(-1)
    out = [torch.full_like(x, C0)]
    if degree >= 1:
        out += [-C1 * y, C1 * z, -C1 * x]
    if degree >= 2:
        xx, yy, zz = x * x, y * y, z * z
        out += [C2[0] * x * y, C2[1] * y * z, C2[2] * (2 * zz - xx - yy), C2[3] * x * z,
                C2[4] * (xx - yy)]  # fmt: skip
    if degree >= 3:
        out += [
            C3[0] * y * (3 * xx - yy),
            C3[1] * x * y * z,
            C3[2] * y * (4 * zz - xx - yy),
            C3[3] * z * (2 * zz - 3 * xx - 3 * yy),
            C3[4] * x * (4 * zz - xx - yy),
            C3[5] * z * (xx - yy),
            C3[6] * x * (xx - 3 * yy),
        ]
    return torch.stack(out, dim=-1)


def view_colors(coeffs: Tensor, means: Tensor, viewmats: Tensor, degree: int) -> Tensor:
    """Colours ``[C, N, 3]`` (≥ 0) of Gaussians seen from each camera.

    ``coeffs [N, K, 3]`` (DC first, only the first ``(degree+1)²`` used), ``means [N, 3]`` world
    metres, ``viewmats [C, 4, 4]`` world-to-camera.
    """
    import torch

    k = num_bases(degree)
    if coeffs.shape[1] < k:
        raise ValueError(f"degree {degree} needs {k} SH coefficients, got {coeffs.shape[1]}")
    campos = torch.linalg.inv(viewmats)[:, :3, 3]  # [C, 3]
    dirs = means[None] - campos[:, None]  # [C, N, 3]
    b = basis(degree, dirs)  # [C, N, k]
    return torch.clamp_min(torch.einsum("cnk,nkd->cnd", b, coeffs[:, :k]) + 0.5, 0.0)
