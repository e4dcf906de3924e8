"""The public surface: ``import pgr2m`` names the common jobs, and the README's Python example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import pgr2m
from pgr2m.pipeline.bundle import default_model_path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_top_level_names_resolve():
    for name in pgr2m.__all__:
        assert getattr(pgr2m, name) is not None, name
    with pytest.raises(AttributeError):
        pgr2m.no_such_thing  # noqa: B018


def test_unknown_model_name_is_an_input_error(tmp_path):
    with pytest.raises(pgr2m.PGR2MError):
        pgr2m.load_model(tmp_path / "nothing-here")


@pytest.mark.skipif(default_model_path() is None, reason="no built-in default model in pgr2m/weights/default")
def test_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    block = re.search(r"<!-- python-example -->\n```python\n(.*?)```", README.read_text(), re.S)
    assert block, "README lost its Python example"
    monkeypatch.chdir(tmp_path)
    exec(compile(block.group(1), "README.md", "exec"), {})
    assert "80 frames at 20.0 fps" in capsys.readouterr().out
    for name in ("walk.glb", "walk.bvh", "edit.mp4"):
        assert (tmp_path / name).stat().st_size > 1000, name
    back = pgr2m.load_motion(tmp_path / "walk.bvh")
    assert back.positions.shape == (80, 22, 3)


@pytest.mark.skipif(default_model_path() is None, reason="no built-in default model in pgr2m/weights/default")
def test_the_python_edit_cleans_up_as_the_command_line_does():
    # pgr2m.edit left the span's feet as the edit made them while `pgr2m edit` planted them (its default)
    model = pgr2m.load_model()
    walk, = pgr2m.generate("a person walks forward", model, seconds=4, seed=0)
    cleaned = pgr2m.edit(walk, "feet apart", model, frames=(20, 60))
    raw = pgr2m.edit(walk, "feet apart", model, frames=(20, 60), cleanup=False)
    assert cleaned.motion.metadata["edit"]["cleanup"] is True
    assert raw.motion.metadata["edit"]["cleanup"] is False
    assert (cleaned.motion.positions[:20] == walk.positions[:20]).all()


@pytest.mark.skipif(default_model_path() is None, reason="no built-in default model in pgr2m/weights/default")
def test_the_api_takes_what_a_user_types_after_the_command_line(tmp_path):
    """An audit's first tries in Python: ``cleanup=False`` on generate (AttributeError: 'bool' object has no
    attribute 'split_steps'), ``frames="20:60"`` on edit (read as frames 2:0), and a motion changed in place
    to NaN or to a million metres (a raw ValueError from the renderer; a BVH pgr2m's own reader refused)."""
    import numpy as np

    model = pgr2m.load_model()
    on, = pgr2m.generate("a person bows", model, seconds=1, seed=0, cleanup=True)
    off, = pgr2m.generate("a person bows", model, seconds=1, seed=0, cleanup=False)
    none, = pgr2m.generate("a person bows", model, seconds=1, seed=0, cleanup=None)
    assert on.metadata["cleanup"] is True and off.metadata["cleanup"] is False
    assert np.array_equal(off.positions, none.positions) and not np.array_equal(on.positions, off.positions)
    shot = pgr2m.generate_shot("0-1: a person bows", model, cleanup=False)
    assert shot.metadata["cleanup"] is False and shot.num_frames == 20
    with pytest.raises(pgr2m.InputError, match="cleanup must be True, False, None or a CleanupConfig"):
        pgr2m.generate("a person bows", model, seconds=1, cleanup="yes")
    walk, = pgr2m.generate("a person walks forward", model, seconds=4, seed=0)
    a = pgr2m.edit(walk, "raise the left arm", model, frames="20:60")
    b = pgr2m.edit(walk, "raise the left arm", model, frames=(20, 60))
    assert np.array_equal(a.motion.positions, b.motion.positions)
    with pytest.raises(pgr2m.InputError, match="expected \\(start, stop\\) whole numbers or 'START:STOP'"):
        pgr2m.edit(walk, "raise the left arm", model, frames="20-60")
    walk.positions[3, 3, 1] = np.inf
    for do in (lambda: pgr2m.render_motions([walk], tmp_path / "x.png"), lambda: pgr2m.export(walk, tmp_path / "x.bvh")):
        with pytest.raises(pgr2m.InputError, match="NaN/inf \\(first at frame 3, joint 3\\)"):
            do()
    walk.positions[:] = 1e5
    with pytest.raises(pgr2m.InputError, match="expected joints within 10000 m"):
        pgr2m.export(walk, tmp_path / "x.bvh")
    assert not list(tmp_path.iterdir())
