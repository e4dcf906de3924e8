"""Retargeting imported skeletons onto HumanML3D's 22 joints through named joint maps (profiles).

A profile maps every T2M joint to a source joint name, or to a point between two source joints
(``{"lerp": ["Spine", "Chest", 0.5]}``), and states the source's up axis and units. Built-in profiles cover the
Bandai Namco Research datasets, the CMU (cgspeed) BVH conversion, Mixamo, the Unreal mannequin and SMPL; users
give their own as JSON::

    {"name": "my-rig", "up_axis": "Y", "metres_per_unit": 0.01,
     "joints": {"pelvis": "Hips", "spine2": {"lerp": ["Spine", "Chest", 0.5]}, ...}}

``metres_per_unit`` may be omitted (guessed from the figure's height). Source names match exactly first, then
case-insensitively after dropping a namespace prefix such as ``mixamorig:``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pgr2m.data.bvh import guess_scale_to_metres
from pgr2m.errors import InputError
from pgr2m.files import read_json
from pgr2m.geometry.skeleton import T2M
from pgr2m.motion import resample_positions as resample

__all__ = ["JointSource", "RetargetProfile", "PROFILES", "load_profile", "profile_matches", "retarget_positions",
           "resample"]


@dataclass(frozen=True)
class JointSource:
    """A T2M joint taken from source joint ``a``, or from ``a + t · (b − a)``."""

    a: str
    b: str | None = None
    t: float = 0.0


@dataclass(frozen=True)
class RetargetProfile:
    """How a source skeleton's joints give the 22 T2M joints, its up axis and its units."""

    name: str
    joints: dict[str, JointSource]  # T2M joint name → source
    up_axis: str = "Y"  # "Y" or "Z"
    metres_per_unit: float | None = None  # None: guess from the height

    def __post_init__(self) -> None:
        missing = [n for n in T2M.joint_names if n not in self.joints]
        unknown = [n for n in self.joints if n not in T2M.joint_names]
        if missing or unknown:
            raise InputError(
                f"retarget profile {self.name!r}: "
                + (f"missing T2M joints {missing}; " if missing else "")
                + (f"unknown T2M joints {unknown}; " if unknown else "")
                + f"a profile maps exactly these 22 joints: {', '.join(T2M.joint_names)}"
            )
        if self.up_axis not in ("Y", "Z"):
            raise InputError(f"retarget profile {self.name!r}: up_axis must be 'Y' or 'Z'; got {self.up_axis!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any], name: str = "user") -> RetargetProfile:
        """Build a profile from its JSON form; an InputError names unknown keys and bad joint sources."""
        known = {"name", "joints", "up_axis", "metres_per_unit"}
        extra = set(data) - known
        if extra:
            raise InputError(f"retarget profile {name!r}: unknown keys {sorted(extra)}; expected {sorted(known)}")
        if not isinstance(data.get("joints"), dict):
            raise InputError(f"retarget profile {name!r}: 'joints' must be an object mapping T2M names to sources")
        joints = {}
        for k, v in data["joints"].items():
            if isinstance(v, str):
                joints[k] = JointSource(v)
            elif isinstance(v, dict) and set(v) == {"lerp"} and isinstance(v["lerp"], list) and len(v["lerp"]) == 3:
                a, b, t = v["lerp"]
                joints[k] = JointSource(str(a), str(b), float(t))
            else:
                raise InputError(f"retarget profile {name!r}: joint {k!r} must be a source name or "
                                 f'{{"lerp": [A, B, t]}}; got {v!r}')
        mpu = data.get("metres_per_unit")
        return cls(str(data.get("name", name)), joints, str(data.get("up_axis", "Y")).upper(),
                   None if mpu is None else float(mpu))


def _lr(prefix_l: str, prefix_r: str, names: dict[str, str]) -> dict[str, str]:
    out = {}
    for t2m, src in names.items():
        out[f"left_{t2m}"] = src.format(s=prefix_l)
        out[f"right_{t2m}"] = src.format(s=prefix_r)
    return out


def _profile(name: str, center: dict[str, Any], sided: dict[str, str], left: str, right: str, **kw: Any):
    joints = {k: (v if isinstance(v, JointSource) else JointSource(v)) for k, v in center.items()}
    joints.update({k: JointSource(v) for k, v in _lr(left, right, sided).items()})
    return RetargetProfile(name, joints, **kw)


PROFILES: dict[str, RetargetProfile] = {
    # HumanML3D's own joint names (pgr2m's exports with SMPL naming, or T2M joints in another order)
    "t2m": RetargetProfile("t2m", {n: JointSource(n) for n in T2M.joint_names}),
    # Bandai Namco Research Motion datasets 1 and 2: no upper-chest joint, so spine2 is derived halfway
    # between Spine and Chest (README of the data); centimetres, Y up.
    "bandai-namco": _profile(
        "bandai-namco",
        {"pelvis": "Hips", "spine1": "Spine", "spine2": JointSource("Spine", "Chest", 0.5), "spine3": "Chest",
         "neck": "Neck", "head": "Head"},
        {"hip": "UpperLeg_{s}", "knee": "LowerLeg_{s}", "ankle": "Foot_{s}", "foot": "Toes_{s}",
         "collar": "Shoulder_{s}", "shoulder": "UpperArm_{s}", "elbow": "LowerArm_{s}", "wrist": "Hand_{s}"},
        "L", "R", metres_per_unit=0.01,
    ),
    # CMU motion capture database as converted to BVH by cgspeed (Hips/LowerBack/Spine/Spine1 …)
    "cmu": _profile(
        "cmu",
        {"pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck",
         "head": "Head"},
        {"hip": "{s}UpLeg", "knee": "{s}Leg", "ankle": "{s}Foot", "foot": "{s}ToeBase", "collar": "{s}Shoulder",
         "shoulder": "{s}Arm", "elbow": "{s}ForeArm", "wrist": "{s}Hand"},
        "Left", "Right",
    ),
    # Mixamo rigs (names with or without the "mixamorig:" namespace)
    "mixamo": _profile(
        "mixamo",
        {"pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck",
         "head": "Head"},
        {"hip": "{s}UpLeg", "knee": "{s}Leg", "ankle": "{s}Foot", "foot": "{s}ToeBase", "collar": "{s}Shoulder",
         "shoulder": "{s}Arm", "elbow": "{s}ForeArm", "wrist": "{s}Hand"},
        "Left", "Right",
    ),
    # Unreal Engine mannequin (UE4/UE5): root → pelvis → spine_01…; twist and finger bones are not mapped
    "unreal": _profile(
        "unreal",
        {"pelvis": "pelvis", "spine1": "spine_01", "spine2": "spine_02", "spine3": "spine_03", "neck": "neck_01",
         "head": "head"},
        {"hip": "thigh_{s}", "knee": "calf_{s}", "ankle": "foot_{s}", "foot": "ball_{s}", "collar": "clavicle_{s}",
         "shoulder": "upperarm_{s}", "elbow": "lowerarm_{s}", "wrist": "hand_{s}"},
        "l", "r",
    ),
    # SMPL body model joint names (Pelvis, L_Hip, …; the official rigs prefix them, e.g. m_avg_L_Hip)
    "smpl": _profile(
        "smpl",
        {"pelvis": "Pelvis", "spine1": "Spine1", "spine2": "Spine2", "spine3": "Spine3", "neck": "Neck",
         "head": "Head"},
        {"hip": "{s}_Hip", "knee": "{s}_Knee", "ankle": "{s}_Ankle", "foot": "{s}_Foot", "collar": "{s}_Collar",
         "shoulder": "{s}_Shoulder", "elbow": "{s}_Elbow", "wrist": "{s}_Wrist"},
        "L", "R",
    ),
}


def load_profile(spec: str | os.PathLike) -> RetargetProfile:
    """Return a built-in profile by name, or read a JSON profile file."""
    if str(spec) in PROFILES:
        return PROFILES[str(spec)]
    path = Path(spec)
    if path.suffix.lower() == ".json" or path.exists():
        data = read_json(path, "a retarget profile .json file")
        return RetargetProfile.from_dict(data, name=path.stem)
    raise InputError(f"unknown retarget profile {str(spec)!r}; built-in: {', '.join(PROFILES)}, or a .json file")


def profile_matches(profile: RetargetProfile, joint_names: tuple[str, ...] | list[str]) -> bool:
    """Whether every source joint ``profile`` needs is among ``joint_names``."""
    names = list(joint_names)
    return all(_find(names, src.a) is not None and (src.b is None or _find(names, src.b) is not None)
               for src in profile.joints.values())


def _find(names: list[str], wanted: str) -> int | None:
    if wanted in names:
        return names.index(wanted)
    key = wanted.lower()
    for i, n in enumerate(names):
        if n.split(":")[-1].lower() == key or n.lower() == key:
            return i
    return None


def retarget_positions(positions: np.ndarray, joint_names: tuple[str, ...] | list[str],
                       profile: RetargetProfile, source: str = "") -> np.ndarray:
    """Source world positions (T, Js, 3) in file units → T2M joints (T, 22, 3) in metres, Y up."""
    names = list(joint_names)
    out = np.zeros((positions.shape[0], T2M.num_joints, 3), dtype=np.float64)
    missing = []
    for j, t2m in enumerate(T2M.joint_names):
        src = profile.joints[t2m]
        ia = _find(names, src.a)
        ib = _find(names, src.b) if src.b is not None else None
        if ia is None or (src.b is not None and ib is None):
            missing.append(src.a if ia is None else src.b)
            continue
        out[:, j] = positions[:, ia] if ib is None else positions[:, ia] + src.t * (positions[:, ib] - positions[:, ia])
    if missing:
        raise InputError(f"{source or 'motion'}: joints {sorted(set(missing))} required by profile "
                         f"{profile.name!r} are not in the file (it has: {', '.join(names)})")
    if profile.up_axis == "Z":  # Z up → Y up: (x, y, z) → (x, z, −y)
        out = np.stack((out[..., 0], out[..., 2], -out[..., 1]), axis=-1)
    scale = profile.metres_per_unit or guess_scale_to_metres(out)
    return out * scale


def part_aliases(joint_names) -> dict[str, str]:
    """Return T2M joint name → the rig's own for a rig of a known profile (every one of its joints there), else {}.

    ``render take.bvh --highlight right_leg`` of a Bandai Namco take was refused: the body parts are named by
    T2M's joints (an audit)."""
    have = set(joint_names)
    for profile in PROFILES.values():
        own = {t: src.a for t, src in profile.joints.items() if src.b is None}
        if own and all(v in have for v in own.values()):
            return own
    return {}
