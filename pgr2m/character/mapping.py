"""Which character joint plays which of HumanML3D's 22 joints: built-in profiles, name matching, a user map.

``map_joints(character, user_map=None) -> JointMap``:

1. every built-in profile of :mod:`pgr2m.data.retarget` (Bandai Namco, CMU, Mixamo, Unreal mannequin, SMPL) is
   tried; the one naming most of the character's joints is used (names match case-insensitively, without a
   namespace such as ``mixamorig:`` or a prefix such as ``m_avg_``);
2. joints it leaves open are matched by name: a side (``Left``/``L_``/``_l``/``.L`` …) and a body-part word
   (``thigh``/``upleg``, ``calf``/``shin``, ``forearm``, ``clavicle`` …); twist, roll, finger, end and helper bones
   are never matched;
3. a user map (JSON ``{"joints": {"left_knee": "Knee.L", "spine2": null, …}}``) overrides both.

Joints not in the map (fingers, twist bones, props, extra spine joints) keep their rest pose relative to their
parent. The spine joints, the neck, the collars and the toes may be missing; the pelvis, both hips, knees,
ankles, shoulders, elbows and wrists, and the neck or head, are needed: without them map_joints raises an
InputError listing what is missing and how to map it.
"""

from __future__ import annotations

import logging
import os
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from pgr2m.character.skeleton import Character
from pgr2m.data.retarget import PROFILES
from pgr2m.errors import InputError
from pgr2m.files import read_json
from pgr2m.geometry.skeleton import T2M

__all__ = ["JointMap", "map_joints", "REQUIRED", "OPTIONAL", "load_user_map"]

log = logging.getLogger(__name__)

REQUIRED = (
    "pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
)  # fmt: skip
OPTIONAL = tuple(n for n in T2M.joint_names if n not in REQUIRED)

_SKIP = re.compile(
    r"twist|roll|end|nub|tip|finger|thumb|index|middle|ring|pinky|little|ik|pole|target|helper|prop|weapon|"
    r"socket|attach|corrective|bend|eye|jaw|toes?_?[1-9]|toes?_?0\d|metacarpal|breast|hair|tail"
)  # a foot's single toe bone may be numbered 0 (3ds Max Biped's "Toe0"); Toe1, Toe01 … are separate toes
# a rig's own prefix before the body-part name: SMPL's m_avg_, 3ds Max Biped's Bip01 / Bip001 (also under
# ValveBiped.), Maya HumanIK's Character1_, VRoid/VRM's J_Bip_, Reallusion's CC_Base_, Rigify's DEF- / MCH-
_PREFIX = re.compile(r"^(valvebiped\.)?(m_avg_|f_avg_|bip\d+[_ ]?|def[-_]|mch[-_]|character\d*_|j_bip_|cc_base_)",
                     re.IGNORECASE)
# and after it: Maya-style joint suffixes (Hip_L_jnt, l_thigh_jnt, spine_01_joint, …_bind, …_bn)
_SUFFIX = re.compile(r"[_.\-]?(jnt|joint|bind|bn|bone|drv)$", re.IGNORECASE)
# body-part word (name with side and separators removed, lower case) → T2M joint (without side)
_PART = (
    (("upleg", "thigh", "upperleg", "hip"), "hip"),
    (("calf", "shin", "lowerleg", "knee", "leg"), "knee"),
    (("foot", "ankle"), "ankle"),
    (("toebase", "toe", "toes", "ball"), "foot"),
    (("clavicle", "collar", "collarbone", "scapula"), "collar"),
    (("upperarm", "uparm", "arm"), "shoulder"),
    (("forearm", "lowerarm", "elbow"), "elbow"),
    (("hand", "wrist"), "wrist"),
)


@dataclass(frozen=True)
class JointMap:
    """T2M joint name → character joint index (None: not on this character), and how the map was made."""

    joints: dict[str, int | None]
    profile: str  # the built-in profile used, "names" (name matching only) or with "+user"

    def index(self, t2m_name: str) -> int | None:
        """Return the character joint of T2M joint ``t2m_name`` (None: not on this character)."""
        return self.joints.get(t2m_name)

    def mapped(self) -> dict[str, int]:
        """Return the T2M joints that have a character joint, with its index."""
        return {k: v for k, v in self.joints.items() if v is not None}


def _bare(name: str) -> str:
    """Return the name without a namespace (``mixamorig:``, ``rig|``) and a rig's own prefix and joint suffix."""
    base = name.split(":")[-1].split("|")[-1]
    return _SUFFIX.sub("", _PREFIX.sub("", base)) or base


def _norm(name: str) -> str:
    return _bare(name).lower()


def _side_and_part(name: str) -> tuple[str | None, str]:
    """('left'|'right'|None, the name without its side marker and separators, lower case)."""
    tokens = [t for t in re.split(r"[_.\-\s]+|(?<=[a-z])(?=[A-Z])", _bare(name)) if t]
    side = None
    rest = []
    for t in tokens:
        low = t.lower()
        if side is None and low in ("l", "left"):
            side = "left"
        elif side is None and low in ("r", "right"):
            side = "right"
        elif low in ("c", "m", "x", "center", "centre", "mid") and side is None and len(tokens) > 1:
            continue                                    # a centre marker (VRoid's J_Bip_C_Hips, Auto-Rig Pro's neck.x)
        elif low == "stretch" and len(tokens) > 1:
            continue                                    # Auto-Rig Pro's deforming limb bones (thigh_stretch.l)
        else:
            rest.append(low)
    if side is None:  # glued: LeftArm / armleft
        low = "".join(tokens).lower()
        for word in ("left", "right"):
            if low.startswith(word) or low.endswith(word):
                side = word
                rest = [low[len(word) :] if low.startswith(word) else low[: -len(word)]]
                break
    return side, "".join(rest)


def _depth(ch: Character, j: int) -> int:
    d = 0
    while ch.parents[j] >= 0:
        j = ch.parents[j]
        d += 1
    return d


def _by_profiles(ch: Character) -> tuple[str, dict[str, int]]:
    lookup = {_norm(n): i for i, n in enumerate(ch.joint_names)}
    best_name, best = "", {}
    for pname, prof in PROFILES.items():
        got = {}
        for t2m, src in prof.joints.items():
            if src.b is not None:  # derived joints (lerp) have no character bone
                continue
            i = lookup.get(_norm(src.a))
            if i is not None:
                got[t2m] = i
        if len(got) > len(best):
            best_name, best = pname, got
    return best_name, best


def _by_names(ch: Character) -> dict[str, int]:
    cand: dict[str, list[int]] = {}
    spine: list[int] = []
    roots: list[int] = []             # "root": the pelvis only where the thighs hang from it (Auto-Rig Pro's root.x)
    for i, name in enumerate(ch.joint_names):
        side, part = _side_and_part(name)
        neck = re.fullmatch(r"neck(twist)?\d*", part)        # Reallusion's neck is CC_Base_NeckTwist01
        if _SKIP.search(part) and part not in ("hip", "hips") and not neck:
            continue
        if side is None:
            if part in ("hips", "pelvis", "hip"):
                cand.setdefault("pelvis", []).append(i)
            elif re.fullmatch(r"(spine|chest|upperchest|torso|abdomen|waist)\d*", part):
                spine.append(i)
            elif neck:
                cand.setdefault("neck", []).append(i)
            elif re.fullmatch(r"head\d*", part):
                cand.setdefault("head", []).append(i)
            elif part == "root":
                roots.append(i)
            continue
        part = part.rstrip("0123456789")
        for words, t2m in _PART:
            if part in words:
                cand.setdefault(f"{side}_{t2m}", []).append(i)
                break
        else:
            if part == "shoulder":
                cand.setdefault(f"{side}_shoulderword", []).append(i)
    out = {k: min(v, key=lambda i: _depth(ch, i)) for k, v in cand.items() if not k.endswith("shoulderword")}
    for side in ("left", "right"):  # "Shoulder": the collar when an upper-arm bone exists, else the upper arm
        words = cand.get(f"{side}_shoulderword")
        if words:
            slot = f"{side}_collar" if f"{side}_shoulder" in out else f"{side}_shoulder"
            out.setdefault(slot, min(words, key=lambda i: _depth(ch, i)))
    for side in ("left", "right"):     # one numbered toe bone under the foot is its toes (Auto-Rig Pro's toes_01.l)
        a = out.get(f"{side}_ankle")
        if a is not None and f"{side}_foot" not in out:
            toes = [c for c in ch.children(a) if re.fullmatch(r"toes?\d+", _side_and_part(ch.joint_names[c])[1])]
            if len(toes) == 1:
                out[f"{side}_foot"] = toes[0]
    spine.sort(key=lambda i: _depth(ch, i))
    spine = _trunk_by_shape(ch, out, spine, roots)
    slots = {1: ("spine1",), 2: ("spine1", "spine3")}.get(len(spine), ("spine1", "spine2", "spine3"))
    picks = [spine[0], spine[len(spine) // 2], spine[-1]] if len(spine) >= 3 else spine
    for slot, i in zip(slots, picks, strict=False):
        out[slot] = i
    return out


def _trunk_by_shape(ch: Character, out: dict[str, int], spine: list[int], roots: list[int] = ()) -> list[int]:
    """Where a rig names its trunk by one word (Rigify's DEF-spine … DEF-spine.006), find it by the tree.

    No pelvis by name: the spine joint the thighs hang from is the pelvis. No neck or head by name: the spine
    joints above the one the collars (or upper arms) hang from are the neck (the first) and the head (the last).
    Fills ``out``; returns the spine joints left between the pelvis and the shoulders, parents first."""
    def below(j: int, a: int) -> bool:
        return a in ch.ancestors(j)

    hips = [out.get(f"{s}_hip") for s in ("left", "right")]
    if "pelvis" not in out and None not in hips:
        trunk = sorted([*roots, *spine], key=lambda i: _depth(ch, i))
        under = [i for i in trunk if all(below(h, i) for h in hips)]
        if under:
            out["pelvis"] = under[-1]                          # the deepest joint above both thighs
            spine = [i for i in spine if i != out["pelvis"]]
    arms = [out.get(f"{s}_collar", out.get(f"{s}_shoulder")) for s in ("left", "right")]
    if "neck" not in out and "head" not in out and None not in arms:
        chest = [i for i in spine if all(below(a, i) for a in arms)]
        if chest:
            top = [i for i in spine if below(i, chest[-1])]
            if top:
                out["neck"] = top[0]
                if len(top) > 1:
                    out["head"] = top[-1]
            spine = [i for i in spine if i not in top]
    return spine


def load_user_map(spec: str | os.PathLike | dict[str, Any]) -> dict[str, str | None]:
    """Read a user map: a dict or a JSON file ``{"joints": {T2M name: character joint name or null}}``."""
    if isinstance(spec, dict):
        data = spec
    else:
        data = read_json(spec, "a joint map .json file")
    joints = data.get("joints") if isinstance(data, dict) else None
    if not isinstance(joints, dict):
        raise InputError('a joint map is {"joints": {"left_knee": "MyKnee_L", ...}} (T2M joint → character joint)')
    unknown = [k for k in joints if k not in T2M.joint_names]
    if unknown:
        raise InputError(f"joint map: unknown T2M joints {unknown}; the names are {', '.join(T2M.joint_names)}")
    return {k: (None if v is None else str(v)) for k, v in joints.items()}


def map_joints(ch: Character, user_map: str | os.PathLike | dict[str, Any] | None = None) -> JointMap:
    """Map T2M joints onto ``ch`` (see the module docstring); InputError when needed joints are missing."""
    profile, joints = _by_profiles(ch)
    names = _by_names(ch)
    if len(joints) < len(REQUIRED):  # no profile fits: name matching decides
        profile = "names"
        joints = {}
    for k, v in names.items():
        if k not in joints and v not in joints.values():
            joints[k] = v
    out: dict[str, int | None] = {n: joints.get(n) for n in T2M.joint_names}
    given: set[str] = set()
    if user_map is not None:
        profile += "+user"
        for k, v in load_user_map(user_map).items():
            given.add(k)
            if v is None:
                out[k] = None
            elif v in ch.joint_names:
                out[k] = ch.joint_names.index(v)
            else:
                raise InputError(f"joint map: {k!r} → {v!r}, but the character has no joint {v!r} "
                                 f"(it has: {', '.join(ch.joint_names[:40])}{' …' if ch.num_joints > 40 else ''})")
        taken = {out[k] for k in given if out[k] is not None}
        for k in T2M.joint_names:             # a joint the user gave one T2M joint is no other's by guess
            if k not in given and out[k] in taken:
                out[k] = None
    clash = _tree_clash(ch, out)
    if clash is not None:
        name, parent = clash
        raise InputError(
            f"joint map: {name} → {ch.joint_names[out[name]]!r} is not below {parent} → "
            f"{ch.joint_names[out[parent]]!r} in the character's skeleton; fix the map (--map FILE)"
        )
    mirrored = _mirrored(ch, out)
    if mirrored is not None:
        raise InputError(
            f"joint map: the joints mapped as left ({mirrored}) are on the character's right side, judged by "
            "where its feet point: left and right are swapped (the character's own left, not the screen's); "
            "fix the map (--map FILE)"
        )
    missing = [n for n in REQUIRED if out[n] is None]
    if out["neck"] is None and out["head"] is None:
        missing.append("neck or head")
    if missing:
        raise InputError(
            f"character {ch.name!r} is not a humanoid pgr2m can map: no joint found for {', '.join(missing)} "
            f"(its joints: {', '.join(ch.joint_names[:40])}{' …' if ch.num_joints > 40 else ''}); map them in a "
            'JSON file {"joints": {"left_knee": "<its knee joint>", ...}} and pass it with --map FILE'
        )
    for said in _odd_limbs(ch, out):
        log.warning("joint map: %s", said)
    log.info("joint map (%s): %s", profile, ", ".join(f"{k} → {ch.joint_names[v]}" for k, v in out.items()
                                                     if v is not None))
    return JointMap(out, profile)


#: a limb's lower bone longer than this × its upper bone is said to look mapped one joint too far
ODD_LIMB_RATIO = 1.5


def _odd_limbs(ch: Character, joints: dict[str, int | None]) -> list[str]:
    """Say where a limb's lower bone (elbow → wrist, knee → ankle) is much longer than its upper bone.

    A map that names a finger as the wrist passes every check of the tree (the finger is below the elbow) and
    the arm then reaches through the hand (an audit); forearms and shins are about as long as the bone above."""
    pos = np.asarray(ch.rest_positions, dtype=np.float64)
    out = []
    words = {t2m: ws for ws, t2m in _PART}
    for name, j in joints.items():      # a bone between it and its parent's joint is named as it is: skipped
        side, _, part = name.partition("_")
        p = T2M.parents[T2M.joint_names.index(name)]
        if j is None or part not in words or side not in ("left", "right") or p < 0:
            continue
        top = joints[T2M.joint_names[p]]
        k = ch.parents[j]
        while k >= 0 and k != top:
            s, bare = _side_and_part(ch.joint_names[k])
            if s == side and bare.rstrip("0123456789") in words[part]:
                out.append(f"{name} → {ch.joint_names[j]!r} is below {ch.joint_names[k]!r}, which is named as "
                           f"the {part} is: is that the {part}? (else fix the map, --map FILE)")
                break
            k = ch.parents[k]
    for side in ("left", "right"):
        for top, mid, end in (("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle")):
            a, b, c = (joints[f"{side}_{n}"] for n in (top, mid, end))
            if a is None or b is None or c is None:
                continue
            upper, lower = np.linalg.norm(pos[b] - pos[a]), np.linalg.norm(pos[c] - pos[b])
            if upper > 1e-6 and lower > ODD_LIMB_RATIO * upper:
                out.append(f"{side}_{end} → {ch.joint_names[c]!r} is {lower / upper:.1f}× as far from the "
                           f"{mid} as the {mid} from the {top}: is it the {end}? (else fix the map, --map FILE)")
    return out


#: a pair's left joint this far (× the pair's width) to the character's right counts as mirrored
MIRROR_SHARE = 0.2


def _mirrored(ch: Character, joints: dict[str, int | None]) -> str | None:
    """Return the left joints of a map whose hips and shoulders are both mirrored (None: not, or unknown).

    The character's forward is where its feet point at rest (ankle → toe, along the floor; a swap of every left
    joint with its right keeps that); its left is then up × forward (Y up). Unknown without both feet."""
    pos = np.asarray(ch.rest_positions, dtype=np.float64)
    feet = [(joints[f"{s}_ankle"], joints[f"{s}_foot"]) for s in ("left", "right")]
    if any(a is None or f is None for a, f in feet):
        return None
    forward = sum(pos[f] - pos[a] for a, f in feet) * np.array([1.0, 0.0, 1.0])
    if np.linalg.norm(forward) < 1e-3:
        return None
    left_axis = np.cross([0.0, 1.0, 0.0], forward / np.linalg.norm(forward))
    flipped = []
    for pair in ("hip", "shoulder"):
        lj, rj = joints[f"left_{pair}"], joints[f"right_{pair}"]
        if lj is None or rj is None:
            return None
        d = pos[lj] - pos[rj]
        side = float(d @ left_axis)
        if side >= -MIRROR_SHARE * np.linalg.norm(d):
            return None
        flipped.append(f"left_{pair} → {ch.joint_names[lj]!r}")
    return ", ".join(flipped)


def _tree_clash(ch: Character, joints: dict[str, int | None]) -> tuple[str, str] | None:
    """Return the first mapped joint not below the joint of its T2M parent, with that parent (None: none).

    (Catches swapped or wrong maps.)"""
    par = T2M.parents
    for k, name in enumerate(T2M.joint_names):
        c = joints[name]
        p = par[k]
        while p >= 0 and joints[T2M.joint_names[p]] is None:
            p = par[p]
        if c is None or p < 0:
            continue
        a = joints[T2M.joint_names[p]]
        j = ch.parents[c]
        while j >= 0 and j != a:
            j = ch.parents[j]
        if j != a:
            return name, T2M.joint_names[p]
    return None
