"""OpenGL renderer (moderngl on a headless EGL context; Mesa's llvmpipe runs it on a CPU).

Per flight (``load``), everything that does not move is prepared once: the scene's
triangles in one vertex buffer (both levels of detail, grouped by material), a fragment
program specialised to each material used, and the sun's hard shadows baked into two
ground-plane shadow maps (every object triangle projected onto the ground along the sun
direction, p' = p - l p_z / l_z, rasterised top-down: a fine map near the target and a
coarse one over the whole flying area, side by side in one texture so a fragment samples
once). The sun and the scenery stay put during a flight.

Per frame (``render``), into an off-screen framebuffer, in an order that lets the depth
test skip the ground hidden behind objects and the sky hidden behind both:

1. objects: the primitives whose bounding spheres meet the view frustum (fine mesh near,
   coarse far), one indexed draw per material; Lambert shading (per vertex for plain matte
   objects, per fragment otherwise)
   ``base * (ambient + max(n.l, 0) I_sun)``, procedural surface patterns (grass and leaf
   noise, brick bond, snow), a mirror term for glass and metal (sky along the reflected
   ray plus a highlight), exponential fog ``mix(fog, colour, exp(-density * distance))``
   and a veiling glare ``glare * max(-v.l, 0)^6`` when the camera looks towards the sun;
   surfaces at ground level (the ground, patio slabs) are darkened by the baked shadow,
   ``colour * (1 - strength * shadow)``, before fog;
2. the ground, same shading;
3. sky where nothing was drawn: the view ray d of each pixel gets
   mix(horizon, zenith, sqrt(max(d_z, 0))) plus the sun disc.

Speed notes (llvmpipe, 144x256): a multi-draw costs ~50 us per command (and moderngl's
``render_indirect`` reads 5-integer commands, so 4-integer array commands get misread),
so culling is done in numpy and the visible primitives are drawn through an index buffer
in one call per material; llvmpipe evaluates both sides of shader branches, so each material
gets its own compiled program; its raster threads save about what their hand-offs cost at this
size, so ``LP_NUM_THREADS`` defaults to 0 (rasterise on the calling thread), which keeps
parallel worker processes from oversubscribing the cores.
"""

from __future__ import annotations

import os

import numpy as np

from flymimic.drone.world.camera import CameraConfig, camera_axes, projection_matrix, view_matrix
from flymimic.drone.world.geometry import (
    LOD_LEVELS,
    MATERIALS,
    bounding_spheres,
    mesh_vertices,
    vertex_counts,
)
from flymimic.drone.world.scene import SceneInstance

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
void main() { v_xy = in_xy; gl_Position = vec4(in_xy, 1.0, 1.0); }  // depth 1: behind everything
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
    vec3 c = sky_colour(d)
        + sun_colour * (pow(s, 900.0) * 3.0 + pow(s, 12.0) * 0.15 * sun_intensity);
    c += glare * sun_colour * pow(s, 6.0);
    frag = vec4(c, 1.0);
}
"""
)

_OBJ_VS = """
#version 330
uniform mat4 vp;
in vec3 in_pos; in vec3 in_normal; in vec3 in_colour;
out vec3 v_pos; out vec3 v_normal; out vec3 v_colour;
void main() {
    v_pos = in_pos; v_normal = in_normal; v_colour = in_colour;
    gl_Position = vp * vec4(in_pos, 1.0);
}
"""

# matte objects off the ground (trunks, canopies, walls, chairs: most of a frame's object
# pixels) are lit per vertex: their normals are per-face constant (boxes) or smooth over
# small facets, and fog and glare vary little across a triangle, so the picture is the
# same to within a grey level or so while the fragment stage only writes the colour
_OBJ_VS_LIT = (
    """
#version 330
"""
    + _COMMON
    + """
uniform mat4 vp; uniform vec3 eye; uniform float ambient; uniform vec3 fog_colour;
uniform float fog_density; uniform float glare;
in vec3 in_pos; in vec3 in_normal; in vec3 in_colour;
out vec3 v_colour;
void main() {
    vec3 to_eye = eye - in_pos;
    float dist = length(to_eye);
    float diff = max(dot(in_normal, sun_dir), 0.0);
    vec3 col = in_colour * (ambient + diff * sun_intensity * sun_colour);
    col = mix(fog_colour, col, exp(-fog_density * dist));
    col += glare * sun_colour * pow(max(dot(-to_eye / dist, sun_dir), 0.0), 6.0);
    v_colour = col;
    gl_Position = vp * vec4(in_pos, 1.0);
}
"""
)

_LIT_FS = """
#version 330
in vec3 v_colour; out vec4 frag;
void main() { frag = vec4(v_colour, 1.0); }
"""

# otherwise one program per (material, shadowed): MAT and SHADOWED are compile-time constants
_OBJ_FS = (
    _COMMON
    + """
uniform vec3 eye; uniform float ambient; uniform vec3 fog_colour; uniform float fog_density;
uniform float glare;
#if SHADOWED
uniform sampler2D shadow_atlas;  // [near map | far map] side by side
// 1 / near extent, 1 / far extent (full widths, m), strength, near-map distance
uniform vec4 shadow_map;
uniform float shadow_texel;  // half a texel of one map, in [0, 1] map coordinates
#endif
in vec3 v_pos; in vec3 v_normal; in vec3 v_colour;
out vec4 frag;
float hash(vec2 p) { return fract(sin(dot(p, vec2(127.1, 311.7))) * 43758.5453); }
float vnoise(vec2 p) {
    vec2 i = floor(p); vec2 f = fract(p); vec2 u = f * f * (3.0 - 2.0 * f);
    return mix(mix(hash(i), hash(i + vec2(1, 0)), u.x),
               mix(hash(i + vec2(0, 1)), hash(i + vec2(1, 1)), u.x), u.y);
}
void main() {
    vec3 to_eye = eye - v_pos;
    float dist = length(to_eye);
    vec3 V = to_eye / dist;
    vec3 base = v_colour;
    // patterns fade out with distance: beyond ~40 m they would only alias
    float fade = clamp(1.0 - dist / 40.0, 0.0, 1.0);
    vec2 q = v_pos.xy;
#if MAT == 1
    float k = 0.6 * vnoise(q * 5.0) + 0.4 * vnoise(q * 0.6);
    base *= mix(1.0, 0.7 + 0.6 * k, fade);
#elif MAT == 2
    vec2 b = q / vec2(0.22, 0.075);
    float row = floor(b.y);
    b.x += 0.5 * mod(row, 2.0);
    vec2 f = fract(b);
    float mortar = (f.x < 0.07 || f.y < 0.16) ? 1.0 : 0.0;
    vec3 brick = base * (0.8 + 0.4 * hash(floor(b)));
    base = mix(brick, mix(brick, vec3(0.55, 0.53, 0.5), mortar), fade);
#elif MAT == 3
    base *= mix(1.0, 0.92 + 0.08 * vnoise(q * 2.0), fade);
#elif MAT == 4
    float k = vnoise(q * 7.0);
    base = mix(base, base * vec3(1.35, 0.9, 0.55), k * fade);
    base *= 0.8 + 0.4 * vnoise(q * 1.3);
#endif
#if MAT == 7
    vec3 col = base;
#else
    vec3 n = normalize(v_normal);
    float diff = max(dot(n, sun_dir), 0.0);
    vec3 col = base * (ambient + diff * sun_intensity * sun_colour);
#if MAT == 5 || MAT == 6
    vec3 R = reflect(-V, n);
    col = mix(col, sky_colour(R) * (0.5 + 0.5 * sun_intensity), MAT == 5 ? 0.55 : 0.4);
    float spec = pow(max(dot(R, sun_dir), 0.0), MAT == 5 ? 300.0 : 40.0);
    col += spec * sun_intensity * sun_colour * (MAT == 5 ? 4.0 : 1.6);
#endif
#endif
#if SHADOWED
    // baked ground shadow: the fine map near the target, the coarse one beyond; one fetch
    vec2 un = q * shadow_map.x + 0.5;
    vec2 uf = q * shadow_map.y + 0.5;
    bool in_near = max(abs(un.x - 0.5), abs(un.y - 0.5)) < 0.5 - shadow_texel
        && dist < shadow_map.w;
    bool in_far = max(abs(uf.x - 0.5), abs(uf.y - 0.5)) < 0.5 - shadow_texel;
    vec2 uv = in_near ? vec2(0.5 * un.x, un.y) : vec2(0.5 + 0.5 * uf.x, uf.y);
    float sh = texture(shadow_atlas, uv).r * float(in_near || in_far);
    // only surfaces at ground level (the ground, slabs) facing up receive shadows
    sh *= step(v_pos.z, 0.035) * step(0.5, v_normal.z);
    col *= 1.0 - shadow_map.z * sh;
#endif
    col = mix(fog_colour, col, exp(-fog_density * dist));
    col += glare * sun_colour * pow(max(dot(-V, sun_dir), 0.0), 6.0);
    frag = vec4(col, 1.0);
}
"""
)

# shadow baking: object triangles projected along the sun onto the ground, seen from above
_BAKE_VS = """
#version 330
uniform vec3 sun_dir; uniform float inv_half;
in vec3 in_pos;
void main() {
    vec3 p = in_pos - sun_dir * (in_pos.z / max(sun_dir.z, 0.08));
    gl_Position = vec4(p.xy * inv_half, 0.0, 1.0);
}
"""

_BAKE_FS = """
#version 330
out float frag;
void main() { frag = 1.0; }
"""

_GROUND_HALF = 500.0  # m; beyond the far fog, so no edge is ever seen
_LOD_DISTANCE = 12.0  # m; nearer primitives get the fine mesh
# baked shadow maps centred on the target: (full width m, texels). Near: ~3 cm texels
# (+-16 m) where a chair's legs must still cast visible shadows; far: ~19 cm over the whole
# flying area (+-96 m). Baking both costs ~10-40 ms per flight, mostly filling tree shadows.
_SHADOW_NEAR = 32.0
_SHADOW_FAR = 192.0
_SHADOW_TEXELS = 1024  # per map; both share one texture, side by side, so a fragment fetches once
_SHADOW_NEAR_DISTANCE = (
    10.0  # m from the eye; farther ground samples the coarse map (less aliasing)
)
_VERTEX_FORMAT = (("in_pos", 3), ("in_normal", 3), ("in_colour", 3), ("in_material", 1))


def create_egl_context():  # noqa: ANN201 - moderngl.Context, imported lazily
    """A standalone headless context on EGL; raises when none can be made.

    Sets ``LP_NUM_THREADS=0`` (llvmpipe rasterises on the calling thread) unless the
    environment already chooses: at 144x256 the raster threads' hand-offs cost about what
    they save (measured here), and parallel workers would oversubscribe the cores.
    """
    import moderngl

    os.environ.setdefault("LP_NUM_THREADS", "0")
    ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
    _current[0] = ctx  # a new standalone context is made current
    return ctx


# the context current on this thread, as far as this module knows: several renderers in one
# process (two worlds, a test session) each have their own context, and GL calls go to
# whichever is current, so each renderer makes its own current before drawing
_current: list = [None]


def _activate(ctx) -> None:  # noqa: ANN001
    if _current[0] is not ctx:
        ctx.__enter__()  # makes it current (moderngl/glcontext); left current, not exited
        _current[0] = ctx


def _set(prog, name: str, value) -> None:  # noqa: ANN001
    """Set a uniform when the program uses it (specialised programs drop unused ones)."""
    u = prog.get(name, None)
    if u is not None:
        u.value = value


def _set_lighting(prog, lit: dict) -> None:  # noqa: ANN001
    """A flight's sun, sky, fog and shadow-map uniforms (``SceneInstance.lighting``)."""
    _set(prog, "sky_zenith", tuple(lit["sky_zenith"]))
    _set(prog, "sky_horizon", tuple(lit["sky_horizon"]))
    _set(prog, "sun_dir", tuple(lit["sun_dir"]))
    _set(prog, "sun_colour", tuple(lit["sun_colour"]))
    _set(prog, "sun_intensity", float(lit["sun_intensity"]))
    _set(prog, "glare", float(lit["glare"]))
    _set(prog, "ambient", float(lit["ambient"]))
    _set(prog, "fog_colour", tuple(lit["fog_colour"]))
    _set(prog, "fog_density", float(lit["fog_density"]))
    _set(prog, "shadow_atlas", 0)
    _set(prog, "shadow_texel", 0.5 / _SHADOW_TEXELS)
    _set(
        prog,
        "shadow_map",
        (
            1.0 / _SHADOW_NEAR,
            1.0 / _SHADOW_FAR,
            float(lit["shadow_strength"]),
            _SHADOW_NEAR_DISTANCE,
        ),
    )


class GLRenderer:
    """Renders :class:`SceneInstance` frames; one context per renderer (and per process)."""

    backend = "moderngl-egl"

    def __init__(self, cam: CameraConfig, ctx=None) -> None:  # noqa: ANN001
        import moderngl

        self.cam = cam
        self.ctx = ctx if ctx is not None else create_egl_context()
        _activate(self.ctx)
        c = self.ctx
        self.fbo = c.framebuffer(
            color_attachments=[c.renderbuffer((cam.width, cam.height), 3)],
            depth_attachment=c.depth_renderbuffer((cam.width, cam.height)),
        )
        self.sky_prog = c.program(vertex_shader=_SKY_VS, fragment_shader=_SKY_FS)
        self.bake_prog = c.program(vertex_shader=_BAKE_VS, fragment_shader=_BAKE_FS)
        self._programs: dict[tuple[int, bool, bool], object] = {}
        tri = np.array([-1, -1, 3, -1, -1, 3], dtype="f4")
        self.sky_vao = c.vertex_array(self.sky_prog, [(c.buffer(tri.tobytes()), "2f", "in_xy")])
        tex = c.texture((2 * _SHADOW_TEXELS, _SHADOW_TEXELS), 1, dtype="f1")
        tex.repeat_x = tex.repeat_y = False
        tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
        self._shadow_atlas = tex
        self._shadow_fbo = c.framebuffer(color_attachments=[tex])
        self._proj = projection_matrix(cam)
        self._tan_half = (cam.width / 2 / cam.focal, cam.height / 2 / cam.focal)
        a = np.arctan(cam.width / 2 / cam.focal)
        b = np.arctan(cam.height / 2 / cam.focal)
        self._frustum = (np.cos(a), np.sin(a), np.cos(b), np.sin(b))
        self._moderngl = moderngl
        self._buffers: list = []
        self._vaos: list = []
        self._draws: list = []
        self.scene: SceneInstance | None = None

    # ------------------------------------------------------------------ per flight

    def _program(self, material: int, shadowed: bool, per_vertex: bool = False):  # noqa: ANN202
        key = (material, shadowed, per_vertex)
        if key not in self._programs:
            if per_vertex:
                self._programs[key] = self.ctx.program(
                    vertex_shader=_OBJ_VS_LIT, fragment_shader=_LIT_FS
                )
            else:
                fs = (
                    f"#version 330\n#define MAT {material}\n#define SHADOWED {int(shadowed)}\n"
                    + _OBJ_FS
                )
                self._programs[key] = self.ctx.program(vertex_shader=_OBJ_VS, fragment_shader=fs)
        return self._programs[key]

    def _vao(self, prog, buf, index=None):  # noqa: ANN001, ANN202
        """Vertex array over interleaved [V, 10] vertices, skipping attributes ``prog`` dropped."""
        fmt, names = [], []
        for name, n in _VERTEX_FORMAT:
            if prog.get(name, None) is not None:
                fmt.append(f"{n}f")
                names.append(name)
            else:
                fmt.append(f"{n}x4")
        content = [(buf, " ".join(fmt), *names)]
        if index is None:
            vao = self.ctx.vertex_array(prog, content)
        else:
            vao = self.ctx.vertex_array(prog, content, index_buffer=index, index_element_size=4)
        self._vaos.append(vao)
        return vao

    def _release(self) -> None:
        for v in self._vaos:
            v.release()
        for b in self._buffers:
            b.release()
        self._vaos, self._buffers, self._draws = [], [], []

    def _buffer(self, data: bytes | None = None, reserve: int = 0):  # noqa: ANN202
        buf = (
            self.ctx.buffer(data)
            if data is not None
            else self.ctx.buffer(reserve=max(reserve, 4), dynamic=True)
        )
        self._buffers.append(buf)
        return buf

    def load(self, scene: SceneInstance) -> None:
        """Upload a flight's geometry, compile its materials and bake its shadows (once per
        flight)."""
        _activate(self.ctx)
        self._release()
        self.scene = scene
        lit = scene.lighting
        self._shadows = float(lit["shadow_strength"]) > 0.0
        prims = scene.primitives
        mats = np.array([MATERIALS[p.material] for p in prims], dtype=np.int64)
        centre, radius = bounding_spheres(prims)
        self._centre, self._radius = centre, radius
        # ground-level surfaces (slabs): their material's program samples the shadow maps,
        # and they cast no shadow themselves
        # (a box's anchor is its centre; the other solids reach size z above their anchor)
        top = np.array(
            [p.anchor[2] + (p.size[2] / 2 if p.kind == "box" else p.size[2]) for p in prims]
        )
        ground_level = top < 0.05
        self._upload_objects(prims, mats, set(mats[ground_level].tolist()))
        self._upload_ground(scene)
        for prog in [self.sky_prog, *(self._programs[k] for k in self._programs)]:
            _set_lighting(prog, lit)
        used_progs = {
            id(p): p for p in [self._ground_prog] + [vao.program for vao in self._draws]
        }.values()
        self._per_frame_uniforms = [(p["vp"], p["eye"]) for p in used_progs]
        if self._shadows:
            casters = [p for p, flat in zip(prims, ground_level, strict=True) if not flat]
            self._bake_shadows(mesh_vertices(casters, 0), lit["sun_dir"])
        self.sky_prog["tan_half"].value = self._tan_half

    def _upload_objects(self, prims: list, mats: np.ndarray, low: set[int]) -> None:
        """One vertex buffer for every object, and a draw per material.

        The buffer is material-major, then level of detail, then primitive. A slot is
        (lod, primitive); key = lod * n + primitive indexes the per-frame selection mask.
        ``low``: the materials of ground-level surfaces (shadowed when shadows are on).
        """
        n = len(prims)
        per_lod = [mesh_vertices(prims, lod) for lod in range(LOD_LEVELS)] if n else []
        counts = (
            np.concatenate([vertex_counts(prims, lod) for lod in range(LOD_LEVELS)])
            if n
            else np.zeros(0, np.int64)
        )
        src_first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(
            np.int64
        )  # in the lod-major stack
        used = sorted(set(mats.tolist()))
        key = (
            np.concatenate(
                [np.flatnonzero(mats == m) + lod * n for m in used for lod in range(LOD_LEVELS)]
            ).astype(np.int64)
            if n
            else np.zeros(0, np.int64)
        )
        self._slot_key = key
        self._slot_count = counts[key]
        self._slot_start = np.concatenate([[0], np.cumsum(self._slot_count)[:-1]]).astype(np.int64)
        self._slot_rank = (
            np.searchsorted(np.array(used), mats[key % max(n, 1)]) if n else np.zeros(0, np.int64)
        )
        self._draws = []
        if not n:
            return
        total = int(self._slot_count.sum())
        rows = np.arange(total) + np.repeat(src_first[key] - self._slot_start, self._slot_count)
        verts = np.ascontiguousarray(np.vstack(per_lod)[rows], dtype="f4")
        vbuf = self._buffer(verts.tobytes())
        self._ibo = self._buffer(reserve=4 * total)
        shadowed = {m: m in low and self._shadows for m in used}
        per_vertex = {m: m == MATERIALS["matte"] and not shadowed[m] for m in used}
        self._draws = [
            self._vao(self._program(m, shadowed[m], per_vertex[m]), vbuf, self._ibo) for m in used
        ]

    def _upload_ground(self, scene: SceneInstance) -> None:
        """The ground plane: two triangles of the scene's ground material and colour."""
        g = _GROUND_HALF
        col = scene.ground.colour
        gm = MATERIALS[scene.ground.material]
        corners = [(-g, -g), (g, -g), (g, g), (-g, -g), (g, g), (-g, g)]
        ground = np.array([[x, y, 0.0, 0.0, 0.0, 1.0, *col, gm] for x, y in corners], dtype="f4")
        self._ground_prog = self._program(gm, self._shadows)
        self.ground_vao = self._vao(self._ground_prog, self._buffer(ground.tobytes()))

    def _bake_shadows(self, verts: np.ndarray, sun_dir) -> None:  # noqa: ANN001
        """Rasterise every (fine-mesh) object triangle's shadow on the ground into both maps."""
        mgl = self._moderngl
        c = self.ctx
        c.disable(mgl.DEPTH_TEST | mgl.BLEND)
        # only sun-facing triangles: they keep their counter-clockwise winding when projected
        # along the sun onto the ground and seen from above, and for closed solids (and our
        # open ones, whose missing bottoms face away from the sun) they cover the shadow once
        c.enable(mgl.CULL_FACE)
        self.bake_prog["sun_dir"].value = tuple(float(v) for v in sun_dir)
        buf = vao = None
        if len(verts):
            buf = c.buffer(np.ascontiguousarray(verts, dtype="f4").tobytes())
            vao = c.vertex_array(self.bake_prog, [(buf, "3f 7x4", "in_pos")])
        fbo = self._shadow_fbo
        fbo.use()
        fbo.clear(0.0, 0.0, 0.0, 0.0)
        if vao is not None:
            for k, width in enumerate((_SHADOW_NEAR, _SHADOW_FAR)):
                fbo.viewport = (k * _SHADOW_TEXELS, 0, _SHADOW_TEXELS, _SHADOW_TEXELS)
                self.bake_prog["inv_half"].value = 2.0 / width
                vao.render(mgl.TRIANGLES)
            fbo.viewport = (0, 0, 2 * _SHADOW_TEXELS, _SHADOW_TEXELS)
        c.disable(mgl.CULL_FACE)
        if vao is not None:
            vao.release()
            buf.release()

    # ------------------------------------------------------------------ per frame

    def _visible(self, centre: np.ndarray, radius: np.ndarray, eye: np.ndarray, axes) -> np.ndarray:  # noqa: ANN001
        """Mask [N] of bounding spheres that meet the view frustum.

        A sphere (centre in camera coordinates (x, y, z), radius rho) is outside the right
        plane when x cos(a) - z sin(a) > rho, a = hfov/2; likewise left, top and bottom.
        """
        d = centre - eye
        x, y, z = d @ axes[1], d @ axes[2], d @ axes[0]
        ca, sa, cb, sb = self._frustum
        return (
            (z > -radius)
            & (np.abs(x) * ca - z * sa <= radius)
            & (np.abs(y) * cb - z * sb <= radius)
        )

    def render(self, eye: np.ndarray, yaw: float) -> np.ndarray:
        """Frame from camera centre ``eye`` [3] at ``yaw`` rad: uint8 [H, W, 3], row 0 at the
        top."""
        if self.scene is None:
            raise RuntimeError("GLRenderer.render before load(scene)")
        _activate(self.ctx)
        mgl = self._moderngl
        cam = self.cam
        eye = np.asarray(eye, dtype=float)
        axes = camera_axes(yaw, np.deg2rad(cam.tilt_deg))
        vp_bytes = (
            (self._proj @ view_matrix(eye, yaw, cam, axes)).T.astype("f4").tobytes()
        )  # GLSL: column-major
        eye_t = (float(eye[0]), float(eye[1]), float(eye[2]))
        c = self.ctx
        self.fbo.use()
        c.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
        c.disable(mgl.BLEND)
        c.enable(mgl.DEPTH_TEST)
        c.depth_func = "<"
        for vp_u, eye_u in self._per_frame_uniforms:
            vp_u.write(vp_bytes)
            eye_u.value = eye_t
        if self._shadows:
            self._shadow_atlas.use(0)
        if self._draws:
            self._draw_objects(eye, axes)
        self.ground_vao.render(mgl.TRIANGLES)
        c.depth_func = "<="
        sp = self.sky_prog
        f, r, u = axes
        sp["cam_f"].value, sp["cam_r"].value, sp["cam_u"].value = tuple(f), tuple(r), tuple(u)
        self.sky_vao.render(mgl.TRIANGLES)
        data = self.fbo.read(components=3, alignment=1)
        img = np.frombuffer(data, dtype=np.uint8).reshape(cam.height, cam.width, 3)
        return np.ascontiguousarray(img[::-1])

    def _draw_objects(self, eye: np.ndarray, axes) -> None:  # noqa: ANN001
        """Draw the primitives in view, each at its level of detail, one call per material."""
        mgl, c = self._moderngl, self.ctx
        near = np.linalg.norm(self._centre - eye, axis=1) - self._radius < _LOD_DISTANCE
        vis = self._visible(self._centre, self._radius, eye, axes)
        sel = np.concatenate([vis & near, vis & ~near])[self._slot_key]
        slots = np.flatnonzero(sel)
        if not len(slots):
            return
        rank = self._slot_rank[slots]  # slots are in buffer order: grouped by material
        cnt = self._slot_count[slots]
        ends = np.cumsum(cnt)
        idx = np.arange(ends[-1], dtype=np.int64) + np.repeat(
            self._slot_start[slots] - (ends - cnt), cnt
        )
        self._ibo.write(idx.astype(np.uint32))
        bounds = np.concatenate([[0], ends])[np.searchsorted(rank, np.arange(len(self._draws) + 1))]
        # closed, outward-wound solids: culling back faces halves the fragment work
        c.enable(mgl.CULL_FACE)
        for vao, lo, hi in zip(self._draws, bounds[:-1], bounds[1:], strict=True):
            if hi > lo:
                vao.render(mgl.TRIANGLES, vertices=int(hi - lo), first=int(lo))
        c.disable(mgl.CULL_FACE)

    def close(self) -> None:
        """Release the GL objects and the context; closing twice is harmless."""
        if self.ctx is None:
            return
        _activate(self.ctx)
        self._release()
        self._shadow_fbo.release()
        self._shadow_atlas.release()
        self.fbo.release()
        self.ctx.release()
        self.ctx = None
        _current[0] = None
