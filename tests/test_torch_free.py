"""The commands that need no model start without torch (issue 14: importing torch costs ~4 s per process).

Each command runs in a fresh interpreter (``sys.executable -c``) on inputs the test writes itself, and the
interpreter then asserts that ``torch`` was never imported. ``export`` has its own such test in
tests/exporters/test_export_mocap.py.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pgr2m.data.procedural import squat, walk, wave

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
    from tiny_dataset import write_dataset

    root = write_dataset(tmp_path / "data")
    (root / "test.txt").write_text("squat\n")
    out = run_without_torch(["data", "info", str(root)])
    assert "train      3 clips" in out and "a person" in out


@pytest.mark.parametrize("recipe", sorted(p.name for p in (REPO / "recipes").glob("*.toml")))
def test_recipe_check_does_not_import_torch(recipe):
    # every shipped recipe: an edit's instruction and a shot's timeline are checked without torch too (fig6 and
    # longshot imported it through the editing and shot modules)
    out = run_without_torch(["recipe", "check", str(REPO / "recipes" / recipe)])
    assert "ok" in out


@pytest.mark.parametrize("source", ["npz", "bvh", "procedural:walk"])
def test_render_does_not_import_torch(clips, source):
    motion = str(clips[source]) if source in clips else source
    png = clips["dir"] / f"{source.replace(':', '_')}.png"
    run_without_torch(["render", motion, "--out", str(png), "--frame", "5", "--size", "96x72"])
    pixels = np.asarray(Image.open(png).convert("L"), dtype=np.float64)
    assert pixels.shape[0] == 72 and pixels.std() > 1.0  # a real picture, not a blank frame


def test_render_of_a_features_npy_does_not_import_torch(clips):
    from pgr2m.data.features import joints_to_features

    npy = clips["dir"] / "walk_features.npy"
    np.save(npy, joints_to_features(walk(seconds=1.0).positions))
    png = clips["dir"] / "features.png"
    run_without_torch(["render", str(npy), "--out", str(png), "--frame", "5", "--size", "96x72"])
    assert np.asarray(Image.open(png).convert("L"), dtype=np.float64).std() > 1.0


@pytest.mark.parametrize("clip", [walk(seconds=3.0, turn_deg=120.0), wave(seconds=2.0), squat(seconds=2.0)])
def test_numpy_recovery_equals_the_torch_one_bit_for_bit(clip):
    from pgr2m.data.features import features_to_joints, joints_to_features
    from pgr2m.data.recovery import features_to_joints_np

    feats = joints_to_features(clip.positions)
    assert np.array_equal(features_to_joints_np(feats), features_to_joints(feats))


def test_numpy_recovery_rejects_bad_features():
    from pgr2m.data.recovery import features_to_joints_np
    from pgr2m.errors import InputError

    with pytest.raises(InputError, match="12J"):
        features_to_joints_np(np.zeros((4, 100)))
    bad = np.zeros((4, 263))
    bad[1, 7] = np.nan
    with pytest.raises(InputError, match="NaN"):
        features_to_joints_np(bad)


def test_posecodes_does_not_import_torch_and_writes_the_parse(clips):
    import json

    import torch

    from pgr2m.posecodes import parse

    out = clips["dir"] / "codes.json"
    printed = run_without_torch(["posecodes", str(clips["npz"]), "--out", str(out)])
    assert "frame 0 (0.00 s):" in printed
    doc = json.loads(out.read_text())
    positions = walk(seconds=1.0).positions
    expected = parse(torch.from_numpy(positions[doc["frames"]])).bins  # the torch parse the models train on
    assert doc["bins"] == expected.tolist()
    png = clips["dir"] / "timeline.png"
    run_without_torch(["posecodes", str(clips["bvh"]), "--out", str(png), "--convention", "official", "--quiet"])
    assert np.asarray(Image.open(png).convert("L"), dtype=np.float64).std() > 10.0


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("convention", ["body", "official"])
def test_numpy_parse_equals_the_torch_measurement(dtype, convention):
    import torch

    from pgr2m.posecodes import parse, parse_bins
    from pgr2m.posecodes.binning import bin_values
    from pgr2m.posecodes.measure import measure

    rng = np.random.default_rng(0)
    joints = np.concatenate([c.positions for c in (walk(seconds=3.0, turn_deg=120.0), wave(seconds=2.0),
                                                   squat(seconds=2.0))]).astype(dtype)
    joints = joints + rng.normal(0.0, 0.01, joints.shape).astype(dtype)  # values off the procedural grid
    values = measure(joints)
    tensor_values = measure(torch.from_numpy(joints))  # the torch path (GPU tensors and the label solver's)
    assert values.dtype == dtype and tensor_values.dtype == torch.from_numpy(joints).dtype
    if dtype == np.float32:  # the official parser's precision: bit-identical
        assert values.tobytes() == tensor_values.numpy().tobytes()
    else:  # torch's float64 square root is not correctly rounded: a few ulp apart
        np.testing.assert_allclose(tensor_values.numpy(), values, rtol=0, atol=1e-11)
    assert np.array_equal(bin_values(values), bin_values(tensor_values).numpy())
    a, b = parse_bins(joints, convention), parse(torch.from_numpy(joints), convention)
    assert a.bins.dtype == np.int64 and np.array_equal(a.bins, b.bins.numpy())
    assert np.array_equal(a.values, b.values.numpy())


def test_numpy_parse_rejects_bad_joints():
    import torch

    from pgr2m.errors import InputError
    from pgr2m.posecodes import parse_bins

    with pytest.raises(InputError, match=r"\(\.\.\., T, 22, 3\)"):
        parse_bins(np.zeros((4, 21, 3)))
    bad = np.zeros((4, 22, 3))
    bad[2, 3, 1] = np.inf
    with pytest.raises(InputError, match="NaN or inf"):
        parse_bins(bad)
    with pytest.raises(InputError, match="use parse"):
        parse_bins(torch.zeros(4, 22, 3))


def test_the_console_script_ends_with_main_s_status():
    """``python -m pgr2m`` (and the ``pgr2m`` script) run ``entry``: main's exit status and one-line errors."""
    done = subprocess.run([sys.executable, "-m", "pgr2m", "generate", "a person walks", "--seconds", "0",
                           "--out", "unused"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "--seconds 0.0: expected a finite number > 0" in done.stderr
    assert not (REPO / "unused").exists()
    text = (REPO / "pyproject.toml").read_text()
    assert 'pgr2m = "pgr2m.cli:entry"' in text


def test_the_console_script_s_quick_end_keeps_its_output_and_files(clips, tmp_path):
    """``entry`` ends the process from its last atexit handler: what was printed into a pipe is all there,
    logging's lines too, the written file is whole, and the status is main's."""
    out = tmp_path / "walk.glb"
    done = subprocess.run([sys.executable, "-m", "pgr2m", "-v", "export", str(clips["npz"]), str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert str(out) in done.stdout and done.stdout.endswith("\n")
    assert out.read_bytes()[:4] == b"glTF" and len(out.read_bytes()) == int.from_bytes(out.read_bytes()[8:12],
                                                                                        "little")
    long = walk(seconds=10.0).save(tmp_path / "long.npz")             # its pose codes: far more than a pipe holds
    closed = subprocess.run(f"{sys.executable} -m pgr2m posecodes {long} | head -c 1", shell=True, cwd=REPO,
                            capture_output=True, text=True, timeout=300)
    assert closed.stdout == "f" and closed.stderr == ""                  # a closed pipe ends quietly
