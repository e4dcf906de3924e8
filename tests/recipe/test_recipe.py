"""Recipe runner contracts: whole-recipe validation, outputs + manifest, resume skips, shards partition the jobs."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

if importlib.util.find_spec("pyrender") is None:  # not importorskip: importing it would load OpenGL too early
    pytest.skip("needs the render extra (pyrender)", allow_module_level=True)

from pgr2m.cli import main  # noqa: E402
from pgr2m.errors import InputError  # noqa: E402
from pgr2m.files import sha256_file  # noqa: E402
from pgr2m.recipe import RecipeError, load_recipe, parse_shard, run_recipe, shard_jobs  # noqa: E402

RECIPES = Path(__file__).resolve().parents[2] / "recipes"


def _small_copy(tmp_path: Path) -> Path:
    """The shipped procedural recipe at thumbnail size and 1 s clips (same jobs, same kinds of output)."""
    text = (RECIPES / "procedural.toml").read_text()
    text = text.replace('size = "640x480"', 'size = "160x120"').replace('size = "800x240"', 'size = "240x80"')
    text = text.replace("seconds = 3.0", "seconds = 1.0").replace("seconds = 4.0", "seconds = 1.0")
    text = text.replace('span = "20:40"', 'span = "5:15"')          # inside the 1 s clips (20 frames)
    path = tmp_path / "procedural.toml"
    path.write_text(text)
    return path


def test_shipped_procedural_recipe_validates():
    recipe = load_recipe(RECIPES / "procedural.toml")
    kinds = {k for job in recipe.jobs for k in job.options["outputs"]}
    assert {"mp4", "gif", "png"} <= kinds
    assert {job.options.get("layout", "grid") for job in recipe.jobs} == {"grid", "overlay", "filmstrip"}


@pytest.mark.parametrize("name", ["fig5", "fig6", "gallery"])
def test_model_recipes_validate_or_say_a_model_is_needed(name):
    try:
        recipe = load_recipe(RECIPES / f"{name}.toml")
    except RecipeError as exc:
        assert exc.problems and all("trained model" in p for p in exc.problems), exc.problems
        return
    assert all(t.source == "prompt" for job in recipe.jobs for t in job.tracks)


def test_fig_recipes_use_prompts_the_built_in_model_knows():
    from pgr2m.pipeline.bundle import default_model_path
    from pgr2m.pipeline.generate import TextToMotionModel

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    fig5 = (RECIPES / "fig5.toml").read_text()
    assert 'backends = ["como", "pgr2m"]' in fig5
    model = TextToMotionModel.load("default")
    def prompts(*names):
        return sorted({t.value for name in names for job in load_recipe(RECIPES / f"{name}.toml").jobs
                       for t in job.tracks if t.source == "prompt"})

    for m in model.vocabulary.match(prompts("fig5", "fig6"), model.text_encoder):    # figures: well known
        assert m.known and not m.rare, (m.text, m.nearest)
    gallery = prompts("gallery")                  # the gallery shows the vocabulary, rare actions included
    assert len(gallery) >= 10 and all(m.known for m in model.vocabulary.match(gallery, model.text_encoder))
    from pgr2m.recipe.runner import check_vocabulary

    for name in ("fig5", "fig6", "gallery", "longshot"):       # none measured poor: --strict-vocabulary runs them
        check_vocabulary(load_recipe(RECIPES / f"{name}.toml").jobs)
    fig6 = (RECIPES / "fig6.toml").read_text()
    assert "this person bends forward as if to bow." in fig6 and "closer to the body" in fig6


def test_every_problem_is_reported_and_nothing_runs(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("""
[recipe]
name = "bad"
colour = "red"

[defaults]
size = "huge"

[[job]]
name = "a"
lyout = "grid"
fps = "fast"
procedural = "moonwalk"

[[job]]
name = "a"
motion = "missing.npz"
span = "9:3"

[[job]]
name = "b"
prompt = "a person waves"
model = "no/such/run"

[[job]]
name = "c"
outputs = ["mp4", "webm"]
  [[job.track]]
  procedural = "walk"
  prompt = "also a prompt"

[[job]]
name = "d"
procedural = "walk"
outputs = []
""")
    out = tmp_path / "out"
    with pytest.raises(RecipeError) as info:
        run_recipe(bad, out)
    text = "\n".join(info.value.problems)
    for needle in (
        "unknown key 'colour'",
        "size = 'huge'",
        "unknown key 'lyout'",
        "fps = 'fast' has the wrong type",
        "procedural = 'moonwalk' is unknown",
        "used by another job",
        "missing.npz",
        "span = '9:3'",
        "trained model",
        "webm",
        "exactly one source",
        "outputs is empty",
    ):
        assert needle in text, f"{needle!r} not reported in:\n{text}"
    assert len(info.value.problems) >= 12
    assert not out.exists()
    assert main(["recipe", "run", str(bad), "--out", str(out)]) == 2


def test_prompt_and_edit_need_a_model(tmp_path):
    r = tmp_path / "r.toml"
    r.write_text(
        '[[job]]\nname = "x"\nprompt = "a person bows"\n  [job.edit]\n  frames = "4:8"\n'
        '  instruction = "the hands slightly closer to the body"\n'
    )
    with pytest.raises(RecipeError) as info:
        load_recipe(r)
    assert any("prompt needs a model" in p for p in info.value.problems)
    assert any("editing needs a model" in p for p in info.value.problems)


def test_run_writes_outputs_and_manifest_then_skips_unchanged_work(tmp_path):
    import imageio.v3 as iio

    recipe_path = _small_copy(tmp_path)
    out = tmp_path / "out"
    first = run_recipe(recipe_path, out)
    assert [r.status for r in first] == ["done"] * 4
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["recipe"]["sha256"] == sha256_file(recipe_path)
    assert "numpy" in manifest["packages"] and manifest["missing"] == []
    for job in manifest["jobs"].values():
        for rel, digest in job["outputs"].items():
            assert sha256_file(out / rel) == digest
    mp4 = out / "walk-vs-squat" / "walk-vs-squat.mp4"
    assert len(list(iio.imiter(mp4))) == 20  # 1 s at 20 fps
    assert (out / "walk-vs-squat" / "motions" / "walk.bvh").read_text().startswith("HIERARCHY")
    assert (out / "key-poses" / "key-poses.png").is_file()
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != "manifest.json"}

    second = run_recipe(recipe_path, out)
    assert [r.status for r in second] == ["skipped"] * 4
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps

    # change one job: only it is made again; a damaged output is remade too
    recipe_path.write_text(recipe_path.read_text().replace("walk vs squat", "walk and squat"))
    (out / "wave-left-right" / "wave-left-right.gif").write_bytes(b"broken")
    third = {r.name: r.status for r in run_recipe(recipe_path, out)}
    assert third == {
        "walk-vs-squat": "done",
        "wave-left-right": "done",
        "key-poses": "skipped",
        "turning-walk": "skipped",
    }


def test_a_job_that_fails_leaves_no_stray_file_and_the_last_outputs_as_they_were(tmp_path, monkeypatch):
    """Its movie and pictures were written before an export failed and stayed, listed by no record (an audit);
    a rerun's failure replaced some of the last good run's files. Now a failed job changes nothing."""
    import pgr2m.exporters

    recipe_path = _small_copy(tmp_path)
    out = tmp_path / "out"
    run_recipe(recipe_path, out)
    before = {p: sha256_file(p) for p in out.rglob("*") if p.is_file() and p.name != "manifest.json"}

    def broken(motion, path, *args, **kwargs):
        raise InputError(f"{path}: the disk is full")

    monkeypatch.setattr(pgr2m.exporters, "export", broken)
    recipe_path.write_text(recipe_path.read_text().replace("walk vs squat", "walk and squat"))
    with pytest.raises(InputError, match="walk.bvh: the disk is full"):
        run_recipe(recipe_path, out)
    after = {p: sha256_file(p) for p in out.rglob("*") if p.is_file() and p.name != "manifest.json"}
    assert after == before, "the failed job changed the last run's outputs"
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []        # no staging folder left
    fresh = tmp_path / "fresh"
    with pytest.raises(InputError, match="disk is full"):
        run_recipe(recipe_path, fresh)
    assert [p for p in fresh.rglob("*") if p.is_file()] == []


def test_a_job_whose_outputs_cannot_all_be_moved_in_puts_the_last_run_back(tmp_path, monkeypatch):
    """All made, the outputs replace the last run's one by one: a locked motions/ folder (an audit: chattr +i) let
    the movie and picture through and stopped the motions, a mix of two runs, and the error named the hidden
    staging folder. Now the last run's files are put back and the error names the output."""
    import os

    recipe_path = _small_copy(tmp_path)
    out = tmp_path / "out"
    run_recipe(recipe_path, out)
    before = {p: sha256_file(p) for p in out.rglob("*") if p.is_file() and p.name != "manifest.json"}
    real = os.replace

    def locked(src, dst, *args, **kwargs):
        if Path(dst).name == "walk.bvh" and ".pgr2m-" not in str(dst) and ".replaced" not in str(src):  # this run's in
            raise PermissionError(1, "Operation not permitted")
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", locked)
    recipe_path.write_text(recipe_path.read_text().replace("walk vs squat", "walk and squat"))
    with pytest.raises(InputError, match=r"out/walk-vs-squat/motions/walk\.bvh: cannot be written") as err:
        run_recipe(recipe_path, out)
    assert ".pgr2m-" not in str(err.value)
    after = {p: sha256_file(p) for p in out.rglob("*") if p.is_file() and p.name != "manifest.json"}
    assert after == before, "the last run's outputs were not all put back"
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []
    # a folder where the job writes a file: it would have been moved into the staging folder and deleted with it
    monkeypatch.setattr(os, "replace", real)
    (out / "walk-vs-squat" / "motions" / "walk.bvh").unlink()
    (out / "walk-vs-squat" / "motions" / "walk.bvh").mkdir()
    (out / "walk-vs-squat" / "motions" / "walk.bvh" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=r"motions/walk\.bvh: is a folder where the job writes a file"):
        run_recipe(recipe_path, out)
    assert (out / "walk-vs-squat" / "motions" / "walk.bvh" / "notes.txt").read_text() == "mine"
    assert sha256_file(out / "walk-vs-squat" / "walk-vs-squat.mp4") == before[out / "walk-vs-squat" / "walk-vs-squat.mp4"]


def test_shards_partition_the_jobs(tmp_path):
    recipe = load_recipe(_small_copy(tmp_path))
    names = [j.name for j in recipe.jobs]
    for n in (1, 2, 3, 5):
        parts = [[j.name for j in shard_jobs(recipe.jobs, (i, n))] for i in range(n)]
        flat = [x for p in parts for x in p]
        assert sorted(flat) == sorted(names) and len(flat) == len(set(flat))
        assert parts == [[j.name for j in shard_jobs(recipe.jobs, (i, n))] for i in range(n)]  # deterministic
    assert parse_shard("1/4") == (1, 4)
    for bad in ("4/4", "1", "-1/2", "a/b"):
        with pytest.raises(Exception, match="i/N"):
            parse_shard(bad)


def test_a_shard_runs_only_its_jobs_and_the_manifest_lists_the_rest(tmp_path, capsys):
    recipe_path = _small_copy(tmp_path)
    out = tmp_path / "out"
    assert main(["recipe", "run", str(recipe_path), "--out", str(out), "--shard", "1/3"]) == 0
    made = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert made == ["wave-left-right"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["missing"]) == ["key-poses", "turning-walk", "walk-vs-squat"]
    assert "1 job(s) made" in capsys.readouterr().out


@pytest.mark.slow
def test_workers_make_the_same_bytes_as_one_process(tmp_path):
    recipe_path = _small_copy(tmp_path)
    serial = {r.name: r.outputs for r in run_recipe(recipe_path, tmp_path / "a")}
    parallel = {r.name: r.outputs for r in run_recipe(recipe_path, tmp_path / "b", workers=2)}
    assert serial == parallel


def _fake_models(monkeypatch, calls):
    """Stand-ins for a trained model: generation returns procedural clips, editing lifts the arms in a span."""
    import numpy as np

    import pgr2m.pipeline.edit
    import pgr2m.pipeline.generate
    import pgr2m.recipe.loading as loading_mod
    import pgr2m.recipe.runner as runner_mod
    from pgr2m.data.procedural import squat, wave

    # patched where they are looked up: validation resolves models, the runner hashes and loads them
    monkeypatch.setattr(loading_mod, "_resolve_model", lambda value, base, where, problems: str(base / value))
    monkeypatch.setattr(runner_mod, "_model_digest", lambda path: "0" * 64)
    monkeypatch.setattr(runner_mod, "_measured_guidance", lambda path: {})
    monkeypatch.setattr(runner_mod, "_model", lambda path: "MODEL")

    def generate(texts, model, backend="pgr2m", seconds=None, seed=0, **kw):
        calls.append(("generate", texts[0], backend, seed, seconds))
        clip = wave(seconds=seconds or 1.0) if backend == "pgr2m" else squat(seconds=seconds or 1.0)
        return [clip.with_metadata(text=texts[0], backend=backend, seed=seed, model_hash="f" * 64)]

    class Report:
        frame_start, frame_stop = 4, 12

        def summary(self):
            return "frames 4:12"

    def edit(source, model, frames=None, changes=(), instruction=None, text=None, residual="refine", seed=0,
             threads=None, blend=None, cleanup=True):
        calls.append(("edit", frames, instruction, residual, seed))
        pos = source.positions.copy()
        pos[frames[0] : frames[1], 20:22, 1] += 0.2
        after = source.__class__(
            source.joint_names, source.parents, pos, source.fps, metadata=source.metadata
        )
        return type("R", (), {"motion": after, "before": source, "report": Report()})()

    monkeypatch.setattr(pgr2m.pipeline.generate, "generate", generate)
    monkeypatch.setattr(pgr2m.pipeline.edit, "edit", edit)
    return np


def test_generation_and_edit_jobs_run_through_the_model_interfaces(tmp_path, monkeypatch):
    calls: list = []
    _fake_models(monkeypatch, calls)
    r = tmp_path / "gen.toml"
    r.write_text("""
[defaults]
model = "run"
size = "160x120"
seconds = 1.0
seed = 7

[[job]]
name = "cmp"
prompt = "the soccer player kicks the ball."
backends = ["como", "pgr2m"]
outputs = ["mp4"]

[[job]]
name = "bow-edit"
prompt = "this person bends forward as if to bow."
highlight = ["arms"]
outputs = ["png", "mp4"]
  [job.edit]
  frames = "4:12"
  instruction = "the hands are placed slightly closer to the body"
  seed = 3
""")
    results = run_recipe(r, tmp_path / "out")
    assert [x.status for x in results] == ["done", "done"]
    assert ("generate", "the soccer player kicks the ball.", "como", 7, 1.0) in calls
    assert ("generate", "the soccer player kicks the ball.", "pgr2m", 7, 1.0) in calls
    assert ("edit", (4, 12), "the hands are placed slightly closer to the body", "refine", 3) in calls
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["jobs"]["cmp"]["seeds"] == [7, 7]
    assert manifest["jobs"]["cmp"]["model_hashes"] == ["f" * 64]
    assert manifest["jobs"]["bow-edit"]["edit"] == "frames 4:12"
    assert (tmp_path / "out" / "bow-edit" / "bow-edit.mp4").is_file()
    # the seed is part of the input key: a new seed remakes the outputs
    r.write_text(r.read_text().replace("seed = 7", "seed = 8"))
    assert [x.status for x in run_recipe(r, tmp_path / "out")] == ["done", "done"]


def test_a_model_bundle_is_a_valid_model(tmp_path):
    from pgr2m.recipe.loading import _resolve_model

    (tmp_path / "bundle").mkdir()
    (tmp_path / "bundle" / "model.json").write_text('{"refine": "refine"}')
    problems: list[str] = []
    assert _resolve_model("bundle", tmp_path, "job x", problems) == str((tmp_path / "bundle").resolve())
    assert problems == []
    _resolve_model("nothing-here", tmp_path, "job y", problems)
    assert problems and "not found" in problems[0]


def test_strict_vocabulary_refuses_the_run_before_any_job_is_made(tmp_path):
    """With the built-in model: an edit's text it was measured to do poorly stops the whole run, by name."""
    r = tmp_path / "strict.toml"
    r.write_text("""
[defaults]
model = "default"
size = "160x120"
seconds = 1.0

[[job]]
name = "walk"
prompt = "a person walks forward"
outputs = ["npz"]

[[job]]
name = "slash-edit"
prompt = "a person walks forward"
outputs = ["npz"]
  [job.edit]
  frames = "4:12"
  instruction = "raise the left arm"
  text = "a person slashes with a sword"
""")
    with pytest.raises(InputError, match="strict vocabulary: refused 1 prompt") as err:
        run_recipe(r, tmp_path / "out", strict_vocabulary=True)
    assert "'a person slashes with a sword'" in str(err.value) and "walks forward" not in str(err.value)
    assert not (tmp_path / "out" / "walk").exists() and not (tmp_path / "out" / "manifest.json").exists()


def test_a_run_refuses_another_recipe_s_folder_and_a_length_its_model_cannot_write(tmp_path):
    """A second recipe run into a folder that holds another recipe's outputs replaced its jobs of the same name
    and its manifest silently (an audit): refused unless --force. A prompt track longer than its model writes
    at once failed mid-run, unnamed, after earlier jobs: refused before any job, naming the job."""
    recipe_path = _small_copy(tmp_path)
    out = tmp_path / "out"
    run_recipe(recipe_path, out)
    other = tmp_path / "other.toml"
    other.write_text(recipe_path.read_text().replace('name = "procedural"', 'name = "other"', 1))
    assert load_recipe(other).name != load_recipe(recipe_path).name
    with pytest.raises(InputError, match="holds the outputs of recipe"):
        run_recipe(other, out)
    assert [r.status for r in run_recipe(other, out, force=True)] == ["done"] * 4
    from pgr2m.pipeline.bundle import default_model_path

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    long = tmp_path / "long.toml"
    long.write_text('[defaults]\nmodel = "default"\noutputs = ["npz"]\n[[job]]\nname = "fine"\n'
                    'prompt = "a person bows"\nseconds = 2.0\n[[job]]\nname = "too-long"\nprompt = "a person bows"\n'
                    'seconds = 40.0\n')
    with pytest.raises(InputError, match="job 'too-long'.*longer than this model's maximum"):
        run_recipe(long, tmp_path / "long")
    assert not (tmp_path / "long" / "fine").exists()
