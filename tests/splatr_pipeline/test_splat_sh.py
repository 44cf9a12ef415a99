"""Spherical-harmonics colour: the basis is orthonormal-consistent, PLY order round-trips, every
backend renders the same view-dependent colour, and training with SH fits a view-dependent scene."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from splatr_pipeline.splat import sh
from splatr_pipeline.splat.ply import read_ply, write_ply
from splatr_pipeline.splat.train import (
    arrays_from_params,
    params_from_arrays,
    render,
    sh_degree_of,
)

from .test_splat_ply import random_gaussians


def test_addition_theorem_and_low_orders():
    """Σ_m Y_lm(d)² = (2l+1)/4π for every direction (fails on any wrong constant or sign-free
    typo), the basis is ±z-symmetric as the formulas say, and band 1 is (−y, z, −x)·C1."""
    d = torch.nn.functional.normalize(torch.randn(500, 3, dtype=torch.float64), dim=1)
    b = sh.basis(3, d)
    assert b.shape == (500, 16)
    for band in range(4):
        s = (b[:, band**2 : (band + 1) ** 2] ** 2).sum(1)
        assert torch.allclose(s, torch.full_like(s, (2 * band + 1) / (4 * math.pi)), atol=1e-12)
    # orthonormal on the sphere: Monte Carlo Gram matrix ≈ identity / (4π) · 4π
    dirs = torch.nn.functional.normalize(torch.randn(400_000, 3, dtype=torch.float64), dim=1)
    bb = sh.basis(3, dirs)
    gram = bb.T @ bb * (4 * math.pi / len(dirs))
    assert float((gram - torch.eye(16, dtype=torch.float64)).abs().max()) < 0.03
    x = torch.tensor([[0.0, 0.0, 2.0], [0.0, 3.0, 0.0], [1.0, 0.0, 0.0]], dtype=torch.float64)
    b1 = sh.basis(1, x)[:, 1:]
    assert torch.allclose(b1, sh.C1 * torch.tensor([[0, 1, 0], [-1, 0, 0], [0, 0, -1.0]],
                                                   dtype=torch.float64))  # fmt: skip
    with pytest.raises(ValueError):
        sh.degree_of(5)


def _sh_gaussians(n: int, degree: int, seed: int = 0):
    g = random_gaussians(n, seed)
    rng = np.random.default_rng(seed + 1)
    g.f_rest = (rng.normal(size=(n, 3 * (sh.num_bases(degree) - 1))) * 0.3).astype(np.float32)
    return g


def test_ply_order_round_trip_and_degree(tmp_path):
    g = _sh_gaussians(50, 2)
    params = params_from_arrays(g, "cpu")
    assert sh_degree_of(params) == 2 and tuple(params["shN"].shape) == (50, 8, 3)
    # channel-major PLY: f_rest_0..7 are red's 8 coefficients
    assert np.array_equal(params["shN"].detach().numpy()[:, :, 0], g.f_rest[:, :8])
    back = arrays_from_params(params)
    assert np.array_equal(back.f_rest, g.f_rest)
    write_ply(tmp_path / "s.ply", back)
    assert np.array_equal(read_ply(tmp_path / "s.ply").f_rest, g.f_rest)


def test_view_dependent_colour_same_on_every_cpu_backend():
    from splatr_pipeline.splat.rasterize_cpu import has_numba

    g = _sh_gaussians(400, 3)
    params = params_from_arrays(g, "cpu")
    K = torch.tensor([[40.0, 0, 40], [0, 40.0, 30], [0, 0, 1]]).expand(2, 3, 3)
    vm = torch.eye(4).repeat(2, 1, 1)
    vm[1, 0, 3] = 0.4  # a second camera, shifted: directions differ, so colours differ
    with torch.no_grad():
        rgb_sh, _, alpha, _ = render(params, vm, K, 80, 60, "torch")
        rgb_dc, *_ = render(params, vm, K, 80, 60, "torch", sh_degree=0)
        # the per-camera colours the torch path used, checked against a direct evaluation
        coeffs = torch.cat([params["sh0"][:, None], params["shN"]], 1)
        cols = sh.view_colors(coeffs, params["means"], vm, 3)
        d = params["means"][0] - torch.linalg.inv(vm[1])[:3, 3]
        direct = (sh.basis(3, d[None])[0][:, None] * coeffs[0]).sum(0) + 0.5
        assert torch.allclose(cols[1, 0], direct.clamp_min(0), atol=1e-6)
        if has_numba():
            rgb_nb, *_ = render(params, vm, K, 80, 60, "numba")
            assert float((rgb_nb - rgb_sh).abs().max()) < 1e-4
    m = alpha > 0.5
    assert float((rgb_sh - rgb_dc).abs()[m].mean()) > 0.02


def test_training_with_sh_fits_a_view_dependent_scene():
    """A scene whose colour depends on the viewing direction: SH degree 1 fits it better than DC."""
    from splatr_pipeline.splat.pointcloud import fuse_frames
    from splatr_pipeline.splat.synthetic import synthetic_views
    from splatr_pipeline.splat.train import preset, train_splat, views_from_arrays

    rgb, dep, T, K = synthetic_views(2, 4, 40, seed=1)
    # tint every frame by its camera's heading: a view-dependent appearance of static geometry
    fwd = T[:, :3, 2]
    tint = (0.5 + 0.5 * fwd[:, :1]).astype(np.float32)  # x component of the viewing direction
    rgb_vd = np.clip(rgb.astype(np.float32) * (0.7 + 0.6 * tint[:, None, None]), 0, 255)
    rgb_vd = rgb_vd.astype(np.uint8)
    pts, cols, _ = fuse_frames(zip(rgb_vd, dep, T), K, use_open3d=False)
    views = views_from_arrays(rgb_vd, dep, T, K.K)
    out = {}
    for degree in (0, 1):
        cfg = preset("tiny", steps=40, width=40, sh_degree=degree, sh_every=0, lr_sh_rest=1e-2)
        out[degree] = train_splat(pts, cols, views, cfg).metrics
    assert out[1]["sh_degree"] == 1
    assert out[1]["train_psnr_db"] > out[0]["train_psnr_db"] + 0.3


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_sh_colour_matches_gsplat_cuda():
    from splatr_pipeline.splat.rasterize import has_gsplat

    if not has_gsplat(build=True):
        pytest.skip("gsplat does not build here")
    params = params_from_arrays(_sh_gaussians(500, 3), "cuda")
    K = torch.tensor([[40.0, 0, 40], [0, 40.0, 30], [0, 0, 1]], device="cuda").expand(2, 3, 3)
    vm = torch.eye(4, device="cuda").repeat(2, 1, 1)
    vm[1, 0, 3] = 0.4
    with torch.no_grad():
        ours = render(params, vm, K, 80, 60, "torch")
        theirs = render(params, vm, K, 80, 60, "gsplat")
    for a, b in zip(ours[:3], theirs[:3]):
        assert float((a - b).abs().max()) < 1e-3
