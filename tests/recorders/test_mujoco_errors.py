"""Clear one-line errors of the embedded world, `splatr worlds`, and the mesh simplifier."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from recorders.mujoco_world.meshes import MeshData, cluster_simplify, simplify
from splatr_data.errors import AssetsMissingError

REPO = Path(__file__).resolve().parents[2]


def test_missing_asset_packages_name_the_install_command(monkeypatch):
    import importlib.util

    from recorders.mujoco_world import assets

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n == assets.PACKAGE else real(n, *a)
    )
    assets.asset_root.cache_clear()
    try:
        with pytest.raises(AssetsMissingError) as exc:
            assets.asset_root()
        msg = str(exc.value)
        assert "pip install 'splatr[sim]'" in msg and "\n" not in msg
    finally:
        assets.asset_root.cache_clear()


def test_no_gl_backend_names_the_debian_packages():
    """A backend that cannot work (forced through MUJOCO_GL) fails with the package names."""
    pytest.importorskip("mujoco")
    code = (
        "from recorders.mujoco_world import gl\n"
        "from splatr_data.errors import RenderBackendError\n"
        "try:\n    gl.select_backend()\nexcept RenderBackendError as e:\n    print('ERR', e)\n"
    )
    env = dict(os.environ, MUJOCO_GL="nosuchgl", PYTHONPATH=str(REPO))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO, timeout=120
    )
    line = out.stdout.strip()
    assert line.startswith("ERR"), out.stderr
    assert "libegl1 libgl1-mesa-dri libegl-mesa0" in line and "libosmesa6" in line
    assert len(line.splitlines()) == 1


def test_worlds_command_lists_worlds_and_survives_a_missing_backend(monkeypatch):
    from recorders import registry
    from splatr_pipeline.cli import cli

    monkeypatch.setitem(
        registry.WORLDS,
        "ghost",
        registry.WorldEntry("ghost", "recorders.ghost_world_not_written", "GhostWorld", "test"),
    )
    res = CliRunner().invoke(cli, ["worlds", "--json"])
    assert res.exit_code == 0, res.output
    reports = {r["world"]: r for r in json.loads(res.output)}
    assert reports["ghost"]["runs"] is False and "not installed" in reports["ghost"]["why"]
    mj = reports["mujoco"]
    assert {"livingroom", "kitchen", "study", "tiny"} <= {r["name"] for r in mj["rooms"]}
    assert all("__<dev|test>__<index>" in r["id_pattern"] for r in mj["rooms"])
    if mj["runs"]:
        assert "GL backend" in mj["why"]
    text = CliRunner().invoke(cli, ["worlds"])
    assert (
        text.exit_code == 0 and "mujoco:" in text.output and "ghost: cannot run here" in text.output
    )


def _grid_mesh(n: int) -> MeshData:
    """A flat n x n grid in [0, 1]^2 with a UV seam at x = 0.5 (UVs jump there)."""
    xs = np.linspace(0, 1, n)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    vert = np.stack([gx.ravel(), gy.ravel(), np.zeros(n * n)], 1).astype(np.float32)
    uv = np.stack([gx.ravel() * 0.5 + (gx.ravel() >= 0.5) * 0.5, gy.ravel()], 1).astype(np.float32)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    face = np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    ).astype(np.int32)
    return MeshData(vert, face, uv)


def test_simplify_reduces_vertices_and_keeps_geometry_and_uv_ranges():
    mesh = _grid_mesh(101)
    out = simplify(mesh, max_vert=800)
    assert 50 < out.nvert <= 800
    assert out.face.max() < out.nvert and out.face.min() >= 0
    np.testing.assert_allclose(out.vert.min(0)[:2], [0, 0], atol=0.05)
    np.testing.assert_allclose(out.vert.max(0)[:2], [1, 1], atol=0.05)
    # no vertex averages across the seam: UVs of the left half stay < 0.5, right half >= 0.5
    left = out.vert[:, 0] < 0.45
    assert (out.texcoord[left, 0] < 0.5).all() and (
        out.texcoord[out.vert[:, 0] > 0.55, 0] >= 0.5
    ).all()
    assert cluster_simplify(mesh, 1e-6).nvert == mesh.nvert  # tiny voxels change nothing
