"""Offscreen rendering (pyrender, headless): comparison movies, stills and filmstrips.

Installed as ``pgr2m.render``.

Contents:

* :mod:`.backend` — EGL → OSMesa selection (``select_backend``), before OpenGL is imported;
* :mod:`.scene` — the stage: the figures, lights, multisampling where the figures are, the floor drawn once for a
  still camera;
* :mod:`.figure` — a capsule mannequin posed per frame by instancing, its style and ``--highlight`` body parts;
* :mod:`.floor` — the checkerboard floor, lit per vertex by its own shader, with the shadow;
* :mod:`.shading` — the figures' own lean shader program and a program base that caches uniform locations;
* :mod:`.shadow` — the planar shadow: the figures' silhouette along the key light as a floor mask;
* :mod:`.workers` — worker processes that render one movie's frames between them, and how many;
* :mod:`.camera` — fixed / follow / orbit framing of the whole motion, projection to pixels;
* :mod:`.overlay` — captions, labels, legend and the timeline bar (Pillow);
* :mod:`.video` — MP4 (H.264 yuv420p), GIF (encoded here: one palette per movie, every frame, exact timing), PNG,
  written atomically;
* :mod:`.compose` — layouts grid | overlay (ghost) | filmstrip and ``render_to_file``;
* :mod:`.filmstrip` — the filmstrip layout's still: key poses of each motion, one row per motion.

Importing this package does not import OpenGL; the back end is chosen at the first render.
"""

from pgr2m.render.backend import Backend, BackendError, current_backend, select_backend
from pgr2m.render.camera import CAMERA_MODES, CAMERA_VIEWS, CameraConfig, camera_config
from pgr2m.render.compose import (
    LAYOUTS,
    RenderConfig,
    RenderResult,
    Track,
    parse_span,
    render_frames,
    render_still,
    render_to_file,
)
from pgr2m.render.figure import BODY_PARTS, FigureStyle, expand_parts
from pgr2m.render.filmstrip import render_filmstrip
from pgr2m.render.scene import StageConfig
from pgr2m.render.video import write_gif, write_mp4, write_png

__all__ = [
    "Backend", "BackendError", "select_backend", "current_backend",
    "CameraConfig", "CAMERA_MODES", "CAMERA_VIEWS", "camera_config",
    "RenderConfig", "RenderResult", "Track", "LAYOUTS", "parse_span",
    "render_frames", "render_still", "render_filmstrip", "render_to_file",
    "StageConfig", "FigureStyle", "BODY_PARTS", "expand_parts",
    "write_mp4", "write_gif", "write_png",
]  # fmt: skip
