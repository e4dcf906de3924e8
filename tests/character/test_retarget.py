"""Retargeting onto characters made by the project, checked through independent readers.

Characters (pgr2m.character.procedural): Mixamo-named (T-pose, fingers, a 0.01-scaled Armature over centimetres
in GLB, centimetres in BVH), Unreal-named (A-pose, a root joint, twist and finger bones, taller), Blender-named
with no spine chain (short, long arms). Readers: bvhio (BVH), the Khronos glTF-Validator plus a glTF node/TRS
evaluator written here from the spec (GLB), usd-core's UsdSkel (USD), ufbx (FBX, when Blender is installed).

Checks: ankle paths equal the motion's scaled by the leg-length ratio within 2 cm (toes: one character foot
length along the motion's foot); the feet slide no
more than the motion's (scaled) while planted; no joint's local rotation turns more than ROT_JUMP_DEG between
frames; the character's mesh deforms with its joints.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest
import torch

from pgr2m.character import RetargetConfig, map_joints, read_character, retarget, retarget_to_file
from pgr2m.character.procedural import make_character, write_character
from pgr2m.data.procedural import walk, wave
from pgr2m.errors import InputError
from pgr2m.geometry.rotations import qrot
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import Motion

ROT_JUMP_DEG = 12.0  # per frame at 20 fps; measured 9.4° (knees); the motion's own rig: 8.5°
TOL_M = 0.02

CHARACTERS = {
    "mixamo": dict(style="mixamo", pose="T"),
    "unreal_apose_tall": dict(style="unreal", pose="A", scale=1.12),
    "blender_nospine_short_longarms": dict(style="blender", pose="T", scale=0.8, arm_scale=1.3),
}


@pytest.fixture(scope="module")
def motion() -> Motion:
    return walk(seconds=3.0, turn_deg=90.0)


def _t2m(name: str) -> int:
    return T2M.joint_names.index(name)


def _glb_doc(path):
    raw = path.read_bytes()
    jlen = struct.unpack_from("<I", raw, 12)[0]
    doc = json.loads(raw[20 : 20 + jlen])
    blen = struct.unpack_from("<I", raw, 20 + jlen)[0]
    return doc, raw[28 + jlen : 28 + jlen + blen]


def _acc(doc, binary, i):
    a = doc["accessors"][i]
    v = doc["bufferViews"][a["bufferView"]]
    dt = {5126: np.float32, 5123: np.uint16, 5125: np.uint32, 5121: np.uint8}[a["componentType"]]
    w = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a["type"]]
    off = v.get("byteOffset", 0) + a.get("byteOffset", 0)
    return np.frombuffer(binary, dtype=dt, count=a["count"] * w, offset=off).reshape(a["count"], w)


def _mat(t, q, s):
    x, y, z, w = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # fmt: skip
    m = np.eye(4)
    m[:3, :3] = r * np.asarray(s)[None]
    m[:3, 3] = t
    return m


def gltf_world(path):
    """Per key frame: world matrices (T, N, 4, 4) of every node, evaluated from the file (glTF 2.0 official code)."""
    doc, binary = _glb_doc(path)
    nodes = doc["nodes"]
    anim = doc["animations"][0]
    times = _acc(doc, binary, anim["samplers"][0]["input"])[:, 0]
    trs = [[np.asarray(n.get("translation", [0, 0, 0]), float), np.asarray(n.get("rotation", [0, 0, 0, 1]), float),
            np.asarray(n.get("scale", [1, 1, 1]), float)] for n in nodes]
    anim_vals = {}
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        anim_vals[(ch["target"]["node"], ch["target"]["path"])] = _acc(doc, binary, s["output"]).astype(float)
    parent = [-1] * len(nodes)
    for i, n in enumerate(nodes):
        for c in n.get("children", []):
            parent[c] = i
    out = np.zeros((len(times), len(nodes), 4, 4))
    for k in range(len(times)):
        done = {}

        def world(i, k=k, done=done):
            if i not in done:
                t = anim_vals.get((i, "translation"), [trs[i][0]] * (k + 1))[k] if (i, "translation") in anim_vals \
                    else trs[i][0]
                q = anim_vals[(i, "rotation")][k] if (i, "rotation") in anim_vals else trs[i][1]
                local = _mat(t, q, trs[i][2])
                done[i] = local if parent[i] < 0 else world(parent[i]) @ local
            return done[i]

        for i in range(len(nodes)):
            out[k, i] = world(i)
    return doc, binary, times, out


def _paths(res, motion):
    """(character ankle/toe positions, what they should be), (T, F, 3) each: ankles at the motion's ankles scaled by
    the leg-length ratio; toes one character foot length from the ankle along the motion's foot."""
    cm = res.joint_map.mapped()
    names = [n for n in ("left_ankle", "right_ankle", "left_foot", "right_foot") if n in cm]
    got = res.positions[:, [cm[n] for n in names]]
    want = res.scale * motion.positions[:, [_t2m(n) for n in names]].astype(np.float64)
    for k, n in enumerate(names):
        if n.endswith("_foot"):
            ankle = n.replace("_foot", "_ankle")
            length = np.linalg.norm(res.character.rest_positions[cm[n]] - res.character.rest_positions[cm[ankle]])
            d = motion.positions[:, _t2m(n)] - motion.positions[:, _t2m(ankle)]
            want[:, k] = res.positions[:, cm[ankle]] + length * d / np.linalg.norm(d, axis=-1, keepdims=True)
    return got, want


def _skate(feet: np.ndarray, contact: np.ndarray) -> float:
    """Mean horizontal speed (m/frame) of feet (T, F, 3) over frames where ``contact`` (T−1, F) is set."""
    v = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1)
    return float(v[contact].mean()) if contact.any() else 0.0


def _max_jump_deg(q: np.ndarray) -> float:
    dot = np.abs((q[1:] * q[:-1]).sum(-1)).clip(0, 1)
    return float(np.degrees(2 * np.arccos(dot)).max())


@pytest.mark.parametrize("name", sorted(CHARACTERS))
@pytest.mark.parametrize("ext", [".bvh", ".glb"])
def test_retarget_follows_the_motion(tmp_path, motion, name, ext):
    pc = make_character(**CHARACTERS[name])
    ch = read_character(write_character(pc, tmp_path / f"{name}{ext}"))
    res = retarget(motion, ch)
    got, want = _paths(res, motion)
    err = np.linalg.norm(got - want, axis=-1).max()
    assert err < TOL_M, f"{name}{ext}: feet off the scaled motion by {err * 100:.2f} cm"
    # planted feet: the motion's stance frames (ankle slower than 2.5 cm/frame; the procedural walk's feet slide
    # a little themselves): the character's feet slide no more than the motion's, scaled
    src_feet = motion.positions[:, [_t2m("left_ankle"), _t2m("right_ankle")]] * res.scale
    speed = np.linalg.norm(np.diff(src_feet[..., [0, 2]], axis=0), axis=-1)
    contact = speed < 0.025 * res.scale
    assert contact.sum() > 10
    skate_src, skate_got = _skate(src_feet, contact), _skate(got[:, :2], contact)
    assert skate_got <= skate_src + 0.5e-3, (skate_got, skate_src)  # measured: +0.1 mm/frame at most
    assert _max_jump_deg(res.local_rotations()) < ROT_JUMP_DEG
    # the character's own bone lengths are kept (the pelvis carries the travel: its link to a root is no bone),
    # and a root above the pelvis stays where it rests
    pelvis = res.joint_map.mapped()["pelvis"]
    bones = [(c, p) for c, p in enumerate(ch.parents) if p >= 0 and c != pelvis]
    for r in (j for j, p in enumerate(ch.parents) if p < 0 and j != pelvis):
        assert np.abs(res.positions[:, r] - ch.rest_positions[r]).max() < 1e-9
    rest_len = np.array([np.linalg.norm(ch.rest_positions[c] - ch.rest_positions[p]) for c, p in bones])
    posed = np.array([np.linalg.norm(res.positions[:, c] - res.positions[:, p], axis=-1) for c, p in bones])
    assert np.abs(posed - rest_len[:, None]).max() < 1e-6


def test_mapping_profiles_names_and_user_map(tmp_path, caplog):
    mix = read_character(write_character(make_character("mixamo"), tmp_path / "m.glb"))
    jm = map_joints(mix)
    assert jm.profile == "mixamo" and len(jm.mapped()) == 22
    assert mix.joint_names[jm.index("left_elbow")] == "mixamorig:LeftForeArm"
    ue = read_character(write_character(make_character("unreal"), tmp_path / "u.bvh"))
    jm = map_joints(ue)
    assert jm.profile == "unreal" and ue.joint_names[jm.index("right_knee")] == "calf_r"
    bl = read_character(write_character(make_character("blender"), tmp_path / "b.bvh"))
    jm = map_joints(bl)
    assert jm.profile == "names"
    assert bl.joint_names[jm.index("left_shoulder")] == "UpperArm.L"
    assert bl.joint_names[jm.index("left_collar")] == "Shoulder.L"
    assert bl.joint_names[jm.index("right_knee")] == "Shin.R"
    assert all(jm.index(n) is None for n in ("spine1", "spine2", "spine3"))
    # a user map overrides: unmap the collars, and a wrong name is one clear error
    jm = map_joints(bl, {"joints": {"left_collar": None, "right_collar": None}})
    assert jm.index("left_collar") is None and jm.profile == "names+user"
    with pytest.raises(InputError, match="no joint 'Nope'"):
        map_joints(bl, {"joints": {"head": "Nope"}})
    with pytest.raises(InputError, match="not below"):
        map_joints(bl, {"joints": {"left_knee": "Shin.R"}})
    # every left joint given the right one's bone (and so on): the tree agrees, the body does not (the legs
    # crossed, feet sliding 12 cm a frame, exit 0: an audit); refused by where the feet point
    swapped = {t: bl.joint_names[i] for t, i in map_joints(bl).mapped().items()}
    swapped = {t: swapped[t.replace("left", "@").replace("right", "left").replace("@", "right")] for t in swapped}
    with pytest.raises(InputError, match=r"mapped as left \(left_hip → 'Thigh.R', left_shoulder → 'UpperArm.R'\)"
                                         r" are on the character's right side.*swapped"):
        map_joints(bl, {"joints": swapped})
    # a finger given as the wrist passes the tree's check: it is said (the arm reached through the hand)
    import logging

    with caplog.at_level(logging.WARNING, logger="pgr2m.character.mapping"):
        map_joints(ue, {"joints": {"left_wrist": "index_01_l"}})
    assert "left_wrist → 'index_01_l' is below 'hand_l', which is named as the wrist is" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="pgr2m.character.mapping"):
        map_joints(ue)
        map_joints(mix)
    assert caplog.text == ""
    turned = dataclasses.replace(bl, rest_positions=bl.rest_positions * np.array([-1.0, 1.0, -1.0]))
    assert map_joints(turned).mapped() == map_joints(bl).mapped()     # facing the other way is no swap


_T2M_KEY = {"pelvis": "pelvis", "spine1": "spine1", "spine2": "spine2", "spine3": "spine3", "neck": "neck",
            "head": "head"} | {f"{side}_{t}": f"{k}_{side[0]}" for side in ("left", "right") for t, k in (
                ("hip", "hip"), ("knee", "knee"), ("ankle", "ankle"), ("foot", "toe"), ("collar", "collar"),
                ("shoulder", "shoulder"), ("elbow", "elbow"), ("wrist", "wrist"))}
_LIMB = {"hip": "Thigh", "knee": "Calf", "ankle": "Foot", "toe": "Toe0", "collar": "Clavicle",
         "shoulder": "UpperArm", "elbow": "Forearm", "wrist": "Hand"}
_TRUNK = {"pelvis": "Pelvis", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
          "head": "Head"}
_HIK = {"hip": "UpLeg", "knee": "Leg", "ankle": "Foot", "toe": "ToeBase", "collar": "Shoulder",
        "shoulder": "Arm", "elbow": "ForeArm", "wrist": "Hand"}
_RIGIFY = {"pelvis": "DEF-spine", "spine1": "DEF-spine.001", "spine2": "DEF-spine.002", "spine3": "DEF-spine.003",
           "neck": "DEF-spine.004", "head": "DEF-spine.006"}
_RIGIFY_LIMB = {"hip": "thigh", "knee": "shin", "ankle": "foot", "toe": "toe", "collar": "shoulder",
                "shoulder": "upper_arm", "elbow": "forearm", "wrist": "hand"}
_ARP = {"pelvis": "root.x", "spine1": "spine_01.x", "spine2": "spine_02.x", "spine3": "spine_03.x", "neck": "neck.x",
        "head": "head.x"}
_ARP_LIMB = {"hip": "thigh_stretch", "knee": "leg_stretch", "ankle": "foot", "toe": "toes_01", "collar": "shoulder",
             "shoulder": "arm_stretch", "elbow": "forearm_stretch", "wrist": "hand"}
_ADVSKEL = {"pelvis": "Root_M", "spine1": "Spine1_M", "spine2": "Spine2_M", "spine3": "Chest_M", "neck": "Neck_M",
            "head": "Head_M"}
_ADVSKEL_LIMB = {"hip": "Hip", "knee": "Knee", "ankle": "Ankle", "toe": "Toes", "collar": "Scapula",
                 "shoulder": "Shoulder", "elbow": "Elbow", "wrist": "Wrist"}
# naming conventions of the tools animators bring characters from: template joint (part, side) → name
NAMINGS = {
    "3ds Max Biped": lambda k, s: f"Bip001 {_TRUNK[k]}" if not s else f"Bip001 {s.upper()} {_LIMB[k]}",
    "Maya HumanIK": lambda k, s: (f"Character1_{_TRUNK[k].replace('Pelvis', 'Hips')}" if not s else
                                  f"Character1_{'Left' if s == 'l' else 'Right'}{_HIK[k]}"),
    "VRoid": lambda k, s: (f"J_Bip_C_{_TRUNK[k].replace('Pelvis', 'Hips')}" if not s else
                           f"J_Bip_{s.upper()}_{_HIK[k].replace('UpLeg', 'UpperLeg').replace('Leg', 'LowerLeg')}"
                           .replace("UpperLowerLeg", "UpperLeg")),
    "Reallusion CC": lambda k, s: ({"pelvis": "CC_Base_Hip", "spine1": "CC_Base_Waist", "spine2": "CC_Base_Spine01",
                                    "spine3": "CC_Base_Spine02", "neck": "CC_Base_NeckTwist01",
                                    "head": "CC_Base_Head"}[k] if not s else f"CC_Base_{s.upper()}_{_LIMB[k]}"),
    "Maya _jnt": lambda k, s: (f"{_TRUNK[k]}_jnt" if not s else f"{_LIMB[k]}_{s.upper()}_jnt"),
    "Rigify": lambda k, s: _RIGIFY[k] if not s else f"DEF-{_RIGIFY_LIMB[k]}.{s.upper()}",
    "Auto-Rig Pro": lambda k, s: (_ARP[k] if not s else f"{_ARP_LIMB[k]}.{s}"),
    "Advanced Skeleton": lambda k, s: (_ADVSKEL[k] if not s else f"{_ADVSKEL_LIMB[k]}_{s.upper()}"),
}


@pytest.mark.parametrize("naming", sorted(NAMINGS))
def test_common_rig_namings_map_by_themselves(tmp_path, naming):
    """A character named as 3ds Max, Maya HumanIK, VRoid, Reallusion, a Maya _jnt rig, Rigify, Auto-Rig Pro or
    Advanced Skeleton names its joints maps every T2M joint to the right one without a --map (8 of 10 such namings
    were refused, an audit; Auto-Rig Pro's and Advanced Skeleton's pelvis, neck, head and collars, another): a rig's
    own prefix and suffix, a centre marker, a spaced side, Biped's Toe0, the trunk of a rig that calls it all
    "spine" found by where the thighs and the collars hang."""
    from pgr2m.character.procedural import _names

    ue = read_character(write_character(make_character("unreal"), tmp_path / "c.bvh"))
    key_of = {v: k for k, v in _names("unreal").items()}
    name = NAMINGS[naming]
    names = []
    for n in ue.joint_names:
        key = key_of[n]
        part, _, side = key.rpartition("_") if key.endswith(("_l", "_r")) else (key, "", "")
        known = part in _TRUNK if not side else part in _LIMB
        names.append(name(part, side) if known else f"helper_{key}")          # twist, finger, root: none of them
    ch = dataclasses.replace(ue, joint_names=tuple(names))
    got = {t: ch.joint_names[i] for t, i in map_joints(ch).mapped().items()}
    want = {t: names[ue.joint_names.index(_names("unreal")[k])] for t, k in _T2M_KEY.items()}
    assert got == want


def test_a_user_map_wins_over_the_guesses_it_clashes_with(tmp_path):
    """Mapping a Rigify character's pelvis, neck and head by hand is refused no more because the automatic spine
    picks collide with them ("spine1 → 'DEF-spine' is not below pelvis", an audit): the user's map wins."""
    from pgr2m.character.procedural import _names

    ue = read_character(write_character(make_character("unreal"), tmp_path / "c.bvh"))
    key_of = {v: k for k, v in _names("unreal").items()}
    trunk = {"pelvis": "DEF-spine", "spine1": "DEF-spine.001", "spine2": "DEF-spine.002", "spine3": "DEF-spine.003",
             "neck": "DEF-neck", "head": "DEF-head"}
    names = [trunk.get(key_of[n], f"DEF-{n}") for n in ue.joint_names]         # DEF-thigh_l, DEF-calf_l …
    ch = dataclasses.replace(ue, joint_names=tuple(names))
    jm = map_joints(ch, {"joints": {"pelvis": "DEF-spine", "neck": "DEF-neck", "head": "DEF-head"}})
    got = {t: ch.joint_names[i] for t, i in jm.mapped().items()}
    assert got["pelvis"] == "DEF-spine" and got["neck"] == "DEF-neck" and got["left_knee"] == "DEF-calf_l"
    assert [got.get(f"spine{k}") for k in (1, 2, 3)] == ["DEF-spine.001", "DEF-spine.002", "DEF-spine.003"]
    with pytest.raises(InputError, match="not below"):                          # a wrong map is still said
        map_joints(ch, {"joints": {"pelvis": "DEF-spine.002"}})


def test_non_humanoid_gets_a_clear_error(tmp_path):
    text = ("HIERARCHY\nROOT Body\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
            "Yrotation\n JOINT Tail\n {\n  OFFSET 0 0 -50\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n"
            "  {\n   OFFSET 0 0 -50\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0 0 0 0 0 0 0\n")
    (tmp_path / "snake.bvh").write_text(text)
    with pytest.raises(InputError, match=r"not a humanoid.*left_hip.*--map FILE"):
        map_joints(read_character(tmp_path / "snake.bvh"))


def test_bvh_output_read_by_bvhio(tmp_path, motion):
    bvhio = pytest.importorskip("bvhio")
    pc = make_character("unreal", pose="A", scale=1.12)
    out, res = retarget_to_file(motion, write_character(pc, tmp_path / "ue.glb"), tmp_path / "out.bvh", units="cm")
    root = bvhio.readAsHierarchy(str(out))
    joints = {j.Name: j for j, _, _ in root.layout()}
    cm = res.joint_map.mapped()
    for k in range(0, res.num_frames, 7):
        root.loadPose(k)
        for n in ("left_ankle", "right_wrist", "head", "left_foot"):
            j = joints[res.character.joint_names[cm[n]]]
            p = np.asarray(j.PositionWorld) / 100.0
            assert np.linalg.norm(p - res.positions[k, cm[n]]) < 1e-3, (n, k)


def test_glb_output_is_the_characters_own_mesh_animated(tmp_path, motion):
    from gltf_validator import assert_valid

    pc = make_character("mixamo")
    src = write_character(pc, tmp_path / "mixamo.glb")
    assert_valid(src)
    out, res = retarget_to_file(motion, src, tmp_path / "out.glb")
    report = assert_valid(out)
    assert report["issues"]["numErrors"] == 0
    doc, binary, times, world = gltf_world(out)
    assert np.allclose(times, np.arange(res.num_frames) / res.fps, atol=1e-5)
    joints = doc["skins"][0]["joints"]
    node_of = {doc["nodes"][n]["name"]: n for n in joints}
    for n, c in res.joint_map.mapped().items():
        p = world[:, node_of[res.character.joint_names[c]], :3, 3]
        assert np.abs(p - res.positions[:, c]).max() < 1e-3, n
    # the mesh: the character's own (same vertex count as the input), skinned with the file's bind matrices
    src_doc, _ = _glb_doc(src)
    prim = doc["meshes"][0]["primitives"][0]
    verts = _acc(doc, binary, prim["attributes"]["POSITION"]).astype(float)
    assert len(verts) == _acc(*_glb_doc(src), src_doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]).shape[0]
    jidx = _acc(doc, binary, prim["attributes"]["JOINTS_0"]).astype(int)
    wts = _acc(doc, binary, prim["attributes"]["WEIGHTS_0"]).astype(float)
    ibm = _acc(doc, binary, doc["skins"][0]["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    k = res.num_frames // 2
    skin = world[k, joints] @ ibm  # (J, 4, 4)
    vh = np.concatenate((verts, np.ones((len(verts), 1))), 1)
    posed = np.einsum("vi,vijk,vk->vj", wts, skin[jidx], vh)[:, :3]
    moved = np.linalg.norm(posed - verts, axis=1)
    assert moved.max() > 0.3  # it walks: the mesh travels with the character
    # a vertex bound only to the left hand stays at the same place relative to the hand
    hand = joints.index(node_of["mixamorig:LeftHand"])
    only = np.where((jidx[:, 0] == hand) & (wts[:, 0] > 0.999))[0]
    assert len(only) > 0
    hand_pos = world[k, joints[hand], :3, 3]
    rest_pos = np.linalg.inv(ibm[hand])[:3, 3]
    assert abs(np.linalg.norm(posed[only[0]] - hand_pos) - np.linalg.norm(verts[only[0]] - rest_pos)) < 1e-4


def test_usd_output_through_usdskel(tmp_path, motion):
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom, UsdSkel

    pc = make_character("blender", scale=0.8, arm_scale=1.3)
    out, res = retarget_to_file(motion, write_character(pc, tmp_path / "b.bvh"), tmp_path / "out.usda",
                                target="omniverse")
    stage = Usd.Stage.Open(str(out))
    cache = UsdSkel.Cache()
    skel = UsdSkel.Skeleton(next(p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)))
    query = cache.GetSkelQuery(skel)
    order = list(query.GetJointOrder())
    for k in (0, 13, res.num_frames - 1):
        xf = query.ComputeJointWorldTransforms(UsdGeom.XformCache(k))
        for c in range(res.character.num_joints):
            p = np.array(xf[order.index(order[c])].ExtractTranslation()) / 100.0
            assert np.linalg.norm(p - res.positions[k, c]) < 1e-3


def test_a_flat_foot_stands_flat_on_the_character(tmp_path):
    # a standing motion whose feet stand as HumanML3D's do (ankle 10 cm up, the toe joint on the floor 11 cm
    # ahead: 42° down); the character's rest foot: ankle 8 cm up, ball 2 cm up, 25° down. The direction copied as
    # it was, the ball went 1.6 cm under its rest height and the toes into the floor; now the foot stands as at rest
    from pgr2m.character.feet import flat_foot

    p = wave(seconds=2.0).positions.astype(np.float64) + [0.0, 0.10, 0.0]
    for ankle, toe in ((7, 10), (8, 11)):
        p[:, toe] = p[:, ankle] + [0.0, -0.10, 0.11]
    m = Motion.from_joints(p.astype(np.float32), fps=20.0)
    assert flat_foot(m.positions, 7, 10, m.fps).pitch_deg == pytest.approx(-42.3, abs=0.1)
    ch = read_character(write_character(make_character("unreal"), tmp_path / "ue.glb"))
    cm = map_joints(ch).mapped()
    got = retarget(m, ch).positions
    for side in ("left", "right"):
        a, b = cm[f"{side}_ankle"], cm[f"{side}_foot"]
        rest = ch.rest_positions
        pitch = lambda v: np.degrees(np.arctan2(v[..., 1], np.linalg.norm(v[..., [0, 2]], axis=-1)))  # noqa: E731
        assert np.abs(pitch(got[:, b] - got[:, a]) - pitch(rest[b] - rest[a])).max() < 2.0
        assert np.abs(got[:, b, 1] - rest[b, 1]).max() < 0.006
        assert np.abs(got[:, a, 1] - rest[a, 1]).max() < 0.006


def test_a_take_standing_on_high_ankles_still_stands_flat_on_the_character(tmp_path):
    """A Bandai Namco standing take (a goodbye) measures its flat foot with the ankle 13.7 cm up and the toe joint
    4.7 cm (50° down); onto a character whose rest ankle is 7.5 cm up, that is 6 cm of height to take up, over
    the 5 cm the transfer then allowed, so the feet came over as the motion had them: the balls 1.8 cm over their
    rest height (an audit's finding on 3 of 26 takes). Up to 8 cm (× the scale) is taken up now."""
    p = wave(seconds=2.0).positions.astype(np.float64) + [0.0, 0.14, 0.0]
    for ankle, toe in ((7, 10), (8, 11)):
        p[:, toe] = p[:, ankle] + [0.0, -0.093, 0.078]
    m = Motion.from_joints(p.astype(np.float32), fps=20.0)
    ch = read_character(write_character(make_character("unreal"), tmp_path / "ue.glb"))
    cm = map_joints(ch).mapped()
    res = retarget(m, ch)
    lift = ch.rest_positions[cm["left_ankle"], 1] - res.scale * float(np.median(p[:, 7, 1]))
    assert 0.05 * res.scale < -lift < 0.08 * res.scale, lift                    # the case the limit refused
    for side in ("left", "right"):
        b = cm[f"{side}_foot"]
        assert np.abs(res.positions[:, b, 1] - ch.rest_positions[b, 1]).max() < 0.006, side


def test_toes_bend_up_off_the_floor_as_the_heel_rises(tmp_path):
    # the standing motion of the test above, its left heel rising 8 cm about the toe joint over 1 s and coming down
    # again: the character's toes kept their rest turn relative to the foot and went into the floor (the toe
    # joint has no T2M counterpart to follow); now they bend up at the ball, the tip never under its rest height
    p = wave(seconds=3.0).positions.astype(np.float64) + [0.0, 0.10, 0.0]
    for ankle, toe in ((7, 10), (8, 11)):
        p[:, toe] = p[:, ankle] + [0.0, -0.10, 0.11]
    t = np.arange(len(p)) / 20.0
    rise = 0.08 * np.sin(np.pi * np.clip((t - 1.0) / 1.0, 0.0, 1.0)) ** 2        # 0 → 8 cm → 0 over 1–2 s
    toe0 = p[:, 10].copy()
    for j in (1, 4, 7):                                                          # the left leg above the toe
        p[:, j, 1] += rise
    p[:, 10] = toe0
    m = Motion.from_joints(p.astype(np.float32), fps=20.0)
    ch = read_character(write_character(make_character("unreal"), tmp_path / "ue.glb"))
    cm = map_joints(ch).mapped()
    res = retarget(m, ch)
    a, b = cm["left_ankle"], cm["left_foot"]
    rest = ch.rest_positions
    ahead = rest[b] - rest[a]
    ahead = 0.5 * np.linalg.norm(ahead) * np.array([ahead[0], 0.0, ahead[2]]) / np.hypot(ahead[0], ahead[2])
    q = torch.from_numpy(res.world_delta[:, b])
    tip = res.positions[:, b] + qrot(q, torch.from_numpy(np.broadcast_to(ahead, (len(p), 3)).copy())).numpy()
    assert tip[:, 1].min() > rest[b, 1] - 0.001, tip[:, 1].min() - rest[b, 1]    # never under the floor (was 4 mm)
    assert res.positions[(t > 1.4) & (t < 1.6), a, 1].min() > rest[a, 1] + 0.03  # the heel did rise
    # and the planted ball stays where it stands as the heel rises about it: a turn of the foot about the ankle
    # slid it 22 mm here (10–16 mm within a walk's contacts); placed from the ball, 2.8 mm (this motion lifts the
    # hip joint off its pelvis, so the character's leg cannot follow it all the way)
    ball = res.positions[:, b]
    assert np.linalg.norm(ball[:, [0, 2]] - ball[0, [0, 2]], axis=-1).max() < 0.004


def test_a_foot_without_toes_stays_flat_as_the_knees_bend(tmp_path):
    """A character with no toe joints (the foot one rigid bone): its foot turns as the motion's ankle → toe does.
    In a squat the motion's feet stay flat while the shins tilt forward; left at rest on its shin, the foot
    tilted with it (its toes into the floor, the heel up: on a walk the ball slid 35–45 mm a frame, an audit)."""
    from pgr2m.data.procedural import squat

    p = squat(seconds=3.0).positions.astype(np.float64) + [0.0, 0.10, 0.0]
    for ankle, toe in ((7, 10), (8, 11)):
        p[:, toe] = p[:, ankle] + [0.0, -0.10, 0.11]                 # HumanML3D's flat foot, 42° down
    m = Motion.from_joints(p.astype(np.float32), fps=20.0)
    full = read_character(write_character(make_character("unreal"), tmp_path / "ue.bvh"))
    keep = [i for i, n in enumerate(full.joint_names) if n not in ("ball_l", "ball_r")]
    ch = dataclasses.replace(full, joint_names=tuple(full.joint_names[i] for i in keep),
                             parents=tuple(keep.index(full.parents[i]) if full.parents[i] >= 0 else -1 for i in keep),
                             rest_positions=full.rest_positions[keep], rest_rotations=full.rest_rotations[keep],
                             first_pose=None, turns=None, end_sites=None, position_channels=())
    angle = lambda q: np.degrees(2 * np.arccos(np.clip(np.abs(q[..., 0]), 0.0, 1.0)))  # noqa: E731
    floating = Motion.from_joints((p + [0.0, 0.4, 0.0]).astype(np.float32), fps=20.0)   # no flat foot measured
    for motion in (m, floating):
        res = retarget(motion, ch)
        for side in "lr":
            foot, calf = ch.joint_names.index(f"foot_{side}"), ch.joint_names.index(f"calf_{side}")
            assert angle(res.world_delta[:, calf]).max() > 20.0                   # the shin tilts ...
            assert angle(res.world_delta[:, foot]).max() < 3.0                    # ... the foot stays (77° before)


def test_a_placed_character_walks_from_where_it_stands_the_way_it_faces(tmp_path, motion):
    # the Mixamo-style GLB's Armature node moved 3 m and turned 90° about +Y (Blender's armature object placed in
    # the scene): the walk starts where the character stands and goes the way it faces — before, the body left
    # for the world's origin and turned to +Z (an audit: "the character teleports 3.6 m")
    from pgr2m.character.skeleton import parse_glb

    src = write_character(make_character("mixamo"), tmp_path / "m.glb")
    doc, binary = parse_glb(src.read_bytes(), str(src))
    arm = next(n for n in doc["nodes"] if n.get("name") == "Armature")
    arm["translation"] = [3.0, 0.0, -2.0]
    arm["rotation"] = [0.0, float(np.sin(np.pi / 4)), 0.0, float(np.cos(np.pi / 4))]      # x, y, z, w
    from pgr2m.character.writers import _glb

    placed_path = tmp_path / "placed.glb"
    placed_path.write_bytes(_glb(doc, binary))
    plain = retarget(motion, read_character(src))
    placed = retarget(motion, read_character(placed_path))
    turn = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])                 # +90° about +Y
    pel = plain.joint_map.mapped()["pelvis"]
    below = [j for j in range(plain.positions.shape[1]) if j == pel or pel in plain.character.ancestors(j)]
    want = plain.positions[:, below] @ turn.T + [3.0, 0.0, -2.0]
    assert np.abs(placed.positions[:, below] - want).max() < 1e-6
    # and written: the file's own pelvis node, evaluated from the GLB, is there too
    out, _ = retarget_to_file(motion, placed_path, tmp_path / "out.glb")
    doc2, _, _, world = gltf_world(out)
    node = next(i for i, n in enumerate(doc2["nodes"]) if n.get("name") == placed.character.joint_names[pel])
    assert np.abs(world[:, node, :3, 3] - want[: world.shape[0], below.index(pel)]).max() < 1e-4


def test_a_take_captured_away_from_the_origin_starts_at_the_character(tmp_path, motion):
    """A take's actor stood 4.3 m from the capture volume's centre (an audit): onto a character at the origin the
    pelvis started there times the leg-length scale. By default the first frame's pelvis is over the character's
    root now, the path, heading and every pose as before; ``start="motion"`` keeps where the motion has it."""
    ch = read_character(write_character(make_character("unreal", pose="A", scale=1.12), tmp_path / "ue.glb"))
    away = dataclasses.replace(motion, positions=motion.positions + np.array([4.3, 0.0, -2.0], dtype=np.float32))
    here, there = retarget(motion, ch), retarget(away, ch)
    assert np.abs(there.positions - here.positions).max() < 1e-5        # the same as the motion at the origin
    kept = retarget(away, ch, config=RetargetConfig(start="motion"))
    pel = ch.joint_names.index(ch.joint_names[here.joint_map.mapped()["pelvis"]])
    moved = kept.positions[0, pel] - here.positions[0, pel]
    assert np.allclose(moved, here.scale * np.array([4.3, 0.0, -2.0]), atol=1e-5)
    root = next(k for k in ch.ancestors(pel) if ch.parents[k] < 0) if ch.ancestors(pel) else pel
    start = here.positions[0, pel] - ch.rest_positions[root]
    assert np.hypot(start[0], start[2]) < 0.01    # over the character's root (its mid-hip follows the motion's)
    with pytest.raises(InputError, match="retarget start 'center'"):
        RetargetConfig(start="center")


def test_a_tilted_armatures_turn_is_read_from_its_level_axis(tmp_path):
    # Blender's FBX import of a Mixamo rig turns its armature upright (+90° about X, ×0.01) — read from +Z alone,
    # whose image then points straight up, a further 30° turn about the vertical read as none
    from pgr2m.character.rest_pose import placement

    ch = read_character(write_character(make_character("mixamo"), tmp_path / "m.glb"))
    c, s = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    yaw = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])
    tilt = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1.0]])
    for m in (yaw, yaw @ tilt * [[0.01], [0.01], [0.01], [1]]):
        base = ch.gltf.base_world.copy()
        base[0] = m
        turn, _ = placement(dataclasses.replace(ch, gltf=dataclasses.replace(ch.gltf, base_world=base)))
        assert np.allclose(turn, yaw[:3, :3], atol=1e-9)


def test_toes_turned_straight_up_still_get_a_unit_rotation():
    from pgr2m.character.feet import toes_off_floor as _toes_off_floor

    rest = torch.tensor([[0.0, 0.08, 0.0], [0.0, 0.02, 0.1], [0.0, -0.05, 0.1]], dtype=torch.float64)
    dp = torch.tensor([[1.0, 0.0, 0.0, 0.0]] * 3, dtype=torch.float64)                # the toe child straight down
    ball = torch.tensor([[0.0, 0.01, 0.1]] * 3, dtype=torch.float64)                 # 1 cm under its rest height
    q = _toes_off_floor(dp, ball, rest, 1, 0, [2], 20.0)
    assert torch.allclose(q.norm(dim=-1), torch.ones(3, dtype=torch.float64))


def test_toes_bend_about_the_foot_s_own_axis_as_it_pitches_past_vertical():
    """Before toe-off a motion's ankle → toe can pass vertical (the generated walk's, and with --no-foot-ik the
    character's foot follows it): the toes' bend turned about the level axis across them as carried, which flips
    there, and the toes turned 178° in one frame (an audit). They bend about the foot's own across axis now."""
    from pgr2m.character.feet import toes_off_floor as _toes_off_floor
    from pgr2m.geometry.rotations import qrot as _qrot

    rest = torch.tensor([[0.0, 0.08, 0.0], [0.0, 0.02, 0.1], [0.0, 0.02, 0.15]], dtype=torch.float64)
    pitch = torch.linspace(0.0, -2.2, 24, dtype=torch.float64)            # the foot pitched down, 0 → 126°
    dp = torch.stack((torch.cos(pitch / 2), -torch.sin(pitch / 2), torch.zeros(24), torch.zeros(24)), -1)
    ankle = torch.tensor([0.0, 0.12, 0.0], dtype=torch.float64)
    ball = ankle + _qrot(dp, (rest[1] - rest[0]).expand(24, 3))
    ball[:, 1] = torch.minimum(ball[:, 1], torch.tensor(0.021, dtype=torch.float64))   # low: the bend is on
    q = _toes_off_floor(dp, ball, rest, 1, 0, [2], 20.0)
    step = torch.rad2deg(2 * torch.arccos((q[1:] * q[:-1]).sum(-1).abs().clamp(max=1.0)))
    foot_step = float(torch.rad2deg(pitch[0] - pitch[1]))
    assert float(step.max()) < foot_step + 15.0, (step.max(), foot_step)
    tip = ball + _qrot(q, (rest[2] - rest[1]).expand(24, 3))
    assert bool((tip[:, 1] >= ball[:, 1] - 0.05).all())                   # bent up, towards the shin


def test_retarget_cli_and_errors(tmp_path, motion, capsys):
    from pgr2m.cli import main

    motion.save(tmp_path / "walk.npz")
    write_character(make_character("unreal", pose="A"), tmp_path / "ue.glb")
    assert main(["retarget", str(tmp_path / "walk.npz"), "--to", str(tmp_path / "ue.glb"), "--out",
                 str(tmp_path / "o.glb"), str(tmp_path / "o.bvh"), "--target", "unreal"]) == 0
    assert (tmp_path / "o.glb").exists() and (tmp_path / "o.bvh").exists()
    assert "22 of 22 joints mapped (unreal)" in capsys.readouterr().out
    assert main(["retarget", str(tmp_path / "walk.npz"), "--to", str(tmp_path / "ue.glb"), "--out",
                 str(tmp_path / "o.obj")]) == 2
    assert "unknown retarget output format '.obj'" in capsys.readouterr().err
    odd = Motion(("a", "b", "c"), (-1, 0, 1), np.zeros((5, 3, 3), np.float32) + [[0, 0, 0], [0, 1, 0], [0, 2, 0]],
                 20.0).save(tmp_path / "odd.npz")
    assert main(["retarget", str(odd), "--to", str(tmp_path / "ue.glb"), "--out", str(tmp_path / "p.glb")]) == 2
    assert f"{odd}: its 3 joints (a, b, c) are not HumanML3D's" in capsys.readouterr().err
    assert main(["export", str(tmp_path / "walk.npz"), str(tmp_path / "e.bvh"), "--character",
                 str(tmp_path / "ue.glb"), "--target", "maya"]) == 0
    said = capsys.readouterr().out          # what retarget says: the joints mapped, units and axis, the importer
    assert "ue: 22 of 22 joints mapped (unreal)" in said and "cm, Y up" in said and "Maya has no built-in BVH" in said
    text = (tmp_path / "e.bvh").read_text()
    assert "ROOT root" in text and "JOINT upperarm_twist_01_l" in text and "Frame Time: 0.033333" in text
    # --rest-frame: the count printed is the file's (it said one frame less, and the advised range cut the last)
    assert main(["retarget", str(tmp_path / "walk.npz"), "--to", str(tmp_path / "ue.glb"), "--out",
                 str(tmp_path / "r.bvh"), "--rest-frame", "--fps", "20"]) == 0
    frames = int(next(ln for ln in (tmp_path / "r.bvh").read_text().splitlines() if ln.startswith("Frames:")).split()[1])
    said = capsys.readouterr().out
    assert f"{frames} frames (the first the rest pose)" in said and f"frames 0–{frames - 1}" in said


BLENDER_INNER = """
import json, sys
import bpy
job = json.load(open(sys.argv[-1]))
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps = int(job["fps"])
bpy.ops.import_scene.gltf(filepath=job["path"]) if job["path"].endswith(".glb") else \\
    bpy.ops.import_scene.fbx(filepath=job["path"], use_anim=True, ignore_leaf_bones=False)
arm = [o for o in scene.objects if o.type == "ARMATURE"][0]
out = {}
for f in job["frames"]:
    scene.frame_set(f)
    bpy.context.view_layer.update()
    out[str(f)] = [list(arm.matrix_world @ arm.pose.bones[n].head) for n in job["names"]]
print("PGR2M-RESULT " + json.dumps(out))
"""


@pytest.mark.slow
@pytest.mark.parametrize("ext", [".glb", ".fbx"])
@pytest.mark.parametrize("style,given", [("unreal", ".glb"), ("mixamo", ".glb"), ("unreal", ".bvh")])
def test_blender_imports_the_retargeted_character(tmp_path, motion, ext, style, given):
    """Blender's own glTF/FBX importer: every bone head within 1 mm of the retarget at several frames (the Mixamo
    character has a 0.01-scaled Armature over centimetres). The Unreal-style BVH has its pelvis straight above
    the root joint with no rest rotations: Blender's FBX importer connected the two bones and the pelvis stood
    still at its rest place through the walk (exporters/fbx.py turns the root's rest frame by 1e-4 rad)."""
    import subprocess

    from pgr2m.errors import MissingExtraError
    from pgr2m.exporters.fbx import blender_python

    try:
        py = blender_python()
    except MissingExtraError as exc:
        pytest.skip(f"Blender's bpy is not installed: {exc}")
    src = write_character(make_character(style, pose="A", scale=1.12), tmp_path / f"{style}{given}")
    out, res = retarget_to_file(motion, src, tmp_path / f"out{ext}", fps=24)
    frames = [0, 11, 29, res.num_frames - 1]
    offset = 1 if ext == ".fbx" else 0  # Blender's FBX importer puts frame 0 on scene frame 1
    job = {"path": str(out), "fps": 24, "names": list(res.character.joint_names), "frames": [f + offset for f in frames]}
    (tmp_path / "job.json").write_text(json.dumps(job))
    (tmp_path / "inner.py").write_text(BLENDER_INNER)
    proc = subprocess.run([str(py), str(tmp_path / "inner.py"), str(tmp_path / "job.json")], capture_output=True,
                          text=True, timeout=600)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("PGR2M-RESULT ")]
    assert lines, proc.stderr[-2000:]
    got = json.loads(lines[-1].split(" ", 1)[1])
    for f in frames:
        p = res.positions[f]
        want = np.stack((p[:, 0], -p[:, 2], p[:, 1]), -1)  # Blender: Z up
        err = np.abs(np.array(got[str(f + offset)]) - want).max()
        assert err < 1e-3, (ext, f, err)


@pytest.mark.slow
def test_fbx_character_is_read_through_blender(tmp_path, motion):
    """An FBX character (made here: the Unreal-named GLB through Blender's FBX exporter) reads as the same
    skeleton and rest pose, and retargets the same, within 0.01 mm."""
    import subprocess

    from pgr2m.errors import MissingExtraError
    from pgr2m.exporters.fbx import blender_python

    try:
        py = blender_python()
    except MissingExtraError as exc:
        pytest.skip(f"Blender's bpy is not installed: {exc}")
    src = write_character(make_character("unreal", pose="A"), tmp_path / "ue.glb")
    code = ("import bpy, sys\nbpy.ops.wm.read_factory_settings(use_empty=True)\n"
            "bpy.ops.import_scene.gltf(filepath=sys.argv[-2])\n"
            "bpy.ops.export_scene.fbx(filepath=sys.argv[-1], add_leaf_bones=False, bake_anim=False)\n")
    (tmp_path / "to_fbx.py").write_text(code)
    subprocess.run([str(py), str(tmp_path / "to_fbx.py"), str(src), str(tmp_path / "ue.fbx")], check=True,
                   capture_output=True, timeout=600)
    a, b = read_character(src), read_character(tmp_path / "ue.fbx")
    assert b.has_mesh and sorted(a.joint_names) == sorted(b.joint_names)
    order = [a.joint_names.index(n) for n in b.joint_names]
    assert np.abs(b.rest_positions - a.rest_positions[order]).max() < 1e-5
    ra, rb = retarget(motion, a), retarget(motion, b)
    assert np.abs(rb.positions - ra.positions[:, order]).max() < 1e-5


@pytest.mark.shared
def test_bandai_namco_skeleton_from_shared(tmp_path, motion):
    """The Bandai Namco dataset's own skeleton (its BVH rest pose, centimetres) as the character."""
    import tarfile

    from conftest import shared_path

    archive = shared_path("data", "bandai-namco", "bandai-namco-1.tar.xz")
    with tarfile.open(archive) as tar:
        member = next(x for x in tar if x.name.endswith("dataset-1_walk_normal_001.bvh"))
        (tmp_path / "bn.bvh").write_bytes(tar.extractfile(member).read())
    ch = read_character(tmp_path / "bn.bvh")
    res = retarget(motion, ch)
    assert res.joint_map.profile == "bandai-namco"
    assert res.joint_map.index("spine2") is None  # the profile derives it; the character has no such bone
    got, want = _paths(res, motion)
    assert np.linalg.norm(got - want, axis=-1).max() < TOL_M
    assert _max_jump_deg(res.local_rotations()) < ROT_JUMP_DEG


def test_takes_through_the_t2m_joints_and_back_onto_their_own_skeleton_are_those_takes(tmp_path):
    """A Bandai Namco take on HumanML3D's 22 joints (as an edit makes it) transferred back onto its own skeleton
    is the take. Its zero pose is not a standing figure, so the rest pose is a frame of the file; the first frame
    was used, mid-step on these takes, and its lifted foot taken for the character's flat foot: the whole take
    came back 4–5 cm high (median 46 mm off on the walk to the left, 45 on the walk backwards; an audit). The
    rest is now the frame that stands on both feet, and the character's flat foot the take's own. And an edit of
    such a take written back on it (``pgr2m edit take.bvh``) is the edit there too."""
    import tarfile

    from conftest import shared_path

    from pgr2m.character import onto_take
    from pgr2m.data.motion_io import load_motion

    archive = shared_path("data", "bandai-namco", "bandai-namco-1.tar.xz")
    names = ("dataset-1_walk-left_tired_001.bvh", "dataset-1_walk-back_musical_001.bvh")
    with tarfile.open(archive) as tar:
        for x in tar:
            if x.name.endswith(names):
                (tmp_path / Path(x.name).name).write_bytes(tar.extractfile(x).read())
    for name in names:
        path = tmp_path / name
        take, t2m, ch = load_motion(path), load_motion(path, t2m=True), read_character(path)
        back = retarget(t2m, ch, config=RetargetConfig(start="motion"))                    # where the take is
        d = np.linalg.norm(back.positions - take.positions, axis=-1)                         # (T, J) metres
        assert np.median(d) < 0.002 and d.max() < 0.03, (name, np.median(d), d.max())
    # a turn's frames after the span are the take's own poses turned: written back, its legs are the edit's
    from pgr2m.pipeline.edit import edit

    path = tmp_path / names[0]
    take, t2m, ch = load_motion(path), load_motion(path, t2m=True), read_character(path)
    res = edit(t2m, "default", frames=(30, 90), instruction="turn left", cleanup=True)
    on = onto_take(res.motion, take, ch, given=t2m, take_time=res.source_time)
    legs = {"left_ankle": "Foot_L", "right_ankle": "Foot_R", "left_knee": "LowerLeg_L", "right_knee": "LowerLeg_R"}
    for t2m_name, own_name in legs.items():
        gap = np.linalg.norm(on.positions[:, ch.joint_names.index(own_name)]
                             - res.motion.positions[:, T2M.joint_names.index(t2m_name)], axis=-1)
        assert np.median(gap) < 0.005 and gap.max() < 0.03, (own_name, np.median(gap), gap.max())


def test_recipe_character_key(tmp_path):
    """A recipe job with ``character = "..."`` writes its exports on that character (and validates the path)."""
    import importlib.util

    if importlib.util.find_spec("pyrender") is None:  # looked up, not imported: importing it loads OpenGL
        pytest.skip("the recipe renders a preview: needs the render extra (pyrender)")  # before a back end is chosen
    from pgr2m.recipe import RecipeError, load_recipe, run_recipe

    write_character(make_character("unreal", pose="A"), tmp_path / "ue.glb")
    text = ('[[job]]\nname = "onchar"\nprocedural = "walk"\nseconds = 1.0\ncharacter = "ue.glb"\n'
            'outputs = ["bvh", "glb"]\n')
    (tmp_path / "r.toml").write_text(text)
    run_recipe(tmp_path / "r.toml", tmp_path / "out")
    bvh = next((tmp_path / "out" / "onchar" / "motions").glob("*.bvh")).read_text()
    assert "ROOT root" in bvh and "JOINT upperarm_twist_01_l" in bvh
    glb = next((tmp_path / "out" / "onchar" / "motions").glob("*.glb"))
    doc, _ = _glb_doc(glb)
    assert doc["asset"]["generator"] == "pgr2m retarget" and doc["meshes"][0]["name"] == "Body"
    (tmp_path / "bad.toml").write_text(text.replace("ue.glb", "missing.glb"))
    with pytest.raises(RecipeError, match="character file 'missing.glb' not found"):
        load_recipe(tmp_path / "bad.toml")
    # a broken one is found before any job runs (it was found after the job's movie, and later jobs never ran)
    (tmp_path / "broken.glb").write_bytes((tmp_path / "ue.glb").read_bytes()[:5000])
    (tmp_path / "broken.toml").write_text('[[job]]\nname = "first"\nprocedural = "walk"\nseconds = 1.0\n'
                                          'outputs = ["png"]\n' + text.replace("ue.glb", "broken.glb"))
    with pytest.raises(InputError, match="job 'onchar': its character cannot be read: .*truncated"):
        run_recipe(tmp_path / "broken.toml", tmp_path / "out2")
    assert not (tmp_path / "out2" / "first").exists()


def test_a_bvh_of_the_t2m_joints_and_a_known_rig_retarget_too(tmp_path, motion):
    # the exporter's own BVH lists the T2M joints depth first: retarget refused it ("needs HumanML3D's 22 joints"),
    # and a rig of a known import profile (here the Bandai Namco one) had to be imported first
    from pgr2m.data.motion_io import load_motion
    from pgr2m.exporters import export

    ch = read_character(write_character(make_character("mixamo", pose="T"), tmp_path / "mixamo.glb"))
    want = retarget(motion, ch).positions
    export(motion, tmp_path / "walk.bvh")
    again = load_motion(tmp_path / "walk.bvh")
    assert again.joint_names != T2M.joint_names                          # depth first
    assert np.abs(retarget(again, ch).positions - want).max() < 1e-4
    bn = ("joint_Root", "Hips", "Spine", "Chest", "Neck", "Head", "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L",
          "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
          "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R")
    src = {"Hips": "pelvis", "Spine": "spine1", "Chest": "spine3", "Neck": "neck", "Head": "head",
           "Shoulder_L": "left_collar", "UpperArm_L": "left_shoulder", "LowerArm_L": "left_elbow",
           "Hand_L": "left_wrist", "Shoulder_R": "right_collar", "UpperArm_R": "right_shoulder",
           "LowerArm_R": "right_elbow", "Hand_R": "right_wrist", "UpperLeg_L": "left_hip", "LowerLeg_L": "left_knee",
           "Foot_L": "left_ankle", "Toes_L": "left_foot", "UpperLeg_R": "right_hip", "LowerLeg_R": "right_knee",
           "Foot_R": "right_ankle", "Toes_R": "right_foot"}
    parent = {"joint_Root": None, "Hips": "joint_Root", "Spine": "Hips", "Chest": "Spine", "Neck": "Chest",
              "Head": "Neck", "UpperLeg_L": "Hips", "UpperLeg_R": "Hips"}
    for side in "LR":
        parent.update({f"Shoulder_{side}": "Chest", f"UpperArm_{side}": f"Shoulder_{side}",
                       f"LowerArm_{side}": f"UpperArm_{side}", f"Hand_{side}": f"LowerArm_{side}",
                       f"LowerLeg_{side}": f"UpperLeg_{side}", f"Foot_{side}": f"LowerLeg_{side}",
                       f"Toes_{side}": f"Foot_{side}"})
    pos = np.zeros((motion.num_frames, len(bn), 3), np.float32)
    for i, n in enumerate(bn[1:], start=1):
        pos[:, i] = motion.positions[:, T2M.joint_names.index(src[n])]
    rig = Motion(bn, tuple(-1 if parent[n] is None else bn.index(parent[n]) for n in bn), pos, motion.fps)
    res = retarget(rig, ch)
    assert res.joint_map.mapped()                                        # it ran, on the profile's T2M joints
    assert np.linalg.norm(res.positions - want, axis=-1).max() < 0.05         # the same walk


def test_a_motion_put_back_on_its_own_rig_is_that_motion(tmp_path):
    # a Bandai Namco BVH as the character and as the motion: every body joint where the file has it — the legs
    # too where they are straight (softened from 98 % of the leg throughout, a straight knee stayed 4.9 cm bent
    # and the ankle 6 mm short on a real walk); the root above the pelvis may carry the travel instead
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.character.writers import retarget_rig
    from pgr2m.cleanup import cleanup_motion
    from pgr2m.data.motion_io import load_motion, to_t2m
    from pgr2m.exporters.presets import resolve_options

    src = walk(seconds=3.0)
    legs = src.positions.astype(np.float64)
    reach = np.linalg.norm(legs[:, 7] - legs[:, 1], axis=-1) / (
        np.linalg.norm(legs[:, 4] - legs[:, 1], axis=-1) + np.linalg.norm(legs[:, 7] - legs[:, 4], axis=-1))
    assert (reach > 0.995).sum() >= 10                                  # the walk straightens its legs
    path = tmp_path / "take.bvh"
    path.write_text(bandai_namco_bvh(src.positions, fps=20))
    motion, ch = load_motion(path), read_character(path)
    t2m = retarget(to_t2m(motion, "take"), ch)                            # through the T2M joints: within 1 mm
    body = [i for i, n in enumerate(ch.joint_names) if n != "joint_Root"]
    idx = [motion.joint_names.index(ch.joint_names[i]) for i in body]
    err = np.linalg.norm(t2m.positions[:, body] - motion.positions[:, idx], axis=-1)
    assert err.max() < 1e-3, (err.max(), ch.joint_names[body[int(err.max(0).argmax())]])
    # on the file's own joints it is posed exactly: the rig the writers build (rest offsets and rotations) is it
    for take in (motion, cleanup_motion(motion).motion):                 # as read, and cleaned up
        res = retarget(take, ch)
        assert res.scale == 1.0
        world = retarget_rig(res, resolve_options(None)).world_positions()
        assert np.abs(world[:, body] - take.positions[:, body]).max() < 1e-5
    # bones of other lengths are another figure: transferred (scaled), not posed
    bigger = dataclasses.replace(motion, positions=motion.positions * np.float32(1.1))
    assert retarget(bigger, ch).scale == pytest.approx(1 / 1.1, rel=1e-3)


@pytest.mark.parametrize("start_m", [(0.0, 0.0), (0.05, -4.27), (5.3, 0.0)])
def test_a_take_that_starts_away_from_the_origin_reads_in_its_own_units_and_up_axis(tmp_path, start_m):
    # a Bandai Namco take's joint_Root stays at the origin while the Hips OFFSET places the figure where the take
    # starts (4.27 m out along Z in a real walk): that place is not the figure's extent. Read from the OFFSETs
    # with the root, 70 % of the real takes were taken for a Z-up file in millimetres
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.data.motion_io import load_motion

    src = walk(seconds=1.0, fps=30.0).positions + np.array([start_m[0], 0.0, start_m[1]], dtype=np.float32)
    path = tmp_path / "take.bvh"
    path.write_text(bandai_namco_bvh(src, fps=30.0, root="origin"))
    ch = read_character(path)
    assert (ch.up_axis, ch.meters_per_unit) == ("Y", 0.01)
    assert ch.turns is not None                                          # its own turns kept, for posing it back
    motion = load_motion(path)
    hips = ch.joint_names.index("Hips")
    np.testing.assert_allclose(ch.first_pose[hips], motion.positions[0, hips], atol=1e-5)   # metres, Y up


@pytest.mark.parametrize("mode", ["hips", "ground", "in_place"])
def test_root_motion_on_a_character_with_a_root(tmp_path, motion, mode):
    # which joint carries the travel: the pelvis, its root at rest (hips, the default; a mocap BVH's joint_Root
    # stays at the origin); the root along the floor under the pelvis, which keeps the bob (ground: Unreal's root
    # motion; before, the root carried the pelvis's whole path, the bob too); none horizontally (in_place)
    from dataclasses import replace as dc_replace

    from pgr2m.character.writers import retarget_rig
    from pgr2m.exporters.presets import resolve_options

    ch = read_character(write_character(make_character("unreal", pose="A"), tmp_path / "ue.glb"))
    res = retarget(motion, ch)
    rig = retarget_rig(res, dc_replace(resolve_options(None), root_motion=mode, fps=None))
    world = rig.world_positions()
    root, pelvis = ch.joint_names.index("root"), res.joint_map.mapped()["pelvis"]
    body = [j for j in range(ch.num_joints) if j != root]
    if mode == "in_place":
        assert np.ptp(world[:, pelvis, 0]) < 1e-9 and np.ptp(world[:, pelvis, 2]) < 1e-9
        assert np.ptp(world[:, root], axis=0).max() < 1e-9
        return
    assert np.abs(world[:, body] - res.positions[:, body]).max() < 1e-6         # the same body either way
    travel = res.positions[:, pelvis] - ch.rest_positions[pelvis]
    if mode == "hips":
        assert np.ptp(world[:, root], axis=0).max() < 1e-9 and rig.animated_translation == (pelvis,)
    else:
        np.testing.assert_allclose(world[:, root, [0, 2]] - ch.rest_positions[root, [0, 2]], travel[:, [0, 2]],
                                   atol=1e-9)
        assert np.ptp(world[:, root, 1]) < 1e-9 and rig.animated_translation == (root, pelvis)


@pytest.mark.parametrize("mode", ["hips", "ground"])
def test_glb_of_a_character_with_a_root_carries_its_root_motion(tmp_path, motion, mode):
    # the character's own glTF animated: the pelvis node's translation (and with ground the root's too), read back
    # by the spec's node evaluator: every joint where the transfer put it, the root at rest or along the floor
    from gltf_validator import assert_valid

    src = write_character(make_character("unreal", pose="A"), tmp_path / "ue.glb")
    out, res = retarget_to_file(motion, src, tmp_path / f"{mode}.glb", root_motion=mode)
    assert assert_valid(out)["issues"]["numErrors"] == 0
    doc, _, _, world = gltf_world(out)
    node_of = {doc["nodes"][n]["name"]: n for n in doc["skins"][0]["joints"]}
    names = res.character.joint_names
    pos = np.stack([world[:, node_of[n], :3, 3] for n in names], 1)
    root, pelvis = names.index("root"), res.joint_map.mapped()["pelvis"]
    body = [j for j in range(len(names)) if j != root]
    assert np.abs(pos[:, body] - res.positions[:, body]).max() < 1e-4
    if mode == "hips":
        assert np.ptp(pos[:, root], axis=0).max() < 1e-6
    else:
        travel = res.positions[:, pelvis] - res.character.rest_positions[pelvis]
        np.testing.assert_allclose(pos[:, root, [0, 2]] - pos[0, root, [0, 2]], travel[:, [0, 2]] - travel[0, [0, 2]],
                                   atol=1e-4)
        assert np.ptp(pos[:, root, 1]) < 1e-6


def test_onto_take_refuses_what_is_not_an_edit_of_that_take(tmp_path):
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.character import onto_take
    from pgr2m.data.motion_io import load_motion, to_t2m

    path = tmp_path / "take.bvh"
    path.write_text(bandai_namco_bvh(walk(seconds=2.0).positions, fps=20))
    take, ch = load_motion(path), read_character(path)
    t2m = to_t2m(take, "take")
    kept = np.ones(take.num_frames, dtype=bool)
    kept[5:15] = False
    back = onto_take(t2m, take, ch, kept, given=t2m)        # an "edit" that changed nothing: the take itself
    assert np.array_equal(back.positions[kept], take.positions[kept])
    body = [i for i, n in enumerate(ch.joint_names) if n != "joint_Root"]
    assert np.abs(back.positions[~kept][:, body] - take.positions[~kept][:, body]).max() < 1e-5
    with pytest.raises(InputError, match="own joints"):
        onto_take(t2m, t2m, ch, kept)
    with pytest.raises(InputError, match="needs 40 frames"):
        onto_take(t2m, take, ch, kept[:10])


def _head_turned_take(tmp_path, degrees):
    """Write the tool's own BVH of a walk (posed by its rotations, as a mocap file is) with the head turned about
    its own vertical by ``degrees(frame)`` more: a turn no joint position shows. Returns its path."""
    from pgr2m.data.bvh import read_bvh
    from pgr2m.exporters import export

    plain = export(walk(seconds=2.0), tmp_path / "plain.bvh")
    top, rows = plain.read_text().split("Frame Time:")
    col = 0
    for j in read_bvh(plain).joints:
        if j.name == "head":
            head_y = col + j.channels.index("Yrotation")
        col += len(j.channels)
    lines = rows.split("\n")
    body = [[float(v) for v in ln.split()] for ln in lines[1:] if ln.strip()]
    for f, row in enumerate(body):
        row[head_y] += degrees(f)
    take = tmp_path / "take.bvh"
    take.write_text(top + "Frame Time:" + lines[0] + "\n" + "\n".join(" ".join(f"{v:.6f}" for v in r) for r in body)
                    + "\n")
    return take


def test_a_take_written_back_keeps_its_own_turns(tmp_path):
    # a BVH posed by its rotations (as a mocap file is; the tool's own export), its head turned 40° about its own
    # vertical: neither that turn nor any joint's twist shows in the joints' positions, and the take written back
    # onto its own file turns every joint as the file does (before, the head was turned as the neck: 40° off)
    from pgr2m.character.writers import retarget_to_file
    from pgr2m.data.bvh import read_bvh
    from pgr2m.data.motion_io import load_motion
    from pgr2m.geometry.kinematics_np import forward_kinematics_np

    take = _head_turned_take(tmp_path, lambda f: 40.0)
    out = tmp_path / "back.bvh"
    retarget_to_file(load_motion(take), take, out)
    a, b = read_bvh(take), read_bvh(out)
    assert b.joint_names == a.joint_names
    wa = forward_kinematics_np(*a.local_transforms(), a.parents)[1]
    wb = forward_kinematics_np(*b.local_transforms(), b.parents)[1]
    off = np.degrees(2 * np.arccos(np.clip(np.abs((wa * wb).sum(-1)), 0.0, 1.0)))        # (T, J)
    assert off.max() < 0.01, (off.max(), a.joint_names[int(off.max(0).argmax())])
    assert np.abs(a.world_positions() - b.world_positions()).max() < 1e-5


def test_an_edit_that_re_timed_a_take_is_the_take_at_the_frames_it_shows(tmp_path):
    # "walk faster" replays a take faster over its span, then goes on from the frame it reached: those frames are
    # the take's own, exactly — their joints and every turn, the head's too, which no position shows (here it
    # turns back and forth over the take). Posed frame by frame instead, they had the head turns of other frames
    from pgr2m.character import onto_take
    from pgr2m.character.own_pose import _t2m_at
    from pgr2m.character.writers import write_on_own_file
    from pgr2m.data.bvh import read_bvh
    from pgr2m.data.motion_io import load_motion
    from pgr2m.geometry.kinematics_np import forward_kinematics_np

    take_path = _head_turned_take(tmp_path, lambda f: 40.0 * np.sin(f / 3.0))
    take, ch = load_motion(take_path), read_character(take_path)
    t = take.num_frames
    tau = np.concatenate([np.arange(10.0), 10.0 + 1.5 * np.arange(10), np.minimum(25.0 + np.arange(t - 20), t - 1)])
    edited = dataclasses.replace(take, positions=_t2m_at(take, tau).astype(np.float32))   # the re-timed take
    back = onto_take(edited, take, ch, given=take, take_time=tau)
    whole = tau == np.floor(tau)
    assert back.metadata["on_take"]["kept_frames"] == int(whole.sum())
    assert np.array_equal(back.positions[whole], take.positions[tau[whole].astype(int)])
    out = write_on_own_file(back, ch, tmp_path / "back.bvh")
    a, b = read_bvh(take_path), read_bvh(out)
    wa = forward_kinematics_np(*a.local_transforms(), a.parents)[1]
    wb = forward_kinematics_np(*b.local_transforms(), b.parents)[1]
    off = np.degrees(2 * np.arccos(np.clip(np.abs((wa[tau[whole].astype(int)] * wb[whole]).sum(-1)), 0.0, 1.0)))
    assert off.max() < 0.01, (off.max(), a.joint_names[int(off.max(0).argmax())])
    head = a.joint_names.index("head")
    la, lb = a.local_transforms()[0][:, head], b.local_transforms()[0][:, head]
    lo = np.floor(tau[~whole]).astype(int)
    near = np.minimum(np.abs((lb[~whole] * la[lo]).sum(-1)), np.abs((lb[~whole] * la[lo + 1]).sum(-1)))
    assert np.degrees(2 * np.arccos(np.clip(near, 0.0, 1.0))).max() < 15.0      # between the two frames it shows
    # the frames past the span, posed by their own index, had other frames' head turns
    plain_back = onto_take(edited, take, ch, given=take)
    assert plain_back.metadata["on_take"]["kept_frames"] == int((tau == np.arange(t)).sum())
    wc = forward_kinematics_np(*read_bvh(write_on_own_file(plain_back, ch, tmp_path / "plain_back.bvh"))
                               .local_transforms(), a.parents)[1]
    off = np.degrees(2 * np.arccos(np.clip(np.abs((wa[tau[whole].astype(int)] * wc[whole]).sum(-1)), 0.0, 1.0)))
    assert off[:, head].max() > 20.0


def test_a_take_s_first_frame_as_the_rest_pose_faces_forward(tmp_path):
    # a mocap file whose zero pose is no figure (Bandai Namco's OFFSETs lie along each bone's own X) is bound in
    # a frame of its own that stands on both feet (its first, if that does), which faces wherever the take was:
    # it is turned about the pelvis to face +Z, and left where it stands (moved straight over the root joint,
    # Blender's FBX importer connected the hips to it and dropped the root motion) — the motion written is the same
    import re

    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.data.bvh import read_bvh
    from pgr2m.geometry.kinematics_np import rest_positions
    from pgr2m.pipeline.locomotion import turn_y

    src = walk(seconds=1.0, fps=30.0).positions.astype(np.float64)
    placed = turn_y(src, np.full(src.shape[0], np.radians(60.0))) + np.array([1.0, 0.0, 5.3])
    text = bandai_namco_bvh(placed.astype(np.float32), fps=30.0, root="origin")

    def along_x(m):                                  # each OFFSET along its bone's own X, as the real files
        x, y, z = (float(v) for v in m.group(2).split())
        return f"{m.group(1)}OFFSET {np.sqrt(x * x + y * y + z * z):.6f} 0 0"

    head, motion = text.split("MOTION")
    head = re.sub(r"(\s*)OFFSET ([-\d. ]+)", lambda m: along_x(m) if "." in m.group(2) else m.group(0), head)
    take = tmp_path / "take.bvh"
    take.write_text(head + "MOTION" + motion)
    ch = read_character(take)
    assert (ch.up_axis, ch.meters_per_unit) == ("Y", 0.01)
    out = tmp_path / "on_take.bvh"
    _, res = retarget_to_file(walk(seconds=1.0), take, out)
    back = read_bvh(out)
    names = [j.name for j in back.joints]
    rest = rest_positions(np.array([j.offset for j in back.joints], dtype=np.float64), back.parents)
    hips, left, right = (names.index(n) for n in ("Hips", "UpperLeg_L", "UpperLeg_R"))
    stood = np.linalg.norm(placed[:, 0, [0, 2]] - rest[hips, [0, 2]], axis=-1)
    assert stood.min() < 1e-3, stood.min()                                      # where one of its frames stood
    across = rest[left] - rest[right]
    assert across[0] > 0.1 and abs(across[2]) < 1e-6                            # facing +Z: the left hip on +X
    body = [i for i, n in enumerate(names) if n != "joint_Root"]
    np.testing.assert_allclose(back.world_positions()[:, body], res.positions[:, body], atol=1e-5)


def test_export_of_a_take_onto_its_own_file_keeps_its_units(tmp_path, capsys):
    # `export take.bvh back.bvh --character take.bvh` wrote the take back in metres (its OFFSETs a hundredth of the
    # file's); as `cleanup --out` and `edit take.bvh` do, it keeps the file's own units and up axis unless asked
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.cli import main
    from pgr2m.data.bvh import read_bvh

    take = tmp_path / "take.bvh"
    take.write_text(bandai_namco_bvh(walk(seconds=1.0).positions, fps=20, root="origin"))
    assert main(["export", str(take), str(tmp_path / "back.bvh"), "--character", str(take)]) == 0
    assert "cm, Y up" in capsys.readouterr().out
    a, b = read_bvh(take), read_bvh(tmp_path / "back.bvh")
    np.testing.assert_allclose([j.offset for j in b.joints], [j.offset for j in a.joints], atol=1e-4)
    np.testing.assert_allclose(b.world_positions()[:, 1:], a.world_positions()[:, 1:], atol=1e-3)   # cm
    assert main(["export", str(take), str(tmp_path / "m.bvh"), "--character", str(take), "--units", "m"]) == 0
    assert read_bvh(tmp_path / "m.bvh").joints[1].offset[1] == pytest.approx(a.joints[1].offset[1] / 100, abs=1e-5)
    # `retarget take.bvh --to take.bvh` the same (it put the take on HumanML3D's joints first and transferred it:
    # metres, the OFFSETs rewritten, joints 9 mm off, and it started at the origin instead of where the file has it)
    assert main(["retarget", str(take), "--to", str(take), "--out", str(tmp_path / "r.bvh")]) == 0
    assert "cm, Y up" in capsys.readouterr().out
    r = read_bvh(tmp_path / "r.bvh")
    np.testing.assert_allclose([j.offset for j in r.joints], [j.offset for j in a.joints], atol=1e-4)
    np.testing.assert_allclose(r.world_positions()[:, 1:], a.world_positions()[:, 1:], atol=1e-3)


def test_a_damaged_or_hostile_gltf_character_is_refused(tmp_path):
    """A .gltf whose buffer uri points outside its folder was read and embedded in the output (an audit:
    ../../etc/passwd); a truncated GLB, a buffer view past the data, a NaN node transform or a node cycle were
    read as they were and written into a corrupt output. Each is one clear error now."""
    import base64

    from pgr2m.character.skeleton import parse_glb

    src = write_character(make_character("mixamo"), tmp_path / "m.glb")
    raw = src.read_bytes()
    doc, binary = parse_glb(raw, "m.glb")

    def gltf(d, name):
        p = tmp_path / name
        p.write_text(json.dumps(d))
        return p

    inline = {**doc, "buffers": [{"byteLength": len(binary),
                                  "uri": "data:application/octet-stream;base64," + base64.b64encode(binary).decode()}]}
    assert read_character(gltf(inline, "ok.gltf")).num_joints == read_character(src).num_joints
    (tmp_path / "sub").mkdir()
    cases = {
        "outside": ({**doc, "buffers": [{"byteLength": 10, "uri": "../../../../etc/passwd"}]}, "outside the glTF"),
        "absolute": ({**doc, "buffers": [{"byteLength": 10, "uri": "/dev/zero"}]}, "outside the glTF"),
        "nan": ({**inline, "nodes": [{**n, "translation": [float("nan"), 0, 0]} if i == 3 else n
                                      for i, n in enumerate(doc["nodes"])]}, "finite numbers"),
        "cycle": ({**inline, "nodes": [{**n, "children": [0]} if i == 1 else n
                                        for i, n in enumerate(doc["nodes"])]}, "cycle|more than one parent"),
        "view": ({**inline, "bufferViews": [{**v, "byteLength": 10 ** 7} for v in doc["bufferViews"]]},
                 "outside the file"),
    }
    for name, (d, msg) in cases.items():
        with pytest.raises(InputError, match=msg):
            read_character(gltf(d, f"{name}.gltf"))
    (tmp_path / "trunc.glb").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(InputError, match="truncated"):
        read_character(tmp_path / "trunc.glb")
    # a link beside it to a file elsewhere took the file in (an audit: a secret after the mesh data); a device or
    # a pipe named .glb was read without end, or hung
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "buf.bin").write_bytes(binary + b"TOP-SECRET")
    (tmp_path / "sub" / "buf.bin").symlink_to(tmp_path / "elsewhere" / "buf.bin")
    (tmp_path / "sub" / "linked.gltf").write_text(json.dumps({**doc, "buffers": [{"byteLength": len(binary),
                                                                                   "uri": "buf.bin"}]}))
    with pytest.raises(InputError, match="a link to a file outside the glTF's folder"):
        read_character(tmp_path / "sub" / "linked.gltf")
    (tmp_path / "zero.glb").symlink_to("/dev/zero")
    os.mkfifo(tmp_path / "pipe.bvh")
    for name in ("zero.glb", "pipe.bvh"):
        with pytest.raises(InputError, match="not a regular file"):
            read_character(tmp_path / name)


def test_a_gltf_characters_textures_in_files_beside_it_travel_in_the_output(tmp_path, motion, caplog):
    """A .gltf's texture is a file beside it: the output, written elsewhere, kept the reference and lost the texture
    (only a warning). The PNG is now in the output's own data, byte for byte, and the GLB validates; a texture
    that cannot be read is said, and the rest written."""
    import base64
    import struct

    from gltf_validator import khronos_report

    from pgr2m.character.skeleton import parse_glb

    src = write_character(make_character("mixamo"), tmp_path / "m.glb")
    doc, binary = parse_glb(src.read_bytes(), "m.glb")
    png = (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x02\x00\x00\x00\x90wS\xde"
           b"\x00\x00\x00\x0cIDATx\x9cc\xf8\xcf\xc0\x00\x00\x03\x01\x01\x00\xc9\xfe\x92\xef\x00\x00\x00\x00IEND"
           b"\xaeB`\x82")                                               # a 1×1 red PNG
    (tmp_path / "chars").mkdir()
    (tmp_path / "chars" / "skin.png").write_bytes(png)
    textured = {**doc, "buffers": [{"byteLength": len(binary), "uri": "data:application/octet-stream;base64,"
                                    + base64.b64encode(binary).decode()}],
                "images": [{"uri": "skin.png"}, {"uri": "gone.png"}], "samplers": [{}],
                "textures": [{"source": 0, "sampler": 0}, {"source": 1, "sampler": 0}],
                "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}},
                               "emissiveTexture": {"index": 1}}]}
    for mesh in textured["meshes"]:
        for prim in mesh["primitives"]:
            prim["material"] = 0
    (tmp_path / "chars" / "hero.gltf").write_text(json.dumps(textured))
    (tmp_path / "out").mkdir()
    with caplog.at_level("WARNING"):
        out, _ = retarget_to_file(motion, tmp_path / "chars" / "hero.gltf", tmp_path / "out" / "hero_walk.glb")
    assert "texture 1 ('gone.png') is not carried" in caplog.text
    data = out.read_bytes()
    (jlen,) = struct.unpack_from("<I", data, 12)
    got = json.loads(data[20:20 + jlen])
    img = got["images"][0]
    assert "uri" not in img and img["mimeType"] == "image/png"
    view = got["bufferViews"][img["bufferView"]]
    bin_start = 20 + jlen + 8
    assert data[bin_start + view["byteOffset"]: bin_start + view["byteOffset"] + view["byteLength"]] == png
    errors = [m for m in khronos_report(out)["issues"]["messages"] if m["severity"] == 0]
    # what stays: the unreadable texture's reference, and this test's mesh having no texture coordinates
    assert {m["code"] for m in errors} <= {"IO_ERROR", "MESH_PRIMITIVE_TOO_FEW_TEXCOORDS"}, errors
    assert [m["pointer"] for m in errors if m["code"] == "IO_ERROR"] == ["/images/1/uri"], errors

    # a damaged document's materials, textures and images went on into an output that was not valid glTF: now
    # refused, naming the pointer, before anything is written
    one = {**textured, "images": [{"uri": "skin.png"}], "textures": [{"source": 0, "sampler": 0}],
           "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]}
    b64 = "data:image/png;base64,"
    broken = {
        "texture index": ({**one, "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 3}}}]},
                          "/materials/0/pbrMetallicRoughness/baseColorTexture/index is 3; expected a texture index"),
        "image index": ({**one, "textures": [{"source": 5}]}, "/textures/0/source is 5; expected an image index"),
        "sampler index": ({**one, "textures": [{"source": 0, "sampler": 2}]}, "/textures/0/sampler is 2"),
        "material index": ({**one, "meshes": [{**textured["meshes"][0], "primitives": [
            {**textured["meshes"][0]["primitives"][0], "material": 7}]}]}, "/meshes/0/primitives/0/material is 7"),
        "not base64": ({**one, "images": [{"uri": b64 + "@@@not base64@@@"}]}, "not base64 data"),
        "not an image": ({**one, "images": [{"uri": b64 + base64.b64encode(b"GIF89a, not a PNG").decode()}]},
                         "not an image"),
        "view, no mime": ({**one, "images": [{"bufferView": 0}]}, "needs a bufferView index of the file and a "
                          "mimeType"),
        "no source": ({**one, "images": [{"name": "nothing"}]}, "has neither a uri nor a bufferView"),
    }
    for name, (d, msg) in broken.items():
        (tmp_path / "chars" / "bad.gltf").write_text(json.dumps(d))
        target = tmp_path / "out" / f"bad_{len(name)}.glb"
        with pytest.raises(InputError, match=re.escape(msg)):
            retarget_to_file(motion, tmp_path / "chars" / "bad.gltf", target)
        assert not target.exists(), name
    (tmp_path / "chars" / "inline.gltf").write_text(json.dumps(
        {**one, "images": [{"uri": b64 + base64.b64encode(png).decode()}]}))      # inline PNG data: fine
    out2, _ = retarget_to_file(motion, tmp_path / "chars" / "inline.gltf", tmp_path / "out" / "inline.glb")
    errors = [m for m in khronos_report(out2)["issues"]["messages"] if m["severity"] == 0]
    assert {m["code"] for m in errors} <= {"MESH_PRIMITIVE_TOO_FEW_TEXCOORDS"}, errors
