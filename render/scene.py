"""The stage: the figures (:mod:`pgr2m.render.figure`), a checkerboard floor, lights and shadows, one pyrender scene.

With 10 sections per capsule a 22-joint figure is ≈3k triangles, which keeps llvmpipe above 20 frames/s at
640×480; the figures are drawn by instancing for speed instead of skinning: nothing is re-uploaded to OpenGL after
the first frame.

Conventions are :mod:`pgr2m.geometry.rotations`' (Y up, metres). Colours are floats 0–1 (pyrender reads ints as 0–255).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pgr2m.render.backend import select_backend
from pgr2m.render.figure import Figure
from pgr2m.render.floor import Floor
from pgr2m.render.shading import figure_program, route_programs
from pgr2m.render.shadow import Casters, LightFrame, shadow_mask, shadow_window

__all__ = ["StageConfig", "Stage", "KEY_LIGHT_DIRECTION"]


# the key light's direction (from above front-left: shadows fall behind-right of the figures)
KEY_LIGHT_DIRECTION = np.array([-0.45, -1.0, -0.55])


@dataclass(frozen=True)
class StageConfig:
    """Look of the stage.

    Shadows: the figures' planar shadow on the floor along the key light (:mod:`pgr2m.render.shadow`), its edge
    ``shadow_softness_m`` wide.
    """

    shadows: bool = True
    capsule_sections: int = 10  # ≈3k triangles per 22-joint figure
    floor_tile_m: float = 0.5
    floor_colors: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.80, 0.81, 0.83),
        (0.64, 0.66, 0.69),
    )
    background: tuple[float, float, float] = (0.95, 0.96, 0.975)
    ambient: float = 0.38
    key_light: float = 3.2
    trail_color: tuple[float, float, float] = (0.85, 0.35, 0.15)
    shadow_softness_m: float = 0.03


def _trail_mesh(path_xz: np.ndarray, color: Sequence[float], width: float = 0.025):
    """Make a flat ribbon (2 triangles per step) just above the floor along a root path (T, 2)."""
    import pyrender

    p = np.asarray(path_xz, np.float64)
    keep = np.r_[True, np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-4]
    p = p[keep]
    if len(p) < 2:
        return None
    d = np.gradient(p, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    side = np.stack((-d[:, 1], d[:, 0]), 1) * width / 2
    left, right = p + side, p - side
    verts = np.empty((2 * len(p), 3), np.float32)
    verts[0::2, [0, 2]], verts[1::2, [0, 2]] = left, right
    verts[:, 1] = 0.004
    i = np.arange(len(p) - 1) * 2
    faces = np.concatenate([np.stack((i, i + 1, i + 2), 1), np.stack((i + 1, i + 3, i + 2), 1)]).astype(
        np.uint32
    )
    faces = np.concatenate([faces, faces[:, ::-1]])  # two-sided
    mat = pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[*color, 1.0], metallicFactor=0.0, roughnessFactor=1.0
    )
    prim = pyrender.Primitive(
        positions=verts,
        normals=np.tile([0, 1, 0], (len(verts), 1)).astype(np.float32),
        indices=faces,
        material=mat,
    )
    return pyrender.Mesh([prim])


class _InsertionOrderedSet(set):
    """A set that iterates in insertion order (the operations pyrender uses on its node sets)."""

    def __init__(self) -> None:
        super().__init__()
        self._order: dict = {}

    def add(self, item) -> None:
        super().add(item)
        self._order[item] = None

    def remove(self, item) -> None:
        super().remove(item)
        del self._order[item]

    def discard(self, item) -> None:
        super().discard(item)
        self._order.pop(item, None)

    def __iter__(self):
        return iter(list(self._order))


class Stage:
    """One scene: figures, a floor under them all, lights, a camera; ``render(t, pose)`` → (H, W, 3)."""

    def __init__(
        self,
        figures: Sequence[Figure],
        width: int,
        height: int,
        yfov: float,
        config: StageConfig = StageConfig(),
        backend: str | None = None,
        still_camera: np.ndarray | None = None,
    ) -> None:
        self.backend = select_backend(backend)
        import pyrender

        self.config = config
        self.figures = list(figures)
        self.width, self.height = int(width), int(height)
        self.scene = pyrender.Scene(bg_color=[*config.background, 1.0], ambient_light=[config.ambient] * 3)
        # pyrender keeps mesh nodes in a set and sorts them by node distance (equal here): draw in insertion order
        # instead, so depth ties (a foot touching the floor) resolve the same way in every run
        self.scene._mesh_nodes = _InsertionOrderedSet()
        allpos = np.concatenate([f.positions.reshape(-1, 3) for f in self.figures])
        lo, hi = allpos.min(0), allpos.max(0)
        center_xz = np.array([(lo[0] + hi[0]) / 2, (lo[2] + hi[2]) / 2])
        reach = float(np.hypot(hi[0] - lo[0], hi[2] - lo[2])) / 2  # the figures' radius on the floor
        half = reach + 9.0
        self._centre = (lo + hi) / 2
        frames = max(f.num_frames for f in self.figures)   # each frame's figures' centre (the fill's distance)
        now = np.stack([np.concatenate([f.positions[min(t, f.num_frames - 1)] for f in self.figures])
                        for t in range(frames)])                                           # (T, ΣJ, 3)
        self._centres = (now.min(axis=1) + now.max(axis=1)) / 2                             # (T, 3)
        self.floor = Floor(
            center_xz, half, reach + 1.5, config.floor_tile_m, config.floor_colors, roughness=0.95
        )
        self.scene.add(self.floor.mesh)
        self._trails: list[np.ndarray] = []  # the trails' points, for the multisampled box
        self._trail_prims = []
        for fig in self.figures:
            for node in fig.nodes:
                self.scene.add_node(node)
            if fig.style.trail:
                trail = _trail_mesh(fig.positions[:, 0, [0, 2]], config.trail_color)
                if trail is not None:
                    self.scene.add(trail)
                    self._trails.append(trail.primitives[0].positions.astype(np.float64))
                    self._trail_prims.append(trail.primitives[0])
        # key light from above front-left: shadows fall behind-right of the figures; a weak fill at the camera
        key = pyrender.DirectionalLight(color=np.ones(3), intensity=config.key_light)
        self.scene.add(key, pose=_look_dir(KEY_LIGHT_DIRECTION))
        self._light = LightFrame.of(KEY_LIGHT_DIRECTION)
        self._shadow_window = None
        if config.shadows:
            frames = max(f.num_frames for f in self.figures)
            self._casters = [
                _concat_casters([f.shadow_casters(t) for f in self.figures]) for t in range(frames)
            ]
            self._shadow_window = shadow_window(self._light, self._casters, config.shadow_softness_m)
        # the fill is a point light at the camera
        self.fill = pyrender.PointLight(color=np.ones(3), intensity=0.0)
        self.fill_node = self.scene.add(self.fill, pose=np.eye(4))
        self.camera = pyrender.PerspectiveCamera(
            yfov=yfov, aspectRatio=self.width / self.height, znear=0.05, zfar=200.0
        )
        self.camera_node = self.scene.add(self.camera, pose=np.eye(4))
        self._flags = pyrender.RenderFlags.NONE
        self._renderer = pyrender.OffscreenRenderer(self.width, self.height)
        self.floor.attach(self._renderer._renderer)
        # the figures (and trails): untextured, metallic 0, the stage's two lights — the lean program shades them
        self._figure_program = figure_program()
        lean = [p for f in self.figures for p, _, _ in f._prims] + self._trail_prims
        route_programs(
            self._renderer._renderer,
            {id(p): self._figure_program for p in lean if p.texcoord_0 is None and p.color_0 is None},
        )
        self._renderer._renderer._configure_main_framebuffer()
        self._readback = _Readback(self._renderer._renderer)
        self._yfov = float(yfov)
        # a camera that does not move: the floor without figures or shadow is drawn once (``_background``), and a
        # frame redraws only the box of its figures and their shadow over it
        self._still_camera = None if still_camera is None else np.array(still_camera, np.float64)
        self._background: np.ndarray | None = None

    def render(self, t: int, camera_pose: np.ndarray) -> np.ndarray:
        """Frame ``t`` seen from ``camera_pose`` (4×4 camera-to-world, looks down −Z) → (H, W, 3) uint8."""
        self._renderer._platform.make_current()
        still = self._still_camera is not None and np.array_equal(camera_pose, self._still_camera)
        if still and self._background is None:
            self._background = self._render_background(camera_pose)
        for fig in self.figures:
            fig.set_frame(t)
        if self._shadow_window is not None:
            w = self._shadow_window
            tc = min(max(t, 0), len(self._casters) - 1)
            mask = shadow_mask(self._light, self._casters[tc], w, tc, self.config.shadow_softness_m)
            self.floor.set_shadow(mask, self._light, w.origin[tc], w.texel)
        self._set_lights(camera_pose, None if still else t)
        if still:
            return self._over_background(t, camera_pose)
        return self._two_pass(t, camera_pose)

    def _set_lights(self, camera_pose: np.ndarray, t: int | None = None) -> None:
        """Put the camera and its fill light at ``camera_pose``, the fill set for the figures of frame ``t``.

        The fill gives them the key light's 35 % (``t`` None: at the whole motion's centre, for a camera that does
        not move and a stage drawn once). Measured from the whole motion's centre, a camera following a 30 s walk
        40 m along lit the figure from 20 m away as from 4: the figure and the floor around it came out white."""
        self.scene.set_pose(self.camera_node, camera_pose)
        self.scene.set_pose(self.fill_node, camera_pose)
        centre = self._centre if t is None else self._centres[min(max(t, 0), len(self._centres) - 1)]
        d2 = float(np.sum((camera_pose[:3, 3] - centre) ** 2))
        self.fill.intensity = self.config.key_light * 0.35 * d2  # the key light's 35 % at the figures

    def _render_background(self, camera_pose: np.ndarray) -> np.ndarray:
        """Render the stage without its figures and without shadow, 4× multisampled over the whole frame."""
        from pyrender.constants import RenderFlags

        r = self._renderer._renderer
        self._set_lights(camera_pose)
        self.floor.set_shadow(None)
        shown = [(node.mesh, node.mesh.is_visible) for f in self.figures for node in f.nodes]
        for mesh, _ in shown:
            mesh.is_visible = False
        self._readback.box, self._readback.skip = (0, 0, self.width, self.height), False
        self._readback.crop = False
        try:
            color, _ = r.render(self.scene, self._flags | RenderFlags.OFFSCREEN)
        finally:
            for mesh, visible in shown:
                mesh.is_visible = visible
        return color

    def _over_background(self, t: int, camera_pose: np.ndarray) -> np.ndarray:
        """Render frame ``t`` of a still camera: the figures' and shadow's box, 4× multisampled, over the background.

        The rest of the frame is the background's: the same floor under the same lights, with nothing on it.
        """
        import OpenGL.GL as gl
        from pyrender.constants import RenderFlags

        box = self._figure_box(t, camera_pose, shadow=True, trails=False)
        if box is None:
            return self._background.copy()
        x0, y0, x1, y1 = box
        self._readback.box, self._readback.skip, self._readback.crop = box, False, True
        gl.glEnable(gl.GL_SCISSOR_TEST)
        gl.glScissor(x0, self.height - y1, x1 - x0, y1 - y0)
        try:
            inside, _ = self._renderer._renderer.render(self.scene, self._flags | RenderFlags.OFFSCREEN)
        finally:
            gl.glDisable(gl.GL_SCISSOR_TEST)
        out = self._background.copy()
        out[y0:y1, x0:x1] = inside
        return out

    def _two_pass(self, t: int, camera_pose: np.ndarray) -> np.ndarray:
        """Render the frame without multisampling, then with 4× multisampling inside the figures' box only.

        The second pass is resolved over the first. Away from the figures nothing has an edge to smooth (the
        floor's tiles are texels, it fades into the background), and multisampling the whole frame — clearing,
        shading per sample and resolving four samples a pixel — was ≈ 55 % of a 960×960 frame on llvmpipe.
        """
        import OpenGL.GL as gl
        from pyrender.constants import RenderFlags

        r = self._renderer._renderer
        flags = self._flags | RenderFlags.OFFSCREEN
        ms = r._main_fb_ms
        box = self._figure_box(t, camera_pose)
        r._main_fb_ms, self._readback.box = r._main_fb, None  # pass 1: into the single-sample buffer
        self._readback.crop = False
        self._readback.skip = box is not None
        try:
            color, _ = r.render(self.scene, flags)
        finally:
            r._main_fb_ms = ms
        if box is None:
            return color
        x0, y0, x1, y1 = box
        gl.glEnable(gl.GL_SCISSOR_TEST)
        gl.glScissor(x0, self.height - y1, x1 - x0, y1 - y0)
        self._readback.box, self._readback.skip = box, False
        try:
            color, _ = r.render(self.scene, flags)
        finally:
            gl.glDisable(gl.GL_SCISSOR_TEST)
        return color

    def _figure_box(
        self, t: int, camera_pose: np.ndarray, shadow: bool = False, trails: bool = True
    ) -> tuple[int, int, int, int] | None:
        """Return the pixels (x0, y0, x1, y1), y down, that hold every figure (and trail) at frame ``t``.

        With a margin for the body's thickness; ``shadow``: and the figures' shadow on the floor. None when
        nothing is in front of the camera.
        """
        pts = [f.positions[min(max(t, 0), f.num_frames - 1)] for f in self.figures]
        if trails:
            pts += self._trails
        if shadow and self._shadow_window is not None:
            c = self._casters[min(max(t, 0), len(self._casters) - 1)]
            d = self._light.d
            ends = np.concatenate([c.a, c.b])
            pts.append(ends - (ends[:, 1:2] / d[1]) * d)  # where the light puts them on the floor
        p = (np.concatenate(pts) - camera_pose[:3, 3]) @ camera_pose[:3, :3]  # camera frame, looking down −z
        z = -p[:, 2]
        if not (z > 0.06).any():
            return None
        p, z = p[z > 0.06], z[z > 0.06]
        f = self.height / 2 / np.tan(self._yfov / 2)
        u = self.width / 2 + f * p[:, 0] / z
        v = self.height / 2 - f * p[:, 1] / z
        pad = 0.14 * f / z + 3  # thicker than the thickest body part (the head, 0.1 m), plus edge pixels
        x0, x1 = int(np.floor((u - pad).min())), int(np.ceil((u + pad).max()))
        y0, y1 = int(np.floor((v - pad).min())), int(np.ceil((v + pad).max()))
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, self.width), min(y1, self.height)
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def close(self) -> None:
        """Release the offscreen renderer and its GL context (the stage renders no more frames afterwards)."""
        if self._renderer is not None:
            self._renderer._platform.make_current()
            self.floor.delete()
            self._figure_program.delete()
            self._renderer.delete()
            self._renderer = None

    def __enter__(self) -> Stage:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _concat_casters(parts: Sequence[Casters]) -> Casters:
    return Casters(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("a", "b", "r")))


class _Readback:
    """A read-back in place of pyrender's: colour only, resolving only the ``box`` that was multisampled.

    pyrender's also reads depth (and converts it to metres in NumPy) and always resolves the whole multisampled
    buffer. ``box`` None: nothing was multisampled, the single-sample buffer is read as it is.
    """

    def __init__(self, renderer) -> None:
        self.renderer = renderer
        self.box: tuple[int, int, int, int] | None = None
        self.skip = False  # the first of two passes: the second reads the frame
        self.crop = False  # read the box alone, (y1 − y0, x1 − x0, 3), not the whole frame
        renderer._read_main_framebuffer = self.read

    def read(self, scene, flags):
        import OpenGL.GL as gl

        r = self.renderer
        w, h = r._main_fb_dims
        if self.box is not None:
            x0, y0, x1, y1 = self.box
            gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, r._main_fb_ms)
            gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, r._main_fb)
            gl.glBlitFramebuffer(
                x0, h - y1, x1, h - y0, x0, h - y1, x1, h - y0, gl.GL_COLOR_BUFFER_BIT, gl.GL_NEAREST
            )
        elif self.skip:
            return None, None
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, r._main_fb)
        x, y, rw, rh = 0, 0, w, h
        if self.crop and self.box is not None:
            x0, y0, x1, y1 = self.box
            x, y, rw, rh = x0, h - y1, x1 - x0, y1 - y0
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)  # rows of any width, no padding
        buf = gl.glReadPixels(x, y, rw, rh, gl.GL_RGB, gl.GL_UNSIGNED_BYTE)
        img = np.flip(np.frombuffer(buf, np.uint8).reshape(rh, rw, 3), axis=0)
        return (img if self.crop else np.ascontiguousarray(img)), None


def _look_dir(direction: np.ndarray) -> np.ndarray:
    """Return a pose whose −Z axis points along ``direction`` (for directional lights)."""
    z = -direction / np.linalg.norm(direction)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, y, z
    return m
