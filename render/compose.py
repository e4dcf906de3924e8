"""Comparison layouts: N motions in sync on one floor under one camera, as a movie, a still or a filmstrip.

* ``grid`` — the figures side by side (one row up to four, then rows behind each other), each labelled above
  its head; the CoMo vs PGR²M and before/after views.
* ``overlay`` — all figures in the same place; every track but the last is a translucent ghost (the last is
  the result: "after" in an edit), with a colour legend.
* ``filmstrip`` — key poses of each motion side by side (evenly spaced in time), one row per motion, as papers
  show them; a still only (:mod:`pgr2m.render.filmstrip`).

Motions are resampled to the output frame rate by linear interpolation of joint positions; a shorter motion
holds its last pose. A marked ``span`` (frames a:b of the first motion) shows on the timeline bar.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError
from pgr2m.motion import Motion, resample_positions
from pgr2m.render.backend import select_backend
from pgr2m.render.camera import CameraConfig, camera_path, project
from pgr2m.render.figure import Figure, FigureStyle
from pgr2m.render.overlay import Label, OverlaySpec, draw_overlay, wrap_lines
from pgr2m.render.scene import Stage, StageConfig
from pgr2m.render.workers import movie_workers

__all__ = [
    "LAYOUTS",
    "PALETTE",
    "Track",
    "RenderConfig",
    "RenderResult",
    "render_frames",
    "render_still",
    "render_to_file",
    "parse_span",
]

LAYOUTS = ("grid", "overlay", "filmstrip")
# figure colours, in track order; none is close to the red of highlighted (edited) parts
#: an overlay's ghost (the "before" of a before/after) when its track names no colour: a dark warm grey, so it
#: stands out from the light floor and from any palette colour the figure in front wears
GHOST_COLOR = (0.34, 0.20, 0.12)

PALETTE = (
    (0.30, 0.52, 0.80),
    (0.36, 0.68, 0.42),
    (0.60, 0.46, 0.78),
    (0.93, 0.70, 0.25),
    (0.35, 0.70, 0.72),
    (0.50, 0.50, 0.52),
)


@dataclass(frozen=True)
class Track:
    """One motion in a composition: label, tinted joints, colour (None: from the palette), root trail."""

    motion: Motion
    label: str = ""
    highlight: frozenset[str] = frozenset()
    color: tuple[float, float, float] | None = None
    trail: bool = False


@dataclass(frozen=True)
class RenderConfig:
    """Output size, rate, layout and look. ``fps`` None: the first motion's. ``camera.mode`` may be 'auto'."""

    width: int = 640
    height: int = 480
    fps: float | None = None
    layout: str = "grid"
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(mode="auto"))
    stage: StageConfig = field(default_factory=StageConfig)
    backend: str | None = None  # auto | egl | osmesa
    captions: bool = True
    timeline: bool = True
    ghost_alpha: float = 0.65
    filmstrip_poses: int = 6
    still_frame: int | None = None  # PNG of a grid/overlay: this output frame (None: the middle one)
    # processes that render a movie's frames between them (None: by the length, see ``movie_workers``); the
    # frames are the same whatever the count
    workers: int | None = None

    def validate(self) -> None:
        """Check the settings before any work; an InputError names the first one out of range."""
        if self.layout not in LAYOUTS:
            raise InputError(f"unknown layout {self.layout!r}; expected one of {', '.join(LAYOUTS)}")
        if self.width < 16 or self.height < 16 or self.width > 7680 or self.height > 4320:
            raise InputError(f"size {self.width}x{self.height} is out of range (16x16 … 7680x4320)")
        if self.fps is not None and not (0 < self.fps <= 240):
            raise InputError(f"fps must be in (0, 240]; got {self.fps}")
        if self.filmstrip_poses < 1:
            raise InputError("a filmstrip needs at least one pose")
        if self.workers is not None and not 1 <= self.workers <= 64:
            raise InputError(f"workers must be 1 … 64; got {self.workers}")


class RenderResult(NamedTuple):
    """What a render wrote: the file, its frame count, frame rate and duration."""

    path: Path
    frames: int
    fps: float
    seconds: float  # duration of the output


def parse_span(text: str) -> tuple[int, int]:
    """'a:b' → (a, b), frames a ≤ t < b."""
    try:
        a, b = (int(x) for x in str(text).split(":"))
    except ValueError:
        raise InputError(f"span {text!r}: expected two frame numbers as a:b (e.g. 20:45)") from None
    if not 0 <= a < b:
        raise InputError(f"span {text!r}: expected 0 ≤ a < b")
    return a, b


#: a root whose one link to the body changes length by more than this over the motion is no bone (m)
MAX_ROOT_STRETCH_M = 0.3


def _drawable(tr: Track) -> Track:
    """Return the track without a root joint that is no part of the body.

    A mocap file's root left at the origin while the hips walk away (Bandai Namco's ``joint_Root``) was drawn as
    a stick across the floor and held the camera at the origin (an audit); as the exporters' mannequin, it is
    left out: a root with one child whose distance to it changes by metres."""
    m = tr.motion
    kids = [c for c, p in enumerate(m.parents) if p == 0]
    if m.num_joints < 3 or m.parents[0] != -1 or len(kids) != 1 or m.joint_names[0] in tr.highlight:
        return tr
    gap = np.linalg.norm(m.positions[:, kids[0]] - m.positions[:, 0], axis=-1)
    if float(np.ptp(gap)) <= MAX_ROOT_STRETCH_M:
        return tr
    parents = tuple(-1 if p <= 0 else p - 1 for p in m.parents[1:])
    body = Motion(tuple(m.joint_names[1:]), parents, m.positions[:, 1:], m.fps, metadata=dict(m.metadata))
    return replace(tr, motion=body)


def _check_tracks(tracks: Sequence[Track], span: tuple[int, int] | None = None) -> None:
    if not tracks:
        raise InputError("nothing to render: give at least one motion")
    for tr in tracks:
        tr.motion.check_values()      # positions changed in place since the Motion was made (NaN, 1e6 m)
        unknown = set(tr.highlight) - set(tr.motion.joint_names)
        if unknown:
            raise InputError(f"highlight joints {sorted(unknown)} are not in the motion's skeleton")
    n = tracks[0].motion.num_frames
    if span is not None and not 0 <= span[0] < span[1] <= n:   # (a span past the end drew nothing, exit 0)
        raise InputError(f"span {span[0]}:{span[1]}: not inside the first motion's {n} frames; expected "
                         f"0 <= a < b <= {n}")


def _timebase(tracks: Sequence[Track], config: RenderConfig) -> tuple[float, int]:
    fps = float(config.fps or tracks[0].motion.fps)
    n = max(int(math.ceil(tr.motion.duration_s * fps - 1e-6)) for tr in tracks)
    return fps, max(n, 1)


def _recentre(pos: np.ndarray, centre_xz: np.ndarray) -> np.ndarray:
    out = pos.copy()
    out[..., 0] -= centre_xz[0]
    out[..., 2] -= centre_xz[1]
    return out


def _root_centre(pos: np.ndarray) -> np.ndarray:
    root = pos[:, 0, [0, 2]]
    return (root.min(0) + root.max(0)) / 2


def _place(tracks: Sequence[Track], config: RenderConfig, fps: float, n: int) -> list[np.ndarray]:
    """Per-track positions (n, J, 3) placed on the shared floor for the grid or overlay layout."""
    sampled = [resample_positions(tr.motion.positions.astype(np.float64), tr.motion.fps, fps, n) for tr in tracks]
    if config.layout == "overlay":
        allroot = np.concatenate([p[:, 0, [0, 2]] for p in sampled])
        centre = (allroot.min(0) + allroot.max(0)) / 2
        return [_recentre(p, centre) for p in sampled]
    centred = [_recentre(p, _root_centre(p)) for p in sampled]
    k = len(centred)
    cols = k if k <= 4 else math.ceil(math.sqrt(k))
    # lanes run along the camera's right vector, rows away from it, so figures never stand behind each other
    az = math.radians(config.camera.azimuth_deg)
    right = np.array([math.cos(az), 0.0, -math.sin(az)])
    back = np.array([-math.sin(az), 0.0, -math.cos(az)])
    width = max(np.ptp(p.reshape(-1, 3) @ right) for p in centred) + 0.5
    depth = max(np.ptp(p.reshape(-1, 3) @ back) for p in centred) + 1.0
    placed = []
    for i, p in enumerate(centred):
        r, c = divmod(i, cols)
        placed.append(p + (c - (cols - 1) / 2) * width * right + r * depth * back)
    return placed


def _styles(tracks: Sequence[Track], config: RenderConfig) -> list[FigureStyle]:
    styles = []
    for i, tr in enumerate(tracks):
        ghost = config.layout == "overlay" and i < len(tracks) - 1
        styles.append(
            FigureStyle(
                color=tr.color or (GHOST_COLOR if ghost else PALETTE[i % len(PALETTE)]),
                highlight=frozenset(tr.highlight),
                alpha=config.ghost_alpha if ghost else 1.0,
                trail=tr.trail,
            )
        )
    return styles


def _camera(
    config: RenderConfig, points: np.ndarray, fps: float, labels: bool, caption_lines: int, travel: float
) -> tuple[np.ndarray, CameraConfig]:
    """Camera poses; ``auto`` follows when one figure's root travels more than 3 m, else stays fixed."""
    cam = config.camera
    top = 0.02
    if config.captions:
        top = min(0.05 + 0.062 * caption_lines, 0.4)  # the caption panel: lines of ≈ 5.2 % of the height
    cam = replace(
        cam,
        top_reserve=max(cam.top_reserve, top),
        bottom_reserve=max(cam.bottom_reserve, 0.07 if config.timeline else 0.0),
        headroom_m=max(cam.headroom_m, 0.42 if labels else 0.0),
    )
    if cam.mode == "auto":
        cam = replace(cam, mode="follow" if travel > 3.0 else "fixed")
    return camera_path(points, config.width, config.height, cam, fps=fps), cam


class _Scene(NamedTuple):
    stage: Stage
    poses: np.ndarray  # (n, 4, 4)
    placed: list[np.ndarray]
    fps: float
    n: int
    camera: CameraConfig


def _build(tracks: Sequence[Track], config: RenderConfig, caption: Sequence[str] = ()) -> _Scene:
    config.validate()
    _check_tracks(tracks)
    select_backend(config.backend)
    tracks = [_drawable(tr) for tr in tracks]
    fps, n = _timebase(tracks, config)
    placed = _place(tracks, config, fps, n)
    figures = [
        Figure(p, tr.motion.joint_names, tr.motion.parents, st, config.stage)
        for p, tr, st in zip(placed, tracks, _styles(tracks, config), strict=True)
    ]
    points = np.concatenate(placed, axis=1)  # (n, N·J, 3)
    labels = config.layout == "grid" and any(tr.label for tr in tracks)
    lines = len(wrap_lines([c for c in caption if c], config.width, config.height)) + (
        1 if config.captions else 0
    )
    travel = max(float(np.ptp(p[:, 0, [0, 2]], axis=0).max()) for p in placed)
    poses, cam = _camera(config, points, fps, labels, lines, travel)
    still = poses[0] if bool((poses == poses[0]).all()) else None  # a camera that does not move
    stage = Stage(
        figures, config.width, config.height, math.radians(cam.yfov_deg), config.stage, config.backend, still
    )
    return _Scene(stage, poses, placed, fps, n, cam)


def _overlay_spec(
    sc: _Scene,
    tracks: Sequence[Track],
    config: RenderConfig,
    t: int,
    caption: Sequence[str],
    span: tuple[int, int] | None,
) -> OverlaySpec:
    labels: list[Label] = []
    legend: list[tuple[str, tuple[float, float, float]]] = []
    styles = _styles(tracks, config)
    if config.layout == "grid":
        for p, tr, st in zip(sc.placed, tracks, styles, strict=True):
            if not tr.label:
                continue
            top = p[t, :, :].copy()
            anchor = top[top[:, 1].argmax()] + np.array([0.0, 0.28, 0.0])
            xy = project(anchor[None], sc.poses[t], sc.camera.yfov_deg, config.width, config.height)[0]
            labels.append(Label(tr.label, (float(xy[0]), float(xy[1])), st.color))
    else:
        legend = [
            (tr.label + (" (ghost)" if st.alpha < 1 else ""), st.color)
            for tr, st in zip(tracks, styles, strict=True)
            if tr.label
        ]
    out_span = None
    scale = sc.fps / tracks[0].motion.fps
    if span is not None:
        out_span = (int(round(span[0] * scale)), int(round(span[1] * scale)))
    return OverlaySpec(
        caption=tuple(caption) if config.captions else (),
        labels=tuple(labels),
        num_frames=sc.n,
        frame=t,
        fps=sc.fps,
        span=out_span,
        show_time=config.captions,
        timeline=config.timeline,
        legend=tuple(legend),
        segments=_segments(tracks[0].motion, sc.fps) if config.captions else (),
    )


def _segments(motion: Motion, fps: float) -> tuple[tuple[int, int, str], ...]:
    """Return a shot's segments (its ``timeline`` metadata) as (first, stop) frames at ``fps`` and prompts."""
    out = []
    for seg in motion.metadata.get("timeline") or ():
        try:
            a, b, text = float(seg["start_s"]), float(seg["end_s"]), str(seg["text"])
        except (KeyError, TypeError, ValueError):
            return ()
        out.append((int(round(a * fps)), int(round(b * fps)), text))
    return tuple(out)


def render_frames(
    tracks: Sequence[Track],
    config: RenderConfig = RenderConfig(),
    caption: Sequence[str] = (),
    span: tuple[int, int] | None = None,
) -> Iterator[np.ndarray]:
    """Frames (H, W, 3) uint8 of the grid or overlay layout, in order, at the output frame rate."""
    if config.layout == "filmstrip":
        raise InputError("the filmstrip layout makes a still image: write it as .png")
    config.validate()
    _check_tracks(tracks, span)
    _, n = _timebase(tracks, config)
    workers = movie_workers(config, n)
    if workers > 1:
        from pgr2m.render.workers import render_in_workers  # (a module-level import: a cycle with the worker)

        select_backend(config.backend)  # the choice reaches the workers through PYOPENGL_PLATFORM
        yield from render_in_workers(tracks, config, caption, span, workers, n, (config.height, config.width))
        return
    sc = _build(tracks, config, caption)
    try:
        for t in range(sc.n):
            yield _frame(sc, tracks, config, t, caption, span)
    finally:
        sc.stage.close()


def _frame(sc: _Scene, tracks, config: RenderConfig, t: int, caption, span) -> np.ndarray:
    # the stage's frame is a new array each time: the overlay is drawn on it, not on a copy
    return draw_overlay(
        sc.stage.render(t, sc.poses[t]), _overlay_spec(sc, tracks, config, t, caption, span), copy=False
    )


def num_output_frames(tracks: Sequence[Track], config: RenderConfig) -> tuple[float, int]:
    """(fps, frame count) of the movie ``render_frames`` yields."""
    return _timebase(tracks, config)


def render_still(
    tracks: Sequence[Track],
    config: RenderConfig = RenderConfig(),
    caption: Sequence[str] = (),
    span: tuple[int, int] | None = None,
) -> np.ndarray:
    """One frame (``config.still_frame``, default the middle) of the grid or overlay layout."""
    _check_tracks(tracks, span)
    if config.layout == "filmstrip":
        from pgr2m.render.filmstrip import render_filmstrip

        return render_filmstrip(tracks, config, caption, span)
    sc = _build(tracks, config, caption)
    try:
        if config.still_frame is not None and not 0 <= config.still_frame < sc.n:    # was clamped without a word
            raise InputError(f"frame {config.still_frame} is not a frame of the output's {sc.n} (expected 0 to "
                             f"{sc.n - 1})")
        t = sc.n // 2 if config.still_frame is None else config.still_frame
        return draw_overlay(
            sc.stage.render(t, sc.poses[t]), _overlay_spec(sc, tracks, config, t, caption, span)
        )
    finally:
        sc.stage.close()


def render_to_file(
    tracks: Sequence[Track],
    out: str | os.PathLike,
    config: RenderConfig = RenderConfig(),
    caption: Sequence[str] = (),
    span: tuple[int, int] | None = None,
    progress=None,
) -> RenderResult:
    """Render to ``out`` (.mp4, .gif or .png), atomically; ``progress(1)`` is called per frame written."""
    from pgr2m.render.video import write_frames, write_png

    _check_tracks(tracks, span)       # here, before any frame is drawn (a worker's error would wrap it)
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".mp4", ".gif", ".png"):
        raise InputError(f"{out}: unknown output type {suffix or '(none)'}; expected .mp4, .gif or .png")
    if suffix == ".png":
        write_png(render_still(tracks, config, caption, span), out)
        return RenderResult(out, 1, 0.0, 0.0)
    if config.layout == "filmstrip":
        raise InputError(f"{out}: the filmstrip layout makes a still image; write it as .png")
    if suffix == ".mp4" and (config.width % 2 or config.height % 2):
        raise InputError(
            f"MP4 (H.264, yuv420p) needs an even width and height; got {config.width}x{config.height}"
        )
    fps, _ = _timebase(tracks, config)

    def frames() -> Iterator[np.ndarray]:
        for f in render_frames(tracks, config, caption, span):
            yield f
            if progress is not None:
                progress(1)

    n = write_frames(frames(), out, fps)
    return RenderResult(out, n, fps, n / fps)
