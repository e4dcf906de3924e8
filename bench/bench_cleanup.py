"""Motion clean-up: speed on one core, and foot measures before / after on generated and real motions.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_cleanup.py [--model default] [--prompts 15] [--seeds 5] [--seconds 4]
        [--real 75] [--data /work/data-bn] [--cache /tmp/bench_cleanup.npz] [--json out.json] [--plain-low-pass]
        [--stretch-legs]

Generated: ``--model`` (the built-in default model unless given; the cache is keyed on its weights), ``--prompts`` prompts from its own vocabulary (below), seeds 0…, both
backends (PGR²M and CoMo), ``--seconds`` long, decoded exactly as ``generate`` does (joints, rigid bones, realised
on the rig) but
without the clean-up, which the bench then runs with the model's own contact features. Real: ``--real`` clips
of the imported Bandai Namco data (``new_joints`` of the test split, every k-th clip by name), the middle ``--seconds`` of each;
their floor is their lowest foot (y = 0 in the HumanML3D layout). Measures: :mod:`pgr2m.evaluation.foot_metrics`
(feet = ankles and toes, contact = within 5 cm of the floor). Speed: frames per second of this process's CPU
time (the machine is shared) of ``cleanup_motion`` over all generated motions on one thread, best of 3 passes,
as ``generate`` runs it and with the report's before/after measures. *Motion kept* (in-place clips; each
joint relative to the root's horizontal place): the RMS of the part slower than 2 Hz, of the 2–5 Hz part of the
hands (wrists, elbows) and of the trunk, and each joint's spread over the clip (standard deviation), after
clean-up as a fraction of before. ``--plain-low-pass`` runs the stage without its small-detail floors (the
low-pass alone, as before they were added) for comparison. *Knee pops*: per clip, the knees' peak acceleration
after clean-up over before (median and max over the clips, and how many clips it doubled; also for any joint, its
peak before taken as at least 2 m/s²), and the most the body was
lowered for a held leg to reach (max over the clips). ``--stretch-legs`` runs the stage as before a model's held
legs were kept within their own stretch, deep holds let go and fast crossings between holds widened
(``soft_reach=None, max_lower_m=inf, crossing_margin=None``).

Targets (issue 15): skating ≤ 2× real mocap in place and in locomotion; no frame with a foot > 1 cm below the
floor; jitter ≤ real + 10 %; ≥ 2,000 frames/s on one core.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

PROMPTS = [
    "a person walks forward", "a person runs forward", "a person walks backward", "a person walks and turns left",
    "a person waves the right hand", "a person waves both hands", "a person raises the left hand",
    "a person raises both hands", "a person bows", "a person waves goodbye",
    "a person shows someone the way with a hand", "a person waves bye bye",
    "a person walks forward like an elderly person", "a person walks forward looking exhausted",
    "a person walks forward energetically", "a person dashes forward", "a person walks to the left",
]

ROWS = [
    ("skating, in place, mean (m/s)", "skating_in_place_mean_mps", 1.0, "{:.3f}"),
    ("skating, locomotion, median (m/s)", "skating_locomotion_median_mps", 1.0, "{:.3f}"),
    ("frames with a foot below the floor (%)", "penetration_frames", 100.0, "{:.1f}"),
    ("frames with a foot > 1 cm below (%)", "deep_penetration_frames", 100.0, "{:.1f}"),
    ("deepest penetration per clip, mean (cm)", "penetration_clip_mean_m", 100.0, "{:.2f}"),
    ("deepest penetration per clip, max (cm)", "penetration_clip_max_m", 100.0, "{:.2f}"),
    ("frames floating > 5 cm (%)", "floating_frames", 100.0, "{:.1f}"),
    ("jitter, in place (m/s²)", "jitter_in_place_mps2", 1.0, "{:.2f}"),
    ("jitter, all (m/s²)", "jitter_mps2", 1.0, "{:.2f}"),
]


def generated(args) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """{backend: [(joints (T, 22, 3), contact features (T, 4)), …]} — cached in ``--cache``."""
    cache = Path(args.cache) if args.cache else None
    from pgr2m.pipeline.bundle import resolve_model_arg
    from pgr2m.pipeline.generate import (
        MODEL_STRIDE,
        TextToMotionModel,
        decode_features,
        decoded_joints,
        generate_codes,
    )

    model = TextToMotionModel.load(resolve_model_arg(args.model))
    key = f"{model.model_hash}-{args.prompts}-{args.seeds}-{args.seconds}-realised"
    if cache and cache.exists():
        z = np.load(cache, allow_pickle=False)
        if str(z["key"]) == key:
            return {b: [(z[f"{b}_j{i}"], z[f"{b}_c{i}"]) for i in range(int(z[f"{b}_n"]))] for b in ("pgr2m", "como")}
    tokens = round(args.seconds * model.fps / MODEL_STRIDE)
    out: dict[str, list] = {}
    for backend in ("pgr2m", "como"):
        out[backend] = []
        for text in PROMPTS[: args.prompts]:
            codes = generate_codes(model, [text] * args.seeds, list(range(args.seeds)), backend=backend,
                                   tokens=tokens)
            for row in range(args.seeds):
                tl = int(codes.lengths[row])
                res = None if codes.residual is None else codes.residual[row, :, :tl]
                feats = decode_features(model, codes.pose[row, :tl], res, backend)
                out[backend].append((decoded_joints(feats), feats[:, -4:].astype(np.float32)))
        print(f"generated {len(out[backend])} {backend} motions", file=sys.stderr)
    if cache:
        arrays = {"key": np.array(key)}
        for b, items in out.items():
            arrays[f"{b}_n"] = np.array(len(items))
            for i, (j, c) in enumerate(items):
                arrays[f"{b}_j{i}"], arrays[f"{b}_c{i}"] = j, c
        np.savez_compressed(cache, **arrays)
    return out


def real_clips(args) -> list[np.ndarray]:
    folder = Path(args.data) / "new_joints"
    split = Path(args.data) / "test.txt"
    if split.exists():
        files = sorted(folder / f"{n.strip()}.npy" for n in split.read_text().splitlines() if n.strip())
        files = [f for f in files if f.exists()]
    else:
        files = sorted(folder.glob("*.npy"))
    if not files:
        print(f"no real clips under {folder}; the real column is left out", file=sys.stderr)
        return []
    step = max(1, len(files) // args.real)
    clips, n = [], round(args.seconds * 20)
    for f in files[::step][: args.real]:
        j = np.load(f).astype(np.float32)
        if j.shape[0] > n:
            a = (j.shape[0] - n) // 2
            j = j[a: a + n]
        clips.append(j)
    return clips


HANDS, TRUNK = [18, 19, 20, 21], [0, 3, 6, 9, 12, 15]


def kept_motion(before: np.ndarray, after: np.ndarray) -> dict[str, tuple[float, float]]:
    """{measure: (after, before)} sums of squares whose ratio says how much intended motion is kept."""
    from pgr2m.cleanup.smoothing import low_pass

    def rel(p):
        q = p.astype(np.float64).copy()
        q[..., [0, 2]] -= q[:, :1, [0, 2]]
        return q

    out = {}
    for key, p in (("after", rel(after)), ("before", rel(before))):
        slow = low_pass(p, 20.0, 2.0)
        band = low_pass(p, 20.0, 5.0) - slow
        out[key] = {"slow": ((slow - p.mean(0)) ** 2).sum(-1).mean(), "hands_2_5hz": (band[:, HANDS] ** 2).sum(-1).mean(),
                    "trunk_2_5hz": (band[:, TRUNK] ** 2).sum(-1).mean(),
                    "spread": np.linalg.norm(p.std(0), axis=-1).mean() ** 2}
    return {k: (out["after"][k], out["before"][k]) for k in out["after"]}


KNEES = [4, 5]   # T2M left, right knee


def peak_accelerations(joints: np.ndarray) -> np.ndarray:
    """(J,) each joint's peak acceleration (m/s², at 20 fps) over a clip (T, J, 3)."""
    j = np.asarray(joints, dtype=np.float64)
    return np.linalg.norm(j[2:] - 2 * j[1:-1] + j[:-2], axis=-1).max(axis=0) * 400.0


def knee_peak(joints: np.ndarray) -> float:
    """The knees' peak acceleration (m/s², at 20 fps) over a clip (T, 22, 3)."""
    return float(peak_accelerations(joints)[KNEES].max())


def joint_peak_ratio(before: np.ndarray, after: np.ndarray, floor_mps2: float = 2.0) -> float:
    """The largest ratio over joints of the peak acceleration after to before (before taken as at least 2 m/s²)."""
    return float((peak_accelerations(after) / np.maximum(peak_accelerations(before), floor_mps2)).max())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default="default", help="model bundle or run (default: the built-in model)")
    ap.add_argument("--prompts", type=int, default=15)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--real", type=int, default=75)
    ap.add_argument("--data", default="/work/data-bn")
    ap.add_argument("--cache", default="/tmp/bench_cleanup.npz")
    ap.add_argument("--json", help="also write the table as JSON")
    ap.add_argument("--plain-low-pass", action="store_true", help="no small-detail floors (the low-pass alone)")
    ap.add_argument("--stretch-legs", action="store_true",
                    help="a model's held legs stretched to full length, no hold let go, crossings as the fades make "
                         "them (the stage before 2026-12-25)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)
    from dataclasses import replace

    from pgr2m.cleanup import CleanupConfig, cleanup_motion
    from pgr2m.evaluation.foot_metrics import measure_feet, summarise_feet
    from pgr2m.motion import Motion
    from pgr2m.pipeline.generate import DEFAULT_CLEANUP

    plain = {"jitter_floor_m": 0.0, "root_jitter_floor_m": 0.0} if args.plain_low_pass else {}
    if args.stretch_legs:
        plain.update(soft_reach=None, max_lower_m=float("inf"), crossing_margin=None)
    config, fast = replace(CleanupConfig(), **plain), replace(DEFAULT_CLEANUP, **plain)
    gen = generated(args)
    groups = {"real": [(j, None) for j in real_clips(args)], "como": gen["como"], "pgr2m": gen["pgr2m"]}
    table: dict[str, dict[str, dict[str, float]]] = {}
    changed: dict[str, float] = {}
    nocontact: dict[str, int] = {}
    knee_pops: dict[str, dict[str, float]] = {}
    kept: dict[str, dict[str, float]] = {}
    for name, items in groups.items():
        if not items:
            continue
        before, after, moved, none, sums, pops, lowered, any_pops = [], [], [], 0, [], [], [], []
        for joints, contacts in items:
            m = Motion.from_joints(joints, fps=20.0)
            res = cleanup_motion(m, config, contacts=contacts)
            before.append(measure_feet(joints, 20.0))
            after.append(measure_feet(res.motion.positions, 20.0))
            moved.append(res.report.changed_mean_m)
            pops.append(knee_peak(res.motion.positions) / max(knee_peak(joints), 1e-9))
            any_pops.append(joint_peak_ratio(joints, res.motion.positions))
            lowered.append(res.report.body_lowered_max_m)
            none += not res.report.found_contact
            if not before[-1].locomotion:
                sums.append(kept_motion(joints, res.motion.positions))
        table[name] = {"before": summarise_feet(before), "after": summarise_feet(after)}
        changed[name] = float(np.mean(moved))
        nocontact[name] = none
        knee_pops[name] = {"median": float(np.median(pops)), "max": float(np.max(pops)),
                           "doubled": int(np.sum(np.array(pops) > 2.0)), "lowered_max_m": float(np.max(lowered)),
                           "any_joint_doubled": int(np.sum(np.array(any_pops) > 2.0))}
        kept[name] = ({k: float(np.sqrt(sum(s[k][0] for s in sums) / sum(s[k][1] for s in sums))) for k in sums[0]}
                      if sums else {})                        # a small run may have no in-place clip

    cols = [(g, w) for g in ("real", "como", "pgr2m") if g in table for w in ("before", "after")]
    head = "| measure | " + " | ".join(f"{g} {w}" for g, w in cols) + " |"
    print(head)
    print("|" + " --- |" * (len(cols) + 1))
    for label, key, mul, fmt in ROWS:
        print(f"| {label} | " + " | ".join(fmt.format(table[g][w][key] * mul) for g, w in cols) + " |")
    print("| joints moved by clean-up, mean (cm) | " + " | ".join(
        ("" if w == "before" else f"{100 * changed[g]:.2f}") for g, w in cols) + " |")
    for key, label in (("slow", "motion kept, in place: part under 2 Hz (%)"),
                       ("hands_2_5hz", "motion kept, in place: hands' 2–5 Hz part (%)"),
                       ("trunk_2_5hz", "motion kept, in place: trunk's 2–5 Hz part (%)"),
                       ("spread", "motion kept, in place: joints' spread over the clip (%)")):
        print(f"| {label} | " + " | ".join(("" if w == "before" else f"{100 * kept[g][key]:.1f}" if key in kept[g]
                                            else "–") for g, w in cols) + " |")
    print("| knees' peak acceleration after / before, median; max (ratio) | " + " | ".join(
        ("" if w == "before" else f"{knee_pops[g]['median']:.2f}; {knee_pops[g]['max']:.2f}") for g, w in cols) + " |")
    print("| clips whose knees' peak acceleration the clean-up doubled | " + " | ".join(
        ("" if w == "before" else str(knee_pops[g]["doubled"])) for g, w in cols) + " |")
    print("| clips with any joint's peak acceleration doubled (over 2 m/s²) | " + " | ".join(
        ("" if w == "before" else str(knee_pops[g]["any_joint_doubled"])) for g, w in cols) + " |")
    print("| body lowered for a held leg, max over the clips (cm) | " + " | ".join(
        ("" if w == "before" else f"{100 * knee_pops[g]['lowered_max_m']:.1f}") for g, w in cols) + " |")
    print("clips per group: " + ", ".join(f"{g} {table[g]['before']['clips']} "
                                          f"({table[g]['before']['clips_in_place']} in place, "
                                          f"{nocontact[g]} without contact)" for g in table))

    motions = [(Motion.from_joints(j, fps=20.0), c) for j, c in gen["pgr2m"] + gen["como"]]
    frames = sum(m.num_frames for m, _ in motions)
    speeds = {}
    for label, cfg in (("as generate runs it (no report measures)", fast),
                       ("with the report's measures (pgr2m cleanup)", config)):
        times = []
        for _ in range(3):
            t0 = time.process_time()
            for m, c in motions:
                cleanup_motion(m, cfg, contacts=c)
            times.append(time.process_time() - t0)
        speeds[label] = frames / min(times)
        print(f"speed, {label}: {speeds[label]:,.0f} frames/s of CPU time on one thread ({len(motions)} motions, "
              f"{frames} frames; best of 3 passes)")
    fps = speeds["as generate runs it (no report measures)"]
    if args.json:
        Path(args.json).write_text(json.dumps({"table": table, "changed_mean_m": changed, "kept_in_place": kept,
                                               "knee_pops": knee_pops, "frames_per_s": fps},
                                              indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
