"""Camera framing: fixed, follow and orbit paths that keep every figure of every frame in view.

All three look at the figures from the front-right and slightly above (the canonical body faces +Z, its left
at +X). ``fixed`` frames the bounding box of the whole motion once; ``follow`` keeps a constant distance (the
largest per-frame extent) and tracks the smoothed centre of the figures; ``orbit`` circles the whole motion's
bounding box. Poses are OpenGL camera-to-world matrices (the camera looks down its −Z axis, +Y up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pgr2m.errors import InputError

__all__ = ["CameraConfig", "CAMERA_MODES", "CAMERA_VIEWS", "camera_config", "camera_path", "look_at", "project"]

CAMERA_MODES = ("fixed", "follow", "orbit")
#: named viewpoints (azimuth from the front +Z towards the body's left +X, elevation), in degrees, for a body
#: facing +Z: "side" looks at its left side (a bow in profile), "top" from high above
CAMERA_VIEWS: dict[str, tuple[float, float]] = {
    "front": (0.0, 8.0), "side": (90.0, 6.0), "three-quarter": (28.0, 14.0), "top": (0.0, 72.0)}


@dataclass(frozen=True)
class CameraConfig:
    """How the camera frames the motion: path mode, field of view, view angles, margins."""

    mode: str = "fixed"
    yfov_deg: float = 38.0
    azimuth_deg: float = 28.0  # from the front (+Z) towards the body's left (+X)
    elevation_deg: float = 14.0
    margin: float = 1.12  # extra room around the framed box
    orbit_turns: float = 1.0  # full turns over the clip
    follow_smooth_s: float = 1.0  # moving-average window of the tracked centre
    body_radius_m: float = 0.12  # joints are centres; the mannequin's surface reaches this far out
    top_reserve: float = 0.0  # fraction of the image height kept free at the top (captions) …
    bottom_reserve: float = 0.0  # … and at the bottom (the timeline bar)
    headroom_m: float = 0.0  # extra height framed above the figures (labels above the heads)
    view: str | None = None  # the CAMERA_VIEWS name the angles came from (a filmstrip turns its poses to it)


def camera_config(name: str) -> CameraConfig:
    """Build the camera config of ``--camera NAME``.

    NAME is a path mode (auto, fixed, follow, orbit) or a view (front, side, three-quarter, top; framed as
    ``auto`` frames).
    """
    if name == "auto" or name in CAMERA_MODES:
        return CameraConfig(mode=name)
    if name in CAMERA_VIEWS:
        az, el = CAMERA_VIEWS[name]
        return CameraConfig(mode="auto", azimuth_deg=az, elevation_deg=el, view=name)
    raise InputError(f"unknown camera {name!r}; expected one of auto, {', '.join(CAMERA_MODES)}, "
                     f"{', '.join(CAMERA_VIEWS)}")


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """4×4 camera-to-world pose at ``eye`` looking at ``target`` (OpenGL convention)."""
    up = np.array([0.0, 1.0, 0.0]) if up is None else up
    z = eye - target
    z = z / max(np.linalg.norm(z), 1e-9)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


def _direction(az_deg: float, el_deg: float) -> np.ndarray:
    az, el = np.radians(az_deg), np.radians(el_deg)
    return np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])


def _fit_distance(
    points: np.ndarray, target: np.ndarray, view_dir: np.ndarray, tan_h: float, tan_v: float
) -> float:
    """Smallest distance along ``view_dir`` from ``target`` at which all ``points`` (N, 3) fit the frustum."""
    pose = look_at(target + view_dir, target)
    rel = points - target
    xc, yc, zc = rel @ pose[:3, 0], rel @ pose[:3, 1], rel @ pose[:3, 2]
    need = np.maximum(zc + np.abs(xc) / tan_h, zc + np.abs(yc) / tan_v)
    return float(need.max())


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def camera_path(
    points: np.ndarray, width: int, height: int, config: CameraConfig = CameraConfig(), fps: float = 20.0
) -> np.ndarray:
    """Camera poses (T, 4, 4) framing ``points`` (T, N, 3): every joint of every figure, per output frame."""
    if config.mode not in CAMERA_MODES:
        raise InputError(f"unknown camera {config.mode!r}; expected one of {', '.join(CAMERA_MODES)}")
    pts = np.asarray(points, dtype=np.float64)
    t = pts.shape[0]
    r = config.body_radius_m
    tan_real = np.tan(np.radians(config.yfov_deg) / 2)
    free = 1.0 - config.top_reserve - config.bottom_reserve
    if not 0.2 <= free <= 1.0:
        raise InputError("camera: top and bottom reserves must leave at least 20 % of the image")
    tan_v = tan_real / config.margin * free
    tan_h = tan_real / config.margin * width / height
    lo = pts.reshape(-1, 3).min(0) - r
    hi = pts.reshape(-1, 3).max(0) + r
    hi[1] += config.headroom_m
    lo[1] = min(lo[1], 0.0)  # keep the floor contact in view
    view = _direction(config.azimuth_deg, config.elevation_deg)
    lift = (
        config.top_reserve - config.bottom_reserve
    ) * tan_real  # × distance: shifts the box into the free band

    def framed(target: np.ndarray, d: float, direction: np.ndarray) -> np.ndarray:
        pose = look_at(target + d * direction, target)
        pose[:3, 3] += pose[:3, 1] * lift * d
        return pose

    if config.mode == "fixed":
        target = (lo + hi) / 2
        d = _fit_distance(_box_corners(lo, hi), target, view, tan_h, tan_v)
        return np.repeat(framed(target, d, view)[None], t, axis=0)
    if config.mode == "orbit":
        target = (lo + hi) / 2
        radius = np.linalg.norm(hi - lo) / 2
        d = radius / np.sin(np.arctan(min(tan_h, tan_v)))
        poses = np.empty((t, 4, 4))
        for i in range(t):
            az = config.azimuth_deg + 360.0 * config.orbit_turns * i / max(t, 1)
            poses[i] = framed(target, d, _direction(az, config.elevation_deg))
        return poses
    # follow: the centre of each frame's box, smoothed; one distance that fits every frame
    flo, fhi = pts.min(1) - r, pts.max(1) + r  # (T, 3)
    fhi[:, 1] += config.headroom_m
    flo[:, 1] = np.minimum(flo[:, 1], 0.0)
    centres = (flo + fhi) / 2
    win = max(int(round(config.follow_smooth_s * fps)), 1)
    kernel = np.ones(win) / win
    pad = np.pad(centres, ((win // 2, win - 1 - win // 2), (0, 0)), mode="edge")
    smooth = np.stack([np.convolve(pad[:, k], kernel, mode="valid") for k in range(3)], 1)
    d = max(_fit_distance(_box_corners(flo[i], fhi[i]), smooth[i], view, tan_h, tan_v) for i in range(t))
    return np.stack([framed(c, d, view) for c in smooth])


def project(points: np.ndarray, pose: np.ndarray, yfov_deg: float, width: int, height: int) -> np.ndarray:
    """Pixels (N, 2) (x right, y down) of world ``points`` (N, 3) seen from ``pose``; NaN behind."""
    rel = np.asarray(points, np.float64) - pose[:3, 3]
    xc, yc, zc = rel @ pose[:3, 0], rel @ pose[:3, 1], rel @ pose[:3, 2]
    f = (height / 2) / np.tan(np.radians(yfov_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = width / 2 + f * xc / -zc
        v = height / 2 - f * yc / -zc
    out = np.stack((u, v), 1)
    out[zc >= 0] = np.nan
    return out
