"""Procedural motions made by forward kinematics on the T2M skeleton: always-available test and demo clips.

These are deterministic functions of their arguments (no data files): a walk, a one-arm wave and a squat. They are
simple gaits, not mocap, but they exercise every joint, move the root and keep the feet near the floor.

NumPy float64 throughout (no torch), so ``pgr2m render procedural:walk`` and ``pgr2m recipe check`` start without
loading torch.
"""

from __future__ import annotations

import math

import numpy as np

from pgr2m.geometry.kinematics_np import forward_kinematics_np
from pgr2m.geometry.rotations_np import axis_angle_to_quat, qmul
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion

__all__ = ["walk", "wave", "squat", "PROCEDURAL_CLIPS"]

_X = np.array([1.0, 0.0, 0.0])
_Y = np.array([0.0, 1.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])


def _rot(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotations by ``angle`` (T,) radians about one ``axis`` (3,) → (T, 4)."""
    angle = np.asarray(angle, dtype=np.float64)
    return axis_angle_to_quat(np.broadcast_to(axis, angle.shape + (3,)), angle)


def _identity(t: int) -> np.ndarray:
    q = np.zeros((t, T2M.num_joints, 4))
    q[..., 0] = 1.0
    return q


def _canonical_offsets() -> np.ndarray:
    """(J, 3) bone vectors of the canonical T2M skeleton (unit direction × length)."""
    return np.array(T2M.raw_offsets, dtype=np.float64) * np.array(T2M.bone_lengths_m, dtype=np.float64)[:, None]


def _finish(local: np.ndarray, root: np.ndarray, fps: float, text: str) -> Motion:
    # local (T, J, 4), root (T, 3): the root moves by ``root``, every other joint sits at its bone offset
    translations = np.broadcast_to(_canonical_offsets(), local.shape[:2] + (3,)).copy()  # (T, J, 3)
    translations[:, 0] = root
    pos, _ = forward_kinematics_np(local, translations, T2M.parents)
    pos[..., 1] -= pos[..., 1].min()  # floor at y = 0
    return Motion.from_joints(pos.astype(np.float32), fps=fps, text=text, backend="procedural")


def _arms_down(local: np.ndarray, phase: np.ndarray, swing_deg: float) -> None:
    # shoulders (16 left, 17 right) swing about X opposite to the legs; arms slightly away from the body
    sw = math.radians(swing_deg) * np.sin(phase)
    local[:, 16] = qmul(_rot(_Z, np.full_like(phase, math.radians(8.0))), _rot(_X, sw))
    local[:, 17] = qmul(_rot(_Z, np.full_like(phase, math.radians(-8.0))), _rot(_X, -sw))
    local[:, 18] = _rot(_X, -math.radians(15.0) - 0.1 * (1 + np.sin(phase)))
    local[:, 19] = _rot(_X, -math.radians(15.0) - 0.1 * (1 - np.sin(phase)))


def walk(seconds: float = 4.0, fps: float = 20.0, speed_mps: float = 1.2, turn_deg: float = 0.0) -> Motion:
    """Make a walk forward (+Z at the start), optionally turning by ``turn_deg`` over the clip."""
    t = max(int(round(seconds * fps)), 2)
    time = np.arange(t, dtype=np.float64) / fps
    cadence_hz = 0.9
    phase = 2 * math.pi * cadence_hz * time
    local = _identity(t)
    yaw = np.deg2rad(np.float64(turn_deg)) * time / max(time[-1], 1e-9)
    local[:, 0] = _rot(_Y, yaw)
    hip = math.radians(25.0) * np.sin(phase)
    local[:, 1] = _rot(_X, -hip)
    local[:, 2] = _rot(_X, hip)
    knee_l = math.radians(30.0) * np.maximum(1 + np.sin(phase + math.pi / 2), 0) / 2 * 2
    knee_r = math.radians(30.0) * np.maximum(1 + np.sin(phase - math.pi / 2), 0) / 2 * 2
    local[:, 4] = _rot(_X, knee_l)
    local[:, 5] = _rot(_X, knee_r)
    local[:, 7] = _rot(_X, -0.5 * knee_l + 0.2)
    local[:, 8] = _rot(_X, -0.5 * knee_r + 0.2)
    _arms_down(local, phase, 20.0)
    local[:, 3] = _rot(_X, np.full_like(phase, math.radians(3.0)))
    # root: forward along the (turning) heading, slight bob
    step = speed_mps / fps
    heading = np.stack((np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)), -1)  # (T, 3)
    root = np.cumsum(heading * step, axis=0) - heading[:1] * step
    root[:, 1] = 0.92 + 0.02 * np.cos(2 * phase)
    return _finish(local, root, fps, "a person walks forward")


def wave(seconds: float = 3.0, fps: float = 20.0, side: str = "right") -> Motion:
    """Standing, waving one hand above the head (``side`` = "right" or "left")."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right'; got {side!r}")
    t = max(int(round(seconds * fps)), 2)
    time = np.arange(t, dtype=np.float64) / fps
    phase = 2 * math.pi * 1.5 * time
    local = _identity(t)
    _arms_down(local, np.zeros_like(phase), 0.0)
    # the body's right side is -X: raising the right arm sideways rotates the right shoulder about +Z
    shoulder, elbow, sign = (17, 19, 1.0) if side == "right" else (16, 18, -1.0)
    raise_amt = np.minimum(time / 0.6, 1.0)
    local[:, shoulder] = _rot(_Z, sign * math.radians(150.0) * raise_amt)
    local[:, elbow] = _rot(_Z, sign * (math.radians(20.0) + math.radians(25.0) * np.sin(phase) * raise_amt))
    root = np.zeros((t, 3))
    root[:, 1] = 0.92
    return _finish(local, root, fps, f"a person waves the {side} hand")


def squat(seconds: float = 3.0, fps: float = 20.0) -> Motion:
    """Two squats, arms forward."""
    t = max(int(round(seconds * fps)), 2)
    time = np.arange(t, dtype=np.float64) / fps
    depth = 0.5 * (1 - np.cos(2 * math.pi * time / (seconds / 2)))
    local = _identity(t)
    bend = math.radians(75.0) * depth
    local[:, 1] = _rot(_X, -bend)
    local[:, 2] = _rot(_X, -bend)
    local[:, 4] = _rot(_X, 2 * bend)
    local[:, 5] = _rot(_X, 2 * bend)
    local[:, 7] = _rot(_X, -bend)
    local[:, 8] = _rot(_X, -bend)
    local[:, 3] = _rot(_X, 0.4 * bend)
    local[:, 16] = _rot(_X, -math.radians(80.0) * np.ones_like(depth))
    local[:, 17] = _rot(_X, -math.radians(80.0) * np.ones_like(depth))
    root = np.zeros((t, 3))
    thigh, shin = T2M.bone_lengths_m[4], T2M.bone_lengths_m[7]
    root[:, 1] = 0.92 - (thigh + shin) * (1 - np.cos(bend))
    return _finish(local, root, fps, "a person squats down twice")


PROCEDURAL_CLIPS = {"walk": walk, "wave": wave, "squat": squat}
