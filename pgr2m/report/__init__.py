"""The evaluation report: the paper's Table I on our data, as a committed Markdown page with PNG plots.

The inputs are what the other commands already write; this package only reads, tabulates and plots them
(reading and validating in :mod:`.readers`):

* a *generation* JSON from ``pgr2m eval generation --out`` (:func:`load_generation`): per method key
  (``reconstruction:RUN``, ``como``, ``pgr2m``) the metrics as mean ± 95 % CI over R passes, and the ground truth
  against itself (``real``);
* a *tokenizer* JSON from ``pgr2m eval tokenizer --json`` (:func:`load_tokenizer_eval`): per run MPJPE with
  0 … S residual stages, per-stage perplexity, orthogonality;
* training run folders (:func:`load_training_run`): ``train_log.csv`` / ``val_log.csv`` and ``last/config.json``.

:func:`build_report` (:mod:`.readers`) gathers them into a :class:`Report` (the records are in :mod:`.records`);
:func:`write_report` (:mod:`.write`) writes ``README.md`` (:func:`render_markdown`, :mod:`.markdown`) and the
plots ``generation.png``, ``reconstruction.png`` and (with runs) ``training.png`` (:mod:`.plots`) into a folder,
each atomically. Everything written is a function of the inputs only (no dates, no host names; PNGs without a
``Software`` stamp), so the same inputs give byte-identical files and a committed report diffs cleanly.

Table I's rows are Real motion, the tokenizer reconstructions (CoMo, then PGR²M), then the generations (CoMo,
then PGR²M); cells are ``mean ± ci95`` with 3 decimals (the mean alone when there was a single pass, where no
interval exists). Malformed inputs raise :class:`pgr2m.errors.InputError` naming the file and what was expected.
"""

from __future__ import annotations

from pgr2m.report.markdown import render_markdown
from pgr2m.report.plots import plot_generation, plot_reconstruction, plot_training
from pgr2m.report.readers import (
    build_report,
    load_generation,
    load_tokenizer_eval,
    load_training_run,
    with_multimodality,
)
from pgr2m.report.records import (
    TABLE_COLUMNS,
    Curve,
    GenerationResults,
    MethodRow,
    Metric,
    Report,
    ReportFiles,
    TokenizerResult,
    TrainingRun,
)
from pgr2m.report.write import write_report

__all__ = [
    "Metric", "MethodRow", "GenerationResults", "TokenizerResult", "Curve", "TrainingRun", "Report",
    "ReportFiles", "TABLE_COLUMNS", "load_generation", "load_tokenizer_eval", "load_training_run",
    "with_multimodality", "build_report", "render_markdown", "plot_generation", "plot_reconstruction",
    "plot_training", "write_report",
]
