"""2-D overlays drawn with Pillow onto rendered frames.

They are captions, figure labels, a legend and the timeline bar.

Sizes scale with the frame height so that captions stay legible from 120 to 1080 lines. Text is drawn on a
translucent panel so that it reads over the floor and the figures alike. The font is DejaVu Sans (matplotlib's
copy, from the render extra, else the system's), with Pillow's own font as the last resort.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

__all__ = ["OverlaySpec", "Label", "draw_overlay", "draw_text_panel", "font", "wrap_lines", "caption_px"]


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
    # a shot's timeline: (first, stop) output frames and the prompt of each segment; the frame's own is captioned
    # and the bar gets a tick where each segment begins
    segments: Sequence[tuple[int, int, str]] = field(default=())


def _font_file() -> str | None:
    """DejaVu Sans (has ², –, “ ” …): matplotlib's copy (part of the render extra), else the system's.

    matplotlib is found, not imported (importing it took ≈ 0.16 s of a movie's start).
    """
    import importlib.util
    import os

    candidates = []
    try:
        spec = importlib.util.find_spec("matplotlib")
    except (ImportError, ValueError):
        spec = None
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        candidates.append(os.path.join(folder, "mpl-data", "fonts", "ttf", "DejaVuSans.ttf"))
    candidates.append("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf")
    return next((c for c in candidates if os.path.isfile(c)), None)


@lru_cache(maxsize=16)
def font(px: int):
    """Return the overlay font at ``px`` pixels (DejaVu Sans, else Pillow's own), cached."""
    from PIL import ImageFont

    path = _font_file()
    if path is not None:
        return ImageFont.truetype(path, size=max(int(px), 8))
    return ImageFont.load_default(size=max(int(px), 8))  # Pillow's own font lacks some glyphs (²)


def caption_px(height: int) -> int:
    """Caption text size in pixels for a frame ``height`` lines tall."""
    return max(int(height * 0.042), 9)


def wrap_lines(lines: Sequence[str], width: int, height: int, px: int | None = None) -> list[str]:
    """Caption lines broken at spaces so that each fits the frame's width (a long word stays whole).

    ``px``: the text size (default :func:`caption_px` of the height)."""
    px = caption_px(height) if px is None else px
    f = font(px)
    room = width * 0.94 - px
    out: list[str] = []
    for line in (part for text in lines for part in str(text).splitlines() or [""]):   # a newline starts a line
        words, cur = line.replace("\t", " ").split(" "), ""
        for word in words:
            trial = f"{cur} {word}" if cur else word
            if cur and f.getlength(trial) > room:
                out.append(cur)
                cur = word
            else:
                cur = trial
        out.append(cur)
    return out


def _rgb255(c: Sequence[float], a: int = 255) -> tuple[int, int, int, int]:
    return (*(int(round(255 * float(v))) for v in c[:3]), a)


def _one_line(text) -> str:
    """Return ``text`` with control characters (newlines, tabs) as spaces: the text layout refuses them."""
    return "".join(ch if ch.isprintable() else " " for ch in str(text))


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
    # one line each: the text layout refuses control characters (a prompt with a newline failed to render)
    lines = [_one_line(line) for line in lines]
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


def draw_overlay(frame: np.ndarray, spec: OverlaySpec, copy: bool = True) -> np.ndarray:
    """Draw the overlay on a copy of ``frame`` (H, W, 3) uint8 and return it.

    ``copy`` False: on ``frame`` itself when it is a writable (H, W, 3) uint8 array (a frame the caller owns).
    """
    from PIL import Image, ImageDraw

    h, w = frame.shape[:2]
    layer = Image.new("RGBA", (w, h), (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    px = caption_px(h)
    margin = max(h // 60, 3)
    now = [f"{a / spec.fps:g}\u2013{b / spec.fps:g} s: {text}" for a, b, text in spec.segments if a <= spec.frame < b]
    lines = wrap_lines([line for line in (*spec.caption, *now[:1]) if line], w, h)
    if spec.show_time and spec.num_frames:
        lines.append(f"t = {spec.frame / spec.fps:5.2f} s / {spec.num_frames / spec.fps:.2f} s")
    below = margin  # first free line under the caption panel
    boxes: list[tuple[float, float, float, float]] = []  # what was drawn where: only there is compositing done
    if lines:
        boxes.append(draw_text_panel(draw, (margin, margin), lines, px))
        below = boxes[-1][3] + margin
    placed: list[tuple[float, float, float, float]] = []
    for label in spec.labels:
        if not np.all(np.isfinite(label.xy)):
            continue
        lw = draw.textlength(_one_line(label.text), font=font(px)) + 2 * max(px // 4, 2)
        lh = px + 2 * max(px // 4, 2)
        x = float(np.clip(label.xy[0], lw / 2, max(w - lw / 2, lw / 2)))  # keep the whole label inside
        y = float(np.clip(label.xy[1], below + lh, h))
        for _ in range(len(placed)):  # lift a label above any earlier one it would cover
            if not any(
                x - lw / 2 < b[2] and b[0] < x + lw / 2 and y - lh < b[3] and b[1] < y for b in placed
            ):
                break
            y = min(b[1] for b in placed if x - lw / 2 < b[2] and b[0] < x + lw / 2) - 2
        box = draw_text_panel(draw, (x, y), [label.text], px, anchor_center=True)
        placed.append(box)
        boxes.append(box)
        sw = max(px // 3, 3)
        draw.rectangle((box[0], box[3] - sw * 0.6, box[2], box[3]), fill=_rgb255(label.color))
    if spec.legend:
        f = font(px)
        y = below
        for text, color in spec.legend:
            tw = draw.textlength(text, font=f)
            x = margin + px * 0.3
            boxes.append((margin, y, x + tw + px * 1.4, y + px * 1.3))
            draw.rounded_rectangle(boxes[-1], radius=3, fill=(255, 255, 255, 190))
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
        for a, _, _ in spec.segments[1:]:                  # where each segment after the first begins
            x = x0 + a * scale
            draw.rectangle((x - max(bar_h // 6, 1), y0 - bar_h * 0.4, x + max(bar_h // 6, 1), y1 + bar_h * 0.4),
                           fill=(255, 255, 255, 230))
        head = x0 + spec.frame * scale
        r = bar_h * 0.9
        boxes.append((x0 - r, (y0 + y1) / 2 - r, x1 + r, (y0 + y1) / 2 + r))
        draw.ellipse(
            (head - r, (y0 + y1) / 2 - r, head + r, (y0 + y1) / 2 + r),
            fill=(255, 255, 255, 255),
            outline=(40, 40, 48, 255),
        )
    return _composite(frame, layer, boxes, copy)


def _composite(frame: np.ndarray, layer, boxes, copy: bool = True) -> np.ndarray:
    """Lay the RGBA ``layer`` (a Pillow image) over the opaque ``frame`` (H, W, 3) inside ``boxes`` only.

    ``boxes`` (x0, y0, x1, y1) are where it was drawn: the panels and the timeline cover a few per cent of a
    frame, and compositing the whole of a 960×960 one cost ≈ 25 ms. ``copy`` False: into ``frame`` itself when it
    can be written.
    """
    h, w = frame.shape[:2]
    in_place = (
        not copy and frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3 and frame.flags.writeable
    )
    out = frame if in_place else np.array(frame[..., :3], dtype=np.uint8)
    crops = []
    for b in boxes:
        x0, y0 = max(int(np.floor(b[0])) - 2, 0), max(int(np.floor(b[1])) - 2, 0)
        x1, y1 = min(int(np.ceil(b[2])) + 3, w), min(int(np.ceil(b[3])) + 3, h)
        if x1 > x0 and y1 > y0:
            crops.append((x0, y0, x1, y1))
    # what lies under each box, read before any is written: boxes that overlap composite the same
    under = [frame[y0:y1, x0:x1, :3].astype(np.uint32) for x0, y0, x1, y1 in crops]
    for (x0, y0, x1, y1), dst in zip(crops, under, strict=True):
        top = np.asarray(layer.crop((x0, y0, x1, y1)), dtype=np.uint32)
        a = top[..., 3:]
        # (x + 127) // 255 for x ≤ 255², as a multiply and a shift (exact over that range; division is slow)
        out[y0:y1, x0:x1] = ((top[..., :3] * a + dst * (255 - a) + 127) * 32897) >> 23
    return out
