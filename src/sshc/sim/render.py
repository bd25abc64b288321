"""Headless rendering of recorded runs: OpenGL backend choice, snapshots, GIF.

MuJoCo's offscreen renderer needs an OpenGL context. Without a display, ``egl`` works on CPU-only
machines with Mesa's llvmpipe (Debian: ``libegl1 libegl-mesa0 libgl1-mesa-dri``) and ``osmesa``
with ``libosmesa6``. :func:`select_gl_backend` honours ``MUJOCO_GL`` when it is set, and otherwise
tries ``egl`` then ``osmesa`` (then ``glfw`` when a display is set), each in a short-lived
subprocess, since a failing backend can abort the process that loads it; the first that renders a
frame is chosen and exported as ``MUJOCO_GL`` / ``PYOPENGL_PLATFORM`` for this process. Only one
backend can be used per process.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import mujoco

__all__ = ["GL_BACKENDS", "Renderer", "probe_backend", "save_gif", "save_png", "select_gl_backend"]

#: Backends tried, in order, when ``MUJOCO_GL`` is not set.
GL_BACKENDS: tuple[str, ...] = ("egl", "osmesa", "glfw")

_PROBE = """
import os, sys
os.environ["MUJOCO_GL"] = sys.argv[1]
os.environ.setdefault("PYOPENGL_PLATFORM", sys.argv[1] if sys.argv[1] != "glfw" else "")
import mujoco
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom type="sphere" size=".1"/></worldbody></mujoco>')
with mujoco.Renderer(m, 16, 16) as r:
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    r.update_scene(d)
    r.render()
print("ok")
"""

_chosen: str | None = None


def probe_backend(name: str, timeout: float = 60.0) -> bool:
    """Whether MuJoCo renders a frame with backend ``name`` (in a subprocess)."""
    env = dict(os.environ)
    env.pop("PYOPENGL_PLATFORM", None)
    try:
        out = subprocess.run(
            [sys.executable, "-c", _PROBE, name],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0 and out.stdout.strip().endswith("ok")


def select_gl_backend(candidates: Sequence[str] | None = None) -> str | None:
    """The OpenGL backend to render with, or None when none works (see the module docstring)."""
    global _chosen
    if _chosen is not None:
        return _chosen
    preset = os.environ.get("MUJOCO_GL", "").strip().lower()
    order: Sequence[str]
    if candidates is not None:
        order = candidates
    elif preset:
        order = (preset,)
    else:
        order = tuple(b for b in GL_BACKENDS if b != "glfw" or os.environ.get("DISPLAY"))
    for name in order:
        if probe_backend(name):
            os.environ["MUJOCO_GL"] = name
            if name in ("egl", "osmesa"):
                os.environ.setdefault("PYOPENGL_PLATFORM", name)
            _chosen = name
            return name
    return None


def _context_class(backend: str) -> Callable[[int, int], Any]:
    if backend == "egl":
        from mujoco.egl import GLContext as EglContext

        return EglContext
    if backend == "osmesa":
        from mujoco.osmesa import GLContext as OsmesaContext

        return OsmesaContext
    from mujoco.glfw import GLContext as GlfwContext

    return GlfwContext


class Renderer:
    """Offscreen RGB frames of a model at given ``qpos`` (a thin layer over MuJoCo's mjr API).

    Parameters
    ----------
    model : mujoco.MjModel
        The model to draw (a copy of its data is made per frame).
    backend : str
        From :func:`select_gl_backend`.
    width, height : int
        Frame size in pixels.
    camera : dict, optional
        Free-camera ``lookat`` (3,), ``distance``, ``azimuth``, ``elevation`` (degrees).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        backend: str,
        width: int = 480,
        height: int = 360,
        camera: dict[str, Any] | None = None,
    ) -> None:
        import mujoco

        self._mj = mujoco
        self.model = model
        self.width, self.height = int(width), int(height)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        self._gl = _context_class(backend)(self.width, self.height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = 1  # collision geoms too (the Shadow model hides them in group 4)
        self._opt.geomgroup[4] = 0
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam = camera or {}
        self._cam.lookat[:] = cam.get("lookat", model.stat.center)
        self._cam.distance = float(cam.get("distance", 1.2 * model.stat.extent))
        self._cam.azimuth = float(cam.get("azimuth", 150.0))
        self._cam.elevation = float(cam.get("elevation", -35.0))
        self._data = mujoco.MjData(model)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)

    def frame(self, qpos: np.ndarray) -> np.ndarray:
        """RGB image ``(height, width, 3)`` uint8 of the model at ``qpos``."""
        mj, d = self._mj, self._data
        d.qpos[:] = qpos
        mj.mj_forward(self.model, d)
        mj.mjv_updateScene(self.model, d, self._opt, None, self._cam, mj.mjtCatBit.mjCAT_ALL, self._scene)
        mj.mjr_render(self._rect, self._scene, self._ctx)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mj.mjr_readPixels(rgb, None, self._rect, self._ctx)
        return np.flipud(rgb).copy()

    def close(self) -> None:
        """Free the GL context."""
        self._ctx.free()
        self._gl.free()

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def save_png(path: Path, rgb: np.ndarray) -> None:
    """Write an RGB frame as PNG (Pillow)."""
    from PIL import Image

    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(rgb).save(path)


def save_gif(path: Path, frames: Sequence[np.ndarray], fps: float = 25.0) -> None:
    """Write RGB frames as a looping GIF (Pillow)."""
    from PIL import Image

    if not frames:
        raise ValueError("save_gif: no frames")
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
