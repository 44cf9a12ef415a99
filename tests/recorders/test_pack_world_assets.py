"""`scripts/pack_world_assets.py`: a room's asset pack renders exactly what the packages render."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]

pytest.importorskip("mujoco")

RENDER = """
import sys, numpy as np
from recorders.mujoco_world.assets import asset_root
from recorders.mujoco_world.episodes import episode_spec
from recorders.mujoco_world.world import MujocoWorld
w = MujocoWorld()
obs = w.reset(episode_spec("tiny__dev__0"), "walkthrough")
np.savez(sys.argv[1], rgb=obs.rgb, depth=obs.depth_m)
print(asset_root())
"""


def _render(out: Path, env: dict) -> str:
    proc = subprocess.run([sys.executable, "-c", RENDER, str(out)], capture_output=True,
                          text=True, env=env, cwd=REPO, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout.strip().splitlines()[-1]


@pytest.mark.sim
def test_tiny_room_pack_renders_identically(tmp_path):
    from recorders.mujoco_world.assets import CATALOG, asset_files

    files = asset_files("milk")
    assert files and all(p.is_absolute() and p.exists() for p in files)
    pack = tmp_path / "pack"
    proc = subprocess.run(
        [sys.executable, "scripts/pack_world_assets.py", "--out", str(pack), "--rooms", "tiny"],
        capture_output=True, text=True, cwd=REPO, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["bytes"] < 20e6 and info["files"] > len(CATALOG)
    base = dict(os.environ, PYTHONPATH=str(REPO))
    root_pkg = _render(tmp_path / "pkg.npz", base)
    # the pack first on the path and an empty mesh/texture cache: nothing else is read
    env = dict(base, PYTHONPATH=f"{pack}{os.pathsep}{REPO}", SPLATR_CACHE_DIR=str(tmp_path / "c"))
    root_pack = _render(tmp_path / "pack.npz", env)
    assert root_pack.startswith(str(pack)) and not root_pkg.startswith(str(pack))
    a, b = np.load(tmp_path / "pkg.npz"), np.load(tmp_path / "pack.npz")
    assert np.array_equal(a["rgb"], b["rgb"]) and np.array_equal(a["depth"], b["depth"])
    # a second pack into the same folder is refused (nothing overwritten)
    again = subprocess.run(
        [sys.executable, "scripts/pack_world_assets.py", "--out", str(pack), "--rooms", "tiny"],
        capture_output=True, text=True, cwd=REPO, timeout=300,
    )  # fmt: skip
    assert again.returncode != 0 and "not empty" in again.stderr
