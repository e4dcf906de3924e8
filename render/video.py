"""Writers for rendered frames: MP4 (H.264, yuv420p), GIF (every frame, exact timing) and PNG stills.

Both movie formats go through the static ffmpeg that the ``imageio-ffmpeg`` wheel bundles (no system ffmpeg).
MP4: libx264, yuv420p (plays everywhere), one encoder thread and bit-exact muxing, so the same frames give the
same bytes. GIF: ffmpeg's palettegen/paletteuse in one pass keeps every frame (Pillow would merge identical
ones) and gives small files; GIF delays are whole centiseconds, so frame rates that do not divide 100 (e.g.
30) are rejected instead of playing at the wrong speed. All files are written atomically.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from pgr2m.errors import InputError, PGR2MError, require
from pgr2m.files import atomic_path

__all__ = [
    "VIDEO_SUFFIXES",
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
    n = 0
    try:
        for frame in _chain(first, it):
            if frame.shape[:2] != (h, w):
                raise InputError(f"frame {n} is {frame.shape[1]}x{frame.shape[0]}; expected {w}x{h}")
            proc.stdin.write(np.ascontiguousarray(frame[..., :3], dtype=np.uint8).tobytes())
            n += 1
        proc.stdin.close()
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    err = proc.stderr.read().decode(errors="replace")
    if proc.wait() != 0:
        raise PGR2MError(f"ffmpeg failed writing {out.name}: {err.strip()[-400:]}")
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
            "use 10, 20, 25 or 50 fps for GIF (or write an MP4)"
        )
    filt = (
        "split[a][b];[a]palettegen=max_colors=256:stats_mode=full[p];"
        "[b][p]paletteuse=dither=bayer:bayer_scale=4"
    )
    args = [
        "-filter_complex",
        filt,
        "-loop",
        "0",
        "-fps_mode",
        "passthrough",
        "-f",
        "gif",
        "-flags",
        "+bitexact",
    ]
    with atomic_path(path, suffix=".gif") as tmp:
        return _pipe(frames, tmp, fps, args)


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
