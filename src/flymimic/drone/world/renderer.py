"""Renderer selection: moderngl on EGL when a context can be made, else pybullet's TinyRenderer.

Both expose ``load(scene)``, ``render(eye, yaw) -> uint8 [H, W, 3]`` and ``close()``, and
both use the projection of :mod:`flymimic.drone.world.camera`.
"""

from __future__ import annotations

import os
import warnings
from typing import Protocol

import numpy as np

from flymimic.drone.world.camera import CameraConfig
from flymimic.drone.world.scene import SceneInstance

BACKENDS = ("auto", "gl", "tiny", "none")
_warned = False


class Renderer(Protocol):
    backend: str

    def load(self, scene: SceneInstance) -> None: ...

    def render(self, eye: np.ndarray, yaw: float) -> np.ndarray: ...

    def close(self) -> None: ...


def make_renderer(cam: CameraConfig, backend: str = "auto") -> Renderer:
    """A renderer for ``cam``.

    backend: ``"gl"`` (moderngl/EGL, error if unavailable), ``"tiny"`` (pybullet), or
    ``"auto"``: GL, falling back to TinyRenderer with one warning per process; ``"none"``
    returns black frames (for privileged policies, where only the state matters). The
    environment variable ``FLYMIMIC_RENDERER`` overrides ``"auto"``.
    """
    global _warned
    if backend == "auto":
        backend = os.environ.get("FLYMIMIC_RENDERER", "auto")
    if backend not in BACKENDS:
        raise ValueError(f"unknown renderer backend {backend!r}; expected one of {BACKENDS}")
    if backend == "none":
        return BlankRenderer(cam)
    if backend in ("auto", "gl"):
        try:
            from flymimic.drone.world.render_gl import GLRenderer

            return GLRenderer(cam)
        except Exception as err:  # noqa: BLE001 - any failure to get a context means "no EGL here"
            if backend == "gl":
                raise RuntimeError(f"moderngl/EGL renderer unavailable: {err}") from err
            if not _warned:
                warnings.warn(
                    f"flymimic.drone: no EGL context ({type(err).__name__}: {err}); "
                    "falling back to pybullet's TinyRenderer (slower, simpler shading). "
                    "Install libegl1 libegl-mesa0 libgl1-mesa-dri (scripts/system-deps.sh) "
                    "for the fast renderer.",
                    RuntimeWarning,
                    stacklevel=2,
                )
                _warned = True
    from flymimic.drone.world.render_tiny import TinyRenderer

    try:
        return TinyRenderer(cam)
    except ModuleNotFoundError as err:
        raise RuntimeError(
            f"the {backend!r} renderer needs pybullet ({err}): "
            "pip install 'flymimic[fallback-renderer]', or install EGL "
            "(scripts/system-deps.sh) for the OpenGL renderer"
        ) from None


class BlankRenderer:
    """Draws nothing: black frames of the right size, at no cost."""

    backend = "none"

    def __init__(self, cam: CameraConfig) -> None:
        self.frame = np.zeros((cam.height, cam.width, 3), dtype=np.uint8)

    def load(self, scene: SceneInstance) -> None:
        pass

    def render(self, eye: np.ndarray, yaw: float) -> np.ndarray:
        return self.frame.copy()

    def close(self) -> None:
        pass
