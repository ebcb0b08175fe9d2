"""Headless offscreen rendering of several cameras of one MuJoCo model.

MuJoCo's own ``mujoco.Renderer`` picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is
first imported and defaults to GLFW, which needs a display. Here the backend is chosen when a
renderer is created: ``MUJOCO_GL`` if the user set it, else EGL, else OSMesa. Both of those run
without a display (EGL falls back to Mesa's software rasteriser when there is no GPU).

The scene is updated once per frame and each camera only re-targets it, so two cameras cost
one scene update plus two rasterisations. :class:`SegmentationRenderer` renders one camera as
the id of the geom seen at each pixel.

Forking. Mesa's software rasteriser (llvmpipe) keeps worker threads in the EGL display's
screen, and a forked child has none of them: a child that renders on a display its parent had
initialised waits for them forever (in ``mjr_makeContext``). So: the envs make their renderer
on first use, never in ``__init__`` (gymnasium's ``AsyncVectorEnv`` builds one env in the
parent before forking its workers, and renders nothing with it); just before a fork, a parent
whose renderers are all closed shuts down the EGL display this module opened (its next render
re-opens it), so the child starts clean; and a child forked while one of its parent's
renderers was open (or after any OSMesa or other non-EGL context) raises a RuntimeError naming
the cure, starting the workers with ``"spawn"`` or ``"forkserver"``, instead of hanging.
"""

from __future__ import annotations

import importlib
import os
import sys

import mujoco
import numpy as np

HEADLESS_BACKENDS = ("egl", "osmesa")
FORKED_WITH_GL = (
    "this process was forked from one that was using OpenGL (a renderer open, or a display or "
    "non-EGL context it cannot shut down), and Mesa hangs when a forked child renders; close the "
    "parent's envs before forking, or start worker processes with the 'spawn' or 'forkserver' "
    "method (e.g. gym.make_vec(..., vector_kwargs={'context': 'forkserver'}))"
)
# This process's OpenGL use, for the fork handling (module docstring, "Forking"):
_live_contexts = 0  # contexts made here and not yet freed
_egl_display = None  # the EGL display this module opened (mujoco.egl's), while it is open
_other_backend_used = False  # a non-EGL context was made here: nothing can shut that down
_forked_with_gl = False  # forked from a parent whose OpenGL was still initialised


def live_contexts() -> int:
    """How many of this module's OpenGL contexts are open in this process."""
    return _live_contexts


def _gl_initialised() -> bool:
    egl = sys.modules.get("mujoco.egl")
    return _other_backend_used or (egl is not None and getattr(egl, "EGL_DISPLAY", None) is not None)


def _before_fork() -> None:
    """With none of this module's contexts open, shut down the EGL display it opened, so that
    the child starts with no Mesa state (this process re-opens it on its next render)."""
    global _egl_display
    egl = sys.modules.get("mujoco.egl")
    if _live_contexts or _egl_display is None or egl is None or egl.EGL_DISPLAY is not _egl_display:
        return
    try:
        if egl.EGL.eglGetCurrentContext():  # somebody else's context is current: leave it be
            return
        egl.EGL.eglTerminate(egl.EGL_DISPLAY)
        egl.EGL_DISPLAY = None  # mujoco.egl opens a new one for its next context
        _egl_display = None
    except Exception:  # noqa: BLE001 - then the child refuses to render instead (below)
        pass


def _after_fork_in_child() -> None:
    global _forked_with_gl, _live_contexts, _egl_display
    _forked_with_gl = _forked_with_gl or _gl_initialised()
    _live_contexts, _egl_display = 0, None  # the parent's contexts are not this process's


if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_before_fork, after_in_child=_after_fork_in_child)


def create_gl_context(width: int, height: int):
    """An offscreen OpenGL context, made current. Raises RuntimeError if no backend works, or
    in a child forked while its parent's OpenGL was in use (Mesa would hang)."""
    global _live_contexts, _egl_display, _other_backend_used
    if _forked_with_gl:
        raise RuntimeError(FORKED_WITH_GL)
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    backends = (requested,) if requested else HEADLESS_BACKENDS
    errors = []
    for backend in backends:
        try:
            module = importlib.import_module(f"mujoco.{backend}")
            had_display = getattr(module, "EGL_DISPLAY", None)
            context = module.GLContext(width, height)
            context.make_current()
        except Exception as err:  # noqa: BLE001 - report every backend's failure below
            errors.append(f"{backend}: {type(err).__name__}: {err}")
            continue
        if backend != "egl":
            _other_backend_used = True
        elif had_display is None:
            _egl_display = module.EGL_DISPLAY
        _live_contexts += 1
        return context
    raise RuntimeError(
        "could not create a headless OpenGL context for rendering ("
        + "; ".join(errors)
        + "). Install Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) or "
        "OSMesa (libosmesa6), or set MUJOCO_GL to a backend that works here, or use "
        'obs_mode="state", which renders nothing.'
    )


class _OffscreenRenderer:
    """A GL context and MuJoCo render context of ``model``'s offscreen buffer, sized for the
    largest image asked of it, and their teardown."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int):
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(
                f"image size {height}x{width} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offheight}x{model.vis.global_.offwidth}"
            )
        self._model = model
        self._gl = None
        self._gl = create_gl_context(width, height)
        self._pid = os.getpid()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=1000)

    def close(self) -> None:
        global _live_contexts
        if self._gl is None:
            return
        if self._pid != os.getpid():
            # inherited through fork(): its GL objects are the parent's, and touching them here
            # could hang (module docstring, "Forking"); just let go of them
            self._gl = None
            return
        # Free GL objects with this renderer's own context current: freeing them under another
        # renderer's context would delete *that* context's buffers (GL object ids coincide).
        try:
            self._gl.make_current()
            self._context.free()
            self._gl.free()
        finally:
            self._gl = None
            _live_contexts -= 1

    def _make_current(self) -> None:
        if self._gl is None:
            raise RuntimeError("this renderer is closed")
        if self._pid != os.getpid():
            raise RuntimeError(FORKED_WITH_GL)
        self._gl.make_current()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - at interpreter exit the EGL display is already gone
            pass


class MultiCameraRenderer(_OffscreenRenderer):
    """Renders named cameras of ``model`` to RGB (and optionally metric depth) arrays."""

    def __init__(self, model: mujoco.MjModel, views: dict[str, tuple[str, int, int]], depth: bool = False,
                 draw_last_group: int | None = None):
        """``views`` maps a view name -> (camera name, height, width); one camera may serve
        several views at different sizes. The geoms of ``draw_last_group`` (one of the groups
        drawn by default, 0-2) are drawn after all others: for a floor that most of the scene
        stands on, the software rasteriser then skips the parts of it that the rest hides
        instead of shading them first and drawing over them (the same pixels: the depth test
        keeps the nearest surface either way)."""
        super().__init__(model, max(h for _, h, _ in views.values()), max(w for _, _, w in views.values()))
        self._option = mujoco.MjvOption()
        self._last_option = None
        if draw_last_group is not None:
            self._last_option = mujoco.MjvOption()
            self._last_option.geomgroup[:] = 0
            self._last_option.geomgroup[draw_last_group] = self._option.geomgroup[draw_last_group]
            self._option.geomgroup[draw_last_group] = 0
        self._perturb = mujoco.MjvPerturb()
        self._views = {}
        for view, (camera, h, w) in views.items():
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = model.camera(camera).id
            rgb = np.empty((h, w, 3), dtype=np.uint8)
            z = np.empty((h, w), dtype=np.float32) if depth else None
            self._views[view] = (cam, mujoco.MjrRect(0, 0, w, h), rgb, z)
        extent = model.stat.extent
        self._near = model.vis.map.znear * extent
        self._far = model.vis.map.zfar * extent

    def render(self, data: mujoco.MjData, views) -> dict[str, tuple[np.ndarray, np.ndarray | None]]:
        """Returns {view: (rgb uint8 HxWx3, depth float32 HxW in metres or None)} (fresh copies)."""
        self._make_current()
        first = True
        out = {}
        for name in views:
            cam, viewport, rgb, z = self._views[name]
            if first:
                mujoco.mjv_updateScene(self._model, data, self._option, self._perturb, cam,
                                       mujoco.mjtCatBit.mjCAT_ALL, self._scene)
                if self._last_option is not None:
                    mujoco.mjv_addGeoms(self._model, data, self._last_option, self._perturb,
                                        mujoco.mjtCatBit.mjCAT_ALL, self._scene)
                first = False
            else:
                mujoco.mjv_updateCamera(self._model, data, cam, self._scene)
            mujoco.mjr_render(viewport, self._scene, self._context)
            mujoco.mjr_readPixels(rgb, z, viewport, self._context)
            depth = None
            if z is not None:
                # OpenGL depth buffer value -> distance along the view axis in metres.
                depth = self._near / (1.0 - z[::-1] * (1.0 - self._near / self._far))
            out[name] = (rgb[::-1].copy(), depth)
        return out

class SegmentationRenderer(_OffscreenRenderer):
    """Renders one camera of ``model`` as a map of the geom seen at each pixel.

    MuJoCo's segmentation mode paints every object in a flat colour that encodes its index in
    the scene's geom list; this decodes those to model geom ids. Sites are hidden (the TCP
    marker is invisible in RGB images but would be painted here); the geom groups shown are
    the RGB renderer's defaults, so a pixel's geom is the one the RGB image shows there.
    """

    def __init__(self, model: mujoco.MjModel, camera: str, height: int, width: int):
        super().__init__(model, height, width)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        self._option = mujoco.MjvOption()
        self._option.sitegroup[:] = 0
        self._perturb = mujoco.MjvPerturb()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = model.camera(camera).id
        self._viewport = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """(height, width) int32: the model geom id seen at each pixel, -1 where none is (the
        background, or a decoration that is not a geom)."""
        self._make_current()
        mujoco.mjv_updateScene(self._model, data, self._option, self._perturb, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._context)
        mujoco.mjr_readPixels(self._rgb, None, self._viewport, self._context)
        rgb = self._rgb[::-1].astype(np.int32)
        segment = rgb[..., 0] + (rgb[..., 1] << 8) + (rgb[..., 2] << 16)  # scene geom index + 1, 0 = none
        ids = self._scene_geom_ids()
        return ids[np.minimum(segment, len(ids) - 1)]

    def _scene_geom_ids(self) -> np.ndarray:
        """Model geom id of each scene geom, shifted by one: entry 0 (no geom) and the last
        entry (a colour no scene geom has) are -1."""
        geoms = self._scene.geoms
        ids = np.full(self._scene.ngeom + 2, -1, dtype=np.int32)
        for k in range(self._scene.ngeom):
            if geoms[k].objtype == mujoco.mjtObj.mjOBJ_GEOM:
                ids[k + 1] = geoms[k].objid
        return ids
