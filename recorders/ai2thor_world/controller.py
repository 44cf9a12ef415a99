"""The challenge's AI2-THOR controller: settings, headless platform choice, build lookup, and a
clear error when no build can be had (AI2-THOR downloads its Unity build at run time).

``ai2thor`` is imported only inside the functions that need it.
"""

from __future__ import annotations

import ctypes.util
import glob
import logging
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from splatr_data.errors import SimulatorUnavailableError

log = logging.getLogger(__name__)

#: the AI2-THOR Rearrangement Challenge 2023 pins ai2thor 5.0.0 and this Unity build
THOR_VERSION = "5.0.0"
THOR_COMMIT_ID = "a9ccb07faf771377c9ff1615bfe7e0ad01968663"
PLATFORMS = ("Linux64", "CloudRendering")
ENV_BUILD = "SPLATR_AI2THOR_BUILD"
BUILD_OPTION = "--ai2thor-build PATH"


@dataclass(frozen=True)
class ControllerSettings:
    """``ai2thor.controller.Controller`` arguments; the defaults are the challenge's."""

    commit_id: str = THOR_COMMIT_ID
    width: int = 224
    height: int = 224
    field_of_view: float = 90.0
    grid_size: float = 0.25
    rotate_step_degrees: float = 90.0
    snap_to_grid: bool = True
    quality: str = "Very Low"
    visibility_distance: float = 1.5
    render_depth_image: bool = True
    render_instance_segmentation: bool = True
    fast_action_emit: bool = True
    #: the challenge's "enhanced physics determinism": physics paused, stepped per action
    physics_determinism: bool = True
    action_simulation_seconds: float = 0.26
    fixed_delta_time: float = 0.02
    #: round the RoomR start yaw to a multiple of 90 degrees (the challenge's configs do)
    force_axis_aligned_start: bool = True
    scene: str = "FloorPlan17_physics"

    def controller_kwargs(self) -> dict[str, Any]:
        return {
            "commit_id": self.commit_id,
            "width": self.width,
            "height": self.height,
            "fieldOfView": self.field_of_view,
            "gridSize": self.grid_size,
            "rotateStepDegrees": self.rotate_step_degrees,
            "snapToGrid": self.snap_to_grid,
            "quality": self.quality,
            "visibilityDistance": self.visibility_distance,
            "renderDepthImage": self.render_depth_image,
            "renderInstanceSegmentation": self.render_instance_segmentation,
            "fastActionEmit": self.fast_action_emit,
            "scene": self.scene,
        }

    def physics_kwargs(self) -> dict[str, float]:
        """Extra arguments of every agent action under physics determinism."""
        if not self.physics_determinism:
            return {}
        return {
            "actionSimulationSeconds": self.action_simulation_seconds,
            "fixedDeltaTime": self.fixed_delta_time,
        }

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# --- platform ------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlatformChoice:
    """How AI2-THOR will render: ``Linux64`` on an X display, or ``CloudRendering`` (Vulkan)."""

    name: str
    x_display: str | None = None
    gpu_device: int | None = None


def x_displays_with_glx(width: int = 224, height: int = 224) -> list[str]:
    """Open X displays (``:N.S``) that have GLX, as ai2thor's Linux64 platform needs."""
    if not glob.glob("/tmp/.X11-unix/X[0-9]*"):
        return []
    try:
        from ai2thor.platform import Linux64
    except ImportError:
        return []
    try:
        return list(Linux64._valid_x_displays(width, height))
    except Exception as exc:  # Xlib raises many kinds; none should stop the probe
        log.debug("X display check failed: %s", exc)
        return []


def has_vulkan() -> bool:
    return ctypes.util.find_library("vulkan") is not None


def has_gpu() -> bool:
    return bool(glob.glob("/dev/nvidia[0-9]*")) or shutil.which("nvidia-smi") is not None


def choose_platform(width: int = 224, height: int = 224) -> tuple[PlatformChoice | None, str]:
    """Pick a headless platform: Linux64 when an X display with GLX is open, CloudRendering
    when Vulkan and a GPU are present. Returns (choice, "") or (None, why not)."""
    env_display = os.environ.get("DISPLAY")
    displays = x_displays_with_glx(width, height)
    if env_display and any(d.startswith(env_display.split(".")[0]) for d in displays):
        return PlatformChoice("Linux64", x_display=env_display), ""
    if displays:
        return PlatformChoice("Linux64", x_display=displays[0]), ""
    if has_vulkan() and has_gpu():
        return PlatformChoice("CloudRendering", gpu_device=0), ""
    why = []
    why.append("no X display with GLX is open")
    why.append("no Vulkan driver (libvulkan1)" if not has_vulkan() else "no GPU")
    return None, " and ".join(why)


def resolve_platform(requested: str | None, width: int = 224, height: int = 224) -> PlatformChoice:
    """The platform to use: ``requested`` ("Linux64" / "CloudRendering") or the headless choice."""
    if requested is not None:
        if requested not in PLATFORMS:
            raise SimulatorUnavailableError(
                f"unknown AI2-THOR platform {requested!r}; expected one of {PLATFORMS}"
            )
        if requested == "Linux64":
            displays = x_displays_with_glx(width, height)
            return PlatformChoice(
                "Linux64", x_display=os.environ.get("DISPLAY") or (displays or [None])[0]
            )
        return PlatformChoice("CloudRendering", gpu_device=0)
    choice, why = choose_platform(width, height)
    if choice is None:
        raise SimulatorUnavailableError(
            f"AI2-THOR cannot render here: {why}; start an X server with GLX (e.g. "
            "`sudo ai2thor-xorg start`) or install libvulkan1 on a machine with a GPU"
        )
    return choice


# --- builds --------------------------------------------------------------------------------


def releases_dir() -> Path:
    return Path("~/.ai2thor/releases").expanduser()


def build_dir(platform: str, commit_id: str = THOR_COMMIT_ID) -> Path:
    """Where ai2thor keeps (or looks for) the build of ``platform`` at ``commit_id``."""
    return releases_dir() / f"thor-{platform}-{commit_id}"


def cached_builds(commit_id: str = THOR_COMMIT_ID) -> list[str]:
    """Platforms whose build for ``commit_id`` is already on disk."""
    return [p for p in PLATFORMS if build_dir(p, commit_id).is_dir()]


def local_build_path(local_build: str | Path | None) -> Path | None:
    """The local build executable given as an option or by ``$SPLATR_AI2THOR_BUILD``."""
    raw = local_build if local_build is not None else os.environ.get(ENV_BUILD)
    if not raw:
        return None
    p = Path(raw).expanduser()
    if p.is_dir():  # a build folder: the executable is named like the folder
        candidates = [p / p.name, *sorted(p.glob("thor-*"))]
        exe = next((c for c in candidates if c.is_file() and os.access(c, os.X_OK)), None)
        if exe is None:
            raise SimulatorUnavailableError(
                f"AI2-THOR build folder {p} holds no executable (expected {p / p.name})"
            )
        return exe
    if not p.is_file():
        raise SimulatorUnavailableError(f"AI2-THOR build {p} does not exist (from {BUILD_OPTION})")
    return p


BUILD_HOST = "s3-us-west-2.amazonaws.com"


def host_lookup(host: str, timeout_s: float = 1.5) -> bool | None:
    """Whether ``host`` resolves: True, False, or None when the resolver gave no answer within
    ``timeout_s`` (the lookup runs in a daemon thread, so a hanging resolver cannot stall us)."""
    import socket
    import threading

    result: list[bool] = []

    def lookup() -> None:
        try:
            socket.getaddrinfo(host, 80)
            result.append(True)
        except OSError:
            result.append(False)

    t = threading.Thread(target=lookup, daemon=True)
    t.start()
    t.join(timeout_s)
    return result[0] if result else None


def host_resolves(host: str, timeout_s: float = 1.5) -> bool:
    return host_lookup(host, timeout_s) is True


def offline_message(platform: str, commit_id: str, cause: str) -> str:
    """One line: what is wrong and what to do."""
    return (
        f"AI2-THOR {THOR_VERSION} build {commit_id[:8]} for {platform} is not on this machine and "
        f"could not be downloaded ({cause}). Connect to the network so ai2thor can fetch it, or "
        f"pre-seed {build_dir(platform, commit_id)}/ (copied from a machine that has it), or pass "
        f"a local build with {BUILD_OPTION} (or ${ENV_BUILD})."
    )


def is_missing_build_error(exc: BaseException) -> bool:
    """ai2thor's way of saying it could not find or download a build."""
    text = str(exc)
    return (isinstance(exc, ValueError) and "no build exists" in text) or "No build exists" in text


def start_controller(
    settings: ControllerSettings,
    *,
    local_build: str | Path | None = None,
    platform: str | None = None,
) -> Any:
    """Start ``ai2thor.controller.Controller`` with the challenge's settings.

    Raises :class:`SimulatorUnavailableError` with a one-line reason when ai2thor is missing,
    when it finds no build (offline, nothing cached) or when no platform can render.
    """
    try:
        import ai2thor
        import ai2thor.controller
        import ai2thor.platform
    except ImportError:
        raise SimulatorUnavailableError(
            f"the ai2thor package is not installed; pip install 'ai2thor=={THOR_VERSION}' "
            "(or splatr[ai2thor])"
        ) from None
    if getattr(ai2thor, "__version__", THOR_VERSION) not in (THOR_VERSION, None):
        log.warning(
            "ai2thor %s installed; the challenge uses %s", ai2thor.__version__, THOR_VERSION
        )

    exe = local_build_path(local_build)
    kwargs = settings.controller_kwargs()
    if platform is not None:
        choice, why = resolve_platform(platform, settings.width, settings.height), ""
    else:
        choice, why = choose_platform(settings.width, settings.height)
    if choice is not None:
        if choice.name == "CloudRendering":
            kwargs["platform"] = ai2thor.platform.CloudRendering
            kwargs["gpu_device"] = choice.gpu_device
        elif choice.x_display:
            kwargs["x_display"] = choice.x_display
    if exe is not None:
        kwargs["local_executable_path"] = str(exe)
        kwargs.pop("commit_id")

    plat_name = choice.name if choice is not None else "Linux64"
    # ai2thor looks the build up on its host with no timeout; where the resolver hangs, say so
    # now instead of hanging with it (a quick "no" still goes through ai2thor's own check)
    must_download = exe is None and plat_name not in cached_builds(settings.commit_id)
    if must_download and host_lookup(BUILD_HOST, timeout_s=2.0) is None:
        cause = f"no answer resolving {BUILD_HOST} within 2 s"
        if why:
            cause += f"; also: {why}"
        raise SimulatorUnavailableError(offline_message(plat_name, settings.commit_id, cause))
    t0 = time.monotonic()
    try:
        controller = ai2thor.controller.Controller(**kwargs)
    except Exception as exc:
        elapsed = time.monotonic() - t0
        log.debug("ai2thor Controller failed after %.2f s: %r", elapsed, exc)
        if is_missing_build_error(exc):
            cause = "offline or the build host is unreachable"
            if why:
                cause += f"; also: {why}"
            raise SimulatorUnavailableError(
                offline_message(plat_name, settings.commit_id, cause)
            ) from None
        if why:
            raise SimulatorUnavailableError(f"AI2-THOR cannot start: {why} ({exc})") from None
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SimulatorUnavailableError(f"AI2-THOR failed to start: {first_line}") from None
    return controller


def probe(local_build: str | Path | None = None) -> tuple[bool, str]:
    """Whether AI2-THOR can run here, and if not why (one line). Never touches the network."""
    try:
        import ai2thor  # noqa: F401
    except ImportError:
        return False, "the ai2thor package is not installed (pip install 'splatr[ai2thor]')"
    try:
        exe = local_build_path(local_build)
    except SimulatorUnavailableError as exc:
        return False, exc.message
    choice, why = choose_platform()
    if exe is not None:
        if choice is None:
            return False, f"local build {exe} found, but {why}"
        return True, f"local build {exe}, platform {choice.name}"
    cached = cached_builds()
    if choice is None:
        if cached:
            return False, f"build cached for {', '.join(cached)}, but {why}"
        return False, (
            f"no AI2-THOR build cached in {releases_dir()} (it downloads at first use, which "
            f"needs network; or pass {BUILD_OPTION}) and {why}"
        )
    if choice.name in cached:
        return True, f"build {THOR_COMMIT_ID[:8]} cached, platform {choice.name}"
    if host_resolves(BUILD_HOST):
        return True, f"platform {choice.name}; the build downloads at first use from {BUILD_HOST}"
    return False, (
        f"no {choice.name} build {THOR_COMMIT_ID[:8]} cached in {releases_dir()}: the first run "
        f"downloads it (needs network); or pre-seed {build_dir(choice.name)}/ or pass {BUILD_OPTION}"
    )
