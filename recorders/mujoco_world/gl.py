"""Headless OpenGL backend selection for MuJoCo: EGL (Mesa) first, then OSMesa.

MuJoCo reads ``MUJOCO_GL`` when ``mujoco`` is first imported, so the choice must be made before
that import. Each candidate is tried in a short subprocess (a failed GL init can abort a
process); the first that creates a context wins and is exported as ``MUJOCO_GL``. A backend the
user set explicitly in ``MUJOCO_GL`` is respected. The result is cached per process.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading

from splatr_data.errors import RenderBackendError

log = logging.getLogger(__name__)

#: tried in order; value: Debian packages that provide it
CANDIDATES: dict[str, str] = {
    "egl": "libegl1 libgl1-mesa-dri libegl-mesa0",
    "osmesa": "libosmesa6",
}

_PROBE = """
import os, sys
os.environ["MUJOCO_GL"] = sys.argv[1]
if sys.argv[1] == "osmesa":
    os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
elif sys.argv[1] == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
import mujoco
ctx = mujoco.GLContext(16, 16)
ctx.make_current()
ctx.free()
print("ok")
"""

_lock = threading.Lock()
_selected: str | None = None
_errors: dict[str, str] = {}


def _try(backend: str, timeout_s: float = 60.0) -> str | None:
    """None if ``backend`` works, else a one-line reason."""
    env = dict(os.environ)
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE, backend],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=env,
        )
    except subprocess.TimeoutExpired:
        return f"{backend}: context creation timed out"
    if proc.returncode == 0 and proc.stdout.strip().endswith("ok"):
        return None
    lines = [ln for ln in (proc.stderr or proc.stdout).strip().splitlines() if ln.strip()]
    return f"{backend}: {lines[-1] if lines else f'exit {proc.returncode}'}"


def select_backend() -> str:
    """Choose and export ``MUJOCO_GL``; raise :class:`RenderBackendError` if none works."""
    global _selected
    with _lock:
        if _selected is not None:
            return _selected
        forced = os.environ.get("MUJOCO_GL", "").lower().strip() or None
        order = [forced] if forced else list(CANDIDATES)
        for backend in order:
            reason = _try(backend)
            if reason is None:
                if "mujoco" not in sys.modules:
                    os.environ["MUJOCO_GL"] = backend
                if backend in CANDIDATES and "OpenGL" not in sys.modules:
                    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
                _selected = backend
                log.info("MuJoCo GL backend: %s", backend)
                return backend
            _errors[backend] = reason
            log.info("GL backend unusable: %s", reason)
        tried = "; ".join(_errors[b] for b in order if b in _errors)
        pkgs = " or ".join(f"`{p}`" for p in CANDIDATES.values())
        raise RenderBackendError(
            f"no headless GL backend works ({tried}); install the Debian packages {pkgs} "
            "(apt-get install ...) or set MUJOCO_GL"
        )


def context_class() -> type:
    """The GL context class of the selected backend (works even if mujoco was imported first)."""
    backend = select_backend()
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco import GLContext
    except (ImportError, RuntimeError) as exc:
        raise RenderBackendError(
            f"GL backend {backend} cannot be loaded in this process ({exc}); set MUJOCO_GL="
            f"{backend} before anything imports mujoco or PyOpenGL"
        ) from exc
    return GLContext


def selected_backend() -> str | None:
    """The backend chosen so far in this process, or None."""
    return _selected
