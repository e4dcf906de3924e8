"""The filmstrip layout: key poses of each motion side by side, one row per motion, as papers show them.

Each row holds ``RenderConfig.filmstrip_poses`` poses evenly spaced in time, each moved to the row's own place
(its root over the floor, the poses a stride apart), under a fixed camera that frames them all; under each pose
its time, red inside a marked ``span``. Rows are stacked into one still image.

Shapes: N tracks, k poses a row, J joints; an image (H, W, 3) uint8.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from pgr2m.render.backend import select_backend
from pgr2m.render.camera import camera_path, project
from pgr2m.render.compose import PALETTE, RenderConfig, Track, _check_tracks, _drawable
from pgr2m.render.figure import Figure, FigureStyle
from pgr2m.render.overlay import draw_text_panel, wrap_lines
from pgr2m.render.scene import Stage

__all__ = ["render_filmstrip"]

_DEFAULT = RenderConfig()


def render_filmstrip(
    tracks: Sequence[Track],
    config: RenderConfig = _DEFAULT,
    caption: Sequence[str] = (),
    span: tuple[int, int] | None = None,
) -> np.ndarray:
    """Key poses of each track side by side: one row (H, W) per track, stacked → (N·H, W, 3) uint8."""
    from PIL import Image, ImageDraw

    config.validate()
    _check_tracks(tracks)
    select_backend(config.backend)
    tracks = [_drawable(tr) for tr in tracks]
    k = config.filmstrip_poses
    rows = []
    for i, tr in enumerate(tracks):
        m = tr.motion
        frames = np.unique(np.round(np.linspace(0, m.num_frames - 1, k)).astype(int))
        poses = [m.positions[f].astype(np.float64) for f in frames]
        poses = [p - np.array([p[0, 0], 0.0, p[0, 2]]) for p in poses]
        if config.camera.view is not None:      # a named view: each pose turned so the row camera sees it so
            phi = -math.radians(config.camera.azimuth_deg)
            c, s_ = math.cos(phi), math.sin(phi)
            poses = [np.stack((p[:, 0] * c + p[:, 2] * s_, p[:, 1], -p[:, 0] * s_ + p[:, 2] * c), -1) for p in poses]
        stride = max(np.ptp(p[:, 0]) for p in poses) + 0.35
        stride = max(stride, 0.75)
        style = FigureStyle(color=tr.color or PALETTE[i % len(PALETTE)], highlight=frozenset(tr.highlight))
        figs, placed = [], []
        for j, p in enumerate(poses):
            q = p.copy()
            q[:, 0] += (j - (len(poses) - 1) / 2) * stride
            placed.append(q)
            figs.append(Figure(q[None], m.joint_names, m.parents, style, config.stage))
        px = max(int(config.height * 0.045), 9)
        head = [tr.label] if tr.label else []
        if i == 0 and config.captions:
            head = [*caption, *head]
        head = wrap_lines([line for line in head if line], config.width, config.height, px)   # fits the width
        # the caption panel's lines (≈ 1.35 × the text size each, and a margin) are kept free above the figures
        reserve = min((1.35 * len(head) + 1.0) * px / config.height, 0.45) if head else 0.0
        cam = replace(config.camera, mode="fixed", azimuth_deg=8.0, margin=1.05, yfov_deg=24.0,
                      top_reserve=max(config.camera.top_reserve, reserve))
        pts = np.concatenate(placed)[None]
        pose = camera_path(pts, config.width, config.height, cam)[0]
        stage = Stage(
            figs, config.width, config.height, math.radians(cam.yfov_deg), config.stage, config.backend
        )
        try:
            img = stage.render(0, pose)
        finally:
            stage.close()
        pil = Image.fromarray(img).convert("RGBA")
        layer = Image.new("RGBA", pil.size, (0, 0, 0, 0))
        draw = ImageDraw.Draw(layer)
        if head:
            draw_text_panel(draw, (px // 2, px // 2), head, px)
        for f, q in zip(frames, placed, strict=True):
            xy = project(
                np.array([[q[0, 0], -0.05, q[0, 2]]]), pose, cam.yfov_deg, config.width, config.height
            )[0]
            inside = span is not None and span[0] <= f < span[1]
            text = f"{f / m.fps:.1f} s"
            if np.isfinite(xy).all():
                y = min(xy[1] + px * 1.8, config.height - 2)
                draw_text_panel(
                    draw,
                    (xy[0], y),
                    [text],
                    px,
                    anchor_center=True,
                    fill=(200, 50, 30, 255) if inside else (25, 25, 30, 255),
                )
        rows.append(np.asarray(Image.alpha_composite(pil, layer).convert("RGB")))
    return np.concatenate(rows, axis=0)
