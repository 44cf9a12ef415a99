"""Offscreen rendering of a compiled room: RGB + metric depth in one pass, instance ids on demand.

The depth buffer read by ``mjr_readPixels`` maps [znear, zfar] to [0, 1] hyperbolically (or
reversed, per ``MjrContext.readDepthMap``); it is undone to metres along the optical axis. Images
come out of OpenGL bottom-up and are flipped to row 0 = top.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np


def _free(ctx: Any, gl: Any) -> None:
    """Release GL resources (also at interpreter exit: OSMesa prints a traceback otherwise)."""
    try:
        gl.make_current()
        ctx.free()
    finally:
        gl.free()


class OffscreenRenderer:
    """One GL context + MuJoCo render context for a model; render any camera of it."""

    def __init__(self, model: Any, max_width: int = 1024, max_height: int = 1024):
        import mujoco

        from .gl import context_class

        self._mj = mujoco
        self.model = model
        self._gl = context_class()(max_width, max_height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._finalizer = weakref.finalize(self, _free, self._ctx, self._gl)
        self._scene = mujoco.MjvScene(model, maxgeom=4000)
        self._opt = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG", "mjRND_HAZE"):
            self._scene.flags[getattr(mujoco.mjtRndFlag, flag)] = False

    def _update(self, data: Any, cam_id: int, groups: tuple[int, ...]) -> None:
        mj = self._mj
        self._opt.geomgroup[:] = np.asarray(groups, np.uint8)
        self._cam.fixedcamid = cam_id
        mj.mjv_updateScene(
            self.model, data, self._opt, self._pert, self._cam, mj.mjtCatBit.mjCAT_ALL, self._scene
        )

    def render(
        self,
        data: Any,
        cam_id: int,
        width: int,
        height: int,
        groups: tuple[int, ...],
        *,
        depth: bool = True,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """RGB uint8 [H, W, 3] and depth float32 [H, W] (metres along the optical axis)."""
        mj = self._mj
        self._gl.make_current()
        self._update(data, cam_id, groups)
        rect = mj.MjrRect(0, 0, width, height)
        self._scene.flags[mj.mjtRndFlag.mjRND_SEGMENT] = False
        self._scene.flags[mj.mjtRndFlag.mjRND_IDCOLOR] = False
        mj.mjr_render(rect, self._scene, self._ctx)
        rgb = np.empty((height, width, 3), np.uint8)
        zbuf = np.empty((height, width), np.float32) if depth else None
        mj.mjr_readPixels(rgb, zbuf, rect, self._ctx)
        rgb = rgb[::-1].copy()
        if zbuf is None:
            return rgb, None
        return rgb, self._linear_depth(zbuf[::-1], bool(self.model.cam_projection[cam_id] == 1))

    def _linear_depth(self, zbuf: np.ndarray, ortho: bool) -> np.ndarray:
        """Depth buffer -> metres along the optical axis (0 where nothing was hit)."""
        extent = self.model.stat.extent
        near = float(self.model.vis.map.znear * extent)
        far = float(self.model.vis.map.zfar * extent)
        z = zbuf.astype(np.float64)
        reversed_map = int(self._ctx.readDepthMap) == int(self._mj.mjtDepthMap.mjDEPTH_ZEROFAR)
        if reversed_map:
            z = 1.0 - z
        if ortho:
            out = near + z * (far - near)
        else:
            with np.errstate(divide="ignore"):
                out = near / (1.0 - z * (1.0 - near / far))
        out = out.astype(np.float32)
        out[~np.isfinite(out) | (out >= far * 0.999) | (out <= 0)] = 0.0
        return out

    def render_segmentation(
        self,
        data: Any,
        cam_id: int,
        width: int,
        height: int,
        groups: tuple[int, ...],
        geom_instance: np.ndarray,
    ) -> np.ndarray:
        """Instance ids int32 [H, W]: ``geom_instance[model geom]`` per pixel, 0 for none."""
        mj = self._mj
        self._gl.make_current()
        self._update(data, cam_id, groups)
        rect = mj.MjrRect(0, 0, width, height)
        self._scene.flags[mj.mjtRndFlag.mjRND_SEGMENT] = True
        self._scene.flags[mj.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mj.mjr_render(rect, self._scene, self._ctx)
            buf = np.empty((height, width, 3), np.uint8)
            mj.mjr_readPixels(buf, None, rect, self._ctx)
        finally:
            self._scene.flags[mj.mjtRndFlag.mjRND_SEGMENT] = False
            self._scene.flags[mj.mjtRndFlag.mjRND_IDCOLOR] = False
        img = buf[::-1].astype(np.int64)
        segid = img[..., 0] + (img[..., 1] << 8) + (img[..., 2] << 16)
        n = self._scene.ngeom
        lut = np.zeros(n + 2, np.int32)
        geom_type = int(mj.mjtObj.mjOBJ_GEOM)
        for i in range(n):
            g = self._scene.geoms[i]
            if g.segid >= 0 and g.objtype == geom_type and 0 <= g.objid < geom_instance.shape[0]:
                lut[g.segid + 1] = geom_instance[g.objid]
        segid[(segid < 0) | (segid > n + 1)] = 0
        return lut[segid]

    def close(self) -> None:
        self._finalizer()
