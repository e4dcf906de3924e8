"""The main job on procedural clips (no model): every promised file exists and is non-trivial."""

import json

import numpy as np
import pytest

from pgr2m.cli import main


@pytest.mark.slow
def test_demo_without_a_model(tmp_path, capsys, monkeypatch):
    import pgr2m.pipeline.bundle as bundle

    monkeypatch.setattr(bundle, "DEFAULT_MODEL_DIR", tmp_path / "no-model")
    assert main(["demo", "--out", str(tmp_path / "d"), "--seconds", "1", "--size", "160x120"]) == 0
    out = capsys.readouterr().out
    assert "procedural clips" in out and "comparison.mp4" in out
    index = json.loads((tmp_path / "d" / "index.json").read_text())
    for group in ("motions", "posecodes", "export", "videos"):
        assert index["outputs"][group]
        for rel in index["outputs"][group]:
            assert (tmp_path / "d" / rel).stat().st_size > 100, rel
    import imageio.v3 as iio

    frames = iio.imread(tmp_path / "d" / "videos" / "comparison.mp4")
    assert frames.shape[0] == 20 and np.std(frames[10]) > 5
