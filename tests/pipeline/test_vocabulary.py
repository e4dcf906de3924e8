"""The model's vocabulary: distinct training captions, labels, nearest captions, the calibrated threshold."""

from __future__ import annotations

import numpy as np
import pytest

from pgr2m.data.captions import bandai_namco_captions, format_text_line, mirror_caption
from pgr2m.errors import InputError
from pgr2m.model.text_encoder import HashedBagOfWords
from pgr2m.pipeline.vocab_build import build_vocabulary, calibrate
from pgr2m.pipeline.vocabulary import Vocabulary, caption_label


def _data(root, clips):
    (root / "texts").mkdir(parents=True)
    for split, names in clips.items():
        (root / f"{split}.txt").write_text("".join(f"{n}\n" for n, _ in names))
        for name, (action, style) in names:
            caps = bandai_namco_captions(action, style)
            if name.startswith("M"):
                caps = [mirror_caption(c) for c in caps]
            (root / "texts" / f"{name}.txt").write_text("".join(format_text_line(c) + "\n" for c in caps))
    return root


def test_labels_invert_the_caption_tables_and_their_mirrors():
    assert caption_label("a person waves the right hand") == ("wave-right-hand", "normal")
    mirrored = mirror_caption(bandai_namco_captions("walk-turn-left", "tired")[0]).text
    assert caption_label(mirrored) == ("walk-turn-right", "tired")
    assert caption_label("a person does a cartwheel") is None


def test_build_match_calibrate_save_load(tmp_path):
    root = _data(tmp_path / "d", {
        "train": [("walk_a", ("walk", "normal")), ("walk_b", ("walk", "tired")), ("Mwalk_b", ("walk", "tired")),
                  ("wave_a", ("wave-right-hand", "happy")), ("Mwave_a", ("wave-right-hand", "happy"))],
        "val": [("bow_a", ("bow", "normal"))]})
    enc = HashedBagOfWords(dim=64)
    vocab = build_vocabulary(root, enc)
    assert vocab.source["clips"] == 5 and vocab.embeddings.dtype == np.float16
    assert len(vocab.captions) == len({c.lower() for c in vocab.captions})          # distinct
    assert vocab.action_clips == {"walk": 3, "wave-right-hand": 1, "wave-left-hand": 1}
    assert vocab.actions()["walk"] == ["normal", "tired"]
    calibrate(vocab, enc, {"in": ["a person walks forward wearily", "a person waves the left hand"]},
              {"out": ["a zombie eats brains", "cartwheel on grass"]})
    rows = {r.group: r for r in vocab.calibration}
    assert rows["in"].known == 2 and rows["out"].known == 0                       # separable: halfway across
    assert rows["out"].maximum < vocab.threshold <= rows["in"].minimum
    m = vocab.match(["a person walks forward", "cartwheel on grass"], enc, k=2)
    assert m[0].known and m[0].nearest[0][1] == pytest.approx(1.0, abs=1e-3) and m[0].action == "walk"
    assert not m[1].known and "outside what the model was trained on" in m[1].warning()
    again = Vocabulary.load(vocab.save(tmp_path / "v"))
    assert again.captions == vocab.captions and again.threshold == vocab.threshold
    assert np.array_equal(again.embeddings, vocab.embeddings) and again.calibration == vocab.calibration
    with pytest.raises(InputError, match="rebuild it"):
        again.match(["x"], HashedBagOfWords(dim=32))
    with pytest.raises(InputError, match="split file not found"):
        build_vocabulary(tmp_path / "nowhere", enc)


def test_long_clips_count_when_the_transformers_trained_on_windows_of_them(tmp_path):
    """Clips of 200 frames or more are not in the vocabulary of Transformers trained on 40–199-frame clips, and
    are in that of Transformers trained on windows of them (``train base --long-clips window``)."""
    root = _data(tmp_path / "d", {"train": [("walk_a", ("walk", "normal")), ("walk_long", ("walk", "tired")),
                                            ("bow_a", ("bow", "normal"))]})
    (root / "new_joint_vecs").mkdir()
    for name, frames in (("walk_a", 120), ("walk_long", 290), ("bow_a", 30)):
        np.save(root / "new_joint_vecs" / f"{name}.npy", np.zeros((frames, 263), np.float32))
    enc = HashedBagOfWords(dim=64)
    short = build_vocabulary(root, enc)
    assert short.source["clips"] == 1 and short.source["clips_too_long_or_short"] == 2
    assert short.pair_clips == {"walk|normal": 1} and short.source["frames"] == [40, 199]
    windows = build_vocabulary(root, enc, max_frames=None)
    assert windows.source["clips"] == 2 and windows.source["frames"] == [40, None]
    assert windows.pair_clips == {"walk|normal": 1, "walk|tired": 1} and windows.action_clips == {"walk": 2}
    assert any("tired" in c for c in windows.captions) and not any("tired" in c for c in short.captions)


def _small_vocab(tmp_path):
    root = _data(tmp_path / "d", {"train": [("walk_a", ("walk", "normal")), ("walk_b", ("walk", "tired")),
                                            ("bow_a", ("bow", "normal"))]})
    enc = HashedBagOfWords(dim=64)
    vocab = build_vocabulary(root, enc)
    vocab.threshold = 0.5
    return vocab, enc


def test_measured_checks_decide_what_is_rare_for_the_model_measured(tmp_path):
    """A prompt whose (action, style) was measured is rare when fewer than 80 % of its seeds passed, whatever the
    clip counts say; for another model, another backend or an unmeasured (action, style) the counts decide."""
    from pgr2m.pipeline.vocabulary import MeasuredCheck

    vocab, enc = _small_vocab(tmp_path)
    prompts = ["a person walks forward", "a person bows"]
    before = vocab.match(prompts, enc, backend="pgr2m", model_hash="abc")
    assert all(m.rare and m.measured is None for m in before)                     # 2 and 1 clips: counts say rare
    vocab.record_checks("abc", "pgr2m", {("walk", "normal"): MeasuredCheck("a person walks forward",
                                                                           "forward > 0.4 m/s", 19, 20),
                                         ("bow", "normal"): MeasuredCheck("a person bows", "lean > 20 deg", 3, 5)},
                        {"command": "test"})
    walk, bow = vocab.match(prompts, enc, backend="pgr2m", model_hash="abc")
    assert not walk.rare and walk.warning() is None and walk.measured.passed == 19
    assert walk.to_dict()["measured"] == {"prompt": "a person walks forward", "check": "forward > 0.4 m/s",
                                          "passed": 19, "seeds": 20}
    assert bow.rare and "passed the check 'lean > 20 deg' in only 3 of 5 seeds" in bow.warning()
    for other in (dict(backend="como", model_hash="abc"), dict(backend="pgr2m", model_hash="xyz"), {}):
        assert all(m.measured is None and m.rare for m in vocab.match(prompts, enc, **other)), other
    tired = vocab.match(["a person walks forward looking tired"], enc, backend="pgr2m", model_hash="abc")[0]
    assert tired.style == "tired" and tired.measured is None                      # measured per (action, style)
    again = Vocabulary.load(vocab.save(tmp_path / "v"))
    assert again.measured == vocab.measured
    assert [m.rare for m in again.match(prompts, enc, backend="pgr2m", model_hash="abc")] == [False, True]
    again.record_checks("abc", "pgr2m", {("bow", "normal"): MeasuredCheck("a person bows", "lean > 20 deg", 5, 5)},
                        {"command": "again"})                                    # one probe again: the rest stays
    assert [m.rare for m in again.match(prompts, enc, backend="pgr2m", model_hash="abc")] == [False, False]
    again.record_checks("new", "como", {}, {"command": "another model"})        # another model: earlier dropped
    assert again.measured["model_hash"] == "new" and again.measured["backends"] == {"como": {}}


def test_a_malformed_measured_block_is_named(tmp_path):
    import json

    vocab, _ = _small_vocab(tmp_path)
    folder = vocab.save(tmp_path / "v")
    meta = json.loads((folder / "vocab.json").read_text())
    meta["measured"] = {"model_hash": "abc", "backends": {"pgr2m": {"walk|normal": {"prompt": "p", "check": "c",
                                                                                       "passed": 7, "seeds": 5}}}}
    (folder / "vocab.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="malformed measured checks"):
        Vocabulary.load(folder)


def test_an_action_measured_well_in_one_style_is_not_rare_for_its_clip_count_in_another(tmp_path):
    from pgr2m.pipeline.vocabulary import MeasuredCheck

    vocab, enc = _small_vocab(tmp_path)
    tired = "a person walks forward looking tired"
    assert vocab.match([tired], enc, backend="pgr2m", model_hash="abc")[0].rare              # 2 walk clips
    vocab.record_checks("abc", "pgr2m", {("walk", "normal"): MeasuredCheck("p", "c", 5, 5)}, {})
    m = vocab.match([tired], enc, backend="pgr2m", model_hash="abc")[0]
    assert m.style == "tired" and m.measured is None and m.action_passed and not m.rare
    vocab.record_checks("abc", "pgr2m", {("walk", "happy"): MeasuredCheck("p", "c", 2, 5)}, {})
    assert vocab.match([tired], enc, backend="pgr2m", model_hash="abc")[0].rare               # one style poor


def test_a_style_measured_at_its_own_guidance_does_not_vouch_for_the_actions_other_styles(tmp_path):
    """Another style of the action samples at the default guidance, where the measured style was not checked:
    its clip count decides again (the built-in guide passed 20/20 at 4, a tired guide at 1.5 0 of 10)."""
    from pgr2m.pipeline.vocabulary import MeasuredCheck

    vocab, enc = _small_vocab(tmp_path)
    tired, normal = "a person walks forward looking tired", "a person walks forward"
    vocab.record_guidance("abc", {("walk", "normal"): 4.0})
    vocab.record_checks("abc", "pgr2m", {("walk", "normal"): MeasuredCheck("p", "c", 5, 5, guidance=4.0)}, {})
    t, n = vocab.match([tired, normal], enc, backend="pgr2m", model_hash="abc")
    assert n.guidance == 4.0 and not n.rare
    assert t.style == "tired" and t.guidance is None and not t.action_passed and t.rare        # 2 walk clips
    vocab.record_checks("abc", "pgr2m", {("walk", "happy"): MeasuredCheck("p", "c", 5, 5)}, {})   # at the default
    t = vocab.match([tired], enc, backend="pgr2m", model_hash="abc")[0]
    assert t.action_passed and not t.rare


def test_the_built_in_model_carries_its_own_measured_checks():
    """The built-in bundle's measured checks are of its own weights (a new model must be measured again:
    ``bench/bench_probes.py --seeds 20 --record``) and decide its warnings."""
    from pgr2m.pipeline.bundle import default_model_path
    from pgr2m.pipeline.generate import TextToMotionModel, vocabulary_matches

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    model = TextToMotionModel.load("default")
    vocab = model.vocabulary
    assert vocab.measured["model_hash"] == model.model_hash, "re-record the probes for this model"
    for backend in ("pgr2m", "como"):
        rows = vocab.measured["backends"][backend]
        prompts = [r["prompt"] for r in rows.values()]
        for m in vocabulary_matches(model, prompts, backend):
            assert m.measured is not None and m.rare == (m.measured.passed < 0.8 * m.measured.seeds), m.text
    left, right = vocabulary_matches(model, ["a person walks to the left", "a person walks to the right"])
    assert right.measured.seeds >= 20 and not right.rare and right.warning() is None
    assert left.rare == left.measured.poor and (not left.rare or "seeds" in left.warning())


def test_a_prompt_of_one_side_is_matched_to_that_side():
    """The sentence encoder hardly tells left from right: "a person greets with the right hand" was nearest a
    raise-up-left-hand caption and was reported as measured by the left wrist's check (an audit)."""
    from pgr2m.pipeline.bundle import default_model_path
    from pgr2m.pipeline.generate import TextToMotionModel, vocabulary_matches

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    model = TextToMotionModel.load("default")
    prompts = {"a person greets with the right hand": "raise-up-right-hand",
               "a person greets with the left hand": "raise-up-left-hand",
               "a person waves the right hand": "wave-right-hand", "a person walks to the left": "walk-left",
               "a person walks to the right": "walk-right", "a person walks forward": "walk"}
    got = vocabulary_matches(model, list(prompts))
    assert [m.action for m in got] == list(prompts.values())
    right = got[0]
    assert "right" in right.nearest[0][0] and abs(right.similarity - right.nearest[0][1]) < 1e-9
    assert right.measured is not None and right.measured.check.startswith("right wrist")


def test_a_measured_guidance_belongs_to_its_model_and_known_prompts(tmp_path):
    """``record_guidance`` keeps one base guidance per (action, style) for one model, for every backend; a known
    prompt nearest to that pair carries it, an outside prompt, another pair or another model's does not; it
    survives save → load, None drops it, a bad scale is refused, and the checks measured at it say so."""
    from pgr2m.pipeline.vocabulary import MeasuredCheck

    vocab, enc = _small_vocab(tmp_path)
    vocab.record_guidance("abc", {("bow", "normal"): 6.0})
    vocab.record_checks("abc", "pgr2m", {("bow", "normal"): MeasuredCheck("a person bows", "lean", 1, 5,
                                                                          guidance=6.0)}, {})
    bow, walk, far = vocab.match(["a person bows", "a person walks forward", "zzz qqq"], enc, model_hash="abc")
    assert bow.guidance == 6.0 and bow.to_dict()["guidance"] == 6.0
    assert walk.guidance is None and "guidance" not in walk.to_dict()
    assert not far.known and far.guidance is None
    assert vocab.match(["a person bows"], enc, model_hash="xyz")[0].guidance is None
    assert vocab.match(["a person bows"], enc, backend="como", model_hash="abc")[0].guidance == 6.0
    m = vocab.match(["a person bows"], enc, backend="pgr2m", model_hash="abc")[0]
    assert m.measured.guidance == 6.0 and "'a person bows' at guidance 6 passed" in m.warning()
    assert MeasuredCheck("p", "c", 1, 2).to_dict() == {"prompt": "p", "check": "c", "passed": 1, "seeds": 2}
    again = Vocabulary.load(vocab.save(tmp_path / "v"))
    assert again.guidance_table("abc") == {"bow|normal": 6.0} and again.guidance_table("xyz") == {}
    again.record_guidance("abc", {("bow", "normal"): None})
    assert again.guidance_table("abc") == {} and "guidance" not in again.measured
    with pytest.raises(InputError, match="positive"):
        again.record_guidance("abc", {("bow", "normal"): 0.0})
    again.record_guidance("new", {("walk", "normal"): 2.0})                     # another model: earlier dropped
    assert again.measured["backends"] == {} and again.guidance_table("new") == {"walk|normal": 2.0}


def test_a_malformed_measured_guidance_is_named(tmp_path):
    import json

    vocab, _ = _small_vocab(tmp_path)
    vocab.record_guidance("abc", {("bow", "normal"): 4.0})
    folder = vocab.save(tmp_path / "v")
    meta = json.loads((folder / "vocab.json").read_text())
    meta["measured"]["guidance"] = {"bow|normal": -1}
    (folder / "vocab.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="malformed measured checks"):
        Vocabulary.load(folder)


def test_the_built_in_model_samples_its_measured_actions_at_their_guidance():
    """Each guidance the built-in bundle measured has both backends' checks measured at it and passing (the
    reason it is kept); ``generate`` samples a prompt of such an action at it, records it and batches it apart
    (the same motion as made alone), and an explicit guidance still wins."""
    from pgr2m.pipeline.bundle import default_model_path
    from pgr2m.pipeline.generate import TextToMotionModel, generate

    if default_model_path() is None:
        pytest.skip("no built-in default model")
    model = TextToMotionModel.load("default")
    table = model.vocabulary.guidance_table(model.model_hash)
    assert table, "the built-in bundle records no measured guidance (bench/bench_probes.py --calibrate --record)"
    for key, g in table.items():
        row = model.vocabulary.measured["backends"]["pgr2m"][key]
        assert row["guidance"] == g and row["passed"] >= 0.8 * row["seeds"], key
        assert model.vocabulary.measured["backends"]["como"][key]["guidance"] == g
    key, g = sorted(table.items())[0]
    prompt = model.vocabulary.measured["backends"]["pgr2m"][key]["prompt"]
    both = generate([prompt, "a person walks forward"], model, seconds=2, cleanup=None)
    assert [m.metadata["guidance"] for m in both] == [g, model.guidance]
    assert both[0].metadata["vocabulary"]["guidance"] == g
    alone = generate(prompt, model, seconds=2, cleanup=None)[0]
    np.testing.assert_array_equal(both[0].positions, alone.positions)
    forced = generate(prompt, model, seconds=2, cleanup=None, guidance=model.guidance)[0]
    assert forced.metadata["guidance"] == model.guidance
    assert not np.array_equal(forced.positions, alone.positions)


def test_a_damaged_vocabulary_is_one_clear_error(tmp_path):
    """A truncated embeddings file raised safetensors' own error, a threshold "high" a ValueError, and a NaN
    threshold flagged every prompt (an audit): each is an InputError naming the folder."""
    import json
    import shutil
    from pathlib import Path

    import pytest

    from pgr2m.errors import InputError
    from pgr2m.pipeline.vocabulary import Vocabulary

    shipped = Path(__file__).resolve().parents[2] / "pgr2m" / "weights" / "default" / "vocab"
    if not (shipped / "vocab.json").is_file():
        pytest.skip("no built-in vocabulary")
    for name, damage in (("trunc", "trunc"), ("high", "high"), ("nan", float("nan"))):
        folder = tmp_path / name
        shutil.copytree(shipped, folder)
        if damage == "trunc":
            data = (folder / "vocab.safetensors").read_bytes()
            (folder / "vocab.safetensors").write_bytes(data[: len(data) // 3])
        else:
            meta = json.loads((folder / "vocab.json").read_text())
            meta["threshold"] = damage
            (folder / "vocab.json").write_text(json.dumps(meta))
        with pytest.raises(InputError, match="malformed vocabulary"):
            Vocabulary.load(folder)
    assert Vocabulary.load(shipped).threshold > 0
