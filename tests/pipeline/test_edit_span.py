"""The edited span laid into the source: the bone-by-bone blend and the seams it makes."""

from __future__ import annotations

import numpy as np

from pgr2m.pipeline.edit_seams import joint_speeds, seam_speeds
from pgr2m.pipeline.edit_span import blend_span, choose_blend, span_weights

FPS = 20.0
PARENTS = [-1, 0, 1, 2]          # a chain: root, shoulder, elbow, wrist


def _swinging_arm(frames: int = 40, swing_deg: float = 35.0, hz: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """An arm (0.3 m + 0.25 m) hanging down and swinging fore and aft, and a target that holds it up, tilted 10°
    to the side: twice a swing the source passes 2° from the target's antipode (where the plane of the shortest
    turn between the two swings round quickly)."""
    t = np.arange(frames) / FPS
    phase = np.radians(swing_deg) * np.sin(2 * np.pi * hz * t)
    side = np.radians(8.0)
    down = np.stack([np.full_like(t, -np.sin(side)), -np.cos(phase), np.sin(phase)], -1)
    down /= np.linalg.norm(down, axis=-1, keepdims=True)                     # (T, 3)
    up = np.array([np.sin(np.radians(10.0)), np.cos(np.radians(10.0)), 0.0])
    source = np.zeros((frames, 4, 3))
    source[:, 1] = [0.0, 1.4, 0.0]
    source[:, 2] = source[:, 1] + 0.3 * down
    source[:, 3] = source[:, 2] + 0.25 * down
    target = source.copy()
    target[:, 2] = target[:, 1] + 0.3 * up
    target[:, 3] = target[:, 2] + 0.25 * up
    return source, target


def test_a_part_way_blend_moves_no_faster_than_its_ends_when_the_source_swings_past_the_antipode():
    source, target = _swinging_arm()
    src_peak = joint_speeds(source, FPS).max()
    for w in (0.25, 0.5, 0.75):
        out = blend_span(source, target, 0, np.full(len(source), w), PARENTS)
        # the part-way arm swings with the source, never much faster (the target is still); turned along each
        # frame's own shortest way it was 4.7–6.9 times the source's peak here
        assert joint_speeds(out, FPS).max() <= 1.25 * src_peak, w


def test_blend_ends_are_the_source_and_the_target_with_the_source_bone_lengths_kept_between():
    source, target = _swinging_arm()
    np.testing.assert_allclose(blend_span(source, target, 0, np.zeros(len(source)), PARENTS), source, atol=1e-12)
    np.testing.assert_allclose(blend_span(source, target, 0, np.ones(len(source)), PARENTS), target, atol=1e-12)
    half = blend_span(source, target, 0, np.full(len(source), 0.5), PARENTS)
    for j in (2, 3):
        np.testing.assert_allclose(np.linalg.norm(half[:, j] - half[:, j - 1], axis=-1),
                                   np.linalg.norm(source[:, j] - source[:, j - 1], axis=-1), atol=1e-9)


def test_a_weight_just_under_one_is_next_to_the_target():
    source, target = _swinging_arm()
    near = blend_span(source, target, 0, np.full(len(source), 1 - 1e-6), PARENTS)
    assert np.abs(near - target).max() < 1e-5


def test_choose_blend_returns_the_weights_its_output_was_made_with():
    source, target = _swinging_arm(frames=80, hz=1.5)
    a, b = 20, 60
    for blend in (None, 2, 6):
        k, w, out, speeds, _ = choose_blend(source, target[a:b], a, b, FPS, PARENTS, blend)
        np.testing.assert_array_equal(out, blend_span(source, target[a:b], a, w, PARENTS))
        assert np.array_equal(out[:a], source[:a]) and np.array_equal(out[b:], source[b:])
        assert speeds == seam_speeds(out, source, w, a, b, FPS)
        np.testing.assert_allclose(out[w >= 1], target[w >= 1], atol=1e-6)


def test_the_chosen_transition_is_no_faster_than_any_eased_one():
    source, target = _swinging_arm(frames=80, hz=1.5)
    a, b = 20, 60
    k, w, out, speeds, _ = choose_blend(source, target[a:b], a, b, FPS, PARENTS, None)
    eased = [seam_speeds(blend_span(source, target[a:b], a, span_weights(80, a, b, n), PARENTS), source,
                         span_weights(80, a, b, n), a, b, FPS).worst for n in range(6, 21)]
    assert speeds.worst <= min(eased) + 1e-9
    assert speeds.worst < 1.2 * speeds.limit          # an arm raised 170° in a second, against a 3 m/s swing


def test_what_the_spans_clean_up_let_go_is_said():
    # the edit's clean-up dropped its report: a foot it let go (a hold that would have crouched the body) went
    # unsaid; the edit's notes now carry it
    from pgr2m.data.procedural import wave
    from pgr2m.motion import Motion
    from pgr2m.pipeline.edit_seams import clean_span

    m = wave(seconds=3.0)
    p = m.positions.astype(np.float64).copy()
    p[..., 2] += (0.3 * np.arange(len(p)) / m.fps)[:, None]          # the whole body skates 0.9 m, feet too
    src = Motion.from_joints(p.astype(np.float32), fps=m.fps)
    a, b = 10, 50
    w = np.zeros(src.num_frames)
    w[a:b] = 1.0
    keep = np.ones(src.num_frames, bool)
    keep[a:b] = False
    edited = src.positions.astype(np.float64)
    speeds = seam_speeds(edited, src.positions, w, a, b, src.fps)
    out, _, said = clean_span(src, edited, keep, w, a, b, 1.0, speeds, generated=True)
    assert any("clean-up: a foot let go over" in s for s in said), said
    assert (out[keep] == src.positions[keep]).all()
