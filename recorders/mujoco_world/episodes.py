"""Episodes of the embedded world, generated from their id the way RoomR's are.

An id is ``room__split__index`` (``livingroom__dev__17``); splits are ``dev`` (development) and
``test`` (evaluation only -- never tune on it). The seed is the first 8 bytes of
SHA-256(``splatr-mujoco/<id>``). From it: the walkthrough (goal) state puts every movable object
on a random surface with a random yaw and some openables ajar; the unshuffle state changes 1-5
things, each an object moved to another surface (3D IoU with its goal < 0.5) or an openable whose
openness changes by more than 0.2. Physics is settled in both; states are full ``qpos`` vectors,
restored exactly. The agent starts at the same grid pose in both stages.
"""

from __future__ import annotations

import hashlib
import logging
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from splatr_data.errors import UnknownEpisodeError
from splatr_data.types import EpisodeSpec, StepBudget

from .build import BuiltRoom
from .layouts import LAYOUTS
from .sim import box_iou, object_corners, park, set_free_pose, settle, try_place

log = logging.getLogger(__name__)

SPLITS = ("dev", "test")
MAX_INDEX = 100_000
GENERATOR_VERSION = 3
_ID = re.compile(r"^([a-z0-9]+)__([a-z]+)__(\d+)$")
_RANGE = re.compile(r"^([a-z0-9]+)__([a-z]+)__(\d+)-(\d+)$")


def seed_of(episode_id: str) -> int:
    """Deterministic 63-bit seed of an episode id."""
    h = hashlib.sha256(f"splatr-mujoco/{episode_id}".encode()).digest()
    return int.from_bytes(h[:8], "big") >> 1


def _check(room: str, split: str, index: int, token: str) -> None:
    if room not in LAYOUTS:
        raise UnknownEpisodeError(
            f"unknown episode {token!r}: no room {room!r} (rooms: {', '.join(LAYOUTS)})"
        )
    if split not in SPLITS:
        raise UnknownEpisodeError(
            f"unknown episode {token!r}: split {split!r} is not one of {', '.join(SPLITS)}"
        )
    if not 0 <= index < MAX_INDEX:
        raise UnknownEpisodeError(f"unknown episode {token!r}: index must be in [0, {MAX_INDEX})")


def make_spec(room: str, split: str, index: int, budget: StepBudget | None = None) -> EpisodeSpec:
    eid = f"{room}__{split}__{index}"
    _check(room, split, index, eid)
    return EpisodeSpec(eid, "mujoco", room, split, index, seed_of(eid), budget or StepBudget())


def episode_specs(token: str, budget: StepBudget | None = None) -> list[EpisodeSpec]:
    """Specs named by ``token``: one id ``room__split__index`` or a range ``room__split__a-b``."""
    token = token.strip()
    if m := _RANGE.match(token):
        room, split, a, b = m.group(1), m.group(2), int(m.group(3)), int(m.group(4))
        if b < a:
            raise UnknownEpisodeError(f"unknown episode range {token!r}: end before start")
        return [make_spec(room, split, i, budget) for i in range(a, b + 1)]
    if m := _ID.match(token):
        return [make_spec(m.group(1), m.group(2), int(m.group(3)), budget)]
    raise UnknownEpisodeError(
        f"unknown episode {token!r}: expected room__split__index, e.g. livingroom__dev__17"
    )


def episode_spec(episode_id: str, budget: StepBudget | None = None) -> EpisodeSpec:
    specs = episode_specs(episode_id, budget)
    if len(specs) != 1:
        raise UnknownEpisodeError(f"unknown episode {episode_id!r}: names {len(specs)} episodes")
    return specs[0]


@dataclass
class Change:
    """One difference between the goal and the unshuffle state."""

    kind: str  # "move" or "open"
    name: str
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass
class GeneratedEpisode:
    episode_id: str
    goal_qpos: np.ndarray
    start_qpos: np.ndarray
    #: (x, y, yaw_deg, pitch_deg) of the agent at the start of both stages
    agent_start: tuple[float, float, float, float]
    changes: list[Change]
    #: surface index of each object in the goal state
    goal_surface: dict[str, int]


def _place_all(
    room: BuiltRoom,
    d: Any,
    rng: np.random.Generator,
    names: list[str],
    surface_of: dict[str, int],
    forbid: dict[str, int] | None = None,
    reserved: list[tuple[np.ndarray, float]] | None = None,
) -> dict[str, int]:
    """Place ``names`` on random surfaces (never ``forbid[name]``), clear of the other objects
    and of the ``reserved`` footprints; the others stay where they are."""
    placed = [
        footprint(d, room.objects[room.object_index[n]]) for n in surface_of if n not in names
    ]
    placed += list(reserved or [])
    for n in names:
        park(d, room.objects[room.object_index[n]])
    out = {}
    for n in names:
        info = room.objects[room.object_index[n]]
        choices = [i for i in range(len(room.surfaces)) if not forbid or forbid.get(n) != i]
        for _ in range(20):
            si = int(rng.choice(choices))
            pose = try_place(room, d, info, room.surfaces[si], rng, placed)
            if pose is not None:
                set_free_pose(d, info, *pose)
                out[n] = si
                break
        else:
            raise RuntimeError(f"could not place {n} in room {room.layout.name}")
    return out


def _settled_ok(room: BuiltRoom, d: Any, before: dict[str, np.ndarray]) -> list[str]:
    """Objects that slid > 3 cm, sank > 6 cm or tilted > 15 deg while settling."""
    bad = []
    for n, p in before.items():
        body = room.objects[room.object_index[n]].body
        q = d.xpos[body]
        tilt = np.degrees(np.arccos(np.clip(d.xmat[body].reshape(3, 3)[2, 2], -1.0, 1.0)))
        if np.linalg.norm(q[:2] - p[:2]) > 0.03 or abs(q[2] - p[2]) > 0.06 or tilt > 15.0:
            bad.append(n)
    return bad


def footprint(d: Any, info: Any) -> tuple[np.ndarray, float]:
    """(box-bottom centre xyz, xy radius) of an object where it is now."""
    c = object_corners(d, info)
    centre = c.mean(0)
    centre[2] = c[:, 2].min()
    return centre, float(np.linalg.norm(info.box_half[:2]))


def _place_and_settle(
    room, d, rng, names, surface_of, forbid=None, reserved=None
) -> dict[str, int]:
    import mujoco

    todo = list(names)
    result: dict[str, int] = {}
    for _ in range(6):
        got = _place_all(room, d, rng, todo, {**surface_of, **result}, forbid, reserved)
        result.update(got)
        mujoco.mj_forward(room.model, d)
        before = {n: d.xpos[room.objects[room.object_index[n]].body].copy() for n in result}
        before.update(
            {
                n: d.xpos[room.objects[room.object_index[n]].body].copy()
                for n in surface_of
                if n not in result
            }
        )
        settle(room, d, max_s=1.5)
        todo = _settled_ok(room, d, before)
        if not todo:
            return result
        todo = [n for n in todo if n in names] or todo
        for n in todo:
            result.pop(n, None)
    raise RuntimeError(f"room {room.layout.name}: objects {todo} do not come to rest")


def agent_start(
    room: BuiltRoom, free: Any, rng: np.random.Generator, grid_m: float, rotate_deg: float
) -> tuple[float, float, float, float]:
    """A free grid cell to start from, in the largest 4-connected region of free cells (a start
    in a pocket between furniture would leave the room unexplorable), facing the room centre;
    pitch -30 degrees. Deterministic in ``rng``."""
    from scipy import ndimage

    W, D = room.layout.size
    xs = np.arange(grid_m, W - 0.2 + 1e-9, grid_m)
    ys = np.arange(grid_m, D - 0.2 + 1e-9, grid_m)
    grid = np.array([[bool(free(float(x), float(y))) for y in ys] for x in xs])
    labels, n = ndimage.label(grid)
    if n == 0:
        raise RuntimeError(f"room {room.layout.name}: no free cell to start from")
    main = 1 + int(np.argmax(ndimage.sum(grid, labels, index=range(1, n + 1))))
    ii, jj = np.nonzero(grid)  # the free cells, x-major as before version 3
    k = int(rng.integers(len(ii)))
    if labels[ii[k], jj[k]] != main:
        # only starts that fell into a pocket move (generator version 3); others are unchanged
        inside = np.flatnonzero(labels[ii, jj] == main)
        k = int(inside[int(rng.integers(len(inside)))])
    x, y = float(xs[ii[k]]), float(ys[jj[k]])
    # face the room centre (to the nearest multiple of rotate_deg)
    toward = np.degrees(np.arctan2(D / 2 - y, W / 2 - x)) % 360.0
    yaw = float(round(toward / rotate_deg) * rotate_deg) % 360.0
    return x, y, yaw, -30.0


def generate(
    room: BuiltRoom,
    d: Any,
    spec: EpisodeSpec,
    free: Any,
    grid_m: float = 0.25,
    rotate_deg: float = 90.0,
) -> GeneratedEpisode:
    """The goal and unshuffle states of ``spec`` (deterministic in its seed)."""
    import mujoco

    m = room.model
    rng = np.random.default_rng(spec.seed)
    mujoco.mj_resetData(m, d)
    # goal: some openables ajar
    for o in room.openables:
        d.qpos[o.qpos_adr] = o.q_of(rng.uniform(0.3, 1.0) if rng.random() < 0.25 else 0.0)
    mujoco.mj_forward(m, d)
    names = [o.name for o in room.objects]
    goal_surface = _place_and_settle(room, d, rng, names, {})
    goal_qpos = d.qpos.copy()
    goal_corners = {o.name: object_corners(d, o) for o in room.objects}
    # moved objects never land on any object's goal spot: every misplacement stays fixable
    goal_spots = [footprint(d, o) for o in room.objects]
    start = agent_start(room, free, rng, grid_m, rotate_deg)

    for attempt in range(20):
        sub = np.random.default_rng([spec.seed, attempt + 1])
        d.qpos[:] = goal_qpos
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        k = int(sub.integers(1, 6))
        n_open = 0
        if room.openables:
            n_open = min(int(sub.binomial(k, 0.3)), len(room.openables))
        n_move = k - n_open
        movers = [str(x) for x in sub.choice(names, size=min(n_move, len(names)), replace=False)]
        openers = (
            [
                room.openables[int(i)]
                for i in sub.choice(len(room.openables), size=n_open, replace=False)
            ]
            if n_open
            else []
        )
        changes: list[Change] = []
        for o in openers:
            cur = o.openness_of(d.qpos[o.qpos_adr])
            new = sub.uniform(cur + 0.3, 1.0) if cur < 0.5 else sub.uniform(0.0, cur - 0.3)
            d.qpos[o.qpos_adr] = o.q_of(new)
            changes.append(Change("open", o.name, {"from": cur, "to": float(new)}))
        mujoco.mj_forward(m, d)
        try:
            others = {n: goal_surface[n] for n in names if n not in movers}
            moved = _place_and_settle(
                room, d, sub, movers, others, forbid=goal_surface, reserved=goal_spots
            )
        except RuntimeError:
            continue
        # validate: movers IoU < 0.5; the rest unchanged (< 1 cm); openness changes > 0.2
        ok = True
        for n in names:
            info = room.objects[room.object_index[n]]
            iou = box_iou(goal_corners[n], object_corners(d, info))
            if n in movers:
                ok &= iou < 0.5
            else:
                ok &= float(np.abs(goal_corners[n] - object_corners(d, info)).max()) < 0.01
        for c in changes:
            o = room.openables[room.openable_index[c.name]]
            c.detail["to"] = o.openness_of(d.qpos[o.qpos_adr])
            ok &= abs(c.detail["to"] - c.detail["from"]) > 0.2
        if not ok:
            continue
        for n in movers:
            changes.append(
                Change(
                    "move",
                    n,
                    {
                        "from_surface": room.surfaces[goal_surface[n]].name,
                        "to_surface": room.surfaces[moved[n]].name,
                    },
                )
            )
        return GeneratedEpisode(
            spec.episode_id, goal_qpos, d.qpos.copy(), start, changes, goal_surface
        )
    raise RuntimeError(f"episode {spec.episode_id}: no valid unshuffle state in 20 attempts")
