"""Training: one generic loop and what each model trains with.

* :mod:`pgr2m.training.loop` — the loop (progress, logs, curves, best/last checkpoints, resume, DDP)
* :mod:`pgr2m.training.tokenizer` — the tokenizer's losses, validation and runs
* :mod:`pgr2m.training.evaluator` — the text–motion matching evaluator's contrastive training
"""

__all__ = ["loop", "tokenizer", "evaluator"]
