"""Project-wide rules: light imports, one-way dependencies, no ground truth in perception."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HEAVY = (
    "torch",
    "mujoco",
    "ai2thor",
    "transformers",
    "open_clip",
    "segment_anything",
    "gsplat",
    "open3d",
    "numba",
    "llvmlite",
)


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


def test_light_imports():
    code = (
        "import sys, splatr_data, splatr_data.recording, splatr_data.dataset, splatr_data.tables;"
        "from splatr_pipeline.cli import cli; from click.testing import CliRunner;"
        "r = CliRunner().invoke(cli, ['--help']); assert r.exit_code == 0, r.output;"
        f"heavy = [m for m in sys.modules if m.split('.')[0] in {HEAVY!r}]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_dependencies_point_one_way():
    rules = {"splatr_data": ("recorders", "splatr_pipeline"), "recorders": ("splatr_pipeline",)}
    bad = []
    for pkg, forbidden in rules.items():
        for path in (REPO / pkg).rglob("*.py"):
            for mod in _imports(path):
                if mod.split(".")[0] in forbidden:
                    bad.append(f"{path.relative_to(REPO)} imports {mod}")
    assert bad == []


def test_perception_never_reads_ground_truth():
    pkg = REPO / "splatr_pipeline" / "perception"
    offenders = []
    for path in pkg.rglob("*.py"):
        text = path.read_text()
        mods = _imports(path)
        if (
            any(m.startswith("splatr_data.ground_truth") for m in mods)
            or "GroundTruthReader" in text
        ):
            offenders.append(str(path.relative_to(REPO)))
        if "read_ground_truth" in text or "object_states(" in text or "segmentation(" in text:
            offenders.append(str(path.relative_to(REPO)))
    assert offenders == []
