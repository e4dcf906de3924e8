"""Where clean-up moves MM-Dist: one backend's generations scored as written, re-derived, and cleaned variants.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_cleanup_matching.py --evaluator runs/evaluator-small/best \
        --data /work/data-bn [--backend pgr2m|como] [--pairs 256] [--model default] [--channels]

An evenly spaced ``--pairs`` of the test split's text–motion pairs (``MatchingSamples``, seed 0), one generation
each (seed = its index), scored by the evaluator's mean text–motion distance (MM-Dist over these pairs; not the
paper protocol's batches and passes, so compare the rows with each other, not with ``eval generation``). Rows: the
features as the model wrote them; re-derived from the joints ``generate`` makes without clean-up; after the full
clean-up; and the clean-up without its low-pass, without its jitter floors, without moving the floor.

``--channels``: which channels the re-derivation changes the score by. The model's features cut to the
re-derived ones' T − 1 frames, and for each channel group (root yaw velocity, planar velocity, height, joint
positions, rotations, local velocities, contacts) MM-Dist of the re-derived features with that group taken from
the model's, of the model's with that group re-derived, and the groups' mean absolute difference; then per
joint the mean angle between the model's rotation and the re-derived one, and MM-Dist of the model's features
with that joint's rotation re-derived.

``--passes N``: instead, each variant scored by the paper protocol (``evaluate_generation``: the test split, batches
of 32, N passes, mean ± 95 % interval of FID, MM-Dist, Top-1) on the same generations (a pass's motions are made
once and reused by every variant): re-derived without clean-up, the full clean-up, the clean-up without any
smoothing (``cutoff_hz=0``: what is left is the foot locking), without moving the floor.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import torch


def main() -> None:
    """Print MM-Dist per variant."""
    from pgr2m.cleanup import CleanupConfig, cleanup_motion
    from pgr2m.data.dataset import MotionDataset
    from pgr2m.data.features import joints_to_features
    from pgr2m.evaluation.matching_samples import MatchingSamples
    from pgr2m.evaluation.protocol import model_generator
    from pgr2m.interop.loading import load_evaluator
    from pgr2m.motion import Motion
    from pgr2m.pipeline.generate import TextToMotionModel, decoded_joints

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--evaluator", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--backend", default="pgr2m", choices=["pgr2m", "como"])
    ap.add_argument("--pairs", type=int, default=256)
    ap.add_argument("--model", default="default")
    ap.add_argument("--channels", action="store_true", help="also the channel-group and per-joint rotation swaps")
    ap.add_argument("--passes", type=int, default=0, help="score the variants by the paper protocol, N passes")
    args = ap.parse_args()
    torch.set_num_threads(1)

    ev = load_evaluator(args.evaluator)
    samples = MatchingSamples(MotionDataset(args.data, "test", feature_dim=ev.config.feature_dim), seed=0)
    if args.passes > 0:
        protocol_rows(ev, samples, TextToMotionModel.load(args.model), args.backend, args.passes)
        return
    items = [samples[i] for i in range(0, len(samples), max(1, len(samples) // args.pairs))][: args.pairs]
    gen = model_generator(TextToMotionModel.load(args.model), args.backend, threads=1)
    feats: list[np.ndarray] = []
    for i in range(0, len(items), 32):
        batch = items[i : i + 32]
        feats += gen([x.text for x in batch], list(range(i, i + len(batch))))
    texts = ev.embed_texts([x.text for x in items], [x.tokens for x in items])

    def padded(f: np.ndarray) -> np.ndarray:
        return np.concatenate([f, f[-1:]]).astype(np.float32)            # (T − 1, F) → (T, F)

    base = CleanupConfig(measure=False)
    variants = {"full clean-up": base, "clean-up without the low-pass": replace(base, cutoff_hz=0.0),
                "clean-up without jitter floors": replace(base, jitter_floor_m=0.0, root_jitter_floor_m=0.0),
                "clean-up without moving the floor": replace(base, floor_to_zero=False)}
    joints = [decoded_joints(f) for f in feats]                          # as generate makes them (T, J, 3)
    red = [joints_to_features(j) for j in joints]                        # re-derived (T − 1, F)
    rows: dict[str, list[np.ndarray]] = {"as the model wrote them": feats,
                                         "re-derived, no clean-up": [padded(r) for r in red]}
    rows.update({k: [] for k in variants})
    for f, j in zip(feats, joints, strict=True):
        for name, cfg in variants.items():
            clean = cleanup_motion(Motion.from_joints(j, fps=20.0), cfg, contacts=f[:, -4:]).motion.positions
            rows[name].append(padded(joints_to_features(clean)))
    def mm_dist(fs: list[np.ndarray]) -> float:
        return float(np.linalg.norm(texts - ev.embed_motions(fs), axis=1).mean())

    print(f"{args.backend}, {len(items)} pairs of the test split, evaluator {args.evaluator}")
    for name, fs in rows.items():
        print(f"{name:36s} MM-Dist {mm_dist(fs):.3f}")
    if args.channels:
        channel_swaps(feats, red, mm_dist)


def protocol_rows(ev, samples, model, backend: str, passes: int) -> None:
    """Print FID, MM-Dist and Top-1 (mean ± 95 % interval over ``passes``) of each clean-up variant."""
    from pgr2m.cleanup import CleanupConfig, cleanup_motion
    from pgr2m.data.features import joints_to_features
    from pgr2m.evaluation.protocol import evaluate_generation, model_generator
    from pgr2m.motion import Motion
    from pgr2m.pipeline.generate import decoded_joints

    raw = model_generator(model, backend, threads=1)
    made: dict[tuple, list[np.ndarray]] = {}

    def generations(texts, seeds) -> list[np.ndarray]:
        key = (tuple(texts), tuple(seeds))
        if key not in made:
            made[key] = raw(texts, seeds)
        return made[key]

    base = CleanupConfig(measure=False)
    variants = {"re-derived, no clean-up": None, "full clean-up": base,
                "clean-up without smoothing": replace(base, cutoff_hz=0.0),
                "clean-up without moving the floor": replace(base, floor_to_zero=False)}
    print(f"{backend}, paper protocol, {passes} passes, evaluator {ev.source}")
    for name, cfg in variants.items():
        def scored(texts, seeds, cfg=cfg) -> list[np.ndarray]:
            out = []
            for f in generations(texts, seeds):
                j = decoded_joints(f)
                if cfg is not None:
                    j = cleanup_motion(Motion.from_joints(j, fps=20.0), cfg, contacts=f[:, -4:]).motion.positions
                g = joints_to_features(j)
                out.append(np.concatenate([g, g[-1:]]).astype(f.dtype))
            return out

        d = evaluate_generation(ev, samples, scored, repeats=passes, seed=0).as_dict()["generated"]
        cells = "  ".join(f"{k} {d[k]['mean']:.3f} ± {d[k]['ci95']:.3f}" for k in ("fid", "mm_dist", "top1"))
        print(f"{name:36s} {cells}")


def channel_swaps(feats: list[np.ndarray], rederived: list[np.ndarray], mm_dist) -> None:
    """Print the channel-group and per-joint rotation swaps between the model's and the re-derived features."""
    from pgr2m.data.features import feature_slices
    from pgr2m.geometry.skeleton import T2M

    red = [r.astype(np.float32) for r in rederived]                      # (T − 1, F) each
    raw = [f[: len(r)].astype(np.float32) for f, r in zip(feats, red, strict=True)]   # the model's, same frames
    print(f"\nchannel groups (model's cut to T − 1 frames: MM-Dist {mm_dist(raw):.3f}; re-derived {mm_dist(red):.3f})")
    print(f"{'group':24s} {'re-derived, this group the model’s':>36s} {'the model’s, this group re-derived':>36s} "
          f"{'mean |diff|':>12s}")
    sl = feature_slices(T2M.num_joints)
    groups = {"root yaw velocity": sl.root_yaw_velocity, "root planar velocity": sl.root_linear_velocity,
              "root height": sl.root_height, "joint positions (RIC)": sl.ric, "rotations (6D)": sl.rotations_6d,
              "local velocities": sl.local_velocity, "foot contacts": sl.contacts}

    def swapped(into: list[np.ndarray], src: list[np.ndarray], cut: slice) -> list[np.ndarray]:
        out = [x.copy() for x in into]
        for x, y in zip(out, src, strict=True):
            x[:, cut] = y[:, cut]
        return out

    for name, cut in groups.items():
        diff = float(np.mean([np.abs(x[:, cut] - y[:, cut]).mean() for x, y in zip(raw, red, strict=True)]))
        print(f"{name:24s} {mm_dist(swapped(red, raw, cut)):36.3f} {mm_dist(swapped(raw, red, cut)):36.3f} "
              f"{diff:12.4f}")
    print(f"\n{'joint':16s} {'mean angle (deg)':>17s} {'model’s with its rotation re-derived':>38s}")
    start = sl.rotations_6d.start
    for j, name in enumerate(T2M.joint_names[1:]):
        cut = slice(start + 6 * j, start + 6 * j + 6)
        angle = float(np.mean([_angle_deg(x[:, cut], y[:, cut]).mean() for x, y in zip(raw, red, strict=True)]))
        print(f"{name:16s} {angle:17.1f} {mm_dist(swapped(raw, red, cut)):38.3f}")


def _angle_deg(a6: np.ndarray, b6: np.ndarray) -> np.ndarray:
    """Angle (degrees) between two sequences of 6D rotations (T, 6) → (T,)."""
    from pgr2m.geometry.rotations import cont6d_to_matrix

    ra, rb = (cont6d_to_matrix(torch.from_numpy(x).double()).numpy() for x in (a6, b6))   # (T, 3, 3)
    cos = (np.einsum("tij,tij->t", ra, rb) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


if __name__ == "__main__":
    main()
