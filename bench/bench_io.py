"""Recording IO benchmark: frames/s written and read, bytes per frame, at 224² and 448² RGB-D.

Frames are smooth synthetic scenes (shaded gradients, a box, planar depth) because rendered
images compress; random noise is incompressible and would measure nothing useful.
Prints one JSON object. Usage: python bench/bench_io.py [--frames 300] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from splatr_data.recording import RecordingReader, RecordingWriter
from splatr_data.types import CameraIntrinsics, Observation
from tests.conftest import pose, smooth_frame


def dir_bytes(path: Path) -> dict[str, int]:
    out = {"total": 0, "mcap": 0, "rgb": 0, "depth": 0}
    for p in path.rglob("*"):
        if p.is_file():
            n = p.stat().st_size
            out["total"] += n
            if p.name == "events.mcap":
                out["mcap"] += n
            elif "/rgb/" in p.as_posix():
                out["rgb"] += n
            elif "/depth_mm/" in p.as_posix():
                out["depth"] += n
    return out


def run(size: int, frames: int, repeats: int) -> dict:
    K = CameraIntrinsics.from_vertical_fov(size, size, 90.0)
    obs = [Observation(*smooth_frame(i, size, size), K, pose(i)) for i in range(frames)]
    writes, reads, random_reads = [], [], []
    sizes = {}
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "rec"
            t0 = time.perf_counter()
            with RecordingWriter(path, K, "walkthrough", expected_frames=frames + 1) as w:
                for i, o in enumerate(obs):
                    w.append(o, step=i)
            writes.append(frames / (time.perf_counter() - t0))
            sizes = dir_bytes(path)
            t0 = time.perf_counter()
            r = RecordingReader(path)
            for _frame in r:
                pass
            reads.append(frames / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            for i in range(0, frames, 7):
                r.rgb(i), r.depth_m(i)
            random_reads.append(len(range(0, frames, 7)) / (time.perf_counter() - t0))
    return {
        "size": f"{size}x{size}",
        "frames": frames,
        "write_fps_median": round(statistics.median(writes), 1),
        "read_fps_median": round(statistics.median(reads), 1),
        "random_read_fps_median": round(statistics.median(random_reads), 1),
        "bytes_per_frame": {k: round(v / frames) for k, v in sizes.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    results = [run(s, args.frames, args.repeats) for s in (224, 448)]
    print(
        json.dumps(
            {
                "bench": "recording_io",
                "machine": {
                    "cpus": os.cpu_count(),
                    "platform": platform.platform(),
                    "python": platform.python_version(),
                },
                "scene": "smooth synthetic RGB-D (rendered-looking); JPEG previews in the MCAP included",
                "results": results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
