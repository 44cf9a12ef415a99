"""Mesh simplification and its on-disk cache.

The LIBERO scanned objects carry 40k-200k vertices each; on a 2-core CPU (Mesa llvmpipe) vertex
work dominates a 224x224 render. Each heavy visual mesh is simplified once by vertex clustering
in (position, texture-coordinate) space -- seams of the texture atlas stay intact because vertices
on either side of a seam have different UVs -- and cached as ``.npz`` under
``$SPLATR_CACHE_DIR/meshes`` (default ``~/.cache/splatr/meshes``), keyed by the SHA-256 of the
source file, its scale and the simplification settings.

Meshes are MuJoCo's legacy ``.msh`` format: int32 header (nvert, nnormal, ntexcoord, nface), then
float32 vertices [nvert, 3], normals [nnormal, 3], texcoords [ntexcoord, 2], int32 faces [nface, 3].
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splatr_data.errors import CorruptFileError

log = logging.getLogger(__name__)

#: bump when the simplification changes (invalidates the cache)
SIMPLIFY_VERSION = 2


@dataclass(frozen=True)
class MeshData:
    """A triangle mesh in metres (scale applied). ``texcoord`` is per vertex or None."""

    vert: np.ndarray  # float32 [N, 3]
    face: np.ndarray  # int32 [F, 3]
    texcoord: np.ndarray | None  # float32 [N, 2]

    @property
    def nvert(self) -> int:
        return int(self.vert.shape[0])


def cache_dir() -> Path:
    """Where simplified meshes live: ``$SPLATR_CACHE_DIR/meshes`` or ``~/.cache/splatr/meshes``."""
    base = os.environ.get("SPLATR_CACHE_DIR")
    root = Path(base) if base else Path.home() / ".cache" / "splatr"
    return root / "meshes"


def read_msh(path: Path) -> MeshData:
    """Read a legacy MuJoCo ``.msh`` file (normals dropped: MuJoCo recomputes them)."""
    raw = path.read_bytes()
    if len(raw) < 16:
        raise CorruptFileError("too short for a .msh header", path)
    nv, nn, nt, nf = (int(x) for x in np.frombuffer(raw[:16], dtype=np.int32))
    expected = 16 + 4 * (3 * nv + 3 * nn + 2 * nt + 3 * nf)
    if min(nv, nn, nt, nf) < 0 or len(raw) != expected:
        raise CorruptFileError(f"size {len(raw)} does not match its header ({expected})", path)
    off = 16
    vert = np.frombuffer(raw, np.float32, 3 * nv, off).reshape(nv, 3)
    off += 4 * 3 * (nv + nn)
    tex = np.frombuffer(raw, np.float32, 2 * nt, off).reshape(nt, 2) if nt == nv and nt else None
    off += 4 * 2 * nt
    face = np.frombuffer(raw, np.int32, 3 * nf, off).reshape(nf, 3)
    return MeshData(
        vert.astype(np.float32), face.astype(np.int32), None if tex is None else tex.copy()
    )


def read_mesh_file(path: Path) -> MeshData | None:
    """Read ``.msh`` or ``.obj`` (positions, per-vertex UVs when consistent); None if unsupported."""
    suffix = path.suffix.lower()
    if suffix == ".msh":
        return read_msh(path)
    return None


def cluster_simplify(mesh: MeshData, voxel_m: float, uv_cell: float = 1.0 / 48) -> MeshData:
    """Weld vertices that share a position voxel and a UV cell; drop collapsed faces."""
    keys = np.floor(mesh.vert / voxel_m).astype(np.int64)
    if mesh.texcoord is not None:
        keys = np.concatenate([keys, np.floor(mesh.texcoord / uv_cell).astype(np.int64)], axis=1)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    n = counts.shape[0]
    vert = np.zeros((n, 3), np.float64)
    np.add.at(vert, inverse, mesh.vert)
    vert /= counts[:, None]
    tex = None
    if mesh.texcoord is not None:
        tex = np.zeros((n, 2), np.float64)
        np.add.at(tex, inverse, mesh.texcoord)
        tex /= counts[:, None]
    face = inverse[mesh.face]
    ok = (face[:, 0] != face[:, 1]) & (face[:, 1] != face[:, 2]) & (face[:, 0] != face[:, 2])
    face = face[ok]
    # drop duplicated faces (same vertex set)
    _, first = np.unique(np.sort(face, axis=1), axis=0, return_index=True)
    face = face[np.sort(first)]
    # drop vertices no face uses
    used = np.zeros(n, bool)
    used[face.reshape(-1)] = True
    remap = np.cumsum(used) - 1
    return MeshData(
        vert[used].astype(np.float32),
        remap[face].astype(np.int32),
        None if tex is None else tex[used].astype(np.float32),
    )


def simplify(mesh: MeshData, max_vert: int) -> MeshData:
    """Coarsen the clustering voxel until the mesh has at most ``max_vert`` vertices."""
    if mesh.nvert <= max_vert:
        return mesh
    extent = float(np.linalg.norm(mesh.vert.max(0) - mesh.vert.min(0)))
    voxel, uv_cell = extent / 120.0, 1.0 / 64
    out = mesh
    for _ in range(14):
        out = cluster_simplify(mesh, voxel, uv_cell)
        if out.nvert <= max_vert and out.face.shape[0] >= 4:
            break
        voxel *= 1.35
        uv_cell = min(uv_cell * 1.2, 1.0 / 8)
    return out


def simplified_mesh(path: Path, scale: np.ndarray, max_vert: int) -> MeshData | None:
    """The mesh at ``path`` (scaled to metres), simplified to ``max_vert`` vertices, from cache.

    Returns None for formats this module does not read (MuJoCo then loads the file itself).
    """
    path = Path(path)
    scale = np.asarray(scale, np.float64).reshape(3)
    h = hashlib.sha256(path.read_bytes())
    h.update(np.round(scale, 9).tobytes())
    h.update(f"v{SIMPLIFY_VERSION}:max{max_vert}".encode())
    key = h.hexdigest()[:32]
    cached = cache_dir() / f"{key}.npz"
    if cached.exists():
        try:
            with np.load(cached) as z:
                tex = z["texcoord"] if z["texcoord"].size else None
                return MeshData(z["vert"], z["face"], tex)
        except (OSError, ValueError, KeyError):
            log.warning("simplified mesh cache entry %s unreadable; rebuilding", cached)
    mesh = read_mesh_file(path)
    if mesh is None:
        return None
    mesh = MeshData((mesh.vert * scale).astype(np.float32), mesh.face, mesh.texcoord)
    out = simplify(mesh, max_vert)
    log.info("simplified %s: %d -> %d vertices", path.name, mesh.nvert, out.nvert)
    cached.parent.mkdir(parents=True, exist_ok=True)
    tmp = cached.with_suffix(f".tmp{os.getpid()}.npz")
    np.savez(
        tmp,
        vert=out.vert,
        face=out.face,
        texcoord=out.texcoord if out.texcoord is not None else np.zeros((0, 2), np.float32),
    )
    os.replace(tmp, cached)
    return out
