"""The floor: a checkerboard that fades out, lit per vertex by the stage's lights, with the planar shadow.

The floor covers most of a frame, and on Mesa's CPU rasteriser (llvmpipe) its per-pixel cost is the frame's: with
pyrender's own shader a 960×960 frame spent ≈ 90 % of its shading on the floor (a full metallic-roughness BRDF
per light per pixel, and with shadow mapping 36 depth look-ups more). Over a flat floor the lighting changes
slowly, so here it is evaluated per vertex of a 64 × 64 grid with the same BRDF (GGX distribution, Smith–Schlick
geometry, Schlick Fresnel, f0 = 0.04, as the metallic-roughness model defines it and as pyrender shades the
figures), split into the part that scales with the albedo and the specular part, each with and without the key
light. A fragment then costs two texture look-ups (the checker, the shadow mask of :mod:`pgr2m.render.shadow`) and
the display gamma: ``colour = albedo · (D − m · Dₖ) + (S − m · Sₖ)``, m the shadow coverage — the key light
removed where the figures block it, as shadow mapping does.

The floor stays a pyrender mesh (drawn in pyrender's order, blended into the background where it fades); only
its shader program is this module's, handed to pyrender's renderer when it asks for the floor's program.
"""

from __future__ import annotations

import logging

import numpy as np

from pgr2m.render.shading import BRDF_GLSL, LIGHTS_GLSL, program_class, route_programs

log = logging.getLogger(__name__)

__all__ = ["Floor", "checker_image", "srgb_to_linear", "MAX_TEXELS", "MAX_TILES"]

#: the floor texture's largest side (texels) and the most tiles a side it covers
MAX_TEXELS = 4096
MAX_TILES = 4096

GRID = 64  # vertices a side of the lit grid

_VERTEX = (
    """#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in vec2 texcoord_0;
layout(location = 3) in mat4 inst_m;
"""
    + LIGHTS_GLSL
    + """
uniform mat4 M;
uniform mat4 V;
uniform mat4 P;
uniform float roughness;
uniform vec4 shadow_u;  // shadow-mask s = dot(shadow_u, (world, 1)), t likewise
uniform vec4 shadow_v;

out vec2 uv_0;
out vec2 shadow_uv;
out vec4 light;  // per unit albedo: all lights; specular: all lights; the key light's share of each

"""
    + BRDF_GLSL
    + """
void main()
{
    vec4 world = M * inst_m * vec4(position, 1.0);
    gl_Position = P * V * world;
    uv_0 = texcoord_0;
    shadow_uv = vec2(dot(shadow_u, world), dot(shadow_v, world));
    vec3 n = normalize(mat3(M * inst_m) * normal);
    vec3 v = normalize(cam_pos - world.xyz);
    float r = clamp(roughness, 0.04, 1.0);
    vec2 key = vec2(0.0);
    vec2 all = vec2(ambient_light.g, 0.0);  // the stage's lights are white (grey ambient)
    for (int i = 0; i < n_directional_lights; i++) {
        key += directional_lights[i].intensity * directional_lights[i].color.g
            * brdf(n, v, -normalize(directional_lights[i].direction), r);
    }
    for (int i = 0; i < n_point_lights; i++) {
        vec3 to_light = point_lights[i].position - world.xyz;
        float d2 = dot(to_light, to_light);
        all += point_lights[i].intensity * point_lights[i].color.g / d2 * brdf(n, v, normalize(to_light), r);
    }
    all += key;
    light = vec4(all, key);
}
"""
)

_FRAGMENT = """#version 330 core
in vec2 uv_0;
in vec2 shadow_uv;
in vec4 light;

struct Material { vec4 base_color_factor; sampler2D base_color_texture; };
uniform Material material;
uniform sampler2D shadow_mask;
uniform float shadow_on;

out vec4 frag_color;

void main()
{
    vec4 albedo = material.base_color_factor * texture(material.base_color_texture, uv_0);  // linear
    float m = shadow_on * texture(shadow_mask, shadow_uv).r;
    vec3 c = albedo.rgb * (light.x - m * light.z) + vec3(light.y - m * light.w);
    frag_color = clamp(vec4(pow(max(c, vec3(0.0)), vec3(1.0 / 2.2)), albedo.a), 0.0, 1.0);
}
"""

_MASK_UNIT = 7  # texture unit of the shadow mask (pyrender binds the floor's checker to unit 0)


def _upload(mask: np.ndarray, new: bool) -> None:
    """(rows, cols) uint8 into the bound 2-D texture: reallocated when ``new``, else overwritten in place."""
    from OpenGL import GL

    rows, cols = mask.shape
    if new:
        GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_R8, cols, rows, 0, GL.GL_RED, GL.GL_UNSIGNED_BYTE, mask)
    else:
        GL.glTexSubImage2D(GL.GL_TEXTURE_2D, 0, 0, 0, cols, rows, GL.GL_RED, GL.GL_UNSIGNED_BYTE, mask)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """Invert the sRGB transfer function (IEC 61966-2-1), elementwise on values in [0, 1]."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def checker_image(
    x0: float, z0: float, n: int, tile: float, clear: float, colors, texels: int = 8
) -> np.ndarray:
    """Make the checker texture: RGBA (n·texels, n·texels, 4) uint8 of ``n`` × ``n`` tiles from (x0, z0).

    Rows run along x, columns along z; RGB the tiles' colours (sRGB in ``colors``) as linear albedo, alpha 1 up
    to ``clear`` m from the centre, then a smoothstep to 0 at the edge (so no floor edge is ever seen).
    """
    size = n * tile
    idx = np.arange(n * texels) // texels
    parity = (np.add.outer(idx, idx) + int(round(x0 / tile)) + int(round(z0 / tile))) % 2 == 0
    a, b = ((srgb_to_linear(np.array(c)) * 255).round().astype(np.uint8) for c in colors)
    img = np.empty((n * texels, n * texels, 4), dtype=np.uint8)     # RGBA: rows stay 4-byte aligned
    img[..., :3] = np.where(parity[..., None], a, b)
    c = ((np.arange(n * texels) + 0.5) / texels * tile - size / 2).astype(np.float32)  # texel centres, m
    dist = np.sqrt(np.add.outer(c**2, c**2))
    fade = np.clip((dist - clear) / max(size / 2 - clear, 1e-3), 0.0, 1.0)
    img[..., 3] = ((1.0 - fade * fade * (3 - 2 * fade)) * 255).round().astype(np.uint8)       # smoothstep
    return img


class Floor:
    """The floor mesh (``mesh``), its shader program and shadow mask; ``attach`` it to a pyrender renderer.

    ``center_xz``, ``half``: the square's centre and half side (m); ``clear``: radius (m) before it fades.
    """

    def __init__(
        self, center_xz: np.ndarray, half: float, clear: float, tile: float, colors, roughness: float
    ):
        import pyrender

        n = int(np.ceil(2 * half / tile))
        if n > MAX_TILES:                # a path of kilometres: the floor under its middle, said once
            log.warning("the motion travels %.0f m: the floor is drawn over the middle %.0f m of it",
                        2 * half, MAX_TILES * tile)
            n, half = MAX_TILES, MAX_TILES * tile / 2
            clear = min(clear, 0.9 * half)
        x0 = float(np.floor((center_xz[0] - half) / tile) * tile)
        z0 = float(np.floor((center_xz[1] - half) / tile) * tile)
        size = n * tile
        # the texture at most MAX_TEXELS a side: fewer texels a tile on a long path (sampled nearest, a tile's
        # edges stay sharp); 8 a tile made a 300 m walk's texture 4 GB and an hour's walk ran out of memory
        img = checker_image(x0, z0, n, tile, clear, colors, texels=int(np.clip(MAX_TEXELS // n, 1, 8)))
        sampler = pyrender.Sampler(magFilter=9728)  # GL_NEAREST up close; trilinear mipmaps far away
        tex = pyrender.Texture(source=img, source_channels="RGBA", sampler=sampler)
        mat = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0],
            baseColorTexture=tex,
            metallicFactor=0.0,
            roughnessFactor=roughness,
            alphaMode="BLEND",
        )
        g = np.linspace(0.0, 1.0, GRID)
        gx, gz = np.meshgrid(g, g, indexing="ij")  # (GRID, GRID): along x, along z
        pos = np.stack((x0 + size * gx, np.zeros_like(gx), z0 + size * gz), -1).reshape(-1, 3)
        uv = np.stack((gz, gx), -1).reshape(-1, 2)  # texture s runs along z, t along x
        i = (np.arange(GRID - 1)[:, None] * GRID + np.arange(GRID - 1)[None, :]).ravel()
        quads = np.stack(
            (i, i + 1, i + GRID + 1, i + GRID), -1
        )  # corners (x, z), (x, z+1), (x+1, z+1), (x+1, z)
        faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.uint32)  # facing +y
        self.primitive = pyrender.Primitive(
            positions=pos.astype(np.float32),
            normals=np.tile([0.0, 1.0, 0.0], (len(pos), 1)).astype(np.float32),
            texcoord_0=uv.astype(np.float32),
            indices=faces,
            material=mat,
        )
        self.mesh = pyrender.Mesh([self.primitive])
        self.roughness = float(roughness)
        self.shadow_on = 0.0
        self._shadow_uv = (np.zeros(4, np.float32), np.zeros(4, np.float32))
        self._mask: np.ndarray | None = None  # (rows, cols) uint8, uploaded at the next draw
        self._mask_shape: tuple[int, int] | None = None
        self._mask_tex: int | None = None
        floor = self

        class _Program(program_class()):
            def _bind(self):
                super()._bind()
                floor._bind_shadow(self)

        self.program = _Program(_VERTEX, _FRAGMENT)

    def attach(self, renderer) -> None:
        """Make pyrender's ``renderer`` (a ``pyrender.Renderer``) draw the floor with this module's program."""
        route_programs(renderer, {id(self.primitive): self.program})

    def set_shadow(self, mask: np.ndarray | None, frame=None, origin=None, texel: float = 0.0) -> None:
        """Set the next frame's shadow (None: no shadow).

        ``mask``: coverage (rows, cols) in [0, 1] whose texel (0, 0) starts at ``origin`` in the light frame's
        (u, v) (:class:`pgr2m.render.shadow.LightFrame`), ``texel`` m a side.
        """
        if mask is None:
            self.shadow_on, self._mask = 0.0, None
            return
        rows, cols = mask.shape
        self.shadow_on = 1.0
        self._mask = np.ascontiguousarray(np.round(mask * 255.0), dtype=np.uint8)
        su = np.append(frame.u, -origin[0]) / (cols * texel)
        sv = np.append(frame.v, -origin[1]) / (rows * texel)
        self._shadow_uv = (su.astype(np.float32), sv.astype(np.float32))

    def _bind_shadow(self, program) -> None:
        from OpenGL import GL

        if self._mask_tex is None:
            self._mask_tex = int(GL.glGenTextures(1))
            GL.glBindTexture(GL.GL_TEXTURE_2D, self._mask_tex)
            for p, val in (
                (GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR),
                (GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR),
                (GL.GL_TEXTURE_WRAP_S, GL.GL_CLAMP_TO_BORDER),
                (GL.GL_TEXTURE_WRAP_T, GL.GL_CLAMP_TO_BORDER),
            ):
                GL.glTexParameteri(GL.GL_TEXTURE_2D, p, val)
            GL.glTexParameterfv(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_BORDER_COLOR, np.zeros(4, np.float32))
            GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
            _upload(np.zeros((1, 1), np.uint8), new=True)
            self._mask_shape = (1, 1)
        GL.glActiveTexture(GL.GL_TEXTURE0 + _MASK_UNIT)
        GL.glBindTexture(GL.GL_TEXTURE_2D, self._mask_tex)
        if self._mask is not None:
            GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
            rows, cols = self._mask.shape
            if self._mask_shape != (rows, cols):
                _upload(self._mask, new=True)
                self._mask_shape = (rows, cols)
            else:
                _upload(self._mask, new=False)
            self._mask = None
        GL.glActiveTexture(GL.GL_TEXTURE0)
        program.set_uniform("shadow_mask", _MASK_UNIT)
        program.set_uniform("shadow_on", self.shadow_on)
        program.set_uniform("roughness", self.roughness)
        program.set_uniform("shadow_u", self._shadow_uv[0])
        program.set_uniform("shadow_v", self._shadow_uv[1])

    def delete(self) -> None:
        """Free the program and the mask texture (the renderer's context must be current)."""
        from OpenGL import GL

        if self._mask_tex is not None:
            GL.glDeleteTextures(1, [self._mask_tex])
            self._mask_tex = None
        self.program.delete()
