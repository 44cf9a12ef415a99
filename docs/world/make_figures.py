"""Regenerate the figures in this folder (the embedded MuJoCo world's rooms, an episode's
before/after top view). Run from the repository root:

    python docs/world/make_figures.py
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

HERE = Path(__file__).resolve().parent
ROOMS = ("livingroom", "kitchen", "study", "tiny")
TILE = 224


def _views(world, n: int = 3) -> list[np.ndarray]:
    """Agent views of the room's surfaces: for each, the free grid spot whose view shows most
    object pixels (segmentation is used to pick the figure's views only)."""
    names = world.segmentation_names()
    objects = {i for i, nm in names.items() if nm in world.room.object_index}
    out = []
    for s in world.room.surfaces[:n]:
        c = (s.lo + s.hi) / 2
        best, best_score = None, -1
        for k in range(16):
            a = 2 * math.pi * k / 16
            for dist in (1.0, 1.4, 1.8):
                x, y = c[0] + dist * math.cos(a), c[1] + dist * math.sin(a)
                if not world.is_free(x, y):
                    continue
                world.set_agent_pose(x, y, math.degrees(math.atan2(c[1] - y, c[0] - x)), -30.0)
                score = int(np.isin(world.segmentation(), list(objects)).sum())
                if score > best_score:
                    best, best_score = world.observe().rgb, score
        if best is not None:
            out.append(best)
    return out


def rooms_figure(world) -> Image.Image:
    from recorders.mujoco_world import episode_spec

    rows = []
    for name in ROOMS:
        world.reset(episode_spec(f"{name}__dev__0"), "walkthrough")
        tiles = [world.render_top_view(TILE, TILE), *_views(world)]
        row = Image.new("RGB", (TILE * 4, TILE), "white")
        for i, t in enumerate(tiles[:4]):
            row.paste(Image.fromarray(t), (i * TILE, 0))
        ImageDraw.Draw(row).text((4, 4), name, fill=(255, 0, 0))
        rows.append(row)
    fig = Image.new("RGB", (TILE * 4, TILE * len(rows)), "white")
    for i, r in enumerate(rows):
        fig.paste(r, (0, i * TILE))
    return fig


def before_after_figure(world, episode_id: str = "livingroom__dev__1") -> Image.Image:
    from recorders.mujoco_world import episode_spec

    spec = episode_spec(episode_id)
    ep = world.episode(spec)
    size = 448
    imgs = []
    for stage in ("walkthrough", "unshuffle"):
        world.reset(spec, stage)
        img = Image.fromarray(world.render_top_view(size, size))
        draw = ImageDraw.Draw(img)
        states = {s.name: s for s in world.object_states()}
        for c in ep.changes:
            xy = states[c.name].box_corners.mean(0)[:2]
            u, v = world.top_view_pixel(xy, size, size)[0]
            draw.ellipse((u - 14, v - 14, u + 14, v + 14), outline=(255, 0, 0), width=3)
        draw.text(
            (6, 6),
            f"{episode_id}: {stage} ({'goal' if stage == 'walkthrough' else 'start'})",
            fill=(255, 0, 0),
        )
        imgs.append(img)
    fig = Image.new("RGB", (2 * size + 8, size + 60), "white")
    fig.paste(imgs[0], (0, 0))
    fig.paste(imgs[1], (size + 8, 0))
    text = "; ".join(
        f"{c.name}: {c.detail.get('from_surface', '')}->{c.detail.get('to_surface', '')}"
        if c.kind == "move"
        else f"{c.name}: openness {c.detail['from']:.2f}->{c.detail['to']:.2f}"
        for c in ep.changes
    )
    ImageDraw.Draw(fig).text((6, size + 8), text[:160], fill=(0, 0, 0))
    ImageDraw.Draw(fig).text((6, size + 28), text[160:320], fill=(0, 0, 0))
    return fig


def main() -> None:
    from recorders.mujoco_world import MujocoWorld

    world = MujocoWorld()
    try:
        rooms_figure(world).save(HERE / "rooms.png")
        before_after_figure(world).save(HERE / "episode_before_after.png")
    finally:
        world.close()


if __name__ == "__main__":
    main()
