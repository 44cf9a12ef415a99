"""3DGS PLY: standard layout, exact round trip, same renders, damaged files refused."""

from __future__ import annotations

import numpy as np
import pytest

from splatr_data.errors import CorruptFileError, SchemaMismatchError
from splatr_pipeline.splat.ply import GaussianArrays, read_ply, write_ply


def random_gaussians(n: int, seed: int = 0) -> GaussianArrays:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4)).astype(np.float32)
    return GaussianArrays(
        means=(rng.normal(size=(n, 3)) * 0.4 + [0, 0, 2.5]).astype(np.float32),
        f_dc=rng.normal(size=(n, 3)).astype(np.float32),
        f_rest=np.zeros((n, 0), np.float32),
        opacity_logit=rng.normal(size=n).astype(np.float32) + 1,
        log_scales=(rng.normal(size=(n, 3)) * 0.3 - 3).astype(np.float32),
        quats_wxyz=q / np.linalg.norm(q, axis=1, keepdims=True),
    )


def test_header_is_the_standard_3dgs_layout(tmp_path):
    write_ply(tmp_path / "s.ply", random_gaussians(5))
    raw = (tmp_path / "s.ply").read_bytes()
    header = raw[: raw.index(b"end_header")].decode().splitlines()
    props = [ln.split()[-1] for ln in header if ln.startswith("property")]
    assert header[1] == "format binary_little_endian 1.0" and "element vertex 5" in header
    assert props == [
        *["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity"],
        *[f"scale_{i}" for i in range(3)],
        *[f"rot_{i}" for i in range(4)],
    ]
    assert len(raw) - raw.index(b"end_header\n") - 11 == 5 * 17 * 4


def test_round_trip_exact_and_renders_equal(tmp_path):
    torch = pytest.importorskip("torch")
    from splatr_pipeline.splat.train import params_from_arrays, render

    g = random_gaussians(300)
    write_ply(tmp_path / "s.ply", g)
    back = read_ply(tmp_path / "s.ply")
    for name in ("means", "f_dc", "opacity_logit", "log_scales", "quats_wxyz"):
        assert np.array_equal(getattr(g, name), getattr(back, name)), name
    K = torch.tensor([[[40.0, 0, 40], [0, 40.0, 30], [0, 0, 1]]])
    vm = torch.eye(4)[None]
    with torch.no_grad():
        a = render(params_from_arrays(g, "cpu"), vm, K, 80, 60)
        b = render(params_from_arrays(back, "cpu"), vm, K, 80, 60)
    assert float(a[2].max()) > 0.5
    for x, y in zip(a[:3], b[:3]):
        assert torch.equal(x, y)


def test_f_rest_kept_and_damage_refused(tmp_path):
    g = random_gaussians(4)
    g.f_rest = np.arange(4 * 9, dtype=np.float32).reshape(4, 9)
    write_ply(tmp_path / "s.ply", g)
    assert np.array_equal(read_ply(tmp_path / "s.ply").f_rest, g.f_rest)
    raw = (tmp_path / "s.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(raw[:-10])
    with pytest.raises(CorruptFileError):
        read_ply(tmp_path / "cut.ply")
    (tmp_path / "ascii.ply").write_bytes(raw.replace(b"binary_little_endian", b"ascii", 1))
    with pytest.raises(SchemaMismatchError):
        read_ply(tmp_path / "ascii.ply")
    (tmp_path / "x.ply").write_bytes(b"hello\n")
    with pytest.raises(CorruptFileError):
        read_ply(tmp_path / "x.ply")
