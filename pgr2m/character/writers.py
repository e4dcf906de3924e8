"""Writing a retargeted motion: the character's own glTF animated, or its skeleton through pgr2m's exporters.

* ``.glb``/``.gltf`` onto a glTF character: the character's own document (its meshes, skin, inverse bind matrices
  — the bind pose — and node rest TRS — the rest pose — untouched, its old animations dropped) plus one new
  animation: every joint's local rotation per frame and the pelvis's translation (and a root's above it, with
  root motion ``ground``: :func:`_carriers`).
* ``.fbx`` onto a glTF character: that animated GLB, converted by Blender's FBX exporter (:mod:`pgr2m.exporters.fbx`).
* ``.bvh`` (any character), and ``.glb``/``.gltf``/``.usd*``/``.fbx`` onto a BVH character: the character's
  skeleton as a :class:`pgr2m.exporters.rig.Rig` whose rest pose has identity world rotations (BVH's
  convention; a glTF character's bind pose is baked into its offsets), written by pgr2m's exporters with the
  procedural mannequin where the format carries a mesh. USD onto a glTF character also gets the mannequin; USD
  onto a USD character with a skinned mesh carries that mesh (its bind pose = the rest pose written).

The rest pose is explicit in every file (BVH OFFSETs, glTF node TRS and inverse bind matrices, USD rest and
bind transforms); ``rest_frame`` additionally prepends one frame in it. Units, up axis and fps follow the
options/preset; joint names stay the character's (a preset's ``naming`` does not rename a character).
"""

from __future__ import annotations

import base64
import copy
import json
import logging
import os
import struct
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pgr2m.character.transfer import Retargeted
from pgr2m.errors import InputError
from pgr2m.exporters.bone_frames import bone_frames
from pgr2m.exporters.presets import ExportOptions
from pgr2m.exporters.rig import Rig, animation_name, axis_conversion, provenance
from pgr2m.files import atomic_path
from pgr2m.geometry.rotations import matrix_to_quat, qfix, qinv, qmul, qrot

__all__ = ["retarget_rig", "character_gltf", "write_retargeted", "retarget_to_file", "write_on_own_file",
           "own_units", "on_own_joints", "retarget_for_output",
           "OUTPUT_SUFFIXES"]

log = logging.getLogger(__name__)

OUTPUT_SUFFIXES = (".bvh", ".glb", ".gltf", ".usda", ".usdc", ".usd", ".usdz", ".fbx")


def _meta(res: Retargeted) -> dict[str, Any]:
    meta = dict(res.metadata)
    meta["retarget"] = {
        "character": res.character.name,
        "profile": res.joint_map.profile,
        "scale": round(res.scale, 6),
        "map": {k: res.character.joint_names[v] for k, v in res.joint_map.mapped().items()},
    }
    return meta


def _carriers(res: Retargeted, mode: str) -> tuple[dict[int, np.ndarray], tuple[int, ...]]:
    """World positions (T, 3) of the pelvis and the joints above it, by root-motion mode; and those that move.

    The joints above the pelvis do not turn. ``hips`` (the default): the pelvis carries the travel and the joints
    above it stay at rest (a mocap BVH's root at the origin); ``in_place``: the same without horizontal travel;
    ``ground``: the skeleton root above the pelvis carries the pelvis's travel along the floor (Unreal's root
    motion) and the pelvis the rest of its path (the bob). A character without a joint above its pelvis: the
    pelvis carries it all."""
    ch = res.character
    pel = res.joint_map.mapped()["pelvis"]
    rest = ch.rest_positions.astype(np.float64)
    pelvis = res.positions[:, pel].astype(np.float64).copy()
    if mode == "in_place":
        pelvis[:, [0, 2]] = rest[pel, [0, 2]]
    above = ch.ancestors(pel)
    t = pelvis.shape[0]
    world = {k: np.broadcast_to(rest[k], (t, 3)).copy() for k in above}
    world[pel] = pelvis
    if mode == "ground" and above:
        travel = (pelvis - rest[pel]) * np.array([1.0, 0.0, 1.0])
        for k in above:
            world[k] = world[k] + travel
        return world, (above[0], pel)
    return world, (pel,)


def retarget_rig(res: Retargeted, options: ExportOptions) -> Rig:
    """Build the retargeted character as a Rig with identity rest rotations, in the options' units and axes."""
    ch = res.character
    t, j = res.positions.shape[:2]
    rest = ch.rest_positions.astype(np.float64)
    offsets = np.array([rest[c] if p < 0 else rest[c] - rest[p] for c, p in enumerate(ch.parents)])
    trans = np.broadcast_to(offsets, (t, j, 3)).copy()
    world, moving = _carriers(res, options.root_motion)
    for k, x in world.items():          # the joints above the pelvis do not turn: offsets along world axes
        p = ch.parents[k]
        trans[:, k] = x if p < 0 else x - world[p]
    rot = res.local_rotations()
    if options.rest_frame:
        ident = np.zeros((1, j, 4))
        ident[..., 0] = 1.0
        rot = np.concatenate((ident, rot), 0)
        trans = np.concatenate((offsets[None], trans), 0)
    c = axis_conversion(options.up_axis)
    if options.up_axis != "Y":  # conjugate rotations by the axis change (+90° about X)
        qc = torch.tensor([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0], dtype=torch.float64)
        r = torch.from_numpy(rot)
        rot = qmul(qmul(qc.expand_as(r), r), qinv(qc).expand_as(r)).numpy()
    rot = qfix(torch.from_numpy(rot / np.linalg.norm(rot, axis=-1, keepdims=True))).numpy()
    return Rig(
        joint_names=tuple(ch.joint_names),
        source_names=tuple(ch.joint_names),
        parents=tuple(ch.parents),
        offsets=offsets @ c.T * options.scale,
        translations=trans @ c.T * options.scale,
        rotations=rot,
        fps=res.fps,
        up_axis=options.up_axis,
        units=options.units,
        meters_per_unit=options.meters_per_unit,
        animated_translation=moving,
        ik_error_m=np.zeros(1),
        metadata=_meta(res),
        has_rest_frame=bool(options.rest_frame),
        end_sites=None if ch.end_sites is None else ch.end_sites @ c.T * options.scale,
        position_channels=ch.position_channels,
    )


def _to_trs(node: dict[str, Any]) -> None:
    """Replace a node's ``matrix`` by TRS (animated nodes must use TRS)."""
    if "matrix" not in node:
        return
    m = np.asarray(node.pop("matrix"), dtype=np.float64).reshape(4, 4).T
    scale = np.linalg.norm(m[:3, :3], axis=0)
    q = matrix_to_quat(torch.from_numpy(m[:3, :3] / scale[None])).numpy()
    node["translation"] = [float(v) for v in m[:3, 3]]
    node["rotation"] = [float(q[1]), float(q[2]), float(q[3]), float(q[0])]
    node["scale"] = [float(v) for v in scale]


def character_gltf(res: Retargeted, options: ExportOptions) -> tuple[dict[str, Any], bytes]:
    """Return the glTF character's own document and buffer with the retargeted animation (metres, Y up)."""
    ch = res.character
    src = ch.gltf
    if src is None:
        raise InputError("character_gltf needs a glTF character")
    doc = copy.deepcopy(src.doc)
    doc.pop("animations", None)
    binary = bytearray(src.binary)
    while len(binary) % 4:
        binary.append(0)
    nodes = doc["nodes"]
    for n in src.joint_nodes:
        _to_trs(nodes[n])
    t, j = res.positions.shape[:2]
    rest_q = torch.from_numpy(ch.rest_rotations.astype(np.float64))
    world_q = qmul(torch.from_numpy(res.world_delta), rest_q.expand(t, j, 4))  # (T, J, 4)
    base = src.base_world
    base_scale = np.cbrt(np.abs(np.linalg.det(base[:, :3, :3])))
    base_q = matrix_to_quat(torch.from_numpy(base[:, :3, :3] / base_scale[:, None, None]))
    local = torch.empty_like(world_q)
    for c, p in enumerate(ch.parents):
        parent_q = world_q[:, p] if p >= 0 else base_q[c].expand(t, 4)
        local[:, c] = qmul(qinv(parent_q), world_q[:, c])
    local = qfix(local).numpy()
    frames = np.arange(t, dtype=np.float64) / res.fps
    world, moving = _carriers(res, options.root_motion)
    rest = ch.rest_positions.astype(np.float64)
    moved_t = {}            # each moving joint's node translation: its place in its parent node's frame, which
    for m in moving:        # is the rest one shifted by the parent's own travel (the joints above do not turn)
        p = ch.parents[m]
        shift = world[p] - rest[p] if p in world else 0.0
        local_t = world[m] - base[m, :3, 3] - shift
        moved_t[m] = qrot(qinv(base_q[m]).expand(t, 4), torch.from_numpy(local_t)).numpy() / base_scale[m]
    if options.rest_frame:
        frames = np.concatenate((frames, [frames[-1] + 1.0 / res.fps]))  # rest first: shift the clip by a frame
        rest_local_q = local[:1].copy()
        for c, n in enumerate(src.joint_nodes):
            x, y, z, w = nodes[n].get("rotation", [0.0, 0.0, 0.0, 1.0])
            rest_local_q[0, c] = (w, x, y, z)
        local = np.concatenate((rest_local_q, local), 0)
        for m in moving:
            tr0 = np.asarray(nodes[src.joint_nodes[m]].get("translation", [0.0, 0.0, 0.0]), dtype=np.float64)
            moved_t[m] = np.concatenate((tr0[None], moved_t[m]), 0)
    views, accessors = doc.setdefault("bufferViews", []), doc.setdefault("accessors", [])

    def add(array: np.ndarray, kind: str, min_max: bool = False) -> int:
        data = np.ascontiguousarray(array, dtype=np.float32)
        views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": data.nbytes})
        binary.extend(data.tobytes())
        while len(binary) % 4:
            binary.append(0)
        acc = {"bufferView": len(views) - 1, "componentType": 5126, "count": int(data.shape[0]), "type": kind}
        if min_max:
            acc["min"] = [float(data.min())]
            acc["max"] = [float(data.max())]
        accessors.append(acc)
        return len(accessors) - 1

    times = add(frames[:, None], "SCALAR", min_max=True)
    samplers, channels = [], []
    for c, n in enumerate(src.joint_nodes):
        q = local[:, c][:, [1, 2, 3, 0]]
        samplers.append({"input": times, "output": add(q / np.linalg.norm(q, axis=1, keepdims=True), "VEC4"),
                         "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": n, "path": "rotation"}})
    for m in moving:
        samplers.append({"input": times, "output": add(moved_t[m], "VEC3"), "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": src.joint_nodes[m], "path": "translation"}})
    doc["animations"] = [{"name": animation_name(res.metadata, "retargeted"), "samplers": samplers,
                          "channels": channels}]
    doc.setdefault("buffers", [{}])
    doc["buffers"] = [{"byteLength": len(binary)}] + doc["buffers"][1:]
    info = provenance(retarget_rig(res, replace(options, up_axis="Y", units="m")))
    doc.setdefault("asset", {"version": "2.0"}).setdefault("extras", {}).update({"pgr2m": info})
    doc["asset"]["generator"] = "pgr2m retarget"
    return doc, bytes(binary)


def _glb(doc: dict[str, Any], binary: bytes) -> bytes:
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(binary), 0x004E4942) + binary)


def _usd_names(names: tuple[str, ...]) -> tuple[str, ...]:
    """Joint names as USD identifiers (letters, digits, '_'; not starting with a digit), kept unique."""
    import re

    out: list[str] = []
    for n in names:
        v = re.sub(r"[^A-Za-z0-9_]", "_", n)
        v = "_" + v if not v or v[0].isdigit() else v
        while v in out:
            v += "_"
        out.append(v)
    return tuple(out)


def write_retargeted(res: Retargeted, path: str | os.PathLike, options: ExportOptions) -> Path:
    """Write ``res`` to ``path`` (format by extension, see :data:`OUTPUT_SUFFIXES`), atomically."""
    from pgr2m.exporters.bvh_writer import bvh_text

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise InputError(f"{path}: unknown retarget output format {suffix or '(no extension)'!r}; expected one of "
                         f"{', '.join(OUTPUT_SUFFIXES)}")
    own_gltf = res.character.gltf is not None
    gl_opts = replace(options, up_axis="Y", units="m")
    if suffix == ".bvh":
        text = bvh_text(retarget_rig(res, options), options.bvh_order)
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
    elif suffix in (".glb", ".gltf"):
        if own_gltf:
            doc, binary = character_gltf(res, gl_opts)
        else:
            from pgr2m.exporters.gltf import gltf_document

            doc, binary = gltf_document(bone_frames(retarget_rig(res, gl_opts)), gl_opts)
            doc["buffers"] = [{"byteLength": len(binary)}]
        with atomic_path(path) as tmp:
            if suffix == ".glb":
                tmp.write_bytes(_glb(doc, binary))
            else:
                doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(binary).decode()
                tmp.write_text(json.dumps(doc), encoding="utf-8")
    elif suffix == ".fbx":
        from pgr2m.exporters.fbx import write_fbx

        glb = _glb(*character_gltf(res, gl_opts)) if own_gltf else None
        write_fbx(retarget_rig(res, gl_opts) if own_gltf else bone_frames(retarget_rig(res, gl_opts)), options, path,
                  glb=glb)
    else:
        from pgr2m.exporters.usd import save_stage, usd_stage

        own_mesh = res.character.mesh
        if own_gltf:
            log.info("USD output carries the character's skeleton with pgr2m's mannequin, not its own mesh")
        rig = bone_frames(retarget_rig(res, options))         # Blender draws its bones along their joints' +Y
        if own_mesh is not None:  # rest pose, metres, Y up → the output's units and axes
            c = axis_conversion(options.up_axis)
            own_mesh = own_mesh._replace(
                vertices=(own_mesh.vertices.astype(np.float64) @ c.T * options.scale).astype(np.float32),
                normals=(own_mesh.normals.astype(np.float64) @ c.T).astype(np.float32))
        usd_names = _usd_names(rig.joint_names)
        if usd_names != rig.joint_names:
            log.info("USD joint names are identifiers: ':' '.' and other signs become '_' (e.g. %s → %s)",
                     next(a for a, b in zip(rig.joint_names, usd_names, strict=True) if a != b),
                     next(b for a, b in zip(rig.joint_names, usd_names, strict=True) if a != b))
        stage = usd_stage(replace(rig, joint_names=usd_names), options, mesh=own_mesh)
        with atomic_path(path) as tmp:
            save_stage(stage, tmp, usdz=(suffix == ".usdz"))
    log.info("wrote %s", path)
    return path


def retarget_to_file(
    motion,
    character,
    out: str | os.PathLike,
    target: str | None = None,
    joint_map=None,
    foot_ik: bool = True,
    **options: Any,
) -> tuple[Path, Retargeted]:
    """Retarget ``motion`` onto ``character`` (a Character or a file) and write ``out``; returns (path, result).

    ``target``/``options`` are the export presets and options (fps resamples the motion before the transfer);
    ``joint_map`` a user map (dict or JSON file) overriding the automatic one.
    """
    from pgr2m.exporters.presets import resolve_options

    opts = resolve_options(target, **options)
    res = retarget_for_output(motion, character, opts, joint_map, foot_ik)
    return write_retargeted(res, out, opts), res


def own_units(character) -> tuple[str, str]:
    """Return the export units ("m" or "cm"; "m" for any other) and up axis of ``character``'s own file."""
    from pgr2m.exporters.presets import UNITS

    units = next((u for u, per_m in UNITS.items() if abs(per_m * character.meters_per_unit - 1.0) < 1e-6), "m")
    return units, character.up_axis


def on_own_joints(motion, character) -> bool:
    """Return whether ``motion`` is on ``character``'s own joints: the same names and parents (a take and its file).

    Such a motion is posed on the character exactly (:func:`pgr2m.character.transfer.retarget`), where the file
    has it, and written in the file's own units and up axis unless a target says otherwise."""
    return (tuple(motion.joint_names) == tuple(character.joint_names)
            and tuple(motion.parents) == tuple(character.parents))


def write_on_own_file(motion, character, out: str | os.PathLike) -> Path:
    """Write ``motion`` onto ``character`` (a Character or a file) in the file's own units and up axis.

    As :func:`retarget_to_file` with no target: a take written back onto the file it came from (``pgr2m cleanup
    take.bvh --out clean.bvh``, ``pgr2m edit take.bvh``) comes back in its own centimetres or metres and up axis;
    glTF is metres and Y up whatever the file was. A BVH back on a BVH keeps the file's channel layout: its
    rotation order (where every joint has the same) and position channels where the file has them."""
    from pgr2m.character.skeleton import Character, read_character

    ch = character if isinstance(character, Character) else read_character(character)
    units, up = own_units(ch)
    own = {} if Path(out).suffix.lower() in (".glb", ".gltf") else {"units": units, "up_axis": up}
    if Path(out).suffix.lower() == ".bvh" and ch.rotation_order:
        own["rotation_order"] = ch.rotation_order              # the file's own channels, in its own order
    return retarget_to_file(motion, ch, out, **own)[0]


def retarget_for_output(motion, character, opts, joint_map=None, foot_ik: bool = True,
                        start: str = "character") -> Retargeted:
    """Transfer the motion as :func:`retarget_to_file` does, once for any number of outputs.

    The outputs are written with ``opts`` (resolved export options: their fps resamples the motion before the
    transfer); ``start``: where the motion starts (:attr:`pgr2m.character.RetargetConfig.start`).
    """
    from pgr2m.character.mapping import map_joints
    from pgr2m.character.skeleton import Character, read_character
    from pgr2m.character.transfer import RetargetConfig, retarget
    from pgr2m.motion import Motion, frames_for_duration, resample_positions

    ch = character if isinstance(character, Character) else read_character(character)
    if opts.fps is not None and abs(float(opts.fps) - motion.fps) > 1e-9:
        frames = frames_for_duration(motion.num_frames, motion.fps, float(opts.fps))   # as export's --fps
        pos = resample_positions(motion.positions, motion.fps, float(opts.fps), frames)
        motion = Motion(motion.joint_names, motion.parents, pos, float(opts.fps), metadata=dict(motion.metadata))
    return retarget(motion, ch, map_joints(ch, joint_map), RetargetConfig(foot_ik=foot_ik, start=start))
