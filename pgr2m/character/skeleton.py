"""A character: its skeleton, its rest (bind) pose and, for glTF, its own skinned mesh, read from a file.

A BVH whose zero-rotation pose is not a standing figure (some datasets, e.g. Bandai Namco's, write each OFFSET in
its bone's own frame) keeps its first frame as ``first_pose`` and frames of the file as ``poses``; retargeting
then binds it in the one that stands on both feet (:func:`pgr2m.character.transfer.retarget`).

``read_character(path)`` reads ``.fbx`` (converted to GLB by Blender, :func:`pgr2m.exporters.fbx.fbx_to_glb`),
``.bvh`` (the rest pose is the OFFSETs with zero rotations; units guessed from the figure's height in the first
frame unless given; a Z-up file is detected from that figure's extent) and ``.glb``/``.gltf`` (the skin's joints;
the rest pose is the nodes' rest TRS, ancestors that are not joints included; the document is kept so the
writer can animate the character's own mesh) and ``.usd``/``.usda``/``.usdc``/``.usdz`` (a UsdSkel Skeleton's joints,
its restTransforms or else bindTransforms, the stage's metersPerUnit/upAxis, and its skinned meshes:
:mod:`.usd_character`).

Everything is converted to pgr2m's frame (metres, Y up) here, at the format boundary. Joints are ordered parents
first. Shapes: J joints; quaternions (w, x, y, z).
"""

from __future__ import annotations

import json
import logging
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pgr2m.character.gltf_textures import MAX_GLTF_BYTES, check_textures, embed_images, file_beside
from pgr2m.errors import InputError
from pgr2m.exporters.mannequin import Mesh
from pgr2m.geometry.kinematics_np import children as child_lists
from pgr2m.geometry.kinematics_np import forward_kinematics_np, rest_positions
from pgr2m.geometry.rotations import matrix_to_quat, quat_to_matrix

log = logging.getLogger(__name__)

__all__ = ["Character", "GltfSource", "read_character", "CHARACTER_SUFFIXES", "parse_glb"]

CHARACTER_SUFFIXES = (".bvh", ".glb", ".gltf", ".fbx", ".usd", ".usda", ".usdc", ".usdz")
MAX_POSES = 400  # frames of a BVH kept (evenly) to find a standing rest pose in


@dataclass(frozen=True)
class GltfSource:
    """The character's glTF document, kept to write its own mesh animated."""

    doc: dict[str, Any]
    binary: bytes
    joint_nodes: tuple[int, ...]  # node index of each character joint (character order)
    base_world: np.ndarray  # (J, 4, 4) world matrix of each joint's parent node at rest (identity for none)
    node_parent: tuple[int, ...]  # parent node of every node (-1 for scene roots)


@dataclass(frozen=True)
class Character:
    """A skeleton in its rest pose, in metres, Y up, parents first."""

    name: str
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    rest_positions: np.ndarray  # (J, 3) world, metres
    rest_rotations: np.ndarray  # (J, 4) world, unit (identity for BVH)
    kind: str  # "bvh", "gltf" or "usd"
    meters_per_unit: float = 1.0  # of the source file (BVH, USD)
    up_axis: str = "Y"  # of the source file
    gltf: GltfSource | None = None
    has_mesh: bool = False
    metadata: dict[str, Any] = field(default_factory=dict)
    first_pose: np.ndarray | None = None  # (J, 3) BVH: the file's first frame (a fallback rest pose), metres
    poses: np.ndarray | None = None  # (N, J, 3) BVH: frames of the file (every k-th, at most MAX_POSES), metres,
    #                                  Y up: the one that stands flattest is a rest pose where the zero pose is not
    poses_fps: float = 0.0  # their rate (the file's fps / k)
    turns: np.ndarray | None = None  # (T, J, 4) a Y-up BVH: its rotation channels per frame (each joint's turn from
    #                                  its zero pose relative to its parent)
    mesh: Mesh | None = None  # USD: its skinned meshes merged, in the rest pose, metres, Y up, character joint order
    end_sites: np.ndarray | None = None  # (J, 3) BVH: each joint's End Site OFFSET, metres, Y up (NaN: none)
    position_channels: tuple[int, ...] = ()  # BVH: the joints the file gives position channels (its layout)
    rotation_order: str | None = None  # BVH: the rotation channels' order when every joint has the same
    placement: np.ndarray | None = None  # (4, 4) USD: the Skeleton prim's own world transform in metres, Y up
    #                                      (where the file places its character; glTF: gltf.base_world)

    @property
    def num_joints(self) -> int:
        """Number of the character's joints."""
        return len(self.parents)

    def children(self, j: int) -> list[int]:
        """Return the child joints of joint ``j``."""
        return child_lists(self.parents)[j]

    def ancestors(self, j: int) -> list[int]:
        """Return joint ``j``'s ancestors, the skeleton root first."""
        out: list[int] = []
        k = self.parents[j]
        while k >= 0:
            out.insert(0, k)
            k = self.parents[k]
        return out

    def height(self) -> float:
        """Return the rest pose's height (extent along Y), metres."""
        return float(np.ptp(self.rest_positions[:, 1]))


def _to_y_up(p: np.ndarray, up_axis: str) -> np.ndarray:
    from pgr2m.data.bvh import z_up_to_y_up

    return p if up_axis == "Y" else z_up_to_y_up(p)


def _read_bvh(path: Path, meters_per_unit: float | None) -> Character:
    from pgr2m.data.bvh import figure_joints, guess_scale_to_metres, guess_up_axis, read_bvh

    clip = read_bvh(path)
    rest = rest_positions(np.array([j.offset for j in clip.joints], dtype=np.float64), clip.parents)
    # up axis and units from the figure as the file poses it in its first frame (its OFFSETs alone without one):
    # the joints from the first that branches down, as a ground joint above the hips, and the hips' OFFSET,
    # place the figure (a Bandai Namco take starts 4 m out along Z) rather than measure it
    local = clip.local_transforms() if clip.num_frames else None                 # (T, J, 4), (T, J, 3)
    pose = forward_kinematics_np(local[0][:1], local[1][:1], clip.parents)[0][0] if local else rest    # (J, 3)
    up = guess_up_axis(pose, clip.parents)
    rest = _to_y_up(rest, up)
    scale = meters_per_unit or guess_scale_to_metres(_to_y_up(pose[figure_joints(clip.parents)], up)[None])
    rot = np.zeros((len(clip.joints), 4))
    rot[:, 0] = 1.0
    first = _to_y_up(pose, up) * scale if local else None
    poses, k = None, 1
    if local:                                           # every k-th frame, for a standing rest pose (transfer)
        k = max(1, -(-clip.num_frames // MAX_POSES))
        sampled = forward_kinematics_np(local[0][::k], local[1][::k], clip.parents)[0]          # (N, J, 3)
        poses = _to_y_up(sampled, up) * scale
    poses_fps = clip.fps / k if local else 0.0
    turns = local[0] if local and up == "Y" else None
    ends = np.array([j.end_site if j.end_site is not None else (np.nan,) * 3 for j in clip.joints], np.float64)
    positioned = tuple(k for k, j in enumerate(clip.joints) if any(c.endswith("position") for c in j.channels))
    orders = {j.rotation_order for j in clip.joints if j.rotation_order}
    order = orders.pop() if len(orders) == 1 and len(next(iter(orders))) == 3 else None
    return Character(path.stem, clip.joint_names, clip.parents, rest * scale, rot, "bvh", float(scale), up,
                     first_pose=first, poses=poses, poses_fps=poses_fps, turns=turns,
                     end_sites=_to_y_up(ends, up) * scale, position_channels=positioned, rotation_order=order)


def parse_glb(data: bytes, source: str) -> tuple[dict[str, Any], bytes]:
    """Split a GLB into its JSON document and BIN chunk; InputError for anything else."""
    if len(data) < 20 or data[:4] != b"glTF":
        raise InputError(f"{source}: not a binary glTF (GLB) file")
    _, _, total = struct.unpack_from("<III", data, 0)
    if total > len(data):
        raise InputError(f"{source}: the GLB says it is {total} bytes but the file has {len(data)} (truncated)")
    off, doc, binary = 12, None, b""
    while off + 8 <= total:
        length, kind = struct.unpack_from("<II", data, off)
        if off + 8 + length > total:
            raise InputError(f"{source}: a GLB chunk of {length} bytes runs past the file's end (truncated)")
        chunk = data[off + 8 : off + 8 + length]
        if kind == 0x4E4F534A:
            try:
                doc = json.loads(chunk.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
                raise InputError(f"{source}: the GLB's JSON chunk is not valid JSON ({str(exc)[:80]})") from None
        elif kind == 0x004E4942:
            binary = bytes(chunk)
        off += 8 + length
    if doc is None:
        raise InputError(f"{source}: GLB has no JSON chunk")
    return doc, binary


def _node_matrix(node: dict[str, Any]) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    m = np.eye(4)
    x, y, z, w = node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    r = quat_to_matrix(torch.tensor([w, x, y, z], dtype=torch.float64)).numpy()
    m[:3, :3] = r * np.asarray(node.get("scale", (1.0, 1.0, 1.0)))[None]
    m[:3, 3] = node.get("translation", (0.0, 0.0, 0.0))
    return m


def _buffer_file(path: Path, uri: str) -> bytes:
    """Return a .gltf's external buffer (:func:`~pgr2m.character.gltf_textures.file_beside`)."""
    return file_beside(path, uri, "buffer").read_bytes()


def _finite(values: Any, n: int) -> bool:
    return (isinstance(values, list) and len(values) == n
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in values))


def _check_gltf(doc: Any, binary: bytes, path: Path) -> None:
    """Refuse (InputError) a glTF document this reader would misread: its nodes, skin and data ranges.

    Node transforms finite and of their sizes, children and skin joints within the nodes, one parent each, no
    cycle; every buffer view and accessor inside the data it names (a short or truncated file was read as is and
    written on into a corrupt output; an audit)."""
    if not isinstance(doc, dict):
        raise InputError(f"{path}: a glTF document is a JSON object; got {type(doc).__name__}")
    nodes = doc.get("nodes") or []
    if not isinstance(nodes, list) or not all(isinstance(n, dict) for n in nodes):
        raise InputError(f"{path}: glTF 'nodes' must be a list of objects")
    parent: dict[int, int] = {}
    for i, n in enumerate(nodes):
        for key, size in (("translation", 3), ("rotation", 4), ("scale", 3), ("matrix", 16)):
            if key in n and not _finite(n[key], size):
                raise InputError(f"{path}: node {i} ({n.get('name', '')!r}): its {key} must be {size} finite numbers")
        kids = n.get("children", [])
        if not isinstance(kids, list) or not all(isinstance(c, int) and 0 <= c < len(nodes) for c in kids):
            raise InputError(f"{path}: node {i}: its children must be node indices 0 … {len(nodes) - 1}")
        for c in kids:
            if c in parent or c == i:
                raise InputError(f"{path}: node {c} has more than one parent (or is its own); a glTF node tree has one")
            parent[c] = i
    for i in range(len(nodes)):                                     # no cycle: every chain ends at a scene root
        seen, k = set(), i
        while k in parent:
            if k in seen:
                raise InputError(f"{path}: the glTF node tree has a cycle through node {k}")
            seen.add(k)
            k = parent[k]
    skins = doc.get("skins") or []
    if not isinstance(skins, list) or not all(isinstance(sk, dict) for sk in skins):
        raise InputError(f"{path}: glTF 'skins' must be a list of objects")
    if skins:
        joints = skins[0].get("joints")
        if not isinstance(joints, list) or not joints or not all(
                isinstance(j, int) and 0 <= j < len(nodes) for j in joints):
            raise InputError(f"{path}: skin 0's joints must be a non-empty list of node indices 0 … {len(nodes) - 1}")
    sizes = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
    widths = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
    views = doc.get("bufferViews") or []
    for i, v in enumerate(views):
        try:
            end = int(v.get("byteOffset", 0)) + int(v["byteLength"])
            ok = int(v.get("buffer", 0)) == 0 and int(v.get("byteOffset", 0)) >= 0 and end <= len(binary)
        except (AttributeError, KeyError, TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(f"{path}: bufferView {i} lies outside the file's {len(binary)} bytes of data (a "
                             "truncated or damaged file)")
    for i, a in enumerate(doc.get("accessors") or []):
        try:
            if "bufferView" not in a:
                continue
            v = views[int(a["bufferView"])]
            n = int(a["count"]) * sizes[a["type"]] * widths[int(a["componentType"])]
            stride = int(v.get("byteStride", 0))
            if stride:
                n = (int(a["count"]) - 1) * stride + sizes[a["type"]] * widths[int(a["componentType"])]
            ok = int(a.get("byteOffset", 0)) + n <= int(v["byteLength"]) and int(a["count"]) >= 0
        except (AttributeError, IndexError, KeyError, TypeError, ValueError):
            ok = False
        if not ok:
            raise InputError(f"{path}: accessor {i} reads past its bufferView (a truncated or damaged file)")


def _read_gltf(path: Path, raw: bytes | None = None) -> Character:
    if raw is None and path.stat().st_size > MAX_GLTF_BYTES:
        raise InputError(f"{path}: over {MAX_GLTF_BYTES // 2**20} MB; a glTF character is expected smaller")
    raw = path.read_bytes() if raw is None else raw
    if raw[:4] == b"glTF":
        doc, binary = parse_glb(raw, str(path))
        if not isinstance(doc, dict):
            raise InputError(f"{path}: a glTF document is a JSON object; got {type(doc).__name__}")
    else:
        try:
            doc = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{path}: not a glTF JSON file ({exc})") from exc
        binary = b""
        if not isinstance(doc, dict):
            raise InputError(f"{path}: a glTF document is a JSON object; got {type(doc).__name__}")
        uri = (doc.get("buffers") or [{}])[0].get("uri", "")
        if not isinstance(uri, str):
            raise InputError(f"{path}: buffer 0's uri must be a string; got {uri!r:.40}")
        if uri.startswith("data:"):
            import base64
            import binascii

            try:
                binary = base64.b64decode(uri.split(",", 1)[1], validate=True)
            except (IndexError, binascii.Error, ValueError):
                raise InputError(f"{path}: buffer 0's data: uri is not base64 data") from None
        elif uri:
            binary = _buffer_file(path, uri)
    _check_gltf(doc, binary, path)
    check_textures(doc, path)
    binary = embed_images(doc, binary, path)
    nodes = doc.get("nodes") or []
    skins = doc.get("skins") or []
    if not skins:
        raise InputError(f"{path}: the glTF has no skin, so no skeleton to retarget onto (expected a rigged character)")
    node_parent = [-1] * len(nodes)
    for i, n in enumerate(nodes):
        for c in n.get("children", []):
            node_parent[c] = i
    world = [None] * len(nodes)

    def world_of(i: int) -> np.ndarray:
        if world[i] is None:
            local = _node_matrix(nodes[i])
            world[i] = local if node_parent[i] < 0 else world_of(node_parent[i]) @ local
        return world[i]

    joint_nodes = list(skins[0]["joints"])
    js = set(joint_nodes)

    def depth(i: int) -> int:
        return 0 if node_parent[i] < 0 else 1 + depth(node_parent[i])

    order = sorted(joint_nodes, key=lambda i: (depth(i), joint_nodes.index(i)))  # parents first
    index = {n: k for k, n in enumerate(order)}
    parents, names, pos, rot, base = [], [], [], [], []
    for n in order:
        p = node_parent[n]
        while p >= 0 and p not in js:
            p = node_parent[p]
        parents.append(index[p] if p >= 0 else -1)
        names.append(str(nodes[n].get("name", f"joint{n}")))
        w = world_of(n)
        pos.append(w[:3, 3])
        r = w[:3, :3] / np.cbrt(max(abs(np.linalg.det(w[:3, :3])), 1e-12))
        rot.append(matrix_to_quat(torch.from_numpy(r)).numpy())
        base.append(world_of(node_parent[n]) if node_parent[n] >= 0 else np.eye(4))
    if len(set(names)) != len(names):
        raise InputError(f"{path}: joint names must be unique to map them; got duplicates in {names}")
    has_mesh = any("skin" in n and "mesh" in n for n in nodes)
    src = GltfSource(doc, binary, tuple(order), np.stack(base), tuple(node_parent))
    return Character(path.stem, tuple(names), tuple(parents), np.asarray(pos), np.asarray(rot), "gltf",
                     1.0, "Y", src, has_mesh)


def read_character(path: str | os.PathLike, meters_per_unit: float | None = None) -> Character:
    """Read the character in ``path`` (.bvh, .glb, .gltf, .fbx, .usd*); ``meters_per_unit`` overrides BVH units."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such character file (expected {', '.join(CHARACTER_SUFFIXES)})")
    if not path.is_file():            # a device, a pipe (read without end, or hanging) or a folder
        raise InputError(f"{path}: not a regular file; expected a character file ({', '.join(CHARACTER_SUFFIXES)})")
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        ch = _read_bvh(path, meters_per_unit)
    elif suffix in (".glb", ".gltf"):
        ch = _read_gltf(path)
    elif suffix == ".fbx":  # through Blender: its FBX importer, then its glTF exporter
        from pgr2m.exporters.fbx import fbx_to_glb

        ch = _read_gltf(path, fbx_to_glb(path))
    elif suffix in (".usd", ".usda", ".usdc", ".usdz"):
        from pgr2m.character.usd_character import read_usd_character

        ch = read_usd_character(path)
    else:
        raise InputError(f"{path}: unsupported character format {suffix!r}; expected {', '.join(CHARACTER_SUFFIXES)}")
    if ch.num_joints < 2:
        raise InputError(f"{path}: a character needs a skeleton of several joints; found {ch.num_joints}")
    return ch
