"""Interop with the official PGR²M code: its checkpoints and its evaluator, converted onto our modules.

The targets are :mod:`pgr2m.model` and :mod:`pgr2m.evaluation`; this package imports those, they never import it.

* :mod:`pgr2m.interop.loading` — ``load_tokenizer`` / ``load_evaluator``: a pgr2m checkpoint or the official files
* :mod:`pgr2m.interop.official_tokenizer` — official tokenizer checkpoints → ``Tokenizer``
* :mod:`pgr2m.interop.official_evaluator` — the official text–motion matching evaluator
* :mod:`pgr2m.interop.official_transformers` — official Base / Refine Transformer state dicts → ours
"""

__all__ = ["loading", "official_tokenizer", "official_evaluator", "official_transformers"]
