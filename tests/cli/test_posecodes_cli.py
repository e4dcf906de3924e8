"""``pgr2m posecodes``: printed codes, JSON and PNG outputs, frame ranges, resampling, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pgr2m.cli import main
from pgr2m.cli.cmd_posecodes import parse_frames
from pgr2m.errors import InputError
from pgr2m.motion import Motion, resample_positions
from pgr2m.posecodes import CATEGORIES, category_names, code_names, convert_bins, parse


@pytest.fixture()
def walk_file(tmp_path, walk_motion):
    path = tmp_path / "walk.npz"
    walk_motion.save(path)
    return path


def test_prints_every_fourth_frame(walk_file, walk_motion, capsys):
    assert main(["posecodes", str(walk_file), "--frames", "8:30"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split(" (")[0] for ln in lines] == [f"frame {f}" for f in (8, 12, 16, 20, 24, 28)]
    expect = parse(walk_motion.positions[8:9]).bins[0]
    names = code_names()
    assert lines[0].split(": ", 1)[1].split("; ") == [names[c.code_start + int(b)]
                                                      for c, b in zip(CATEGORIES, expect, strict=True)]


def test_json_output(walk_file, walk_motion, tmp_path, capsys):
    out = tmp_path / "codes.json"
    assert main(["posecodes", str(walk_file), "--convention", "official", "-q", "--out", str(out)]) == 0
    assert capsys.readouterr().out == ""
    doc = json.loads(out.read_text())
    t = walk_motion.num_frames
    assert doc["frames"] == list(range(0, t, 4)) and doc["stride"] == 4 and doc["fps"] == 20.0
    assert doc["convention"] == "official" and doc["category_names"] == category_names()
    bins = torch.tensor(doc["bins"])
    assert torch.equal(bins, parse(walk_motion.positions[::4], convention="official").bins)
    names = code_names("official")
    for row_names, row_ids, row_bins in zip(doc["codes"], doc["code_ids"], doc["bins"], strict=True):
        assert len(row_names) == 70
        assert row_names == [names[i] for i in row_ids]
        assert row_ids == [c.code_start + b for c, b in zip(CATEGORIES, row_bins, strict=True)]
    # official bins carry body-true names: the same names as the body parse of the same frames
    body = parse(walk_motion.positions[::4]).bins
    assert torch.equal(convert_bins(bins, "official", "body"), body)
    body_names = code_names()
    first_row = [body_names[c.code_start + int(b)] for c, b in zip(CATEGORIES, body[0], strict=True)]
    assert doc["codes"][0] == first_row
    # deterministic bytes
    first = out.read_bytes()
    assert main(["posecodes", str(walk_file), "--convention", "official", "-q", "--out", str(out)]) == 0
    assert out.read_bytes() == first


def test_png_timeline(walk_file, tmp_path):
    pytest.importorskip("matplotlib")
    pytest.importorskip("PIL")
    out = tmp_path / "timeline.png"
    assert main(["posecodes", str(walk_file), "-q", "--frames", "0:40", "--out", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image
    with Image.open(out) as img:
        w, h = img.size
        pixels = np.asarray(img.convert("RGB"))
    assert h > 1000 and w > 900  # 70 readable rows plus names
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50  # not blank


def test_resamples_to_20fps(tmp_path, walk_motion, capsys):
    fast = Motion.from_joints(resample_positions(walk_motion.positions, 20.0, 40.0), fps=40.0)
    assert fast.num_frames == 2 * walk_motion.num_frames - 1
    path = tmp_path / "fast.npz"
    fast.save(path)
    out = tmp_path / "c.json"
    assert main(["posecodes", str(path), "-q", "--out", str(out)]) == 0
    assert "resampled" in capsys.readouterr().err
    doc = json.loads(out.read_text())
    direct = parse(walk_motion.positions[::4]).bins
    assert (torch.tensor(doc["bins"]) != direct).float().mean() < 0.01  # interpolation round trip


def test_resample_linear_values():
    x = np.arange(5, dtype=np.float32)[:, None, None] * np.ones((1, 2, 3), np.float32)  # 5 frames at 10 fps
    y = resample_positions(x, 10.0, 20.0)
    assert y.shape == (9, 2, 3)
    np.testing.assert_allclose(y[:, 0, 0], np.arange(9) / 2)
    assert resample_positions(x, 20.0, 20.0) is x


@pytest.mark.parametrize("text, message", [
    ("5", "expected START:STOP"), ("a:b", "must be integers"), ("10:5", "0 <= START < STOP <= 60"),
    ("0:61", "STOP <= 60"), ("-1:4", "0 <= START"),
])
def test_parse_frames_errors(text, message):
    with pytest.raises(InputError, match=message):
        parse_frames(text, 60)


def test_parse_frames_open_ends():
    assert parse_frames(None, 60) == (0, 60)
    assert parse_frames("20:", 60) == (20, 60)
    assert parse_frames(":8", 60) == (0, 8)


def test_cli_errors(walk_file, tmp_path, capsys):
    assert main(["posecodes", str(walk_file), "--frames", "50:10"]) == 2
    err = capsys.readouterr().err
    assert "--frames '50:10'" in err and err.count("\n") == 1
    assert main(["posecodes", str(walk_file), "--out", str(tmp_path / "codes.txt")]) == 2
    assert ".json" in capsys.readouterr().err
    assert main(["posecodes", str(tmp_path / "missing.npz")]) == 2
    kit = tmp_path / "kit.npy"
    np.save(kit, np.zeros((10, 21, 3), np.float32))
    assert main(["posecodes", str(kit)]) == 2
    assert "22-joint" in capsys.readouterr().err


def test_timeline_is_body_true_and_checks_input(walk_motion, tmp_path):
    pytest.importorskip("matplotlib")
    from pgr2m.posecodes import draw_timeline

    frames = list(range(0, 24, 4))
    body = parse(walk_motion.positions[frames]).bins
    official = parse(walk_motion.positions[frames], convention="official").bins
    from pgr2m.posecodes.timeline import OFFICIAL_NOTE

    a = draw_timeline(body, tmp_path / "a.png", frames=frames, title="walk" + OFFICIAL_NOTE).read_bytes()
    b = draw_timeline(official, tmp_path / "b.png", frames=frames, convention="official", title="walk")
    # the official bins are drawn with their body-true meaning (and a note says so); no timestamp is written
    assert a == b.read_bytes()
    with pytest.raises(InputError, match=r"\(T, 70\)"):
        draw_timeline(body[:, :69], tmp_path / "c.png")
    with pytest.raises(InputError, match="PNG"):
        draw_timeline(body, tmp_path / "c.jpg")
    with pytest.raises(InputError, match="frame numbers"):
        draw_timeline(body, tmp_path / "c.png", frames=[0, 4])
    assert not (tmp_path / "c.png").exists()


def test_frames_are_the_motion_s_own_at_its_own_rate(tmp_path, capsys):
    # as in `pgr2m edit`: a 30 fps file's --frames count its own frames (they counted the 20 fps resampling, so
    # a whole 30 fps take's 0:T was refused); the codes are those of the matching 20 fps frames
    from pgr2m.data.procedural import walk

    m = walk(seconds=3.0, fps=30.0)
    m.save(tmp_path / "w30.npz")
    t = m.num_frames
    assert main(["posecodes", str(tmp_path / "w30.npz"), "--frames", f"0:{t}", "-q"]) == 0
    assert f"frames 0:{t} are 0:60 there" in capsys.readouterr().err
    assert main(["posecodes", str(tmp_path / "w30.npz"), "--frames", "30:60", "--out", str(tmp_path / "a.json"),
                 "-q"]) == 0
    m.resampled(20.0).save(tmp_path / "w20.npz")
    assert main(["posecodes", str(tmp_path / "w20.npz"), "--frames", "20:40", "--out", str(tmp_path / "b.json"),
                 "-q"]) == 0
    a, b = (json.loads((tmp_path / f"{k}.json").read_text()) for k in "ab")
    assert a["frames"] == b["frames"]
    assert main(["posecodes", str(tmp_path / "w30.npz"), "--frames", f"0:{t + 1}"]) == 2
    assert f"the motion has {t} frames at 30 fps" in capsys.readouterr().err
