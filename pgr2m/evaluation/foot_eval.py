"""Foot and floor measures inside ``pgr2m eval generation``: real / CoMo / PGR²M, before and after clean-up.

:class:`FootTally` wraps a generation :data:`~pgr2m.evaluation.protocol.Generator` (texts, seeds → raw features):
the first ``limit`` motions it makes are turned into joints as ``generate`` makes them (recovered, rigid bones,
realised on the rig) and measured (:mod:`pgr2m.evaluation.foot_metrics`) before and after
:func:`pgr2m.cleanup.cleanup_motion` (told the model's foot-contact features). With ``apply`` the generator
hands the evaluator the cleaned motions' features (``joints_to_features``), so that the matching metrics are
those of what users get; otherwise its features pass through unchanged. ``rederive`` is the control for
``apply``: the same re-derived features, from the joints before clean-up (the evaluator reads all 263
channels, and the model's own rotation / velocity / contact channels are not derived from its positions, so
re-deriving them changes the score by itself). :func:`real_feet` measures the split's
own clips the same way. :func:`feet_block` is the JSON block (``"feet"``) of the generation report.

Shapes: T frames, F features, J joints.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pgr2m.evaluation.foot_metrics import FootMeasures, measure_feet, summarise_feet

__all__ = ["FootTally", "real_feet", "feet_block"]

FPS = 20.0


class FootTally:
    """Measures the motions a generator makes (the first ``limit``).

    ``apply``: evaluate the cleaned motions; ``rederive``: evaluate the features re-derived from the joints without
    clean-up (``apply``'s control)."""

    def __init__(self, generator, limit: int = 256, apply: bool = False, rederive: bool = False) -> None:
        self.generator = generator
        self.limit = int(limit)
        self.apply = bool(apply)
        self.rederive = bool(rederive) and not self.apply
        self.before: list[FootMeasures] = []
        self.after: list[FootMeasures] = []

    def __call__(self, texts: Sequence[str], seeds: Sequence[int]) -> list[np.ndarray]:
        """Generate, measure the feet before and after clean-up, and return the features to score."""
        from pgr2m.cleanup import CleanupConfig, cleanup_motion
        from pgr2m.data.features import joints_to_features
        from pgr2m.motion import Motion
        from pgr2m.pipeline.generate import decoded_joints

        out = []
        for feats in self.generator(texts, seeds):
            measure = len(self.before) < self.limit
            if not (measure or self.apply or self.rederive) or feats.shape[0] < 4:
                out.append(feats)
                continue
            joints = decoded_joints(feats)
            clean = cleanup_motion(Motion.from_joints(joints, fps=FPS), CleanupConfig(measure=False),
                                   contacts=feats[:, -4:]).motion.positions
            if measure:
                self.before.append(measure_feet(joints, FPS))
                self.after.append(measure_feet(clean, FPS))
            if self.apply or self.rederive:
                f = joints_to_features(clean if self.apply else joints)     # (T − 1, F)
                out.append(np.concatenate([f, f[-1:]], axis=0).astype(feats.dtype))
            else:
                out.append(feats)
        return out

    def summary(self) -> dict:
        """Return the group measures before and after clean-up ({} when nothing was measured)."""
        if not self.before:
            return {}
        return {"before": summarise_feet(self.before), "after": summarise_feet(self.after)}


def real_feet(data, limit: int = 256) -> dict:
    """Measure the split's own clips before and after clean-up, the first ``limit`` by name.

    The split is a :class:`pgr2m.data.dataset.MotionDataset`; the clips are measured (their floor: y = 0,
    the lowest foot, by the HumanML3D layout)."""
    from pgr2m.cleanup import CleanupConfig, cleanup_motion
    from pgr2m.motion import Motion

    before, after = [], []
    for name in sorted(data.names)[:limit]:
        joints = np.asarray(data.joints(name), dtype=np.float32)
        if joints.shape[0] < 4:
            continue
        before.append(measure_feet(joints, FPS))
        after.append(measure_feet(cleanup_motion(Motion.from_joints(joints, fps=FPS),
                                                 CleanupConfig(measure=False)).motion.positions, FPS))
    if not before:
        return {}
    return {"before": summarise_feet(before), "after": summarise_feet(after)}


def feet_block(real: dict, methods: dict[str, dict], applied: bool, limit: int) -> dict:
    """Build the ``"feet"`` JSON block: per key (``real``, backends) ``{"before": {...}, "after": {...}}``."""
    return {"clips": limit, "matching_metrics_after_cleanup": bool(applied), "real": real, **methods}
