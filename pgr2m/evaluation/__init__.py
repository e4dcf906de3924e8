"""Evaluation: the matching evaluator, the metrics and the paper's protocol.

* :mod:`pgr2m.evaluation.evaluator` — the text–motion matching evaluator network
* :mod:`pgr2m.evaluation.glove` — its GloVe text front end (word vectors and part-of-speech one-hots)
* :mod:`pgr2m.evaluation.matching_samples` — its (caption, motion) pairs, cut by the evaluation loader's rules
* :mod:`pgr2m.evaluation.metrics` — FID, R-precision, MM-Dist, diversity, MultiModality
* :mod:`pgr2m.evaluation.protocol` — the evaluation protocol (batches of 32, passes with 95 % CIs)
* :mod:`pgr2m.evaluation.foot_metrics` — foot skating, floor penetration, floating, jitter of joint positions
* :mod:`pgr2m.evaluation.foot_eval` — those measures inside the generation evaluation, before / after clean-up
"""

__all__ = ["evaluator", "glove", "matching_samples", "metrics", "protocol", "foot_metrics", "foot_eval"]
