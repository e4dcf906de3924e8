"""What ``eval generation --cleanup`` scores: the model's features moved by what the clean-up changed."""

from __future__ import annotations

import numpy as np

from pgr2m.data.features import features_to_joints, joints_to_features
from pgr2m.data.procedural import walk
from pgr2m.evaluation.foot_eval import FootTally, changed_features


def _model_features():
    """Features as a model would make them: a walk's, with rotation channels that are not its positions'."""
    f = joints_to_features(walk(seconds=3.0).positions).astype(np.float32)
    f = np.concatenate([f, f[-1:]])
    rng = np.random.default_rng(0)
    f[:, 67:193] += rng.normal(0, 0.05, f[:, 67:193].shape).astype(np.float32)   # 6D rotations: the model's own
    return f


def test_unchanged_joints_give_the_model_features_bit_for_bit():
    f = _model_features()
    joints = features_to_joints(f)
    assert changed_features(f, joints, joints.copy()) is f


def test_a_moved_joint_moves_the_features_by_its_change():
    f = _model_features()
    before = features_to_joints(f)
    after = before.copy()
    after[20:30, 10, 1] += 0.05             # a foot 5 cm higher in frames 20–29
    out = changed_features(f, before, after)
    delta = joints_to_features(after) - joints_to_features(before)
    np.testing.assert_allclose(out[:-1, :-4], f[:-1, :-4] + delta[:, :-4], atol=1e-6)
    np.testing.assert_array_equal(out[:15], f[:15])        # frames the change does not reach: the model's own
    np.testing.assert_array_equal(out[:, 67:193][:15], f[:, 67:193][:15])
    assert out[:, -4:].min() >= 0 and out[:, -4:].max() <= 1
    assert out.dtype == f.dtype and out.shape == f.shape


def test_cleanup_scoring_keeps_the_model_channels_the_cleanup_did_not_touch():
    """The tally scores the model features moved by the clean-up; --rederive (the control) re-derives all."""
    f = _model_features()
    tally = FootTally(lambda texts, seeds: [f], limit=1, apply=True)
    (scored,) = tally(["a person walks"], [0])
    control = FootTally(lambda texts, seeds: [f], limit=1, rederive=True)
    (rederived,) = control(["a person walks"], [0])
    assert scored.shape == f.shape == rederived.shape
    # the 6D rotations stay (near) the model's: rigid bones, realising and the clean-up move the joints by
    # millimetres, while re-deriving them replaces the model's rotations with the positions' own
    err_scored = np.abs(scored[:, 67:193] - f[:, 67:193]).mean()
    err_rederived = np.abs(rederived[:, 67:193] - f[:, 67:193]).mean()
    assert err_scored < 0.2 * err_rederived, (err_scored, err_rederived)
    assert tally.summary()["before"] and tally.summary()["after"]
