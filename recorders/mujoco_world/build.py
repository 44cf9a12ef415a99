"""Compose a room (:mod:`.layouts`) into a compiled MuJoCo model plus the tables the world needs.

Geom groups: 0 the assets' collision proxies (never rendered), 1 the assets' visual meshes,
2 structure and counters (rendered, colliding), 3 the ceiling (hidden in the top view),
4 the hidden park shelf below the floor where held objects wait.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from splatr_data.rotations import yaw_quat_wxyz

from .assets import CATALOG, asset_root, load_asset, small_texture
from .layouts import LAYOUTS, Counter, Item, RoomLayout

log = logging.getLogger(__name__)

PARK_Z = -3.0
PARK_Y = -3.0
VIS_GROUPS_AGENT = (0, 1, 1, 1, 0, 0)
VIS_GROUPS_TOP = (0, 1, 1, 0, 0, 0)


@dataclass
class ObjectInfo:
    """A movable object: a free-joint body. Box in the body frame (centre, half extents), m."""

    name: str
    category: str
    asset: str
    body: int
    qpos_adr: int
    dof_adr: int
    box_center: np.ndarray
    box_half: np.ndarray
    park_pos: np.ndarray
    #: lowest point of the collision geoms in the body frame (z), m
    collision_bottom: float = 0.0


@dataclass
class OpenableInfo:
    """An openable part (drawer on a slide joint, door on a hinge). openness 0 = ``closed_q``."""

    name: str
    category: str
    body: int
    joint: int
    qpos_adr: int
    dof_adr: int
    closed_q: float
    open_q: float
    box_center: np.ndarray
    box_half: np.ndarray

    def q_of(self, openness: float) -> float:
        return self.closed_q + float(np.clip(openness, 0.0, 1.0)) * (self.open_q - self.closed_q)

    def openness_of(self, q: float) -> float:
        span = self.open_q - self.closed_q
        return float(np.clip((q - self.closed_q) / span, 0.0, 1.0)) if span else 0.0


@dataclass
class Surface:
    """Where objects can be placed: an xy rectangle (world, m) and ray start heights."""

    name: str
    lo: np.ndarray  # (xmin, ymin)
    hi: np.ndarray  # (xmax, ymax)
    ray_z: tuple[float, ...]
    #: geom ids that belong to this surface's furniture (a ray must land on one of them)
    geoms: frozenset[int] = frozenset()


@dataclass
class BuiltRoom:
    layout: RoomLayout
    model: Any
    objects: list[ObjectInfo]
    openables: list[OpenableInfo]
    surfaces: list[Surface]
    #: agent collision footprints [K, 4] (xmin, ymin, xmax, ymax), world m
    footprints: np.ndarray
    #: instance id of each model geom (0 = structure / none)
    geom_instance: np.ndarray
    instance_names: dict[int, str]
    #: geoms that count as static support for placement rays (furniture, counters, floor)
    static_body_mask: np.ndarray
    agent_cam: int
    top_cam: int
    build_s: float = 0.0
    object_index: dict[str, int] = field(default_factory=dict)
    openable_index: dict[str, int] = field(default_factory=dict)


def _geom_world_corners(m: Any, d: Any, g: int) -> np.ndarray:
    a = m.geom_aabb[g]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    local = a[:3] + signs * a[3:]
    return d.geom_xpos[g] + local @ d.geom_xmat[g].reshape(3, 3).T


def _local_aabb(spec_asset: Any) -> tuple[np.ndarray, np.ndarray]:
    """World AABB (lo, hi) of an asset compiled alone at the origin."""
    import mujoco

    m = spec_asset.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    pts = np.concatenate([_geom_world_corners(m, d, g) for g in range(m.ngeom)])
    return pts.min(0), pts.max(0)


def _material(spec: Any, name: str, texture_file: str, repeat: tuple[float, float]) -> str:
    import mujoco

    tex = spec.add_texture()
    tex.name = f"tex_{name}"
    tex.type = mujoco.mjtTexture.mjTEXTURE_2D
    tex.file = str(small_texture(asset_root() / "textures" / texture_file))
    mat = spec.add_material()
    mat.name = name
    mat.texrepeat = list(repeat)
    mat.texuniform = True
    mat.reflectance = 0.0
    textures = list(mat.textures)
    textures[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = tex.name
    mat.textures = textures
    return name


def _box(
    spec: Any,
    name: str,
    pos: Any,
    half: Any,
    material: str | None,
    group: int = 2,
    rgba: Any = None,
    collide: bool = True,
) -> Any:
    import mujoco

    g = spec.worldbody.add_geom()
    g.name = name
    g.type = mujoco.mjtGeom.mjGEOM_BOX
    g.pos = list(pos)
    g.size = list(half)
    g.group = group
    if material:
        g.material = material
    if rgba is not None:
        g.rgba = list(rgba)
    if not collide:
        g.contype = 0
        g.conaffinity = 0
    return g


def _structure(spec: Any, layout: RoomLayout) -> None:
    W, D = layout.size
    H = layout.wall_height
    t = 0.05
    floor = _material(spec, "floor", layout.floor_texture, (1.0, 1.0))
    wall = _material(spec, "wall", layout.wall_texture, (1.0, 1.0))
    _box(spec, "floor", (W / 2, D / 2, -t), (W / 2 + 2 * t, D / 2 + 2 * t, t), floor)
    _box(spec, "wall_south", (W / 2, -t, H / 2), (W / 2 + 2 * t, t, H / 2), wall)
    _box(spec, "wall_north", (W / 2, D + t, H / 2), (W / 2 + 2 * t, t, H / 2), wall)
    _box(spec, "wall_west", (-t, D / 2, H / 2), (t, D / 2 + 2 * t, H / 2), wall)
    _box(spec, "wall_east", (W + t, D / 2, H / 2), (t, D / 2 + 2 * t, H / 2), wall)
    _box(
        spec,
        "ceiling",
        (W / 2, D / 2, H + t),
        (W / 2 + 2 * t, D / 2 + 2 * t, t),
        None,
        group=3,
        rgba=(0.93, 0.93, 0.9, 1.0),
        collide=False,
    )
    # hidden shelf under the floor where held objects are parked
    _box(spec, "park_shelf", (W / 2, PARK_Y, PARK_Z - 0.1), (W + 20.0, 1.0, 0.1), None, group=4)


def _counter(spec: Any, c: Counter) -> None:
    top = _material(spec, f"{c.name}_top", c.top_texture, (1.0, 1.0))
    side = _material(spec, f"{c.name}_side", c.side_texture, (1.0, 1.0))
    sx, sy, sz = (v / 2 for v in c.size)
    _box(spec, f"{c.name}/body", (c.xy[0], c.xy[1], sz - 0.02), (sx, sy, sz - 0.02), side)
    _box(
        spec, f"{c.name}/top", (c.xy[0], c.xy[1], 2 * sz - 0.02), (sx + 0.01, sy + 0.01, 0.02), top
    )


def _attach_item(spec: Any, item: Item) -> None:
    child, top = load_asset(item.asset)
    lo, hi = _local_aabb(child)
    yaw = math.radians(item.yaw_deg)
    q = yaw_quat_wxyz(yaw)
    c = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    pos = np.array([item.xy[0], item.xy[1], item.z]) - R @ c
    frame = spec.worldbody.add_frame()
    frame.pos = list(pos)
    frame.quat = list(q)
    frame.attach_body(top, f"{item.name}/", "")


def _attach_object(spec: Any, key: str, park: np.ndarray) -> None:
    _child, top = load_asset(key)  # keep the child spec alive while attaching
    frame = spec.worldbody.add_frame()
    frame.pos = list(park)
    body = frame.attach_body(top, f"{key}/", "")
    body.add_freejoint()


def build_room(name: str) -> BuiltRoom:
    """Compose and compile room ``name``; seconds spent in ``build_s``."""
    import mujoco

    t0 = time.perf_counter()
    layout = LAYOUTS[name]
    spec = mujoco.MjSpec()
    spec.modelname = f"splatr_{name}"
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.visual.global_.offwidth = 1024
    spec.visual.global_.offheight = 1024
    # no MSAA: a resolved depth buffer holds sample 0, which is not at the pixel centre
    spec.visual.quality.offsamples = 0
    # Static lighting only: MuJoCo's headlight is a directional light along the camera's axis, so
    # with it a surface's brightness changed with the agent's heading. Rooms (and AI2-THOR's) are
    # lit from fixed lights. The view-dependent light cost the goal splat 11 dB of held-out PSNR
    # (study__dev__0, demo preset: 19.7 → 30.7 dB) and put false colour changes between goal
    # render and observation.
    spec.visual.headlight.ambient = [0.62, 0.62, 0.62]
    spec.visual.headlight.diffuse = [0.0, 0.0, 0.0]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    _structure(spec, layout)
    W, D = layout.size
    for i, (lx, ly) in enumerate(((0.3, 0.3), (0.7, 0.7), (0.3, 0.8), (0.7, 0.2))):
        light = spec.worldbody.add_light()
        light.type = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL
        light.name = f"light{i}"
        light.pos = [W * lx, D * ly, layout.wall_height - 0.1]
        light.dir = [0.15 * (0.5 - lx), 0.15 * (0.5 - ly), -1.0]
        light.diffuse = [0.22, 0.22, 0.21]
        light.castshadow = False
    for c in layout.counters:
        _counter(spec, c)
    for item in layout.items:
        _attach_item(spec, item)
    parks = {}
    for i, key in enumerate(layout.objects):
        parks[key] = np.array([0.6 * i - 3.0, PARK_Y, PARK_Z + 0.3])
        _attach_object(spec, key, parks[key])
    cam = spec.worldbody.add_camera()
    cam.name = "agent"
    cam.fovy = 90.0
    top = spec.worldbody.add_camera()
    top.name = "top"
    top.pos = [W / 2, D / 2, 12.0]
    top.proj = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
    top.fovy = max(W, D) + 0.2
    m = spec.compile()
    # the assets' very stiff contacts (solref 0.001) are unstable for light objects at 2 ms
    m.geom_solref[:] = (0.02, 1.0)
    m.geom_solimp[:] = (0.9, 0.95, 0.001, 0.5, 2.0)
    # mj_ray skips geoms with alpha 0; collision proxies (group 0) are never rendered anyway
    proxies = m.geom_group == 0
    m.geom_rgba[proxies, 3] = 1.0
    m.vis.map.znear = 0.1 / m.stat.extent  # depth precision grows with znear
    m.vis.map.zfar = 20.0 / m.stat.extent
    room = _tables(layout, m, parks)
    room.build_s = time.perf_counter() - t0
    log.info(
        "built room %s in %.2f s (%d bodies, %d mesh vertices)",
        name,
        room.build_s,
        m.nbody,
        m.nmeshvert,
    )
    return room


def _body_box(m: Any, d: Any, root: int, collision: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Box (centre, half) in the frame of body ``root`` around its subtree's visual geoms."""
    bodies = {root}
    for b in range(root + 1, m.nbody):
        if m.body_parentid[b] in bodies and m.body_jntnum[b] == 0:
            bodies.add(b)
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
    if collision:
        vis = [g for g in geoms if m.geom_contype[g] or m.geom_conaffinity[g]] or geoms
    else:
        vis = [g for g in geoms if m.geom_group[g] == 1] or geoms
    pts = np.concatenate([_geom_world_corners(m, d, g) for g in vis])
    R = d.xmat[root].reshape(3, 3)
    local = (pts - d.xpos[root]) @ R
    lo, hi = local.min(0), local.max(0)
    return (lo + hi) / 2, (hi - lo) / 2


def _tables(layout: RoomLayout, m: Any, parks: dict[str, np.ndarray]) -> BuiltRoom:
    import mujoco

    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    names = [m.body(b).name for b in range(m.nbody)]
    instance_names: dict[int, str] = {}
    body_instance = np.zeros(m.nbody, np.int32)
    next_id = 1

    def prefixed(prefix: str) -> list[int]:
        return [b for b, n in enumerate(names) if n.startswith(prefix)]

    objects: list[ObjectInfo] = []
    for key in layout.objects:
        bodies = prefixed(f"{key}/")
        root = min(b for b in bodies if m.body_jntnum[b] > 0)
        jnt = m.body_jntadr[root]
        c, h = _body_box(m, d, root)
        cc, ch = _body_box(m, d, root, collision=True)
        objects.append(
            ObjectInfo(
                key,
                CATALOG[key].category,
                key,
                root,
                int(m.jnt_qposadr[jnt]),
                int(m.jnt_dofadr[jnt]),
                c,
                h,
                parks[key],
                float(cc[2] - ch[2]),
            )
        )
        body_instance[bodies] = next_id
        instance_names[next_id] = key
        next_id += 1
    openables: list[OpenableInfo] = []
    furniture_bodies: list[int] = []
    for item in layout.items:
        bodies = prefixed(f"{item.name}/")
        jointed = [b for b in bodies if m.body_jntnum[b] > 0]
        for b in bodies:
            if b not in jointed and not any(_is_descendant(m, b, j) for j in jointed):
                furniture_bodies.append(b)
        body_instance[[b for b in bodies if b in furniture_bodies]] = next_id
        instance_names[next_id] = item.name
        next_id += 1
        for b in jointed:
            j = m.body_jntadr[b]
            lo, hi = m.jnt_range[j]
            closed = 0.0 if lo <= 0.0 <= hi else (lo if abs(lo) < abs(hi) else hi)
            opened = lo if abs(lo - closed) > abs(hi - closed) else hi
            c, h = _body_box(m, d, b)
            jname = m.joint(j).name.split("/")[-1]
            name = f"{item.name}/{jname}"
            openables.append(
                OpenableInfo(
                    name,
                    "Drawer" if m.jnt_type[j] == 2 else "Door",
                    b,
                    j,
                    int(m.jnt_qposadr[j]),
                    int(m.jnt_dofadr[j]),
                    float(closed),
                    float(opened),
                    c,
                    h,
                )
            )
            sub = [bb for bb in range(m.nbody) if bb == b or _is_descendant(m, bb, b)]
            body_instance[sub] = next_id
            instance_names[next_id] = name
            next_id += 1
    # openables hold their openness while physics runs (moved kinematically by the world)
    for o in openables:
        m.dof_frictionloss[o.dof_adr] = 1000.0
        m.dof_damping[o.dof_adr] = 1000.0
    geom_instance = body_instance[m.geom_bodyid].astype(np.int32)
    for c in layout.counters:
        for part in ("body", "top"):
            geom_instance[m.geom(f"{c.name}/{part}").id] = next_id
        instance_names[next_id] = c.name
        next_id += 1
    # static support: world geoms (floor, counters) and furniture bodies
    static_body = np.zeros(m.nbody, bool)
    static_body[0] = True
    static_body[furniture_bodies] = True
    # agent footprints: the whole xy box of each furniture item (visual geoms too: some assets
    # have no collision proxies for their shelves or backs) and of each counter
    rects = []
    for item in layout.items:
        bodies = set(prefixed(f"{item.name}/"))
        pts = np.concatenate(
            [_geom_world_corners(m, d, g) for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
        )
        pts = pts[(pts[:, 2] > -0.5)]
        lo, hi = pts.min(0), pts.max(0)
        if hi[2] >= 0.05 and lo[2] <= 1.9:
            rects.append((lo[0], lo[1], hi[0], hi[1]))
    for c in layout.counters:
        half = np.array(c.size[:2]) / 2
        rects.append((c.xy[0] - half[0], c.xy[1] - half[1], c.xy[0] + half[0], c.xy[1] + half[1]))
    surfaces: list[Surface] = []
    for item in layout.items:
        if not item.surface:
            continue
        bodies = [b for b in prefixed(f"{item.name}/") if static_body[b]]
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
        pts = np.concatenate([_geom_world_corners(m, d, g) for g in geoms])
        lo, hi = pts.min(0), pts.max(0)
        margin = 0.08
        ray_z = (float(hi[2]) + 0.05, *item.levels)
        surfaces.append(
            Surface(item.name, lo[:2] + margin, hi[:2] - margin, ray_z, frozenset(geoms))
        )
    for c in layout.counters:
        half = np.array(c.size[:2]) / 2
        top_geom = frozenset({m.geom(f"{c.name}/top").id})
        lo, hi = np.array(c.xy) - half + 0.06, np.array(c.xy) + half - 0.06
        surfaces.append(Surface(c.name, lo, hi, (c.size[2] + 0.05,), top_geom))
    room = BuiltRoom(
        layout=layout,
        model=m,
        objects=objects,
        openables=openables,
        surfaces=surfaces,
        footprints=np.array(rects, float).reshape(-1, 4),
        geom_instance=geom_instance,
        instance_names=instance_names,
        static_body_mask=static_body,
        agent_cam=m.camera("agent").id,
        top_cam=m.camera("top").id,
    )
    room.object_index = {o.name: i for i, o in enumerate(objects)}
    room.openable_index = {o.name: i for i, o in enumerate(openables)}
    return room


def _is_descendant(m: Any, b: int, ancestor: int) -> bool:
    while b > 0:
        b = int(m.body_parentid[b])
        if b == ancestor:
            return True
    return False
