"""Training: one generic loop and what each model trains with.

* :mod:`pgr2m.training.loop` — the loop (progress, best/last checkpoints, resume, DDP)
* :mod:`pgr2m.training.train_logs` — a run's logs and curves (CSV, JSON lines, PNG)
* :mod:`pgr2m.training.tokenizer` — the tokenizer's losses, validation and runs
* :mod:`pgr2m.training.transformers` — the Base and Refine Transformers' training on a HumanML3D-layout folder
* :mod:`pgr2m.training.transformer_samples` — their samples (text, pose codes, residual codes) and how they are drawn
* :mod:`pgr2m.training.evaluator` — the text–motion matching evaluator's contrastive training
"""

__all__ = ["loop", "train_logs", "tokenizer", "transformers", "transformer_samples", "evaluator"]
