"""Pose parser: layout, hand-built poses per kind, official code test vectors, conventions, jitter."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import shared_path

from pgr2m.errors import InputError
from pgr2m.geometry.kinematics import forward_kinematics
from pgr2m.geometry.rotations import axis_angle_to_quat
from pgr2m.geometry.skeleton import T2M
from pgr2m.posecodes import (
    CATEGORIES,
    MIRRORED_CATEGORIES,
    NUM_CATEGORIES,
    NUM_CODES,
    PoseCodes,
    bins_to_multihot,
    category_names,
    code_names,
    convert_bins,
    multihot_to_bins,
    official_category_names,
    official_code_names,
    parse,
)
from pgr2m.posecodes.measure import joints27

X = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)


def pose(**rotations_deg: tuple[torch.Tensor, float]) -> torch.Tensor:
    """One frame (1, 22, 3) by FK on the T2M rest pose, with local rotations {joint name: (axis, degrees)}."""
    local = torch.zeros(1, 22, 4, dtype=torch.float64)
    local[..., 0] = 1.0
    for name, (axis, deg) in rotations_deg.items():
        angle = torch.tensor(math.radians(deg), dtype=torch.float64)
        local[0, T2M.index(name)] = axis_angle_to_quat(axis, angle)
    root = torch.tensor([[0.0, 0.95, 0.0]], dtype=torch.float64)
    return forward_kinematics(local, root, T2M.canonical_offsets(), T2M.parents).positions


def cat(name: str) -> int:
    return category_names().index(name)


# ---------------------------------------------------------------- layout and names


def test_layout_counts_and_code_starts():
    assert (NUM_CATEGORIES, NUM_CODES) == (70, 392)
    per_kind = {}
    for c in CATEGORIES:
        per_kind.setdefault(c.kind.value, []).append(c)
    assert {k: len(v) for k, v in per_kind.items()} == {
        "angle": 4, "distance": 18, "relX": 6, "relY": 16, "relZ": 9, "relV": 13, "ground": 4}
    # official code: start(g) formulas
    for g, c in enumerate(CATEGORIES):
        expect = (18 * g if g < 4 else 72 + 10 * (g - 4) if g < 22 else 252 + 3 * (g - 22) if g < 28
                  else 270 + 3 * (g - 28) if g < 44 else 318 + 3 * (g - 44) if g < 53 else 345 + 3 * (g - 53)
                  if g < 66 else 384 + 2 * (g - 66))
        assert c.code_start == expect, g
    assert list(MIRRORED_CATEGORIES) == list(range(22, 28)) + list(range(44, 53))


def test_names_unique_and_official_names():
    names = code_names()
    assert len(names) == 392 and len(set(names)) == 392
    assert len(set(category_names())) == 70
    assert names[17] == "left knee: straight"
    assert names[53] == "left elbow: straight"
    off = official_code_names()
    assert len(set(off)) == 392
    assert off[0] == "L-knee angle 0" and off[252] == "L-hand vs R-hand relX at the right of"
    assert off[391] == "R-foot ground ground-ignored"
    assert official_code_names(full=False)[0] == "L-knee 0"
    # categories 31–33: verbatim wrong labels, fixed on request, our names follow the measured joints
    assert official_category_names()[31:34] == ["L-ankle vs neck", "R-ankle vs neck", "L-knee vs R-knee"]
    fixed = official_category_names(fixed=True)[31:34]
    assert fixed == ["L-knee vs R-knee", "L-ankle vs neck", "R-ankle vs neck"]
    assert [c.official_label_is_wrong for c in CATEGORIES].count(True) == 3
    assert category_names()[31] == "left knee vs right knee height"
    assert CATEGORIES[31].joints == (4, 5)
    # the official convention names relX/relZ codes by what they mean for the body: bin b ↔ body bin 2 − b
    official_names = code_names("official")
    assert official_names[252] == names[254] and official_names[318] == names[320]
    assert official_names[:252] == names[:252] and official_names[270:318] == names[270:318]


def test_virtual_joints():
    j = pose(left_elbow=(X, -60.0))
    j27 = joints27(j.float())
    fore = j27[0, 20] - j27[0, 18]
    fore = fore / fore.norm()
    torch.testing.assert_close(j27[0, 22], j27[0, 20] + 0.1367 * fore)
    torch.testing.assert_close(j27[0, 24], j27[0, 20] + 0.06835 * fore)
    torch.testing.assert_close(j27[0, 26], (j27[0, 0] + j27[0, 12] + j27[0, 9]) / 3)


# ---------------------------------------------------------------- contracts


def test_one_code_per_category_every_frame(walk_motion, wave_motion):
    for m in (walk_motion, wave_motion):
        pc = parse(m.positions)
        assert isinstance(pc, PoseCodes)
        t = m.num_frames
        assert pc.multihot.shape == (t, 392) and pc.multihot.dtype == torch.bool
        assert pc.bins.shape == (t, 70) and pc.bins.dtype == torch.int64
        assert pc.values.shape == (t, 70) and pc.values.dtype.is_floating_point
        for c in CATEGORIES:
            assert (pc.multihot[:, c.code_ids].sum(-1) == 1).all(), c.name
        assert torch.equal(multihot_to_bins(pc.multihot), pc.bins)
        assert torch.equal(bins_to_multihot(pc.bins), pc.multihot)


def test_batch_dims_and_numpy_torch_agree(walk_motion, wave_motion):
    a, b = walk_motion.positions[:40], wave_motion.positions[:40]
    batch = parse(np.stack([a, b]))
    assert batch.multihot.shape == (2, 40, 392) and batch.bins.shape == (2, 40, 70)
    assert torch.equal(batch.bins[1], parse(torch.from_numpy(b)).bins)
    assert torch.equal(batch.bins[0], parse(a).bins)


def test_bad_inputs():
    with pytest.raises(InputError, match=r"\(\.\.\., T, 22, 3\)"):
        parse(np.zeros((10, 21, 3)))
    with pytest.raises(InputError, match="NaN"):
        parse(np.full((2, 22, 3), np.nan))
    with pytest.raises(InputError, match="convention"):
        parse(np.zeros((2, 22, 3)), convention="mirror")
    with pytest.raises(InputError, match="exactly one"):
        multihot_to_bins(torch.zeros(3, 392, dtype=torch.bool))
    with pytest.raises(InputError, match="394"):
        multihot_to_bins(torch.zeros(3, 394, dtype=torch.bool))
    bad = torch.zeros(2, 70, dtype=torch.int64)
    bad[1, 22] = 3
    with pytest.raises(InputError, match="out of range"):
        bins_to_multihot(bad)


# ---------------------------------------------------------------- hand-built poses, one test per kind


@pytest.mark.parametrize("bend_deg, expect_bin", [(0.0, 17), (5.0, 17), (95.0, 8), (135.0, 4), (171.0, 0)])
def test_angle_bins(bend_deg, expect_bin):
    # bending the left knee by θ (FK) leaves an angle of 180° − θ at the knee; the right knee stays straight
    pc = parse(pose(left_knee=(X, bend_deg)))
    assert pc.values[0, 0].item() == pytest.approx(180.0 - bend_deg, abs=1e-3)
    assert pc.bins[0, 0].item() == expect_bin
    assert pc.bins[0, 1].item() == 17  # right knee: straight
    pc = parse(pose(right_elbow=(X, -bend_deg)))
    assert pc.bins[0, 3].item() == expect_bin and pc.bins[0, 2].item() == 17


@pytest.mark.parametrize("gap_m, expect_bin", [(0.05, 0), (0.35, 3), (0.55, 5), (1.2, 9)])
def test_distance_bins(gap_m, expect_bin):
    j = pose()
    j[0, 4, 0], j[0, 5, 0] = gap_m / 2, -gap_m / 2  # knees gap_m apart along X, same height and depth
    j[0, 4, 2] = j[0, 5, 2] = 0.0
    j[0, 4, 1] = j[0, 5, 1]
    pc = parse(j)
    c = cat("left knee to right knee distance")
    assert pc.values[0, c].item() == pytest.approx(gap_m, abs=1e-6)
    assert pc.bins[0, c].item() == expect_bin
    name = code_names()[CATEGORIES[c].code_start + expect_bin]
    assert name.startswith("left knee to right knee distance: ")


@pytest.mark.parametrize("dx, body_bin", [(0.3, 2), (0.0, 1), (-0.3, 0)])
def test_relx_bins_and_turn(dx, body_bin):
    j = pose()
    j[0, 12, 0] += dx  # neck moved towards the body's left (+X) by dx
    c = cat("neck vs pelvis sideways")
    body, off = parse(j), parse(j, convention="official")
    assert body.bins[0, c].item() == body_bin and off.bins[0, c].item() == 2 - body_bin
    assert body.values[0, c].item() == pytest.approx(dx, abs=1e-6)
    assert off.values[0, c].item() == -body.values[0, c].item()
    label = ["to the right", "aligned", "to the left"][body_bin]
    assert code_names()[CATEGORIES[c].code_start + body_bin] == f"neck vs pelvis sideways: {label}"


def test_rely_bins():
    pc = parse(pose())
    assert pc.bins[0, cat("left hip vs left knee height")].item() == 2  # the hip is above the knee
    assert pc.bins[0, cat("left knee vs right knee height")].item() == 1  # category 31 measures the knees
    assert pc.bins[0, cat("left ankle vs neck height")].item() == 0  # ankle below neck
    kick = parse(pose(left_hip=(X, -150.0)))  # left leg swung up past horizontal
    assert kick.bins[0, cat("left foot vs left hip height")].item() == 2
    assert kick.bins[0, cat("left knee vs right knee height")].item() == 2


@pytest.mark.parametrize("dz, body_bin", [(0.3, 2), (0.1, 1), (-0.25, 0)])
def test_relz_bins(dz, body_bin):
    j = pose()
    j[0, 12, 2] += dz  # neck moved forward (+Z, where the body faces) by dz
    c = cat("neck vs pelvis depth")
    assert parse(j).bins[0, c].item() == body_bin
    assert parse(j, convention="official").bins[0, c].item() == 2 - body_bin


@pytest.mark.parametrize("lift_deg, expect_bin", [(0.0, 0), (45.0, 1), (90.0, 2)])
def test_relv_bins(lift_deg, expect_bin):
    pc = parse(pose(left_hip=(X, -lift_deg)))  # thigh lifted forward by lift_deg from vertical
    c = cat("left thigh orientation")
    assert pc.values[0, c].item() == pytest.approx(lift_deg, abs=1e-3)
    assert pc.bins[0, c].item() == expect_bin
    assert pc.bins[0, cat("right thigh orientation")].item() == 0
    assert pc.bins[0, cat("torso (pelvis to neck) orientation")].item() == 0


def test_ground_bins():
    pc = parse(pose())
    feet = [cat("left foot ground contact"), cat("right foot ground contact")]
    knees = [cat("left knee ground contact"), cat("right knee ground contact")]
    assert pc.bins[0, feet].tolist() == [0, 0] and pc.bins[0, knees].tolist() == [1, 1]
    lifted = parse(pose(left_hip=(X, -90.0)))
    assert lifted.bins[0, feet].tolist() == [1, 0]
    # relative to the frame's lowest joint, not the floor: a jump keeps the lowest foot "on the ground"
    high = pose()
    high[..., 1] += 1.0
    assert parse(high).bins[0, feet].tolist() == [0, 0]


# ---------------------------------------------------------------- official code test vectors (official)

def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split()]


FRAME_BINS = {  # official code, 70 bins per frame in category order
    0: _ints(
        "13 11 14 16 3 2 4 6 5 7 5 5 5 4 3 5 3 4 7 9 8 8 0 2 0 0 0 2 1 1 1 1 0 0 2 2 0 0 0 0 0 0 1 "
        "1 1 1 1 1 1 0 0 1 1 1 1 1 1 1 1 1 1 1 1 1 2 2 1 1 0 0"
    ),
    50: _ints(
        "8 9 8 9 6 2 3 5 3 5 4 5 5 5 3 4 3 3 7 8 7 7 2 1 1 1 1 0 1 1 1 1 0 0 2 2 0 0 0 0 0 0 1 1 2 "
        "2 2 2 1 2 1 2 0 1 1 1 1 1 1 1 1 1 1 1 2 2 1 1 0 0"
    ),
    100: _ints(
        "15 14 10 11 5 2 5 9 4 6 5 5 5 5 4 7 5 4 8 9 9 9 0 1 0 0 0 2 1 1 1 1 0 0 2 2 0 0 0 0 0 0 1 "
        "1 2 2 2 2 1 1 0 1 1 1 1 1 1 1 1 1 1 1 1 0 2 2 1 1 0 0"
    ),
    169: _ints(
        "14 15 12 14 4 3 4 6 5 6 5 6 5 4 3 7 5 3 6 9 8 7 0 0 1 1 0 2 1 1 1 1 0 0 2 2 0 0 0 0 0 0 0 "
        "0 2 2 1 1 0 0 0 1 1 1 1 0 1 0 1 1 1 1 1 1 2 2 1 1 0 0"
    ),
}
FRAME0_IDS = _ints(
    "13 29 50 70 75 84 96 108 117 129 137 147 157 166 175 187 195 206 219 231 240 250 252 257 "
    "258 261 264 269 271 274 277 280 282 285 290 293 294 297 300 303 306 309 313 316 319 322 "
    "325 328 331 333 336 340 343 346 349 352 355 358 361 364 367 370 373 376 380 383 385 387 "
    "388 390"
)


@pytest.fixture(scope="module")
def sample_joints():
    return np.load(shared_path("data", "humanml3d-sample", "new_joints", "012314.npy"))


def _near_threshold(values: torch.Tensor, tol: float = 1e-4) -> torch.Tensor:
    """(T, 70) → bool, True where a value is within ``tol`` of one of its category's thresholds."""
    near = torch.zeros_like(values, dtype=torch.bool)
    for c in CATEGORIES:
        thr = torch.tensor(c.spec.thresholds, dtype=values.dtype)
        near[:, c.index] = ((values[:, c.index, None] - thr).abs() < tol).any(-1)
    return near


def test_reference_vectors_official(sample_joints):
    pc = parse(sample_joints, convention="official")
    assert pc.multihot.shape == (170, 392)
    assert (pc.multihot.sum(-1) == 70).all()
    near = _near_threshold(pc.values)
    for frame, expect in FRAME_BINS.items():
        mismatch = pc.bins[frame] != torch.tensor(expect)
        assert not (mismatch & ~near[frame]).any(), (frame, mismatch.nonzero().flatten().tolist())
    ids0 = pc.multihot[0].nonzero().flatten().tolist()
    assert len(set(ids0) ^ set(FRAME0_IDS)) <= 2 * int(near[0].sum())
    # each near-threshold value can move its code by at most one id
    total = int(pc.multihot.nonzero()[:, 1].sum())
    assert abs(total - 3_162_305) <= int(near.sum())
    assert int(near.sum()) <= 20  # official code: 12 of the 11,900 values lie within 1e-4 of a threshold


def test_reference_without_turn(sample_joints):
    body = parse(sample_joints[:1])
    assert body.bins[0, 22].item() == 2  # left hand to the left of the right hand
    assert body.bins[0, 49].item() == 2 and body.bins[0, 50].item() == 2  # hands in front of the torso
    off = parse(sample_joints[:1], convention="official")
    assert off.bins[0, [22, 49, 50]].tolist() == [0, 0, 0]


def test_body_official_relation(sample_joints):
    body, off = parse(sample_joints), parse(sample_joints, convention="official")
    mirrored = list(MIRRORED_CATEGORIES)
    others = [i for i in range(70) if i not in MIRRORED_CATEGORIES]
    assert torch.equal(body.bins[:, others], off.bins[:, others])
    assert torch.equal(off.values[:, mirrored], -body.values[:, mirrored])
    on_threshold = (body.values[:, mirrored].abs() == 0.15)
    assert torch.equal((off.bins[:, mirrored] == 2 - body.bins[:, mirrored]) | on_threshold,
                       torch.ones_like(on_threshold))
    assert torch.equal(convert_bins(body.bins, "body", "official"), off.bins)
    assert torch.equal(convert_bins(off.bins, "official", "body"), body.bins)


# ---------------------------------------------------------------- jitter


def test_jitter_only_with_generator_and_reproducible(sample_joints):
    clean = parse(sample_joints, convention="official")
    assert torch.equal(parse(sample_joints, convention="official").bins, clean.bins)  # deterministic
    a = parse(sample_joints, convention="official", generator=torch.Generator().manual_seed(7))
    b = parse(sample_joints, convention="official", generator=torch.Generator().manual_seed(7))
    c = parse(sample_joints, convention="official", generator=torch.Generator().manual_seed(8))
    assert torch.equal(a.bins, b.bins) and not torch.equal(a.bins, c.bins)
    assert torch.equal(a.values, clean.values)  # values are the raw, un-jittered measurements
    changed = (a.bins != clean.bins).float().mean().item()
    assert 0.05 < changed < 0.15  # official code: about 10 % of the assignments move
    assert ((a.bins - clean.bins).abs() <= 1).all()  # jitter is at most half a bin for every kind
    assert (a.multihot.sum(-1) == 70).all()


# ---------------------------------------------------------------- binning rule and edge cases


def test_binning_is_right_closed_and_nan_goes_last():
    from pgr2m.posecodes.binning import bin_values

    v = torch.zeros(4, 70, dtype=torch.float64)
    v[:, 0] = torch.tensor([10.0, 10.0001, 170.0, 179.9], dtype=v.dtype)  # angle thresholds 10, 20, …, 170
    v[:, 4] = torch.tensor([0.0, 0.1, 0.1000001, 5.0], dtype=v.dtype)  # distance thresholds 0.1, …, 0.9
    v[:, 22] = torch.tensor([-0.15, -0.1499, 0.15, 0.1501], dtype=v.dtype)  # relX thresholds ±0.15
    v[:, 66] = torch.tensor([-0.01, 0.1, 0.11, float("nan")], dtype=v.dtype)  # ground threshold 0.10
    b = bin_values(v)
    assert b[:, 0].tolist() == [0, 1, 16, 17]
    assert b[:, 4].tolist() == [0, 0, 1, 9]
    assert b[:, 22].tolist() == [0, 1, 1, 2]
    assert b[:, 66].tolist() == [0, 0, 1, 1]  # NaN lands in the last bin, like the official comparisons
    with pytest.raises(InputError, match="70 categories"):
        bin_values(torch.zeros(3, 69))


def test_empty_and_float64_inputs(walk_motion):
    empty = parse(np.zeros((0, 22, 3), np.float32))
    assert empty.multihot.shape == (0, 392) and empty.bins.shape == (0, 70)
    j64 = walk_motion.positions.astype(np.float64)
    pc64 = parse(j64)
    assert pc64.values.dtype == torch.float64
    assert parse(walk_motion.positions).values.dtype == torch.float32
    assert (pc64.bins != parse(walk_motion.positions).bins).float().mean() < 0.01  # only near thresholds


def test_parse_leaves_input_untouched(walk_motion):
    j = torch.from_numpy(walk_motion.positions.copy())
    before = j.clone()
    parse(j, convention="official", generator=torch.Generator().manual_seed(1))
    assert torch.equal(j, before)
