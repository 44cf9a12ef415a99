"""RoomR 2023 episodes: a safe loader for the official ``*.pkl.gz`` files, typed records, selectors.

The challenge ships its episodes as gzip pickles of ``{scene: [episode, ...]}``. Unpickling
runs arbitrary code in general, so :func:`load_roomr_file` uses an unpickler that resolves no
global at all: only dicts, lists, tuples, strings, numbers, booleans and None can come out, and a
pickle that names any callable (``os.system``...) is refused with :class:`UnsafePickleError`
before anything is called.

Episode ids are ``scene__stage__index`` (``FloorPlan301__val__0``), ``index`` being the
episode's position in its scene's list (``combined.pkl.gz`` stores it explicitly). Positions
on the AI2-THOR side stay in Unity's frame here; the world adapter converts.

Selectors (:func:`select`): ``roomr:val`` (a whole split), ``roomr:val:7`` (the 8th episode in
the split's order: scenes by floor-plan number, then index), ``roomr:val:0-9`` (inclusive),
``roomr:val:sample26`` (26 episodes drawn with seed 0, like SplatR's evaluation subset;
``sample26s3`` draws with seed 3), ``roomr:val:FloorPlan21`` (one scene), and an episode id
with or without the ``roomr:`` prefix. Commas join selectors.
"""

from __future__ import annotations

import functools
import gzip
import hashlib
import io
import logging
import os
import pickle
import re
import tempfile
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from splatr_data.errors import CorruptFileError, NotFoundError, UnknownEpisodeError
from splatr_data.types import EpisodeSpec, StepBudget

log = logging.getLogger(__name__)

SPLITS = ("train", "val", "test", "combined")
#: official episode counts of the 2023 files
SPLIT_SIZES = {"train": 4000, "val": 1000, "test": 1000, "combined": 2800}
ROOMR_BASE_URL = "https://raw.githubusercontent.com/allenai/ai2thor-rearrangement/main/data/2023/"
#: sha256 of the official 2023 files (as published in allenai/ai2thor-rearrangement)
ROOMR_SHA256 = {
    "train": "e07f0324287d9a28fee7cc1d8a630818bfa9c2d73ac1935eed388bf3bf08336b",
    "val": "06e82da9b5e0cb7ea9ddcbfea5e052a506c72fd2af13509f1e4a964a8e888cc8",
    "test": "25de7a93899be9fb1c29bfc4ef6cd3d316fa3d50f411bd2b10d1994d502d2092",
    "combined": "b07dc083f330fbbfa09e09bfc586a0b8cb025138d8f6857bd2da0813d8ada636",
}
ENV_DATA_DIR = "SPLATR_ROOMR_DIR"
EPISODE_KEYS = (
    "agent_position",
    "agent_rotation",
    "object_rearrangement_count",
    "openable_data",
    "starting_poses",
    "target_poses",
    "position_diff_count",
    "open_diff_count",
    "pose_diff_energy",
)
DEFAULT_SAMPLE_SEED = 0


class UnsafePickleError(CorruptFileError):
    """A pickle names a global (a class or function) and was refused without running it."""


class _PlainUnpickler(pickle.Unpickler):
    """Unpickles plain containers and scalars only: every global lookup is refused."""

    def find_class(self, module: str, name: str) -> Any:
        raise UnsafePickleError(
            f"refused to unpickle: the data names the global {module}.{name} "
            "(RoomR files hold only plain containers, strings and numbers)"
        )

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError("refused to unpickle: persistent ids are not allowed")


def load_plain_pickle(data: bytes, path: str | Path | None = None) -> Any:
    """Unpickle ``data`` allowing only plain containers, strings and numbers."""
    try:
        return _PlainUnpickler(io.BytesIO(data)).load()
    except UnsafePickleError as exc:
        raise UnsafePickleError(exc.message, path) from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, IndexError) as exc:
        raise CorruptFileError(f"not a readable pickle: {exc}", path) from None


# --- typed records -----------------------------------------------------------------------------


Vec3 = tuple[float, float, float]


def _vec(d: Any, what: str) -> Vec3:
    try:
        return (float(d["x"]), float(d["y"]), float(d["z"]))
    except (KeyError, TypeError, ValueError):
        raise CorruptFileError(f"{what} is not an {{x, y, z}} mapping: {d!r}") from None


def _xyz(v: Vec3) -> dict[str, float]:
    return {"x": v[0], "y": v[1], "z": v[2]}


@dataclass(frozen=True)
class ObjectPose:
    """An object's pose in Unity's frame: position (m) and Euler rotation (degrees, Unity order)."""

    name: str
    position: Vec3
    rotation: Vec3

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObjectPose:
        name = d.get("objectName", d.get("name"))
        if not isinstance(name, str):
            raise CorruptFileError(f"object pose without a name: {d!r}")
        return cls(name, _vec(d.get("position"), name), _vec(d.get("rotation"), name))

    def to_thor(self) -> dict[str, Any]:
        """The entry ``SetObjectPoses`` takes."""
        return {
            "objectName": self.name,
            "position": _xyz(self.position),
            "rotation": _xyz(self.rotation),
        }

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "position": list(self.position), "rotation": list(self.rotation)}


@dataclass(frozen=True)
class OpenableData:
    """An openable whose openness differs between the phases."""

    name: str
    object_id: str
    start_openness: float
    target_openness: float

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> OpenableData:
        try:
            return cls(
                str(d.get("objectName", d["name"])),
                str(d.get("objectId", "")),
                float(d["start_openness"]),
                float(d["target_openness"]),
            )
        except (KeyError, TypeError, ValueError):
            raise CorruptFileError(f"bad openable entry: {d!r}") from None

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "object_id": self.object_id,
            "start_openness": self.start_openness,
            "target_openness": self.target_openness,
        }


@dataclass(frozen=True)
class RoomREpisode:
    """One RoomR rearrangement: where the agent starts and every object's two poses.

    ``target_poses`` is the walkthrough (goal) state, ``starting_poses`` the unshuffle start.
    Positions are Unity (left-handed, y up) metres; ``agent_rotation_deg`` is the yaw.
    """

    scene: str
    stage: str
    index: int
    agent_position: Vec3
    agent_rotation_deg: float
    starting_poses: tuple[ObjectPose, ...]
    target_poses: tuple[ObjectPose, ...]
    openable_data: tuple[OpenableData, ...]
    object_rearrangement_count: int
    position_diff_count: int
    open_diff_count: int
    pose_diff_energy: float

    @property
    def episode_id(self) -> str:
        return f"{self.scene}__{self.stage}__{self.index}"

    @classmethod
    def from_raw(cls, scene: str, stage: str, index: int, d: Any) -> RoomREpisode:
        if not isinstance(d, dict) or any(k not in d for k in EPISODE_KEYS):
            missing = [k for k in EPISODE_KEYS if not isinstance(d, dict) or k not in d]
            raise CorruptFileError(f"episode {scene}__{stage}__{index} lacks keys {missing}")
        try:
            return cls(
                scene=scene,
                stage=stage,
                index=int(index),
                agent_position=_vec(d["agent_position"], "agent_position"),
                agent_rotation_deg=float(d["agent_rotation"]),
                starting_poses=tuple(ObjectPose.from_dict(p) for p in d["starting_poses"]),
                target_poses=tuple(ObjectPose.from_dict(p) for p in d["target_poses"]),
                openable_data=tuple(OpenableData.from_dict(o) for o in d["openable_data"]),
                object_rearrangement_count=int(d["object_rearrangement_count"]),
                position_diff_count=int(d["position_diff_count"]),
                open_diff_count=int(d["open_diff_count"]),
                pose_diff_energy=float(d["pose_diff_energy"]),
            )
        except (TypeError, ValueError) as exc:
            raise CorruptFileError(f"episode {scene}__{stage}__{index}: {exc}") from None

    def to_params(self) -> dict[str, Any]:
        """Plain JSON values (stored in ``EpisodeSpec.world_params``)."""
        return {
            "roomr_version": 2023,
            "scene": self.scene,
            "stage": self.stage,
            "index": self.index,
            "agent_position": list(self.agent_position),
            "agent_rotation_deg": self.agent_rotation_deg,
            "starting_poses": [p.to_dict() for p in self.starting_poses],
            "target_poses": [p.to_dict() for p in self.target_poses],
            "openable_data": [o.to_dict() for o in self.openable_data],
            "object_rearrangement_count": self.object_rearrangement_count,
            "position_diff_count": self.position_diff_count,
            "open_diff_count": self.open_diff_count,
            "pose_diff_energy": self.pose_diff_energy,
        }

    @classmethod
    def from_params(cls, d: dict[str, Any]) -> RoomREpisode:
        def pose(p: dict[str, Any]) -> ObjectPose:
            return ObjectPose(p["name"], tuple(p["position"]), tuple(p["rotation"]))  # type: ignore[arg-type]

        try:
            return cls(
                scene=d["scene"],
                stage=d["stage"],
                index=int(d["index"]),
                agent_position=tuple(d["agent_position"]),  # type: ignore[arg-type]
                agent_rotation_deg=float(d["agent_rotation_deg"]),
                starting_poses=tuple(pose(p) for p in d["starting_poses"]),
                target_poses=tuple(pose(p) for p in d["target_poses"]),
                openable_data=tuple(
                    OpenableData(
                        o["name"], o["object_id"], o["start_openness"], o["target_openness"]
                    )
                    for o in d["openable_data"]
                ),
                object_rearrangement_count=int(d["object_rearrangement_count"]),
                position_diff_count=int(d["position_diff_count"]),
                open_diff_count=int(d["open_diff_count"]),
                pose_diff_energy=float(d["pose_diff_energy"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CorruptFileError(f"bad RoomR world_params: {exc}") from None


def pose_list_from_json(items: Iterable[dict[str, Any]]) -> list[ObjectPose]:
    """Parse a list of ``{name, position, rotation}`` entries (RoomR's pose-list shape)."""
    return [ObjectPose.from_dict(d) for d in items]


# --- files ---------------------------------------------------------------------------------------


def _scene_key(scene: str) -> tuple[int, str]:
    m = re.search(r"(\d+)", scene)
    return (int(m.group(1)) if m else 1 << 30, scene)


def _read_gzip(path: Path) -> bytes:
    try:
        return gzip.decompress(path.read_bytes())
    except FileNotFoundError:
        raise NotFoundError("RoomR file not found", path) from None
    except (OSError, EOFError, zlib.error) as exc:
        raise CorruptFileError(f"not a gzip file: {exc}", path) from None


def _parse(raw: Any, stage_hint: str, path: Path) -> list[RoomREpisode]:
    if not isinstance(raw, dict):
        raise CorruptFileError(f"expected a dict of scenes, got {type(raw).__name__}", path)
    episodes: list[RoomREpisode] = []
    for scene in sorted(raw, key=_scene_key):
        items = raw[scene]
        if not isinstance(scene, str) or not isinstance(items, list):
            raise CorruptFileError(f"scene {scene!r} does not map to a list", path)
        for pos, d in enumerate(items):
            stage = d.get("stage", stage_hint) if isinstance(d, dict) else stage_hint
            index = d.get("index", pos) if isinstance(d, dict) else pos
            episodes.append(RoomREpisode.from_raw(scene, str(stage), int(index), d))
    episodes.sort(key=lambda e: (_scene_key(e.scene), e.index))
    return episodes


@functools.lru_cache(maxsize=8)
def _load_cached(path: str, mtime_ns: int, size: int) -> tuple[RoomREpisode, ...]:
    p = Path(path)
    stage_hint = p.name.split(".")[0]
    return tuple(_parse(load_plain_pickle(_read_gzip(p), p), stage_hint, p))


def load_roomr_file(path: str | Path) -> list[RoomREpisode]:
    """All episodes of one RoomR ``*.pkl.gz`` file, in split order (scene number, index)."""
    p = Path(path).expanduser().resolve()
    try:
        st = p.stat()
    except FileNotFoundError:
        raise NotFoundError("RoomR file not found", p) from None
    return list(_load_cached(str(p), st.st_mtime_ns, st.st_size))


def default_data_dirs() -> list[Path]:
    """Where RoomR files are looked for: ``$SPLATR_ROOMR_DIR``, ``~/.cache/splatr/roomr/2023``,
    and a ``shared/data/roomr/2023`` folder beside the repository checkout (development)."""
    dirs = []
    if os.environ.get(ENV_DATA_DIR):
        dirs.append(Path(os.environ[ENV_DATA_DIR]).expanduser())
    dirs.append(Path("~/.cache/splatr/roomr/2023").expanduser())
    dirs.append(Path(__file__).resolve().parents[2].parent / "shared" / "data" / "roomr" / "2023")
    return dirs


def find_split_file(split: str, data_dir: str | Path | None = None) -> Path:
    """The ``<split>.pkl.gz`` file of a split, from ``data_dir`` or the default folders."""
    if split not in SPLITS:
        raise UnknownEpisodeError(f"unknown RoomR split {split!r}; expected one of {SPLITS}")
    dirs = [Path(data_dir).expanduser()] if data_dir is not None else default_data_dirs()
    for d in dirs:
        f = d / f"{split}.pkl.gz"
        if f.is_file():
            return f
    where = ", ".join(str(d) for d in dirs)
    raise NotFoundError(
        f"RoomR split {split!r} not found (looked in {where}); set ${ENV_DATA_DIR} to the folder "
        "holding the 2023 *.pkl.gz files, or download them with "
        "recorders.ai2thor_world.roomr.fetch_roomr()"
    )


def load_split(split: str, data_dir: str | Path | None = None) -> list[RoomREpisode]:
    return load_roomr_file(find_split_file(split, data_dir))


def fetch_roomr(
    dest_dir: str | Path = "~/.cache/splatr/roomr/2023",
    splits: Sequence[str] = SPLITS,
    *,
    timeout_s: float = 60.0,
) -> list[Path]:
    """Download the official 2023 files from the ai2thor-rearrangement GitHub repository into
    ``dest_dir`` (sha256-checked, written atomically). Needs network; files already present
    and intact are kept."""
    import urllib.request

    dest = Path(dest_dir).expanduser()
    dest.mkdir(parents=True, exist_ok=True)
    out = []
    for split in splits:
        target = dest / f"{split}.pkl.gz"
        if (
            target.is_file()
            and hashlib.sha256(target.read_bytes()).hexdigest() == ROOMR_SHA256[split]
        ):
            out.append(target)
            continue
        url = ROOMR_BASE_URL + f"{split}.pkl.gz"
        log.info("downloading %s", url)
        try:
            with urllib.request.urlopen(url, timeout=timeout_s) as resp:
                data = resp.read()
        except OSError as exc:
            raise NotFoundError(f"could not download {url}: {exc}") from None
        digest = hashlib.sha256(data).hexdigest()
        if digest != ROOMR_SHA256[split]:
            raise CorruptFileError(
                f"downloaded {url} has sha256 {digest}, expected {ROOMR_SHA256[split]}"
            )
        fd, tmp = tempfile.mkstemp(dir=dest, suffix=".part")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, target)
        out.append(target)
    return out


# --- selectors -----------------------------------------------------------------------------------


_ID_RE = re.compile(r"^(?P<scene>[A-Za-z]+\d+)__(?P<stage>[a-z]+)__(?P<index>\d+)$")
_SAMPLE_RE = re.compile(r"^sample(?P<n>\d+)(?:s(?P<seed>\d+))?$")
_RANGE_RE = re.compile(r"^(?P<a>\d+)-(?P<b>\d+)$")


def parse_episode_id(episode_id: str) -> tuple[str, str, int]:
    m = _ID_RE.match(episode_id)
    if not m:
        raise UnknownEpisodeError(
            f"{episode_id!r} is not a RoomR episode id (scene__stage__index, e.g. FloorPlan301__val__0)"
        )
    return m["scene"], m["stage"], int(m["index"])


def sample_indices(n_total: int, n: int, seed: int = DEFAULT_SAMPLE_SEED) -> list[int]:
    """``n`` distinct positions of ``range(n_total)`` drawn with ``seed``, in increasing order."""
    if n > n_total:
        raise UnknownEpisodeError(f"cannot sample {n} of {n_total} episodes")
    rng = np.random.default_rng(seed)
    return sorted(int(i) for i in rng.choice(n_total, size=n, replace=False))


def _select_one(token: str, data_dir: str | Path | None) -> list[RoomREpisode]:
    tok = token.strip()
    if tok.startswith("roomr:"):
        tok = tok[len("roomr:") :]
    if _ID_RE.match(tok):
        scene, stage, index = parse_episode_id(tok)
        for ep in load_split(stage if stage in SPLITS else "combined", data_dir):
            if ep.scene == scene and ep.index == index and ep.stage == stage:
                return [ep]
        raise UnknownEpisodeError(f"no RoomR episode {tok!r}")
    split, _, rest = tok.partition(":")
    if split not in SPLITS:
        raise UnknownEpisodeError(
            f"bad RoomR selector {token!r}: expected roomr:<split>[:<i>|<i>-<j>|sample<N>|<scene>] "
            f"with split in {SPLITS}, or an episode id scene__stage__index"
        )
    eps = load_split(split, data_dir)
    if rest == "":
        return eps
    if rest.isdigit():
        i = int(rest)
        if i >= len(eps):
            raise UnknownEpisodeError(f"{token!r}: split {split} has {len(eps)} episodes")
        return [eps[i]]
    if m := _RANGE_RE.match(rest):
        a, b = int(m["a"]), int(m["b"])
        if a > b or b >= len(eps):
            raise UnknownEpisodeError(f"{token!r}: range must lie in 0-{len(eps) - 1}")
        return eps[a : b + 1]
    if m := _SAMPLE_RE.match(rest):
        seed = int(m["seed"]) if m["seed"] is not None else DEFAULT_SAMPLE_SEED
        return [eps[i] for i in sample_indices(len(eps), int(m["n"]), seed)]
    scene_eps = [e for e in eps if e.scene == rest]
    if scene_eps:
        return scene_eps
    raise UnknownEpisodeError(
        f"bad RoomR selector {token!r}: {rest!r} is no index, range, sample or scene"
    )


def select(selector: str, data_dir: str | Path | None = None) -> list[RoomREpisode]:
    """Episodes named by a selector (see the module docstring); duplicates are kept once."""
    out: list[RoomREpisode] = []
    seen: set[str] = set()
    for tok in selector.split(","):
        if not tok.strip():
            continue
        for ep in _select_one(tok, data_dir):
            if ep.episode_id not in seen:
                seen.add(ep.episode_id)
                out.append(ep)
    if not out:
        raise UnknownEpisodeError(f"selector {selector!r} names no episode")
    return out


def episode_seed(episode_id: str) -> int:
    """A stable 31-bit seed for an episode id (RoomR episodes are fixed; the seed only feeds
    randomised agents)."""
    return zlib.crc32(episode_id.encode()) & 0x7FFFFFFF


def to_episode_spec(ep: RoomREpisode, budget: StepBudget | None = None) -> EpisodeSpec:
    """The splatr episode spec of a RoomR episode (world ``ai2thor``, challenge camera)."""
    return EpisodeSpec(
        episode_id=ep.episode_id,
        world="ai2thor",
        room=ep.scene,
        split=ep.stage,
        index=ep.index,
        seed=episode_seed(ep.episode_id),
        budget=budget if budget is not None else StepBudget(),
        width=224,
        height=224,
        vfov_deg=90.0,
        world_params=ep.to_params(),
    )


def episode_from_spec(spec: EpisodeSpec, data_dir: str | Path | None = None) -> RoomREpisode:
    """The RoomR episode behind a spec: from its ``world_params``, else looked up by id."""
    if spec.world_params:
        return RoomREpisode.from_params(spec.world_params)
    return select(spec.episode_id, data_dir)[0]
