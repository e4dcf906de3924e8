"""CLI smoke tests: train tiny base and refine Transformers inside the test, then generate from the run."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from tiny_dataset import write_dataset

from pgr2m.cli import main
from pgr2m.data.procedural import wave
from pgr2m.errors import InputError
from pgr2m.model.checkpoint import save_checkpoint
from pgr2m.model.tokenizer import Tokenizer, tokenizer_config
from pgr2m.motion import Motion
from pgr2m.pipeline.generate import TextToMotionModel, generate


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    import torch

    tmp = tmp_path_factory.mktemp("t2m")
    data = write_dataset(tmp / "data")
    torch.manual_seed(0)
    cfg = tokenizer_config("tiny")
    tok = save_checkpoint(tmp / "tok" / "best", Tokenizer(cfg), cfg, kind="tokenizer")
    base, refine = tmp / "base", tmp / "refine"
    assert main(["train", "base", "--data", str(data), "--tokenizer", str(tok.parent), "--config", "tiny",
                 "--out", str(base), "--quiet"]) == 0
    assert main(["train", "refine", "--data", str(data), "--tokenizer", str(tok.parent), "--base", str(base),
                 "--config", "tiny", "--out", str(refine), "--quiet"]) == 0
    return {"data": data, "tok": tok, "base": base, "refine": refine, "tmp": tmp}


def test_training_writes_runs_with_logs_and_best_checkpoints(runs):
    for run in (runs["base"], runs["refine"]):
        assert (run / "last" / "config.json").is_file() and (run / "best" / "config.json").is_file()
        assert (run / "train_log.csv").is_file()
    cfg = json.loads((runs["refine"] / "last" / "config.json").read_text())
    assert cfg["kind"] == "refine_transformer" and cfg["extra"]["step"] == 20
    model = TextToMotionModel.load(runs["refine"])
    assert model.refine is not None and model.tokenizer.num_stages == 2
    # the refine model starts from the base model's pose embedding, frozen
    assert np.array_equal(model.refine.pose_emb.weight.detach().numpy(), model.base.tok_emb.weight.detach().numpy())


def test_resume_refuses_overwrite_and_continues(runs, capsys):
    args = ["train", "base", "--data", str(runs["data"]), "--tokenizer", str(runs["tok"]), "--config", "tiny",
            "--out", str(runs["base"]), "--quiet"]
    assert main(args) == 2
    assert "already holds a training run" in capsys.readouterr().err
    assert main(args + ["--resume", "--steps", "25"]) == 0
    assert json.loads((runs["base"] / "last" / "config.json").read_text())["extra"]["step"] == 25


def test_generate_cli_writes_motions_with_metadata(runs, tmp_path):
    prompts = tmp_path / "prompts.txt"
    prompts.write_text("a person waves the right hand\n# comment\n\na person squats down\n")
    out = tmp_path / "out"
    assert main(["generate", "a person walks forward", "--prompts", str(prompts), "--model", str(runs["refine"]),
                 "--seconds", "1.2", "--n", "2", "--seed", "4", "--out", str(out), "--quiet"]) == 0
    manifest = json.loads((out / "generate.json").read_text())["runs"][0]["motions"]
    assert len(manifest) == 6
    first = Motion.load(out / manifest[0]["file"])
    assert first.positions.shape == (24, 22, 3)
    assert first.metadata["text"] == "a person walks forward" and first.metadata["seed"] == 4
    assert first.metadata["backend"] == "pgr2m" and first.metadata["model_hash"] == manifest[0]["model_hash"]
    again = generate("a person walks forward", TextToMotionModel.load(runs["refine"]), seconds=1.2, seed=4)[0]
    assert np.array_equal(again.positions, first.positions)


def test_generate_into_a_used_folder_appends_or_overwrites(runs, tmp_path, capsys):
    """A second run never replaces the first silently: numbers continue and the log keeps both runs;
    --overwrite replaces the earlier outputs on purpose."""
    out = tmp_path / "out"
    model = ["--model", str(runs["refine"]), "--out", str(out), "--quiet"]
    assert main(["generate", "a person walks forward", "--seconds", "0.4", *model]) == 0
    first = sorted(p.name for p in out.glob("*.npz"))
    first_bytes = (out / first[0]).read_bytes()
    assert main(["generate", "a person walks forward", "a person squats down", "--seconds", "1.2", *model]) == 0
    names = sorted(p.name for p in out.glob("*.npz"))
    assert names == ["000_a_person_walks_forward_s0.npz", "001_a_person_walks_forward_s0.npz",
                     "002_a_person_squats_down_s0.npz"]
    assert (out / first[0]).read_bytes() == first_bytes                          # the 8-frame motion is kept
    log = json.loads((out / "generate.json").read_text())["runs"]
    assert [len(r["motions"]) for r in log] == [1, 2] and log[1]["options"]["seconds"] == 1.2
    assert [r["frames"] for r in log[0]["motions"] + log[1]["motions"]] == [8, 24, 24]
    # a length the model cannot write is refused before --overwrite removes anything (it removed them all)
    assert main(["generate", "a person bows", "--seconds", "300", "--overwrite", *model]) == 2
    assert "longer than this model's maximum" in capsys.readouterr().err
    assert sorted(p.name for p in out.glob("*.npz")) == names
    assert main(["generate", "a person waves the right hand", "--seconds", "0.4", "--overwrite", *model]) == 0
    assert "removed 3 earlier output(s)" in capsys.readouterr().out
    assert sorted(p.name for p in out.glob("*.npz")) == ["000_a_person_waves_the_right_hand_s0.npz"]
    assert len(json.loads((out / "generate.json").read_text())["runs"]) == 1


def test_run_log_reads_the_old_one_run_form_and_refuses_taken_names(tmp_path):
    from pgr2m.cli.run_log import RunLog

    (tmp_path / "generate.json").write_text(json.dumps({"motions": [{"file": "000_a_s0.npz"}]}))
    (tmp_path / "000_a_s0.npz").write_bytes(b"x")
    (tmp_path / "007_b_s0.npz").write_bytes(b"y")                    # not in the log, still numbered
    log = RunLog.open(tmp_path, {})
    assert log.first_index == 8 and log.runs == [{"run": 0, "motions": [{"file": "000_a_s0.npz"}]}]
    with pytest.raises(InputError, match="refusing to replace"):
        log.claim("007_b_s0.npz")
    log.save()
    assert len(json.loads((tmp_path / "generate.json").read_text())["runs"]) == 2


def test_motions_of_a_killed_run_are_listed_when_the_folder_is_next_used(runs, tmp_path, capsys):
    """A run killed outright (no chance to save its log) left motions no run listed: a rerun numbered on past them
    and --overwrite did not know them."""
    out = tmp_path / "out"
    model = ["--model", str(runs["refine"]), "--out", str(out), "--quiet"]
    assert main(["generate", "a person walks forward", "--seconds", "0.4", "--n", "2", *model]) == 0
    (out / "generate.json").unlink()                      # as if killed before its log was written
    (out / "009_notes.npz").write_bytes(b"not a motion")  # a user's own numbered file: left alone
    capsys.readouterr()
    assert main(["generate", "a person bows", "--seconds", "0.4", *model]) == 0
    said = capsys.readouterr().out
    assert "2 motion(s) of an interrupted run were not in its generate.json; listed them as run 0" in said, said
    log = json.loads((out / "generate.json").read_text())["runs"]
    assert log[0]["recovered"] is True and [r["seed"] for r in log[0]["motions"]] == [0, 1]
    assert [r["file"] for r in log[0]["motions"]] == ["000_a_person_walks_forward_s0.npz",
                                                     "000_a_person_walks_forward_s1.npz"]
    assert log[0]["motions"][0]["frames"] == 8 and log[1]["motions"][0]["file"] == "010_a_person_bows_s0.npz"
    assert main(["generate", "a person bows", "--seconds", "0.4", "--overwrite", *model]) == 0
    assert "removed 3 earlier output(s)" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["009_notes.npz", "010_a_person_bows_s0.npz", "generate.json"]


def test_runs_into_one_folder_at_once_take_turns_and_a_killed_ones_reservation_is_recovered(runs, tmp_path,
                                                                                              capsys):
    """Two generates into one --out at the same time both numbered 000 and one run's log record was lost (2 of 3
    trials, an audit). A run reserves its numbers in the log when it opens; another run, while that process
    lives, numbers after them and keeps its record; once it is gone (killed), its files become its record."""
    import subprocess
    import sys

    out = tmp_path / "out"
    out.mkdir()
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    busy = {"run": 0, "started": "x", "options": {}, "motions": [], "in_progress": {"pid": os.getpid(),
                                                                                    "numbers": [0, 1]}}
    dead = {"run": 1, "started": "y", "options": {}, "motions": [],
            "in_progress": {"pid": int(gone.stdout), "numbers": [2, 2]}}
    model = ["--model", str(runs["refine"]), "--quiet"]
    assert main(["generate", "a person bows", "--seconds", "0.4", "--out", str(tmp_path / "tmp"), *model]) == 0
    os.replace(tmp_path / "tmp" / "000_a_person_bows_s0.npz", out / "002_a_person_bows_s0.npz")   # the dead one's
    (out / "generate.json").write_text(json.dumps({"runs": [busy, dead]}))
    capsys.readouterr()
    assert main(["generate", "a person walks forward", "--seconds", "0.4", "--out", str(out), *model]) == 0
    assert "1 motion(s) of an interrupted run were not in its generate.json; listed them as run 1" in \
        capsys.readouterr().out
    log = json.loads((out / "generate.json").read_text())["runs"]
    assert log[0]["in_progress"]["numbers"] == [0, 1] and log[0]["motions"] == []        # the live one: kept
    assert log[1]["recovered"] is True and [m["file"] for m in log[1]["motions"]] == ["002_a_person_bows_s0.npz"]
    assert "in_progress" not in log[1] and "in_progress" not in log[2]
    assert [m["file"] for m in log[2]["motions"]] == ["003_a_person_walks_forward_s0.npz"]   # after the reserved


def test_cleanup_of_a_raw_generated_motion_is_generates_own_clean_up(runs, tmp_path, capsys):
    """`generate --no-cleanup` then `pgr2m cleanup` took the motion for mocap (no contact channels kept): a walk's
    median skating 0.157 m/s where generate's own clean-up made 0.000 (an audit). The raw motion keeps the model's
    foot contacts, and the command's clean-up is then generate's, to the bit."""
    model = ["--model", str(runs["refine"]), "--quiet", "--seconds", "1.2"]
    assert main(["generate", "a person walks forward", "--no-cleanup", "--out", str(tmp_path / "raw"), *model]) == 0
    assert main(["generate", "a person walks forward", "--out", str(tmp_path / "made"), *model]) == 0
    raw = next((tmp_path / "raw").glob("*.npz"))
    assert len(Motion.load(raw).metadata["foot_contacts"]) == Motion.load(raw).num_frames
    assert main(["cleanup", str(raw), "--out", str(tmp_path / "c.npz")]) == 0
    assert "skating (" in capsys.readouterr().out
    made = Motion.load(next((tmp_path / "made").glob("*.npz")))
    assert np.array_equal(Motion.load(tmp_path / "c.npz").positions, made.positions)
    assert json.loads((tmp_path / "c.cleanup.json").read_text())["settings"]["contact_channels"] is True


def test_vocab_build_check_and_generate_report_the_nearest_captions(runs, tmp_path, capsys, caplog):
    """A bundle gains a vocabulary from its training split; generate records each prompt's match and marks a
    prompt outside it on the command line, in generate.json and in the Motion's metadata."""
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "model.json").write_text(json.dumps({"refine": str(runs["refine"])}))
    assert main(["vocab", "build", "--data", str(runs["data"]), "--model", str(bundle)]) == 0
    built = capsys.readouterr().out
    assert "3 clips" in built and "out-of-domain prompts" in built
    assert json.loads((bundle / "model.json").read_text())["vocabulary"] == "vocab"
    assert main(["vocab", "--model", str(bundle)]) == 0
    listed = capsys.readouterr().out
    assert "walk" in listed and "'a person walks forward'" in listed
    assert main(["vocab", "check", "a person walks forward", "--model", str(bundle), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["a person walks forward"]["known"] is True
    out = tmp_path / "out"
    assert main(["generate", "a person walks forward", "zombie cartwheel pirouette", "--model", str(bundle),
                 "--seconds", "0.4", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr()
    lines = printed.out.strip().splitlines()
    assert "outside" not in lines[0] and "outside the model's vocabulary" in lines[1]
    assert "outside what the model was trained on" in caplog.text            # the library's warning
    rec = json.loads((out / "generate.json").read_text())["runs"][0]["motions"]
    assert rec[0]["vocabulary"]["known"] and not rec[1]["vocabulary"]["known"]
    meta = Motion.load(out / rec[1]["file"]).metadata["vocabulary"]
    assert meta["nearest"][0][0] in json.loads((bundle / "vocab" / "vocab.json").read_text())["captions"]
    # a check measured of this model (bench_probes --record) decides the warning, and a rebuild keeps it
    from pgr2m.pipeline.generate import TextToMotionModel
    from pgr2m.pipeline.vocabulary import MeasuredCheck

    model = TextToMotionModel.load(bundle)
    vocab = model.vocabulary
    match = vocab.match(["a person walks forward"], model.text_encoder)[0]
    vocab.record_checks(model.model_hash, "pgr2m", {(match.action, match.style): MeasuredCheck(
        "a person walks forward", "forward > 0.4 m/s", 1, 5)}, {"command": "test"})
    vocab.save(bundle / "vocab")
    # a vocabulary there is not replaced unasked (the built-in model's was, by 'vocab build' without --model)
    assert main(["vocab", "build", "--data", str(runs["data"]), "--model", str(bundle)]) == 2
    assert "holds a vocabulary already" in capsys.readouterr().err
    assert main(["vocab", "build", "--data", str(runs["data"]), "--model", str(bundle), "--overwrite"]) == 0
    assert "kept the checks measured of this model" in capsys.readouterr().out
    assert main(["generate", "a person walks forward", "--model", str(bundle), "--seconds", "0.4",
                 "--out", str(tmp_path / "out2"), "--quiet"]) == 0
    assert "[measured poor: 1 of 5 seeds passed its check]" in capsys.readouterr().out
    assert main(["vocab", "check", "a person walks forward", "--model", str(bundle)]) == 0
    assert "action (walk, normal) with pgr2m: 1 of 5 seeds passed 'forward > 0.4 m/s'" in capsys.readouterr().out
    assert main(["vocab", "--model", str(bundle)]) == 0                  # the listing shows it per action
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith(f"{match.action} "))
    assert "POOR 1/5" in row
    assert main(["vocab", "--model", str(bundle), "--backend", "como", "--json"]) == 0   # not measured with CoMo
    assert json.loads(capsys.readouterr().out)["actions"][match.action]["measured"] == {}
    assert main(["vocab", "--model", str(bundle), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["actions"][match.action]["measured"]
    assert listed == {match.style: {"prompt": "a person walks forward", "check": "forward > 0.4 m/s", "passed": 1,
                                    "seeds": 5}}


def test_generate_cli_errors_are_one_line(runs, tmp_path, capsys):
    assert main(["generate", "--model", str(runs["refine"]), "--out", str(tmp_path)]) == 2
    assert "no prompt" in capsys.readouterr().err
    assert main(["generate", "walk", "--model", str(runs["base"]), "--out", str(tmp_path)]) == 2
    assert "no refine Transformer" in capsys.readouterr().err
    assert main(["generate", "walk", "--model", str(runs["base"]), "--backend", "como", "--out",
                 str(tmp_path / "como"), "--quiet"]) == 0
    assert main(["generate", "walk", "--model", str(tmp_path / "nope"), "--out", str(tmp_path)]) == 2


def test_edit_cli_profile_keeps_the_figures_size(runs, tmp_path, capsys):
    """``edit take.bvh --profile bandai-namco``: the file's centimetres are metres once read, so the profile maps
    the joints only (it scaled them again: a 1.4 cm figure), the same edit as the rig found by its joint names."""
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.data.procedural import walk

    m = walk(seconds=2.0)
    (tmp_path / "take.bvh").write_text(bandai_namco_bvh(m.positions, fps=20))
    for name, extra in (("found", []), ("named", ["--profile", "bandai-namco"])):
        assert main(["edit", str(tmp_path / "take.bvh"), "--model", str(runs["refine"]), "--frames", "8:24",
                     "--instruction", "raise the left arm", "--no-cleanup", "--out", str(tmp_path / name),
                     *extra]) == 0
    found, named = (Motion.load(tmp_path / n / "take_edited.npz") for n in ("found", "named"))
    height = lambda x: float(np.ptp(x[0, :, 1]))                                 # noqa: E731
    assert abs(height(named.positions) - height(m.positions)) < 0.05, height(named.positions)
    np.testing.assert_allclose(named.positions, found.positions, atol=1e-5)
    # a motion on the T2M joints already needs no profile: it is edited as it is, and the CLI says so
    m.save(tmp_path / "t2m.npz")
    assert main(["edit", str(tmp_path / "t2m.npz"), "--model", str(runs["refine"]), "--frames", "8:24",
                 "--instruction", "raise the left arm", "--no-cleanup", "--profile", "bandai-namco",
                 "--out", str(tmp_path / "t2m")]) == 0
    assert "is not used" in capsys.readouterr().out
    edited = Motion.load(tmp_path / "t2m" / "t2m_edited.npz")
    assert np.array_equal(edited.positions[:8], m.positions[:8])


def test_edit_cli_writes_a_bvh_take_back_on_its_own_skeleton(runs, tmp_path, capsys):
    """``edit take.bvh`` on a Bandai Namco skeleton also writes ``take_edited.bvh`` on it: the file's joints and
    OFFSETs; the frames the edit kept, and inside the span every joint it did not turn, the file's; the arm it
    raised raised (read back with the BVH reader, and bvhio where installed)."""
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.data.bvh import read_bvh
    from pgr2m.data.procedural import walk

    take = tmp_path / "take.bvh"
    take.write_text(bandai_namco_bvh(walk(seconds=2.0).positions, fps=20, root="origin"))
    assert main(["edit", str(take), "--model", str(runs["refine"]), "--frames", "8:24", "--instruction",
                 "raise the left arm", "--out", str(tmp_path / "out")]) == 0
    assert "on the take's own skeleton" in capsys.readouterr().out
    given, back = read_bvh(take), read_bvh(tmp_path / "out" / "take_edited.bvh")
    assert back.joint_names == given.joint_names and back.num_frames == given.num_frames
    np.testing.assert_allclose([j.offset for j in back.joints], [j.offset for j in given.joints], atol=1e-4)
    a, b = given.world_positions(), back.world_positions()                       # centimetres
    d = np.linalg.norm(a - b, axis=-1)                                           # (T, J)
    arm = [given.joint_names.index(n) for n in ("LowerArm_L", "Hand_L")]
    rest = [k for k in range(len(given.joint_names)) if k not in arm]
    assert d[:8].max() < 1e-3 and d[24:].max() < 1e-3                            # kept frames: the file's
    assert d[8:24][:, rest].max() < 1e-3                                         # the joints it did not turn
    assert d[8:24][:, arm].max() > 5.0                                           # the arm it raised
    # "walk faster" re-times the take: the frames after the span are the file's frames the replay reached
    assert main(["edit", str(take), "--model", str(runs["refine"]), "--frames", "8:24", "--instruction",
                 "walk faster", "--out", str(tmp_path / "fast")]) == 0
    shown = json.loads((tmp_path / "fast" / "take_edit.json").read_text())["edit"]["source_time"]
    fast = read_bvh(tmp_path / "fast" / "take_edited.bvh").world_positions()
    loop = next((i for i in range(25, given.num_frames) if shown[i] < shown[i - 1]), given.num_frames)
    tail = list(range(24, loop))                               # (past the take's end it goes on from its own frames)
    assert tail and shown[24] > 24 and all(shown[i] == int(shown[i]) for i in tail)
    assert np.abs(fast[tail] - a[[int(shown[i]) for i in tail]]).max() < 1e-3
    # a take on the T2M joints needs nothing more: only the .npz
    walk(seconds=2.0).save(tmp_path / "t2m.npz")
    assert main(["edit", str(tmp_path / "t2m.npz"), "--model", str(runs["refine"]), "--frames", "8:24",
                 "--instruction", "raise the left arm", "--out", str(tmp_path / "t2m")]) == 0
    assert not (tmp_path / "t2m" / "t2m_edited.bvh").exists()


def test_edit_cli_span_edit_and_instruction(runs, tmp_path, capsys):
    src = tmp_path / "clip.npz"
    wave(seconds=2.3, side="right").with_metadata(text="a person waves the right hand").save(src)
    out = tmp_path / "edit"
    assert main(["edit", str(src), "--model", str(runs["refine"]), "--frames", "8:24", "--set",
                 "left elbow: straight", "--instruction", "bend the knees more", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "max change outside the span 0 m" in printed and "seam speeds" in printed
    report = json.loads((out / "clip_edit.json").read_text())["report"]
    assert (report["frame_start"], report["frame_stop"]) == (8, 24) and report["pose_codes_changed"] > 0
    assert report["max_outside_change_m"] == 0 and {e["change"] for e in report["effects"]} >= {"knees bend"}
    # which source each span frame's pose came from: the decoder's change or the body-side moves
    assert report["pose_from"] in ("decoder", "body") and len(report["frame_sources"]) == 16
    assert set(report["frame_sources"]) <= {report["pose_from"], "blend:" + report["pose_from"]}
    assert f"pose from the {report['pose_from']}" in printed
    source, edited = Motion.load(src), Motion.load(out / "clip_edited.npz")
    assert edited.positions.shape == source.positions.shape and edited.fps == source.fps
    assert np.array_equal(edited.positions[:8], source.positions[:8])
    assert np.array_equal(edited.positions[24:], source.positions[24:])
    assert edited.metadata["edit"]["instruction"] == "bend the knees more"
    assert edited.metadata["text"] == "a person waves the right hand"
    assert main(["edit", str(src), "--model", str(runs["refine"]), "--frames", "8-24", "--set", "left knee: 1",
                 "--out", str(out)]) == 2
    assert "START:STOP" in capsys.readouterr().err
    assert main(["edit", str(src), "--model", str(runs["refine"]), "--instruction", "do a backflip",
                 "--out", str(out)]) == 2
    assert "no editing rule" in capsys.readouterr().err
    # a second edit of a motion of the same name into the same folder is refused before any work (it replaced
    # the first one's files silently), and made with --overwrite
    before = (out / "clip_edited.npz").read_bytes()
    again = ["edit", str(src), "--model", str(runs["refine"]), "--frames", "0:8", "--set", "left knee: 1",
             "--out", str(out)]
    assert main(again) == 2
    assert "clip_edited.npz is there already" in capsys.readouterr().err
    assert (out / "clip_edited.npz").read_bytes() == before
    assert main([*again, "--overwrite"]) == 0 and (out / "clip_edited.npz").read_bytes() != before


def test_runs_moved_together_still_load(runs, tmp_path):
    import shutil

    moved = tmp_path / "moved"
    for name in ("tok", "base", "refine"):
        shutil.copytree(runs["tmp"] / name, moved / name)
    shutil.rmtree(runs["tmp"] / "tok")                        # the recorded absolute paths are gone …
    try:
        model = TextToMotionModel.load(moved / "refine")      # … the relative ones still resolve
        assert model.sources["tokenizer"].startswith(str(moved))
        assert model.sources["base"].startswith(str(moved))
    finally:
        shutil.copytree(moved / "tok", runs["tmp"] / "tok")


def test_model_bundle_with_a_como_tokenizer(runs, tmp_path, capsys):
    import json
    import shutil

    import torch

    bundle = tmp_path / "bundle"
    for name in ("tok", "base", "refine"):
        shutil.copytree(runs["tmp"] / name, bundle / name)
    torch.manual_seed(1)
    cfg = tokenizer_config("tiny", "como")
    save_checkpoint(bundle / "tok-como" / "best", Tokenizer(cfg), cfg, kind="tokenizer")
    (bundle / "model.json").write_text(json.dumps({"refine": "refine", "como_tokenizer": "tok-como"}))
    model = TextToMotionModel.load(bundle)
    assert model.como_tokenizer is not None and model.como_tokenizer.config.num_stages == 0
    assert model.refine is not None and model.sources["como_tokenizer"].startswith(str(bundle))
    out = tmp_path / "gen"
    assert main(["generate", "a person waves", "--model", str(bundle), "--backend", "como", "--seconds", "1",
                 "--out", str(out)]) == 0
    m = Motion.load(next(out.glob("*.npz")))
    assert m.metadata["decoder"] == "como-tokenizer" and m.metadata["backend"] == "como"
    (bundle / "model.json").write_text("{}")
    with pytest.raises(InputError, match="model.json"):
        TextToMotionModel.load(bundle)


def test_guidance_needs_a_base_trained_with_condition_dropout(runs, tmp_path, capsys):
    """--cond-drop records itself; --guidance then samples with CFG (and refuses a base trained without)."""
    base = tmp_path / "base-cfg"
    assert main(["train", "base", "--data", str(runs["data"]), "--tokenizer", str(runs["tok"]), "--config", "tiny",
                 "--cond-drop", "0.5", "--out", str(base), "--quiet"]) == 0
    assert json.loads((base / "last" / "config.json").read_text())["extra"]["cond_drop"] == 0.5
    out = tmp_path / "out"
    assert main(["generate", "a person walks", "--model", str(base), "--backend", "como", "--seconds", "1",
                 "--guidance", "2.5", "--out", str(out), "--quiet"]) == 0
    motion = Motion.load(next(out.glob("*.npz")))
    assert motion.metadata["guidance"] == 2.5 and motion.positions.shape == (20, 22, 3)
    assert main(["generate", "walk", "--model", str(runs["refine"]), "--guidance", "2", "--out",
                 str(tmp_path / "x")]) == 2
    assert "without condition dropout" in capsys.readouterr().err
    assert main(["generate", "--timeline", "0-1: a person walks; 1-2: a person bows", "--model", str(runs["refine"]),
                 "--guidance", "2", "--out", str(tmp_path / "y")]) == 2           # a shot is refused the same way
    assert "without condition dropout" in capsys.readouterr().err
    assert main(["train", "base", "--data", str(runs["data"]), "--tokenizer", str(runs["tok"]), "--config", "tiny",
                 "--cond-drop", "1.5", "--out", str(tmp_path / "bad"), "--quiet"]) == 2
    assert "--cond-drop must be in [0, 1)" in capsys.readouterr().err


def test_refine_guidance_needs_a_refine_trained_with_condition_dropout(runs, tmp_path, capsys, monkeypatch):
    """'train refine --cond-drop' records itself; --refine-guidance (and a bundle's "refine_guidance") then guide
    the residual codes, in generate, shots and the run log; a refine trained without it is refused."""
    from pgr2m.pipeline.shots import generate_shot

    refine = tmp_path / "refine-cfg"
    assert main(["train", "refine", "--data", str(runs["data"]), "--tokenizer", str(runs["tok"]), "--base",
                 str(runs["base"]), "--config", "tiny", "--cond-drop", "0.5", "--out", str(refine), "--quiet"]) == 0
    assert json.loads((refine / "last" / "config.json").read_text())["extra"]["cond_drop"] == 0.5
    model = TextToMotionModel.load(refine)
    assert model.refine_cond_drop == 0.5 and model.refine_guidance == 1.0
    scales = []                                   # the scale each refine pass was given (20 tiny steps decide
    predict = type(model.refine).predict          # too little for the codes to show it; the model tests do)

    def spy(self, *args, **kwargs):
        scales.append(kwargs["guidance"])
        return predict(self, *args, **kwargs)

    monkeypatch.setattr(type(model.refine), "predict", spy)
    guided = generate("a person walks", model, seconds=2, seed=3, refine_guidance=3.0)[0]
    plain = generate("a person walks", model, seconds=2, seed=3)[0]
    assert scales == [3.0, 1.0]
    assert guided.metadata["refine_guidance"] == 3.0 and "refine_guidance" not in plain.metadata
    out = tmp_path / "out"
    assert main(["generate", "a person walks", "--model", str(refine), "--seconds", "2", "--seed", "3",
                 "--refine-guidance", "3", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "generate.json").read_text())["runs"][0]["options"]["refine_guidance"] == 3.0
    assert np.array_equal(Motion.load(next(out.glob("*.npz"))).positions, guided.positions)
    assert scales[-1] == 3.0
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "model.json").write_text(json.dumps({"refine": str(refine), "refine_guidance": 3.0}))
    own = TextToMotionModel.load(bundle)
    assert own.refine_guidance == 3.0 and own.model_hash != model.model_hash
    del scales[:]
    assert np.array_equal(generate("a person walks", own, seconds=2, seed=3)[0].positions, guided.positions)
    shot = "0-1: a person walks; 1-2: a person bows"
    assert generate_shot(shot, own, seed=1).metadata["refine_guidance"] == 3.0
    assert "refine_guidance" not in generate_shot(shot, model, seed=1).metadata
    generate_shot(shot, model, seed=1, refine_guidance=2.0)
    assert scales == [3.0, 3.0, 1.0, 2.0]
    assert main(["generate", "walk", "--model", str(runs["refine"]), "--refine-guidance", "2", "--out",
                 str(tmp_path / "x")]) == 2
    assert "refine Transformer was trained without condition dropout" in capsys.readouterr().err
    assert main(["generate", "walk", "--model", str(refine), "--refine-guidance", "0", "--out",
                 str(tmp_path / "y")]) == 2
    assert "refine guidance must be a positive number" in capsys.readouterr().err
    (bundle / "model.json").write_text(json.dumps({"refine": str(runs["refine"]), "refine_guidance": 2.0}))
    with pytest.raises(InputError, match="without condition dropout"):
        TextToMotionModel.load(bundle)


def test_strict_vocabulary_refuses_before_writing(runs, tmp_path, capsys):
    """--strict-vocabulary: a prompt outside the vocabulary (or any prompt, for a model without one) is refused
    with exit 2 and nothing written; a known prompt is generated as usual."""
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "model.json").write_text(json.dumps({"refine": str(runs["refine"])}))
    out = tmp_path / "out"
    assert main(["generate", "a person walks forward", "--model", str(bundle), "--seconds", "0.4",
                 "--strict-vocabulary", "--out", str(out), "--quiet"]) == 2
    assert "carries no vocabulary" in capsys.readouterr().err and not out.exists()
    assert main(["vocab", "build", "--data", str(runs["data"]), "--model", str(bundle)]) == 0
    capsys.readouterr()
    from pgr2m.pipeline.generate import TextToMotionModel
    from pgr2m.pipeline.vocabulary import MeasuredCheck

    model = TextToMotionModel.load(bundle)                 # every action of the tiny data is rare by its counts:
    match = model.vocabulary.match(["a person walks forward"], model.text_encoder)[0]      # measured good here
    model.vocabulary.record_checks(model.model_hash, "pgr2m", {(match.action, match.style): MeasuredCheck(
        "a person walks forward", "forward > 0.4 m/s", 5, 5)}, {"command": "test"})
    model.vocabulary.save(bundle / "vocab")
    for argv in (["zombie cartwheel pirouette", "a person walks forward"],
                 ["--timeline", "0-0.4: a person walks forward; 0.4-0.8: zombie cartwheel pirouette"]):
        assert main(["generate", *argv, "--model", str(bundle), "--seconds", "0.4", "--strict-vocabulary",
                     "--out", str(out), "--quiet"] if argv[0] != "--timeline" else
                    ["generate", *argv, "--model", str(bundle), "--strict-vocabulary", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "refused 1 prompt" in err and "'zombie cartwheel pirouette'" in err and not out.exists()
    assert main(["generate", "a person walks forward", "--model", str(bundle), "--seconds", "0.4",
                 "--strict-vocabulary", "--out", str(out), "--quiet"]) == 0
    assert len(list(out.glob("*.npz"))) == 1


def test_a_prompt_of_an_action_with_a_measured_guidance_samples_at_it(runs, tmp_path, capsys):
    """A guidance the bundle's vocabulary measured for an (action, style) is what generate, a shot's segment and
    eval's generator sample that action's prompts with (printed, in generate.json, in the metadata); another
    prompt keeps the model's own; --guidance overrides both."""
    from pgr2m.evaluation.protocol import model_generator
    from pgr2m.pipeline.generate import generate_codes

    base = tmp_path / "base-cfg"
    assert main(["train", "base", "--data", str(runs["data"]), "--tokenizer", str(runs["tok"]), "--config", "tiny",
                 "--cond-drop", "0.5", "--steps", "2", "--out", str(base), "--quiet"]) == 0
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    (bundle / "model.json").write_text(json.dumps({"base": str(base / "last"), "guidance": 1.5}))
    assert main(["vocab", "build", "--data", str(runs["data"]), "--model", str(bundle)]) == 0
    model = TextToMotionModel.load(bundle)
    walk = model.vocabulary.match(["a person walks forward"], model.text_encoder)[0]
    other = "a person waves the right hand"
    assert model.vocabulary.match([other], model.text_encoder)[0].action == "wave-right-hand"
    model.vocabulary.record_guidance(model.model_hash, {(walk.action, walk.style): 3.0})
    model.vocabulary.save(bundle / "vocab")
    capsys.readouterr()
    out = tmp_path / "out"
    assert main(["generate", "a person walks forward", other, "--model", str(bundle), "--backend", "como",
                 "--seconds", "0.4", "--out", str(out), "--quiet"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "[guidance 3, measured for its action]" in lines[0] and "guidance" not in lines[1]
    rec = json.loads((out / "generate.json").read_text())["runs"][0]
    assert [m["guidance"] for m in rec["motions"]] == [3.0, 1.5] and rec["options"]["guidance"] == 1.5
    assert Motion.load(out / rec["motions"][0]["file"]).metadata["vocabulary"]["guidance"] == 3.0
    assert main(["generate", "a person walks forward", "--model", str(bundle), "--backend", "como", "--seconds",
                 "0.4", "--guidance", "2", "--out", str(tmp_path / "forced"), "--quiet"]) == 0
    assert "measured for its action" not in capsys.readouterr().out
    assert json.loads((tmp_path / "forced" / "generate.json").read_text())["runs"][0]["motions"][0]["guidance"] == 2
    from pgr2m.pipeline.shots import generate_shot

    shot = generate_shot(f"0-1: a person walks forward; 1-2: {other}", bundle, backend="como", cleanup=None)
    assert [r["guidance"] for r in shot.metadata["timeline"]] == [3.0, 1.5] and shot.metadata["guidance"] == 1.5
    model = TextToMotionModel.load(bundle)
    texts, seeds = ["a person walks forward", other, "a person walks forward"], [0, 1, 2]
    got = model_generator(model, "como")(texts, seeds)                 # eval samples as generate does
    for i, g in ((0, 3.0), (1, 1.5), (2, 3.0)):
        codes = generate_codes(model, [texts[i]], [seeds[i]], backend="como", guidance=g)
        n = int(codes.lengths[0])
        want = model.como_tokenizer or model.tokenizer
        feats = want.decode(codes.pose[:1, :n].float(), None)[0].detach().numpy() * model.std + model.mean
        np.testing.assert_allclose(got[i], feats[: got[i].shape[0]], rtol=0, atol=1e-5)
    fixed = model_generator(model, "como", guidance=1.5)(texts[:1], seeds[:1])[0]
    assert not np.allclose(fixed, got[0])
