"""From a trained model to motions: bundles, generation, editing.

* :mod:`pgr2m.pipeline.bundle` — the built-in default model and how a model argument names a folder
* :mod:`pgr2m.pipeline.generate` — ``TextToMotionModel`` and ``generate`` (text → pose codes → residual codes →
  joints), both backends (PGR²M and the CoMo baseline)
* :mod:`pgr2m.pipeline.vocabulary` — what a model was trained on: nearest training captions, the known threshold
* :mod:`pgr2m.pipeline.shots` — shots of any length from a timeline of prompts, one continuous motion
* :mod:`pgr2m.pipeline.edit` — pose-code editing of a motion over a frame span
* :mod:`pgr2m.pipeline.pose_moves` — the instruction rules' pose moves (move the body, then re-parse)
"""

__all__ = ["bundle", "generate", "vocabulary", "shots", "edit", "pose_moves"]
