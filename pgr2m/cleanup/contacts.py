"""Foot contacts: when each ankle and toe is planted, from height, speed and the model's own contact channels.

A foot joint is a contact candidate when it is near the floor (its *sole height*: the joint's height minus the
height it has above the floor when the foot is flat, minus the floor) and slow. Each cue becomes a score in
[0, 1] that is 1 below its *enter* level and 0 above its *exit* level (linear between); their product is the
geometric score. The generating model predicts four foot-contact features (HumanML3D's last four: left ankle,
left toe, right ankle, right toe; trained on "moved less than √0.002 m in a frame"); when given they are mixed
in with weight ``channel_weight``. Hysteresis turns the score into contacts that do not flicker: a contact
starts when the score reaches ``start_score`` and lasts while it stays above ``stay_score`` (and the joint
below the exit height and speed); one-frame gaps are closed and runs shorter than ``min_frames`` dropped.

Shapes: T frames, J_f = 4 foot joints. Heights and speeds are for the T2M body and scale with the leg length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ContactConfig", "detect_contacts", "contact_runs", "foot_speeds"]


@dataclass(frozen=True)
class ContactConfig:
    """Thresholds of contact detection (for the T2M body; they scale with the leg length)."""

    enter_height_m: float = 0.05           # toes
    exit_height_m: float = 0.09
    heel_enter_height_m: float = 0.025     # ankles: a heel that lifts is off the floor (the toe may stay)
    heel_exit_height_m: float = 0.045
    enter_speed_mps: float = 0.6
    exit_speed_mps: float = 1.1
    channel_weight: float = 0.5
    start_score: float = 0.5
    stay_score: float = 0.25
    min_frames: int = 2
    max_gap_frames: int = 1


def foot_speeds(feet: np.ndarray, fps: float) -> np.ndarray:
    """(T, J_f, 3) → (T, J_f) speed in m/s (central differences, one-sided at the ends)."""
    return np.linalg.norm(np.gradient(feet, axis=0), axis=-1) * fps


def _ramp(x: np.ndarray, enter: float, exit_: float) -> np.ndarray:
    return np.clip((exit_ - x) / (exit_ - enter), 0.0, 1.0)


def contact_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True in a (T,) mask."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    edges = np.flatnonzero(m[1:] != m[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _tidy(mask: np.ndarray, min_frames: int, max_gap: int) -> np.ndarray:
    out = mask.copy()
    runs = contact_runs(out)
    for (_, b), (c, _) in zip(runs[:-1], runs[1:], strict=True):
        if c - b <= max_gap:
            out[b:c] = True
    for a, b in contact_runs(out):
        if b - a < min_frames:
            out[a:b] = False
    return out


def detect_contacts(sole_height: np.ndarray, speed: np.ndarray, config: ContactConfig = ContactConfig(),
                    channels: np.ndarray | None = None, scale: float = 1.0) -> np.ndarray:
    """Decide contacts (T, J_f) bool from sole heights (T, J_f) in metres above the floor and speeds (T, J_f) m/s.

    Optionally the model's contact channels (T, J_f) (probabilities or 0/1) count too; J_f: left ankle, left
    toe, right ankle, right toe. ``scale``: the body's size relative to T2M.
    """
    c = config
    enter = np.array([c.heel_enter_height_m, c.enter_height_m] * 2) * scale          # (J_f,)
    exit_ = np.array([c.heel_exit_height_m, c.exit_height_m] * 2) * scale
    score = _ramp(sole_height, enter, exit_) * _ramp(speed, c.enter_speed_mps * scale, c.exit_speed_mps * scale)
    if channels is not None:
        score = c.channel_weight * np.clip(channels, 0.0, 1.0) + (1.0 - c.channel_weight) * score
    allowed = (sole_height < exit_) & (speed < c.exit_speed_mps * scale)
    score = np.where(allowed, score, 0.0)
    t, k = score.shape
    out = np.zeros((t, k), dtype=bool)
    on = np.zeros(k, dtype=bool)
    start, stay = score >= c.start_score, score >= c.stay_score
    for i in range(t):                       # hysteresis: a short loop over frames, J_f joints at once
        on = np.where(on, stay[i], start[i])
        out[i] = on
    for j in range(k):
        out[:, j] = _tidy(out[:, j], c.min_frames, c.max_gap_frames)
    return out
