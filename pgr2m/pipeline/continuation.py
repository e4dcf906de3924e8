"""Continuing a motion past its last frame with the model, so an edit that needs more of it has more.

A faster pace over a span (:mod:`pgr2m.pipeline.locomotion`) replays more of the source than the span is long,
and the frames after the span go on from where the replay got to: on a short motion that runs past its last
frame. :func:`continue_motion` writes the rest: the motion is tokenized, its last C pose-code frames are the
base Transformer's **context** (as a shot's next segment continues the one before it,
:mod:`pgr2m.pipeline.shots`), new pose codes are sampled for the motion's own caption, the refine Transformer
adds their residual codes (backend ``"pgr2m"``), and the codes, the motion's and the new, are decoded at once.

The decoding is the model's own rendering of the codes, in its canonical frame: its part after the motion's
last frame is turned about +Y and moved so that its root and heading continue the motion's at that frame, and
the difference of pose at the junction fades out over :data:`JOIN_SECONDS`. A motion that was cleaned up
(``cleanup`` in its metadata) has the new frames cleaned up too (that fade moves planted feet); either way the
result is put on the motion's rig fitted on the motion's own frames, which stay the input's bit for bit.

Shapes: T frames (the motion), N new frames, T′ pose-code frames, J = 22 joints; metres, Y up.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from pgr2m.cleanup import cleanup_motion
from pgr2m.errors import InputError
from pgr2m.geometry.realise import realise
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion
from pgr2m.pipeline.generate import (
    BACKENDS,
    DEFAULT_CLEANUP,
    TextToMotionModel,
    check_guidance,
    check_refine_guidance,
    decode_codes,
)
from pgr2m.pipeline.locomotion import heading_rad, turn_y
from pgr2m.posecodes import MODEL_STRIDE

__all__ = ["continue_motion", "JOIN_SECONDS", "CONTEXT_TOKENS"]

#: the pose-code frames of the motion the base Transformer continues from (C; 4 = 0.8 s, as a shot's segments)
CONTEXT_TOKENS = 4
#: the junction's difference of pose fades out over this long
JOIN_SECONDS = 0.4


def _fall(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return 1.0 - x * x * (3.0 - 2.0 * x)


@torch.no_grad()
def continue_motion(motion: Motion, model: TextToMotionModel, frames: int, *, seed: int = 0,
                    text: str | None = None) -> Motion:
    """Return ``motion`` (T frames) followed by ``frames`` frames the model writes as its continuation.

    The motion must be on the T2M joints at the model's frame rate (a motion the model made); ``text``: the
    caption to continue with (default: the motion's own). Backend: the motion's ``backend`` metadata (``"pgr2m"``
    or ``"como"``). The first T frames are the input's, bit for bit. Deterministic in ``seed``."""
    from pgr2m.pipeline.edit import tokenize_motion

    if frames <= 0:
        return motion
    if tuple(motion.joint_names) != T2M.joint_names:
        raise InputError("continuing a motion needs it on the 22 T2M joints in T2M order")
    if abs(motion.fps - model.fps) > 1e-6:
        raise InputError(f"continuing a motion needs it at the model's {model.fps:g} fps; it is at {motion.fps:g}")
    backend = str(motion.metadata.get("backend", "pgr2m"))
    backend = backend if backend in BACKENDS else "pgr2m"
    caption = text if text is not None else str(motion.metadata.get("text", ""))
    codes = tokenize_motion(motion, model)
    t, tl = motion.num_frames, codes.pose.shape[0]
    max_tokens = model.base.config.max_tokens
    c = min(CONTEXT_TOKENS, tl, max_tokens - 1)
    n_new = min(-(-(t + frames - MODEL_STRIDE * tl) // MODEL_STRIDE) + 1, max_tokens - c)
    if MODEL_STRIDE * (tl + n_new) < t + frames:
        raise InputError(f"the model continues a motion by at most {MODEL_STRIDE * (max_tokens - c)} frames; "
                         f"{frames} were asked")
    gen = torch.Generator().manual_seed(int(seed) * 2 + 7)
    cond = model.prefix([caption], None, model.base.config)
    guidance = check_guidance(model, None)
    sample = model.base.sample(cond.vectors, cond.mask, lengths=torch.tensor([c + n_new]), greedy=False,
                               generator=[gen], context=codes.pose[tl - c:][None], guidance=guidance)
    pose = torch.cat([codes.pose, sample.codes[0, c:c + n_new].bool()])                  # (T′ + N′, 392)
    residual = None
    refine = backend == "pgr2m" and model.refine is not None and model.tokenizer.num_stages > 0
    if refine:
        rc = model.prefix([caption], None, model.refine.config)
        win = pose[tl - c:][None]                                                       # (1, C + N′, 392)
        keep = torch.zeros(1, model.tokenizer.num_stages, win.shape[1], dtype=codes.residual.dtype)
        keep[0, :, :c] = codes.residual[:, tl - c:]
        keep_mask = torch.zeros(1, win.shape[1], dtype=torch.bool)
        keep_mask[0, :c] = True
        res = model.refine.predict(rc.vectors, rc.mask, win, torch.tensor([win.shape[1]]), greedy=True,
                                   generator=[torch.Generator().manual_seed(int(seed) * 2 + 9)], keep=keep,
                                   keep_mask=keep_mask, guidance=check_refine_guidance(model, None))[0]
        residual = torch.cat([codes.residual, res[:, c:]], 1)                            # (S, T′ + N′)
    cleaned = DEFAULT_CLEANUP if motion.metadata.get("cleanup") else None
    decoded = decode_codes(model, pose, residual, backend, cleanup=cleaned).astype(np.float64)  # (4(T′+N′), J, 3)
    src = motion.positions.astype(np.float64)
    q = t - 1                                   # the junction: the motion's last frame, in both
    if decoded.shape[0] < t + frames:
        raise InputError("the continuation decoded too few frames")
    phi = float(heading_rad(src[q:q + 1])[0] - heading_rad(decoded[q:q + 1])[0])
    tail = decoded[q:t + frames] - decoded[q, 0] * np.array([1.0, 0.0, 1.0])           # about its root
    tail = turn_y(tail, np.full(tail.shape[0], phi)) + src[q, 0] * np.array([1.0, 0.0, 1.0])
    # the foot the motion stands on at the junction stays where it stands: the continuation is moved along the
    # floor so that its foot is there, and the rest of the pose's jump fades out (fading the foot too would
    # slide it while it is planted)
    feet = (T2M.contact_order[:2], T2M.contact_order[2:])                                # (ankle, toe) per leg
    speed = [np.linalg.norm(np.diff(src[max(q - 2, 0):q + 1, list(f)][..., [0, 2]], axis=0), axis=-1).max()
             if q >= 1 else 0.0 for f in feet]
    stand = list(feet[int(np.argmin(speed))])
    tail = tail + (src[q, stand] - tail[0, stand]).mean(axis=0) * np.array([1.0, 0.0, 1.0])
    gap = src[q] - tail[0]                                                              # (J, 3) the pose's jump
    gap[stand, 0] = 0.0
    gap[stand, 2] = 0.0
    fade = _fall(np.arange(tail.shape[0]) / max(JOIN_SECONDS * motion.fps, 1.0))
    tail = tail + fade[:, None, None] * gap
    out = np.concatenate([src, tail[1:]])                                               # (T + N, J, 3)
    kept = np.zeros(out.shape[0], dtype=bool)
    kept[:t] = True
    if cleaned is not None:     # the junction's fade moved planted feet: clean the new frames up (a model's feet)
        config = replace(cleaned, split_steps=False, own_foot_shape=False)
        out = cleanup_motion(replace(motion, positions=out.astype(np.float32), rotations=None), config,
                             keep=kept).motion.positions
    else:                       # on the motion's rig (fitted on its own frames)
        out = realise(out, motion.parents, motion.joint_names, motion.fps, rest_frames=kept if t >= 2 else None)
    out = np.asarray(out).astype(motion.positions.dtype)
    out[:t] = motion.positions
    meta = {**motion.metadata, "continued": {"frames": int(frames), "seed": int(seed), "text": caption}}
    return Motion(motion.joint_names, motion.parents, out, motion.fps, metadata=meta)
