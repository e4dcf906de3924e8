"""A tiny HumanML3D-layout dataset of procedural clips, shared by the CLI, training and torch-free tests."""

from __future__ import annotations

import numpy as np

from pgr2m.data.features import features_to_joints, joints_to_features
from pgr2m.data.procedural import squat, walk, wave


def write_clips(root, clips: dict, train: list[str], val: list[str] | None = None):
    """Write ``clips`` {name: (Motion, caption)} as a HumanML3D-layout folder with these train/val splits.

    Features, joints recovered from them, one caption line each, and the mean/std of all clips' features (std
    floored by 0.05); ``val`` defaults to the first train clip.
    """
    for sub in ("new_joint_vecs", "new_joints", "texts", "meta"):
        (root / sub).mkdir(parents=True)
    feats = []
    for name, (motion, text) in clips.items():
        f = joints_to_features(motion.positions)
        feats.append(f)
        np.save(root / "new_joint_vecs" / f"{name}.npy", f.astype(np.float32))
        np.save(root / "new_joints" / f"{name}.npy", features_to_joints(f))
        (root / "texts" / f"{name}.txt").write_text(f"{text}#{text}#0.0#0.0\n")
    data = np.concatenate(feats)
    np.save(root / "meta" / "mean.npy", data.mean(0).astype(np.float32))
    np.save(root / "meta" / "std.npy", (data.std(0) + 0.05).astype(np.float32))
    (root / "train.txt").write_text("\n".join(train) + "\n")
    (root / "val.txt").write_text("\n".join(val or train[:1]) + "\n")
    return root


def write_dataset(root):
    """A HumanML3D-layout folder of procedural clips, 41–47 frames (fits the tiny models' 12 tokens)."""
    clips = {"walk": (walk(seconds=2.2), "a person walks forward"),
             "wave": (wave(seconds=2.3, side="right"), "a person waves the right hand"),
             "squat": (squat(seconds=2.1), "a person squats down")}
    return write_clips(root, clips, ["walk", "wave", "squat"], val=["wave"])
