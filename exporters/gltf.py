"""glTF 2.0 export (binary ``.glb`` or ``.gltf`` with an embedded buffer).

Layout: one node per joint (rest translation; the tree of the rig), a mesh node with the skinned mannequin and
a skin (joints in rig order, inverse bind matrices = inverses of the rest-pose world matrices, ``skeleton`` =
the root joint), one animation with a LINEAR sampler per channel: the translation of each joint whose
translation moves (the root, and a ground root's pelvis) and the rotation of every joint, as unit (x, y, z, w)
quaternions, at times in seconds. Provenance (text, seed, backend, model hash …) is in ``asset.extras`` and
the scene's ``extras``.

glTF is always Y up in metres; :func:`pgr2m.exporters.to_glb` forces those options. (The round-trip reader
the tests use lives in ``tests/exporters/gltf_reader.py``.)
"""

from __future__ import annotations

import base64
import json
import struct
from typing import Any

import numpy as np

from pgr2m.exporters.presets import ExportOptions
from pgr2m.exporters.rig import Rig, animation_name, mannequin_for, provenance
from pgr2m.geometry.kinematics_np import children as child_lists
from pgr2m.geometry.rotations_np import quat_to_matrix

__all__ = ["glb_bytes", "gltf_text", "gltf_document"]

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_GLB_MAGIC, _JSON_CHUNK, _BIN_CHUNK = 0x46546C67, 0x4E4F534A, 0x004E4942


class _Buffer:
    """Accumulates binary data as 4-byte-aligned buffer views with their accessors."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def add(
        self, array: np.ndarray, component: int, kind: str, target: int | None = None, min_max: bool = False
    ) -> int:
        """Append ``array`` (count, n) as a view + accessor; returns the accessor index."""
        while len(self.data) % 4:
            self.data.append(0)
        raw = np.ascontiguousarray(array).tobytes()
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.data.extend(raw)
        acc: dict[str, Any] = {
            "bufferView": len(self.views) - 1,
            "componentType": component,
            "count": int(array.shape[0]),
            "type": kind,
        }
        if min_max:
            flat = array.reshape(array.shape[0], -1)
            acc["min"] = [float(v) for v in flat.min(axis=0)]
            acc["max"] = [float(v) for v in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def gltf_document(rig: Rig, options: ExportOptions) -> tuple[dict[str, Any], bytes]:
    """Build the glTF JSON document (without ``buffers[0].uri``) and its binary buffer."""
    buf = _Buffer()
    j = rig.num_joints
    children = child_lists(rig.parents)
    nodes: list[dict[str, Any]] = []
    rest_local = rig.rest_local_rotations()
    for k in range(j):
        node: dict[str, Any] = {"name": rig.joint_names[k]}
        t = [float(v) for v in rig.offsets[k]]
        if any(t):
            node["translation"] = t
        if rig.rest_rotations is not None and abs(float(rest_local[k, 0])) < 1.0 - 1e-12:
            w, x, y, z = (float(v) for v in rest_local[k])
            node["rotation"] = [x, y, z, w]
        if children[k]:
            node["children"] = children[k]
        nodes.append(node)
    roots = [k for k, p in enumerate(rig.parents) if p < 0]
    info = provenance(rig)
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "pgr2m exporters", "extras": info},
        "scene": 0,
        "scenes": [{"name": "Character", "nodes": list(roots), "extras": info}],
        "nodes": nodes,
    }
    if options.mannequin:
        mesh = mannequin_for(rig, options.segments)
        n_vert = mesh.vertices.shape[0]
        attrs = {
            "POSITION": buf.add(
                mesh.vertices.astype(np.float32), _FLOAT, "VEC3", _ARRAY_BUFFER, min_max=True
            ),
            "NORMAL": buf.add(mesh.normals.astype(np.float32), _FLOAT, "VEC3", _ARRAY_BUFFER),
            "JOINTS_0": buf.add(mesh.joint_indices.astype(np.uint16), _USHORT, "VEC4", _ARRAY_BUFFER),
            "WEIGHTS_0": buf.add(mesh.joint_weights.astype(np.float32), _FLOAT, "VEC4", _ARRAY_BUFFER),
        }
        idx = mesh.faces.reshape(-1)
        indices = (
            buf.add(idx.astype(np.uint16), _USHORT, "SCALAR", _ELEMENT_ARRAY_BUFFER)
            if n_vert < 65535
            else buf.add(idx.astype(np.uint32), _UINT, "SCALAR", _ELEMENT_ARRAY_BUFFER)
        )
        rest = rig.rest_world_positions()
        ibm = np.tile(np.eye(4), (j, 1, 1))
        if rig.rest_rotations is None:
            ibm[:, :3, 3] = -rest  # rest world rotations are identity: the inverse bind is a translation
        else:                      # the inverse of [O | rest]: [Oᵀ | −Oᵀ rest]
            turn_t = quat_to_matrix(rig.rest_rotations.astype(np.float64)).transpose(0, 2, 1)
            ibm[:, :3, :3] = turn_t
            ibm[:, :3, 3] = -np.einsum("jab,jb->ja", turn_t, rest)
        ibm = ibm.astype(np.float32)
        ibm_acc = buf.add(ibm.transpose(0, 2, 1).reshape(j, 16), _FLOAT, "MAT4")  # column-major
        doc["materials"] = [
            {
                "name": "mannequin",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.72, 0.72, 0.75, 1.0],
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.8,
                },
            }
        ]
        doc["meshes"] = [
            {
                "name": "Mannequin",
                "primitives": [{"attributes": attrs, "indices": indices, "material": 0, "mode": 4}],
            }
        ]
        doc["skins"] = [
            {
                "name": "Skeleton",
                "joints": list(range(j)),
                "inverseBindMatrices": ibm_acc,
                "skeleton": roots[0],
            }
        ]
        nodes.append({"name": "Mannequin", "mesh": 0, "skin": 0})
        doc["scenes"][0]["nodes"].append(len(nodes) - 1)
    times = buf.add(rig.times.astype(np.float32)[:, None], _FLOAT, "SCALAR", min_max=True)
    samplers: list[dict[str, Any]] = []
    channels: list[dict[str, Any]] = []
    for k in rig.animated_translation:
        out = buf.add(rig.translations[:, k].astype(np.float32), _FLOAT, "VEC3")
        samplers.append({"input": times, "output": out, "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": k, "path": "translation"}})
    for k in range(j):
        q = rig.rotations[:, k][:, [1, 2, 3, 0]].astype(np.float32)  # wxyz → glTF xyzw
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        out = buf.add(q, _FLOAT, "VEC4")
        samplers.append({"input": times, "output": out, "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": k, "path": "rotation"}})
    doc["animations"] = [
        {"name": animation_name(rig.metadata, "motion"), "samplers": samplers, "channels": channels}
    ]
    while len(buf.data) % 4:
        buf.data.append(0)
    doc["buffers"] = [{"byteLength": len(buf.data)}]
    doc["bufferViews"] = buf.views
    doc["accessors"] = buf.accessors
    return doc, bytes(buf.data)


def glb_bytes(rig: Rig, options: ExportOptions) -> bytes:
    """Pack a binary glTF: 12-byte header, a JSON chunk (space-padded) and a BIN chunk (zero-padded)."""
    doc, binary = gltf_document(rig, options)
    js = json.dumps(doc, separators=(",", ":"), sort_keys=False).encode("utf-8")
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return b"".join((
        struct.pack("<III", _GLB_MAGIC, 2, total),
        struct.pack("<II", len(js), _JSON_CHUNK), js,
        struct.pack("<II", len(binary), _BIN_CHUNK), binary,
    ))  # fmt: skip


def gltf_text(rig: Rig, options: ExportOptions) -> str:
    """Write a self-contained ``.gltf``: JSON whose buffer is a base64 data URI."""
    doc, binary = gltf_document(rig, options)
    doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(binary).decode(
        "ascii"
    )
    return json.dumps(doc, indent=1) + "\n"
