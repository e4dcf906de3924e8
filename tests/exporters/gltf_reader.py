"""A small glTF 2.0 reader for the export round trips: the skin joints' world positions at each key time.

Parses what :mod:`pgr2m.exporters.gltf` writes (any GLB/.gltf with one skin and node TRS animation, in fact)
with its own NumPy maths in glTF's (x, y, z, w) quaternion order, independent of the rig code it checks.
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

__all__ = ["read_gltf_positions", "GltfPositions"]

_FLOAT, _USHORT, _UINT = 5126, 5123, 5125  # glTF componentType codes


class GltfPositions(NamedTuple):
    """World positions of a skin's joints sampled at the animation's key times."""

    joint_names: tuple[str, ...]
    times: np.ndarray  # (T,) seconds
    positions: np.ndarray  # (T, J, 3) metres, Y up (glTF space)
    document: dict[str, Any]


_NP = {_FLOAT: np.float32, _USHORT: np.uint16, _UINT: np.uint32, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _load(path: str | Path) -> tuple[dict[str, Any], bytes]:
    raw = Path(path).read_bytes()
    if raw[:4] == b"glTF":
        magic, version, length = struct.unpack_from("<III", raw, 0)
        if version != 2 or length != len(raw):
            raise ValueError(f"{path}: bad GLB header (version {version}, length {length} of {len(raw)})")
        jlen, jtype = struct.unpack_from("<II", raw, 12)
        doc = json.loads(raw[20 : 20 + jlen])
        binary = b""
        off = 20 + jlen
        if off < len(raw):
            blen, btype = struct.unpack_from("<II", raw, off)
            binary = raw[off + 8 : off + 8 + blen]
        return doc, binary
    doc = json.loads(raw)
    uri = doc["buffers"][0].get("uri", "")
    if uri.startswith("data:"):
        return doc, base64.b64decode(uri.split(",", 1)[1])
    return doc, (Path(path).parent / uri).read_bytes()


def _accessor(doc: dict[str, Any], binary: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = np.dtype(_NP[acc["componentType"]])
    width = _WIDTH[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    stride = view.get("byteStride", dtype.itemsize * width)
    out = np.empty((acc["count"], width), dtype=dtype)
    for i in range(acc["count"]):  # strided views are rare here; keep the reader obviously right
        out[i] = np.frombuffer(binary, dtype=dtype, count=width, offset=start + i * stride)
    return out


def _qrot_xyzw(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate v (..., 3) by unit quaternions q (..., 4) stored (x, y, z, w)."""
    u, w = q[..., :3], q[..., 3:]
    uv = np.cross(u, v)
    return v + 2.0 * (w * uv + np.cross(u, uv))


def _qmul_xyzw(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    return np.concatenate(
        (aw * bv + bw * av + np.cross(av, bv), aw * bw - (av * bv).sum(-1, keepdims=True)), -1
    )


def _sample(times: np.ndarray, values: np.ndarray, at: np.ndarray, rotation: bool) -> np.ndarray:
    """LINEAR sampling of (K,) key times and (K, n) values at times ``at`` (T,) (nlerp ≈ slerp here)."""
    i1 = np.clip(np.searchsorted(times, at, side="right"), 1, len(times) - 1)
    i0 = i1 - 1
    span = np.maximum(times[i1] - times[i0], 1e-12)
    f = np.clip((at - times[i0]) / span, 0.0, 1.0)[:, None]
    a, b = values[i0].astype(np.float64), values[i1].astype(np.float64)
    if rotation:
        b = np.where((a * b).sum(-1, keepdims=True) < 0, -b, b)
        out = a * (1 - f) + b * f
        return out / np.linalg.norm(out, axis=-1, keepdims=True)
    return a * (1 - f) + b * f


def read_gltf_positions(path: str | Path) -> GltfPositions:
    """World positions of the first skin's joints at every key time of the first animation."""
    doc, binary = _load(path)
    nodes = doc["nodes"]
    joints = doc["skins"][0]["joints"] if doc.get("skins") else list(range(len(nodes)))
    anim = doc["animations"][0]
    times = _accessor(doc, binary, anim["samplers"][0]["input"])[:, 0].astype(np.float64)
    n = len(nodes)
    t_count = len(times)
    trans = np.array([n_.get("translation", [0.0, 0.0, 0.0]) for n_ in nodes], dtype=np.float64)
    rot = np.array([n_.get("rotation", [0.0, 0.0, 0.0, 1.0]) for n_ in nodes], dtype=np.float64)
    trans = np.repeat(trans[None], t_count, axis=0)  # (T, N, 3)
    rot = np.repeat(rot[None], t_count, axis=0)  # (T, N, 4)
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        key_t = _accessor(doc, binary, s["input"])[:, 0].astype(np.float64)
        vals = _accessor(doc, binary, s["output"])
        node, what = ch["target"]["node"], ch["target"]["path"]
        if what == "translation":
            trans[:, node] = _sample(key_t, vals, times, rotation=False)
        elif what == "rotation":
            rot[:, node] = _sample(key_t, vals, times, rotation=True)
    parent = [-1] * n
    for i, n_ in enumerate(nodes):
        for c in n_.get("children", []):
            parent[c] = i
    world_p = np.zeros((t_count, n, 3))
    world_r = np.zeros((t_count, n, 4))
    done = [False] * n

    def solve(i: int) -> None:
        if done[i]:
            return
        p = parent[i]
        if p < 0:
            world_p[:, i], world_r[:, i] = trans[:, i], rot[:, i]
        else:
            solve(p)
            world_p[:, i] = world_p[:, p] + _qrot_xyzw(world_r[:, p], trans[:, i])
            world_r[:, i] = _qmul_xyzw(world_r[:, p], rot[:, i])
        done[i] = True

    for i in joints:
        solve(i)
    names = tuple(nodes[i].get("name", str(i)) for i in joints)
    return GltfPositions(names, times, world_p[:, joints], doc)
