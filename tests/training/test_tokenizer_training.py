"""Tokenizer training and evaluation end to end, through the CLI, on a tiny procedural HumanML3D-layout set."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from pgr2m.cli import main
from pgr2m.data.features import features_to_joints, joints_to_features
from pgr2m.data.procedural import squat, walk, wave
from pgr2m.data.recovery import features_to_joints_np
from pgr2m.interop.loading import resolve_tokenizer_run as resolve_run
from pgr2m.model.checkpoint import load_checkpoint
from pgr2m.model.tokenizer import Tokenizer, tokenizer_config
from pgr2m.posecodes import CATEGORIES
from pgr2m.training.tokenizer import load_tokenizer_run, pose_code_parser


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    root = tmp_path_factory.mktemp("hml")
    clips = {
        "walk_a": walk(4.0, speed_mps=1.0), "walk_b": walk(4.0, speed_mps=1.4, turn_deg=30),
        "walk_c": walk(4.0, speed_mps=0.8, turn_deg=-20), "wave_r": wave(4.0, side="right"),
        "wave_l": wave(4.0, side="left"), "squat": squat(4.0), "walk_v": walk(4.0, speed_mps=1.2),
        "wave_v": wave(4.0, side="right"),
    }
    for sub in ("new_joint_vecs", "new_joints", "texts"):
        (root / sub).mkdir()
    feats = {}
    for name, m in clips.items():
        f = joints_to_features(m.positions)
        feats[name] = f
        np.save(root / "new_joint_vecs" / f"{name}.npy", f)
        np.save(root / "new_joints" / f"{name}.npy", features_to_joints(f))
        (root / "texts" / f"{name}.txt").write_text(f"a person does {name}#a/DET#0.0#0.0\n")
    names = list(clips)
    (root / "train.txt").write_text("\n".join(names[:6]) + "\n")
    (root / "val.txt").write_text("\n".join(names[6:]) + "\n")
    (root / "test.txt").write_text("\n".join(names[6:]) + "\n")
    allf = np.concatenate(list(feats.values()))
    np.save(root / "Mean.npy", allf.mean(0).astype(np.float32))
    np.save(root / "Std.npy", (allf.std(0) + 1e-2).astype(np.float32))
    return root


def _train(data, out, backend="pgr2m", steps=4, extra=()):
    return main(["train", "tokenizer", "--data", str(data), "--out", str(out), "--config", "tiny",
                 "--backend", backend, "--steps", str(steps), "--batch-size", "4", "--eval-every", "2",
                 "--quiet", *extra])


def test_train_and_eval_through_the_cli(tiny_data, tmp_path, capsys):
    torch.set_num_threads(1)
    assert _train(tiny_data, tmp_path / "pg") == 0
    assert _train(tiny_data, tmp_path / "co", backend="como") == 0
    for run in ("pg", "co"):
        for name in ("train_log.csv", "val_log.csv", "log.jsonl", "curves.png", "best/config.json",
                     "last/model.safetensors", "last/optimizer.safetensors"):
            assert (tmp_path / run / name).is_file(), f"{run}/{name}"
    val = list(csv.DictReader(open(tmp_path / "pg" / "val_log.csv")))
    assert [int(r["step"]) for r in val] == [2, 4]
    assert {"val_mpjpe_mm", "val_mpjpe_pose_only_mm", "val_perplexity", "val_orthogonality"} <= set(val[0])
    ck = load_checkpoint(tmp_path / "pg" / "last", kind="tokenizer")
    assert ck.extra["backend"] == "pgr2m" and ck.config["num_stages"] == 2
    run = load_tokenizer_run(tmp_path / "pg")                     # the run folder → its best checkpoint
    assert run.folder == tmp_path / "pg" / "best" and run.pose_convention == "body"
    assert run.tokenizer.config.num_stages == 2 and not run.tokenizer.training
    np.testing.assert_array_equal(run.normalisation[0], np.load(tiny_data / "Mean.npy"))
    np.testing.assert_array_equal(run.normalisation[1], np.load(tiny_data / "Std.npy"))
    capsys.readouterr()
    rc = main(["eval", "tokenizer", str(tmp_path / "pg"), str(tmp_path / "co"), "--data", str(tiny_data),
               "--json", str(tmp_path / "ev.json"), "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "MPJPE" in text and "per-stage perplexity" in text
    report = json.loads((tmp_path / "ev.json").read_text())
    pg, co = report[str(tmp_path / "pg")], report[str(tmp_path / "co")]
    assert len(pg["mpjpe_mm"]) == 3 and len(co["mpjpe_mm"]) == 1  # stages 0, 1, 2 vs pose only
    assert pg["clips"] == 2 and "perplexity_whole_set" not in co
    # every number equals an independent recomputation from the checkpoint: decode per stage count, NumPy
    # joint recovery, root-aligned MPJPE, whole-set histograms (eq. 19), category-mean Gram matrix (eq. 20)
    for run, doc in (("pg", pg), ("co", co)):
        want = _recompute_eval(tmp_path / run, tiny_data, ["walk_v", "wave_v"])
        assert doc["mpjpe_mm"] == pytest.approx(want["mpjpe_mm"], rel=1e-4), run
        assert doc["root_path_mm"] == pytest.approx(want["root_path_mm"], rel=1e-4), run
        assert doc["orthogonality_categories"] == pytest.approx(want["orthogonality_categories"], rel=1e-6)
    assert pg["perplexity_whole_set"] == pytest.approx(want_pg_ppl(tmp_path / "pg", tiny_data), rel=1e-5)


def _codes_and_motion(run, data, name):
    """One test clip cropped to whole latent frames: pose codes (1, T′, P), normalised (1, T, F), raw (T, F)."""
    feats = np.load(data / "new_joint_vecs" / f"{name}.npy")
    length = feats.shape[0] // 4 * 4
    codes = pose_code_parser()(np.load(data / "new_joints" / f"{name}.npy"))[:length:4]
    mean, std = run.normalisation
    raw = feats[:length].astype(np.float32)
    return torch.from_numpy(codes)[None], torch.from_numpy((raw - mean) / std)[None], raw


def _recompute_eval(folder, data, names):
    run = load_tokenizer_run(folder)
    tok, (mean, std) = run.tokenizer, run.normalisation
    stages = range(tok.config.num_stages + 1)
    err, root, frames = np.zeros(len(stages)), np.zeros(len(stages)), 0
    for name in names:
        codes, motion, raw = _codes_and_motion(run, data, name)
        with torch.no_grad():
            indices = tok.encode(motion, codes).residual_indices
            for s in stages:
                recon = tok.decode(codes, indices if s else None, stages=s)[0].numpy() * std + mean
                pred, gt = features_to_joints_np(recon), features_to_joints_np(raw)
                d = (pred - pred[:, :1]) - (gt - gt[:, :1])
                err[s] += np.linalg.norm(d.astype(np.float64), axis=-1).mean(-1).sum()
                root[s] += np.linalg.norm((pred[:, 0] - gt[:, 0])[:, [0, 2]].astype(np.float64), axis=-1).sum()
        frames += raw.shape[0]
    book = tok.pose_encoder.codebook.weight.detach().double().numpy()
    means = np.stack([book[list(c.code_ids)].mean(0) for c in CATEGORIES])
    v = means / np.linalg.norm(means, axis=1, keepdims=True)
    gram = v @ v.T - np.eye(len(v))
    return {"mpjpe_mm": list(err / frames * 1000.0), "root_path_mm": list(root / frames * 1000.0),
            "orthogonality_categories": float((gram ** 2).sum() / (len(v) * (len(v) - 1)))}


def want_pg_ppl(folder, data):
    """Eq. 19 on one histogram per stage over both test clips, averaged over the stages."""
    run = load_tokenizer_run(folder)
    k = run.tokenizer.config.codebook_size
    picked = []
    for name in ("walk_v", "wave_v"):
        codes, motion, _ = _codes_and_motion(run, data, name)
        with torch.no_grad():
            picked.append(run.tokenizer.encode(motion, codes).residual_indices[0].numpy())  # (S, T′)
    ppl = []
    for stage in np.concatenate(picked, axis=1):
        u = np.bincount(stage, minlength=k) / stage.size
        ppl.append(np.exp(-(u * np.log(u + 1e-7)).sum()))
    return float(np.mean(ppl))


def test_resume_matches_an_uninterrupted_run(tiny_data, tmp_path):
    torch.set_num_threads(1)
    assert _train(tiny_data, tmp_path / "full", steps=4) == 0
    assert _train(tiny_data, tmp_path / "part", steps=2) == 0
    assert _train(tiny_data, tmp_path / "part", steps=4, extra=("--resume",)) == 0
    a = Tokenizer.from_checkpoint(tmp_path / "full" / "last").state_dict()
    b = Tokenizer.from_checkpoint(tmp_path / "part" / "last").state_dict()
    assert load_checkpoint(tmp_path / "part" / "last").extra["step"] == 4
    assert a.keys() == b.keys()
    for k in a:  # same windows, same dropout draws, codebooks not re-initialised → identical weights
        assert torch.equal(a[k], b[k]), k


def test_cli_refuses_bad_input(tiny_data, tmp_path, capsys):
    assert _train(tiny_data, tmp_path / "x", steps=2) == 0
    assert _train(tiny_data, tmp_path / "x", steps=2) == 2  # exists, no --resume
    assert "--resume" in capsys.readouterr().err
    assert main(["eval", "tokenizer", str(tmp_path / "nothing"), "--data", str(tiny_data)]) == 2
    assert "no tokenizer checkpoint" in capsys.readouterr().err
    assert main(["train", "tokenizer", "--data", str(tmp_path / "missing"), "--out", str(tmp_path / "y"),
                 "--config", "tiny", "--quiet"]) == 2


def test_resolve_run_prefers_best(tmp_path):
    from pgr2m.model.checkpoint import save_checkpoint

    tok = Tokenizer(tokenizer_config("tiny"))
    save_checkpoint(tmp_path / "r" / "last", tok, tok.config, "tokenizer")
    assert resolve_run(tmp_path / "r") == tmp_path / "r" / "last"
    save_checkpoint(tmp_path / "r" / "best", tok, tok.config, "tokenizer")
    assert resolve_run(tmp_path / "r") == tmp_path / "r" / "best"
    assert isinstance(Tokenizer.from_checkpoint(tmp_path / "r"), Tokenizer)  # a run folder works too
