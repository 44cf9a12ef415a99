"""The torch rasterizer against a brute-force reference, and gsplat parity where CUDA exists."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from splatr_data.errors import ConfigError, DeviceError
from splatr_pipeline.splat.rasterize import (
    backend_names,
    has_gsplat,
    rasterization,
    rasterize_dense_reference,
    resolve_backend,
)


def scene(n: int, width: int, height: int, n_cams: int = 2, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g) * 0.5 + torch.tensor([0.0, 0.0, 3.0])
    quats = torch.randn(n, 4, generator=g)
    scales = torch.rand(n, 3, generator=g) * 0.08 + 0.01
    opac = torch.rand(n, generator=g) * 0.9 + 0.05
    cols = torch.rand(n, 3, generator=g)
    f = width / 2 / math.tan(math.radians(45))
    K = torch.tensor([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1.0]])
    vms = torch.eye(4).repeat(n_cams, 1, 1)
    for c in range(1, n_cams):
        a = 0.2 * c
        vms[c, :3, :3] = torch.tensor(
            [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
        )
        vms[c, :3, 3] = torch.tensor([0.2 * c, -0.1, 0.3])
    return [means, quats, scales, opac, cols, vms, K.repeat(n_cams, 1, 1)]


def weighted_loss(rc, ra, seed=1):
    g = torch.Generator().manual_seed(seed)
    w = torch.rand(*rc.shape[:-1], 5, generator=g).to(rc.device)
    return (
        (rc[..., :3] * w[..., :3]).sum()
        + 0.1 * (rc[..., 3] * w[..., 3]).sum()
        + (ra[..., 0] * w[..., 4]).sum()
    )


@pytest.mark.parametrize("compositor", ["pixels", "tiles"])
@pytest.mark.parametrize(("n", "width", "height"), [(120, 40, 30), (60, 17, 33)])
def test_matches_dense_reference(compositor, n, width, height):
    args = scene(n, width, height)
    params = [t.requires_grad_(True) for t in args[:5]]
    rc, ra, meta = rasterization(
        *params, *args[5:], width, height, render_mode="RGB+ED", compositor=compositor
    )
    rd, ad = rasterize_dense_reference(*params, *args[5:], width, height, render_mode="RGB+ED")
    assert rc.shape == (2, height, width, 4) and ra.shape == (2, height, width, 1)
    assert float(ra.detach().max()) > 0.5, (
        "the scene must cover pixels for the test to mean anything"
    )
    covered = ad[..., 0] > 0.05
    assert torch.allclose(rc[..., :3], rd[..., :3], atol=1e-4)
    assert torch.allclose(ra, ad, atol=1e-5)
    assert torch.allclose(rc[..., 3][covered], rd[..., 3][covered], atol=1e-3)
    g1 = torch.autograd.grad(weighted_loss(rc, ra), params)
    g2 = torch.autograd.grad(weighted_loss(rd, ad), params)
    for a, b in zip(g1, g2):
        assert float((a - b).norm() / b.norm()) < 1e-3
    assert meta["radii"].shape == (2, n, 2) and meta["means2d"].shape == (2, n, 2)


def test_rgb_mode_background_and_culling():
    args = scene(80, 32, 24, n_cams=1)
    bg = torch.tensor([[0.2, 0.4, 0.9]])
    rc, ra, _ = rasterization(*args, 32, 24, render_mode="RGB", backgrounds=bg)
    rd, ad = rasterize_dense_reference(*args, 32, 24, render_mode="RGB")
    assert torch.allclose(rc, rd + (1 - ad) * bg[:, None, None, :], atol=1e-4)
    # everything behind the far plane: empty image, background everywhere
    rc, ra, meta = rasterization(*args, 32, 24, far_plane=0.5, backgrounds=bg)
    assert float(ra.max()) == 0.0 and (meta["radii"] == 0).all()
    assert torch.allclose(rc, bg[:, None, None, :].expand_as(rc))


def test_transmittance_cutoff_and_alpha_clamp():
    """A stack of opaque Gaussians: alpha saturates at 1 − 1e-4 level, front colour dominates."""
    n = 6
    means = torch.tensor([[0.0, 0.0, 2.0 + 0.1 * i] for i in range(n)])
    quats = torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1)
    scales = torch.full((n, 3), 0.5)
    opac = torch.ones(n)
    cols = torch.eye(3)[torch.arange(n) % 3]
    K = torch.tensor([[[16.0, 0, 16.5], [0, 16.0, 16.5], [0, 0, 1]]])  # centre pixel on axis
    rc, ra, _ = rasterization(means, quats, scales, opac, cols, torch.eye(4)[None], K, 32, 32)
    centre = rc[0, 16, 16]
    # alpha clamped to 0.999: front Gaussian gives 0.999 red, next one stops the pixel
    assert abs(float(centre[0]) - 0.999) < 1e-4
    assert float(centre[1]) < 1e-3 and float(ra[0, 16, 16, 0]) == pytest.approx(0.999, abs=1e-4)


def test_backend_registry():
    assert {"torch", "gsplat"} <= set(backend_names())
    with pytest.raises(ConfigError):
        rasterization(*scene(4, 8, 8), 8, 8, backend="nope")
    with pytest.raises(ConfigError):
        rasterization(*scene(4, 8, 8), 8, 8, render_mode="XYZ")
    assert resolve_backend("auto", "cpu") == "torch"
    with pytest.raises(DeviceError):
        rasterization(*scene(4, 8, 8), 8, 8, backend="gsplat")


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_gsplat_parity_cuda():
    if not has_gsplat(build=True):
        pytest.skip("gsplat does not build here")
    args = [t.cuda() for t in scene(500, 100, 75)]
    out = {}
    for backend in ("torch", "gsplat"):
        params = [t.clone().requires_grad_(True) for t in args[:5]]
        rc, ra, _ = rasterization(
            *params, *args[5:], 100, 75, render_mode="RGB+ED", backend=backend
        )
        grads = torch.autograd.grad(weighted_loss(rc, ra), params)
        out[backend] = (rc.detach(), ra.detach(), grads)
    (c1, a1, g1), (c2, a2, g2) = out["torch"], out["gsplat"]
    assert float((c1[..., :3] - c2[..., :3]).abs().max()) < 1e-3
    assert float((a1 - a2).abs().max()) < 1e-3
    m = a2[..., 0] > 0.5
    assert float((c1[..., 3] - c2[..., 3]).abs()[m].max()) < 1e-3
    for a, b in zip(g1, g2):
        assert float(torch.nn.functional.cosine_similarity(a.flatten(), b.flatten(), 0)) > 0.99
