"""The recipe schema: what a recipe may say and what a valid one becomes.

It holds the format and runner versions, output kinds, :class:`RecipeError`, the tables of accepted keys
(:class:`Key`: types, a check, a meaning) for ``[recipe]``, ``[defaults]``, ``[[job]]``, ``[[job.track]]`` and
``[job.edit]``, and the resolved specs a valid recipe becomes (:class:`TrackSpec`, :class:`Job`, :class:`Recipe`).
``RUNNER_VERSION`` is part of every job's input key: bump it when outputs change for the same inputs.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from pgr2m.errors import InputError

RECIPE_FORMAT = 1
RUNNER_VERSION = "recipe-2/render-1"  # part of every input key: bump when outputs change for the same inputs
MOVIE_KINDS = ("mp4", "gif")
IMAGE_KINDS = ("png", "filmstrip")
EXPORT_KINDS = ("npz", "bvh", "usd", "usda", "usdc", "usdz", "glb", "gltf", "fbx")
OUTPUT_KINDS = MOVIE_KINDS + IMAGE_KINDS + EXPORT_KINDS
BACKEND_LABELS = {"pgr2m": "PGR²M", "como": "CoMo"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
_SIZE = re.compile(r"^(\d{2,4})x(\d{2,4})$")
_SPAN = re.compile(r"^(\d+):(\d+)$")


class RecipeError(InputError):
    """Everything wrong with a recipe, on one line (``problems`` has them one by one)."""

    def __init__(self, path: Path, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        listed = "; ".join(" ".join(str(p).split()) for p in self.problems)
        super().__init__(f"{path}: {len(self.problems)} problem(s), nothing was run: {listed}")


# ------------------------------------------------------------------------------------------- schema
class Key(NamedTuple):
    """A recipe key: accepted Python types, a check (value → message or None), what it means."""

    types: tuple[type, ...]
    what: str
    check: Callable[[Any], str | None] | None = None


def _choices(*options: str) -> Callable[[Any], str | None]:
    return lambda v: None if v in options else f"expected one of {', '.join(options)}"


def _list_of(kind: type, options: Sequence[str] | None = None) -> Callable[[Any], str | None]:
    def check(v: Any) -> str | None:
        if not all(isinstance(x, kind) for x in v):
            return f"expected a list of {kind.__name__}"
        if options is not None:
            bad = [x for x in v if x not in options]
            if bad:
                return f"unknown {', '.join(map(str, bad))}; expected any of {', '.join(options)}"
        return None

    return check


def _positive(v: Any) -> str | None:
    return None if v > 0 and not isinstance(v, bool) else "expected a positive number"


def _within(lo: float, hi: float) -> Callable[[Any], str | None]:
    """lo < v ≤ hi, finite (the ranges the renderer and the generator accept)."""

    def check(v: Any) -> str | None:
        return None if lo < v <= hi else f"expected a number > {lo:g} and <= {hi:g}"

    return check


MAX_SECONDS = 600.0  # a generated or procedural track
MAX_FPS = 240.0  # the renderer's limit
MAX_POSES = 64
MAX_GUIDANCE = 100.0  # classifier-free guidance scale: generate's own limit (the built-in model measured 16 best
#                       for two rare actions; 10 refused them); equal to text_to_motion.MAX_GUIDANCE, kept a
#                       literal because importing the model costs recipe validation its speed

def _size(v: str) -> str | None:
    m = _SIZE.match(v)
    if not m:
        return "expected WIDTHxHEIGHT, e.g. 640x480"
    w, h = int(m[1]), int(m[2])
    return None if 16 <= w <= 3840 and 16 <= h <= 2160 else "expected 16x16 … 3840x2160"


def _span(v: str) -> str | None:
    m = _SPAN.match(v)
    return None if m and int(m[1]) < int(m[2]) else 'expected frames a:b with a < b, e.g. "20:60"'


def _color(v: list) -> str | None:
    ok = len(v) == 3 and all(isinstance(x, int | float) and 0 <= x <= 1 for x in v)
    return None if ok else "expected three numbers 0–1 (r, g, b)"


_NUM = (int, float)
# keys a job shares with [defaults]
_SHARED: dict[str, Key] = {
    "layout": Key((str,), "grid | overlay | filmstrip", _choices("grid", "overlay", "filmstrip")),
    "camera": Key((str,), "auto | fixed | follow | orbit | front | side | three-quarter | top",
                  _choices("auto", "fixed", "follow", "orbit", "front", "side", "three-quarter", "top")),
    "size": Key((str,), "WIDTHxHEIGHT", _size),
    "fps": Key(_NUM, "output frame rate", _within(0.0, MAX_FPS)),
    "shadows": Key((bool,), "soft shadows on the floor"),
    "trail": Key((bool,), "the root's path on the floor"),
    "captions": Key((bool,), "captions and clock"),
    "outputs": Key((list,), "what to write", _list_of(str, OUTPUT_KINDS)),
    "poses": Key((int,), "key poses per filmstrip row", _within(0, MAX_POSES)),
    "seconds": Key(_NUM, "length of generated / procedural motions", _within(0.0, MAX_SECONDS)),
    "seed": Key((int,), "generation seed", lambda v: None if 0 <= v < 2**63 else "expected 0 <= seed < 2**63"),
    "guidance": Key(_NUM, "classifier-free guidance of the base Transformer (1: none; default: the model's own; "
                    "other than 1 needs a base trained with --cond-drop, as the built-in model's)",
                    _within(0.0, MAX_GUIDANCE)),
    "model": Key((str,), "'default' or a training run"),
    "backend": Key((str,), "pgr2m | como", _choices("pgr2m", "como")),
    "highlight": Key((list,), "joints or body parts to tint", _list_of(str)),
    "cleanup": Key((bool,), "clean up generated and edited motions: planted feet, a floor, no jitter (default true)"),
    "character": Key((str,), "exports retargeted onto this character (.glb/.gltf/.fbx/.bvh, relative to the recipe)"),
}
JOB_KEYS: dict[str, Key] = {
    "name": Key(
        (str,),
        "the job's name and output folder",
        lambda v: None if _NAME.match(v) else "expected letters, digits, - and _ (≤ 64)",
    ),
    "caption": Key((str, list), "caption line(s)", lambda v: None if isinstance(v, str) else _list_of(str)(v)),
    "span": Key((str,), "frames a:b marked on the timeline", _span),
    "labels": Key((list,), "one label per track", _list_of(str)),
    "prompt": Key((str,), "shorthand: the one prompt of every track"),
    "timeline": Key((str, list), "shorthand: one long shot, '0-4: prompt; 4-7: prompt' (seconds), every track"),
    "backends": Key((list,), "shorthand: one generated track per backend", _list_of(str, ("pgr2m", "como"))),
    "motion": Key((str,), "shorthand: one track from a motion file"),
    "procedural": Key((str,), "shorthand: one procedural track"),
    "args": Key((dict,), "arguments of the procedural clip"),
    "track": Key((list,), "the motions shown"),
    "edit": Key((dict,), "edit the one source, show before/after"),
    **_SHARED,
}
TRACK_KEYS: dict[str, Key] = {
    "label": Key((str,), "label above the figure"),
    "motion": Key((str,), "a motion file (.npz / .npy / .bvh)"),
    "procedural": Key((str,), "walk | wave | squat"),
    "args": Key((dict,), "arguments of the procedural clip"),
    "prompt": Key((str,), "text to generate from"),
    "timeline": Key((str, list), "a long shot: '0-4: prompt; 4-7: prompt' or a list of 'A-B: prompt'"),
    "model": _SHARED["model"],
    "backend": _SHARED["backend"],
    "seed": _SHARED["seed"],
    "guidance": _SHARED["guidance"],
    "seconds": _SHARED["seconds"],
    "highlight": _SHARED["highlight"],
    "cleanup": _SHARED["cleanup"],
    "color": Key((list,), "figure colour", _color),
}
EDIT_KEYS: dict[str, Key] = {
    "frames": Key((str,), "the edited span a:b (motion frames)", _span),
    "instruction": Key((str,), "words, e.g. 'the hands slightly closer to the body'"),
    "changes": Key((list,), "pose-code changes '<category>: <label>'", _list_of(str)),
    "residual": Key((str,), "refine | keep | drop", _choices("refine", "keep", "drop")),
    "seed": Key((int,), "seed of the re-predicted residual codes"),
    "text": Key((str,), "text conditioning the refinement (default: the source's)"),
    "blend": Key((int,), "transition frames at each seam inside the span (default: automatic)"),
    "model": _SHARED["model"],
}
RECIPE_KEYS: dict[str, Key] = {
    "name": JOB_KEYS["name"],
    "description": Key((str,), "what the recipe makes"),
    "format": Key(
        (int,),
        "recipe format version",
        lambda v: None if v <= RECIPE_FORMAT else f"this pgr2m reads recipe format ≤ {RECIPE_FORMAT}",
    ),
    "threads": Key((int,), "CPU threads per generation stage (default: chosen per stage)", _positive),
    "precision": Key((str,), "weights of the base and refine Transformers: fp32 (default, exact) | int8",
                     _choices("fp32", "int8")),
}
_SOURCES = ("motion", "procedural", "prompt", "timeline")


@dataclass(frozen=True)
class TrackSpec:
    """One resolved motion source (paths absolute, defaults applied)."""

    label: str
    source: str  # motion | procedural | prompt | timeline (value: "0-4: prompt; 4-7: prompt")
    value: str
    args: dict = field(default_factory=dict)
    model: str | None = None
    backend: str = "pgr2m"
    seed: int = 0
    seconds: float | None = None
    highlight: tuple[str, ...] = ()
    color: tuple[float, float, float] | None = None
    cleanup: bool = True  # generated motions go through pgr2m.cleanup
    guidance: float | None = None  # classifier-free guidance of the base Transformer (None: the model's own)


@dataclass(frozen=True)
class Job:
    """One resolved job: its tracks, shared options (defaults applied), caption, frame span and edit."""

    name: str
    tracks: tuple[TrackSpec, ...]
    options: dict  # the job's shared keys with defaults applied
    caption: tuple[str, ...] = ()
    span: tuple[int, int] | None = None
    edit: dict | None = None

    def spec(self) -> dict:
        """Describe, JSON-able, everything that decides the outputs (file paths replaced later)."""
        return {
            "name": self.name,
            # no guidance key (the model's own, part of its hash) is left out: recipes without it keep their keys
            "tracks": [{k: v for k, v in t.__dict__.items() if not (k == "guidance" and v is None)}
                       for t in self.tracks],
            "options": self.options,
            "caption": list(self.caption),
            "span": self.span,
            "edit": self.edit,
        }


@dataclass(frozen=True)
class Recipe:
    """A validated recipe: its resolved jobs, its file's hash and its thread setting."""

    path: Path
    name: str
    description: str
    jobs: tuple[Job, ...]
    sha256: str
    threads: int | None = None  # [recipe] threads: every generation stage on this many (None: per stage)
    precision: str = "fp32"     # [recipe] precision: of the base and refine Transformers (fp32 | int8)
