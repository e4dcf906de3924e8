"""Motions shared by the export tests (exporters/ and the export CLI): procedural walk, wave and squat, plus a
backwards-facing and a lying-down variant that exercise the IK away from the canonical facing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pgr2m.data.procedural import squat, walk, wave
from pgr2m.motion import Motion

BACKWARDS = np.diag([-1.0, 1.0, -1.0])  # 180° about Y: faces −Z
LYING = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # +90° about X: lying on its back


def rotated(m: Motion, r: np.ndarray, lift: float = 0.0) -> Motion:
    pos = m.positions.astype(np.float64) @ r.T
    pos[..., 1] += lift - pos[..., 1].min()
    return replace(m, positions=pos.astype(np.float32))


def make_cases() -> dict[str, Motion]:
    w = walk(seconds=2.0, turn_deg=90.0)
    return {
        "walk": w,
        "wave": wave(seconds=1.5, side="left"),
        "squat": squat(seconds=1.5),
        "backwards": rotated(w, BACKWARDS),
        "lying": rotated(wave(seconds=1.5), LYING, lift=0.1),
    }


CASES = make_cases()
