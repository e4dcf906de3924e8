"""The legs of a skeleton: which joints are hip, knee, ankle and toe on each side.

The T2M skeleton (HumanML3D's 22 joints) is known by its names; any other skeleton (a BVH rig, KIT-ML) is read
from its joint names and parent table: a thigh joint named for a side (``left_hip``, ``LeftUpLeg``,
``UpperLeg_L``, ``l_thigh`` …), then its chain of first children (knee, ankle, toe). Joints below the toe (a toe
end site) travel with the foot.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import NamedTuple

from pgr2m.errors import InputError
from pgr2m.geometry.kinematics_np import children as child_lists
from pgr2m.geometry.kinematics_np import descendants
from pgr2m.geometry.skeleton import T2M

__all__ = ["Leg", "Legs", "find_legs"]


class Leg(NamedTuple):
    """One leg's joints; ``below`` the joints under the toe (moved with it)."""

    hip: int
    knee: int
    ankle: int
    toe: int
    below: tuple[int, ...] = ()


class Legs(NamedTuple):
    """A skeleton's two legs, left and right."""

    left: Leg
    right: Leg

    @property
    def feet(self) -> tuple[int, int, int, int]:
        """Left ankle, left toe, right ankle, right toe — the order of the model's foot-contact features."""
        return (self.left.ankle, self.left.toe, self.right.ankle, self.right.toe)


_T2M_LEGS = Legs(Leg(1, 4, 7, 10), Leg(2, 5, 8, 11))
_THIGH = {"hip", "upleg", "upperleg", "thigh", "femur", "uleg"}
_SIDE = {"left": "left", "l": "left", "right": "right", "r": "right"}


def _tokens(name: str) -> list[str]:
    spaced = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", name)
    return [t for t in re.split(r"[^A-Za-z0-9]+", spaced.lower()) if t]


def _side_and_part(name: str) -> tuple[str | None, str]:
    toks = _tokens(name)
    side = next((_SIDE[t] for t in toks if t in _SIDE), None)
    if side is None:                          # "lhip", "rthigh", "leftupleg" written as one word
        for prefix, s in (("left", "left"), ("right", "right"), ("l", "left"), ("r", "right")):
            joined = "".join(toks)
            if joined.startswith(prefix) and joined[len(prefix):] in _THIGH:
                return s, joined[len(prefix):]
        return None, "".join(toks)
    return side, "".join(t for t in toks if t not in _SIDE)


def find_legs(joint_names: Sequence[str], parents: Sequence[int]) -> Legs:
    """Find the two legs of a skeleton; an :class:`InputError` says what was missing."""
    if tuple(joint_names) == T2M.joint_names:
        return _T2M_LEGS
    kids = child_lists(parents)
    found: dict[str, Leg] = {}
    short: dict[str, list[str]] = {}              # a thigh found, its chain below it too short (no toe joint)
    for j, name in enumerate(joint_names):
        side, part = _side_and_part(name)
        if side is None or part not in _THIGH or side in found:
            continue
        chain = [j]
        while len(chain) < 4 and kids[chain[-1]]:
            chain.append(kids[chain[-1]][0])
        if len(chain) < 4:
            short[side] = [joint_names[c] for c in chain]
            continue
        found[side] = Leg(*chain, tuple(descendants(parents, chain[3])))
    missing = [s for s in ("left", "right") if s not in found]
    cut = [s for s in missing if s in short]
    if cut:
        s = cut[0]
        raise InputError(f"motion clean-up needs two legs (hip → knee → ankle → toe); the {s} leg ends at "
                         f"{short[s][-1]!r} ({' → '.join(short[s])}): it has no toe joint below its ankle")
    if missing:
        raise InputError(f"motion clean-up needs two legs (hip → knee → ankle → toe); found no {' or '.join(missing)} "
                         "thigh joint among the joint names (expected names like left_hip, LeftUpLeg, UpperLeg_L)")
    return Legs(found["left"], found["right"])
