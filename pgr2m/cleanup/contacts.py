"""Foot contacts: when each ankle and toe is planted, from height, speed and the model's own contact channels.

A foot joint is a contact candidate when it is near the floor (its *sole height*: the joint's height minus the
height it has above the floor when the foot is flat, minus the floor) and slow. Each cue becomes a score in
[0, 1] that is 1 below its *enter* level and 0 above its *exit* level (linear between); their product is the
geometric score. The generating model predicts four foot-contact features (HumanML3D's last four: left ankle,
left toe, right ankle, right toe; trained on "moved less than √0.002 m in a frame"); when given they are mixed
in with weight ``channel_weight``. Hysteresis turns the score into contacts that do not flicker: a contact
starts when the score reaches ``start_score`` and lasts while it stays above ``stay_score`` (and the joint
below the exit height and speed); one-frame gaps are closed and runs shorter than ``min_frames`` dropped.
:func:`split_steps` then ends a contact where the input's foot steps to a new place within it.

Shapes: T frames, J_f = 4 foot joints. Heights and speeds are for the T2M body and scale with the leg length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ContactConfig", "detect_contacts", "split_steps", "contact_runs", "foot_speeds"]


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
    still_speed_mps: float = 0.1           # a contact's still part: slower than this ...
    still_frames: int = 3                  # ... for at least this many frames
    step_m: float = 0.015                  # two still parts of one contact this far apart are two (a shuffled step;
    #                                        3 cm held a kick's still foot 1.6 cm from where it stood)
    release_m: float = 0.015               # a contact's ends farther than this from its still part are free
    slide_max_s: float = 1.0               # a contact never still, moving > step_m, at most this long: a slide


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


def split_steps(planted: np.ndarray, feet: np.ndarray, speed: np.ndarray, config: ContactConfig = ContactConfig(),
                scale: float = 1.0, fps: float = 20.0) -> np.ndarray:
    """End a contact where the foot steps to a new place within it: (T, J_f) bool, a copy of ``planted``.

    A run of contact (one foot joint) whose joint stands still (slower than ``still_speed_mps`` for ``still_frames``
    or more), moves, and stands still again more than ``step_m`` from where it stood is two contacts — a foot
    shuffled along the floor, which the height and speed thresholds (made to catch feet that skate) keep as one:
    held at the run's mean place, such a foot would land away from both of its places. So is one whose foot goes
    farther than ``step_m`` from both places between them (a toe drawn out along the floor and back, which held
    moved it by 5 cm). The frames between the two still parts are left free. Likewise the frames before a run's
    first still part and after its last that are more than ``release_m`` from it are the foot landing and leaving (a
    heel rising while the thresholds still call it planted), not the contact. A run without a still part, at most
    ``slide_max_s`` long, is no contact where the foot goes farther than ``step_m`` from its mean place in it: a
    real foot slid on purpose (a dancer's toe drawn 15 cm along the floor in half a second, which held at its mean
    place moved the toe by 8 cm). Otherwise it is left as it is: a foot that skates for longer without ever standing
    still is not drawn but skating. ``feet`` (T, J_f, 3) positions; ``speed`` (T, J_f) m/s at ``fps``.

    The clean-up applies it to motions without a model's contact channels (mocap, files): a generated foot the
    model calls planted stands still for a moment and then skates, and freeing it then would keep the skating
    (on the built-in model, PGR²M's in-place skating after clean-up 0.002 → 0.037 m/s with the splits alone,
    0.088 with the released ends too).
    """
    c = config
    out = planted.copy()
    still = speed < c.still_speed_mps * scale
    for j in range(planted.shape[1]):
        xz = feet[:, j][:, [0, 2]]
        for a, b in contact_runs(planted[:, j]):
            parts = [(a + p, a + q) for p, q in contact_runs(still[a:b, j]) if q - p >= c.still_frames]
            if not parts:
                slid = np.linalg.norm(xz[a:b] - xz[a:b].mean(axis=0), axis=-1).max() > c.step_m * scale
                if slid and b - a <= c.slide_max_s * fps:
                    out[a:b, j] = False         # a slide: a real foot drawn along the floor on purpose
                continue
            places = [xz[p:q].mean(axis=0) for p, q in parts]
            for (_, p1), (q0, _), here, there in zip(parts[:-1], parts[1:], places[:-1], places[1:], strict=True):
                between = xz[p1:q0]
                away = min(np.linalg.norm(between - here, axis=-1).max(initial=0.0),
                           np.linalg.norm(between - there, axis=-1).max(initial=0.0))
                if np.linalg.norm(there - here) > c.step_m * scale or away > c.step_m * scale:
                    out[p1:q0, j] = False
            far = c.release_m * scale
            first, last = parts[0][0], parts[-1][1]
            lead = np.linalg.norm(xz[a:first] - places[0], axis=-1) > far
            trail = np.linalg.norm(xz[last:b] - places[-1], axis=-1) > far
            if lead.any():                                  # free from the run's start to the last far frame
                out[a:a + int(np.flatnonzero(lead)[-1]) + 1, j] = False
            if trail.any():                                 # free from the first far frame to the run's end
                out[last + int(np.flatnonzero(trail)[0]):b, j] = False
    return out
