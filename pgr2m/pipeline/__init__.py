"""From a trained model to motions: bundles, generation, editing.

* :mod:`pgr2m.pipeline.bundle` — the built-in default model and how a model argument names a folder
* :mod:`pgr2m.pipeline.text_to_motion` — ``TextToMotionModel``: the model's parts read from a run or a bundle,
  its precision and guidance checks
* :mod:`pgr2m.pipeline.generate` — ``generate`` (text → pose codes → residual codes → joints), both backends
  (PGR²M and the CoMo baseline)
* :mod:`pgr2m.pipeline.vocabulary` — what a model was trained on: nearest training captions, the known threshold
* :mod:`pgr2m.pipeline.vocab_build` — a vocabulary built from a training split, its threshold calibrated
* :mod:`pgr2m.pipeline.timeline` — a shot's timeline of prompts parsed (no torch: checked before any model loads)
* :mod:`pgr2m.pipeline.shots` — shots of any length from a timeline of prompts, one continuous motion
* :mod:`pgr2m.pipeline.edit` — editing a motion over a frame span (the source kept exactly outside it)
* :mod:`pgr2m.pipeline.instructions` — the rule vocabulary of editing instructions (no language model)
* :mod:`pgr2m.pipeline.pose_moves` — the instruction rules' pose moves (move the body, then re-parse)
* :mod:`pgr2m.pipeline.leg_moves` — the leg moves (crouch, one knee, feet apart / together), standing feet kept
* :mod:`pgr2m.pipeline.limbs` — limb primitives of the moves: facing and sides, a limb bent or reaching by IK
* :mod:`pgr2m.pipeline.label_moves` — ``--set`` labels made on the body
* :mod:`pgr2m.pipeline.locomotion` — instructions about the root's path and pace (turn, faster, slower, stop)
* :mod:`pgr2m.pipeline.continuation` — a motion the model made, continued past its last frame (for a faster pace)
* :mod:`pgr2m.pipeline.edit_carry` — an edit's locomotion moves carried past their span, and the frames each shows
* :mod:`pgr2m.pipeline.edit_codes` — an edit's codes: the source tokenized, its pose codes changed over the span
* :mod:`pgr2m.pipeline.edit_decoder` — PGR²M's decoded edit made on the source's own limbs
* :mod:`pgr2m.pipeline.edit_span` — the edited span blended into the source: weights, and the blend that keeps
  its seams within the motion's own speed
* :mod:`pgr2m.pipeline.edit_seams` — the seams' joint speeds, and the span's clean-up with the frames outside it kept
* :mod:`pgr2m.pipeline.edit_feet` — a standing foot kept through an edit's blends
* :mod:`pgr2m.pipeline.edit_effects` — what each asked change reached, and what else moved
* :mod:`pgr2m.pipeline.edit_checks` — what the span looks like as a whole: a snap, both feet off the floor, a stop
  held mid-stride
* :mod:`pgr2m.pipeline.edit_report` — the edit's report
"""

__all__ = ["bundle", "text_to_motion", "generate", "vocabulary", "vocab_build", "timeline", "shots", "edit",
           "instructions", "pose_moves", "leg_moves", "limbs", "label_moves", "locomotion", "continuation",
           "edit_carry", "edit_codes", "edit_decoder", "edit_span", "edit_seams", "edit_feet", "edit_effects",
           "edit_checks", "edit_report"]
