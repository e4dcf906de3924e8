"""Procedural motions made by forward kinematics on the T2M skeleton: always-available test and demo clips.

These are deterministic functions of their arguments (no data files): a walk, a one-arm wave and a squat. They are
simple gaits, not mocap, but they exercise every joint, move the root and keep the feet near the floor.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from pgr2m.geometry.kinematics import forward_kinematics
from pgr2m.geometry.rotations import axis_angle_to_quat, qmul
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion

__all__ = ["walk", "wave", "squat", "PROCEDURAL_CLIPS"]

_X = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
_Y = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
_Z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)


def _rot(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    return axis_angle_to_quat(axis.expand(angle.shape + (3,)), angle)


def _identity(t: int) -> torch.Tensor:
    q = torch.zeros(t, T2M.num_joints, 4, dtype=torch.float64)
    q[..., 0] = 1.0
    return q


def _finish(local: torch.Tensor, root: torch.Tensor, fps: float, text: str) -> Motion:
    fk = forward_kinematics(local, root, T2M.canonical_offsets(), T2M.parents)
    pos = fk.positions.clone()
    pos[..., 1] -= pos[..., 1].min()  # floor at y = 0
    return Motion.from_joints(pos.numpy().astype(np.float32), fps=fps, text=text, backend="procedural")


def _arms_down(local: torch.Tensor, phase: torch.Tensor, swing_deg: float) -> None:
    # shoulders (16 left, 17 right) swing about X opposite to the legs; arms slightly away from the body
    sw = math.radians(swing_deg) * torch.sin(phase)
    local[:, 16] = qmul(_rot(_Z, torch.full_like(phase, math.radians(8.0))), _rot(_X, sw))
    local[:, 17] = qmul(_rot(_Z, torch.full_like(phase, math.radians(-8.0))), _rot(_X, -sw))
    local[:, 18] = _rot(_X, -math.radians(15.0) - 0.1 * (1 + torch.sin(phase)))
    local[:, 19] = _rot(_X, -math.radians(15.0) - 0.1 * (1 - torch.sin(phase)))


def walk(seconds: float = 4.0, fps: float = 20.0, speed_mps: float = 1.2, turn_deg: float = 0.0) -> Motion:
    """A walk forward (+Z at the start), optionally turning by ``turn_deg`` over the clip."""
    t = max(int(round(seconds * fps)), 2)
    time = torch.arange(t, dtype=torch.float64) / fps
    cadence_hz = 0.9
    phase = 2 * math.pi * cadence_hz * time
    local = _identity(t)
    yaw = torch.deg2rad(torch.tensor(turn_deg, dtype=torch.float64)) * time / time[-1].clamp_min(1e-9)
    local[:, 0] = _rot(_Y, yaw)
    hip = math.radians(25.0) * torch.sin(phase)
    local[:, 1] = _rot(_X, -hip)
    local[:, 2] = _rot(_X, hip)
    knee_l = math.radians(30.0) * (1 + torch.sin(phase + math.pi / 2)).clamp_min(0) / 2 * 2
    knee_r = math.radians(30.0) * (1 + torch.sin(phase - math.pi / 2)).clamp_min(0) / 2 * 2
    local[:, 4] = _rot(_X, knee_l)
    local[:, 5] = _rot(_X, knee_r)
    local[:, 7] = _rot(_X, -0.5 * knee_l + 0.2)
    local[:, 8] = _rot(_X, -0.5 * knee_r + 0.2)
    _arms_down(local, phase, 20.0)
    local[:, 3] = _rot(_X, torch.full_like(phase, math.radians(3.0)))
    # root: forward along the (turning) heading, slight bob
    step = speed_mps / fps
    heading = torch.stack((torch.sin(yaw), torch.zeros_like(yaw), torch.cos(yaw)), -1)
    root = torch.cumsum(heading * step, dim=0) - heading[:1] * step
    root[:, 1] = 0.92 + 0.02 * torch.cos(2 * phase)
    return _finish(local, root, fps, "a person walks forward")


def wave(seconds: float = 3.0, fps: float = 20.0, side: str = "right") -> Motion:
    """Standing, waving one hand above the head (``side`` = "right" or "left")."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right'; got {side!r}")
    t = max(int(round(seconds * fps)), 2)
    time = torch.arange(t, dtype=torch.float64) / fps
    phase = 2 * math.pi * 1.5 * time
    local = _identity(t)
    _arms_down(local, torch.zeros_like(phase), 0.0)
    # the body's right side is -X: raising the right arm sideways rotates the right shoulder about +Z
    shoulder, elbow, sign = (17, 19, 1.0) if side == "right" else (16, 18, -1.0)
    raise_amt = torch.clamp(time / 0.6, max=1.0)
    local[:, shoulder] = _rot(_Z, sign * math.radians(150.0) * raise_amt)
    local[:, elbow] = _rot(_Z, sign * (math.radians(20.0) + math.radians(25.0) * torch.sin(phase) * raise_amt))
    root = torch.zeros(t, 3, dtype=torch.float64)
    root[:, 1] = 0.92
    return _finish(local, root, fps, f"a person waves the {side} hand")


def squat(seconds: float = 3.0, fps: float = 20.0) -> Motion:
    """Two squats, arms forward."""
    t = max(int(round(seconds * fps)), 2)
    time = torch.arange(t, dtype=torch.float64) / fps
    depth = 0.5 * (1 - torch.cos(2 * math.pi * time / (seconds / 2)))
    local = _identity(t)
    bend = math.radians(75.0) * depth
    local[:, 1] = _rot(_X, -bend)
    local[:, 2] = _rot(_X, -bend)
    local[:, 4] = _rot(_X, 2 * bend)
    local[:, 5] = _rot(_X, 2 * bend)
    local[:, 7] = _rot(_X, -bend)
    local[:, 8] = _rot(_X, -bend)
    local[:, 3] = _rot(_X, 0.4 * bend)
    local[:, 16] = _rot(_X, -math.radians(80.0) * torch.ones_like(depth))
    local[:, 17] = _rot(_X, -math.radians(80.0) * torch.ones_like(depth))
    root = torch.zeros(t, 3, dtype=torch.float64)
    thigh, shin = T2M.bone_lengths_m[4], T2M.bone_lengths_m[7]
    root[:, 1] = 0.92 - (thigh + shin) * (1 - torch.cos(bend))
    return _finish(local, root, fps, "a person squats down twice")


PROCEDURAL_CLIPS = {"walk": walk, "wave": wave, "squat": squat}
