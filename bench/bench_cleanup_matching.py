"""Where clean-up moves MM-Dist: one backend's generations scored as written, re-derived, and cleaned variants.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_cleanup_matching.py --evaluator runs/evaluator-small/best \
        --data /work/data-bn [--backend pgr2m|como] [--pairs 256] [--model default]

An evenly spaced ``--pairs`` of the test split's text–motion pairs (``MatchingSamples``, seed 0), one generation
each (seed = its index), scored by the evaluator's mean text–motion distance (MM-Dist over these pairs; not the
paper protocol's batches and passes, so compare the rows with each other, not with ``eval generation``). Rows: the
features as the model wrote them; re-derived from the joints ``generate`` makes without clean-up; after the full
clean-up; and the clean-up without its low-pass, without its jitter floors, without moving the floor.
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
    from pgr2m.data.features import features_to_joints, joints_to_features, rigid_bones
    from pgr2m.evaluation.evaluator import MatchingSamples
    from pgr2m.evaluation.protocol import model_generator
    from pgr2m.geometry.realise import realise
    from pgr2m.interop.loading import load_evaluator
    from pgr2m.motion import Motion
    from pgr2m.pipeline.generate import TextToMotionModel

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--evaluator", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--backend", default="pgr2m", choices=["pgr2m", "como"])
    ap.add_argument("--pairs", type=int, default=256)
    ap.add_argument("--model", default="default")
    args = ap.parse_args()
    torch.set_num_threads(1)

    ev = load_evaluator(args.evaluator)
    samples = MatchingSamples(MotionDataset(args.data, "test", feature_dim=ev.config.feature_dim), seed=0)
    items = [samples[i] for i in range(0, len(samples), max(1, len(samples) // args.pairs))][: args.pairs]
    gen = model_generator(TextToMotionModel.load(args.model), args.backend, threads=1)
    feats: list[np.ndarray] = []
    for i in range(0, len(items), 32):
        batch = items[i : i + 32]
        feats += gen([x.text for x in batch], list(range(i, i + len(batch))))
    texts = ev.embed_texts([x.text for x in items], [x.tokens for x in items])

    def rederive(joints: np.ndarray) -> np.ndarray:
        f = joints_to_features(joints)                                   # (T − 1, F)
        return np.concatenate([f, f[-1:]]).astype(np.float32)

    base = CleanupConfig(measure=False)
    variants = {"full clean-up": base, "clean-up without the low-pass": replace(base, cutoff_hz=0.0),
                "clean-up without jitter floors": replace(base, jitter_floor_m=0.0, root_jitter_floor_m=0.0),
                "clean-up without moving the floor": replace(base, floor_to_zero=False)}
    rows: dict[str, list[np.ndarray]] = {"as the model wrote them": feats, "re-derived, no clean-up": []}
    rows.update({k: [] for k in variants})
    for f in feats:
        joints = realise(rigid_bones(features_to_joints(f)))          # as generate makes them (T, J, 3)
        rows["re-derived, no clean-up"].append(rederive(joints))
        for name, cfg in variants.items():
            clean = cleanup_motion(Motion.from_joints(joints, fps=20.0), cfg, contacts=f[:, -4:]).motion.positions
            rows[name].append(rederive(clean))
    print(f"{args.backend}, {len(items)} pairs of the test split, evaluator {args.evaluator}")
    for name, fs in rows.items():
        dist = float(np.linalg.norm(texts - ev.embed_motions(fs), axis=1).mean())
        print(f"{name:36s} MM-Dist {dist:.3f}")


if __name__ == "__main__":
    main()
