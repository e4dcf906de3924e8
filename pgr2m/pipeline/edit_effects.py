"""The effect of an edit, measured on the body: how far each asked change went, and what else moved.

Every pose move (:mod:`pgr2m.pipeline.pose_moves`) has one quantity that says what it asks (the knee angle for
a bend, the wrist's distance from the spine for "hands closer to the body", the trunk's tilt for a lean, …).
Its *target* is that quantity on the pose move's own result (the source's joints moved by the rule, as far as
the limb reaches); ``reached`` = (after − before) / (target − before) over the frames where the edit is held,
1 = all the way. A label (``--set``) is measured by its category's value and reached = the share of held
frames whose value lies in the asked bin. ``others_m`` is the largest root-relative displacement of the joints
the move does not name, and ``trunk_deg`` the change of the trunk's tilt (a hand move must not deepen a bow).

Shapes: n frames, J = 22 joints. Angles in degrees, distances in metres.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from pgr2m.geometry.kinematics_np import descendants
from pgr2m.geometry.skeleton import T2M
from pgr2m.pipeline.label_moves import LabelGoal
from pgr2m.pipeline.locomotion import locomotion_quantity
from pgr2m.pipeline.pose_moves import PoseMove
from pgr2m.posecodes.measure import measure
from pgr2m.posecodes.tables import CATEGORIES, KINDS

__all__ = ["Effect", "move_quantity", "move_effect", "label_effect", "span_effects", "named_joints", "trunk_tilt",
           "MOVE_JOINTS", "reached_share"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip((_unit(a - b) * _unit(c - b)).sum(-1), -1.0, 1.0)))


def trunk_tilt(j: np.ndarray) -> np.ndarray:
    """(n,) the pelvis → neck line's angle from vertical."""
    return np.degrees(np.arccos(np.clip(_unit(j[:, 12] - j[:, 0])[:, 1], -1.0, 1.0)))


_ARM = {"left": (16, 18, 20), "right": (17, 19, 21)}
_LEG = {"left": (1, 4, 7), "right": (2, 5, 8)}


def _sides(side: str) -> tuple[str, ...]:
    return ("left", "right") if side == "both" else (side,)


def move_quantity(move: PoseMove) -> tuple[str, str, Callable[[np.ndarray], np.ndarray]]:
    """Return what ``move`` changes: (what, unit, f(joints (n, 22, 3)) → (n,))."""
    k, sides = move.kind, _sides(move.side)
    if k in ("arm up", "arm down"):
        sign = 1.0 if k == "arm up" else -1.0
        s, _, w = _ARM[sides[0]]
        return (f"{sides[0]} arm from {'up' if sign > 0 else 'down'} vertical", "deg",
                lambda j: np.degrees(np.arccos(np.clip(sign * _unit(j[:, w] - j[:, s])[:, 1], -1, 1))))
    if k in ("elbow bend", "elbow straight"):
        s, e, w = _ARM[sides[0]]
        return f"{sides[0]} elbow angle", "deg", lambda j: _angle(j[:, s], j[:, e], j[:, w])
    if k in ("knee bend", "knee straight", "knees bend", "knees straight"):
        legs = [_LEG[s] for s in sides]
        return (f"{move.side} knee angle", "deg",
                lambda j: np.mean([_angle(j[:, h], j[:, kn], j[:, a]) for h, kn, a in legs], axis=0))
    if k in ("hands in", "hands out"):
        w = _ARM[sides[0]][2]
        return (f"{sides[0]} wrist from the spine", "m",
                lambda j: np.linalg.norm((j[:, w] - 0.5 * (j[:, 0] + j[:, 12])) * [1.0, 0.0, 1.0], axis=-1))
    if k in ("hands together", "hands apart"):
        return "wrist to wrist", "m", lambda j: np.linalg.norm(j[:, 20] - j[:, 21], axis=-1)
    if k in ("feet together", "feet apart"):          # sideways, as the move places them: a walk's stride is not
        return "ankles apart sideways", "m", _ankles_sideways      # their width (it made "together" ask for 1.5 cm)
    if k == "foot up":
        a = _LEG[sides[0]][2]
        return f"{sides[0]} ankle height", "m", lambda j: j[:, a, 1]
    if k in ("lean forward", "upright"):
        return "trunk tilt", "deg", trunk_tilt
    raise KeyError(k)


def _ankles_sideways(j: np.ndarray) -> np.ndarray:
    """(n,) the ankles' distance along the shoulder line, horizontally (the body's side axis)."""
    lat = (j[:, 16] - j[:, 17]) * np.array([1.0, 0.0, 1.0])
    return np.abs(((j[:, 7] - j[:, 8]) * _unit(lat)).sum(-1))


#: T2M joints each move may displace (the rest keeps its pose relative to the root)
MOVE_JOINTS: dict[str, Callable[[str], set[int]]] = {
    **{k: (lambda side: {j for s in _sides(side) for j in _ARM[s][1:]})
       for k in ("arm up", "arm down", "elbow bend", "elbow straight", "hands in", "hands out", "hands together",
                 "hands apart")},
    **{k: (lambda side: {j for s in _sides(side) for j in (_LEG[s][1], _LEG[s][2], _LEG[s][2] + 3)})
       for k in ("foot up", "feet apart", "feet together")},
    # one knee bent or straightened on a standing leg lowers or raises the pelvis (the other foot kept): relative
    # to the root, both legs
    **{k: (lambda side: {4, 5, 7, 8, 10, 11}) for k in ("knee bend", "knee straight")},
    # a crouch lowers the pelvis and all above it (feet planted): relative to the root only the legs move
    **{k: (lambda side: {4, 5, 7, 8, 10, 11}) for k in ("knees bend", "knees straight")},
    **{k: (lambda side: {3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21}) for k in ("lean forward", "upright")},
    # a turn turns the whole body about the root, a change of pace replays other poses: every joint may move
    **{k: (lambda side: set(range(22))) for k in ("turn", "pace")},
}


@dataclass(frozen=True)
class Effect:
    """One asked change, measured (means over the held frames)."""

    change: str            # "hands in (left)", "left elbow: bent 90-100 deg"
    quantity: str
    unit: str
    before: float
    target: float | None   # None for a label: the bin is the target
    after: float
    reached: float         # fraction of the way to the target (moves) / of frames in the bin (labels)
    others_m: float        # largest root-relative displacement of the joints the change does not name
    trunk_deg: float       # change of the trunk's tilt

    def summary(self) -> str:
        """Say in one line what the change did: the quantity before → after, its target and what else moved."""
        tgt = "" if self.target is None else f" (target {self.target:.3g})"
        return (f"{self.change}: {self.quantity} {self.before:.3g} → {self.after:.3g} {self.unit}{tgt}, "
                f"reached {100 * self.reached:.0f} %")


def _others(before: np.ndarray, after: np.ndarray, named: set[int]) -> float:
    rest = [j for j in range(22) if j not in named]
    rel0, rel1 = before - before[:, :1], after - after[:, :1]
    return float(np.linalg.norm(rel1[:, rest] - rel0[:, rest], axis=-1).max()) if rest else 0.0


#: a move asking less than this of its quantity, by unit, asks nothing: reached where it changed it less
NOTHING_ASKED = {"m": 0.005, "deg": 0.5}


def reached_share(asked: float, got: float, unit: str) -> float:
    """Return the share ``got`` / ``asked`` of a move's change made.

    Where the move asks for next to nothing (:data:`NOTHING_ASKED`: "feet together" of feet already together),
    1 if it changed that little too, else 0. As a plain ratio, 0.1 mm asked and 17 mm made read 178 × the way,
    and a decoder pose that moved the legs 7 cm when nothing was asked was taken as reaching it (an audit)."""
    tol = NOTHING_ASKED.get(unit, 1e-6)
    if abs(asked) < tol:
        return 1.0 if abs(got) < tol else 0.0
    return got / asked


def move_effect(move: PoseMove, before: np.ndarray, target: np.ndarray, after: np.ndarray,
                named: set[int]) -> Effect:
    """Measure ``move`` on ``before`` (the source), ``target`` (the move's own result) and ``after`` (the edit).

    Each is (n, 22, 3) over the held frames; ``named``: joints any asked change may move."""
    what, unit, f = move_quantity(move)
    b, t, a = (float(f(x).mean()) for x in (before, target, after))
    reached = reached_share(t - b, a - b, unit)
    side = "" if move.side == "both" else f" ({move.side})"
    return Effect(f"{move.kind}{side}", what, unit, b, t, a, float(reached), _others(before, after, named),
                  float((trunk_tilt(after) - trunk_tilt(before)).mean()))


def label_effect(goal: LabelGoal, before: np.ndarray, after: np.ndarray, heading: np.ndarray,
                 named: set[int]) -> Effect:
    """Measure a label as the pose codes measure it (in the source's first-frame frame, ``heading``)."""
    cat = CATEGORIES[goal.category]

    def value(x: np.ndarray) -> np.ndarray:
        return measure(torch.as_tensor(x @ np.asarray(heading).T))[:, goal.category].numpy()

    v0, v1 = value(before), value(after)
    inside = float(((v1 > goal.low) & (v1 <= goal.high)).mean())
    return Effect(f"{cat.name}: {cat.spec.bin_labels[goal.bin]}", cat.name, KINDS[cat.kind].unit,
                  float(v0.mean()), None, float(v1.mean()), inside, _others(before, after, named),
                  float((trunk_tilt(after) - trunk_tilt(before)).mean()))


def span_effects(span: np.ndarray, out: np.ndarray, held: np.ndarray, start: int, loco: Sequence[PoseMove],
                 loco_targets: Sequence[tuple[np.ndarray, int | None]], body: Sequence[PoseMove],
                 moved: Sequence[np.ndarray], goals: Sequence[LabelGoal], heading: np.ndarray, named: set[int],
                 decoded: tuple[np.ndarray, np.ndarray] | None) -> tuple[list[Effect], list[float | None]]:
    """Measure every asked change of an edit where it is held; return the effects and how far the decoder went.

    ``span`` (n, 22, 3) the source over the span from ``start``; ``out`` (T, 22, 3) the edit; ``held`` the frames
    (absolute) where it is held. ``loco``: the locomotion moves, each with its target over the span and the frame
    its replay holds from (``loco_targets``; a pace is measured where it replays); ``body``: the pose moves, in the
    order they were made, and ``moved`` the span after each of them (made over the span, after the locomotion
    moves; each measured where held, against the source moved by the ones before it); ``goals``: the labels.
    ``decoded``: PGR²M's decodings of the source and the edited codes over the same held time, at the model's
    rate, or None; the second list is, per effect, the share of its target the decoder's own change reaches."""
    s_h, o_h = span[held - start], out[held].astype(np.float64)
    effects: list[Effect] = []
    dec: list[float | None] = []
    for m, (lt, held_from) in zip(loco, loco_targets, strict=True):
        what, unit, f = locomotion_quantity(m)
        hm = held if held_from is None or (held < held_from).sum() < 2 else held[held < held_from]
        sm, om = span[hm - start], out[hm].astype(np.float64)          # a pace: where it replays, not holds
        e0, et, e1 = f(sm, sm), f(lt[hm - start], sm), f(om, sm)
        reach = 1.0 if abs(et - e0) < 1e-6 else (e1 - e0) / (et - e0)
        side = "" if m.side == "both" else f" ({m.side})"
        effects.append(Effect(f"{m.kind}{side}", what, unit, e0, et, e1, float(reach), 0.0,
                              float((trunk_tilt(om) - trunk_tilt(sm)).mean())))
        dec.append(None if decoded is None or abs(et - e0) < 1e-6 else
                   float((f(decoded[1], decoded[0]) - f(decoded[0], decoded[0])) / (et - e0)))
    for m, whole in zip(body, moved, strict=True):
        e = move_effect(m, s_h, whole[held - start], o_h, named)
        effects.append(e)
        f = move_quantity(m)[2]
        dec.append(None if decoded is None else
                   float(reached_share(e.target - e.before, f(decoded[1]).mean() - f(decoded[0]).mean(), e.unit)))
    for g in goals:
        effects.append(label_effect(g, s_h, o_h, heading, named))
        dec.append(None if decoded is None else label_effect(g, decoded[0], decoded[1], np.eye(3), named).reached)
    return effects, dec


def named_joints(moves: Sequence[PoseMove], drivers: Sequence[int]) -> set[int]:
    """T2M joints the asked changes may move: the moves' and, for labels, the driver bones and below."""
    out: set[int] = set()
    for m in moves:
        out |= MOVE_JOINTS[m.kind](m.side)
    below = {3: set(range(3, 22)) - {4, 5, 7, 8, 10, 11}}
    for d in drivers:
        out |= below.get(d, {d, *descendants(T2M.parents, d)})
    return out
