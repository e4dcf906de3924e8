"""Writers for rendered frames: MP4 (H.264, yuv420p), GIF (every frame, exact timing) and PNG stills.

MP4 goes through the static ffmpeg that the ``imageio-ffmpeg`` wheel bundles (no system ffmpeg): libx264,
yuv420p (plays everywhere), one encoder thread and bit-exact muxing, so the same frames give the same bytes.

GIF is encoded here (:class:`GifEncoder`), with one palette per movie: 255 colours chosen once from the first frame
(a rendered movie has a few thousand distinct colours, the same ones from frame to frame), each colour mapped to its
nearest palette entry through a table filled as colours first appear. A frame after the first stores only the
rectangle that changed since the previous one, its unchanged pixels transparent over it, so a still camera's frame
is mostly runs of one code; Pillow compresses them (LZW). No dithering: equal colours give equal codes wherever
they are, so unchanged pixels stay unchanged. Every frame is kept (a frame identical to the one before is a single
transparent pixel); GIF delays are whole centiseconds, so frame rates that do not divide 100 (e.g. 30) are
rejected instead of playing at the wrong speed. This replaced ffmpeg's palettegen/paletteuse (a palette from the
statistics of every frame, Bayer dithering): ≈ 21 ms of ffmpeg's CPU per 960×960 frame against ≈ 7 ms here.

All files are written atomically.
"""
from __future__ import annotations

import errno
import os
import subprocess
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from pgr2m.errors import InputError, PGR2MError, require
from pgr2m.files import atomic_path

__all__ = [
    "VIDEO_SUFFIXES",
    "GifEncoder",
    "write_mp4",
    "write_gif",
    "write_png",
    "write_frames",
    "gif_fps_ok",
    "ffmpeg_exe",
]

VIDEO_SUFFIXES = (".mp4", ".gif", ".png")


def ffmpeg_exe() -> str:
    """Return the path of the ffmpeg executable that ``imageio-ffmpeg`` ships (render extra)."""
    iff = require("imageio_ffmpeg", "render", "writing MP4/GIF")
    return iff.get_ffmpeg_exe()


def gif_fps_ok(fps: float) -> bool:
    """GIF frame delays are integer centiseconds: the rate must be 100 / k for an integer k."""
    k = 100.0 / fps
    return abs(k - round(k)) < 1e-6 and round(k) >= 2


def _pipe(frames: Iterable[np.ndarray], out: Path, fps: float, args: list[str]) -> int:
    """Feed RGB frames to ffmpeg → ``out``; returns the number of frames written."""
    it = iter(frames)
    try:
        first = next(it)
    except StopIteration:
        raise InputError("no frames to write") from None
    h, w = first.shape[:2]
    cmd = [
        ffmpeg_exe(),
        "-hide_banner",
        "-loglevel",
        "error",
        "-y",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{w}x{h}",
        "-r",
        f"{fps:g}",
        "-i",
        "-",
        *args,
        str(out),
    ]
    proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)
    n, stopped = 0, False
    try:
        for frame in _chain(first, it):
            if frame.shape[:2] != (h, w):
                raise InputError(f"frame {n} is {frame.shape[1]}x{frame.shape[0]}; expected {w}x{h}")
            try:
                proc.stdin.write(np.ascontiguousarray(frame[..., :3], dtype=np.uint8).tobytes())
            except BrokenPipeError:      # ffmpeg stopped reading (a full disk): its own message says why, below;
                stopped = True           # let through, the command took it for stdout's reader going away and
                break                    # ended silently, exit 141 (an audit)
            n += 1
        try:
            proc.stdin.close()
        except BrokenPipeError:
            stopped = True
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    err = proc.stderr.read().decode(errors="replace")
    code = proc.wait()
    if code != 0 or stopped:
        if "No space left on device" in err:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out))
        raise PGR2MError(f"ffmpeg failed writing {out.name} after {n} frames (exit {code}): "
                         f"{err.strip()[-400:] or 'no message'}")
    return n


def _chain(first, rest):
    yield first
    yield from rest


def write_mp4(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float, crf: int = 20) -> int:
    """H.264/yuv420p MP4 at ``fps``; frames (H, W, 3) uint8 with even W and H. Returns the frame count."""
    args = [
        "-an",
        "-c:v",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-preset",
        "medium",
        "-crf",
        str(crf),
        "-threads",
        "1",
        "-x264-params",
        "threads=1",
        "-movflags",
        "+faststart",
        "-flags",
        "+bitexact",
        "-fflags",
        "+bitexact",
        "-map_metadata",
        "-1",
    ]
    with atomic_path(path, suffix=".mp4") as tmp:
        return _pipe(frames, tmp, fps, args)


def write_gif(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float) -> int:
    """Looping GIF, every frame kept, delay 100/fps cs. Returns the frame count."""
    if not gif_fps_ok(fps):
        raise InputError(
            f"GIF frame delays are whole centiseconds: {fps:g} fps cannot be timed exactly; "
            "render the GIF at 10, 20, 25 or 50 fps (pgr2m render --fps, RenderConfig.fps; the default is the first "
            "motion's rate) or write an MP4"
        )
    with atomic_path(path, suffix=".gif") as tmp, open(tmp, "wb") as fp:
        enc = GifEncoder(fp, int(round(100.0 / fps)))
        for frame in frames:
            enc.add(frame)
        return enc.close()


TRANSPARENT = 255  # the code of "unchanged since the previous frame"; palette entries are 0 … 254


class GifEncoder:
    """Encode RGB frames (H, W, 3) uint8 one by one into an open binary file as a looping GIF.

    The palette is the first frame's (:func:`gif_palette`); ``delay_cs``: centiseconds per frame. ``close`` writes
    the trailer and returns the frame count. The encoder keeps a copy of the last frame (the next one's changes are
    found against it), so a caller may reuse its buffer.
    """

    def __init__(self, fp, delay_cs: int) -> None:
        self.fp = fp
        self.delay_cs = int(delay_cs)
        self.frames = 0
        self.palette: np.ndarray | None = None  # (P, 3) int64
        self._codes: np.ndarray | None = None  # 2²⁴ colours → palette code, TRANSPARENT until first seen
        self._prev: np.ndarray | None = None
        self._shape: tuple[int, int] | None = None

    def add(self, frame: np.ndarray) -> None:
        """Append one frame."""
        frame = np.array(np.asarray(frame)[..., :3], dtype=np.uint8)  # a copy, kept until the next frame
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise InputError(f"frame {self.frames}: expected an RGB image (H, W, 3); got shape {frame.shape}")
        h, w = frame.shape[:2]
        if self._shape is None:
            self._start(frame)
        elif (h, w) != self._shape:
            eh, ew = self._shape
            raise InputError(f"frame {self.frames} is {w}x{h}; expected {ew}x{eh}")
        if self._prev is None:
            x0, y0, codes = 0, 0, self._code(frame.reshape(-1, 3)).reshape(h, w)
        else:
            ne = frame != self._prev
            changed = ne[..., 0] | ne[..., 1] | ne[..., 2]
            rows = np.flatnonzero(changed.any(1))
            if rows.size == 0:  # the same picture: one transparent pixel keeps the frame and its delay
                x0, y0, codes = 0, 0, np.full((1, 1), TRANSPARENT, np.uint8)
            else:
                y0, y1 = int(rows[0]), int(rows[-1]) + 1
                cols = np.flatnonzero(changed[y0:y1].any(0))
                x0, x1 = int(cols[0]), int(cols[-1]) + 1
                inside = changed[y0:y1, x0:x1]
                codes = np.full(inside.shape, TRANSPARENT, np.uint8)
                codes[inside] = self._code(frame[y0:y1, x0:x1][inside])
        self._write_image(codes, x0, y0)
        self._prev = frame
        self.frames += 1

    def close(self) -> int:
        """Write the trailer; returns the number of frames."""
        if self.frames == 0:
            raise InputError("no frames to write")
        self.fp.write(b";")
        return self.frames

    def _start(self, frame: np.ndarray) -> None:
        h, w = frame.shape[:2]
        if not (0 < w < 65536 and 0 < h < 65536):
            raise InputError(f"a GIF frame is at most 65535x65535; got {w}x{h}")
        self._shape = (h, w)
        self.palette = gif_palette(frame).astype(np.int64)
        self._codes = np.full(1 << 24, TRANSPARENT, np.uint8)
        table = np.zeros((256, 3), np.uint8)
        table[: len(self.palette)] = self.palette
        self.fp.write(
            b"GIF89a"
            + w.to_bytes(2, "little")
            + h.to_bytes(2, "little")
            + bytes((0xF7, 0, 0))  # a global table of 256 colours, 8 bits a channel; background 0
            + table.tobytes()
            + b"!\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00"  # loop forever
        )

    def _code(self, pixels: np.ndarray) -> np.ndarray:
        """Palette codes of RGB ``pixels`` (N, 3) uint8: the nearest entry, looked up once per colour."""
        key = (pixels[:, 0].astype(np.int32) << 16) | (pixels[:, 1].astype(np.int32) << 8) | pixels[:, 2]
        codes = self._codes[key]
        new = codes == TRANSPARENT
        if new.any():
            colours = np.unique(key[new])
            rgb = np.stack(((colours >> 16) & 255, (colours >> 8) & 255, colours & 255), -1)
            self._codes[colours] = nearest_colour(rgb, self.palette)
            codes = self._codes[key]
        return codes

    def _write_image(self, codes: np.ndarray, x0: int, y0: int) -> None:
        from PIL import GifImagePlugin, Image

        im = Image.fromarray(codes, "L")  # the codes themselves; the palette is the global table
        # a graphic control block (delay, transparent code, "leave in place"), the image block, LZW data
        for chunk in GifImagePlugin.getdata(
            im, offset=(x0, y0), duration=10 * self.delay_cs, transparency=TRANSPARENT, disposal=1
        ):
            self.fp.write(chunk)


def gif_palette(frame: np.ndarray, colours: int = 255) -> np.ndarray:
    """Choose a movie's palette from its first frame: (P, 3) uint8, P ≤ ``colours``.

    Median cut (Pillow, one k-means refinement) over the frame's pixels on a 3-pixel grid plus each distinct colour
    of the whole frame: counted by pixels alone, the floor and the sky would take nearly every entry and the
    figures' shading would band; the distinct colours give small areas their share.
    """
    from PIL import Image

    flat = frame.reshape(-1, 3)
    key = (flat[:, 0].astype(np.int32) << 16) | (flat[:, 1].astype(np.int32) << 8) | flat[:, 2]
    distinct = np.unique(key)
    distinct_rgb = np.stack(((distinct >> 16) & 255, (distinct >> 8) & 255, distinct & 255), -1).astype(np.uint8)
    grid = frame[::3, ::3].reshape(-1, 3)
    reps = max(1, len(grid) // (2 * len(distinct)))  # the distinct colours weigh about a third
    pixels = np.concatenate([grid, np.tile(distinct_rgb, (reps, 1))])
    width = 1024
    pad = (-len(pixels)) % width
    pixels = np.concatenate([pixels, np.repeat(pixels[-1:], pad, axis=0)])
    im = Image.fromarray(pixels.reshape(-1, width, 3), "RGB")
    if len(distinct) <= colours:
        return distinct_rgb  # every colour has its own entry
    q = im.quantize(colours, method=Image.Quantize.MEDIANCUT, kmeans=1, dither=Image.Dither.NONE)
    return np.array(q.getpalette(), np.uint8).reshape(-1, 3)[:colours]


def nearest_colour(rgb: np.ndarray, palette: np.ndarray) -> np.ndarray:
    """Index (N,) uint8 of the palette entry (P, 3) nearest to each colour (N, 3) (squared RGB distance)."""
    pal = palette.astype(np.int64)
    p2 = (pal * pal).sum(1)
    out = np.empty(len(rgb), np.uint8)
    c = rgb.astype(np.int64)
    for i in range(0, len(c), 4096):
        out[i : i + 4096] = np.argmin(p2[None, :] - 2 * c[i : i + 4096] @ pal.T, axis=1)
    return out


def write_png(image: np.ndarray, path: str | os.PathLike) -> Path:
    """One RGB image (H, W, 3) uint8 as PNG."""
    from PIL import Image

    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(np.ascontiguousarray(image[..., :3], dtype=np.uint8)).save(tmp, format="PNG")
    return Path(path)


def write_frames(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float) -> int:
    """Dispatch on the suffix (.mp4 / .gif); returns the number of frames written."""
    suffix = Path(path).suffix.lower()
    if suffix == ".mp4":
        return write_mp4(frames, path, fps)
    if suffix == ".gif":
        return write_gif(frames, path, fps)
    raise InputError(f"{path}: cannot write a movie as {suffix or 'no suffix'}; expected .mp4 or .gif")
