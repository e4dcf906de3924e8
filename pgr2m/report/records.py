"""The report's records: what :func:`pgr2m.report.build_report` reads the inputs into and the renderers read.

Frozen dataclasses, one per input or table row: :class:`Metric` (mean ± ci95), :class:`MethodRow` (a Table I row),
:class:`GenerationResults` (a generation JSON), :class:`TokenizerResult` (one run of a tokenizer JSON),
:class:`Curve` and :class:`TrainingRun` (a training run folder's logs), :class:`Report` (everything the page shows)
and :class:`ReportFiles` (what :func:`pgr2m.report.write_report` wrote); plus :data:`TABLE_COLUMNS`, Table I's
columns, shared by the Markdown table and the plots.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "Metric", "MethodRow", "GenerationResults", "TokenizerResult", "Curve", "TrainingRun", "Report",
    "ReportFiles", "TABLE_COLUMNS",
]

#: Table I's columns: (metric key, header, which way is better: "up", "down" or "real" = closer to Real motion)
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("top1", "Top-1 ↑", "up"), ("top2", "Top-2 ↑", "up"), ("top3", "Top-3 ↑", "up"), ("fid", "FID ↓", "down"),
    ("mm_dist", "MM-Dist ↓", "down"), ("diversity", "Diversity →", "real"), ("multimodality", "MModality ↑", "up"),
)


@dataclass(frozen=True)
class Metric:
    """Mean and half-width of the 95 % confidence interval over the passes."""

    mean: float
    ci95: float


@dataclass(frozen=True)
class MethodRow:
    """One row of Table I.

    ``family``: "como", "pgr2m" or None (unknown); ``reconstruction``: a tokenizer
    reconstruction rather than a generation; ``key``: the method's key in the generation JSON."""

    name: str
    key: str
    family: str | None
    reconstruction: bool
    metrics: dict[str, Metric]


@dataclass(frozen=True)
class GenerationResults:
    """A generation JSON: the Real-motion row and the method rows in table order.

    ``repeats`` passes of ``samples`` pairs each, and where they came from.
    """

    path: Path
    sha256: str
    real: MethodRow
    rows: tuple[MethodRow, ...]
    repeats: int
    samples: int
    data: str
    split: str
    evaluator: str
    model: str | None
    model_hash: str | None
    seed: int | None
    mm: bool
    protocol: dict[str, Any]
    # MultiModality taken from a separate, smaller run (``--mm-generation``): (path, sha256, passes, pairs/pass)
    mm_source: tuple[Path, str, int, int] | None = None
    # the JSON's "feet" block (pgr2m.evaluation.foot_eval): {"real" | backend: {"before": {...}, "after": {...}}}
    feet: dict[str, Any] | None = None


@dataclass(frozen=True)
class TokenizerResult:
    """One run of a tokenizer JSON.

    ``mpjpe_mm[s]``: MPJPE decoding with the first s residual stages;
    ``perplexity_stages``: per residual stage over the whole set (None for CoMo)."""

    label: str
    run: str
    backend: str
    num_stages: int
    clips: int
    frames: int
    mpjpe_mm: tuple[float, ...]
    recon_loss: float | None
    perplexity_stages: tuple[float, ...] | None
    perplexity_whole_set: float | None
    perplexity_per_clip: float | None
    orthogonality_categories: float
    orthogonality_codes: float | None
    split: str | None = None  # recorded by newer ``eval tokenizer --json`` files


@dataclass(frozen=True)
class Curve:
    """One logged column: (step, value) pairs in step order."""

    column: str
    steps: tuple[float, ...]
    values: tuple[float, ...]


@dataclass(frozen=True)
class TrainingRun:
    """A training run folder: its loss curves and what ``last/config.json`` says (None where not recorded)."""

    name: str
    folder: Path
    kind: str | None
    config_name: str | None
    step: int | None
    select: str | None
    best: float | None
    train: Curve
    val: Curve | None


@dataclass(frozen=True)
class Report:
    """Everything the report shows; :func:`render_markdown` and the ``plot_*`` functions only read it."""

    title: str
    generation: GenerationResults
    tokenizer_path: Path
    tokenizer_sha256: str
    tokenizers: tuple[TokenizerResult, ...]
    runs: tuple[TrainingRun, ...]
    commands: tuple[str, ...]
    notes: str | None


@dataclass(frozen=True)
class ReportFiles:
    """The files :func:`write_report` wrote (``training`` None without runs)."""

    markdown: Path
    generation: Path
    reconstruction: Path
    training: Path | None
