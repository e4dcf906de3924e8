"""The commands that need no model start without torch (issue 14: importing torch costs ~4 s per process).

Each command runs in a fresh interpreter (``sys.executable -c``) on inputs the test writes itself, and the
interpreter then asserts that ``torch`` was never imported. ``export`` has its own such test in
tests/test_export_mocap.py.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pgr2m.data.procedural import walk

REPO = Path(__file__).resolve().parents[1]


def run_without_torch(argv: list[str]) -> str:
    """Run ``pgr2m ARGV`` in a new process; fail if it exits non-zero or imported torch. Returns its stdout."""
    code = (
        "import sys\n"
        "from pgr2m.cli import main\n"
        f"rc = main({argv!r})\n"
        "assert rc == 0, f'exit status {rc}'\n"
        "loaded = sorted(m for m in sys.modules if m == 'torch' or m.startswith('torch.'))\n"
        "assert not loaded, f'torch was imported: {loaded[:5]}'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"pgr2m {' '.join(argv)}:\n{done.stdout}\n{done.stderr}"
    return done.stdout


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    """A procedural walk as .npz and as .bvh (the BVH written by the torch-free exporter in-process)."""
    from pgr2m.cli import main

    tmp = tmp_path_factory.mktemp("clips")
    npz = walk(seconds=1.0).save(tmp / "walk.npz")
    bvh = tmp / "walk.bvh"
    assert main(["export", str(npz), str(bvh)]) == 0
    return {"npz": npz, "bvh": bvh, "dir": tmp}


def test_data_info_does_not_import_torch(tmp_path):
    from test_generate_cli import write_dataset

    root = write_dataset(tmp_path / "data")
    (root / "test.txt").write_text("squat\n")
    out = run_without_torch(["data", "info", str(root)])
    assert "train      3 clips" in out and "a person" in out


def test_recipe_check_does_not_import_torch():
    out = run_without_torch(["recipe", "check", str(REPO / "recipes" / "procedural.toml")])
    assert "ok" in out


@pytest.mark.parametrize("source", ["npz", "bvh", "procedural:walk"])
def test_render_does_not_import_torch(clips, source):
    motion = str(clips[source]) if source in clips else source
    png = clips["dir"] / f"{source.replace(':', '_')}.png"
    run_without_torch(["render", motion, "--out", str(png), "--frame", "5", "--size", "96x72"])
    from PIL import Image

    pixels = np.asarray(Image.open(png).convert("L"), dtype=np.float64)
    assert pixels.shape[0] == 72 and pixels.std() > 1.0  # a real picture, not a blank frame
