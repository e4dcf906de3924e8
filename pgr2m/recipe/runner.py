"""Running recipes, resumable and sharded.

This module holds shards (``i/N``, round-robin over the recipe's job order), each job's input key (the job spec,
input-file and model hashes, the pgr2m version, ``RUNNER_VERSION``), :func:`run_job` (skipped when its
``job.json`` record and output hashes still match, otherwise motions made, then rendered and exported by
:mod:`pgr2m.recipe.outputs`),
``manifest.json`` and :func:`run_recipe` (serially or in spawned worker processes, :mod:`pgr2m.recipe.pool`: a job
a dead worker left unfinished is run once more; the worker functions stay at module level so that they pickle).
"""

from __future__ import annotations

import json
import logging
import os
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from pgr2m.errors import InputError
from pgr2m.files import sha256_bytes, sha256_file, staging_folder, write_text_atomic
from pgr2m.recipe.loading import load_recipe
from pgr2m.recipe.outputs import backend_name, make_outputs, move_in, render_config
from pgr2m.recipe.schema import EXPORT_KINDS, RUNNER_VERSION, Job, Recipe, TrackSpec

log = logging.getLogger(__name__)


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
    """Select the jobs of shard i of N: every N-th job of the recipe's order, starting at i."""
    i, n = shard
    return list(jobs[i::n])


# ------------------------------------------------------------------------------------------- running
class JobResult(NamedTuple):
    """One job's outcome: done or skipped, its outputs with their hashes, and its ``job.json`` record."""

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
    """Return the model's own hash (over all its parts: tokenizers, base, refine), as generated motions record it."""
    return _model(path).model_hash


def _measured_guidance(path: str) -> dict[str, float]:
    """Return the guidance the model's vocabulary measured per (action, style), which its prompts sample with."""
    model = _model(path)
    return model.vocabulary.guidance_table(model.model_hash) if model.vocabulary is not None else {}


def _precision() -> str:
    return _PRECISION[0]


def input_key(job: Job) -> tuple[str, dict]:
    """Compute the job's input key and the hashes it is made from (files by content, models by weights)."""
    from pgr2m import __version__

    files: dict[str, str] = {}
    models: dict[str, str] = {}
    for t in job.tracks:
        if t.source == "motion":
            files[t.value] = sha256_file(t.value)
        if t.model:
            models[t.model] = _model_digest(t.model)
    if job.edit and job.edit.get("model"):
        models[job.edit["model"]] = _model_digest(job.edit["model"])
    if job.options.get("character"):
        files[job.options["character"]] = sha256_file(job.options["character"])
    spec = job.spec()
    payload = {
        "runner": RUNNER_VERSION,
        "pgr2m": __version__,
        "spec": spec,
        "files": sorted(files.values()),
        "models": sorted(models.values()),
    }
    if _precision() != "fp32":          # int8 outputs are other outputs; fp32 keys stay as they were
        payload["precision"] = _precision()
    guidance = {h: g for h, g in ((models[p], _measured_guidance(p)) for p in models) if g}
    if guidance:                        # a measured guidance changes what its prompts sample; others keep their keys
        payload["measured_guidance"] = guidance
    key = sha256_bytes(json.dumps(payload, sort_keys=True, default=str).encode())
    return key, {"files": files, "models": models}


_MODELS: dict[str, Any] = {}
_THREADS: list[int | None] = [None]   # this process's thread count per generation stage (run_recipe sets it)
_PRECISION: list[str] = ["fp32"]      # this process's Transformer precision (run_recipe sets it)


def _model(path: str):
    """Return the loaded model at ``path`` (kept) at this process's precision (its int8 copy is kept too)."""
    if path not in _MODELS:
        from pgr2m.pipeline.text_to_motion import TextToMotionModel

        _MODELS[path] = TextToMotionModel.load(path)
    return _MODELS[path].with_precision(_precision())


def _make_motion(t: TrackSpec):
    if t.source == "motion":
        from pgr2m.data.motion_io import load_motion

        return load_motion(t.value)
    if t.source == "procedural":
        from pgr2m.data.procedural import PROCEDURAL_CLIPS

        return PROCEDURAL_CLIPS[t.value](**t.args)
    from pgr2m.pipeline.generate import DEFAULT_CLEANUP, generate

    if t.source == "timeline":                      # one long shot (pgr2m.pipeline.shots)
        from pgr2m.pipeline.shots import generate_shot

        return generate_shot(t.value, _model(t.model), backend=t.backend, seed=t.seed, guidance=t.guidance,
                             threads=_THREADS[0], cleanup=DEFAULT_CLEANUP if t.cleanup else None)
    return generate([t.value], _model(t.model), backend=t.backend, seconds=t.seconds, seed=t.seed,
                    guidance=t.guidance, threads=_THREADS[0], cleanup=DEFAULT_CLEANUP if t.cleanup else None)[0]


def _check_out(recipe: Recipe, out: Path, force: bool) -> None:
    """Refuse an ``out`` folder that holds another recipe's outputs (its ``manifest.json``) unless ``force``."""
    manifest = out / "manifest.json"
    if force or not manifest.is_file():
        return
    try:
        theirs = json.loads(manifest.read_text()).get("recipe", {})
    except (json.JSONDecodeError, OSError, AttributeError):
        theirs = {}
    if not isinstance(theirs, dict):
        theirs = {}
    if theirs.get("name") not in (None, recipe.name):
        raise InputError(f"--out {out}: it holds the outputs of recipe {theirs.get('name')!r} ({manifest}); a run "
                         f"of {recipe.name!r} would replace jobs of the same name and its manifest — give another "
                         "--out, or --force to run into it anyway")


def check_lengths(jobs: list[Job]) -> None:
    """Refuse (InputError naming the job) a prompt track asking more seconds than its model writes at once."""
    from pgr2m.pipeline.generate import check_seconds
    from pgr2m.pipeline.text_to_motion import TextToMotionModel

    for job in jobs:
        for t in job.tracks:
            if t.source == "prompt" and t.seconds is not None:
                model = _model(t.model)
                if not isinstance(model, TextToMotionModel):     # (a stand-in, in tests)
                    continue
                try:
                    check_seconds(model, t.seconds)
                except InputError as exc:
                    raise InputError(f"job {job.name!r}, track {t.label!r}: {exc}") from None


def check_characters(jobs: list[Job]) -> None:
    """Refuse (InputError naming the job) a character its exports go onto that cannot be read, before any job.

    A broken character was found only after that job's movie had been rendered, and the jobs after it were
    never made (an audit). Each character is read once (an .fbx through Blender: seconds)."""
    from pgr2m.character import read_character

    seen: set[str] = set()
    for job in jobs:
        char = job.options.get("character")
        if not char or char in seen or not any(k in EXPORT_KINDS and k != "npz" for k in job.options["outputs"]):
            continue
        seen.add(char)
        try:
            read_character(char)
        except InputError as exc:
            raise InputError(f"job {job.name!r}: its character cannot be read: {exc}") from None


def check_vocabulary(jobs: list[Job]) -> None:
    """Refuse (InputError naming each) the jobs' prompts their models do not know or do poorly, per backend."""
    from pgr2m.pipeline.generate import vocabulary_matches
    from pgr2m.pipeline.shots import parse_timeline

    asked: dict[tuple[str, str], list[str]] = {}
    for job in jobs:
        for t in job.tracks:
            if t.source == "prompt":
                asked.setdefault((t.model, t.backend), []).append(t.value)
            elif t.source == "timeline":
                asked.setdefault((t.model, t.backend), []).extend(s.text for s in parse_timeline(t.value))
        if job.edit is not None and job.edit.get("text"):
            asked.setdefault((job.edit["model"], "pgr2m"), []).append(job.edit["text"])
    for (path, backend), texts in asked.items():
        vocabulary_matches(_model(path), list(dict.fromkeys(texts)), backend, strict=True)


def _tracks(job: Job) -> tuple[list, tuple[int, int] | None, dict]:
    """(render tracks, marked span, facts for the record)."""
    from pgr2m.render import Track, expand_parts

    motions = [_make_motion(t) for t in job.tracks]
    made = [(t, m) for t, m in zip(job.tracks, motions, strict=True) if t.source in ("prompt", "timeline")]
    facts: dict[str, Any] = {"seeds": [t.seed for t, _ in made]}
    if made:         # the base's scale per track (a timeline: per segment), a measured one where it applied
        facts["guidance"] = [[r["guidance"] for r in m.metadata["timeline"]] if m.metadata.get("timeline")
                             else m.metadata.get("guidance") for _, m in made]
    known = {str(m.metadata["text"]): m.metadata["vocabulary"] for m in motions if "vocabulary" in m.metadata}
    known.update({r["text"]: r["vocabulary"] for m in motions for r in m.metadata.get("timeline") or []
                  if "vocabulary" in r})
    if known:
        facts["vocabulary"] = known                          # each prompt's nearest training captions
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
    from pgr2m.pipeline.edit import edit
    from pgr2m.render import parse_span

    spec = job.tracks[0]
    e = job.edit
    from pgr2m.data.motion_io import to_t2m

    res = edit(
        to_t2m(motions[0], spec.value),
        _model(e["model"]),
        frames=parse_span(e["frames"]),
        changes=e.get("changes", ()),
        instruction=e.get("instruction"),
        text=e.get("text"),
        residual=e.get("residual", "refine"),
        seed=int(e.get("seed", 0)),
        threads=_THREADS[0],
        blend=e.get("blend"),
        cleanup=bool(job.options.get("cleanup", True)),
    )
    facts["edit"] = res.report.summary()
    asked = (res.motion.metadata.get("edit") or {}).get("vocabulary")
    if asked:                                                # the edit's own caption (edit.text)
        facts.setdefault("vocabulary", {})[e["text"]] = asked
    facts["seeds"].append(int(e.get("seed", 0)))
    hl = expand_parts(spec.highlight, res.motion.joint_names)
    trail = bool(job.options.get("trail", False))
    asked = e.get("instruction") or "; ".join(e.get("changes", ()))
    tracks = [
        Track(res.before, "before (the source)", frozenset(), spec.color, trail),
        Track(res.motion, f'after: "{asked}"', hl, None, trail),
    ]
    return tracks, (res.report.frame_start, res.report.frame_stop), facts


def run_job(job: Job, out: str | os.PathLike, force: bool = False) -> JobResult:
    """Make one job's outputs under ``out/<job>/`` unless its record says they are up to date.

    The outputs are all made before any replaces the last run's: a job that fails leaves them as they were."""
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
    try:
        tracks, span, facts = _tracks(job)
    except InputError as exc:                 # found only once its motions are made: say which job (an audit)
        raise InputError(f"job {job.name!r}: {exc}") from None
    config = render_config(job)
    caption = list(job.caption)
    shot = all(tr.motion.metadata.get("timeline") for tr in tracks)   # the frame's own segment is captioned
    if not caption and not shot:
        texts = {str(tr.motion.metadata.get("text", "")) for tr in tracks}
        if len(texts) == 1 and "" not in texts:
            caption = [f"\u201c{texts.pop()}\u201d"]
    if not job.caption:
        if job.edit is not None and span is not None:      # the instruction in the frame
            asked = job.edit.get("instruction") or "; ".join(job.edit.get("changes", ()))
            caption.append(f"edit, frames {span[0]}:{span[1]}: \u201c{asked}\u201d")
    with staging_folder(out, job.name) as stage:     # beside the job's folder: relative paths in outputs hold
        try:
            made = make_outputs(job, out, tracks, config, caption, span, stage)
        except InputError as exc:                         # name the output, not its place in the staging folder
            raise InputError(f"job {job.name!r}: " + str(exc).replace(str(stage), str(folder))) from None
        move_in(made, stage, folder)                      # all made: only now do they replace the last run's
    outputs = {str(p.relative_to(out)): sha256_file(p) for p in made}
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
        "precision": _precision(),
        "seconds": round(time.perf_counter() - t0, 3),
        "render_backend": backend_name(),
        **facts,
    }
    write_text_atomic(record_path, json.dumps(record, indent=2, sort_keys=True) + "\n")
    return JobResult(job.name, "done", outputs, record)


def _worker_init(threads: int | None = None, precision: str = "fp32") -> None:
    os.environ.setdefault("LP_NUM_THREADS", "1")  # llvmpipe: one thread per worker process scales better
    os.environ.setdefault("PGR2M_RENDER_WORKERS", "1")  # the jobs already fill the cores: one process a movie
    _THREADS[0] = threads
    _PRECISION[0] = precision
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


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
        "render_backend": backend_name(),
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
    threads: int | None = None,
    precision: str | None = None,
    strict_vocabulary: bool = False,
) -> list[JobResult]:
    """Validate (when given a path), then run this shard's jobs; ``progress(result)`` after each job.

    ``threads`` (else the recipe's ``threads``, else chosen per stage): CPU threads of each generation stage,
    split between the ``workers`` so that they never ask for more threads than cores. ``precision`` (else the
    recipe's ``precision``, else fp32): the base and refine Transformers' weights, ``"fp32"`` or ``"int8"``
    (part of each job's input key when not fp32, and recorded in its ``job.json``). ``strict_vocabulary``: before
    any job runs, refuse the shard if one of its prompts (a track's, a timeline segment's, an edit's text) is one
    its model does not know or was measured to do poorly (:func:`check_vocabulary`)."""
    if not isinstance(recipe, Recipe):
        recipe = load_recipe(recipe)
    if workers < 1:
        raise InputError(f"--workers must be ≥ 1; got {workers}")
    if threads is not None and threads < 1:
        raise InputError(f"--threads must be ≥ 1; got {threads}")
    threads = threads if threads is not None else recipe.threads
    if precision is not None:
        from pgr2m.pipeline.text_to_motion import check_precision

        check_precision(precision)
    precision = precision if precision is not None else recipe.precision
    jobs = shard_jobs(recipe.jobs, shard)
    _check_out(recipe, Path(out), force)
    check_lengths(jobs)
    check_characters(jobs)
    if strict_vocabulary:
        check_vocabulary(jobs)
    per_worker = None if threads is None else max(1, threads // max(1, min(workers, len(jobs))))
    results: list[JobResult] = []
    if workers == 1 or len(jobs) <= 1:
        _THREADS[0], _PRECISION[0] = threads, precision
        try:
            for job in jobs:
                res = run_job(job, out, force)
                results.append(res)
                if progress:
                    progress(res)
        finally:
            _THREADS[0], _PRECISION[0] = None, "fp32"
    else:
        from functools import partial

        from pgr2m.recipe.pool import run_in_workers

        done = run_in_workers(jobs, partial(run_job, out=str(out), force=force), workers,
                              initializer=_worker_init, initargs=(per_worker, precision), on_result=progress)
        results = [done[j.name] for j in jobs]
    write_manifest(recipe, out)
    return results
