"""The model's vocabulary: distinct training captions, labels, nearest captions, the calibrated threshold."""

from __future__ import annotations

import numpy as np
import pytest

from pgr2m.data.captions import bandai_namco_captions, format_text_line, mirror_caption
from pgr2m.errors import InputError
from pgr2m.model.text_encoder import HashedBagOfWords
from pgr2m.pipeline.vocabulary import Vocabulary, build_vocabulary, calibrate, caption_label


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
