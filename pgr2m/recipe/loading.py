"""Reading and validating a recipe, all problems reported at once.

:func:`load_recipe` parses the TOML, checks every table against the key tables of :mod:`.schema` (unknown
keys, wrong types, bad values), resolves motion files and models relative to the recipe, checks procedural
arguments (types, ranges, and that the clip can be made) and edit specs, reads every motion file and validates
each job's render settings exactly as ``recipe run`` will (so ``recipe check`` passing means the run will not
fail on its inputs), and either returns a :class:`~.schema.Recipe` of resolved jobs or raises one
:class:`~.schema.RecipeError` listing every problem (nothing is run).
"""

from __future__ import annotations

import inspect
import os
import tomllib
from pathlib import Path
from typing import Any

from pgr2m.errors import InputError
from pgr2m.files import read_bytes, sha256_bytes
from pgr2m.recipe.schema import (
    _SHARED,
    _SOURCES,
    BACKEND_LABELS,
    EDIT_KEYS,
    JOB_KEYS,
    MAX_FPS,
    MAX_SECONDS,
    MOVIE_KINDS,
    OUTPUT_KINDS,
    RECIPE_KEYS,
    TRACK_KEYS,
    Job,
    Key,
    Recipe,
    RecipeError,
    TrackSpec,
    _span,
)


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
        from pgr2m.pipeline.bundle import default_model_path

        found = default_model_path()
        if found is None:
            problems.append(
                f"{where}: model = 'default' but the built-in default model is not installed "
                "(pgr2m/weights/default); generation needs a trained model ('pgr2m train …')"
            )
            return None
        return str(found)
    path = (base / value).resolve()
    if not path.exists():
        problems.append(f"{where}: model {value!r} not found ({path}); generation needs a trained model")
        return None
    try:
        from pgr2m.model.checkpoint import resolve_run

        if not (path / "model.json").exists():  # a model bundle names its parts itself
            resolve_run(path)
    except ImportError:
        problems.append(f"{where}: generation needs pgr2m.pipeline.generate, which is not available")
        return None
    except InputError as exc:
        problems.append(f"{where}: model {value!r}: {exc}")
        return None
    return str(path)


def _check_procedural(name: str, args: dict, where: str, problems: list[str]) -> None:
    from pgr2m.data.procedural import PROCEDURAL_CLIPS

    if name not in PROCEDURAL_CLIPS:
        problems.append(
            f"{where}: procedural = {name!r} is unknown; expected one of {', '.join(PROCEDURAL_CLIPS)}"
        )
        return
    sig = inspect.signature(PROCEDURAL_CLIPS[name])
    try:
        sig.bind(**args)
    except TypeError as exc:
        problems.append(f"{where}: args {args!r} do not fit procedural {name!r} ({exc})")
        return
    for k, v in args.items():  # the type of each default says what a value must be
        default = sig.parameters[k].default
        if isinstance(default, int | float) and not isinstance(default, bool):
            if isinstance(v, bool) or not isinstance(v, int | float):
                problems.append(f"{where}: args.{k} = {v!r} has the wrong type; expected a number")
                return
            hi = MAX_SECONDS if k == "seconds" else (MAX_FPS if k == "fps" else 1e4)
            lo_ok = v > 0 if k in ("seconds", "fps") else v >= -1e4
            if not (lo_ok and v <= hi):
                low = "> 0" if k in ("seconds", "fps") else ">= -10000"
                problems.append(f"{where}: args.{k} = {v!r}: expected a finite number {low} and <= {hi:g}")
                return
        elif isinstance(default, str) and not isinstance(v, str):
            problems.append(f"{where}: args.{k} = {v!r} has the wrong type; expected a string")
            return
    try:  # cheap at these sizes: the run makes exactly this clip
        PROCEDURAL_CLIPS[name](**args)
    except (InputError, ValueError, TypeError) as exc:
        problems.append(f"{where}: procedural {name!r} with args {args!r}: {exc}")


def _check_motion_file(path: Path, where: str, problems: list[str], t2m: bool = False) -> None:
    """Read the motion file as the run will, so a bad one fails the check, not the run."""
    from pgr2m.data.motion_io import load_motion

    try:
        load_motion(path, t2m=t2m)
    except InputError as exc:
        problems.append(f"{where}: motion {exc}")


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
    if src == "timeline" and isinstance(value, list | str):          # one long shot (pgr2m.pipeline.shots)
        from pgr2m.pipeline.timeline import parse_timeline

        try:
            segs = parse_timeline(value)
            value = "; ".join(f"{g.start_s:g}-{g.end_s:g}: {g.text}" for g in segs)
        except InputError as exc:
            problems.append(f"{where}: {exc}")
            return None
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
        else:
            _check_motion_file(path, where, problems, t2m="edit" in job)
        value = str(path)
        label = label or Path(value).stem
    elif src == "procedural":
        args = raw.get("args", job.get("args", {}))
        if isinstance(args, dict):
            seconds = _number(opt("seconds"), float, None)
            if "seconds" not in args and seconds is not None and value in ("walk", "wave", "squat"):
                args = {**args, "seconds": seconds}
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
        seed=_number(opt("seed", 0), int, 0),
        seconds=_number(opt("seconds"), float, None),
        guidance=_number(opt("guidance"), float, None),
        highlight=tuple(opt("highlight", ())) if isinstance(opt("highlight", ()), list | tuple) else (),
        color=_tuple(raw.get("color")),
        cleanup=bool(opt("cleanup", True)),
    )


def _number(v: Any, kind: type, fallback: Any) -> Any:
    """``kind(v)`` for a number; ``fallback`` for anything else (its type problem is already reported)."""
    return kind(v) if isinstance(v, int | float) and not isinstance(v, bool) else fallback


def _tuple(v: Any) -> tuple | None:
    if not isinstance(v, list | tuple) or not all(isinstance(x, int | float) for x in v):
        return None  # the type problem is already reported
    return tuple(float(x) for x in v)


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
        from pgr2m.pipeline.instructions import parse_instruction
        from pgr2m.posecodes.editing import parse_edit_spec
    except ImportError:
        problems.append(f"{where}: editing needs pgr2m.pipeline.edit, which is not available")
        return None
    if isinstance(raw.get("instruction"), str):
        try:
            parse_instruction(raw["instruction"])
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


def _check_render(job: Job, where: str, problems: list[str]) -> None:
    """Return the render settings the run will use, validated the way the renderer does."""
    from pgr2m.recipe.outputs import render_config

    if any(p.startswith(where) for p in problems):  # its keys are already reported
        return
    try:
        render_config(job).validate()
    except (InputError, ValueError, TypeError) as exc:
        problems.append(f"{where}: {exc}")


def load_recipe(path: str | os.PathLike) -> Recipe:
    """Read and validate a recipe; raises :class:`RecipeError` listing every problem."""
    path = Path(path)
    data_bytes = read_bytes(path, "a recipe .toml file")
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
        elif shorthand in (["prompt"], ["timeline"]) and "backends" in raw and isinstance(raw["backends"], list):
            for k, b in enumerate(raw["backends"]):
                tracks.append(
                    _track(
                        {shorthand[0]: raw[shorthand[0]], "backend": b},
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
        if isinstance(options.get("character"), str):  # pgr2m retarget's character, for the exports
            char = (base / options["character"]).resolve()
            if not char.is_file():
                problems.append(f"{where}: character file {options['character']!r} not found ({char})")
            options["character"] = str(char)
        if options["outputs"] == []:
            problems.append(f"{where}: outputs is empty; expected any of {', '.join(OUTPUT_KINDS)}")
        if options.get("layout") == "filmstrip" and any(o in MOVIE_KINDS for o in options["outputs"]):
            problems.append(
                f"{where}: the filmstrip layout is a still; its outputs can be png/filmstrip and "
                "exports, not mp4/gif"
            )
        if "gif" in options["outputs"]:
            from pgr2m.render.video import gif_fps_ok

            fps = options.get("fps", 20)
            if isinstance(fps, int | float) and not gif_fps_ok(fps):
                problems.append(
                    f"{where}: gif at {fps} fps cannot be timed exactly (delays are centiseconds); "
                    "use 10, 20, 25 or 50 fps"
                )
        caption = raw.get("caption", ())
        caption = (caption,) if isinstance(caption, str) else (
            tuple(str(c) for c in caption) if isinstance(caption, list) else ())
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
        job = Job(name, tuple(tracks), options, caption, span_t, edit)  # type: ignore[arg-type]
        _check_render(job, where, problems)
        jobs.append(job)
    if problems:
        raise RecipeError(path, problems)
    return Recipe(
        path,
        str(head.get("name", path.stem)),
        str(head.get("description", "")),
        tuple(jobs),
        sha256_bytes(data_bytes),
        head.get("threads"),
        head.get("precision", "fp32"),
    )
