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
    motion = "clips/wave.npz"       #   motion = a file pgr2m.data.motion_io reads (relative to the recipe)
    [[job.track]]
    prompt = "a person waves"       #   prompt + model/backend/seed/seconds: generation

A job with an ``[job.edit]`` table (``frames = "a:b"``, ``instruction`` and/or ``changes``, ``residual``, ``seed``)
edits its one source and shows before/after, with the span on the timeline and ``highlight`` tinting the edited
parts. ``outputs``: mp4, gif, png (a still, or the filmstrip layout), filmstrip (key poses, PNG) and per-track
exports npz, bvh, usd, usda, usdc, usdz, glb, gltf, fbx (FBX needs Blender's bpy: exporters/fbx.py); with
``character = "hero.glb"`` (relative to the recipe) the exports are retargeted onto that character.

Running validates the whole recipe first (unknown keys, wrong types, missing files and models: every problem, one
line each, nothing run), then runs the jobs of ``shard`` i/N (round-robin over the recipe's job order), each
output written atomically. ``DIR/<job>/job.json`` records the job's input key (the job spec, input-file and model
hashes, the pgr2m version); a job whose key and output hashes match is skipped. ``DIR/manifest.json`` gathers the
recipe hash, package versions, seeds, model hashes and output hashes of every finished job.

Contents:

* :mod:`.schema` — format and runner versions, output kinds, :class:`RecipeError`, the key tables
  (``JOB_KEYS``, ``TRACK_KEYS``, ``EDIT_KEYS``, ``RECIPE_KEYS``) and the resolved specs :class:`TrackSpec`,
  :class:`Job`, :class:`Recipe`;
* :mod:`.loading` — :func:`load_recipe`: whole-recipe validation (every problem, one line each) into a
  :class:`Recipe`;
* :mod:`.runner` — shards (:func:`parse_shard`, :func:`shard_jobs`), input keys, :func:`run_job` and
  :class:`JobResult`, ``manifest.json`` and :func:`run_recipe` (serial or worker processes);
* :mod:`.outputs` — a job's output paths and render settings, its outputs made in a staging folder and moved
  in all or none;
* :mod:`.pool` — :func:`~pgr2m.recipe.pool.run_in_workers`: spawned worker processes, the unfinished jobs run
  once more when a worker dies, :class:`~pgr2m.recipe.pool.WorkerCrash` when one dies again.
"""

# ``__all__`` is the API; the ``X as X`` imports keep the other public names of the former single module
# importable from here.
from pgr2m.recipe.loading import load_recipe
from pgr2m.recipe.runner import JobResult, parse_shard, run_recipe, shard_jobs
from pgr2m.recipe.runner import input_key as input_key
from pgr2m.recipe.runner import run_job as run_job
from pgr2m.recipe.runner import write_manifest as write_manifest
from pgr2m.recipe.schema import BACKEND_LABELS as BACKEND_LABELS
from pgr2m.recipe.schema import (
    EDIT_KEYS,
    JOB_KEYS,
    OUTPUT_KINDS,
    TRACK_KEYS,
    Job,
    Recipe,
    RecipeError,
    TrackSpec,
)
from pgr2m.recipe.schema import EXPORT_KINDS as EXPORT_KINDS
from pgr2m.recipe.schema import IMAGE_KINDS as IMAGE_KINDS
from pgr2m.recipe.schema import MOVIE_KINDS as MOVIE_KINDS
from pgr2m.recipe.schema import RECIPE_FORMAT as RECIPE_FORMAT
from pgr2m.recipe.schema import RECIPE_KEYS as RECIPE_KEYS
from pgr2m.recipe.schema import RUNNER_VERSION as RUNNER_VERSION
from pgr2m.recipe.schema import Key as Key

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
