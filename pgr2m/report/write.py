"""Writing the report folder, each file atomically.

:func:`write_report` puts ``README.md`` (:mod:`.markdown`) and the plots
``generation.png``, ``reconstruction.png`` and, with runs, ``training.png`` (:mod:`.plots`) into a folder, each
file atomically.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from pgr2m.errors import InputError
from pgr2m.files import write_text_atomic
from pgr2m.report.markdown import render_markdown
from pgr2m.report.plots import plot_generation, plot_reconstruction, plot_training
from pgr2m.report.records import Report, ReportFiles

__all__ = ["write_report"]

log = logging.getLogger(__name__)


def write_report(report: Report, out: str | os.PathLike) -> ReportFiles:
    """Write ``README.md`` and the plots into ``out`` (created if needed), each file atomically."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; expected an output folder for the report")
    out.mkdir(parents=True, exist_ok=True)
    gen_png = plot_generation(report.generation, out / "generation.png")
    rec_png = plot_reconstruction(report.tokenizers, out / "reconstruction.png")
    train_png = plot_training(report.runs, out / "training.png") if report.runs else None
    md = write_text_atomic(out / "README.md", render_markdown(report) + "\n")
    log.info("wrote the report %s with %d plot(s)", md, 2 + (train_png is not None))
    return ReportFiles(md, gen_png, rec_png, train_png)
