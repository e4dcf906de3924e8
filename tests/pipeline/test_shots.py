"""Shots longer than the model's window: timelines parse strictly; with the built-in model a 12 s, 3-segment
shot is one continuous motion (no pops at the seams, root and heading continuous) with both backends."""

from __future__ import annotations

import numpy as np
import pytest

from pgr2m.errors import InputError
from pgr2m.pipeline.bundle import default_model_path
from pgr2m.pipeline.shots import ShotSegment, _chunks, parse_timeline, seam_report

TIMELINE = "0-4: a person walks forward; 4-7: a person waves the right hand; 7-12: a person bows"


def test_parse_timeline_forms_and_errors():
    segs = parse_timeline(TIMELINE)
    assert segs == [ShotSegment(0, 4, "a person walks forward"), ShotSegment(4, 7, "a person waves the right hand"),
                    ShotSegment(7, 12, "a person bows")]
    assert parse_timeline([{"start": 0, "end": 2.5, "text": "a person bows"}, "2.5-3: a person runs"])[1].end_s == 3
    for bad, msg in [("", "empty timeline"), ("0-4 walk", "START-END: prompt"), ("1-4: walk", "should start at 0"),
                     ("0-4: walk; 5-6: bow", "should start at 4"), ("0-4: walk; 4-4: bow", "end must be after"),
                     ([{"start": 0}], "expected {start"),
                     ("0-4: a person walks forward, 4-8: a person bows", "holds another segment .'4-8:'.; segments "
                      "are separated by ';'"), ("0-4000: a person walks", "at most 3600 s")]:
        with pytest.raises(InputError, match=msg):
            parse_timeline(bad)


def test_chunks_round_to_pose_code_frames_and_split_long_segments():
    segs = parse_timeline("0-4: a; 4-30: b")
    chunks = _chunks(segs, 20.0, 46)                  # 0.2 s frames: 20 tokens, then 130 tokens in 3 chunks
    assert chunks == [(0, 0, 20), (1, 20, 43), (1, 63, 43), (1, 106, 44)]
    with pytest.raises(InputError, match="shorter than one pose-code frame"):
        _chunks(parse_timeline("0-4: a; 4-4.05: b"), 20.0, 46)


@pytest.mark.skipif(default_model_path() is None, reason="no built-in default model")
@pytest.mark.parametrize("backend", ["pgr2m", "como"])
def test_a_12_s_shot_is_one_continuous_motion(backend):
    from pgr2m.pipeline.generate import TextToMotionModel
    from pgr2m.pipeline.shots import generate_shot

    model = TextToMotionModel.load("default")
    shot = generate_shot(TIMELINE, model, backend=backend, seed=0)
    assert shot.positions.shape == (240, 22, 3) and np.isfinite(shot.positions).all()
    assert [r["frames"] for r in shot.metadata["timeline"]] == [[0, 80], [80, 140], [140, 240]]
    report = seam_report(shot)
    assert report.seam_frames == (80, 140)
    assert report.smooth, report                      # seam joint speed never above the motion's own peak
    root = shot.positions[:, 0]
    step = np.linalg.norm(np.diff(root, axis=0), axis=-1)
    assert max(report.root_jump) <= step.max()        # no root jump: a seam step is an ordinary step
    again = generate_shot(TIMELINE, model, backend=backend, seed=0)
    assert np.array_equal(again.positions, shot.positions)           # deterministic in the seed


def test_recipe_timeline_form_is_checked_and_runs(tmp_path):
    from pgr2m.motion import Motion
    from pgr2m.recipe import RecipeError, load_recipe, run_recipe

    bad = tmp_path / "bad.toml"
    bad.write_text('[[job]]\nname = "shot"\nmodel = "default"\ntimeline = "0-2: a person walks; 3-4: bows"\n')
    with pytest.raises(RecipeError, match="should start at 2"):
        load_recipe(bad)
    if default_model_path() is None:
        pytest.skip("no built-in default model")
    r = tmp_path / "shot.toml"
    r.write_text('[[job]]\nname = "shot"\nmodel = "default"\noutputs = ["npz"]\nbackends = ["como", "pgr2m"]\n'
                 'timeline = ["0-2: a person walks forward", "2-3.2: a person does a cartwheel"]\n')
    job = load_recipe(r).jobs[0]
    assert [t.source for t in job.tracks] == ["timeline", "timeline"]
    assert job.tracks[0].value == "0-2: a person walks forward; 2-3.2: a person does a cartwheel"
    res = run_recipe(r, tmp_path / "out")[0]
    assert res.status == "done" and not res.record["vocabulary"]["a person does a cartwheel"]["known"]
    files = sorted((tmp_path / "out" / "shot" / "motions").glob("*.npz"))
    assert len(files) == 2 and all(Motion.load(f).positions.shape == (64, 22, 3) for f in files)


def test_generate_cli_timeline(tmp_path, capsys):
    import json

    from pgr2m.cli import main

    spec = "0-1: a person walks forward; 1-2: a person bows"
    assert main(["generate", "--timeline", spec, "walk", "--out", str(tmp_path)]) == 2
    assert "--timeline gives the prompts" in capsys.readouterr().err
    if default_model_path() is None:
        pytest.skip("no built-in default model")
    assert main(["generate", "--timeline", spec, "--backend", "como", "--n", "2", "--out", str(tmp_path),
                 "--quiet"]) == 0
    recs = json.loads((tmp_path / "generate.json").read_text())["runs"][0]["motions"]
    assert [r["frames"] for r in recs] == [40, 40] and [r["seed"] for r in recs] == [0, 1]
    assert [s["text"] for s in recs[0]["timeline"]] == ["a person walks forward", "a person bows"]
    # --no-cleanup reaches a shot (it was dropped: cleaned anyway), and a segment's own flag is printed
    raw = tmp_path / "raw"
    assert main(["generate", "--timeline", "0-2: a person walks forward; 2-4: a person throws a punch",
                 "--no-cleanup", "--out", str(raw), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "2-4 s 'a person throws a punch'  [measured poor" in printed
    from pgr2m.motion import Motion

    shot = Motion.load(next(raw.glob("*.npz")))
    assert shot.metadata["cleanup"] is False
    # --overwrite and then a run that fails: the earlier outputs are back, as they were (they were deleted)
    before = {p.name: p.read_bytes() for p in raw.iterdir()}
    assert main(["generate", "--overwrite", "--timeline", "0-0.1: a person walks forward", "--out", str(raw),
                 "--quiet"]) == 2
    assert {p.name: p.read_bytes() for p in raw.iterdir()} == before


@pytest.mark.skipif(default_model_path() is None, reason="no built-in default model")
def test_a_guided_shot_is_its_own_deterministic_motion():
    # the built-in base was trained with condition dropout, so a shot can be guided like generate(); the
    # context rows that continue each segment go through the guided sampler too
    from pgr2m.pipeline.generate import TextToMotionModel
    from pgr2m.pipeline.shots import generate_shot

    model = TextToMotionModel.load("default")
    spec = "0-2: a person walks forward; 2-4: a person bows"
    plain = generate_shot(spec, model, seed=3, guidance=1.0)
    guided = generate_shot(spec, model, seed=3)                        # the bundle's own guidance
    assert guided.metadata["guidance"] == model.guidance == 1.5 and plain.metadata["guidance"] == 1.0
    assert guided.positions.shape == plain.positions.shape == (80, 22, 3)
    assert not np.array_equal(guided.positions, plain.positions)
    assert np.array_equal(generate_shot(spec, model, seed=3, guidance=1.5).positions, guided.positions)
    assert seam_report(guided).smooth
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="guidance must be a positive number"):
            generate_shot(spec, model, guidance=bad)


def test_recipe_guidance_key_is_checked_and_keeps_unguided_keys(tmp_path):
    from pgr2m.recipe import RecipeError, load_recipe
    from pgr2m.recipe.runner import input_key

    def recipe(extra: str):
        p = tmp_path / "r.toml"
        p.write_text('[[job]]\nname = "w"\nprocedural = "walk"\n' + extra)
        return p

    bad = recipe('[[job]]\nname = "g"\nmodel = "default"\nprompt = "a person bows"\nguidance = 0\n')
    with pytest.raises(RecipeError, match="guidance.*expected a number > 0"):
        load_recipe(bad)
    jobs = load_recipe(recipe('[[job]]\nname = "g"\nmodel = "default"\nprompt = "a person bows"\n'
                              'guidance = 1.5\n[[job]]\nname = "h"\nmodel = "default"\n'
                              'prompt = "a person bows"\n')).jobs
    assert jobs[1].tracks[0].guidance == 1.5 and jobs[2].tracks[0].guidance is None     # None: the model's own
    assert "guidance" in jobs[1].spec()["tracks"][0] and "guidance" not in jobs[2].spec()["tracks"][0]
    if default_model_path() is None:
        pytest.skip("no built-in default model")
    plain, guided = input_key(jobs[2])[0], input_key(jobs[1])[0]
    assert plain != guided
    from pgr2m.motion import Motion
    from pgr2m.recipe import run_recipe

    r = tmp_path / "run.toml"
    r.write_text('[[job]]\nname = "g"\nmodel = "default"\noutputs = ["npz"]\nseconds = 1.0\nguidance = 1.5\n'
                 'timeline = "0-1: a person walks forward; 1-2: a person bows"\n[[job]]\nname = "p"\n'
                 'model = "default"\noutputs = ["npz"]\nseconds = 1.0\nguidance = 1.5\nprompt = "a person bows"\n')
    assert all(res.status == "done" for res in run_recipe(r, tmp_path / "out"))
    for name in ("g", "p"):
        (f,) = (tmp_path / "out" / name / "motions").glob("*.npz")
        assert Motion.load(f).metadata["guidance"] == 1.5, name


@pytest.mark.skipif(default_model_path() is None, reason="no built-in default model")
def test_a_shot_runs_its_stages_on_the_threads_asked_for(monkeypatch):
    import pgr2m.pipeline.generate as generate
    import pgr2m.pipeline.shots as shots
    from pgr2m.pipeline.generate import TextToMotionModel

    seen = []
    real = shots.stage_threads

    def spy(plan, stage, *args, **kwargs):
        seen.append((stage, plan.threads))
        return real(plan, stage, *args, **kwargs)

    for module in (shots, generate):          # the shot's own stages and the ones it shares with generate()
        monkeypatch.setattr(module, "stage_threads", spy)
    model = TextToMotionModel.load("default")
    spec = "0-2: a person walks forward; 2-4: a person bows"
    one = shots.generate_shot(spec, model, seed=1, threads=1)
    two = shots.generate_shot(spec, model, seed=1, threads=2)
    assert np.array_equal(one.positions, two.positions)              # thread counts do not change the numbers
    assert {s for s, _ in seen} == {"text_encoder", "base", "refine", "decode", "joints"}
    assert {t for _, t in seen} == {1, 2}


def test_a_recipe_job_key_follows_the_models_measured_guidance(tmp_path):
    """A job's input key holds the guidance its model's vocabulary measured (it changes what such prompts sample):
    the same bundle with its table dropped gives another key (a folder of its own: the runner caches models)."""
    import shutil

    from pgr2m.pipeline.vocabulary import Vocabulary
    from pgr2m.recipe import load_recipe
    from pgr2m.recipe.runner import input_key

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    copy = tmp_path / "bundle"
    shutil.copytree(default_model_path(), copy)
    vocab = Vocabulary.load(copy / "vocab")
    table = vocab.guidance_table(vocab.measured["model_hash"])
    assert table, "the built-in bundle has no measured guidance to drop"

    def key(model) -> str:
        p = tmp_path / "r.toml"
        p.write_text(f'[[job]]\nname = "g"\nmodel = "{model}"\nprompt = "a person bows"\n')
        return input_key(load_recipe(p).jobs[0])[0]

    before = key(copy)
    vocab.record_guidance(vocab.measured["model_hash"], dict.fromkeys((tuple(k.split("|")) for k in table), None))
    vocab.save(copy / "vocab")
    without = tmp_path / "bundle-without"
    shutil.copytree(copy, without)
    assert key(without) != before
    assert key(without) == key(without)


def test_a_recipe_job_records_the_guidance_each_track_sampled_at(tmp_path):
    """job.json says which scale made each generated track (a timeline: each segment), the measured one where it
    applied: the call at its measured 16 after a bow at the default, the guide at 4."""
    import json

    from pgr2m.recipe import load_recipe, run_recipe

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    p = tmp_path / "r.toml"
    p.write_text('[defaults]\nmodel = "default"\noutputs = ["bvh"]\n\n'
                 '[[job]]\nname = "shot"\ntimeline = "0-2: a person bows; 2-4: a person calls someone over"\n\n'
                 '[[job]]\nname = "guide"\nprompt = "a person gestures to guide someone"\nseconds = 2.0\n\n'
                 '[[job]]\nname = "fixed"\nprompt = "a person gestures to guide someone"\nseconds = 2.0\n'
                 'guidance = 2.0\n')
    run_recipe(load_recipe(p), tmp_path / "out")
    got = {j: json.loads((tmp_path / "out" / j / "job.json").read_text())["guidance"]
           for j in ("shot", "guide", "fixed")}
    assert got == {"shot": [[1.5, 16.0]], "guide": [4.0], "fixed": [2.0]}


@pytest.mark.skipif(default_model_path() is None, reason="no built-in default model")
def test_each_segment_does_its_own_prompt_and_long_shots_ignore_thread_counts():
    """A new prompt starts on its own: given the walk's last 0.8 s as context, "waves the right hand" after a
    walk went on walking in 5 of 5 seeds (an audit); now its wrist is up and the body stops. The seam stays
    smooth (softened where needed, recorded). A shot longer than 10 s is the same on 1 and 2 threads (the
    decoder's convolutions split their sums by thread count beyond ~10 s: 7.6e-6 m on a 30 s shot)."""
    from pgr2m.pipeline.generate import TextToMotionModel
    from pgr2m.pipeline.shots import generate_shot

    model = TextToMotionModel.load("default")
    for seed in range(3):
        shot = generate_shot("0-5: a person walks forward; 5-10: a person waves the right hand", model, seed=seed)
        p = shot.positions.astype(np.float64)
        wave = p[120:]                                                   # the wave after its first second
        assert (wave[:, 21, 1] > wave[:, 17, 1]).mean() > 0.2, seed      # right wrist above the shoulder
        assert np.linalg.norm(wave[-1, 0, [0, 2]] - wave[0, 0, [0, 2]]) / 4.0 < 0.3, seed   # not walking on
        assert seam_report(shot).smooth and "seam_softened_s" in shot.metadata["timeline"][1]
    one = generate_shot("0-16: a person walks forward", model, seed=0, threads=1)
    two = generate_shot("0-16: a person walks forward", model, seed=0, threads=2)
    assert np.array_equal(one.positions, two.positions)


def test_soften_seams_softens_a_pop_and_leaves_motion_beside_it():
    """A seam faster than the motion elsewhere is softened over a growing window until it is not; a fast gesture
    0.3 s before it is left as it was (the window's own frames never get faster), one entry per seam given
    (0 for one outside the motion), and a shot all seams (no frame away from one) is not softened."""
    from pgr2m.pipeline.seams import soften_seams

    fps = 20.0
    t = np.arange(200) / fps
    x = np.zeros((200, 3, 3))
    x[:, 0, 0] = 0.5 * t                                                             # a steady walk
    x[:, 1, 1] = 0.15 * (np.exp(-((t - 4.7) / 0.08) ** 2) + np.exp(-((t - 8.0) / 0.08) ** 2))   # two gestures
    x[100:, 2, 2] += 0.3                                                             # a pop at the seam
    r = soften_seams(x, [0, 100, 250], fps)
    assert r.seconds[0] == r.seconds[2] == 0.0 and 0.0 < r.seconds[1] <= 1.0
    assert abs(r.joints[:, 1, 1].max() - x[:, 1, 1].max()) < 1e-9                   # the gesture kept
    assert np.abs(np.diff(r.joints[:, 2, 2])).max() * fps < 0.95 * 1.5 + 1e-6          # under the motion's peak
    assert np.array_equal(r.joints[:80], x[:80]) and np.array_equal(r.joints[120:], x[120:])
    assert soften_seams(x[:8], [4], fps).seconds == (0.0,)
