"""Batch recipes: a TOML file declares jobs (figures, comparisons, galleries); ``run_recipe`` makes them all.

A recipe (read with :mod:`tomllib`)::

    [recipe]
    name = "fig5"
    description = "…"

    [defaults]                      # any job key below except name / track / edit
    size = "640x480"
    outputs = ["mp4", "png"]

    [[job]]
    name = "kick"                   # unique; letters, digits, - and _; the output folder DIR/kick/
    prompt = "the soccer player kicks the ball."
    backends = ["como", "pgr2m"]    # shorthand: one track per backend, same prompt and seed
    model = "default"               # 'default' (the built-in model) or a training run, relative to the recipe
    seed = 0
    seconds = 4.0

    [[job]]
    name = "walk-vs-wave"
    [[job.track]]                   # or explicit tracks, each with exactly one source:
    procedural = "walk"             #   procedural = walk|wave|squat (+ args = {…})
    label = "walk"
    [[job.track]]
    motion = "clips/wave.npz"       #   motion = a file pgr2m.motion_io reads (relative to the recipe)
    [[job.track]]
    prompt = "a person waves"       #   prompt + model/backend/seed/seconds: generation

A job with an ``[job.edit]`` table (``frames = "a:b"``, ``instruction`` and/or ``changes``, ``residual``, ``seed``)
edits its one source and shows before/after, with the span on the timeline and ``highlight`` tinting the edited
parts. ``outputs``: mp4, gif, png (a still, or the filmstrip layout), filmstrip (key poses, PNG) and per-track
exports npz, bvh, usd, usda, usdc, usdz, glb, gltf.

Running validates the whole recipe first (unknown keys, wrong types, missing files and models: every problem, one
line each, nothing run), then runs the jobs of ``shard`` i/N (round-robin over the recipe's job order), each
output written atomically. ``DIR/<job>/job.json`` records the job's input key (the job spec, input-file and model
hashes, the pgr2m version); a job whose key and output hashes match is skipped. ``DIR/manifest.json`` gathers the
recipe hash, package versions, seeds, model hashes and output hashes of every finished job.
"""

from __future__ import annotations

import inspect
import json
import logging
import os
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import tomllib

from .errors import InputError
from .files import sha256_bytes, sha256_file, write_text_atomic

__all__ = [
    "Recipe",
    "Job",
    "TrackSpec",
    "RecipeError",
    "JobResult",
    "load_recipe",
    "run_recipe",
    "parse_shard",
    "shard_jobs",
    "OUTPUT_KINDS",
    "JOB_KEYS",
    "TRACK_KEYS",
    "EDIT_KEYS",
]

log = logging.getLogger(__name__)

RECIPE_FORMAT = 1
RUNNER_VERSION = "recipe-1/render-1"  # part of every input key: bump when outputs change for the same inputs
MOVIE_KINDS = ("mp4", "gif")
IMAGE_KINDS = ("png", "filmstrip")
EXPORT_KINDS = ("npz", "bvh", "usd", "usda", "usdc", "usdz", "glb", "gltf")
OUTPUT_KINDS = MOVIE_KINDS + IMAGE_KINDS + EXPORT_KINDS
BACKEND_LABELS = {"pgr2m": "PGR²M", "como": "CoMo"}
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
_SIZE = re.compile(r"^(\d{2,4})x(\d{2,4})$")
_SPAN = re.compile(r"^(\d+):(\d+)$")


class RecipeError(InputError):
    """Everything wrong with a recipe, one problem per line."""

    def __init__(self, path: Path, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{path}: {len(self.problems)} problem(s), nothing was run:\n{lines}")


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
    "camera": Key((str,), "auto | fixed | follow | orbit", _choices("auto", "fixed", "follow", "orbit")),
    "size": Key((str,), "WIDTHxHEIGHT", _size),
    "fps": Key(_NUM, "output frame rate", _positive),
    "shadows": Key((bool,), "soft shadows on the floor"),
    "trail": Key((bool,), "the root's path on the floor"),
    "captions": Key((bool,), "captions and clock"),
    "outputs": Key((list,), "what to write", _list_of(str, OUTPUT_KINDS)),
    "poses": Key((int,), "key poses per filmstrip row", _positive),
    "seconds": Key(_NUM, "length of generated / procedural motions", _positive),
    "seed": Key((int,), "generation seed"),
    "model": Key((str,), "'default' or a training run"),
    "backend": Key((str,), "pgr2m | como", _choices("pgr2m", "como")),
    "highlight": Key((list,), "joints or body parts to tint", _list_of(str)),
}
JOB_KEYS: dict[str, Key] = {
    "name": Key(
        (str,),
        "the job's name and output folder",
        lambda v: None if _NAME.match(v) else "expected letters, digits, - and _ (≤ 64)",
    ),
    "caption": Key((str, list), "caption line(s)"),
    "span": Key((str,), "frames a:b marked on the timeline", _span),
    "labels": Key((list,), "one label per track", _list_of(str)),
    "prompt": Key((str,), "shorthand: the one prompt of every track"),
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
    "model": _SHARED["model"],
    "backend": _SHARED["backend"],
    "seed": _SHARED["seed"],
    "seconds": _SHARED["seconds"],
    "highlight": _SHARED["highlight"],
    "color": Key((list,), "figure colour", _color),
}
EDIT_KEYS: dict[str, Key] = {
    "frames": Key((str,), "the edited span a:b (motion frames)", _span),
    "instruction": Key((str,), "words, e.g. 'the hands slightly closer to the body'"),
    "changes": Key((list,), "pose-code changes '<category>: <label>'", _list_of(str)),
    "residual": Key((str,), "refine | keep | drop", _choices("refine", "keep", "drop")),
    "seed": Key((int,), "seed of the re-predicted residual codes"),
    "text": Key((str,), "text conditioning the refinement (default: the source's)"),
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
}
_SOURCES = ("motion", "procedural", "prompt")


@dataclass(frozen=True)
class TrackSpec:
    """One resolved motion source (paths absolute, defaults applied)."""

    label: str
    source: str  # motion | procedural | prompt
    value: str
    args: dict = field(default_factory=dict)
    model: str | None = None
    backend: str = "pgr2m"
    seed: int = 0
    seconds: float | None = None
    highlight: tuple[str, ...] = ()
    color: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Job:
    name: str
    tracks: tuple[TrackSpec, ...]
    options: dict  # the job's shared keys with defaults applied
    caption: tuple[str, ...] = ()
    span: tuple[int, int] | None = None
    edit: dict | None = None

    def spec(self) -> dict:
        """A JSON-able description of everything that decides the outputs (file paths replaced later)."""
        return {
            "name": self.name,
            "tracks": [t.__dict__ for t in self.tracks],
            "options": self.options,
            "caption": list(self.caption),
            "span": self.span,
            "edit": self.edit,
        }


@dataclass(frozen=True)
class Recipe:
    path: Path
    name: str
    description: str
    jobs: tuple[Job, ...]
    sha256: str


# --------------------------------------------------------------------------------------- validation
def _check_table(table: dict, keys: dict[str, Key], where: str, problems: list[str]) -> None:
    for k, v in table.items():
        if k not in keys:
            problems.append(f"{where}: unknown key {k!r} (expected one of: {', '.join(keys)})")
            continue
        spec = keys[k]
        if not isinstance(v, spec.types) or (isinstance(v, bool) and bool not in spec.types):
            want = " or ".join(t.__name__ for t in spec.types)
            problems.append(f"{where}: {k} = {v!r} has the wrong type; expected {want} ({spec.what})")
            continue
        if spec.check is not None:
            msg = spec.check(v)
            if msg:
                problems.append(f"{where}: {k} = {v!r}: {msg}")


def _resolve_model(value: str, base: Path, where: str, problems: list[str]) -> str | None:
    if value == "default":
        from .demo import default_model_path

        found = default_model_path()
        if found is None:
            problems.append(
                f"{where}: model = 'default' but the built-in default model is not installed "
                "(pgr2m/models/default); generation needs a trained model ('pgr2m train …')"
            )
            return None
        return str(found)
    path = (base / value).resolve()
    if not path.exists():
        problems.append(f"{where}: model {value!r} not found ({path}); generation needs a trained model")
        return None
    try:
        from .generate import resolve_run

        if not (path / "model.json").exists():  # a model bundle names its parts itself
            resolve_run(path)
    except ImportError:
        problems.append(f"{where}: generation needs pgr2m.generate, which is not available")
        return None
    except InputError as exc:
        problems.append(f"{where}: model {value!r}: {exc}")
        return None
    return str(path)


def _check_procedural(name: str, args: dict, where: str, problems: list[str]) -> None:
    from .procedural import PROCEDURAL_CLIPS

    if name not in PROCEDURAL_CLIPS:
        problems.append(
            f"{where}: procedural = {name!r} is unknown; expected one of {', '.join(PROCEDURAL_CLIPS)}"
        )
        return
    try:
        inspect.signature(PROCEDURAL_CLIPS[name]).bind(**args)
    except TypeError as exc:
        problems.append(f"{where}: args {args!r} do not fit procedural {name!r} ({exc})")


def _track(
    raw: dict, job: dict, defaults: dict, base: Path, where: str, index: int, problems: list[str]
) -> TrackSpec | None:
    sources = [s for s in _SOURCES if s in raw]
    if len(sources) != 1:
        problems.append(
            f"{where}: needs exactly one source of motion, prompt or procedural "
            f"(got {', '.join(sources) or 'none'})"
        )
        return None
    src = sources[0]
    value = raw[src]
    if not isinstance(value, str):
        return None  # the type problem is already reported

    def opt(key: str, fallback: Any = None) -> Any:
        return raw.get(key, job.get(key, defaults.get(key, fallback)))

    model = None
    label = raw.get("label")
    if src == "motion":
        path = (base / value).resolve()
        if not path.is_file():
            problems.append(f"{where}: motion file {value!r} not found ({path})")
        value = str(path)
        label = label or Path(value).stem
    elif src == "procedural":
        args = raw.get("args", job.get("args", {}))
        if isinstance(args, dict):
            if "seconds" not in args and opt("seconds") is not None and value in ("walk", "wave", "squat"):
                args = {**args, "seconds": float(opt("seconds"))}
            _check_procedural(value, args, where, problems)
        label = label or value
        return TrackSpec(
            label,
            src,
            value,
            args=dict(args) if isinstance(args, dict) else {},
            highlight=tuple(opt("highlight", ())),
            color=_tuple(raw.get("color")),
        )
    else:
        m = opt("model")
        if m is None:
            problems.append(f"{where}: prompt needs a model (model = 'default' or a training run)")
        elif isinstance(m, str):
            model = _resolve_model(m, base, where, problems)
        backend = opt("backend", "pgr2m")
        label = label or BACKEND_LABELS.get(backend, backend)
    return TrackSpec(
        label,
        src,
        value,
        model=model,
        backend=opt("backend", "pgr2m"),
        seed=int(opt("seed", 0)),
        seconds=None if opt("seconds") is None else float(opt("seconds")),
        highlight=tuple(opt("highlight", ())),
        color=_tuple(raw.get("color")),
    )


def _tuple(v: Any) -> tuple | None:
    return None if v is None else tuple(float(x) for x in v)


def _check_edit(
    raw: dict, job: dict, defaults: dict, base: Path, where: str, problems: list[str]
) -> dict | None:
    _check_table(raw, EDIT_KEYS, where, problems)
    if "frames" not in raw:
        problems.append(f'{where}: needs frames = "a:b" (the edited span)')
    if not raw.get("instruction") and not raw.get("changes"):
        problems.append(f"{where}: needs an instruction or changes")
    out = dict(raw)
    try:
        from .edit import instruction_changes
        from .posecodes.editing import parse_edit_spec
    except ImportError:
        problems.append(f"{where}: editing needs pgr2m.edit, which is not available")
        return None
    if isinstance(raw.get("instruction"), str):
        try:
            instruction_changes(raw["instruction"])
        except InputError as exc:
            problems.append(f"{where}: {exc}")
    for spec in raw.get("changes", []) if isinstance(raw.get("changes"), list) else []:
        try:
            parse_edit_spec(spec)
        except (InputError, KeyError, ValueError) as exc:
            problems.append(f"{where}: change {spec!r}: {exc}")
    m = raw.get("model", job.get("model", defaults.get("model")))
    if m is None:
        problems.append(f"{where}: editing needs a model (model = 'default' or a training run)")
    elif isinstance(m, str):
        out["model"] = _resolve_model(m, base, where, problems)
    return out


def load_recipe(path: str | os.PathLike) -> Recipe:
    """Read and validate a recipe; raises :class:`RecipeError` listing every problem."""
    path = Path(path)
    try:
        data_bytes = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such recipe file") from None
    try:
        data = tomllib.loads(data_bytes.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise RecipeError(path, [f"not valid TOML: {exc}"]) from None
    base = path.resolve().parent
    problems: list[str] = []
    for k in data:
        if k not in ("recipe", "defaults", "job"):
            problems.append(f"unknown top-level table {k!r} (expected [recipe], [defaults], [[job]])")
    head = data.get("recipe", {})
    if not isinstance(head, dict):
        problems.append("[recipe] must be a table")
        head = {}
    _check_table(head, RECIPE_KEYS, "[recipe]", problems)
    defaults = data.get("defaults", {})
    if not isinstance(defaults, dict):
        problems.append("[defaults] must be a table")
        defaults = {}
    _check_table(defaults, _SHARED, "[defaults]", problems)
    raw_jobs = data.get("job", [])
    if not isinstance(raw_jobs, list) or not raw_jobs:
        problems.append("no jobs: add at least one [[job]] table")
        raw_jobs = []
    jobs: list[Job] = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_jobs):
        name = raw.get("name") if isinstance(raw, dict) else None
        where = f"job #{i + 1}" + (f" ({name!r})" if isinstance(name, str) else "")
        if not isinstance(raw, dict):
            problems.append(f"{where}: must be a table")
            continue
        _check_table(raw, JOB_KEYS, where, problems)
        if not isinstance(name, str):
            problems.append(f"{where}: needs a name")
        elif name in seen:
            problems.append(f"{where}: the name {name!r} is used by another job")
        else:
            seen.add(name)
        tracks: list[TrackSpec | None] = []
        shorthand = [s for s in _SOURCES if s in raw]
        if "track" in raw and shorthand:
            problems.append(
                f"{where}: give either [[job.track]] tables or a job-level {shorthand[0]}, not both"
            )
        elif isinstance(raw.get("track"), list):
            for k, tr in enumerate(raw["track"]):
                tw = f"{where} track #{k + 1}"
                if not isinstance(tr, dict):
                    problems.append(f"{tw}: must be a table")
                    continue
                _check_table(tr, TRACK_KEYS, tw, problems)
                tracks.append(_track(tr, raw, defaults, base, tw, k, problems))
        elif shorthand == ["prompt"] and "backends" in raw and isinstance(raw["backends"], list):
            for k, b in enumerate(raw["backends"]):
                tracks.append(
                    _track(
                        {"prompt": raw["prompt"], "backend": b},
                        raw,
                        defaults,
                        base,
                        f"{where} ({b})",
                        k,
                        problems,
                    )
                )
        elif shorthand:
            tracks.append(_track({s: raw[s] for s in shorthand}, raw, defaults, base, where, 0, problems))
        else:
            problems.append(f"{where}: no motion: give [[job.track]] tables, or motion / procedural / prompt")
        edit = None
        if "edit" in raw and isinstance(raw["edit"], dict):
            if len(tracks) != 1:
                problems.append(
                    f"{where}: an edit shows before/after of exactly one source; got {len(tracks)}"
                )
            edit = _check_edit(raw["edit"], raw, defaults, base, f"{where} [edit]", problems)
        labels = raw.get("labels")
        if isinstance(labels, list) and len(labels) != len(tracks) and edit is None:
            problems.append(f"{where}: {len(labels)} labels for {len(tracks)} tracks")
        options = {k: raw.get(k, defaults.get(k)) for k in _SHARED if k in raw or k in defaults}
        options.setdefault("outputs", ["mp4"])
        if options["outputs"] == []:
            problems.append(f"{where}: outputs is empty; expected any of {', '.join(OUTPUT_KINDS)}")
        if options.get("layout") == "filmstrip" and any(o in MOVIE_KINDS for o in options["outputs"]):
            problems.append(
                f"{where}: the filmstrip layout is a still; its outputs can be png/filmstrip and "
                "exports, not mp4/gif"
            )
        if "gif" in options["outputs"]:
            from .render.video import gif_fps_ok

            fps = options.get("fps", 20)
            if isinstance(fps, int | float) and not gif_fps_ok(fps):
                problems.append(
                    f"{where}: gif at {fps} fps cannot be timed exactly (delays are centiseconds); "
                    "use 10, 20, 25 or 50 fps"
                )
        caption = raw.get("caption", ())
        caption = (caption,) if isinstance(caption, str) else tuple(str(c) for c in caption)
        span = raw.get("span")
        span_t = (
            tuple(int(x) for x in span.split(":")) if isinstance(span, str) and _span(span) is None else None
        )
        if any(t is None for t in tracks) or not isinstance(name, str):
            continue
        if isinstance(labels, list) and len(labels) == len(tracks):
            tracks = [
                TrackSpec(**{**t.__dict__, "label": lab}) for t, lab in zip(tracks, labels, strict=True)
            ]
        jobs.append(Job(name, tuple(tracks), options, caption, span_t, edit))  # type: ignore[arg-type]
    if problems:
        raise RecipeError(path, problems)
    return Recipe(
        path,
        str(head.get("name", path.stem)),
        str(head.get("description", "")),
        tuple(jobs),
        sha256_bytes(data_bytes),
    )


# -------------------------------------------------------------------------------------------- shards
def parse_shard(text: str) -> tuple[int, int]:
    """'i/N' (0 ≤ i < N) → (i, N)."""
    m = re.match(r"^(\d+)/(\d+)$", str(text).strip())
    if not m or not 0 <= int(m[1]) < int(m[2]):
        raise InputError(
            f"--shard {text!r}: expected i/N with 0 <= i < N (e.g. 0/4, as $SLURM_ARRAY_TASK_ID/N)"
        )
    return int(m[1]), int(m[2])


def shard_jobs(jobs: Sequence[Job], shard: tuple[int, int] = (0, 1)) -> list[Job]:
    """The jobs of shard i of N: every N-th job of the recipe's order, starting at i."""
    i, n = shard
    return list(jobs[i::n])


# ------------------------------------------------------------------------------------------- running
class JobResult(NamedTuple):
    name: str
    status: str  # done | skipped
    outputs: dict[str, str]  # relative path → sha256
    record: dict


def _package_versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for pkg in (
        "pgr2m",
        "numpy",
        "torch",
        "pyrender-maintained",
        "PyOpenGL",
        "trimesh",
        "imageio-ffmpeg",
        "pillow",
        "usd-core",
    ):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            continue
    return out


def _model_digest(path: str) -> str:
    """The model's own hash (over all its parts: tokenizers, base, refine), as generated motions record it."""
    return _model(path).model_hash


def input_key(job: Job) -> tuple[str, dict]:
    """The job's input key and the hashes it was made from (files by content, models by weights)."""
    from . import __version__

    files: dict[str, str] = {}
    models: dict[str, str] = {}
    for t in job.tracks:
        if t.source == "motion":
            files[t.value] = sha256_file(t.value)
        if t.model:
            models[t.model] = _model_digest(t.model)
    if job.edit and job.edit.get("model"):
        models[job.edit["model"]] = _model_digest(job.edit["model"])
    spec = job.spec()
    payload = {
        "runner": RUNNER_VERSION,
        "pgr2m": __version__,
        "spec": spec,
        "files": sorted(files.values()),
        "models": sorted(models.values()),
    }
    key = sha256_bytes(json.dumps(payload, sort_keys=True, default=str).encode())
    return key, {"files": files, "models": models}


def _output_paths(job: Job, out: Path) -> dict[str, Path]:
    folder = out / job.name
    paths: dict[str, Path] = {}
    for kind in job.options["outputs"]:
        if kind in MOVIE_KINDS:
            paths[kind] = folder / f"{job.name}.{kind}"
        elif kind == "png":
            paths[kind] = folder / f"{job.name}.png"
        elif kind == "filmstrip":
            paths[kind] = folder / f"{job.name}_filmstrip.png"
    return paths


def _slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9]+", "-", text.replace("²", "2")).strip("-").lower()
    return s or "motion"


_MODELS: dict[str, Any] = {}


def _model(path: str):
    if path not in _MODELS:
        from .generate import TextToMotionModel

        _MODELS[path] = TextToMotionModel.load(path)
    return _MODELS[path]


def _make_motion(t: TrackSpec):
    if t.source == "motion":
        from .motion_io import load_motion

        return load_motion(t.value)
    if t.source == "procedural":
        from .procedural import PROCEDURAL_CLIPS

        return PROCEDURAL_CLIPS[t.value](**t.args)
    from .generate import generate

    return generate([t.value], _model(t.model), backend=t.backend, seconds=t.seconds, seed=t.seed)[0]


def _tracks(job: Job) -> tuple[list, tuple[int, int] | None, dict]:
    """(render tracks, marked span, facts for the record)."""
    from .render import Track, expand_parts

    motions = [_make_motion(t) for t in job.tracks]
    facts: dict[str, Any] = {"seeds": [t.seed for t in job.tracks if t.source == "prompt"]}
    span = job.span
    if job.edit is None:
        tracks = [
            Track(
                m,
                t.label,
                expand_parts(t.highlight, m.joint_names),
                t.color,
                bool(job.options.get("trail", False)),
            )
            for m, t in zip(motions, job.tracks, strict=True)
        ]
        return tracks, span, facts
    from .edit import edit
    from .render import parse_span

    spec = job.tracks[0]
    e = job.edit
    res = edit(
        motions[0],
        _model(e["model"]),
        frames=parse_span(e["frames"]),
        changes=e.get("changes", ()),
        instruction=e.get("instruction"),
        text=e.get("text"),
        residual=e.get("residual", "refine"),
        seed=int(e.get("seed", 0)),
    )
    facts["edit"] = res.report.summary()
    facts["seeds"].append(int(e.get("seed", 0)))
    hl = expand_parts(spec.highlight, res.motion.joint_names)
    trail = bool(job.options.get("trail", False))
    tracks = [
        Track(res.reconstruction, "before", frozenset(), spec.color, trail),
        Track(res.motion, "after", hl, None, trail),
    ]
    return tracks, (res.report.frame_start, res.report.frame_stop), facts


def _render_config(job: Job):
    from .render import CameraConfig, RenderConfig, StageConfig

    o = job.options
    w, h = (int(x) for x in o.get("size", "640x480").split("x"))
    return RenderConfig(
        width=w,
        height=h,
        fps=o.get("fps"),
        layout=o.get("layout", "grid"),
        camera=CameraConfig(mode=o.get("camera", "auto")),
        stage=StageConfig(shadows=bool(o.get("shadows", True))),
        captions=bool(o.get("captions", True)),
        filmstrip_poses=int(o.get("poses", 6)),
    )


def run_job(job: Job, out: str | os.PathLike, force: bool = False) -> JobResult:
    """Make one job's outputs under ``out/<job>/`` unless its record says they are up to date."""
    from dataclasses import replace

    out = Path(out)
    folder = out / job.name
    record_path = folder / "job.json"
    key, hashes = input_key(job)
    if not force and record_path.is_file():
        try:
            old = json.loads(record_path.read_text())
        except (OSError, json.JSONDecodeError):
            old = {}
        outs = old.get("outputs", {})
        if (
            old.get("input_key") == key
            and outs
            and all((out / rel).is_file() and sha256_file(out / rel) == h for rel, h in outs.items())
        ):
            return JobResult(job.name, "skipped", outs, old)
    t0 = time.perf_counter()
    tracks, span, facts = _tracks(job)
    config = _render_config(job)
    caption = list(job.caption)
    if not caption:
        texts = {str(tr.motion.metadata.get("text", "")) for tr in tracks}
        if len(texts) == 1 and "" not in texts:
            caption = [f"\u201c{texts.pop()}\u201d"]
    from .render import render_to_file

    written: list[Path] = []
    for kind, path in _output_paths(job, out).items():
        cfg = replace(config, layout="filmstrip") if kind == "filmstrip" else config
        written.append(render_to_file(tracks, path, cfg, caption, span).path)
    exports = [k for k in job.options["outputs"] if k in EXPORT_KINDS]
    if exports:
        used: set[str] = set()
        for tr in tracks:
            slug = _slug(tr.label)
            while slug in used:
                slug += "-2"
            used.add(slug)
            for kind in exports:
                path = folder / "motions" / f"{slug}.{kind}"
                if kind == "npz":
                    written.append(tr.motion.save(path))
                else:
                    from .exporters import export

                    written.append(export(tr.motion, path))
    outputs = {str(p.relative_to(out)): sha256_file(p) for p in written}
    record = {
        "job": job.name,
        "input_key": key,
        "inputs": hashes,
        "outputs": outputs,
        "model_hashes": sorted(
            {
                str(tr.motion.metadata.get("model_hash"))
                for tr in tracks
                if tr.motion.metadata.get("model_hash")
            }
        ),
        "seconds": round(time.perf_counter() - t0, 3),
        "render_backend": _backend_name(),
        **facts,
    }
    write_text_atomic(record_path, json.dumps(record, indent=2, sort_keys=True) + "\n")
    return JobResult(job.name, "done", outputs, record)


def _backend_name() -> str | None:
    from .render import current_backend

    backend = current_backend()
    return backend.name if backend else None


def _worker_init() -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")  # llvmpipe: one thread per worker process scales better
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def _run_in_worker(job: Job, out: str, force: bool) -> JobResult:
    return run_job(job, out, force)


def write_manifest(recipe: Recipe, out: str | os.PathLike) -> Path:
    """``out/manifest.json`` from every job record present (shards running elsewhere add theirs)."""
    out = Path(out)
    jobs = {}
    for job in recipe.jobs:
        p = out / job.name / "job.json"
        if p.is_file():
            try:
                jobs[job.name] = json.loads(p.read_text())
            except json.JSONDecodeError:
                continue
    manifest = {
        "recipe": {"name": recipe.name, "path": str(recipe.path), "sha256": recipe.sha256},
        "runner": RUNNER_VERSION,
        "packages": _package_versions(),
        "render_backend": _backend_name(),
        "jobs": jobs,
        "missing": [j.name for j in recipe.jobs if j.name not in jobs],
    }
    return write_text_atomic(out / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")


def run_recipe(
    recipe: Recipe | str | os.PathLike,
    out: str | os.PathLike,
    workers: int = 1,
    shard: tuple[int, int] = (0, 1),
    force: bool = False,
    progress: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Validate (when given a path), then run this shard's jobs; ``progress(result)`` after each job."""
    if not isinstance(recipe, Recipe):
        recipe = load_recipe(recipe)
    if workers < 1:
        raise InputError(f"--workers must be ≥ 1; got {workers}")
    jobs = shard_jobs(recipe.jobs, shard)
    results: list[JobResult] = []
    if workers == 1 or len(jobs) <= 1:
        for job in jobs:
            res = run_job(job, out, force)
            results.append(res)
            if progress:
                progress(res)
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init) as pool:
            futures = {pool.submit(_run_in_worker, job, str(out), force): job.name for job in jobs}
            done: dict[str, JobResult] = {}
            for fut in as_completed(futures):
                res = fut.result()
                done[res.name] = res
                if progress:
                    progress(res)
        results = [done[j.name] for j in jobs]
    write_manifest(recipe, out)
    return results
