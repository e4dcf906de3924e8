"""Foot and floor measures of a motion: skating, floor penetration, floating, jitter.

What an animator sees first in an imported motion: feet that slide while planted, feet through the floor, a body
hovering above it, and high-frequency shaking. All are measured on joint positions (T, J, 3) in metres, Y up:

* **feet** are the ankle and toe joints of both legs (T2M: 7, 10, 8, 11 — the order of the model's foot-contact
  features); a foot joint is **in contact** while it is within :data:`CONTACT_HEIGHT_M` of the floor;
* **skating** is a foot joint's horizontal speed (m/s, central differences) while it is in contact;
* **penetration**: how far the lowest foot joint is below the floor; a frame *penetrates* when that is more than
  :data:`PENETRATION_TOL_M`, and *deeply* when it is more than :data:`DEEP_PENETRATION_M`;
* **floating**: how far the lowest foot joint is above :data:`CONTACT_HEIGHT_M` (no foot near the floor);
* **jitter**: the mean joint acceleration magnitude (m/s², second differences), over all joints and frames;
* a clip is **locomotion** when its root travels at ≥ :data:`LOCOMOTION_SPEED_MPS` on average (horizontally),
  otherwise **in place**: skating is summarised per group (in place: the mean of the clips' means; locomotion:
  the median of the clips' medians).

The floor is y = 0 by default (the HumanML3D convention: a real clip's lowest foot is at 0 and the model is
trained on that); pass ``floor`` for another level. Shapes: T frames, J joints, J_f = 4 foot joints.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from pgr2m.errors import InputError

__all__ = ["FootMeasures", "measure_feet", "summarise_feet", "T2M_FEET", "CONTACT_HEIGHT_M",
           "PENETRATION_TOL_M", "DEEP_PENETRATION_M", "LOCOMOTION_SPEED_MPS"]

T2M_FEET = (7, 10, 8, 11)          # left ankle, left toe, right ankle, right toe (the contact-feature order)
CONTACT_HEIGHT_M = 0.05
PENETRATION_TOL_M = 1e-3           # float noise and sub-millimetre contact are not penetration
DEEP_PENETRATION_M = 0.01
LOCOMOTION_SPEED_MPS = 0.12        # real in-place clips stay below 0.1 m/s, the slowest walks above 0.15


@dataclass(frozen=True)
class FootMeasures:
    """One clip's measures (speeds m/s, depths m, accelerations m/s², fractions of frames in [0, 1])."""

    frames: int
    locomotion: bool
    root_speed_mps: float
    contact_fraction: float        # (frame, foot joint) samples in contact
    skating_mean_mps: float        # NaN when no foot joint is ever in contact
    skating_median_mps: float
    skating_max_mps: float
    penetration_frames: float      # frames with a foot joint more than PENETRATION_TOL_M below the floor
    deep_penetration_frames: float  # … more than DEEP_PENETRATION_M below
    penetration_max_m: float
    floating_frames: float         # frames with every foot joint above CONTACT_HEIGHT_M
    floating_mean_m: float         # mean height of the lowest foot joint above CONTACT_HEIGHT_M (0 when below)
    jitter_mps2: float

    def as_dict(self) -> dict:
        """Return the measures as a JSON-ready dict."""
        return asdict(self)


def _velocity(x: np.ndarray, fps: float) -> np.ndarray:
    """(T, …) → (T, …) central differences × fps (one-sided at the ends)."""
    return np.gradient(x, axis=0) * fps


def measure_feet(positions: np.ndarray, fps: float, feet: Sequence[int] = T2M_FEET, floor: float = 0.0,
                 root: int = 0) -> FootMeasures:
    """Measure one clip: ``positions`` (T, J, 3), ``feet`` the J_f foot joints (ankles and toes).

    ``root``: the joint whose travel says whether the clip is locomotion (a mocap take's pelvis, not its fixed
    ``joint_Root``: a Bandai Namco walk was filed as in place)."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise InputError(f"foot measures need positions of shape (T, J, 3); got {pos.shape}")
    if pos.shape[0] < 3:
        raise InputError(f"foot measures need at least 3 frames; got {pos.shape[0]}")
    feet = list(feet)
    if not feet or max(feet) >= pos.shape[1]:
        raise InputError(f"foot joints {feet} are not joints of a {pos.shape[1]}-joint motion")
    f = pos[:, feet]                                                        # (T, J_f, 3)
    height = f[..., 1] - floor                                              # (T, J_f)
    speed = np.linalg.norm(_velocity(f[..., [0, 2]], fps), axis=-1)          # (T, J_f) horizontal
    contact = height < CONTACT_HEIGHT_M
    slide = speed[contact]
    lowest = height.min(axis=1)                                             # (T,)
    depth = np.maximum(-lowest, 0.0)
    root_speed = float(np.linalg.norm(_velocity(pos[:, root, [0, 2]], fps), axis=-1).mean())
    acc = np.linalg.norm(np.diff(pos, n=2, axis=0), axis=-1) * fps ** 2     # (T − 2, J)
    nan = float("nan")
    return FootMeasures(
        frames=int(pos.shape[0]), locomotion=root_speed >= LOCOMOTION_SPEED_MPS, root_speed_mps=root_speed,
        contact_fraction=float(contact.mean()),
        skating_mean_mps=float(slide.mean()) if slide.size else nan,
        skating_median_mps=float(np.median(slide)) if slide.size else nan,
        skating_max_mps=float(slide.max()) if slide.size else nan,
        penetration_frames=float((depth > PENETRATION_TOL_M).mean()),
        deep_penetration_frames=float((depth > DEEP_PENETRATION_M).mean()),
        penetration_max_m=float(depth.max()),
        floating_frames=float((lowest > CONTACT_HEIGHT_M).mean()),
        floating_mean_m=float(np.maximum(lowest - CONTACT_HEIGHT_M, 0.0).mean()),
        jitter_mps2=float(acc.mean()))


def _nanmean(values: list[float]) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else float("nan")


def _nanmedian(values: list[float]) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")


def summarise_feet(measures: Sequence[FootMeasures]) -> dict[str, float]:
    """Sum up many clips' measures into group numbers.

    They are skating in place (the mean of the clips' means) and in locomotion (the median
    of the clips' medians: a stepping foot's swing passes below 5 cm at speed, which a mean would count),
    penetrating frames (pooled over frames), deepest penetration per clip (mean and max), floating, jitter
    (all clips and in place). Keys are stable: they are the JSON fields of ``pgr2m eval generation``."""
    ms = list(measures)
    if not ms:
        raise InputError("no clips to summarise")
    place = [m for m in ms if not m.locomotion]
    loco = [m for m in ms if m.locomotion]
    frames = np.array([m.frames for m in ms], dtype=np.float64)

    def pooled(key: str) -> float:
        return float(sum(getattr(m, key) * m.frames for m in ms) / frames.sum())

    return {
        "clips": len(ms), "clips_in_place": len(place), "clips_locomotion": len(loco),
        "skating_in_place_mean_mps": _nanmean([m.skating_mean_mps for m in place]),
        "skating_locomotion_median_mps": _nanmedian([m.skating_median_mps for m in loco]),
        "skating_all_mean_mps": _nanmean([m.skating_mean_mps for m in ms]),
        "penetration_frames": pooled("penetration_frames"),
        "deep_penetration_frames": pooled("deep_penetration_frames"),
        "penetration_clip_mean_m": float(np.mean([m.penetration_max_m for m in ms])),
        "penetration_clip_max_m": float(np.max([m.penetration_max_m for m in ms])),
        "floating_frames": pooled("floating_frames"),
        "floating_mean_m": _nanmean([m.floating_mean_m for m in ms]),
        "jitter_mps2": _nanmean([m.jitter_mps2 for m in ms]),
        "jitter_in_place_mps2": _nanmean([m.jitter_mps2 for m in place]),
    }
