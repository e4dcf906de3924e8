"""The stage's own shader programs in place of pyrender's: a lean shading of the figures, and a program base.

pyrender's mesh shader handles every material, texture and light kind, and on Mesa's CPU rasteriser (llvmpipe) with
4× multisampling it was ≈ 55 % of a 960×960 frame (the figures' box only: ≈ 19 of 35 ms). The figures need far less:
an untextured metallic-roughness material with metallic 0, one directional light, one point light and the ambient.
:data:`FIGURE_FRAGMENT` evaluates exactly that — the same BRDF as pyrender's (GGX distribution, Smith–Schlick
geometry, Schlick Fresnel with f0 = 0.04 as a scalar, which it is for a dielectric) — per pixel.

:func:`program_class` is a pyrender ``ShaderProgram`` built from GLSL sources (not file names) that looks each
uniform's location up once: pyrender sets ≈ 40 uniforms per primitive and asks OpenGL for each location every time,
most of them (spot lights, emissive factors …) absent from these programs. :func:`route_programs` makes pyrender's
renderer draw chosen primitives with chosen programs.

Nothing here imports OpenGL before it is called (the back end is chosen first).
"""

from __future__ import annotations

from functools import cache

import numpy as np

__all__ = ["BRDF_GLSL", "LIGHTS_GLSL", "FIGURE_VERTEX", "FIGURE_FRAGMENT", "program_class", "figure_program",
           "route_programs"]

#: the camera and the lights as pyrender sets them (one directional, one point light at most), shared by the floor's
#: shader
LIGHTS_GLSL = """
struct DirectionalLight { vec3 color; float intensity; vec3 direction; };
struct PointLight { vec3 color; float intensity; float range; vec3 position; };

uniform vec3 cam_pos;
uniform vec3 ambient_light;
uniform DirectionalLight directional_lights[1];
uniform int n_directional_lights;
uniform PointLight point_lights[1];
uniform int n_point_lights;
"""

#: (diffuse per unit albedo, specular) reflected towards v from unit radiance arriving from l; pyrender's BRDF for
#: metallic 0 (its ``compute_brdf`` with f0 = 0.04 and c_diff = albedo · 0.96), shared by the floor's shader
BRDF_GLSL = """
const float PI = 3.141592653589793;
const float F0 = 0.04;  // a dielectric's reflectance at normal incidence

vec2 brdf(vec3 n, vec3 v, vec3 l, float r)
{
    vec3 h = normalize(l + v);
    float nl = clamp(dot(n, l), 0.001, 1.0);
    float nv = clamp(abs(dot(n, v)), 0.001, 1.0);
    float nh = clamp(dot(n, h), 0.0, 1.0);
    float vh = clamp(dot(v, h), 0.0, 1.0);
    float fresnel = F0 + (1.0 - F0) * pow(clamp(1.0 - vh, 0.0, 1.0), 5.0);
    float k = (r + 1.0) * (r + 1.0) / 8.0;
    float geometry = nv / (nv * (1.0 - k) + k) * nl / (nl * (1.0 - k) + k);
    float a2 = r * r * r * r;
    float q = nh * nh * (a2 - 1.0) + 1.0;
    float distribution = a2 / (PI * q * q);
    return nl * vec2((1.0 - fresnel) * (1.0 - F0) / PI, fresnel * geometry * distribution / (4.0 * nl * nv + 0.001));
}
"""

#: the figures' vertex shader: instanced unit meshes (attributes: position, normal, then the instance matrix)
FIGURE_VERTEX = """#version 330 core
layout(location = 0) in vec3 position;
layout(location = 1) in vec3 normal;
layout(location = 2) in mat4 inst_m;

uniform mat4 M;
uniform mat4 V;
uniform mat4 P;

out vec3 frag_position;
out vec3 frag_normal;

void main()
{
    mat4 m = M * inst_m;
    vec4 world = m * vec4(position, 1.0);
    gl_Position = P * V * world;
    frag_position = world.xyz;
    frag_normal = transpose(inverse(mat3(m))) * normal;  // instances scale bones unevenly
}
"""

FIGURE_FRAGMENT = (
    """#version 330 core
in vec3 frag_position;
in vec3 frag_normal;
"""
    + LIGHTS_GLSL
    + """
struct Material { vec4 base_color_factor; float roughness_factor; };

uniform Material material;

out vec4 frag_color;
"""
    + BRDF_GLSL
    + """
void main()
{
    vec4 base = material.base_color_factor;  // linear
    float r = clamp(material.roughness_factor, 0.04, 1.0);
    vec3 n = normalize(frag_normal);
    vec3 v = normalize(cam_pos - frag_position);
    vec3 diffuse = ambient_light;  // per unit albedo
    vec3 spec = vec3(0.0);
    for (int i = 0; i < n_directional_lights; i++) {
        vec2 b = directional_lights[i].intensity * brdf(n, v, -normalize(directional_lights[i].direction), r);
        diffuse += directional_lights[i].color * b.x;
        spec += directional_lights[i].color * b.y;
    }
    for (int i = 0; i < n_point_lights; i++) {
        vec3 to_light = point_lights[i].position - frag_position;
        vec2 b = point_lights[i].intensity / dot(to_light, to_light) * brdf(n, v, normalize(to_light), r);
        diffuse += point_lights[i].color * b.x;
        spec += point_lights[i].color * b.y;
    }
    vec3 c = base.rgb * diffuse + spec;
    frag_color = clamp(vec4(pow(c, vec3(1.0 / 2.2)), base.a), 0.0, 1.0);
}
"""
)


@cache
def program_class():
    """Return the ``ShaderProgram`` subclass of GLSL sources that sets uniforms only when needed (imports pyrender)."""
    from OpenGL import GL
    from pyrender.shader_program import ShaderProgram

    vec = {
        (1, "f"): GL.glUniform1fv, (2, "f"): GL.glUniform2fv, (3, "f"): GL.glUniform3fv, (4, "f"): GL.glUniform4fv,
        (1, "i"): GL.glUniform1iv, (2, "i"): GL.glUniform2iv, (3, "i"): GL.glUniform3iv, (4, "i"): GL.glUniform4iv,
    }  # fmt: skip

    class Program(ShaderProgram):
        """A program of GLSL sources.

        Each uniform's location is asked for once, absent uniforms cost nothing, and a uniform is sent only when
        its value changed: a program keeps its uniforms, and pyrender sets the camera and the lights again for
        every primitive.
        """

        def __init__(self, vertex_source: str, fragment_source: str) -> None:
            super().__init__(vertex_source, fragment_source)
            self._locations: dict[str, int] = {}
            self._values: dict[str, object] = {}

        def _load(self, shader_filename):
            return shader_filename  # the sources themselves, not file names

        def _add_to_context(self):
            self._locations, self._values = {}, {}
            super()._add_to_context()

        def set_uniform(self, name, value, unsigned=False):
            loc = self._locations.get(name)
            if loc is None:
                loc = self._locations[name] = int(GL.glGetUniformLocation(self._program_id, name))
            if loc == -1:
                return
            if isinstance(value, np.ndarray):
                if value.ndim == 2 and value.shape == (4, 4):
                    data = np.ascontiguousarray(value, np.float32)
                    if self._unchanged(name, data):
                        return
                    GL.glUniformMatrix4fv(loc, 1, GL.GL_TRUE, data)
                    return
                if value.ndim == 1 and value.size <= 4 and not unsigned:
                    kind = "i" if np.issubdtype(value.dtype, np.integer) else "f"
                    data = np.ascontiguousarray(value, np.int32 if kind == "i" else np.float32)
                    if self._unchanged(name, data):
                        return
                    vec[(value.size, kind)](loc, 1, data)
                    return
                self._values.pop(name, None)
                super().set_uniform(name, value, unsigned)  # anything else: pyrender's own way
            elif isinstance(value, (bool, int, np.integer)) and not unsigned:
                if not self._unchanged(name, ("i", int(value))):
                    GL.glUniform1i(loc, int(value))
            elif isinstance(value, (float, np.floating)):
                if not self._unchanged(name, ("f", float(value))):
                    GL.glUniform1f(loc, float(value))
            else:
                self._values.pop(name, None)
                super().set_uniform(name, value, unsigned)

        def _unchanged(self, name: str, value) -> bool:
            """Whether ``name`` holds ``value`` already; if not, remember it as set."""
            key = (value.dtype.char, value.tobytes()) if isinstance(value, np.ndarray) else value
            if self._values.get(name) == key:
                return True
            self._values[name] = key
            return False

    return Program


def figure_program():
    """Build (not yet compiled) the figures' program."""
    return program_class()(FIGURE_VERTEX, FIGURE_FRAGMENT)


def route_programs(renderer, programs: dict[int, object]) -> None:
    """Make pyrender's ``renderer`` shade each primitive in ``programs`` (by ``id``) with its program.

    Only the shaded (material) pass is rerouted; a program is compiled when first needed.
    """
    from pyrender.constants import ProgramFlags

    pick = renderer._get_primitive_program

    def program_for(primitive, flags, program_flags):
        program = programs.get(id(primitive))
        if program is not None and program_flags & ProgramFlags.USE_MATERIAL:
            if not program._in_context():
                program._add_to_context()
            return program
        return pick(primitive, flags, program_flags)

    renderer._get_primitive_program = program_for
