"""Motion clean-up (issue 15): planted feet, a floor, no jitter, rigid bones; and its measures and CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pgr2m.cleanup import CleanupConfig, cleanup_motion
from pgr2m.cleanup.contacts import ContactConfig, detect_contacts
from pgr2m.cleanup.legs import find_legs
from pgr2m.cleanup.smoothing import bone_lengths, low_pass, remove_jitter
from pgr2m.data.procedural import walk, wave
from pgr2m.errors import InputError
from pgr2m.evaluation.foot_metrics import measure_feet, summarise_feet
from pgr2m.geometry.limb_ik import two_bone_ik
from pgr2m.motion import Motion

FEET = [7, 10, 8, 11]


def _speeds(pos: np.ndarray, fps: float = 20.0) -> np.ndarray:
    f = pos[:, FEET].astype(np.float64)
    return np.linalg.norm(np.gradient(f[..., [0, 2]], axis=0), axis=-1) * fps       # (T, 4) horizontal


def _sliding(seconds: float = 3.0, speed: float = 0.15) -> Motion:
    """A standing wave whose whole body (feet too) glides forward at ``speed``: every foot skates."""
    m = wave(seconds=seconds)
    p = m.positions.copy()
    p[..., 2] += (speed * np.arange(len(p)) / m.fps)[:, None]
    return Motion.from_joints(p, fps=m.fps)


def _flight() -> Motion:
    """A second of a jump's flight: the body flies forward at 2 m/s on a ballistic arc, no foot ever still."""
    m = wave(seconds=1.0)
    p = m.positions.copy()
    t = np.arange(len(p)) / m.fps
    p[..., 2] += (2.0 * t)[:, None]
    p[..., 1] += (0.3 + 2.0 * t - 4.9 * t * t)[:, None]
    return Motion.from_joints(p, fps=m.fps)


def test_sliding_feet_get_planted():
    m = _sliding()
    assert _speeds(m.positions).max() == pytest.approx(0.15, abs=1e-3)
    res = cleanup_motion(m)
    assert res.report.found_contact
    near = res.motion.positions[:, FEET, 1] < 0.05                      # in contact by the measure's rule
    assert near.mean() > 0.9
    assert _speeds(res.motion.positions)[near].max() < 0.01              # planted (was 0.15 m/s everywhere)
    assert res.report.after.skating_mean_mps < 0.01 < res.report.before.skating_mean_mps


def test_bone_lengths_are_unchanged():
    for m in (_sliding(), walk(seconds=3.0)):
        out = cleanup_motion(m).motion
        before = bone_lengths(m.positions.astype(np.float64), m.parents)
        after = bone_lengths(out.positions.astype(np.float64), m.parents)
        assert np.abs(after - before).max() < 1e-5


def test_a_clean_standing_clip_barely_changes():
    m = wave(seconds=3.0)                        # feet exactly still on the floor
    res = cleanup_motion(m)
    d = np.linalg.norm(res.motion.positions - m.positions, axis=-1)
    assert d.mean() < 1e-3
    assert np.percentile(d, 99) < 5e-3
    assert np.abs(d[:, FEET]).max() < 2e-3       # the planted feet stay where they are


def test_a_real_mocap_clip_changes_by_a_few_mm(tmp_path):
    # two Bandai Namco walks on the T2M joints at 20 fps, as `data import-bvh` makes them (it read a developer's
    # own import folder, and skipped everywhere else)
    import tarfile
    from pathlib import Path

    from conftest import shared_path

    from pgr2m.data.motion_io import load_motion

    archive = shared_path("data", "bandai-namco", "bandai-namco-2.tar.xz")
    names = ("dataset-2_walk_normal_001.bvh", "dataset-2_walk_normal_002.bvh")
    files = []
    with tarfile.open(archive) as tar:
        for x in tar:
            if x.name.endswith(names):
                files.append(tmp_path / Path(x.name).name)
                files[-1].write_bytes(tar.extractfile(x).read())
                if len(files) == len(names):
                    break
    assert len(files) == 2
    for f in files:
        m = load_motion(f, t2m=True).resampled(20.0)
        res = cleanup_motion(m)
        shift = res.motion.metadata["cleanup"]["floor_shift_m"]
        d = np.linalg.norm(res.motion.positions + np.array([0, shift, 0], np.float32) - m.positions, axis=-1)
        assert d.mean() < 5e-3, f.name


def test_cleanup_is_idempotent():
    # a second pass finds the same contacts and floor: the feet and the body stay; only a nearly straight knee
    # (whose bend plane is ill-defined) may swing by up to ~1 cm
    for m, feet_tol in ((_sliding(), 2e-3), (wave(seconds=3.0), 2e-3), (walk(seconds=3.0), 1.5e-2)):
        once = cleanup_motion(m).motion
        twice = cleanup_motion(once).motion
        d = np.linalg.norm(twice.positions - once.positions, axis=-1)
        assert d.mean() < 1e-3
        assert d[:, [0, 3, 6, 9, 12, 15]].max() < 2e-3                  # root, spine, head
        # hands: the low-pass again, and the procedural wave's raise stops dead at 0.6 s (a corner in the hand's
        # path, which no real take has): the fast motion there is at a real foot's fast floor (fast_floor_m), so
        # each pass gives back part of what the last one kept — 6.6 mm at that frame; on 26 Bandai Namco takes
        # a second pass moves joints 5.5 mm at the 99th percentile (median over takes; 6.5 with the low-pass alone)
        assert d[:, [20, 21]].max() < 7e-3
        assert d[:, FEET].max() < feet_tol


def test_kept_frames_are_bit_identical_and_the_blend_is_rigid():
    m = _sliding(speed=0.05)
    keep = np.zeros(m.num_frames, dtype=bool)
    keep[:20] = True
    keep[50:] = True
    res = cleanup_motion(m, keep=keep)
    assert np.array_equal(res.motion.positions[keep], m.positions[keep])
    assert not np.allclose(res.motion.positions[30], m.positions[30], atol=1e-3)    # the rest is cleaned
    step = np.diff(res.motion.positions.astype(np.float64), axis=0) - np.diff(m.positions, axis=0)
    assert np.abs(step).max() < 0.02                                                   # blended, no pop at 20 / 50
    lengths = bone_lengths(res.motion.positions.astype(np.float64), m.parents)
    assert np.abs(lengths - bone_lengths(m.positions.astype(np.float64), m.parents)).max() < 1e-5


def test_a_motion_without_contact_is_left_alone():
    m = _flight()
    res = cleanup_motion(m, contacts=np.zeros((m.num_frames, 4)))
    assert not res.report.found_contact
    assert res.motion is m
    assert "no foot contact" in res.report.summary()


def test_floor_under_the_lowest_planted_foot_and_no_foot_below_it():
    m = wave(seconds=3.0)
    p = m.positions.copy()
    p[..., 1] -= 0.04                                                    # sunk 4 cm into the floor
    p[30:, 7:12:3, 1] -= 0.0                                             # (the left foot stays level)
    res = cleanup_motion(Motion.from_joints(p, fps=m.fps))
    assert res.report.floor_m == pytest.approx(-0.04, abs=2e-3)
    assert res.motion.positions[:, FEET, 1].min() > -1e-3              # soles on y = 0, none below
    assert res.report.after.deep_penetration_frames == 0.0


def test_model_contact_channels_decide_with_hysteresis():
    t = 40
    height = np.full((t, 4), 0.03)
    speed = np.full((t, 4), 0.95)                                        # between the enter and exit speeds
    none = detect_contacts(height, speed)
    assert not none.any()                                                # geometry alone: not slow enough
    ch = np.zeros((t, 4))
    ch[5:30] = 1.0
    ch[12] = 0.0                                                         # one flicker
    got = detect_contacts(height, speed, ContactConfig(), channels=ch)
    assert got[5:30].all() and not got[30:].any() and not got[:5].any()


def test_jitter_is_removed_and_the_motion_kept():
    rng = np.random.default_rng(0)
    m = _sliding(speed=0.0)
    noisy = m.positions + rng.normal(0, 0.004, m.positions.shape).astype(np.float32)
    res = cleanup_motion(Motion.from_joints(noisy, fps=m.fps))
    clean = measure_feet(m.positions, m.fps).jitter_mps2
    assert measure_feet(noisy, m.fps).jitter_mps2 > 5 * clean
    assert res.report.after.jitter_mps2 < 0.5 * res.report.before.jitter_mps2
    # the waving hand still waves: its path keeps its amplitude
    amp = lambda p: np.ptp(p[:, 21], axis=0).max()  # noqa: E731
    assert amp(res.motion.positions) == pytest.approx(amp(m.positions), rel=0.1)


def test_token_rate_wobble_goes_and_a_fast_wave_stays():
    # a hand waving at 3 Hz (the band the wobble shares), every joint shaken by a ~1.7 mm step per 4-frame token (the
    # residual codes' kind of detail: its energy lies below the 5 Hz token rate, where a low-pass keeps it)
    clean = wave(seconds=6.0).positions[::2].astype(np.float64)          # 1.5 Hz at 20 fps → 3 Hz
    rng = np.random.default_rng(1)
    steps = np.repeat(rng.normal(0.0, 0.001, (len(clean) // 4 + 1, 22, 3)), 4, axis=0)[: len(clean)]
    wobbly = Motion.from_joints((clean + steps).astype(np.float32), fps=20.0)
    trunk = [0, 3, 6, 9, 12, 15]

    def jitter(p):
        return np.linalg.norm(np.diff(p[:, trunk].astype(np.float64), n=2, axis=0), axis=-1).mean() * 400.0

    out = cleanup_motion(wobbly).motion.positions
    plain = cleanup_motion(wobbly, CleanupConfig(jitter_floor_m=0.0, root_jitter_floor_m=0.0)).motion.positions
    assert jitter(out) < 0.4 * jitter(plain)                              # a 5 Hz low-pass alone keeps it
    amp = lambda p: np.ptp(p[20:, 21], axis=0).max()  # noqa: E731
    assert amp(out) == pytest.approx(amp(clean), rel=0.03)               # the wave keeps its swing


def test_the_ends_of_a_clip_keep_detail_like_its_middle():
    # a hand waving at 3 Hz, 1.5 cm: the floor's gain depends on the band's local size, not on its phase at the
    # first frame (the power's odd extension had left the first and last 0.75 s 81–89 % of it, the middle 96 %)
    t = np.arange(80) / 20.0
    for phase in (0.0, np.pi / 2):
        p = np.zeros((80, 2, 3))
        p[:, 1] = [0.5, 1.0, 0.0]
        p[:, 1, 0] += 0.015 * np.sin(2 * np.pi * 3.0 * t + phase)
        out = remove_jitter(p, 20.0, 5.0, 2.0, 0.006, 0.00125)
        slow = low_pass(p, 20.0, 2.0)[:, 1]
        had, kept = low_pass(p, 20.0, 5.0)[:, 1] - slow, out[:, 1] - slow            # the 2–5 Hz band (T, 3)
        first, middle, last = (np.sqrt((kept[a:b] ** 2).sum() / (had[a:b] ** 2).sum())
                               for a, b in ((0, 15), (15, 65), (65, 80)))
        assert middle > 0.9
        assert abs(first - middle) < 0.05 and abs(last - middle) < 0.05, (first, middle, last)


def test_a_held_leg_keeps_its_knee_side_when_the_input_foot_slid():
    # standing, the left foot sliding 3 cm sideways and back (the knee half as far), all frames in contact: the foot
    # is held and the knee keeps pointing where it pointed relative to the leg (taken from the world, the input
    # knee's slide had swung it 3 cm from side to side)
    m = wave(seconds=4.0)
    p = m.positions.astype(np.float64)
    slide = 0.03 * np.sin(2 * np.pi * 0.5 * np.arange(len(p)) / m.fps)
    p[:, 4, 0] += slide / 2
    p[:, [7, 10], 0] += slide[:, None]
    out = cleanup_motion(Motion.from_joints(p.astype(np.float32), fps=m.fps),
                         contacts=np.ones((len(p), 4), np.float32)).motion.positions
    assert np.ptp(out[:, 7, 0]) < 1e-3                                   # the ankle is held
    assert np.ptp(out[:, 4, 0]) < 2e-3, np.ptp(out[:, 4, 0])              # the knee does not swing (measured: 0)


def test_a_straight_knee_bends_the_way_its_neighbours_do():
    # a leg bent forwards, straight for 4 frames (a heel strike) with the knee 1.5 mm behind the line, then bent
    # again; the body comes down 4 mm with the foot held, so the straight frames must bend: they bent backwards
    # (the side of that 1.5 mm, -4 cm between frames at +4 cm), as on real walks; now forwards, as around them
    from pgr2m.cleanup.foot_lock import place_legs

    m = wave(seconds=1.0)
    p = m.positions.astype(np.float64).copy()
    hip, knee, ankle, toe = find_legs(m.joint_names, m.parents).left[:4]
    half = np.linalg.norm(p[0, knee] - p[0, hip])
    bent = np.r_[np.linspace(0.06, 0.0, 8), np.zeros(4), np.linspace(0.0, 0.06, 8)]     # the knee's forward offset
    reach = 2 * np.sqrt(half ** 2 - bent ** 2)                                         # hip → ankle
    p[:, knee] = p[:, hip] - np.array([0.0, 1.0, 0.0]) * (reach / 2)[:, None]
    p[:, knee, 2] += bent
    p[8:12, knee, 2] -= 0.0015
    p[:, ankle] = p[:, hip] - np.array([0.0, 1.0, 0.0]) * reach[:, None]
    p[:, toe] = p[:, ankle] + np.array([0.0, -0.05, 0.12])
    body = np.tile([0.0, -0.004, 0.0], (20, 1))
    legs = find_legs(m.joint_names, m.parents)
    out = place_legs(p, legs, np.zeros((20, 4, 3)), np.ones((20, 4)), body, -1.0, np.zeros(4), fps=20.0)
    ahead = out[:, knee, 2] - out[:, hip, 2]
    assert ahead.min() > 0.03, np.round(ahead, 3)
    assert np.abs(np.diff(ahead)).max() < 0.01
    assert np.allclose(out[:, ankle], p[:, ankle])                       # the foot held


def test_a_real_leg_is_not_stretched_straight_by_its_hold():
    # a real leg at 98.9 % of its length (a running foot landing) whose hold lies 2 cm further out: holding it
    # there locked the knee straight (166.9° → 179.8° on a Bandai Namco run, a pop); a real foot's leg now
    # stretches no further than the actor's, a model's foot is still held where asked
    from pgr2m.cleanup.foot_lock import place_legs

    m = wave(seconds=0.5)
    p = m.positions.astype(np.float64).copy()
    legs = find_legs(m.joint_names, m.parents)
    hip, knee, ankle, toe = legs.left[:4]
    half = np.linalg.norm(p[0, knee] - p[0, hip])
    reach = 2 * half * 0.989
    p[:, knee] = p[:, hip] + np.array([0.0, -reach / 2, np.sqrt(half ** 2 - (reach / 2) ** 2)])
    p[:, ankle] = p[:, hip] + np.array([0.0, -reach, 0.0])
    p[:, toe] = p[:, ankle] + np.array([0.0, -0.05, 0.12])
    offsets = np.zeros((len(p), 4, 3))
    offsets[:, 0] = offsets[:, 1] = [0.0, -0.015, 0.015]                 # held 2 cm lower and ahead
    w, body = np.ones((len(p), 4)), np.zeros((len(p), 3))

    def knee_deg(q):
        u, v = q[:, hip] - q[:, knee], q[:, ankle] - q[:, knee]
        return np.degrees(np.arccos((u * v).sum(-1) / np.linalg.norm(u, axis=-1) / np.linalg.norm(v, axis=-1)))

    real = place_legs(p, legs, offsets, w, body, -1.0, np.zeros(4), own_shape=True, fps=20.0)
    model = place_legs(p, legs, offsets, w, body, -1.0, np.zeros(4), own_shape=False, fps=20.0)
    assert knee_deg(model).min() > 179.0                                 # held exactly: straight
    assert knee_deg(real).max() < knee_deg(p).max() + 0.5                # as the actor held it (~163°)
    assert np.linalg.norm(real[:, ankle] - (p[:, ankle] + offsets[:, 0]), axis=-1).max() < 0.03


def test_a_models_held_leg_is_not_stretched_past_its_own_reach():
    # a model's leg at 95 % of its length whose hold lies 24 cm ahead of the ankle: holding it there needs the leg at
    # 99.5 % (a knee snapped straight); with soft_reach the body comes down until it is within 98 %
    from pgr2m.cleanup.foot_lock import root_offset

    m = wave(seconds=0.5)
    p = m.positions.astype(np.float64).copy()
    legs = find_legs(m.joint_names, m.parents)
    hip, knee, ankle = legs.left[:3]
    half = np.linalg.norm(p[0, knee] - p[0, hip])
    p[:, knee] = p[:, hip] + np.array([0.0, -0.95 * half, np.sqrt(half ** 2 - (0.95 * half) ** 2)])
    p[:, ankle] = p[:, hip] + np.array([0.0, -1.9 * half, 0.0])
    held = p[:, [legs.left.ankle, legs.right.ankle]].copy()
    held[:, 0, 2] += 0.59 * half                                           # ahead of the hip: 99.5 % of the leg
    w = np.zeros((len(p), 2))
    w[:, 0] = 1.0

    def reach(body):
        return np.linalg.norm(held[:, 0] - (p[:, hip] + body), axis=-1) / (2 * half)

    assert reach(np.zeros((len(p), 3))).min() > 0.99
    assert not root_offset(p, legs, held, w, 1.0, 4).any()                  # within the leg: not lowered before
    body = root_offset(p, legs, held, w, 1.0, 4, soft_reach=0.98)
    assert (body[:, 1] < 0).all() and np.abs(body[:, [0, 2]]).max() < 1e-12
    assert reach(body).max() < 0.981


def test_a_hold_that_would_crouch_the_body_is_let_go():
    # a model's foot its contact channels call planted for 2 s while the body skates 1.2 m: held at its mean place
    # the body came down 24 cm to reach it; now the hold is let go where it would need more than max_lower_m, and
    # the report says so
    m = wave(seconds=2.0)
    p = m.positions.astype(np.float64).copy()
    p[..., 2] += (0.6 * np.arange(len(p)) / m.fps)[:, None]
    skating = Motion.from_joints(p.astype(np.float32), fps=m.fps)
    channels = np.zeros((len(p), 4), np.float32)
    channels[:, :2] = 1.0                                                   # the left foot "planted" throughout
    before = cleanup_motion(skating, CleanupConfig(max_lower_m=np.inf), contacts=channels).report
    after = cleanup_motion(skating, contacts=channels).report
    assert before.body_lowered_max_m > 0.2 and "let go" not in before.note
    assert after.body_lowered_max_m < CleanupConfig().max_lower_m           # measured: 1.1 cm
    assert "a foot let go over" in after.note and after.contact_frames < before.contact_frames


def test_bad_inputs_say_what_was_expected():
    m = wave(seconds=1.0)
    with pytest.raises(InputError, match="contacts must have shape"):
        cleanup_motion(m, contacts=np.zeros((3, 4)))
    with pytest.raises(InputError, match="keep must have shape"):
        cleanup_motion(m, keep=np.zeros(3, dtype=bool))
    arms = Motion(("root", "a", "b"), (-1, 0, 1), np.zeros((5, 3, 3)), 20.0)
    with pytest.raises(InputError, match="two legs"):
        cleanup_motion(arms)


def test_legs_are_found_by_name_on_other_rigs():
    names = ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToe_End",
             "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "Spine")
    parents = (-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 0)
    legs = find_legs(names, parents)
    assert legs.left[:4] == (1, 2, 3, 4) and legs.left.below == (5,)
    assert legs.right[:4] == (6, 7, 8, 9)


def test_two_bone_ik_reaches_and_keeps_the_knee_side():
    root = np.array([[0.0, 1.0, 0.0]])
    knee = np.array([[0.0, 0.55, 0.1]])                                 # bent forwards (+Z)
    target = np.array([[0.05, 0.2, 0.05]])
    limb = two_bone_ik(root, target, np.array([0.45]), np.array([0.45]), [knee - root])
    assert np.allclose(limb.end, target, atol=1e-9)
    assert np.linalg.norm(limb.middle - root) == pytest.approx(0.45)
    assert np.linalg.norm(limb.end - limb.middle) == pytest.approx(0.45)
    assert limb.middle[0, 2] > target[0, 2]                              # the knee still points forwards


def test_foot_measures_on_a_known_slide():
    m = _sliding(speed=0.1)
    fm = measure_feet(m.positions, m.fps)
    assert fm.skating_mean_mps == pytest.approx(0.1, abs=1e-3)
    assert fm.penetration_frames == 0.0 and not fm.locomotion
    sunk = m.positions.copy()
    sunk[..., 1] -= 0.02
    fs = measure_feet(sunk, m.fps)
    assert fs.penetration_frames == 1.0 and fs.penetration_max_m == pytest.approx(0.02, abs=1e-4)
    s = summarise_feet([fm, fs])
    assert s["clips_in_place"] == 2 and s["skating_in_place_mean_mps"] == pytest.approx(0.1, abs=1e-3)


def test_cli_cleans_and_says_when_there_is_no_contact(tmp_path, capsys):
    from pgr2m.cli import main

    _sliding().save(tmp_path / "slide.npz")
    assert main(["cleanup", str(tmp_path / "slide.npz"), "--out", str(tmp_path / "out.npz")]) == 0
    out = Motion.load(tmp_path / "out.npz")
    assert _speeds(out.positions)[out.positions[:, FEET, 1] < 0.05].max() < 0.01
    assert (tmp_path / "out.cleanup.json").exists()
    _flight().save(tmp_path / "flight.npz")
    assert main(["cleanup", str(tmp_path / "flight.npz"), "--out", str(tmp_path / "f.npz")]) == 0
    assert "no foot contact found" in capsys.readouterr().out
    assert np.array_equal(Motion.load(tmp_path / "f.npz").positions, _flight().positions)


def test_cli_leaves_a_motion_pgr2m_has_cleaned_as_it_is(tmp_path, capsys):
    """A second clean-up is not a no-op on real motion (its soft filters take a little more each pass: 1.4–6.4
    mm on average on Bandai Namco takes, docs/cleanup.md). A motion whose provenance records a clean-up of every
    frame is written unchanged and the command says so; --again cleans it; an edit made --no-cleanup is not
    taken as cleaned."""
    from pgr2m.cli import main

    _sliding().save(tmp_path / "slide.npz")
    assert main(["cleanup", str(tmp_path / "slide.npz"), "--out", str(tmp_path / "once.npz")]) == 0
    once = Motion.load(tmp_path / "once.npz")
    capsys.readouterr()
    assert main(["cleanup", str(tmp_path / "once.npz"), "--out", str(tmp_path / "twice.npz")]) == 0
    assert "already cleaned up by pgr2m" in capsys.readouterr().out
    assert np.array_equal(Motion.load(tmp_path / "twice.npz").positions, once.positions)
    said = json.loads((tmp_path / "twice.cleanup.json").read_text())
    assert said["changed"] is False and said["already_cleaned"]["contact_runs"] >= 1
    generated = _sliding().with_metadata(cleanup=True)                 # what generate records
    generated.save(tmp_path / "gen.npz")
    assert main(["cleanup", str(tmp_path / "gen.npz"), "--out", str(tmp_path / "g.npz")]) == 0
    assert np.array_equal(Motion.load(tmp_path / "g.npz").positions, generated.positions)
    assert main(["cleanup", str(tmp_path / "gen.npz"), "--out", str(tmp_path / "g2.npz"), "--again"]) == 0
    assert not np.array_equal(Motion.load(tmp_path / "g2.npz").positions, generated.positions)
    _sliding().with_metadata(cleanup=True, edits=[{"cleanup": False}]).save(tmp_path / "ed.npz")
    capsys.readouterr()
    assert main(["cleanup", str(tmp_path / "ed.npz"), "--out", str(tmp_path / "e.npz")]) == 0
    assert "already cleaned" not in capsys.readouterr().out


def test_cli_knows_a_bvh_it_cleaned_by_the_report_beside_it(tmp_path, capsys):
    """A cleaned BVH carries no provenance: cleaning it again moved joints up to 1.2–3.8 cm, silently (an audit).
    The report beside it records the hash of the file it was written for: that file is written unchanged (its
    very bytes); one changed since is cleaned again."""
    from pgr2m.cli import main
    from pgr2m.exporters import export

    export(_sliding(), tmp_path / "take.bvh")
    assert main(["cleanup", str(tmp_path / "take.bvh"), "--out", str(tmp_path / "clean.bvh")]) == 0
    said = json.loads((tmp_path / "clean.cleanup.json").read_text())
    assert said["output"]["file"] == "clean.bvh" and len(said["output"]["sha256"]) == 64
    capsys.readouterr()
    assert main(["cleanup", str(tmp_path / "clean.bvh"), "--out", str(tmp_path / "again.bvh")]) == 0
    assert "already cleaned up by pgr2m" in capsys.readouterr().out
    assert (tmp_path / "again.bvh").read_bytes() == (tmp_path / "clean.bvh").read_bytes()
    text = (tmp_path / "clean.bvh").read_text()
    (tmp_path / "clean.bvh").write_text(text + "\n")                 # changed since it was written
    assert main(["cleanup", str(tmp_path / "clean.bvh"), "--out", str(tmp_path / "third.bvh")]) == 0
    assert "already cleaned" not in capsys.readouterr().out


def test_config_can_turn_smoothing_off():
    m = _sliding()
    a = cleanup_motion(m, CleanupConfig(cutoff_hz=0.0)).motion
    b = cleanup_motion(m).motion
    assert not np.array_equal(a.positions, b.positions)


def test_recipes_turn_cleanup_off_with_a_key(tmp_path):
    from pgr2m.pipeline.bundle import default_model_path
    from pgr2m.recipe import RecipeError, load_recipe

    if default_model_path() is None:
        pytest.skip("needs the built-in default model (pgr2m/weights/default)")
    (tmp_path / "r.toml").write_text('[recipe]\nname = "r"\n[defaults]\nmodel = "default"\n'
                                     '[[job]]\nname = "on"\nprompt = "a person waves"\n'
                                     '[[job]]\nname = "off"\nprompt = "a person waves"\ncleanup = false\n')
    recipe = load_recipe(tmp_path / "r.toml")
    on, off = recipe.jobs
    assert on.tracks[0].cleanup and not off.tracks[0].cleanup
    (tmp_path / "bad.toml").write_text('[recipe]\nname = "b"\n[[job]]\nname = "x"\nprocedural = "walk"\ncleanup = "no"\n')
    with pytest.raises(RecipeError, match="cleanup"):
        load_recipe(tmp_path / "bad.toml")


def test_eval_foot_tally_measures_and_can_score_cleaned_motions():
    from pgr2m.data.features import joints_to_features
    from pgr2m.evaluation.foot_eval import FootTally, feet_block

    sliding = _sliding(speed=0.1).positions.copy()
    sliding[..., 1] -= 0.03                                              # 3 cm into the floor
    feats = joints_to_features(sliding)                                  # (T − 1, 263), floor put back at 0

    def gen(texts, seeds):
        return [feats.copy() for _ in texts]

    tally = FootTally(gen, limit=3)
    out = tally(["a", "b"], [0, 1])
    assert all(np.array_equal(o, feats) for o in out)                   # measured only
    s = tally.summary()
    assert s["before"]["clips"] == 2 and s["before"]["skating_in_place_mean_mps"] > 0.05
    assert s["after"]["skating_in_place_mean_mps"] < 0.01
    applied = FootTally(gen, limit=0, apply=True)(["a"], [0])[0]
    assert applied.shape == feats.shape and not np.allclose(applied, feats)
    control = FootTally(gen, limit=0, rederive=True)(["a"], [0])[0]         # re-derived, not cleaned
    assert control.shape == feats.shape and not np.allclose(control, applied)
    assert np.abs(control[:-1, 4:67] - feats[:-1, 4:67]).max() < 1e-3      # the positions are the input's
    block = feet_block({}, {"pgr2m": s}, applied=False, limit=3)
    assert block["pgr2m"]["after"]["deep_penetration_frames"] == 0.0


def _rig_error_m(m: Motion) -> float:
    """How far the rig an exporter fits (rest offsets, rotations) lands from the motion's joints."""
    from pgr2m.geometry.ik import solve_ik
    from pgr2m.geometry.kinematics_np import forward_kinematics_np

    ik = solve_ik(m.positions, m.parents, m.joint_names, m.fps)
    fk, _ = forward_kinematics_np(ik.local_rotations, ik.translations, tuple(m.parents))
    return float(np.linalg.norm(fk - m.positions, axis=-1).max())


def _jittery_walk() -> Motion:
    """A walk whose every joint shakes by ~2 mm (a decoder's kind of noise), put on the rig exactly."""
    from pgr2m.geometry.realise import realise

    m = walk(seconds=3.0)
    rng = np.random.default_rng(3)
    p = m.positions + rng.normal(0.0, 0.002, m.positions.shape).astype(np.float32)
    return Motion.from_joints(realise(p, m.parents, m.joint_names, m.fps), fps=m.fps)


def test_the_cleaned_motion_is_the_rigs_so_exports_match_it():
    # the per-joint low-pass bends the joint groups of the rig (the hips and the spine leave the pelvis, the neck
    # and the collars the chest); without putting it back on the rig the fit was off by 0.8-6 mm and a strict export
    # refused it
    m = _jittery_walk()
    assert _rig_error_m(m) < 1e-5
    assert _rig_error_m(cleanup_motion(m, CleanupConfig(realise=False)).motion) > 2e-4
    assert _rig_error_m(cleanup_motion(m).motion) < 1e-5
    keep = np.zeros(m.num_frames, dtype=bool)
    keep[:15] = keep[45:] = True
    kept = cleanup_motion(m, keep=keep).motion
    assert np.array_equal(kept.positions[keep], m.positions[keep])
    assert _rig_error_m(kept) < 1e-5                                   # the span is on the kept frames' rig


def _on_a_ground_root(m: Motion, toe_height: float = 0.04) -> Motion:
    """``m`` under a BVH-style ground root: joint 0 stays on the floor (y = 0) and the pelvis travels under it;
    the toe joints sit ``toe_height`` above the floor when the foot is flat (the ball of the foot)."""
    p = m.positions.astype(np.float64).copy()
    p[..., 1] += toe_height - p[:, [10, 11], 1].min()
    pos = np.concatenate([np.zeros((len(p), 1, 3)), p], axis=1).astype(np.float32)
    parents = (-1, *(0 if q < 0 else q + 1 for q in m.parents))
    return Motion(joint_names=("joint_Root", *m.joint_names), parents=parents, positions=pos, fps=m.fps)


def test_a_ground_root_stays_on_the_floor_and_its_body_is_no_bone():
    # before: the root → pelvis distance was held at its median like a bone (the body moved up to 22 cm on a real
    # kick), the floor was put under the toe joints (4 cm into a character's soles) and the root was lowered
    src = _on_a_ground_root(_sliding())
    res = cleanup_motion(src)
    out = res.motion.positions
    assert np.array_equal(out[:, 0], src.positions[:, 0])             # the ground root does not move
    assert res.report.floor_m == 0.0 and res.motion.metadata["cleanup"]["floor_shift_m"] == 0.0
    feet = [f + 1 for f in FEET]
    toes = out[:, [feet[1], feet[3]], 1]
    assert toes.min() == pytest.approx(0.04, abs=2e-3)                 # the toes keep their height over the floor
    speed = np.linalg.norm(np.gradient(out[:, feet][..., [0, 2]].astype(np.float64), axis=0), axis=-1) * 20
    assert speed.max() < 0.01                                          # planted (was 0.15 m/s everywhere)
    assert _rig_error_m(res.motion) < 1e-5
    # a clean clip on a ground root barely changes, as it does without one
    still = _on_a_ground_root(wave(seconds=3.0))
    d = np.linalg.norm(cleanup_motion(still).motion.positions - still.positions, axis=-1)
    assert d.mean() < 1e-3 and d[:, feet].max() < 2e-3


def test_a_foot_shuffled_to_a_new_place_stands_in_both_places():
    # a standing clip that glides 10 cm in 0.2 s (0.5 m/s, the feet on the floor) and stands again: the height and
    # speed thresholds, made to catch feet that skate, keep each foot in one contact; held at its mean place the
    # feet stood ~5 cm from both of their places (a real Bandai Namco kick's foot up to 15 cm)
    m = wave(seconds=3.0)
    p = m.positions.astype(np.float64).copy()
    glide = np.clip((np.arange(len(p)) - 25) / 4.0, 0.0, 1.0) * 0.10
    p[..., 0] += glide[:, None]
    src = Motion.from_joints(p.astype(np.float32), fps=m.fps)
    still = np.r_[5:22, 32:55]
    err = lambda out: np.linalg.norm(out[still][:, FEET] - p[still][:, FEET], axis=-1).max()  # noqa: E731
    assert err(cleanup_motion(src).motion.positions) < 5e-3
    as_one = CleanupConfig(contacts=ContactConfig(step_m=1.0, release_m=1.0))
    assert err(cleanup_motion(src, as_one).motion.positions) > 0.03
    # a model that calls its feet planted all through is taken at its word: its feet skate, and are held
    assert err(cleanup_motion(src, contacts=np.ones((len(p), 4))).motion.positions) > 0.03


def test_a_motion_no_rig_can_hold_is_still_cleaned_and_says_so():
    # two joints that coincide (a zero-length bone) leave no rig to put the result on: the stage cleans the motion
    # as before and says that exporters will refuse it (it had raised the rig fit's error)
    p = wave(seconds=2.0).positions.copy()
    p[:, 15] = p[:, 12]                                                  # the head on the neck
    res = cleanup_motion(Motion.from_joints(p, fps=20.0))
    assert res.report.found_contact and "zero-length bone neck→head" in res.report.note
    assert "exporters will refuse it too" in res.report.summary()


def test_a_heel_rising_about_a_held_toe_keeps_the_toe_down():
    # standing, the left heel rises 20° about the toe and comes down again over 1.5 s, both joints held: held each at
    # its own mean place the two are not a foot's length apart frame by frame, and putting the toe at that length
    # from the held ankle lifted it with the heel (a real running stance: up to 2 cm); with the foot's own shape
    # the toe stays down and the ankle rises about it as the input's did
    m = wave(seconds=3.5)
    p = m.positions.astype(np.float64).copy()
    ang = np.radians(20.0) * np.sin(np.pi * np.clip((np.arange(len(p)) - 20) / 30, 0, 1)) ** 2   # frames 20–50
    p[:, [7, 8], 1] += 0.08                                               # the ankle over the sole, as on a real foot
    rel = p[:, 7] - p[:, 10]
    c, s = np.cos(ang), np.sin(ang)                # about the lateral (x) axis, the heel (behind the toe) up
    p[:, 7, 1] = p[:, 10, 1] + c * rel[:, 1] - s * rel[:, 2]
    p[:, 7, 2] = p[:, 10, 2] + s * rel[:, 1] + c * rel[:, 2]
    up, low = (np.linalg.norm(p[0, 4] - p[0, 1]), np.linalg.norm(p[0, 7] - p[0, 4]))
    knee = two_bone_ik(p[:, 1], p[:, 7], np.full(len(p), up), np.full(len(p), low), [p[:, 4] - p[:, 1]])
    p[:, 4] = knee.middle                                  # the knee bends with it: a rig's pose
    assert p[:, 7, 1].max() > p[0, 7, 1] + 0.03
    src = Motion.from_joints(p.astype(np.float32), fps=m.fps)
    held = np.ones((len(p), 4), np.float32)
    clean = lambda cfg: cleanup_motion(src, cfg, contacts=held).motion.positions.astype(np.float64)  # noqa: E731
    own = clean(CleanupConfig(own_foot_shape=True, cutoff_hz=0.0))
    lift = own[:, 10, 1] - own[0, 10, 1]
    assert np.abs(lift).max() < 5e-3, np.abs(lift).max()          # the toe stays down (measured: 3.5 mm, the rig fit)
    heel = (own[:, 7, 1] - own[:, 10, 1]) - (p[:, 7, 1] - p[:, 10, 1])
    assert np.abs(heel).max() < 5e-3, np.abs(heel).max()                           # the heel rises as it did
    first = clean(CleanupConfig(own_foot_shape=False, cutoff_hz=0.0))
    assert (first[:, 10, 1] - first[0, 10, 1]).max() > 0.01                        # the toe went up with it


def _left_foot_moved(offset: np.ndarray) -> Motion:
    """The standing wave with its left foot (ankle and toe) moved by ``offset`` (T, 3), the knee solved."""
    m = wave(seconds=3.0)
    p = m.positions.astype(np.float64).copy()
    hip, knee, ankle, toe = 1, 4, 7, 10
    upper = np.linalg.norm(p[:, knee] - p[:, hip], axis=-1)
    lower = np.linalg.norm(p[:, ankle] - p[:, knee], axis=-1)
    p[:, ankle] += offset
    p[:, toe] += offset
    limb = two_bone_ik(p[:, hip], p[:, ankle], upper, lower, [p[:, knee] - p[:, hip]])
    p[:, knee] = limb.middle
    return Motion.from_joints(p.astype(np.float32), fps=m.fps)


def test_a_real_foot_standing_higher_keeps_its_height():
    # the left foot stands 3.5 cm higher than the right (on the ball of the foot, say): a real foot keeps that
    # height; a model's (own_foot_shape off) is brought down to 1.5 cm over the floor, as its feet float
    t = wave(seconds=3.0).num_frames
    m = _left_foot_moved(np.tile([0.0, 0.035, 0.0], (t, 1)))
    real = cleanup_motion(m).motion.positions
    model = cleanup_motion(m, CleanupConfig(own_foot_shape=False)).motion.positions
    higher = lambda p: p[:, 10, 1] - p[:, 11, 1]                              # noqa: E731  left toe over right
    assert np.abs(higher(real) - higher(m.positions)).max() < 3e-3 and higher(m.positions).min() > 0.024
    assert higher(model).max() < 0.016


def test_a_real_toe_drawn_out_and_back_is_not_held():
    # the left foot slides 8 cm out along the floor and back in 0.6 s (at most 0.42 m/s: slow and low enough for
    # the contact thresholds); a real foot keeps its path, a model's is held at its contact's mean place
    fps = wave(seconds=3.0).fps
    t = np.arange(wave(seconds=3.0).num_frames) / fps
    out = np.where((t >= 1.0) & (t < 1.6), 0.08 * np.sin(np.pi * (t - 1.0) / 0.6) ** 2, 0.0)
    m = _left_foot_moved(np.stack([out, np.zeros_like(out), np.zeros_like(out)], axis=1))
    keep_xz = lambda p: np.abs(p[:, 10, [0, 2]] - m.positions[:, 10, [0, 2]]).max()   # noqa: E731
    assert keep_xz(cleanup_motion(m).motion.positions) < 0.01
    assert keep_xz(cleanup_motion(m, CleanupConfig(split_steps=False)).motion.positions) > 0.03


def test_a_large_burst_does_not_hide_the_detail_after_it():
    # a hand's 20 cm, 4 Hz burst, then 1 s later a 3 cm one: the floors' envelope averages the band's power with
    # no ringing (a low-pass filter's went below zero after the first burst and took the second away whole)
    fps = 30.0
    t = np.arange(int(8 * fps)) / fps
    pos = np.zeros((len(t), 2, 3))
    pos[:, 1, 1] = 1.0
    for t0, dur, amp in ((2.0, 0.5, 0.20), (3.5, 0.4, 0.03)):
        on = (t >= t0) & (t < t0 + dur)
        pos[on, 1, 0] += amp * np.sin(2 * np.pi * 4.0 * (t[on] - t0))
    out = remove_jitter(pos, fps, 5.0, 2.0, 0.006, 0.00125)
    second = (t >= 3.5) & (t < 3.9)
    assert np.ptp(out[second, 1, 0]) > 0.9 * np.ptp(low_pass(pos, fps, 5.0)[second, 1, 0])   # as the low-pass keeps it


def test_a_real_takes_jab_keeps_its_reach_and_capture_noise_still_goes():
    # a hand punched 30 cm out and back in 0.2 s, with 2 mm of capture noise, at 30 fps: the 5 Hz low-pass alone
    # takes 5.6 cm off its reach (as it took up to 5.5 cm off the hands of Bandai Namco takes); given back where
    # it is large, the jab keeps it, and the noise goes as with the low-pass
    fps = 30.0
    t = np.arange(int(4 * fps)) / fps
    pos = np.zeros((len(t), 2, 3))
    pos[:, 1, 1] = 1.0
    on = (t >= 2.0) & (t < 2.2)
    pos[on, 1, 2] += 0.30 * np.sin(np.pi * (t[on] - 2.0) / 0.2) ** 2
    noise = np.random.default_rng(0).normal(0.0, 0.002, pos.shape)
    noise[:, 0] = 0.0
    plain = remove_jitter(pos + noise, fps, 5.0, 2.0, 0.006, 0.00125)
    kept = remove_jitter(pos + noise, fps, 5.0, 2.0, 0.006, 0.00125, fast_floor_m=0.012)
    assert plain[:, 1, 2].max() < 0.26
    assert kept[:, 1, 2].max() == pytest.approx(0.30, abs=0.005)
    calm = (t > 0.5) & (t < 1.5)
    left = lambda p: np.sqrt(((p[calm, 1] - pos[calm, 1]) ** 2).sum(-1).mean())  # noqa: E731
    assert left(kept) < 0.6 * left(pos + noise) and left(kept) < left(plain) + 1e-4


def test_the_fast_floor_is_a_real_takes_and_not_a_models():
    # without the model's contact channels (mocap, a file) the clean-up gives fast motion back where it is large;
    # with them (a generated motion) it keeps the plain low-pass, whose frame-to-frame noise that is
    m = _jittery_walk()
    ch = np.zeros((m.num_frames, 4), np.float32)
    same = lambda a, b: np.array_equal(a.motion.positions, b.motion.positions)  # noqa: E731
    assert same(cleanup_motion(m), cleanup_motion(m, CleanupConfig(fast_floor_m=0.012)))
    assert not same(cleanup_motion(m), cleanup_motion(m, CleanupConfig(fast_floor_m=0.0)))
    assert same(cleanup_motion(m, contacts=ch), cleanup_motion(m, CleanupConfig(fast_floor_m=0.0), contacts=ch))


@pytest.mark.parametrize("start_z_m", [0.0, -4.27])
def test_cli_cleans_a_bvh_take_back_onto_its_own_skeleton(tmp_path, capsys, start_z_m):
    # `pgr2m cleanup take.bvh --out clean.bvh`: the take's joints, hierarchy and OFFSETs (its centimetres), its
    # cleaned motion read back by bvhio as the .npz clean-up has it; other formats, and a wrong suffix refused.
    # A take that starts 4.27 m out (a real walk's Hips OFFSET) too: read as millimetres and Z up, it came back
    # 2.8 m off
    bvhio = pytest.importorskip("bvhio")
    from bvh_fixtures import bandai_namco_bvh

    from pgr2m.cli import main
    from pgr2m.data.bvh import read_bvh

    take = tmp_path / "take.bvh"
    start = np.array([0.0, 0.0, start_z_m], dtype=np.float32)
    take.write_text(bandai_namco_bvh(walk(seconds=3.0).positions + start, fps=20, root="origin"))
    assert main(["cleanup", str(take), "--out", str(tmp_path / "clean.npz")]) == 0
    assert main(["cleanup", str(take), "--out", str(tmp_path / "clean.bvh")]) == 0
    said = capsys.readouterr().out              # and how to import it: the take's own centimetres, Blender's frames
    assert "wrote" in said and (tmp_path / "clean.cleanup.json").exists()
    assert "the file is centimetres, Y up, 20 fps, frames 0–59 (Blender's BVH and FBX importers put them on 1–60)" in said
    given, back = read_bvh(take), read_bvh(tmp_path / "clean.bvh")
    assert back.joint_names == given.joint_names and back.parents == given.parents
    np.testing.assert_allclose([j.offset for j in back.joints], [j.offset for j in given.joints], atol=1e-4)
    ends = [(j.name, j.end_site) for j in given.joints if j.end_site is not None]      # the file's own End Sites
    assert ends and all(np.allclose(e, back.joints[back.joint_names.index(n)].end_site, atol=1e-4) for n, e in ends)
    cleaned = Motion.load(tmp_path / "clean.npz")
    hier = bvhio.readAsHierarchy(str(tmp_path / "clean.bvh"))
    joints = {j.Name: j for j, _, _ in hier.layout()}
    worst = 0.0
    for f in range(0, cleaned.num_frames, 7):
        hier.loadPose(f)
        for k, name in enumerate(cleaned.joint_names):
            if name != "joint_Root":
                worst = max(worst, float(np.linalg.norm(np.array(joints[name].PositionWorld) * 0.01
                                                        - cleaned.positions[f, k])))
    assert worst < 1e-4, worst
    assert main(["cleanup", str(take), "--out", str(tmp_path / "clean.glb")]) == 0
    for bad, said in (("-3", "expected a frequency in Hz"), ("14", "must stay under 9 Hz")):  # 20 fps: Nyquist 10
        assert main(["cleanup", str(take), "--out", str(tmp_path / "c2.bvh"), "--cutoff-hz", bad]) == 2
        assert said in capsys.readouterr().err and not (tmp_path / "c2.bvh").exists()
    assert json.loads((tmp_path / "clean.cleanup.json").read_text())["settings"]["cutoff_hz"] == 5.0
    slow = walk(seconds=3.0, fps=10.0)                   # at 10 fps the default 5 Hz is no filter: not refused
    slow.save(tmp_path / "slow.npz")
    assert main(["cleanup", str(tmp_path / "slow.npz"), "--out", str(tmp_path / "slow_clean.npz")]) == 0
    assert main(["cleanup", str(take), "--out", str(tmp_path / "clean.txt")]) == 2
    assert "unknown output '.txt'" in capsys.readouterr().err and not (tmp_path / "clean.txt").exists()


def test_a_foot_does_not_cross_between_two_holds_faster_than_it_moved():
    # the model's channels call a foot planted through most of a 30 cm step (0.74 m/s at most), with a one-frame
    # gap: the two holds' fades joined them within it and the held foot crossed at 2.7 m/s (a knee pop); the
    # holds' ends are let go until it crosses no faster than 1.25 × the input's, nor accelerates past 2 × its
    from pgr2m.cleanup.foot_lock import fast_crossings, held_offsets

    t = 40
    u = np.clip((np.arange(t) - 8) / 12.0, 0, 1)
    feet = np.zeros((t, 4, 3))
    feet[:, :, 1] = [0.1, 0.0, 0.1, 0.0]
    feet[:, 0, 2] = feet[:, 1, 2] = 0.30 * u * u * (3 - 2 * u)
    planted = np.ones((t, 4), bool)
    planted[14, :2] = False
    flat = np.array([0.1, 0.0, 0.1, 0.0])

    def fastest(offsets):
        return np.linalg.norm(np.diff((feet + offsets)[:, 0][:, [0, 2]], axis=0), axis=-1).max() * 20.0

    own = fastest(np.zeros_like(feet))
    offsets, _ = held_offsets(feet, planted, 0.0, flat, 4, 0.015)
    assert fastest(offsets) > 3 * own                                     # measured: 2.70 against 0.74 m/s
    ends = fast_crossings(feet, planted, offsets, 20.0, 4, 1.25)
    assert set(np.flatnonzero(ends[:, 0])) == {13, 15} and not ends[:, 2:].any()   # the standing foot is left
    for _ in range(8):
        ends = fast_crossings(feet, planted, offsets, 20.0, 4, 1.25)
        if not ends.any():
            break
        planted &= ~ends
        offsets, _ = held_offsets(feet, planted, 0.0, flat, 4, 0.015)
    assert fastest(offsets) <= 1.25 * own + 1e-9
    # and no more abrupt than twice the input's peak acceleration (by speed alone it stopped at 10.7 against 4.2)
    held = np.diff((feet + offsets)[:, 0][:, [0, 2]], 2, axis=0)
    assert np.linalg.norm(held, axis=-1).max() * 400.0 <= 2 * 4.17                 # measured: 6.76 m/s²
    assert planted[:10, 0].all() and planted[19:, 0].all() and planted[:, 2:].all()



def test_a_foot_does_not_go_from_still_to_its_speed_at_once_between_two_holds(monkeypatch):
    # a wave's first frames: the channels call a foot planted while it steps at 0.8 m/s, holds at frames 0-1 and
    # from 6 on; the held foot stood still and then went at the input's speed at once (the knee 6.5 -> 14.8 m/s²),
    # no faster than the input, so the speed test let it be: its acceleration now counts too
    import pgr2m.cleanup.foot_lock as fl

    t = 30
    u = np.clip(np.arange(t) / 6.0, 0, 1)
    feet = np.zeros((t, 4, 3))
    feet[:, :, 1] = [0.1, 0.0, 0.1, 0.0]
    feet[:, 0, 2] = feet[:, 1, 2] = 0.24 * u * (2 - u)                     # 0.8 m/s at frame 0, easing to a stop
    planted = np.ones((t, 4), bool)
    planted[2:6, :2] = False
    flat = np.array([0.1, 0.0, 0.1, 0.0])
    offsets, _ = fl.held_offsets(feet, planted, 0.0, flat, 4, 0.015)

    def peaks(x):                                                         # (speed, acceleration) of the ankle, SI
        step = np.diff(x[:, 0][:, [0, 2]], axis=0)
        return np.linalg.norm(step, axis=-1).max() * 20.0, np.linalg.norm(np.diff(step, axis=0), axis=-1).max() * 400.0

    (held_v, held_a), (own_v, own_a) = peaks(feet + offsets), peaks(feet)
    assert held_v <= 1.25 * own_v and held_a > 2 * own_a, (held_v, own_v, held_a, own_a)
    ends = fl.fast_crossings(feet, planted, offsets, 20.0, 4, 1.25)
    assert set(np.flatnonzero(ends[:, 0])) == {1, 6} and not ends[:, 2:].any()
    monkeypatch.setattr(fl, "CROSSING_ACCEL_MARGIN", np.inf)              # by speed alone: left as it was
    assert not fl.fast_crossings(feet, planted, offsets, 20.0, 4, 1.25).any()


def test_a_models_foot_that_comes_down_into_the_floor_eases_onto_it(monkeypatch):
    # a nearly straight leg (98.5 % of its length) whose foot goes on down through the floor at 0.3 m/s: lifted at
    # once it stopped dead on the floor and the knee, near full extension, turned that into a jolt (a generated
    # bow: 2 cm of knee in one frame); eased, it slows onto the floor and no foot joint ends below it
    import pgr2m.cleanup.foot_lock as fl

    m = wave(seconds=1.0)
    p = m.positions.astype(np.float64).copy()
    legs = find_legs(m.joint_names, m.parents)
    hip, knee, ankle, toe = legs.left[:4]
    half = np.linalg.norm(p[0, knee] - p[0, hip])
    t = np.arange(len(p)) / m.fps
    sink = np.where(t > 0.4, -0.3 * (t - 0.4), 0.0)                        # from 0.4 s on, down into the floor
    p[:, knee] = p[:, hip] + np.array([0.0, -0.985 * half, np.sqrt(half ** 2 - (0.985 * half) ** 2)])
    p[:, ankle] = p[:, hip] + np.array([0.0, -1.97 * half, 0.0])
    p[:, toe] = p[:, ankle] + np.array([0.0, -0.02, 0.12])
    floor = float(p[:, [ankle, toe], 1].min())
    p[:, [knee, ankle, toe], 1] += sink[:, None]
    n = len(p)
    zeros = (np.zeros((n, 4, 3)), np.zeros((n, 4)), np.zeros((n, 3)))

    def placed(own_shape: bool) -> np.ndarray:
        return fl.place_legs(p, legs, *zeros, floor=floor, clearance=np.zeros(4), own_shape=own_shape, fps=m.fps)

    def knee_peak(x: np.ndarray) -> float:
        return float(np.linalg.norm(np.diff(x[:, knee], 2, axis=0), axis=-1).max() * m.fps ** 2)

    eased, real = placed(False), placed(True)
    monkeypatch.setattr(fl, "LIFT_EASE_S", 0.0)
    at_once, real_before = placed(False), placed(True)
    assert eased[:, [ankle, toe], 1].min() >= floor - 1e-9                 # never below the floor
    assert knee_peak(eased) < 0.6 * knee_peak(at_once), (knee_peak(eased), knee_peak(at_once))  # 6.5 against 14.1 m/s²
    assert np.array_equal(real, real_before)                               # a real foot stands on its floor: as it was


def test_a_leg_without_a_toe_joint_is_named_as_such():
    # a take with its toe joints removed was refused as having "no left or right thigh joint" (an audit)
    from pgr2m.cleanup.legs import find_legs
    from pgr2m.errors import InputError

    names = ("Hips", "UpperLeg_L", "LowerLeg_L", "Foot_L", "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R")
    parents = (-1, 0, 1, 2, 0, 4, 5, 6)
    with pytest.raises(InputError, match=r"the left leg ends at 'Foot_L' \(UpperLeg_L → LowerLeg_L → Foot_L\): it "
                                         r"has no toe joint below its ankle"):
        find_legs(names, parents)
