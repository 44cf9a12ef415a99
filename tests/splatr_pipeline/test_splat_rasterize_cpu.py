"""The forward-only numba CPU rasterizer against the torch path and the dense reference."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("numba")

from splatr_data.errors import ConfigError
from splatr_pipeline.splat import rasterize_cpu
from splatr_pipeline.splat.ply import GaussianArrays
from splatr_pipeline.splat.rasterize import (
    backend_names,
    rasterization,
    rasterize_dense_reference,
    rasterize_torch,
    resolve_backend,
    resolve_render_backend,
)

TOL = 1e-4


def cameras(n_cams: int, width: int, height: int) -> tuple[torch.Tensor, torch.Tensor]:
    """World-to-camera matrices looking roughly down +z from around the origin, and Ks."""
    vms = torch.eye(4).repeat(n_cams, 1, 1)
    for c in range(1, n_cams):
        a = 0.25 * c * (-1) ** c
        vms[c, :3, :3] = torch.tensor(
            [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
        )
        vms[c, :3, 3] = torch.tensor([0.2 * c, -0.1 * c, 0.3])
    f = width / 2 / math.tan(math.radians(40))
    K = torch.tensor([[f, 0, width / 2 + 0.3], [0, f * 1.05, height / 2 - 0.2], [0, 0, 1.0]])
    return vms, K.repeat(n_cams, 1, 1)


def scene(n: int, width: int, height: int, n_cams: int = 3, seed: int = 0) -> list:
    """Random Gaussians in front of the cameras, plus some behind them and some off-screen."""
    g = torch.Generator().manual_seed(seed)
    means = torch.randn(n, 3, generator=g) * 0.6 + torch.tensor([0.0, 0.0, 3.0])
    k = n // 6
    means[:k, 2] = -torch.rand(k, generator=g) * 2  # behind the camera
    means[k : 2 * k, 0] += 8.0 * torch.sign(torch.randn(k, generator=g))  # off-screen
    quats = torch.randn(n, 4, generator=g)
    scales = torch.rand(n, 3, generator=g) * 0.1 + 0.005
    opac = torch.rand(n, generator=g) * 0.95 + 0.02
    cols = torch.rand(n, 3, generator=g)
    return [means, quats, scales, opac, cols, *cameras(n_cams, width, height)]


def max_diff(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max())


@pytest.mark.parametrize("render_mode", ["RGB", "ED", "RGB+ED", "D", "RGB+D"])
def test_matches_torch_and_dense_reference(render_mode):
    width, height = 37, 29  # three tiles across, two down, both ragged
    args = scene(150, width, height)
    bg = torch.tensor([[0.2, 0.4, 0.9], [1.0, 0.0, 0.5], [0.0, 0.0, 0.0]])
    kw = {"render_mode": render_mode, "near_plane": 0.05}
    rn, an, meta = rasterization(*args, width, height, backend="numba", backgrounds=bg, **kw)
    rt, at, meta_t = rasterize_torch(*args, width, height, backgrounds=bg, **kw)
    rd, ad = rasterize_dense_reference(*args, width, height, **kw)
    n_out = {"RGB": 3, "ED": 1, "D": 1, "RGB+ED": 4, "RGB+D": 4}[render_mode]
    assert rn.shape == (3, height, width, n_out) and an.shape == (3, height, width, 1)
    assert rn.dtype == torch.float32 and an.dtype == torch.float32
    assert float(an.max()) > 0.9 and float(an.min()) < 0.1, "scene must be partly covered"
    assert max_diff(an, at) < TOL and max_diff(an, ad) < TOL
    assert max_diff(rn, rt) < TOL
    # the dense reference has no background: add it the way rasterization() does
    if render_mode.startswith("RGB"):
        rd = rd.clone()
        rd[..., :3] = rd[..., :3] + (1 - ad) * bg[:, None, None, :]
    assert max_diff(rn, rd) < TOL
    # the same Gaussians culled (behind the camera, off-screen, too faint), at the same pixels
    assert torch.equal(meta["radii"] > 0, meta_t["radii"] > 0)
    vis = meta_t["radii"][..., 0] > 0
    assert max_diff(meta["means2d"][vis], meta_t["means2d"][vis]) < 1e-5
    assert not (meta["radii"][0, : len(args[0]) // 6] > 0).any()  # behind camera 0


def test_per_camera_colors_and_opacities():
    width, height = 24, 20
    means, quats, scales, opac, cols, vms, Ks = scene(80, width, height, n_cams=2, seed=3)
    g = torch.Generator().manual_seed(4)
    cols_c = torch.rand(2, len(means), 3, generator=g)
    opac_c = torch.stack([opac, opac.flip(0)])
    args = [means, quats, scales, opac_c, cols_c, vms, Ks]
    rn, an, _ = rasterization(*args, width, height, backend="numba", render_mode="RGB+ED")
    rt, at, _ = rasterize_torch(*args, width, height, render_mode="RGB+ED")
    assert max_diff(rn, rt) < TOL and max_diff(an, at) < TOL


def test_feature_channels_and_tile_size():
    """Colours of any width (not only RGB) and another tile size give the same images."""
    means, quats, scales, opac, _, vms, Ks = scene(90, 30, 22, n_cams=2, seed=5)
    feats = torch.rand(len(means), 5, generator=torch.Generator().manual_seed(6))
    args = [means, quats, scales, opac, feats, vms, Ks]
    rt, at, _ = rasterize_torch(*args, 30, 22, render_mode="RGB+ED")
    for tile_size in (16, 8):
        rn, an, _ = rasterization(*args, 30, 22, backend="numba", render_mode="RGB+ED",
                                  tile_size=tile_size)  # fmt: skip
        assert rn.shape == (2, 22, 30, 6)
        assert max_diff(rn, rt) < TOL and max_diff(an, at) < TOL


def test_transmittance_cutoff_and_alpha_clamp():
    """An opaque stack: the front Gaussian gives 0.999, the next one finishes the pixel."""
    n = 6
    means = torch.tensor([[0.0, 0.0, 2.0 + 0.1 * i] for i in range(n)])
    quats = torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1)
    scales = torch.full((n, 3), 0.5)
    cols = torch.eye(3)[torch.arange(n) % 3]
    K = torch.tensor([[[16.0, 0, 16.5], [0, 16.0, 16.5], [0, 0, 1]]])
    args = [means, quats, scales, torch.ones(n), cols, torch.eye(4)[None], K]
    rn, an, _ = rasterization(*args, 32, 32, backend="numba", render_mode="RGB+ED")
    rt, at, _ = rasterize_torch(*args, 32, 32, render_mode="RGB+ED")
    assert abs(float(rn[0, 16, 16, 0]) - 0.999) < 1e-5 and float(rn[0, 16, 16, 1]) < 1e-3
    assert float(rn[0, 16, 16, 3]) == pytest.approx(2.0, abs=1e-4)
    assert max_diff(rn, rt) < TOL and max_diff(an, at) < TOL


def test_empty_view_gives_background():
    args = scene(40, 20, 16, n_cams=1)
    bg = torch.tensor([[0.3, 0.6, 0.1]])
    rn, an, meta = rasterization(*args, 20, 16, backend="numba", far_plane=0.5, backgrounds=bg,
                                 render_mode="RGB+ED")  # fmt: skip
    assert float(an.max()) == 0.0 and not (meta["radii"] > 0).any()
    assert torch.allclose(rn[..., :3], bg[:, None, None, :].expand(1, 16, 20, 3))
    assert float(rn[..., 3].abs().max()) == 0.0


def test_forward_only_and_registry(monkeypatch, caplog):
    args = scene(20, 16, 16, n_cams=1)
    params = [t.clone().requires_grad_(True) for t in args[:5]]
    with pytest.raises(ConfigError, match="forward-only"):
        rasterization(*params, *args[5:], 16, 16, backend="numba")
    with torch.no_grad():
        rasterization(*params, *args[5:], 16, 16, backend="numba")
    with pytest.raises(ConfigError):
        rasterization(*args, 16, 16, backend="numba", render_mode="XYZ")
    assert "numba" in backend_names()
    assert resolve_backend("auto", "cpu") == "torch"  # training keeps the differentiable path
    assert resolve_render_backend("auto", "cpu") == "numba"
    assert resolve_render_backend("torch", "cpu") == "torch"
    monkeypatch.setattr(rasterize_cpu, "has_numba", lambda: False)
    with caplog.at_level(logging.INFO, logger="splatr_pipeline.splat.rasterize"):
        assert resolve_render_backend("auto", "cpu") == "torch"
    assert "numba is not installed" in caplog.text


def test_render_goal_arrays_auto_matches_torch():
    from splatr_pipeline.splat.stages import render_goal_arrays

    means, quats, scales, opac, cols, vms, Ks = scene(200, 40, 32, n_cams=2, seed=7)
    g = GaussianArrays(
        means=means.numpy(),
        f_dc=((cols.numpy() - 0.5) / 0.28209479177387814).astype(np.float32),
        f_rest=np.zeros((len(means), 0), np.float32),
        opacity_logit=torch.logit(opac).numpy(),
        log_scales=torch.log(scales).numpy(),
        quats_wxyz=quats.numpy(),
    )
    T_world_cam = torch.linalg.inv(vms).numpy()
    auto = render_goal_arrays(g, T_world_cam, Ks[0].numpy(), 40, 32, "cpu", "auto")
    ref = render_goal_arrays(g, T_world_cam, Ks[0].numpy(), 40, 32, "cpu", "torch")
    assert np.abs(auto[0].astype(int) - ref[0]).max() <= 1  # uint8 rounding
    assert np.abs(auto[1] - ref[1]).max() < TOL and np.abs(auto[2] - ref[2]).max() < TOL
