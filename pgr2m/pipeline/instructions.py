"""Editing instructions in words, without a language model: the rule vocabulary (paper Sec. IV-E's examples).

Each :class:`Rule` is a regular expression over the lower-cased instruction and what it asks: a pose move
(:mod:`pgr2m.pipeline.pose_moves`, made on the body) and/or pose-code changes (:class:`Change`). The vocabulary
and what each rule does are listed in ``docs/editing.md``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import NamedTuple

from pgr2m.errors import InputError
from pgr2m.pipeline.locomotion import FASTER, SLOWER, TURN_DEG
from pgr2m.pipeline.pose_moves import PAIR_MOVES, PoseMove
from pgr2m.posecodes import CATEGORIES
from pgr2m.posecodes.editing import parse_edit_spec, resolve_category

__all__ = ["Change", "Target", "Rule", "RULES", "Instruction", "parse_instruction"]


class Change(NamedTuple):
    """Set ``category`` to ``bin`` (``shift`` = 0), or move its bin by ``shift`` (``bin`` None), clamped."""

    category: int
    bin: int | None
    shift: int = 0


@dataclass(frozen=True)
class Target:
    """One category a rule touches. ``category`` may hold ``{side}``; ``label`` sets, ``shift`` moves bins."""

    category: str
    label: str | None = None
    shift: int = 0


@dataclass(frozen=True)
class Rule:
    """One instruction rule: a regex over the lower-cased instruction and what it asks for.

    ``pattern`` (group ``side`` = left/right/both) gives code targets and/or a pose move
    (:class:`~pgr2m.pipeline.pose_moves.PoseMove` kind ``move``, per side, ``degrees`` for a bend).

    "more"/"a lot"/"much" doubles shifts and degrees; "less"/"a bit"/"slightly" inverts them (``less_inverts``)
    or halves them. ``pace`` (locomotion move "pace"): +1 faster, −1 slower, 0 stop."""

    name: str
    pattern: str
    targets: tuple[Target, ...] = ()
    less_inverts: bool = False
    move: str | None = None
    degrees: float = 0.0
    pace: int | None = None


_SIDE = r"(?:the\s+|your\s+|his\s+|her\s+)?(?P<side>left|right|both)?\s*"
_GO = r"(?:walk|run|move|go|step)(?:s|ing)?"
_HOW = r"(?:a\s+(?:bit|little|lot)\s+|much\s+|slightly\s+)?"
RULES: tuple[Rule, ...] = (
    Rule("raise arm", rf"\b(?:raise|lift|put up|hold up)\s+{_SIDE}(?:arm|hand)s?\b", move="arm up"),
    Rule("lower arm", rf"\b(?:lower|drop|put down)\s+{_SIDE}(?:arm|hand)s?\b", move="arm down"),
    Rule("bend knee", rf"\bbend\s+{_SIDE}(?:knee|leg)s?\b", less_inverts=True, move="knee bend", degrees=30.0),
    Rule("straighten knee", rf"\bstraighten\s+{_SIDE}(?:knee|leg)s?\b", move="knee straight"),
    Rule("bend elbow", rf"\bbend\s+{_SIDE}(?:elbow|arm)s?\b", less_inverts=True, move="elbow bend",
         degrees=30.0),
    Rule("straighten elbow", rf"\bstraighten\s+{_SIDE}(?:elbow|arm)s?\b", move="elbow straight"),
    Rule("hands closer to body", r"\b(?:hands?|arms?)\b.*\bclose(?:r)?\s+to\s+(?:the\s+)?(?:body|torso|chest)\b",
         move="hands in"),
    Rule("hands away from body", r"\b(?:hands?|arms?)\b.*\b(?:away|further|farther)\s+from\s+(?:the\s+)?body\b",
         move="hands out"),
    Rule("hands together", r"\bhands?\s+(?:closer\s+)?together\b", move="hands together"),
    Rule("hands apart", r"\bhands?\s+(?:further\s+|farther\s+|wider\s+)?apart\b", move="hands apart"),
    Rule("feet apart", r"\b(?:feet|legs)\s+(?:further\s+|wider\s+)?apart\b|\bwider\s+stance\b",
         move="feet apart"),
    Rule("feet together", r"\b(?:feet|legs)\s+together\b", move="feet together"),
    Rule("lift foot", rf"\b(?:lift|raise)\s+{_SIDE}(?:foot|feet)\b", move="foot up"),
    Rule("lean forward", r"\blean(?:s|ing)?\s+forward\b", move="lean forward"),
    Rule("turn", r"\bturn(?:s|ing)?\s+(?:to\s+)?(?:the\s+|your\s+|his\s+|her\s+)?(?P<side>left|right)\b", move="turn",
         degrees=TURN_DEG),
    Rule("walk faster", rf"\b{_GO}\s+{_HOW}faster\b|\bspeed(?:s|ing)?\s+up\b|\bhurr(?:y|ies)\b", move="pace", pace=1),
    Rule("walk slower", rf"\b{_GO}\s+{_HOW}(?:slower|more slowly)\b|\bslow(?:s|ing)?\s+down\b", move="pace",
         pace=-1),
    Rule("stop", r"\bstop(?:s|ping)?\b|\bstand(?:s|ing)?\s+still\b|\bhalts?\b", move="pace", pace=0),
    Rule("stand upright", r"\b(?:stand|stay|keep)\s+(?:up\s*right|upright|straight)\b|\bupright\b",
         move="upright"),
)

_BOTH_LEGS = {"knee bend": "knees bend", "knee straight": "knees straight"}
_MORE = re.compile(r"\b(?:more|a lot|much|further|deeper)\b")
_LESS = re.compile(r"\b(?:less|slightly|a bit|a little)\b")


class Instruction(NamedTuple):
    """What an instruction asks for: code changes (set / shift a category) and pose moves (every current rule).

    ``ignored``: its words no rule read (besides ones that only link or qualify: "and", "the", "more"…)."""

    changes: list[Change]
    moves: list[PoseMove]
    ignored: str = ""


#: a negated instruction ("do not raise the left arm") would be made as asked without the "not": refused
_NEGATION = re.compile(r"\b(?:not|never|no longer|dont|doesnt|\w+n't)\b")
#: words that only link, qualify or name the performer: left unread they are no loss
_FILLER = frozenset("""a an the and then also please person he she they his her their its keep keeps keeping make
    makes making let bring brings hold holds put more less much bit little lot slightly further deeper very really
    both left right arm arms hand hands leg legs knee knees while with to of in on at up is are be should but only
    just""".split())


def parse_instruction(instruction: str) -> Instruction:
    """Words → changes and pose moves, with no LLM: every matching rule of :data:`RULES` contributes.

    A side ("left", "right", "both", or none = both) fills ``{side}`` and picks the moved arm(s); "more"/"a lot"
    doubles shifts and degrees, "less"/"slightly" inverts a bend rule's (bend less = open up a little) or halves
    others.
    """
    text = re.sub(r"\s+", " ", instruction.lower().strip()).replace("\u2019", "'")
    if _NEGATION.search(text):
        raise InputError(f"{instruction!r}: a negated instruction is not understood (it would be made without the "
                         "'not'); say what to do instead, e.g. 'lower the left arm', 'straighten the knees'")
    changes: list[Change] = []
    moves: list[PoseMove] = []
    read = [False] * len(text)
    for rule in RULES:
        for m in re.finditer(rule.pattern, text):
            read[m.start():m.end()] = [True] * (m.end() - m.start())
            side = m.groupdict().get("side") or "both"
            sides = ("left", "right") if side == "both" else (side,)
            factor = 2 if _MORE.search(text) else 1
            if _LESS.search(text):
                factor = -1 if rule.less_inverts else 0.5
            kind = _BOTH_LEGS.get(rule.move) if side == "both" else None
            if rule.pace is not None:                 # the speed multiplier of a locomotion "pace" move
                f = abs(factor)
                pace = 1.0 + FASTER * f if rule.pace > 0 else 1.0 / (1.0 + SLOWER * f) if rule.pace < 0 else 0.0
                moves.append(PoseMove("pace", "both", 0.0, pace))
            elif kind is not None:                     # both knees: a crouch (or standing up), not two kicks
                moves.append(PoseMove(kind, "both", rule.degrees * factor, abs(factor)))
            elif rule.move in PAIR_MOVES:
                moves.append(PoseMove(rule.move, "both", 0.0, abs(factor)))
            elif rule.move is not None:
                moves.extend(PoseMove(rule.move, s, rule.degrees * factor, abs(factor)) for s in sides)
            for t in rule.targets:
                for s in (sides if "{side}" in t.category else ("",)):
                    cat = resolve_category(t.category.format(side=s))
                    if t.label is not None:
                        changes.append(Change(cat, parse_edit_spec(f"{CATEGORIES[cat].name}: {t.label}")[1]))
                    else:
                        shift = int(round(t.shift * factor)) or (1 if t.shift > 0 else -1)
                        changes.append(Change(cat, None, shift))
    if not changes and not moves:
        raise InputError(f"no editing rule matches {instruction!r}; see docs/editing.md for the vocabulary "
                         "(e.g. 'raise the left arm', 'bend the knees more', 'keep the hands closer to the body'), "
                         "or use --set '<category>: <label>'")
    left = "".join(ch if not r else " " for ch, r in zip(text, read, strict=True))
    ignored = " ".join(w for w in re.findall(r"[a-z']+", left) if w not in _FILLER)
    return Instruction(changes, moves, ignored)
