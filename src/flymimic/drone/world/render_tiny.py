"""Pip-only fallback renderer: pybullet's TinyRenderer (CPU software rasteriser, no EGL).

Used automatically when no EGL context can be created. It draws the same triangles as
:mod:`~flymimic.drone.world.render_gl` with the same view and projection matrices, so geometry
(and the projection test) agree pixel for pixel up to rasterisation; shading is simpler:
TinyRenderer's single directional light with its own shadows, flat-coloured ground, and
the sky gradient, fog and glare composited here from its depth and segmentation buffers.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from flymimic.drone.world.camera import CameraConfig, camera_axes, projection_matrix, view_matrix
from flymimic.drone.world.geometry import primitive_triangles
from flymimic.drone.world.scene import SceneInstance

_GROUND_HALF = 300.0


class TinyRenderer:
    backend = "pybullet-tinyrenderer"

    def __init__(self, cam: CameraConfig) -> None:
        import pybullet

        self.p = pybullet
        self.cam = cam
        self.client = pybullet.connect(pybullet.DIRECT)
        self.scene: SceneInstance | None = None

    def load(self, scene: SceneInstance) -> None:
        p, cid = self.p, self.client
        p.resetSimulation(physicsClientId=cid)
        self.scene = scene
        # one mesh body per colour: TinyRenderer's cost grows with the number of bodies
        by_colour: dict[tuple, list[np.ndarray]] = defaultdict(list)
        for prim in scene.primitives:
            pos, _ = primitive_triangles(prim, lod=1)
            key = tuple(round(c, 2) for c in prim.colour) + (prim.material == "emissive",)
            by_colour[key].append(pos)
        g = _GROUND_HALF
        ground = np.array(
            [[-g, -g, 0], [g, -g, 0], [g, g, 0], [-g, -g, 0], [g, g, 0], [-g, g, 0]], dtype=float
        )
        by_colour[("ground", *scene.ground.colour, False)] = [ground]
        self._unlit: dict[int, np.ndarray] = {}
        for key, blocks in by_colour.items():
            colour = key[1:-1] if key[0] == "ground" else key[:-1]
            verts = np.vstack(blocks)
            vs = p.createVisualShape(
                p.GEOM_MESH,
                vertices=verts.tolist(),
                indices=list(range(len(verts))),
                rgbaColor=[*colour, 1.0],
                physicsClientId=cid,
            )
            body = p.createMultiBody(baseMass=0, baseVisualShapeIndex=vs, physicsClientId=cid)
            if key[-1]:
                # TinyRenderer lights everything; unlit (emissive) bodies are painted afterwards
                self._unlit[body] = np.asarray(colour, dtype=np.float32)

    def render(self, eye: np.ndarray, yaw: float) -> np.ndarray:
        """Frame from camera centre ``eye`` [3] at ``yaw`` rad: uint8 [H, W, 3]."""
        if self.scene is None:
            raise RuntimeError("TinyRenderer.render before load(scene)")
        p, cam, lit = self.p, self.cam, self.scene.lighting
        eye = np.asarray(eye, dtype=float)
        view = view_matrix(eye, yaw, cam).T.flatten().tolist()  # pybullet wants column-major
        proj = projection_matrix(cam).T.flatten().tolist()
        _, _, rgba, depth, seg = p.getCameraImage(
            cam.width,
            cam.height,
            viewMatrix=view,
            projectionMatrix=proj,
            lightDirection=(np.asarray(lit["sun_dir"]) * 100.0).tolist(),
            lightColor=list(lit["sun_colour"]),
            lightAmbientCoeff=float(lit["ambient"]) + 0.2,
            lightDiffuseCoeff=float(lit["sun_intensity"]) * 0.7,
            lightSpecularCoeff=0.05,
            shadow=1,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=self.client,
        )
        rgb = np.asarray(rgba, dtype=np.float32).reshape(cam.height, cam.width, 4)[..., :3] / 255.0
        seg = np.asarray(seg).reshape(cam.height, cam.width)
        for body, colour in self._unlit.items():
            rgb[seg == body] = colour
        zbuf = np.asarray(depth, dtype=np.float32).reshape(cam.height, cam.width)
        n, fa = cam.near, cam.far
        z_lin = fa * n / (fa - (fa - n) * zbuf)  # OpenGL depth [0, 1] -> eye distance
        # view rays for sky colour and glare
        f, r, u = camera_axes(yaw, np.deg2rad(cam.tilt_deg))
        cols = (np.arange(cam.width) + 0.5 - cam.width / 2) / cam.focal
        rows = (cam.height / 2 - np.arange(cam.height) - 0.5) / cam.focal
        d = (
            f[None, None]
            + cols[None, :, None] * r[None, None]
            + rows[:, None, None] * u[None, None]
        )
        d /= np.linalg.norm(d, axis=2, keepdims=True)
        h = np.sqrt(np.clip(d[..., 2], 0.0, 1.0))[..., None]
        sky = (1 - h) * lit["sky_horizon"] + h * lit["sky_zenith"]
        fog = np.exp(-lit["fog_density"] * z_lin * np.linalg.norm(d / (d @ f)[..., None], axis=2))[
            ..., None
        ]
        img = np.where((seg < 0)[..., None], sky, fog * rgb + (1 - fog) * lit["fog_colour"])
        s = np.clip(d @ lit["sun_dir"], 0.0, 1.0)[..., None]
        img = img + lit["glare"] * lit["sun_colour"] * s**6
        return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    def close(self) -> None:
        try:
            self.p.disconnect(physicsClientId=self.client)
        except Exception:  # noqa: BLE001 - already gone
            pass
