"""OpenGL renderer (moderngl on a headless EGL context; Mesa's llvmpipe runs it on a CPU).

Three passes per frame into an off-screen framebuffer:

1. sky: a full-screen triangle; the view ray d of each pixel gets
   mix(horizon, zenith, sqrt(max(d_z, 0))) plus the sun disc;
2. ground and objects: Lambert shading ``base * (ambient + max(n.l, 0) I_sun)``, procedural
   surface patterns per material (grass and leaf noise, brick bond, snow), a mirror term for
   glass and metal (sky seen along the reflected ray plus a Blinn-Phong-like highlight),
   exponential fog ``mix(fog, colour, exp(-density * distance))`` and a veiling glare
   ``glare * max(-v.l, 0)^6`` when the camera looks towards the sun;
3. hard shadows: every object triangle projected onto the ground along the sun direction,
   p' = p - l p_z / l_z, drawn translucent black; the depth test hides shadows behind
   objects and stops overlapping shadow triangles from darkening a pixel twice.
"""

from __future__ import annotations

import numpy as np

from flymimic.drone.camera import CameraConfig, camera_axes, projection_matrix, view_matrix
from flymimic.drone.geometry import (
    LOD_LEVELS,
    MATERIALS,
    bounding_spheres,
    mesh_vertices,
    vertex_counts,
)
from flymimic.drone.scene import SceneInstance

_COMMON = """
uniform vec3 sky_zenith; uniform vec3 sky_horizon; uniform vec3 sun_dir;
uniform vec3 sun_colour; uniform float sun_intensity;
vec3 sky_colour(vec3 d) {
    float h = sqrt(clamp(d.z, 0.0, 1.0));
    return mix(sky_horizon, sky_zenith, h);
}
"""

_SKY_VS = """
#version 330
in vec2 in_xy;
out vec2 v_xy;
void main() { v_xy = in_xy; gl_Position = vec4(in_xy, 0.9999, 1.0); }
"""

_SKY_FS = (
    """
#version 330
"""
    + _COMMON
    + """
uniform vec3 cam_f; uniform vec3 cam_r; uniform vec3 cam_u;
uniform vec2 tan_half; uniform float glare;
in vec2 v_xy; out vec4 frag;
void main() {
    vec3 d = normalize(cam_f + v_xy.x * tan_half.x * cam_r + v_xy.y * tan_half.y * cam_u);
    float s = max(dot(d, sun_dir), 0.0);
    vec3 c = sky_colour(d) + sun_colour * (pow(s, 900.0) * 3.0 + pow(s, 12.0) * 0.15 * sun_intensity);
    c += glare * sun_colour * pow(s, 6.0);
    frag = vec4(c, 1.0);
}
"""
)

_OBJ_VS = """
#version 330
uniform mat4 vp;
in vec3 in_pos; in vec3 in_normal; in vec3 in_colour; in float in_material;
out vec3 v_pos; out vec3 v_normal; out vec3 v_colour; flat out int v_mat;
void main() {
    v_pos = in_pos; v_normal = in_normal; v_colour = in_colour;
    v_mat = int(in_material + 0.5);
    gl_Position = vp * vec4(in_pos, 1.0);
}
"""

_OBJ_FS = (
    """
#version 330
"""
    + _COMMON
    + """
uniform vec3 eye; uniform float ambient; uniform vec3 fog_colour; uniform float fog_density;
uniform float glare;
in vec3 v_pos; in vec3 v_normal; in vec3 v_colour; flat in int v_mat;
out vec4 frag;
float hash(vec2 p) { return fract(sin(dot(p, vec2(127.1, 311.7))) * 43758.5453); }
float vnoise(vec2 p) {
    vec2 i = floor(p); vec2 f = fract(p); vec2 u = f * f * (3.0 - 2.0 * f);
    return mix(mix(hash(i), hash(i + vec2(1, 0)), u.x), mix(hash(i + vec2(0, 1)), hash(i + vec2(1, 1)), u.x), u.y);
}
void main() {
    vec3 n = normalize(v_normal);
    vec3 to_eye = eye - v_pos;
    float dist = length(to_eye);
    vec3 V = to_eye / dist;
    vec3 base = v_colour;
    // patterns fade out with distance: beyond ~40 m they would only alias
    float fade = clamp(1.0 - dist / 40.0, 0.0, 1.0);
    vec2 q = v_pos.xy;
    if (v_mat == 1) {
        float k = 0.6 * vnoise(q * 5.0) + 0.4 * vnoise(q * 0.6);
        base *= mix(1.0, 0.7 + 0.6 * k, fade);
    } else if (v_mat == 2) {
        vec2 b = q / vec2(0.22, 0.075);
        float row = floor(b.y);
        b.x += 0.5 * mod(row, 2.0);
        vec2 f = fract(b);
        float mortar = (f.x < 0.07 || f.y < 0.16) ? 1.0 : 0.0;
        vec3 brick = base * (0.8 + 0.4 * hash(floor(b)));
        base = mix(brick, mix(brick, vec3(0.55, 0.53, 0.5), mortar), fade);
    } else if (v_mat == 3) {
        base *= mix(1.0, 0.92 + 0.08 * vnoise(q * 2.0), fade);
    } else if (v_mat == 4) {
        float k = vnoise(q * 7.0);
        base = mix(base, base * vec3(1.35, 0.9, 0.55), k * fade);
        base *= 0.8 + 0.4 * vnoise(q * 1.3);
    }
    vec3 col;
    if (v_mat == 7) {
        col = base;
    } else {
        float diff = max(dot(n, sun_dir), 0.0);
        col = base * (ambient + diff * sun_intensity * sun_colour);
        if (v_mat == 5 || v_mat == 6) {
            vec3 R = reflect(-V, n);
            float mirror = (v_mat == 5) ? 0.55 : 0.4;
            col = mix(col, sky_colour(R) * (0.5 + 0.5 * sun_intensity), mirror);
            float spec = pow(max(dot(R, sun_dir), 0.0), (v_mat == 5) ? 300.0 : 40.0);
            col += spec * sun_intensity * sun_colour * ((v_mat == 5) ? 4.0 : 1.6);
        }
    }
    col = mix(fog_colour, col, exp(-fog_density * dist));
    col += glare * sun_colour * pow(max(dot(-V, sun_dir), 0.0), 6.0);
    frag = vec4(col, 1.0);
}
"""
)

_SHADOW_VS = """
#version 330
uniform mat4 vp; uniform vec3 sun_dir;
in vec3 in_pos;
void main() {
    vec3 p = in_pos - sun_dir * (in_pos.z / max(sun_dir.z, 0.08));
    p.z = 0.03;  // just above the ground and a patio slab, below anything standing on them
    gl_Position = vp * vec4(p, 1.0);
}
"""

_SHADOW_FS = """
#version 330
uniform float strength;
out vec4 frag;
void main() { frag = vec4(0.0, 0.0, 0.0, strength); }
"""

_GROUND_HALF = 500.0
_LOD_DISTANCE = 12.0  # m; nearer primitives get the fine mesh
_SHADOW_RANGE = 35.0  # m; farther shadows are a few pixels and would cost full fill  # m; beyond the far fog, so no edge is ever seen


def create_egl_context():  # noqa: ANN201 - moderngl.Context, imported lazily
    """A standalone headless context on EGL; raises when none can be made."""
    import moderngl

    return moderngl.create_context(standalone=True, backend="egl", require=330)


class GLRenderer:
    """Renders :class:`SceneInstance` frames; one context per renderer (and per process)."""

    backend = "moderngl-egl"

    def __init__(self, cam: CameraConfig, ctx=None) -> None:  # noqa: ANN001
        import moderngl

        self.cam = cam
        self.ctx = ctx if ctx is not None else create_egl_context()
        c = self.ctx
        self.fbo = c.framebuffer(
            color_attachments=[c.renderbuffer((cam.width, cam.height), 3)],
            depth_attachment=c.depth_renderbuffer((cam.width, cam.height)),
        )
        self.sky_prog = c.program(vertex_shader=_SKY_VS, fragment_shader=_SKY_FS)
        self.obj_prog = c.program(vertex_shader=_OBJ_VS, fragment_shader=_OBJ_FS)
        self.shadow_prog = c.program(vertex_shader=_SHADOW_VS, fragment_shader=_SHADOW_FS)
        tri = np.array([-1, -1, 3, -1, -1, 3], dtype="f4")
        self.sky_vao = c.vertex_array(self.sky_prog, [(c.buffer(tri.tobytes()), "2f", "in_xy")])
        self._moderngl = moderngl
        self._buffers: list = []
        self._lods: list = []
        self.ground_vao = None
        self.scene: SceneInstance | None = None

    def _vao(self, prog, verts: np.ndarray, shadow: bool = False):  # noqa: ANN001, ANN202
        buf = self.ctx.buffer(np.ascontiguousarray(verts, dtype="f4").tobytes())
        self._buffers.append(buf)
        if shadow:
            return self.ctx.vertex_array(prog, [(buf, "3f 7x4", "in_pos")])
        return self.ctx.vertex_array(prog, [(buf, "3f 3f 3f 1f", "in_pos", "in_normal", "in_colour", "in_material")])

    def load(self, scene: SceneInstance) -> None:
        """Upload a flight's geometry (once per flight)."""
        for b in self._buffers:
            b.release()
        self._buffers = []
        self.scene = scene
        g = _GROUND_HALF
        col = scene.ground.colour
        m = float(MATERIALS[scene.ground.material])
        corners = [(-g, -g), (g, -g), (g, g), (-g, -g), (g, g), (-g, g)]
        ground = np.array([[x, y, 0.0, 0.0, 0.0, 1.0, *col, m] for x, y in corners], dtype="f4")
        self.ground_vao = self._vao(self.obj_prog, ground)
        prims = scene.primitives
        # per level of detail: object and shadow vertex arrays, and each primitive's vertex range
        self._lods = []
        for lod in range(LOD_LEVELS if prims else 0):
            verts = mesh_vertices(prims, lod)
            counts = vertex_counts(prims, lod)
            first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
            self._lods.append((self._vao(self.obj_prog, verts), self._vao(self.shadow_prog, verts, shadow=True), first, counts))
        self._centre, self._radius = bounding_spheres(prims)
        # a shadow falls beyond its object: cull it with a sphere around object and shadow
        sun = scene.lighting["sun_dir"]
        lz = max(float(sun[2]), 0.08)
        horiz = max(float(np.hypot(sun[0], sun[1])), 1e-9)
        top = self._centre[:, 2] + self._radius
        reach = top / lz * horiz
        self._shadow_centre = self._centre.copy()
        self._shadow_centre[:, :2] -= sun[:2] / horiz * (reach / 2)[:, None]
        self._shadow_centre[:, 2] = top / 2
        self._shadow_radius = self._radius + reach / 2 + top / 2
        self._shadows = float(scene.lighting["shadow_strength"]) > 0.0
        self._indirect = self.ctx.buffer(reserve=max(len(prims), 1) * 16, dynamic=True)
        self._buffers.append(self._indirect)
        lit = scene.lighting
        for prog in (self.sky_prog, self.obj_prog):
            prog["sky_zenith"].value = tuple(lit["sky_zenith"])
            prog["sky_horizon"].value = tuple(lit["sky_horizon"])
            prog["sun_dir"].value = tuple(lit["sun_dir"])
            prog["sun_colour"].value = tuple(lit["sun_colour"])
            prog["sun_intensity"].value = float(lit["sun_intensity"])
            prog["glare"].value = float(lit["glare"])
        self.obj_prog["ambient"].value = float(lit["ambient"])
        self.obj_prog["fog_colour"].value = tuple(lit["fog_colour"])
        self.obj_prog["fog_density"].value = float(lit["fog_density"])
        self.shadow_prog["sun_dir"].value = tuple(lit["sun_dir"])
        self.shadow_prog["strength"].value = float(lit["shadow_strength"])

    def _visible(self, centre: np.ndarray, radius: np.ndarray, eye: np.ndarray, axes, max_distance: float = np.inf) -> np.ndarray:  # noqa: ANN001
        """Mask [N] of bounding spheres that meet the view frustum (and lie within max_distance).

        A sphere (centre in camera coordinates (x, y, z), radius rho) is outside the right
        plane when x cos(a) - z sin(a) > rho, a = hfov/2; likewise left, top and bottom.
        """
        f, r, u = axes
        d = centre - eye
        x, y, z = d @ r, d @ u, d @ f
        a = np.arctan(self.cam.width / 2 / self.cam.focal)
        b = np.arctan(self.cam.height / 2 / self.cam.focal)
        return (
            (z > -radius)
            & (z < max_distance + radius)
            & (np.abs(x) * np.cos(a) - z * np.sin(a) <= radius)
            & (np.abs(y) * np.cos(b) - z * np.sin(b) <= radius)
        )

    def _draw(self, vao, first: np.ndarray, count: np.ndarray, mask: np.ndarray) -> None:  # noqa: ANN001
        """Draw the masked primitives in one indirect multi-draw: software rasterisation is
        vertex-bound, so skipping what is off screen is the main saving."""
        idx = np.flatnonzero(mask)
        if len(idx) == 0:
            return
        # one command per run of consecutive primitives
        starts = np.concatenate([[0], np.flatnonzero(idx[1:] != idx[:-1] + 1) + 1])
        cmds = np.zeros((len(starts), 4), dtype=np.uint32)
        cmds[:, 0] = np.add.reduceat(count[idx], starts)
        cmds[:, 1] = 1
        cmds[:, 2] = first[idx][starts]
        self._indirect.write(cmds.tobytes())
        vao.render_indirect(self._indirect, self._moderngl.TRIANGLES, count=len(cmds))

    def render(self, eye: np.ndarray, yaw: float) -> np.ndarray:
        """Frame from camera centre ``eye`` [3] at ``yaw`` rad: uint8 [H, W, 3], row 0 at the top."""
        if self.scene is None:
            raise RuntimeError("GLRenderer.render before load(scene)")
        mgl = self._moderngl
        cam = self.cam
        eye = np.asarray(eye, dtype=float)
        vp = (projection_matrix(cam) @ view_matrix(eye, yaw, cam)).astype("f4")
        vp_bytes = vp.T.tobytes()  # GLSL matrices are column-major
        axes = camera_axes(yaw, np.deg2rad(cam.tilt_deg))
        f, r, u = axes
        c = self.ctx
        self.fbo.use()
        c.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        c.disable(mgl.DEPTH_TEST | mgl.BLEND | mgl.CULL_FACE)
        sp = self.sky_prog
        sp["cam_f"].value, sp["cam_r"].value, sp["cam_u"].value = tuple(f), tuple(r), tuple(u)
        sp["tan_half"].value = (cam.width / 2 / cam.focal, cam.height / 2 / cam.focal)
        self.sky_vao.render(mgl.TRIANGLES)
        c.enable(mgl.DEPTH_TEST)
        c.depth_func = "<"
        op = self.obj_prog
        op["vp"].write(vp_bytes)
        op["eye"].value = tuple(float(v) for v in eye)
        self.ground_vao.render(mgl.TRIANGLES)
        if self._lods:
            near = np.linalg.norm(self._centre - eye, axis=1) - self._radius < _LOD_DISTANCE
            lod_of = [near, ~near]
            # closed, outward-wound solids: culling back faces halves the fragment work
            c.enable(mgl.CULL_FACE)
            vis = self._visible(self._centre, self._radius, eye, axes)
            for (vao, _, first, count), sel in zip(self._lods, lod_of, strict=True):
                self._draw(vao, first, count, vis & sel)
            if self._shadows:
                # a convex solid's front-facing and back-facing triangles each cover its
                # shadow once; culling one winding keeps the cover single (and halves the fill)
                c.enable(mgl.BLEND)
                c.blend_func = mgl.SRC_ALPHA, mgl.ONE_MINUS_SRC_ALPHA
                self.shadow_prog["vp"].write(vp_bytes)
                svis = self._visible(self._shadow_centre, self._shadow_radius, eye, axes, _SHADOW_RANGE)
                self._draw(self._lods[1][1], self._lods[1][2], self._lods[1][3], svis)
                c.disable(mgl.BLEND)
            c.disable(mgl.CULL_FACE)
        data = self.fbo.read(components=3, alignment=1)
        img = np.frombuffer(data, dtype=np.uint8).reshape(cam.height, cam.width, 3)
        return np.ascontiguousarray(img[::-1])

    def close(self) -> None:
        for b in self._buffers:
            b.release()
        self._buffers = []
        self.fbo.release()
        self.ctx.release()
