"""The rig: what every exporter writes — a joint tree with rest offsets and per-frame local transforms.

``build_rig(motion, options)`` runs IK (:mod:`.ik`), applies the root-motion mode, resamples to the output
frame rate (slerp for rotations, linear for translations), optionally prepends a rest-pose frame, and converts
to the output units and up axis. Writers then only serialise. ``Rig.world_positions()`` is forward kinematics
of exactly what is written, in output units and axes: the round-trip tests compare readers against it.

Shapes: T frames (output), J joints (output, +1 with a ground root), quaternions (w, x, y, z).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pgr2m.errors import InputError
from pgr2m.exporters.mannequin import Mesh, mannequin_mesh
from pgr2m.exporters.presets import GROUND_ROOT_NAME, ExportOptions, joint_display_names
from pgr2m.files import not_utf8
from pgr2m.geometry.ik import IKResult, solve_ik
from pgr2m.geometry.kinematics_np import forward_kinematics_np, rest_positions
from pgr2m.geometry.rotations_np import qfix, qinv, qmul, qslerp
from pgr2m.motion import Motion, frames_for_duration

__all__ = [
    "Rig",
    "build_rig",
    "fit",
    "exact_fps",
    "MIN_FRAMES",
    "axis_conversion",
    "expected_positions",
    "mannequin_for",
    "provenance",
    "json_safe",
    "animation_name",
    "parent_rotations",
]

log = logging.getLogger(__name__)

MIN_FRAMES = 2
_UNMAPPED_SAID: set[tuple[str, tuple[str, ...]]] = set()  # (naming, joint names) already warned about
PROVENANCE_KEYS = ("text", "seed", "backend", "model_id", "model_hash", "source")


@dataclass(frozen=True)
class Rig:
    """A skeleton and its animation in output units and axes."""

    joint_names: tuple[str, ...]  # display names (naming style applied)
    source_names: tuple[str, ...]  # the motion's own names (+ "root" for a ground root)
    parents: tuple[int, ...]
    offsets: np.ndarray  # (J, 3) rest local translations (the root's: its rest position)
    translations: (
        np.ndarray
    )  # (T, J, 3) local translations per frame (constant = offsets except animated joints)
    rotations: np.ndarray  # (T, J, 4) local rotations (w, x, y, z), unit, sign-continuous
    fps: float
    up_axis: str
    units: str
    meters_per_unit: float
    animated_translation: tuple[
        int, ...
    ]  # joints whose translation changes over time (the root, a ground root's pelvis)
    ik_error_m: np.ndarray  # (J_motion,) max FK(IK(positions)) error per motion joint, metres
    metadata: dict[str, Any] = field(default_factory=dict)
    has_rest_frame: bool = False
    end_sites: np.ndarray | None = None  # (J, 3) End Site offsets of the leaves, output units (None, NaN: the BVH
    #                                      writer's own, half the leaf's bone): a BVH character's, kept
    position_channels: tuple[int, ...] = ()  # joints a BVH is written with position channels for although they
    #                                         do not move (a BVH character's own layout; their values the offsets)
    rest_rotations: np.ndarray | None = None  # (J, 4) each joint's rest world rotation (None: the identity, BVH's
    #                                         frames); :func:`pgr2m.exporters.bone_frames.bone_frames` sets them

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.rotations.shape[0])

    @property
    def num_joints(self) -> int:
        """Number of joints J."""
        return len(self.parents)

    @property
    def times(self) -> np.ndarray:
        """(T,) seconds of each output frame."""
        return np.arange(self.num_frames, dtype=np.float64) / self.fps

    def world_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics → (positions (T, J, 3), world rotations (T, J, 4))."""
        return forward_kinematics_np(
            self.rotations.astype(np.float64), self.translations.astype(np.float64), self.parents
        )

    def world_positions(self) -> np.ndarray:
        """Return the joints' world positions (T, J, 3) by forward kinematics, output units and axes."""
        return self.world_transforms()[0]

    def rest_local_rotations(self) -> np.ndarray:
        """(J, 4) each joint's rest rotation in its parent's frame (the identity without ``rest_rotations``)."""
        if self.rest_rotations is None:
            out = np.zeros((self.num_joints, 4))
            out[:, 0] = 1.0
            return out
        o = self.rest_rotations.astype(np.float64)
        return qmul(qinv(parent_rotations(o, self.parents)), o)

    def rest_world_positions(self) -> np.ndarray:
        """(J, 3) joint positions of the rest pose (bind pose), root at its rest offset."""
        if self.rest_rotations is None:
            return rest_positions(self.offsets, self.parents)
        return forward_kinematics_np(self.rest_local_rotations()[None], self.offsets.astype(np.float64)[None],
                                     self.parents)[0][0]

    def leaves(self) -> tuple[int, ...]:
        """Return the joints without children."""
        has_child = set(p for p in self.parents if p >= 0)
        return tuple(j for j in range(self.num_joints) if j not in has_child)


def parent_rotations(rotations: np.ndarray, parents) -> np.ndarray:
    """(J, 4) each joint's parent's rotation of ``rotations`` (J, 4); the identity for a root."""
    return np.array([rotations[p] if p >= 0 else [1.0, 0.0, 0.0, 0.0] for p in parents], dtype=np.float64)


def axis_conversion(up_axis: str) -> np.ndarray:
    """Return the rotation (3, 3) from pgr2m's Y-up frame to the output frame (Y: identity; Z: +90° about X)."""
    if up_axis == "Y":
        return np.eye(3)
    return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _resample(
    rot: np.ndarray, trans: np.ndarray, fps_in: float, fps_out: float
) -> tuple[np.ndarray, np.ndarray]:
    """Resample rotations (T, J, 4) by slerp and translations (T, J, 3) linearly to ``fps_out``, same duration.

    A clip of T frames lasts T / fps: the output has round(T · fps_out / fps_in) frames, the last holding the
    last pose where they run past it (an 80-frame 20 fps clip is 96 frames at 24 fps, 120 at 30; it was 95 and
    119, its last 17–33 ms cut and its last pose never shown: an audit)."""
    t_in = rot.shape[0]
    n_out = frames_for_duration(t_in, fps_in, fps_out)
    u = np.arange(n_out) * (fps_in / fps_out)  # fractional input frame of each output frame
    i0 = np.minimum(np.floor(u + 1e-9).astype(np.int64), t_in - 1)
    i1 = np.minimum(i0 + 1, t_in - 1)
    frac = np.clip(u - i0, 0.0, 1.0)
    out_r = qslerp(rot[i0], rot[i1], np.broadcast_to(frac[:, None], (n_out, rot.shape[1])))
    out_t = trans[i0] * (1 - frac)[:, None, None] + trans[i1] * frac[:, None, None]
    return out_r, out_t


# frame rates that files state inexactly (a BVH "Frame Time: 0.0333333" is 30.00003 fps): within 2e-5 of one
# of these, the rate is that one
_COMMON_RATES = (12.5, 15.0, 20.0, 24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 90.0, 100.0, 120.0, 240.0,
                 24000 / 1001, 30000 / 1001, 60000 / 1001)


def exact_fps(fps: float) -> float:
    """Snap ``fps`` to the rate it means: a common rate or a whole number within 2e-5 (relative), else ``fps``."""
    fps = float(fps)
    for rate in (*_COMMON_RATES, float(round(fps))):
        if rate > 0 and abs(fps - rate) <= 2e-5 * rate:
            return rate
    return fps


def fit(motion: Motion) -> IKResult:
    """Fit the rig of ``motion`` (:func:`pgr2m.geometry.ik.solve_ik`).

    Pass it to :func:`build_rig` for several outputs of one motion so that the IK runs once.
    """
    if motion.num_frames < MIN_FRAMES:
        raise InputError(
            f"motion is too short to export: {motion.num_frames} frame(s); expected at least "
            f"{MIN_FRAMES} frames"
        )
    return solve_ik(motion.positions, motion.parents, motion.joint_names, motion.fps)


def build_rig(motion: Motion, options: ExportOptions, ik: IKResult | None = None) -> Rig:
    """Build the rig to write for ``motion`` with ``options``; InputError for motions that cannot be exported.

    ``ik`` is the motion's :func:`fit`, computed when not given.
    """
    motion.check_values()                       # positions changed in place since the Motion was made
    if ik is None:
        ik = fit(motion)
    t, j = ik.local_rotations.shape[:2]
    names = tuple(motion.joint_names)
    parents = tuple(motion.parents)
    rot = ik.local_rotations.copy()
    trans = ik.translations.copy()
    root = ik.root_positions.copy()
    offsets = ik.offsets.copy()
    # the body's horizontal path: the root's, or that of a translating root child (mocap whose root stays put)
    body = ik.animated[1] if len(ik.animated) > 1 else 0
    path = ik.root_positions if body == 0 else motion.positions[:, body].astype(np.float64)
    # the rest pose stands on the floor: the lowest rest joint at y = 0, the root above the origin
    rest = rest_positions(offsets, parents)  # the IK's root offset is 0: root at the origin
    # (a root whose children all translate is not part of the body: the body's lowest joint goes on the floor)
    kids = [k for k in range(1, j) if parents[k] == 0]
    body_joints = [k for k in range(j) if k != 0 or not kids or any(c not in ik.animated for c in kids)]
    rest_root = np.array([0.0, -rest[body_joints, 1].min(), 0.0])
    animated = tuple(ik.animated)
    mode = options.root_motion
    if mode == "in_place":
        root[:, [0, 2]] -= path[:, [0, 2]]
    if mode == "ground":
        # a new joint 0 on the floor under the body carries its horizontal travel; the old root keeps the rest
        ground = np.zeros((t, 3))
        ground[:, [0, 2]] = path[:, [0, 2]]
        names = (GROUND_ROOT_NAME,) + names
        parents = (-1,) + tuple(p + 1 for p in parents)
        ident = np.zeros((t, 1, 4))
        ident[..., 0] = 1.0
        rot = np.concatenate((ident, rot), axis=1)
        trans = np.concatenate((ground[:, None], trans), axis=1)
        trans[:, 1] = root - ground
        offsets = np.concatenate((np.zeros((1, 3)), offsets), axis=0)
        offsets[1] = rest_root
        offsets[0] = 0.0
        animated = (0, *(k + 1 for k in animated))
        j += 1
    else:
        trans[:, 0] = root
        offsets[0] = rest_root
    fps = exact_fps(motion.fps)
    if options.fps is not None and abs(float(options.fps) - fps) > 1e-9:
        rot, trans = _resample(rot, trans, fps, float(options.fps))
        fps = float(options.fps)
    if options.rest_frame:
        rest_rot = np.zeros((1, j, 4))
        rest_rot[..., 0] = 1.0
        rot = np.concatenate((rest_rot, rot), axis=0)
        trans = np.concatenate((offsets[None], trans), axis=0)
    # output axes and units: conjugate rotations by the axis change, rotate and scale translations
    c = axis_conversion(options.up_axis)
    if options.up_axis != "Y":
        qc = np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0])  # +90° about X
        rot = qmul(qmul(qc, rot), qc * np.array([1.0, -1.0, -1.0, -1.0]))
    s = options.scale
    trans = trans @ c.T * s
    offsets = offsets @ c.T * s
    rot = qfix(rot / np.linalg.norm(rot, axis=-1, keepdims=True), axis=0, start_positive=True)
    worst = np.argsort(-ik.position_error_m)[:3]
    log.info(
        "IK: FK(IK(positions)) max error per joint (mm): %s",
        ", ".join(f"{motion.joint_names[k]} {ik.position_error_m[k] * 1000:.3f}" for k in worst),
    )
    display = joint_display_names(names, options.naming)
    if options.naming != "smpl" and display == names and (options.naming, names) not in _UNMAPPED_SAID:
        _UNMAPPED_SAID.add((options.naming, names))    # once: the CLI's report and the writer both build the rig
        log.warning(
            "naming %r has no mapping for this skeleton's joints; keeping the motion's own names",
            options.naming,
        )
    if len(set(display)) != len(display):
        raise InputError(f"joint names must be unique; got {', '.join(display)}")
    return Rig(
        joint_names=display,
        source_names=names,
        parents=parents,
        offsets=offsets,
        translations=trans,
        rotations=rot,
        fps=fps,
        up_axis=options.up_axis,
        units=options.units,
        meters_per_unit=options.meters_per_unit,
        animated_translation=animated,
        ik_error_m=ik.position_error_m,
        metadata=dict(motion.metadata),
        has_rest_frame=bool(options.rest_frame),
    )


def expected_positions(motion: Motion, options: ExportOptions) -> np.ndarray:
    """Return the motion's own positions (T, J, 3) in the output units and axes (no resampling, root 'hips').

    For tests: with native fps, root_motion='hips' and no rest frame, ``build_rig(...).world_positions()`` and
    every reader should give these.
    """
    return motion.positions.astype(np.float64) @ axis_conversion(options.up_axis).T * options.scale


def mannequin_for(rig: Rig, segments: int = 12, soles: bool = True) -> Mesh:
    """Mesh the skinned mannequin in the rig's rest pose (output units/axes), joint indices in rig order.

    A ground root gets no geometry (its bone to the pelvis is not part of the body), nor does the bone to a
    translating joint (a mocap root left at the origin while the hips travel). ``soles``: each foot's underside
    shaped to stand flat on the floor where the motion's foot does (:mod:`pgr2m.exporters.soles`).
    """
    body = [j for j, n in enumerate(rig.source_names) if not (n == GROUND_ROOT_NAME and rig.parents[j] < 0)]
    remap = {j: k for k, j in enumerate(body)}
    parents = [remap.get(rig.parents[j], -1) for j in body]
    c = axis_conversion(rig.up_axis)  # the mannequin is built Y up (its floor, its facing), then turned
    rest = rig.rest_world_positions()[body] @ c
    translating = [remap[k] for k in rig.animated_translation if k in remap and parents[remap[k]] >= 0]
    mesh = mannequin_mesh(rest, parents, segments=segments, joint_names=[rig.source_names[j] for j in body],
                          translating=translating)
    lookup = np.array(body, dtype=np.int32)
    indices = np.where(mesh.joint_weights > 0, lookup[mesh.joint_indices], 0).astype(np.int32)  # unused: 0
    mesh = mesh._replace(
        joint_indices=indices,
        vertices=(mesh.vertices.astype(np.float64) @ c.T).astype(np.float32),
        normals=(mesh.normals.astype(np.float64) @ c.T).astype(np.float32),
    )
    if not soles:
        return mesh
    from pgr2m.exporters.soles import stand_soles

    positions, rotations = rig.world_transforms()
    first = 1 if rig.has_rest_frame else 0              # the T-pose frame stands otherwise than the motion
    up = np.array([0.0, 0.0, 1.0]) if rig.up_axis == "Z" else np.array([0.0, 1.0, 0.0])
    return stand_soles(mesh, rig.rest_world_positions(), rig.parents, positions[first:], rotations[first:],
                       rig.rest_rotations, up, rig.meters_per_unit, rig.fps)


def json_safe(value: Any, depth: int = 0) -> Any:
    """Return ``value`` as JSON that every reader takes.

    NUL and the other control characters but tab and newline are dropped from strings (USD cuts a string at a
    NUL; FBX and many tools choke on them), a lone surrogate (bytes that were not UTF-8) becomes U+FFFD and a
    string is cut at :data:`MAX_TEXT` characters; a non-finite float becomes its name ("nan", "inf": JSON has no
    NaN, and glTF readers refuse the file) and an integer past 64 bits its digits (USD overflowed); nesting past
    :data:`MAX_DEPTH` becomes text; numpy scalars and arrays numbers and lists, anything else its ``str``."""
    if isinstance(value, str):
        text = value.translate(_CONTROL_CHARACTERS)
        if not_utf8(text):
            text = "".join("\ufffd" if not_utf8(c) else c for c in text)
        return text if len(text) <= MAX_TEXT else text[:MAX_TEXT] + "…"
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, int):
        return value if -(2**63) <= value < 2**63 else json_safe(str(value))
    if isinstance(value, float):
        return value if np.isfinite(value) else str(value)
    if depth >= MAX_DEPTH and isinstance(value, (dict, list, tuple, np.ndarray)):
        return json_safe(str(value)[:MAX_TEXT])
    if isinstance(value, dict):
        return {json_safe(str(k)): json_safe(v, depth + 1) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [json_safe(v, depth + 1) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    return json_safe(str(value))


#: provenance strings are cut at this many characters (a 20 MB prompt made a 100 MB GLB), nesting at this depth
MAX_TEXT = 10_000
MAX_DEPTH = 16
_CONTROL_CHARACTERS = {c: None for c in range(32) if chr(c) not in "\t\n"} | {0x7F: None}


def animation_name(metadata: dict[str, Any], fallback: str) -> str:
    """Return the name an animation takes from its motion's text (cleaned by :func:`json_safe`), or ``fallback``."""
    text = json_safe(str(metadata.get("text") or "")).strip()
    return text or fallback


def provenance(rig: Rig) -> dict[str, Any]:
    """Scalar provenance values for customData / extras (text, seed, backend, model id and hash, source …).

    Every value is :func:`json_safe`; ``metadata_json`` is all of the motion's metadata as strict JSON."""
    meta = json_safe(rig.metadata)
    out: dict[str, Any] = {}
    for key in PROVENANCE_KEYS:
        if key in meta and meta[key] is not None:
            v = meta[key]
            out[key] = v if isinstance(v, (int, float, str, bool)) else json.dumps(v, sort_keys=True, allow_nan=False)
    out["metadata_json"] = json.dumps(meta, sort_keys=True, allow_nan=False)
    out["ik_max_error_mm"] = float(np.round(rig.ik_error_m.max() * 1000.0, 4))
    out["generator"] = "pgr2m"
    return out
