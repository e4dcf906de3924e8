"""Test characters made by the project: procedural humanoids written as BVH or as a skinned GLB.

``make_character(style, ...) -> ProceduralCharacter`` builds a T-pose (or A-pose) humanoid in metres, Y up,
facing +Z, with joint names in one of these styles:

* ``"mixamo"`` — ``mixamorig:Hips`` … with three finger joints per hand, ``HeadTop_End`` and ``*Toe_End``;
* ``"unreal"`` — ``root`` → ``pelvis`` → ``spine_01`` … with twist bones (``upperarm_twist_01_l`` …) and fingers;
* ``"blender"`` — ``Hips``, ``Thigh.L``, ``Shin.L`` … and **no spine chain** (the hips' child is the neck): for
  name matching and missing spine joints.

``scale`` scales the whole body (short, tall), ``arm_scale`` the arms about the shoulders (long arms), ``pose``
"T" or "A" (arms 45° down). ``write_character(ch, path)`` writes ``.bvh`` (centimetres for the mixamo style, as
Mixamo's BVH) or ``.glb``: a node per joint with **rotated rest frames** (each joint's local +Y along its bone,
as Blender and Maya rigs have), under an ``Armature`` node scaled 0.01 with centimetre translations for the
mixamo style, a skin with inverse bind matrices and pgr2m's mannequin mesh skinned to it.

Deterministic: same arguments → same files. Shapes: J joints.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pgr2m.exporters.mannequin import mannequin_mesh
from pgr2m.files import atomic_path
from pgr2m.geometry.rotations import matrix_to_quat

__all__ = ["ProceduralCharacter", "make_character", "write_character", "STYLES"]

STYLES = ("mixamo", "unreal", "blender")


@dataclass(frozen=True)
class ProceduralCharacter:
    """A humanoid made by the project: joint names of one rig style, parents and a rest pose."""

    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    rest_positions: np.ndarray  # (J, 3) metres, Y up
    style: str


def _names(style: str) -> dict[str, str]:
    """Template joint → name in ``style`` (absent: the style has no such joint)."""
    if style == "mixamo":
        base = {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
                "head": "Head", "headtop": "HeadTop_End"}
        for s, side in (("l", "Left"), ("r", "Right")):
            base |= {f"collar_{s}": f"{side}Shoulder", f"shoulder_{s}": f"{side}Arm", f"elbow_{s}": f"{side}ForeArm",
                     f"wrist_{s}": f"{side}Hand", f"hip_{s}": f"{side}UpLeg", f"knee_{s}": f"{side}Leg",
                     f"ankle_{s}": f"{side}Foot", f"toe_{s}": f"{side}ToeBase", f"toeend_{s}": f"{side}Toe_End"}
            base |= {f"finger{k}_{s}": f"{side}HandIndex{k}" for k in (1, 2, 3)}
        return {k: f"mixamorig:{v}" for k, v in base.items()}
    if style == "unreal":
        base = {"root": "root", "pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02", "spine3": "spine_03",
                "neck": "neck_01", "head": "head"}
        for s in ("l", "r"):
            base |= {f"collar_{s}": f"clavicle_{s}", f"shoulder_{s}": f"upperarm_{s}", f"elbow_{s}": f"lowerarm_{s}",
                     f"wrist_{s}": f"hand_{s}", f"hip_{s}": f"thigh_{s}", f"knee_{s}": f"calf_{s}",
                     f"ankle_{s}": f"foot_{s}", f"toe_{s}": f"ball_{s}", f"twistup_{s}": f"upperarm_twist_01_{s}",
                     f"twistlo_{s}": f"lowerarm_twist_01_{s}", f"twistth_{s}": f"thigh_twist_01_{s}"}
            base |= {f"finger{k}_{s}": f"index_0{k}_{s}" for k in (1, 2, 3)}
        return base
    if style == "blender":
        base = {"pelvis": "Hips", "neck": "Neck", "head": "Head"}
        for s, side in (("l", "L"), ("r", "R")):
            base |= {f"collar_{s}": f"Shoulder.{side}", f"shoulder_{s}": f"UpperArm.{side}",
                     f"elbow_{s}": f"LowerArm.{side}", f"wrist_{s}": f"Hand.{side}", f"hip_{s}": f"Thigh.{side}",
                     f"knee_{s}": f"Shin.{side}", f"ankle_{s}": f"Foot.{side}", f"toe_{s}": f"Toe.{side}"}
        return base
    raise ValueError(f"unknown character style {style!r}; expected one of {', '.join(STYLES)}")


def _template() -> tuple[list[tuple[str, str | None, tuple[float, float, float]]], dict[str, str]]:
    """(template joint, parent, T-pose position in metres) parents first; and each arm joint's side."""
    j: list[tuple[str, str | None, tuple[float, float, float]]] = [
        ("root", None, (0.0, 0.0, 0.0)),
        ("pelvis", "root", (0.0, 0.95, 0.0)),
        ("spine1", "pelvis", (0.0, 1.05, -0.01)),
        ("spine2", "spine1", (0.0, 1.17, -0.01)),
        ("spine3", "spine2", (0.0, 1.30, -0.01)),
        ("neck", "spine3", (0.0, 1.48, -0.01)),
        ("head", "neck", (0.0, 1.58, 0.02)),
        ("headtop", "head", (0.0, 1.76, 0.02)),
    ]
    for s, x in (("l", 1.0), ("r", -1.0)):
        j += [
            (f"collar_{s}", "spine3", (0.04 * x, 1.42, -0.01)),
            (f"shoulder_{s}", f"collar_{s}", (0.17 * x, 1.42, -0.02)),
            (f"twistup_{s}", f"shoulder_{s}", (0.31 * x, 1.42, -0.02)),
            (f"elbow_{s}", f"shoulder_{s}", (0.45 * x, 1.42, -0.03)),
            (f"twistlo_{s}", f"elbow_{s}", (0.575 * x, 1.42, -0.025)),
            (f"wrist_{s}", f"elbow_{s}", (0.70 * x, 1.42, -0.02)),
            (f"finger1_{s}", f"wrist_{s}", (0.78 * x, 1.42, 0.0)),
            (f"finger2_{s}", f"finger1_{s}", (0.82 * x, 1.42, 0.0)),
            (f"finger3_{s}", f"finger2_{s}", (0.85 * x, 1.42, 0.0)),
            (f"hip_{s}", "pelvis", (0.09 * x, 0.90, 0.0)),
            (f"twistth_{s}", f"hip_{s}", (0.09 * x, 0.70, 0.005)),
            (f"knee_{s}", f"hip_{s}", (0.09 * x, 0.50, 0.015)),
            (f"ankle_{s}", f"knee_{s}", (0.09 * x, 0.08, 0.0)),
            (f"toe_{s}", f"ankle_{s}", (0.09 * x, 0.02, 0.13)),
            (f"toeend_{s}", f"toe_{s}", (0.09 * x, 0.02, 0.20)),
        ]
    return j, {}


def make_character(
    style: str = "mixamo", scale: float = 1.0, arm_scale: float = 1.0, pose: str = "T", name: str | None = None
) -> ProceduralCharacter:
    """Make a procedural humanoid (see the module docstring)."""
    names = _names(style)
    template, _ = _template()
    pos = {k: np.asarray(p, dtype=np.float64) for k, _, p in template}
    parent_of = {k: p for k, p, _ in template}
    if pose not in ("T", "A"):
        raise ValueError(f"pose must be 'T' or 'A'; got {pose!r}")
    for s, x in (("l", 1.0), ("r", -1.0)):
        pivot = pos[f"shoulder_{s}"].copy()
        a = -x * math.radians(45.0) if pose == "A" else 0.0
        rz = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
        for k in ("twistup", "elbow", "twistlo", "wrist", "finger1", "finger2", "finger3"):
            pos[f"{k}_{s}"] = pivot + rz @ ((pos[f"{k}_{s}"] - pivot) * arm_scale)
    kept = [k for k, _, _ in template if k in names]
    index = {k: i for i, k in enumerate(kept)}
    parents = []
    for k in kept:
        p = parent_of[k]
        while p is not None and p not in names:
            p = parent_of[p]
        parents.append(index[p] if p is not None else -1)
    rest = np.stack([pos[k] for k in kept]) * scale
    return ProceduralCharacter(name or f"{style}-{pose.lower()}pose", tuple(names[k] for k in kept), tuple(parents),
                               rest, style)


def _bone_frames(ch: ProceduralCharacter) -> np.ndarray:
    """(J, 3, 3) rest world rotations: local +Y along the bone to the first child (leaves: the parent's)."""
    out = np.zeros((len(ch.parents), 3, 3))
    for j, p in enumerate(ch.parents):
        kids = [k for k, q in enumerate(ch.parents) if q == j]
        if kids:
            y = ch.rest_positions[kids[0]] - ch.rest_positions[j]
        elif p >= 0:
            y = ch.rest_positions[j] - ch.rest_positions[p]
        else:
            y = np.array([0.0, 1.0, 0.0])
        y = y / max(np.linalg.norm(y), 1e-9)
        ref = np.array([0.0, 0.0, 1.0]) if abs(y[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        x = np.cross(y, ref)
        x /= np.linalg.norm(x)
        out[j] = np.stack((x, y, np.cross(x, y)), axis=-1)
    return out


def _bvh(ch: ProceduralCharacter, units: float) -> str:
    kids: dict[int, list[int]] = {}
    for j, p in enumerate(ch.parents):
        kids.setdefault(p, []).append(j)
    lines = ["HIERARCHY"]
    channels = 0

    def emit(j: int, depth: int) -> None:
        nonlocal channels
        pad = "  " * depth
        off = ch.rest_positions[j] - (ch.rest_positions[ch.parents[j]] if ch.parents[j] >= 0 else 0.0)
        lines.append(f"{pad}{'ROOT' if ch.parents[j] < 0 else 'JOINT'} {ch.joint_names[j]}")
        lines.append(pad + "{")
        lines.append(pad + "  OFFSET " + " ".join(f"{v * units:.6f}" for v in off))
        if ch.parents[j] < 0:
            lines.append(pad + "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
            channels += 6
        else:
            lines.append(pad + "  CHANNELS 3 Zrotation Xrotation Yrotation")
            channels += 3
        for k in kids.get(j, []):
            emit(k, depth + 1)
        if not kids.get(j):
            lines.extend([pad + "  End Site", pad + "  {", pad + "    OFFSET 0.000000 0.050000 0.000000", pad + "  }"])
        lines.append(pad + "}")

    emit(0, 0)
    root = ch.rest_positions[0] * units
    frame = " ".join([f"{v:.6f}" for v in root] + ["0.000000"] * (channels - 3))
    lines += ["MOTION", "Frames: 1", "Frame Time: 0.0333333", frame, ""]
    return "\n".join(lines)


def _glb(ch: ProceduralCharacter) -> bytes:
    from pgr2m.character.writers import _glb as pack

    frames = _bone_frames(ch)
    cm = ch.style == "mixamo"  # an Armature node scaled 0.01 over centimetre translations, as Mixamo exports
    u = 100.0 if cm else 1.0
    nodes = []
    for j, p in enumerate(ch.parents):
        rp = frames[p] if p >= 0 else np.eye(3)
        t = rp.T @ (ch.rest_positions[j] - (ch.rest_positions[p] if p >= 0 else 0.0)) * u
        q = matrix_to_quat(torch.from_numpy(rp.T @ frames[j])).numpy()
        nodes.append({"name": ch.joint_names[j], "translation": [float(v) for v in t],
                      "rotation": [float(q[1]), float(q[2]), float(q[3]), float(q[0])]})
    for j, p in enumerate(ch.parents):
        if p >= 0:
            nodes[p].setdefault("children", []).append(j)
    roots = [j for j, p in enumerate(ch.parents) if p < 0]
    mesh = mannequin_mesh(ch.rest_positions, ch.parents, segments=8, joint_names=ch.joint_names)
    world = np.tile(np.eye(4), (len(ch.parents), 1, 1))
    world[:, :3, :3] = frames / u  # the joints' true world matrices (mixamo: the Armature's 0.01 scale)
    world[:, :3, 3] = ch.rest_positions
    ibm = np.linalg.inv(world).astype(np.float32)
    blobs = [mesh.vertices.astype(np.float32), mesh.normals.astype(np.float32), mesh.joint_indices.astype(np.uint16),
             mesh.joint_weights.astype(np.float32), mesh.faces.reshape(-1).astype(np.uint32),
             np.ascontiguousarray(ibm.transpose(0, 2, 1)).reshape(-1, 16)]
    binary = bytearray()
    views, accessors = [], []
    specs = [(5126, "VEC3", 34962), (5126, "VEC3", 34962), (5123, "VEC4", 34962), (5126, "VEC4", 34962),
             (5125, "SCALAR", 34963), (5126, "MAT4", None)]
    for blob, (ctype, kind, target) in zip(blobs, specs, strict=True):
        view = {"buffer": 0, "byteOffset": len(binary), "byteLength": blob.nbytes}
        if target:
            view["target"] = target
        views.append(view)
        binary.extend(blob.tobytes())
        while len(binary) % 4:
            binary.append(0)
        acc = {"bufferView": len(views) - 1, "componentType": ctype, "count": int(blob.shape[0]), "type": kind}
        if len(accessors) == 0:
            acc["min"] = [float(v) for v in blob.min(0)]
            acc["max"] = [float(v) for v in blob.max(0)]
        accessors.append(acc)
    scene_nodes = list(roots)
    if cm:
        nodes.append({"name": "Armature", "scale": [0.01, 0.01, 0.01], "children": roots})
        scene_nodes = [len(nodes) - 1]
    nodes.append({"name": "Body", "mesh": 0, "skin": 0})
    scene_nodes.append(len(nodes) - 1)
    doc = {
        "asset": {"version": "2.0", "generator": "pgr2m procedural character"},
        "scene": 0,
        "scenes": [{"name": ch.name, "nodes": scene_nodes}],
        "nodes": nodes,
        "meshes": [{"name": "Body", "primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "JOINTS_0": 2,
                                                                   "WEIGHTS_0": 3}, "indices": 4, "mode": 4}]}],
        "skins": [{"name": "Skeleton", "joints": list(range(len(ch.parents))), "inverseBindMatrices": 5,
                   "skeleton": (len(nodes) - 2) if cm else roots[0]}],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": views,
        "accessors": accessors,
    }
    return pack(doc, bytes(binary))


def write_character(ch: ProceduralCharacter, path: str | os.PathLike) -> Path:
    """Write ``ch`` as ``.bvh`` or ``.glb`` (see the module docstring), atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    with atomic_path(path) as tmp:
        if suffix == ".bvh":
            tmp.write_text(_bvh(ch, 100.0 if ch.style == "mixamo" else 1.0), encoding="utf-8")
        elif suffix == ".glb":
            tmp.write_bytes(_glb(ch))
        else:
            raise ValueError(f"procedural characters are written as .bvh or .glb; got {suffix!r}")
    return path
