"""The embedded MuJoCo world: rooms built from the LIBERO asset packages, rendered headless.

Module contents (see ``recorders/registry.py`` for what every backend provides):

- :class:`MujocoWorld` (``world.py``): the :class:`recorders.protocol.World` implementation;
- :func:`probe`, :func:`rooms`, :func:`episode_specs`, :func:`episode_spec`;
- ``layouts.py`` room layouts, ``assets.py`` asset loading and load-time fixes, ``meshes.py``
  simplified-mesh cache, ``gl.py`` headless GL selection (EGL then OSMesa), ``build.py`` room
  compilation, ``sim.py`` physics helpers, ``episodes.py`` the episode generator,
  ``render.py`` offscreen RGB/depth/segmentation.

Importing this package imports no MuJoCo; the GL backend is chosen before MuJoCo's first import.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import threading
from typing import TYPE_CHECKING, Any

from splatr_data.errors import SplatrError

from ..protocol import RoomInfo
from .episodes import SPLITS, episode_spec, episode_specs, seed_of
from .layouts import LAYOUTS

if TYPE_CHECKING:
    from .world import MujocoWorld

__all__ = [
    "SPLITS",
    "MujocoWorld",
    "episode_spec",
    "episode_specs",
    "probe",
    "rooms",
    "seed_of",
]

_probe_lock = threading.Lock()
_probe_result: tuple[bool, str] | None = None


def __getattr__(name: str) -> Any:
    if name == "MujocoWorld":
        from .world import MujocoWorld

        return MujocoWorld
    raise AttributeError(name)


def probe() -> tuple[bool, str]:
    """Whether the embedded world runs here (MuJoCo, assets, a GL backend), and a one-line why."""
    global _probe_result
    with _probe_lock:
        if _probe_result is not None:
            return _probe_result
        if importlib.util.find_spec("mujoco") is None:
            _probe_result = (
                False,
                "mujoco is not installed; install it with: pip install 'splatr[sim]'",
            )
            return _probe_result
        try:
            from . import gl
            from .assets import asset_root

            root = asset_root()
            backend = gl.select_backend()
        except SplatrError as exc:
            _probe_result = (False, str(exc))
            return _probe_result
        version = importlib.metadata.version("mujoco")
        _probe_result = (True, f"MuJoCo {version}, GL backend {backend}, assets {root}")
        return _probe_result


def rooms() -> list[RoomInfo]:
    """The rooms of the embedded world with their episode-id patterns."""
    return [
        RoomInfo(name, layout.description, f"{name}__<{'|'.join(SPLITS)}>__<index>")
        for name, layout in LAYOUTS.items()
    ]
