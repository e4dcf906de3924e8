"""Interop with the official PGR²M code: its checkpoints and its evaluator, converted onto :mod:`pgr2m.model` and
:mod:`pgr2m.evaluation` (this package imports those; they never import it).

* :mod:`pgr2m.interop.official_tokenizer` — official tokenizer checkpoints → ``Tokenizer``
* :mod:`pgr2m.interop.official_evaluator` — the official text–motion matching evaluator
"""

__all__ = ["official_tokenizer", "official_evaluator"]
