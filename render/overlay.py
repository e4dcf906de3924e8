"""2-D overlays drawn with Pillow onto rendered frames: captions, figure labels, a legend and the timeline
bar.

Sizes scale with the frame height so that captions stay legible from 120 to 1080 lines. Text is drawn on a
translucent panel so that it reads over the floor and the figures alike. The font is DejaVu Sans (matplotlib's
copy, from the render extra, else the system's), with Pillow's own font as the last resort.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

__all__ = ["OverlaySpec", "Label", "draw_overlay", "draw_text_panel", "font"]


@dataclass(frozen=True)
class Label:
    """Text at a pixel position (centred above ``xy``), in a colour (floats 0–1) with a swatch."""

    text: str
    xy: tuple[float, float]
    color: tuple[float, float, float] = (0.2, 0.2, 0.2)


@dataclass(frozen=True)
class OverlaySpec:
    """What to draw on one frame. ``span`` is the marked frame range [a, b) in output frames."""

    caption: Sequence[str] = ()
    labels: Sequence[Label] = ()
    num_frames: int = 0
    frame: int = 0
    fps: float = 20.0
    span: tuple[int, int] | None = None
    show_time: bool = True
    timeline: bool = True
    legend: Sequence[tuple[str, tuple[float, float, float]]] = field(default=())


def _font_file() -> str | None:
    """DejaVu Sans (has ², –, “ ” …): matplotlib's copy (part of the render extra), else the system's."""
    import os

    candidates = []
    try:
        import matplotlib

        candidates.append(os.path.join(matplotlib.get_data_path(), "fonts", "ttf", "DejaVuSans.ttf"))
    except ImportError:
        pass
    candidates.append("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf")
    return next((c for c in candidates if os.path.isfile(c)), None)


@lru_cache(maxsize=16)
def font(px: int):
    from PIL import ImageFont

    path = _font_file()
    if path is not None:
        return ImageFont.truetype(path, size=max(int(px), 8))
    return ImageFont.load_default(size=max(int(px), 8))  # Pillow's own font lacks some glyphs (²)


def _rgb255(c: Sequence[float], a: int = 255) -> tuple[int, int, int, int]:
    return (*(int(round(255 * float(v))) for v in c[:3]), a)


def draw_text_panel(
    draw,
    xy: tuple[float, float],
    lines: Sequence[str],
    px: int,
    anchor_center: bool = False,
    fill=(25, 25, 30, 255),
    panel=(255, 255, 255, 190),
) -> tuple[float, float, float, float]:
    """Lines of text on a rounded translucent panel; returns the panel box."""
    f = font(px)
    pad = max(px // 4, 2)
    widths = [draw.textlength(line, font=f) for line in lines]
    w = max(widths, default=0) + 2 * pad
    h = len(lines) * (px + pad) + pad
    x, y = xy
    if anchor_center:
        x -= w / 2
        y -= h
    box = (x, y, x + w, y + h)
    draw.rounded_rectangle(box, radius=pad, fill=panel)
    for i, line in enumerate(lines):
        draw.text((x + pad, y + pad + i * (px + pad)), line, font=f, fill=fill)
    return box


def draw_overlay(frame: np.ndarray, spec: OverlaySpec) -> np.ndarray:
    """A copy of ``frame`` (H, W, 3) uint8 with the overlay drawn on it."""
    from PIL import Image, ImageDraw

    h, w = frame.shape[:2]
    img = Image.fromarray(frame).convert("RGBA")
    layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    px = max(int(h * 0.042), 9)
    margin = max(h // 60, 3)
    lines = [line for line in spec.caption if line]
    if spec.show_time and spec.num_frames:
        lines.append(f"t = {spec.frame / spec.fps:5.2f} s / {spec.num_frames / spec.fps:.2f} s")
    below = margin  # first free line under the caption panel
    if lines:
        below = draw_text_panel(draw, (margin, margin), lines, px)[3] + margin
    for label in spec.labels:
        if not np.all(np.isfinite(label.xy)):
            continue
        x = float(np.clip(label.xy[0], 0, w))
        y = float(np.clip(label.xy[1], below + px * 1.6, h))
        box = draw_text_panel(draw, (x, y), [label.text], px, anchor_center=True)
        sw = max(px // 3, 3)
        draw.rectangle((box[0], box[3] - sw * 0.6, box[2], box[3]), fill=_rgb255(label.color))
    if spec.legend:
        f = font(px)
        y = below
        for text, color in spec.legend:
            tw = draw.textlength(text, font=f)
            x = margin + px * 0.3
            draw.rounded_rectangle(
                (margin, y, x + tw + px * 1.4, y + px * 1.3), radius=3, fill=(255, 255, 255, 190)
            )
            draw.rectangle((x, y + px * 0.25, x + px * 0.8, y + px * 1.05), fill=_rgb255(color))
            draw.text((x + px * 1.1, y + px * 0.1), text, font=f, fill=(25, 25, 30, 255))
            y += px * 1.5
    if spec.timeline and spec.num_frames > 1:
        bar_h = max(h // 40, 3)
        x0, x1 = margin * 2, w - margin * 2
        y1 = h - margin * 2
        y0 = y1 - bar_h
        draw.rounded_rectangle((x0, y0, x1, y1), radius=bar_h // 2, fill=(40, 40, 48, 150))
        scale = (x1 - x0) / (spec.num_frames - 1)
        if spec.span is not None:
            a, b = spec.span
            draw.rectangle(
                (x0 + a * scale, y0, x0 + max(b - 1, a) * scale, y1), fill=(235, 41, 41, 235)
            )  # the highlight red
        head = x0 + spec.frame * scale
        r = bar_h * 0.9
        draw.ellipse(
            (head - r, (y0 + y1) / 2 - r, head + r, (y0 + y1) / 2 + r),
            fill=(255, 255, 255, 255),
            outline=(40, 40, 48, 255),
        )
    return np.asarray(Image.alpha_composite(img, layer).convert("RGB"))
