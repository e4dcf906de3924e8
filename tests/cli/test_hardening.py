"""Issue #19's specific promises, beyond the fuzz corpus: deterministic .usdz bytes, retargeting instead of
reading joints by position, one-line internal errors with --debug, and one-line recipe errors."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
from bvh_fixtures import bandai_namco_bvh

from pgr2m.cli import main
from pgr2m.data.procedural import PROCEDURAL_CLIPS, walk
from pgr2m.errors import InputError
from pgr2m.files import TEMP_MARK


def test_usdz_bytes_do_not_depend_on_the_clock(tmp_path):
    pytest.importorskip("pxr")
    src = PROCEDURAL_CLIPS["walk"](seconds=1.0).save(tmp_path / "w.npz")
    assert main(["export", str(src), str(tmp_path / "a.usdz")]) == 0
    time.sleep(2.1)  # zip time stamps have a 2 s resolution
    assert main(["export", str(src), str(tmp_path / "b.usdz")]) == 0
    a, b = (tmp_path / "a.usdz").read_bytes(), (tmp_path / "b.usdz").read_bytes()
    assert a == b
    from pxr import Usd

    assert Usd.Stage.Open(str(tmp_path / "a.usdz")).GetDefaultPrim().IsValid()


def test_posecodes_of_a_bandai_namco_bvh_are_those_of_its_t2m_joints(tmp_path, capsys):
    """The 22-joint BVH lists its joints in another order; it is retargeted by name, not read by position."""
    m = PROCEDURAL_CLIPS["wave"]()
    (tmp_path / "w.bvh").write_text(bandai_namco_bvh(m.positions, fps=20))
    np.save(tmp_path / "w.npy", m.positions)
    for f in ("w.bvh", "w.npy"):
        assert main(["posecodes", str(tmp_path / f), "-q", "--out", str(tmp_path / f"{f}.json")]) == 0
    a = np.array(json.loads((tmp_path / "w.bvh.json").read_text())["bins"])
    b = np.array(json.loads((tmp_path / "w.npy.json").read_text())["bins"])
    # spine2 is derived halfway between Spine and Chest: the one source of difference (measured 99.9 %)
    assert a.shape == b.shape and (a == b).mean() > 0.99


def test_unknown_rig_is_refused_by_posecodes_but_exported(tmp_path, capsys):
    m = PROCEDURAL_CLIPS["walk"](seconds=1.0)
    text = bandai_namco_bvh(m.positions, fps=20)
    for i, name in enumerate(("Hips", "Spine", "Chest", "Neck", "Head")):
        text = text.replace(f"JOINT {name}\n", f"JOINT bone{i}\n").replace(f"ROOT {name}\n", f"ROOT bone{i}\n")
    (tmp_path / "r.bvh").write_text(text)
    assert main(["posecodes", str(tmp_path / "r.bvh"), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "r.bvh" in err and "retarget profile" in err


def test_internal_errors_are_one_line_and_debug_shows_the_traceback(monkeypatch, capsys, tmp_path):
    def boom(args):
        raise ZeroDivisionError("a bug")

    src = PROCEDURAL_CLIPS["walk"](seconds=1.0).save(tmp_path / "w.npz")
    # the parser binds func at build time: patch through the registry
    import pgr2m.cli as cli_mod

    real_build = cli_mod._build

    def build():
        cli = real_build()
        cli._parsers["posecodes"].set_defaults(func=boom)
        return cli

    monkeypatch.setattr(cli_mod, "_build", build)
    assert main(["posecodes", str(src)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error: ZeroDivisionError: a bug" in err and "--debug" in err
    assert main(["--debug", "posecodes", str(src)]) == 1
    assert "Traceback (most recent call last)" in capsys.readouterr().err


def test_recipe_problems_on_one_line(tmp_path, capsys):
    (tmp_path / "r.toml").write_text('[[job]]\nname = "j"\nprocedural = "walk"\nfps = 1e9\nseconds = "abc"\n'
                                     'caption = 5\noutputs = ["npz"]\n')
    assert main(["recipe", "check", str(tmp_path / "r.toml")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "3 problem(s)" in err and "fps" in err and "seconds" in err


def test_out_of_range_values_refused_before_work(tmp_path, capsys):
    for argv in (["generate", "walk", "--temperature", "nan", "--out", str(tmp_path / "o")],
                 ["generate", "walk", "--seconds", "inf", "--out", str(tmp_path / "o")],
                 ["export", "procedural:walk", str(tmp_path / "o.glb"), "--segments", "100000"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and argv[argv.index(next(a for a in argv if a.startswith("--")))] in err
    assert not (tmp_path / "o").exists()
    # the command line took --fps 1000 for a render and the renderer then refused it with its own (0, 240]
    from pgr2m.cli.values import COMMAND_RANGES
    from pgr2m.render.compose import RenderConfig

    assert main(["render", "procedural:walk", "--fps", "1000", "--out", str(tmp_path / "r.mp4")]) == 2
    assert "--fps 1000.0: expected a finite number > 0 and <= 240" in capsys.readouterr().err
    from pgr2m.recipe.schema import MAX_FPS

    hi = COMMAND_RANGES[("render", "fps")].hi                 # the renderer's limit, written where its import is
    assert hi == MAX_FPS                                      # too slow for the command line's start: kept equal
    RenderConfig(fps=hi).validate()
    with pytest.raises(InputError, match="fps"):
        RenderConfig(fps=hi + 1).validate()


def test_guidance_has_one_limit_everywhere(tmp_path):
    # recipes refused guidance above 10 while generate took up to 100 and the built-in model's bundle samples two
    # rare actions at its measured 16: one limit for the command line, recipes and the library
    from pgr2m.cli.values import VALUE_RANGES
    from pgr2m.pipeline.text_to_motion import MAX_GUIDANCE
    from pgr2m.recipe import RecipeError, load_recipe
    from pgr2m.recipe.schema import MAX_GUIDANCE as RECIPE_MAX

    assert VALUE_RANGES["guidance"].hi == RECIPE_MAX == MAX_GUIDANCE
    text = '[[job]]\nname = "a"\nmodel = "default"\nprompt = "a person walks forward"\nguidance = {g}\n'
    recipe = tmp_path / "r.toml"
    recipe.write_text(text.format(g=16))
    assert load_recipe(recipe).jobs[0].tracks[0].guidance == 16
    recipe.write_text(text.format(g=MAX_GUIDANCE + 1))
    with pytest.raises(RecipeError, match="guidance"):
        load_recipe(recipe)


def test_every_command_says_what_it_does(capsys):
    # `pgr2m --help` lists each command with a line on what it does (retarget had none)
    import re

    with pytest.raises(SystemExit):
        main(["--help"])
    listing = capsys.readouterr().out
    rows = dict(re.findall(r"^    ([a-z]+)[ ]*(.*)$", listing, re.M))      # each command: its help's first line
    assert {"generate", "edit", "export", "retarget", "cleanup", "render", "recipe"} <= set(rows), rows
    assert all(len(h) > 10 for h in rows.values()), rows


def _unwritable_folder():
    """A folder no process can create files in, root included (/proc), or None."""
    import tempfile

    try:
        fd, tmp = tempfile.mkstemp(dir="/proc")
    except OSError:
        return Path("/proc")
    os.close(fd)
    os.unlink(tmp)
    return None


def test_an_unwritable_output_is_named_before_any_work(tmp_path, capsys):
    # permission bits do not say (root on /proc): each command tries its output folder before work, and the
    # atomic writer names the user's path, not its temporary sibling's (".x.json.pgr2m-…")
    from pgr2m.files import write_bytes_atomic

    bad = _unwritable_folder()
    if bad is None:
        pytest.skip("no folder here refuses new files")
    motion = tmp_path / "m.npz"
    walk(seconds=1.0).save(motion)
    for argv in (["posecodes", str(motion), "--out", str(bad / "x.json")],
                 ["render", str(motion), "--out", str(bad / "x.mp4")],
                 ["export", str(motion), str(tmp_path / "ok.bvh"), str(bad / "x.bvh")],
                 ["cleanup", str(motion), "--out", str(bad / "c.npz")],
                 ["retarget", str(motion), "--to", str(motion), "--out", str(bad / "r.bvh")],
                 ["generate", "a person walks", "--out", str(bad / "gen")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{bad}" in err and TEMP_MARK not in err and "cannot write" in err, err
    assert not (tmp_path / "ok.bvh").exists()
    with pytest.raises(InputError, match=r"/proc/x\.bin: cannot be written") as info:
        write_bytes_atomic(bad / "x.bin", b"x")
    assert TEMP_MARK not in str(info.value)


def test_a_read_only_file_system_is_named_as_such(tmp_path, monkeypatch):
    # a read-only mount was reported as "permission denied", sending the user to chmod
    from types import SimpleNamespace

    from pgr2m.cli import values

    monkeypatch.setattr(values.os, "access", lambda *a, **k: False)
    monkeypatch.setattr(values.os, "statvfs", lambda p: SimpleNamespace(f_flag=os.ST_RDONLY))
    with pytest.raises(InputError, match=r"cannot write in .* \(a read-only file system\); expected a writable"):
        values.check_output_folder(tmp_path / "out")
    with pytest.raises(InputError, match=r"a read-only file system"):
        values.check_output_file(tmp_path / "x.bvh")
    monkeypatch.setattr(values.os, "statvfs", lambda p: SimpleNamespace(f_flag=0))
    with pytest.raises(InputError, match=r"\(permission denied\)"):
        values.check_output_folder(tmp_path / "out")


def test_a_malformed_timeline_makes_no_output_folder(tmp_path, capsys):
    # refused before the model loads and before --out is made (an empty folder was left behind)
    for timeline, why in (("4-0: a person walks forward", "must be after the start"),
                          ("0-4 a person walks", "expected 'START-END: prompt'"),
                          ("0-4: a person walks; 3-6: a person bows", "should start at 4 s"),
                          ("0-4: ", "has no prompt")):
        out = tmp_path / "shot"
        assert main(["generate", "--timeline", timeline, "--model", str(tmp_path / "no-model"), "--out",
                     str(out)]) == 2
        assert why in capsys.readouterr().err and not out.exists(), timeline


def test_a_negative_span_is_named(tmp_path, capsys):
    # "--frames -5:10" read as an option gave argparse's "expected one argument"; the span's own check names it
    motion = tmp_path / "m.npz"
    walk(seconds=1.0).save(motion)
    assert main(["posecodes", str(motion), "--frames", "-5:10", "-q"]) == 2
    assert "--frames '-5:10': expected 0 <= START < STOP <= 20" in capsys.readouterr().err


def test_sigterm_removes_what_a_recipe_was_making(tmp_path):
    """Killed with SIGTERM (a pipeline's timeout, a closed terminal), a recipe left its staging folder beside the
    job's outputs until the next run removed it. SIGTERM now unwinds the command as Ctrl-C does: nothing left,
    "pgr2m: terminated", exit status 143."""
    import signal
    import subprocess
    import sys

    recipe = tmp_path / "r.toml"
    recipe.write_text('[recipe]\nname = "t"\nformat = 1\n[defaults]\nsize = "320x240"\nseconds = 6.0\n'
                      '[[job]]\nname = "walk"\noutputs = ["mp4", "bvh"]\n[[job.track]]\nprocedural = "walk"\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "pgr2m", "recipe", "run", str(recipe), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if out.is_dir() and any(TEMP_MARK in p.name for p in out.iterdir()):
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()            # still making the job: staging in place
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "pgr2m: terminated" in err, err
    assert not [p.name for p in out.iterdir() if TEMP_MARK in p.name]


def test_an_output_that_is_the_input_is_refused(tmp_path, capsys):
    """``pgr2m cleanup take.bvh --out take.bvh`` wrote the cleaned take over the mocap it read, saying only
    "(replaced the file that was there)" (an audit). cleanup, export and retarget now refuse such an output."""
    take = tmp_path / "take.bvh"
    take.write_text(bandai_namco_bvh(walk(seconds=2.0).positions, fps=30))
    before = take.read_bytes()
    for argv in (["cleanup", str(take), "--out", str(take)],
                 ["export", str(take), str(tmp_path / "." / "take.bvh")],
                 ["retarget", "procedural:walk", "--to", str(take), "--out", str(take)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is the input" in err[0] and "take.bvh" in err[0], err
    assert take.read_bytes() == before
    assert main(["cleanup", str(take), "--out", str(tmp_path / "clean.bvh")]) == 0       # another path: written


def test_a_span_outside_the_motion_is_refused(tmp_path, capsys):
    """``render … --span 70:90`` of a 60-frame motion wrote the picture, its span nowhere (an audit); ``edit
    --frames`` refused the same span. The renderer refuses it too (and a recipe's job, naming the job)."""
    src = PROCEDURAL_CLIPS["walk"](seconds=3.0).save(tmp_path / "w.npz")       # 60 frames
    assert main(["render", str(src), "--span", "50:70", "--out", str(tmp_path / "r.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "span 50:70" in err[0] and "60 frames" in err[0], err
    assert not list(tmp_path.glob("r*"))
    assert main(["render", str(src), "--span", "40:60", "--out", str(tmp_path / "r.png")]) == 0


def test_a_full_disk_is_said_for_movies_and_usd(tmp_path, capsys, monkeypatch):
    """On a full disk ``render … x.mp4`` ended silently with exit 141 (ffmpeg died; the broken pipe to it was taken
    for stdout's reader going away) and ``export … x.usda`` was "internal error: ErrorException …" (an audit)."""
    import pgr2m.render.video as video

    fake = tmp_path / "ffmpeg"                        # an ffmpeg that reads a little and finds the disk full
    fake.write_text("#!/bin/sh\nhead -c 1000 > /dev/null\necho 'x.mp4: No space left on device' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setattr(video, "ffmpeg_exe", lambda: str(fake))
    src = PROCEDURAL_CLIPS["walk"](seconds=1.0).save(tmp_path / "w.npz")
    assert main(["render", str(src), "--out", str(tmp_path / "r.mp4"), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == f"pgr2m: error: {tmp_path / 'r.mp4'}: no space left on the device", err
    assert not [p for p in tmp_path.iterdir() if p.name.startswith((".r.mp4", "r.mp4"))]
    pytest.importorskip("pxr")
    from pxr import Sdf

    def full(self, *args, **kwargs):
        raise RuntimeError("Error in 'ArFilesystemWritableAsset::Write': 'Error occurred writing file: No space "
                           "left on device'")

    monkeypatch.setattr(Sdf.Layer, "Export", full)
    for suffix in (".usda", ".usdz"):
        assert main(["export", str(src), str(tmp_path / f"x{suffix}")]) == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert err.endswith(f"x{suffix}: no space left on the device"), err
    assert not list(tmp_path.glob("*x.usd*"))


def test_an_empty_out_or_prompt_is_refused_before_anything_is_made(tmp_path, capsys, monkeypatch):
    # `--out ""` (an unset shell variable) wrote into the current folder; an empty prompt left an empty --out
    monkeypatch.chdir(tmp_path)
    motion = tmp_path / "m.npz"
    walk(seconds=1.0).save(motion)
    for argv in (["generate", "a person bows", "--out", ""], ["export", str(motion), ""],
                 ["render", str(motion), "--out", ""], ["generate", "  ", "--out", str(tmp_path / "gen")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and ("is empty; expected a path" in err or "an empty prompt" in err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


def test_vocab_check_strict_is_a_gate(capsys):
    from pgr2m.pipeline.bundle import default_model_path

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    assert main(["vocab", "check", "a person walks forward", "--strict"]) == 0
    assert main(["vocab", "check", "a person walks forward", "a person does a backflip", "--strict"]) == 2
    assert "strict vocabulary: 1 prompt(s)" in capsys.readouterr().err
    assert main(["vocab", "check", "a person does a backflip"]) == 0            # without --strict: reported only
    assert main(["vocab", "check", ""]) == 2


def test_an_output_named_twice_is_refused(tmp_path, capsys, monkeypatch):
    # `retarget … --out a.glb a.glb` wrote the file twice, the second time "(replaced the file that was there)"
    monkeypatch.chdir(tmp_path)
    motion = tmp_path / "m.npz"
    walk(seconds=1.0).save(motion)
    for argv in (["export", str(motion), "a.bvh", "./a.bvh"],
                 ["retarget", str(motion), "--to", str(motion), "--out", "b.bvh", str(tmp_path / "b.bvh")]):
        assert main(argv) == 2, argv
        assert "named twice as an output" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


def test_generate_s_line_says_each_thing_once_and_keeps_long_timelines_short():
    # CoMo's short dance said "0 of 20" twice; a 300-segment timeline printed a 6 KB line
    from pgr2m.cli.cmd_generate import SHOWN_TEXT, vocabulary_flag

    v = {"known": True, "rare": True, "guidance": 16.0, "similarity": 1.0,
         "measured": {"passed": 0, "seeds": 20, "check": "x", "prompt": "p"}}
    flag = vocabulary_flag(v, 16.0, 4.0)
    assert flag.count("0 of 20") == 1 and "[guidance 16 and 4 s, measured for its action]" in flag
    ok = dict(v, rare=False, measured={"passed": 19, "seeds": 20, "check": "x", "prompt": "p"})
    assert vocabulary_flag(ok, 16.0) == "[guidance 16, measured for its action: 19 of 20 seeds passed its check]"
    assert SHOWN_TEXT <= 120


def test_eval_tokenizer_takes_a_model_bundle_for_its_tokenizers():
    # `eval tokenizer default` (or the bundle's folder) was refused; only its tokenizer/ folder was read
    from pgr2m.cli.cmd_eval_tokenizer import _tokenizer_runs
    from pgr2m.pipeline.bundle import default_model_path

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    bundle = default_model_path()
    runs = _tokenizer_runs(["default", str(bundle), "some/run"])
    assert [Path(r).name for r in runs] == ["tokenizer", "tokenizer-como", "tokenizer", "tokenizer-como", "run"]


def test_a_model_path_that_is_not_there_is_named_as_missing(tmp_path, capsys, monkeypatch):
    # "--model /nonexistent/x" said "neither a checkpoint folder nor a training run"
    monkeypatch.chdir(tmp_path)
    assert main(["generate", "a person bows", "--model", "no/such/model", "--out", str(tmp_path / "g")]) == 2
    err = capsys.readouterr().err
    assert f"no/such/model: no such file or folder (relative to {tmp_path})" in err and not (tmp_path / "g").exists()
