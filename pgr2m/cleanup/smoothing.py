"""Jitter removal and rigid bones: a zero-phase low-pass, small fast detail shrunk away, bones back to length.

Two kinds of shaking sit on a decoded motion. *Frame-to-frame* noise lies between ~5 Hz and the Nyquist rate
(10 Hz at 20 fps): a 4th-order Butterworth low-pass run forwards and backwards (zero phase, so nothing lags;
power gain 1 / (1 + (f/f_c)⁸)) at f_c = 5 Hz takes it. *Token-rate* wobble lies below it: the decoder makes 4
frames per token (0.2 s), and detail that changes from token to token, what the residual codes add, has its
energy under the token rate (a per-token step has a sinc² spectrum with its null at 5 Hz), where intended motion
lives too. On the built-in model's in-place motions it is a 2–4.5 Hz wobble of a few mm on every joint of the
trunk, twice CoMo's and four times real mocap's in acceleration (``bench/bench_cleanup.py``); a cutoff low
enough to remove it would flatten a waving hand. What tells it from intended motion is its size, so the band
between ``detail_hz`` (2 Hz) and f_c is kept where its local amplitude (RMS over ~2 s) is well above a floor and
removed where it is below (gain e⁶ / (e⁶ + floor⁶): ½ at the floor, 0.98 at twice it, 0.02 at half of it).
Motion under ``detail_hz`` is kept as it is. The pose (each joint relative to the root) and the body as a whole
(the root) have floors of their own: a wave or a jump moves centimetres, a walk bobs the body by ≥ 3 mm in that
band, and the wobble is ~1–4 mm of pose and ~1 mm of body.

A real take (mocap, a file) is another matter above f_c: there its fast motion is the actor's — a punch's or
a kick's hand carries 25–38 mm of it — and the low-pass took up to 5.5 cm off a hand. ``fast_floor_m`` gives what
the low-pass took back where its local amplitude (RMS over ~0.4 s: a hit lasts ~0.2 s) is above a floor of its
own, so capture noise of a few mm still goes; the stage uses it only for real feet (``CleanupConfig.fast_floor_m``).

Then :func:`rigid_lengths` walks the tree from the root and puts each child back at its bone's length along the
filtered bone's direction, so the skeleton stays rigid.

Shapes: T frames, J joints.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from pgr2m.geometry.time_filters import butter_sos, filtfilt_sos, gaussian_nearest

__all__ = ["low_pass", "remove_jitter", "rigid_lengths", "bone_lengths"]


def bone_lengths(positions: np.ndarray, parents: Sequence[int]) -> np.ndarray:
    """(T, J) each joint's distance to its parent (0 for the root)."""
    par = np.array([max(p, 0) for p in parents])
    return np.linalg.norm(positions - positions[:, par], axis=-1)


def low_pass(positions: np.ndarray, fps: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Low-pass ``positions`` (T, J, 3) at ``cutoff_hz``, forwards and backwards (a copy).

    They are returned unchanged when the cutoff is at or above 90 % of the Nyquist rate or the clip is too
    short to pad.
    """
    t = positions.shape[0]
    nyquist = 0.5 * fps
    if cutoff_hz <= 0 or cutoff_hz >= 0.9 * nyquist or t < 4:
        return positions.copy()
    sos = _butter(order, cutoff_hz / nyquist)
    pad = min(3 * (2 * len(sos) + 1), t - 1)
    return filtfilt_sos(sos, positions, pad)                          # float64, as scipy's was


ENVELOPE_S = 0.5   # σ of the Gaussian that averages a band's power into its local power (±2σ: ~2 s)
FAST_ENVELOPE_S = 0.1  # σ of the same average for the motion above the low-pass: a hit lasts ~0.2 s


def _kept(band: np.ndarray, fps: float, floor_m: float, envelope_s: float = ENVELOPE_S) -> np.ndarray:
    """Return the gain (T, J, 1) e⁶ / (e⁶ + floor⁶) of a band (T, J, 3) whose local power is e².

    The power is the band's squared 3-D length averaged by a Gaussian of σ = ``envelope_s``, after mirroring it
    past each end (even extension). A Gaussian, not a low-pass filter: a Butterworth's ringing took the power
    below zero after a burst (on a dance, a hand's band of 6 cm was taken as none for half a second: its gain
    went from 0 to 1 in one frame, a 5 cm jump). The odd extension that suits positions would make the power
    near an end depend on the band's phase there (2·p(0) − p(t): below zero wherever the band crosses zero at
    the first frame), so that the first and last seconds would lose detail of any size.
    """
    power = (band * band).sum(-1, keepdims=True)                                                  # (T, J, 1)
    t = power.shape[0]
    sigma = envelope_s * fps
    pad = min(int(np.ceil(4.0 * sigma)), t - 1)
    if pad > 0:
        power = np.concatenate([power[pad:0:-1], power, power[-2:-pad - 2:-1]])                    # (T + 2·pad, J, 1)
    power = gaussian_nearest(power, sigma)[pad: pad + t]
    e6 = power ** 3
    return e6 / (e6 + floor_m ** 6)


def remove_jitter(positions: np.ndarray, fps: float, cutoff_hz: float, detail_hz: float, floor_m: float,
                  root_floor_m: float, root: int = 0, fast_floor_m: float = 0.0) -> np.ndarray:
    """Low-pass ``positions`` (T, J, 3) at ``cutoff_hz``, keeping the band above ``detail_hz`` where it is large.

    The band is kept only where it is larger than a floor: the pose's band (each joint's relative to the
    ``root`` joint's) against ``floor_m``, the root's own band (the body as a whole) against
    ``root_floor_m``. ``floor_m`` 0 or ``detail_hz`` not below ``cutoff_hz``: the plain low-pass.

    ``fast_floor_m`` > 0: what the low-pass takes (the motion above ``cutoff_hz``) is given back where its local
    amplitude is larger than that floor — the pose's and the body's each against it — as a real take's kicks,
    punches and hits are; capture noise of a few mm stays removed. 0: all of it is removed."""
    smooth = low_pass(positions, fps, cutoff_hz)
    out = smooth
    if 0 < detail_hz < min(cutoff_hz, 0.9 * 0.5 * fps) and positions.shape[0] >= 4 and floor_m > 0:
        band = smooth - low_pass(positions, fps, detail_hz)                # (T, J, 3)
        whole = band[:, root:root + 1]                                     # (T, 1, 3) the body as a whole
        pose = band - whole
        out = smooth - (1.0 - _kept(pose, fps, floor_m)) * pose
        if root_floor_m > 0:
            out -= (1.0 - _kept(whole, fps, root_floor_m)) * whole
    if fast_floor_m > 0 and positions.shape[0] >= 4:
        fast = positions - smooth                                          # (T, J, 3) what the low-pass took
        whole = fast[:, root:root + 1]                                     # (T, 1, 3)
        pose = fast - whole
        out = (out + _kept(pose, fps, fast_floor_m, FAST_ENVELOPE_S) * pose
               + _kept(whole, fps, fast_floor_m, FAST_ENVELOPE_S) * whole)
    return out


@lru_cache(maxsize=16)
def _butter(order: int, normalised_cutoff: float) -> np.ndarray:
    return butter_sos(order, normalised_cutoff)


def rigid_lengths(positions: np.ndarray, parents: Sequence[int], lengths: np.ndarray,
                  frames: np.ndarray | None = None) -> np.ndarray:
    """Joints (T, J, 3) with bone j at ``lengths`` (T, J) along its current direction, the root kept.

    Parents come before children, so one pass from the root places every joint. ``frames`` (T,) bool: only
    those frames are changed."""
    out = positions.copy()
    sel = slice(None) if frames is None else frames
    src = positions[sel]
    new = out[sel]
    for j, p in enumerate(parents):
        if p < 0:
            continue
        d = src[:, j] - src[:, p]
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        new[:, j] = new[:, p] + d * (lengths[sel][:, j:j + 1] / np.maximum(n, 1e-12))
    out[sel] = new
    return out
