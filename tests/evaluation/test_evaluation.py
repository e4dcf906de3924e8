"""Generation metrics against hand-computed values (official code)."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from pgr2m.errors import InputError
from pgr2m.evaluation.protocol import (
    confidence_interval,
    distance_matrix,
    diversity,
    fid,
    frechet_distance,
    matching_scores,
    multimodality,
)


def test_fid_of_a_set_with_itself_is_zero():
    x = np.random.default_rng(0).normal(size=(200, 8))
    assert abs(fid(x, x)) < 1e-8


def test_fid_of_shifted_gaussians_is_the_closed_form():
    # N(μ1, Σ1) vs N(μ2, Σ2) with commuting diagonal covariances: ‖Δμ‖² + Σ (σ1 − σ2)²
    mu1, mu2 = np.zeros(3), np.array([1.0, -2.0, 0.5])
    s1, s2 = np.array([1.0, 4.0, 0.25]), np.array([9.0, 1.0, 0.25])
    closed = float(((mu1 - mu2) ** 2).sum() + ((np.sqrt(s1) - np.sqrt(s2)) ** 2).sum())
    assert frechet_distance(mu1, np.diag(s1), mu2, np.diag(s2)) == pytest.approx(closed, abs=1e-9)
    # the same from samples: whitened draws scaled exactly to those moments
    z = np.random.default_rng(1).normal(size=(4000, 3))
    z = (z - z.mean(0)) / z.std(0, ddof=1)
    z = z @ np.linalg.inv(np.linalg.cholesky(np.cov(z, rowvar=False))).T  # exact identity sample covariance
    a, b = mu1 + z * np.sqrt(s1), mu2 + z * np.sqrt(s2)
    assert fid(a, b) == pytest.approx(closed, rel=1e-6)


def test_fid_of_singular_covariances_is_the_closed_form():
    # rank-1 data in 4-D (a singular covariance product): t vs 2t along one axis, v = var(t) unbiased, gives
    # ‖Δμ‖² + tr(Σ₁ + Σ₂ − 2(Σ₁Σ₂)^½) = 0.5² + (v + 4v − 2·2v) = 0.25 + v
    t = np.linspace(0, 1, 50)[:, None]
    a = np.hstack([t, np.zeros((50, 3))])
    b = np.hstack([2 * t, np.zeros((50, 3))])
    assert fid(a, b) == pytest.approx(0.25 + float(np.var(t, ddof=1)), rel=1e-9)


def test_distance_matrix_matches_pairwise_norms():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(5, 4)), rng.normal(size=(7, 4))
    expected = np.linalg.norm(a[:, None] - b[None], axis=-1)
    assert np.allclose(distance_matrix(a, b), expected, atol=1e-9)


def test_r_precision_of_a_perfect_matching_is_one_and_mm_dist_zero():
    m = np.random.default_rng(3).normal(size=(64, 6)) * 10
    s = matching_scores(m, m)
    assert s.r_precision == (1.0, 1.0, 1.0) and s.mm_dist == pytest.approx(0.0, abs=1e-6) and s.samples == 64


def test_r_precision_by_hand_and_drop_last():
    # 1-D points on a line; text i at i, motion i at i + offset: ranks worked out by hand
    text = np.arange(4.0)[:, None]
    motion = text[[1, 0, 2, 3]] + 0.0  # texts 0 and 1 swapped their motions
    s = matching_scores(text, motion, batch_size=4, top_k=3)
    # text 0: true motion (at 1) ranks 2nd; text 1: true motion (at 0) ranks 2nd; texts 2, 3 rank 1st
    assert s.r_precision == (0.5, 1.0, 1.0)
    assert s.mm_dist == pytest.approx(0.5)
    # a trailing partial batch is dropped, like the reference loader
    s2 = matching_scores(np.vstack([text, [[50.0]]]), np.vstack([motion, [[-50.0]]]), batch_size=4)
    assert s2.samples == 4 and s2.r_precision == s.r_precision
    with pytest.raises(InputError, match="full batch"):
        matching_scores(text, motion, batch_size=32)


def test_r_precision_of_random_embeddings_is_near_chance():
    rng = np.random.default_rng(4)
    s = matching_scores(rng.normal(size=(32 * 40, 8)), rng.normal(size=(32 * 40, 8)))
    for k, r in enumerate(s.r_precision, start=1):
        assert abs(r - k / 32) < 0.03


def test_diversity_of_known_points():
    # two points at distance 2: pairs drawn without replacement are (a,a), (a,b), (b,a) or (b,b)
    pts = np.array([[0.0, 0.0], [2.0, 0.0]])
    values = {round(diversity(pts, times=2, seed=s), 9) for s in range(20)}
    assert values <= {0.0, 2.0} and values == {0.0, 2.0}
    # identical points have zero diversity; a scaled set scales it
    assert diversity(np.ones((500, 3)), seed=0) == 0.0
    x = np.random.default_rng(5).normal(size=(500, 3))
    assert diversity(3 * x, seed=7) == pytest.approx(3 * diversity(x, seed=7))
    # 300 pairs out of 500 equal-spaced points on a circle of radius 1: mean chord ≈ 4/π
    ang = np.linspace(0, 2 * np.pi, 500, endpoint=False)
    circle = np.stack([np.cos(ang), np.sin(ang)], 1)
    assert diversity(circle, seed=1) == pytest.approx(4 / np.pi, rel=0.08)


def test_multimodality_by_hand():
    # each text's generations sit at ±1 on a line: any pair distance is 0 or 2, and all-equal sets give 0
    same = np.zeros((10, 30, 4))
    assert multimodality(same, seed=0) == 0.0
    x = np.random.default_rng(6).normal(size=(10, 30, 4))
    assert multimodality(2 * x, seed=3) == pytest.approx(2 * multimodality(x, seed=3))
    # two texts, two generations each, at distance 2 and 6: both draws are permutations of (0, 1) without
    # replacement, the same for every text, so a seed gives 0 (same order) or (2 + 6) / 2 = 4 (swapped);
    # drawing with replacement would give 1 or 3 for some seeds, pairing across texts other values again
    two = np.zeros((2, 2, 1))
    two[0, 1, 0], two[1, 0, 0] = 2.0, 6.0
    assert {multimodality(two, times=2, seed=s) for s in range(20)} == {0.0, 4.0}
    with pytest.raises(InputError, match="without replacement"):
        multimodality(np.zeros((3, 4, 2)), times=5)


def test_confidence_interval_is_196_std_over_sqrt_r():
    v = [1.0, 2.0, 3.0, 4.0]
    ci = confidence_interval(v)
    assert ci.mean == 2.5 and ci.repeats == 4
    assert ci.ci == pytest.approx(1.96 * np.std(v) / 2)
    assert confidence_interval([5.0]).ci == 0.0


def test_bad_inputs_name_the_problem():
    with pytest.raises(InputError, match="NaN"):
        fid(np.full((4, 2), np.nan), np.zeros((4, 2)))
    with pytest.raises(InputError, match="pair up"):
        matching_scores(np.zeros((32, 2)), np.zeros((31, 2)))
    with pytest.raises(InputError, match="one width"):
        fid(np.zeros((4, 2)), np.zeros((4, 3)))


# ------------------------------------------------------------------------------------------------ driver

class _Recording:
    """MatchingSamples wrapper that remembers the last items handed out (for an oracle generator)."""

    def __init__(self, samples):
        self.samples, self.last = samples, []

    def __len__(self):
        return len(self.samples)

    def reseed(self, seed):
        self.samples.reseed(seed)
        self.last = []

    def __getitem__(self, i):
        item = self.samples[i]
        self.last.append(item)
        return item


@pytest.fixture(scope="module")
def tiny_eval(tmp_path_factory):
    import torch
    from test_evaluator import _evaluator, write_dataset

    from pgr2m.data.dataset import MotionDataset
    from pgr2m.evaluation.matching_samples import MatchingSamples

    torch.manual_seed(0)
    data = write_dataset(tmp_path_factory.mktemp("evaldata") / "d")
    return _evaluator(seed=1), MatchingSamples(MotionDataset(data, "test"), seed=0), data


def test_an_oracle_generator_scores_like_the_ground_truth(tiny_eval):
    from dataclasses import replace

    from pgr2m.evaluation.protocol import PAPER_PROTOCOL, evaluate_generation

    ev, samples, _ = tiny_eval
    rec = _Recording(samples)
    calls = []

    def oracle(texts, seeds):
        calls.append(list(seeds))
        items = rec.last[-len(texts):]
        assert [it.text for it in items] == list(texts)
        return [it.features for it in items]

    protocol = replace(PAPER_PROTOCOL, batch_size=4)
    res = evaluate_generation(ev, rec, oracle, protocol=protocol, repeats=3, seed=5)
    assert res.samples == 8 and res.repeats == 3 and len(res.per_repeat) == 3
    assert res.generated["fid"].mean == pytest.approx(0.0, abs=1e-6)
    for k in ("top1", "top2", "top3", "mm_dist"):
        assert res.generated[k].mean == pytest.approx(res.real[k].mean, abs=1e-9)
    # seeds follow the documented formula: seed + r·1000003 + position
    assert calls[0] == [5, 6, 7, 8] and calls[1] == [9, 10, 11, 12] and calls[2][0] == 5 + 1_000_003
    assert "multimodality" not in res.generated


def test_noise_generator_is_far_and_results_are_deterministic(tiny_eval):
    from dataclasses import replace

    from pgr2m.evaluation.protocol import PAPER_PROTOCOL, evaluate_generation, format_table

    ev, samples, _ = tiny_eval

    def noise(texts, seeds):
        return [np.random.default_rng(s).normal(size=(48, 263)).astype(np.float32) * 3 for s in seeds]

    protocol = replace(PAPER_PROTOCOL, batch_size=4, mm_generations=6, mm_times=5)
    a = evaluate_generation(ev, samples, noise, protocol=protocol, repeats=2, mm=True, seed=1)
    b = evaluate_generation(ev, samples, noise, protocol=protocol, repeats=2, mm=True, seed=1)
    assert a.as_dict() == b.as_dict()
    assert a.generated["fid"].mean > 0 and a.generated["multimodality"].mean > 0
    # a generator that ignores the seed makes the same motion for every generation of a text: MModality is
    # exactly 0 (the pairs are drawn within a text), while its diversity across texts stays that of noise
    def per_text(texts, seeds):
        return [np.random.default_rng(zlib.crc32(t.encode())).normal(size=(48, 263)).astype(np.float32) * 3
                for t in texts]

    c = evaluate_generation(ev, samples, per_text, protocol=protocol, repeats=1, mm=True, seed=1)
    assert c.generated["multimodality"].mean == 0.0 and c.generated["diversity"].mean > 0
    table = format_table([("noise", a)])
    assert table.splitlines()[2].startswith("| Real motion |") and "MModality" in table
    assert "±" in table


def test_reconstructor_returns_one_motion_per_crop(tiny_eval):
    import torch

    from pgr2m.evaluation.protocol import Reconstructor
    from pgr2m.model.tokenizer import Tokenizer, tokenizer_config

    ev, samples, _ = tiny_eval
    torch.manual_seed(0)
    tok = Tokenizer(tokenizer_config("tiny"))
    rec = Reconstructor(tok, np.zeros(263), np.ones(263))
    samples.reseed(0)
    items = [samples[i] for i in range(3)]
    out = rec(items)
    assert [o.shape for o in out] == [(it.length, 263) for it in items]
    assert all(np.array_equal(a, b) for a, b in zip(out, rec(items), strict=True))  # deterministic
    pose_only = Reconstructor(tok, np.zeros(263), np.ones(263), stages=0)(items)
    assert not np.allclose(pose_only[0], out[0])  # residual stages change the decoding


def test_driver_refuses_too_small_splits(tiny_eval):
    from pgr2m.evaluation.protocol import evaluate_generation

    ev, samples, _ = tiny_eval
    with pytest.raises(InputError, match="fewer than one batch"):
        evaluate_generation(ev, samples, lambda t, s: [], repeats=1)


# --------------------------------------------------------------------------------------------------- CLIs

def test_cli_train_evaluator_and_eval_generation(tiny_eval, tmp_path, capsys):
    import json

    import torch

    from pgr2m.cli import main
    from pgr2m.model.checkpoint import save_checkpoint
    from pgr2m.model.tokenizer import Tokenizer, tokenizer_config

    _, _, data = tiny_eval
    torch.manual_seed(0)
    cfg = tokenizer_config("tiny")
    tok = save_checkpoint(tmp_path / "tok" / "best", Tokenizer(cfg), cfg, kind="tokenizer")
    base, refine, evr = tmp_path / "base", tmp_path / "refine", tmp_path / "ev"
    assert main(["train", "evaluator", "--data", str(data), "--config", "tiny", "--steps", "10",
                 "--out", str(evr), "--quiet"]) == 0
    assert "trained the evaluator (tiny) to step 10" in capsys.readouterr().out
    assert main(["train", "base", "--data", str(data), "--tokenizer", str(tok.parent), "--config", "tiny",
                 "--steps", "4", "--out", str(base), "--quiet"]) == 0
    assert main(["train", "refine", "--data", str(data), "--tokenizer", str(tok.parent), "--base", str(base),
                 "--config", "tiny", "--steps", "4", "--out", str(refine), "--quiet"]) == 0
    capsys.readouterr()
    out = tmp_path / "eval.json"
    args = ["eval", "generation", "--model", str(refine), "--evaluator", str(evr), "--data", str(data),
            "--backend", "pgr2m", "como", "--repeats", "2", "--batch-size", "4", "--out", str(out), "--quiet",
            "--tokenizer", str(tok.parent)]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "| Real motion |" in printed and "| PGR²M |" in printed and "| CoMo |" in printed
    assert "| PGR²M reconstruction |" in printed
    doc = json.loads(out.read_text())
    assert set(doc["results"]) == {"pgr2m", "como", f"reconstruction:{tok.parent}"}
    assert doc["results"]["pgr2m"]["repeats"] == 2
    assert doc["results"]["pgr2m"]["samples_per_repeat"] == 8
    feet = doc["feet"]                                   # foot / floor measures before and after clean-up
    assert set(feet) >= {"real", "pgr2m", "como"} and not feet["matching_metrics_after_cleanup"]
    for key in ("real", "pgr2m", "como"):
        assert feet[key]["after"]["deep_penetration_frames"] == 0.0
        assert feet[key]["before"]["clips"] == feet[key]["after"]["clips"] > 0
    assert "feet, pgr2m: skating in place" in printed
    first = out.read_text()
    assert main(args) == 0 and out.read_text() == first  # same seed → same bytes
    assert main(["eval", "generation", "--model", str(refine), "--evaluator", str(tmp_path / "nope"),
                 "--data", str(data), "--out", str(out)]) == 2
    assert "not an evaluator run" in capsys.readouterr().err
    assert main(["eval", "generation", "--evaluator", str(evr), "--data", str(data), "--out", str(out)]) == 2
    assert "nothing to evaluate" in capsys.readouterr().err


def test_a_take_whose_root_stays_put_is_locomotion_by_its_pelvis():
    # a Bandai Namco walk's joint_Root stays at the origin while its Hips travel: it was filed as in place
    import numpy as np

    from pgr2m.data.procedural import walk
    from pgr2m.evaluation.foot_metrics import measure_feet

    p = walk(seconds=2.0).positions.astype(np.float64)
    fixed = np.concatenate([np.zeros((len(p), 1, 3)), p], axis=1)     # a static root joint above the pelvis
    feet = [8, 9, 11, 12]                                             # T2M's ankles and toes, one joint on
    assert measure_feet(p, 20.0).locomotion
    assert not measure_feet(fixed, 20.0, feet).locomotion
    assert measure_feet(fixed, 20.0, feet, root=1).locomotion
