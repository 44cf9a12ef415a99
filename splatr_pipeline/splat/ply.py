"""Standard 3D Gaussian splatting PLY (the Inria layout common splat viewers open).

Binary little-endian vertex element with float32 properties, in this order::

    x y z nx ny nz f_dc_0 f_dc_1 f_dc_2 f_rest_0..f_rest_{3*(K-1)-1} opacity scale_0..2 rot_0..3

``f_dc`` are degree-0 SH coefficients (rgb = 0.5 + C0 · f_dc), ``opacity`` is a logit,
``scale_*`` are log standard deviations in metres, ``rot_*`` a quaternion in wxyz order. Positions
are in the splat's frame: the world frame (z up, metres) unless a normalisation says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splatr_data.errors import CorruptFileError, SchemaMismatchError
from splatr_pipeline.splat.sh import C0

SH_C0 = C0  # degree-0 SH basis constant: colour = 0.5 + SH_C0 · f_dc


@dataclass
class GaussianArrays:
    """Gaussian parameters as numpy arrays in the PLY's stored (pre-activation) form."""

    means: np.ndarray  # [N, 3] float32 metres
    f_dc: np.ndarray  # [N, 3] SH degree-0 coefficients
    f_rest: np.ndarray  # [N, R] higher-order SH (R = 0, 9, 24 or 45), channel-major like Inria
    opacity_logit: np.ndarray  # [N]
    log_scales: np.ndarray  # [N, 3]
    quats_wxyz: np.ndarray  # [N, 4]

    def __len__(self) -> int:
        return len(self.means)

    @property
    def rgb(self) -> np.ndarray:
        return np.clip(0.5 + SH_C0 * self.f_dc, 0.0, 1.0)

    @property
    def opacities(self) -> np.ndarray:
        return 1.0 / (1.0 + np.exp(-self.opacity_logit))


def _names(n_rest: int) -> list[str]:
    return [
        *("x", "y", "z", "nx", "ny", "nz"),
        *(f"f_dc_{i}" for i in range(3)),
        *(f"f_rest_{i}" for i in range(n_rest)),
        "opacity",
        *(f"scale_{i}" for i in range(3)),
        *(f"rot_{i}" for i in range(4)),
    ]


def write_ply(path: str | Path, g: GaussianArrays) -> None:
    """Write ``g`` as a binary 3DGS PLY (atomically: temp file + rename)."""
    path = Path(path)
    n = len(g)
    n_rest = g.f_rest.shape[1] if g.f_rest.ndim == 2 else 0
    cols = [
        g.means,
        np.zeros((n, 3), np.float32),
        g.f_dc,
        g.f_rest.reshape(n, n_rest),
        g.opacity_logit.reshape(n, 1),
        g.log_scales,
        g.quats_wxyz,
    ]
    data = np.concatenate([np.asarray(c, np.float32).reshape(n, -1) for c in cols], axis=1)
    names = _names(n_rest)
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {n}"]
    header += [f"property float {nm}" for nm in names]
    header += ["end_header"]
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(data.astype("<f4").tobytes())
    tmp.replace(path)


def read_ply(path: str | Path) -> GaussianArrays:
    """Read a binary little-endian 3DGS PLY written by us or by Inria-style trainers."""
    path = Path(path)
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise CorruptFileError("not a PLY file", path)
        names: list[str] = []
        n = None
        fmt = None
        while True:
            line = f.readline()
            if not line:
                raise CorruptFileError("PLY header has no end_header", path)
            parts = line.decode("ascii", "replace").split()
            if not parts:
                continue
            if parts[0] == "format":
                fmt = parts[1]
            elif parts[0] == "element":
                if parts[1] != "vertex":
                    raise SchemaMismatchError(f"unexpected PLY element {parts[1]!r}", path)
                n = int(parts[2])
            elif parts[0] == "property":
                if parts[1] != "float":
                    raise SchemaMismatchError(f"PLY property {parts[-1]} is {parts[1]}", path)
                names.append(parts[2])
            elif parts[0] == "end_header":
                break
        if fmt != "binary_little_endian" or n is None:
            raise SchemaMismatchError(f"PLY must be binary_little_endian, got {fmt}", path)
        raw = f.read()
    if len(raw) < n * len(names) * 4:
        raise CorruptFileError(f"PLY holds {len(raw)} bytes, expected {n * len(names) * 4}", path)
    data = np.frombuffer(raw[: n * len(names) * 4], dtype="<f4").reshape(n, len(names))
    col = {nm: i for i, nm in enumerate(names)}
    required = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity"]
    required += [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)]
    missing = [r for r in required if r not in col]
    if missing:
        raise SchemaMismatchError(f"PLY lacks 3DGS properties {missing}", path)

    def take(keys: list[str]) -> np.ndarray:
        return np.ascontiguousarray(data[:, [col[k] for k in keys]]).astype(np.float32)

    rest = sorted((k for k in col if k.startswith("f_rest_")), key=lambda k: int(k[7:]))
    return GaussianArrays(
        means=take(["x", "y", "z"]),
        f_dc=take(["f_dc_0", "f_dc_1", "f_dc_2"]),
        f_rest=take(rest) if rest else np.zeros((n, 0), np.float32),
        opacity_logit=take(["opacity"])[:, 0],
        log_scales=take([f"scale_{i}" for i in range(3)]),
        quats_wxyz=take([f"rot_{i}" for i in range(4)]),
    )
