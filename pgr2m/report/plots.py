"""The report's PNG plots, byte-identical for the same inputs.

Matplotlib is imported lazily, on the first plot: :func:`plot_generation` (Table I
metrics as bars with 95 % CI error bars), :func:`plot_reconstruction` (MPJPE against residual stages) and
:func:`plot_training` (loss curves per run). Each PNG is written atomically at a fixed DPI and without a
``Software`` stamp, so the same inputs give byte-identical files.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

from pgr2m.errors import InputError, require
from pgr2m.files import atomic_path
from pgr2m.report.records import TABLE_COLUMNS, GenerationResults, MethodRow, TokenizerResult, TrainingRun

__all__ = ["plot_generation", "plot_reconstruction", "plot_training"]

_PLOT_TITLES = {"top1": "R-precision Top-1 ↑", "top2": "R-precision Top-2 ↑", "top3": "R-precision Top-3 ↑",
                "fid": "FID ↓", "mm_dist": "MM-Dist ↓", "diversity": "Diversity → (closer to real)",
                "multimodality": "MultiModality ↑"}
_COLOURS = {"como": "#d9822b", "pgr2m": "#2b6cb0", None: "#777777"}
_LIGHT = {"como": "#f3c99b", "pgr2m": "#a9c6ea", None: "#cccccc"}
_EXTRA_COLOURS = ("#2f855a", "#6b46c1", "#b83280", "#975a16")  # further runs of one backend
_DPI = 100


def _figure(width_in: float, height_in: float):
    require("matplotlib", "render", "the report's plots")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=_DPI, metadata={"Software": None})
    return Path(path)


def plot_generation(gen: GenerationResults, path: str | os.PathLike) -> Path:
    """Bars per method and metric with the 95 % CI as error bars; Real motion as a dashed line."""
    keys = [k for k, _, _ in TABLE_COLUMNS if any(k in r.metrics for r in gen.rows)]
    if not keys:
        raise InputError(f"{gen.path}: no Table I metric to plot")
    cols = 3 if len(keys) <= 6 else 4
    nrows = math.ceil(len(keys) / cols)
    fig = _figure(3.4 * cols, 2.9 * nrows + 0.6)
    axes = fig.subplots(nrows, cols, squeeze=False)
    methods = list(gen.rows)
    x = list(range(len(methods)))
    for ax, key in zip(axes.flat, keys, strict=False):
        means = [r.metrics[key].mean if key in r.metrics else math.nan for r in methods]
        cis = [r.metrics[key].ci95 if key in r.metrics and gen.repeats > 1 and not math.isnan(r.metrics[key].ci95)
               else 0.0 for r in methods]
        colours = [(_LIGHT if r.reconstruction else _COLOURS)[r.family] for r in methods]
        ax.bar(x, means, color=colours, edgecolor=[_COLOURS[r.family] for r in methods], linewidth=1.0,
               yerr=cis if gen.repeats > 1 else None, capsize=4, error_kw={"elinewidth": 1.0, "ecolor": "black"})
        finite = [m + c for m, c in zip(means, cis, strict=True) if math.isfinite(m)]
        top = max(finite + [0.0])
        title = _PLOT_TITLES[key]
        real = gen.real.metrics.get(key)
        if real is not None:
            ax.axhline(real.mean, color="black", linestyle="--", linewidth=1.0, zorder=3)
            top = max(top, real.mean)
            title += f"\nReal motion {real.mean:.3f}"
        for xi, m, row in zip(x, means, methods, strict=True):  # inside the bar's foot: clear of lines
            if math.isfinite(m):
                ax.text(xi, 0.03 * top, f"{m:.3f}", ha="center", va="bottom", fontsize=7,
                        color="black" if row.reconstruction or row.family is None else "white")
            else:
                ax.text(xi, 0.03 * top, "n/a", ha="center", va="bottom", fontsize=7, color="#777777")
        ax.set_ylim(0, top * 1.15 if top > 0 else 1)
        ax.set_title(title, fontsize=9)
        ax.set_xticks(x)
        ax.set_xticklabels([_short_name(r) for r in methods], fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
        ax.set_xlim(-0.6, len(methods) - 0.4)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    ci = f"error bars: 95 % CI over {gen.repeats} passes" if gen.repeats > 1 else "a single pass: no CI"
    fig.suptitle(f"Table I metrics on the {gen.split} split ({ci}); dashed line: Real motion; "
                 "light bars: tokenizer reconstructions", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, Path(path))


def _short_name(row: MethodRow) -> str:
    return row.name.replace(" reconstruction", "\nrecons.")


def plot_reconstruction(tokenizers: Sequence[TokenizerResult], path: str | os.PathLike) -> Path:
    """Plot MPJPE (mm) against the residual stages used (0 … S) per tokenizer.

    Tokenizers without stages (CoMo) are horizontal lines.
    """
    fig = _figure(6.4, 4.0)
    ax = fig.add_subplot()
    s_max = max([len(t.mpjpe_mm) - 1 for t in tokenizers] + [1])
    seen: dict[str, int] = {}
    for t in tokenizers:
        n = seen[t.backend] = seen.get(t.backend, -1) + 1  # the n-th run of this backend
        colour = _COLOURS.get(t.backend, _COLOURS[None]) if n == 0 else _EXTRA_COLOURS[(n - 1) % len(_EXTRA_COLOURS)]
        if len(t.mpjpe_mm) == 1:
            ax.axhline(t.mpjpe_mm[0], color=colour, linestyle="--", linewidth=1.5,
                       label=f"{t.label} (pose codes only): {t.mpjpe_mm[0]:.1f} mm")
            continue
        stages = list(range(len(t.mpjpe_mm))) if len(t.mpjpe_mm) == t.num_stages + 1 else [0, t.num_stages]
        ax.plot(stages, t.mpjpe_mm, "o-", color=colour, linewidth=1.8, markersize=5,
                label=f"{t.label}: {t.mpjpe_mm[0]:.1f} → {t.mpjpe_mm[-1]:.1f} mm")
        for s, v in zip(stages, t.mpjpe_mm, strict=True):
            ax.annotate(f"{v:.1f}", (s, v), textcoords="offset points", xytext=(0, 7), ha="center", fontsize=7,
                        bbox={"boxstyle": "round,pad=0.1", "facecolor": "white", "edgecolor": "none",
                              "alpha": 0.8})
    lo = min(v for t in tokenizers for v in t.mpjpe_mm)
    hi = max(v for t in tokenizers for v in t.mpjpe_mm)
    pad = max(1.0, 0.15 * (hi - lo))
    ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlim(-0.3, s_max + 0.3)
    ax.set_xticks(range(s_max + 1))
    ax.set_xlabel("residual stages used when decoding (0 = pose codes only)", fontsize=9)
    ax.set_ylabel("MPJPE (mm) ↓", fontsize=9)
    ax.set_title("Reconstruction error against residual stages", fontsize=10)
    ax.tick_params(labelsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return _save(fig, Path(path))


def _loss_axis(ax, values: Sequence[float]) -> None:
    """Use a log y axis when the losses span a decade or more (plain labels: 2, 5, 10, 20, …), else linear."""
    from matplotlib.ticker import FuncFormatter

    lo, hi = min(values), max(values)
    if lo <= 0 or hi / lo < 10:
        return
    ax.set_yscale("log")

    def label(v: float, _pos: int, minor: bool) -> str:
        mantissa = round(v / 10 ** math.floor(math.log10(v)), 6)
        return f"{v:g}" if not minor or mantissa in (2.0, 5.0) else ""

    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, p: label(v, p, False)))
    ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, p: label(v, p, True)))


def plot_training(runs: Sequence[TrainingRun], path: str | os.PathLike) -> Path:
    """One small panel per run: its train loss (line) and validation loss (markers) against the step."""
    if not runs:
        raise InputError("no training runs to plot")
    cols = min(3, len(runs))
    nrows = math.ceil(len(runs) / cols)
    fig = _figure(4.0 * cols, 3.0 * nrows)
    axes = fig.subplots(nrows, cols, squeeze=False)
    for ax, run in zip(axes.flat, runs, strict=False):
        ax.plot(run.train.steps, run.train.values, "-", color="#2b6cb0", linewidth=1.2,
                label=f"train {run.train.column}")
        values = list(run.train.values)
        if run.val is not None:
            ax.plot(run.val.steps, run.val.values, "o-", color="#c53030", linewidth=1.2, markersize=4,
                    label=f"val {run.val.column}")
            values += list(run.val.values)
        _loss_axis(ax, values)
        ax.set_title(f"{run.name}" + (f" ({run.kind})" if run.kind else ""), fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.set_ylabel("loss", fontsize=8)
        ax.tick_params(which="both", labelsize=7)
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(runs):]:
        ax.axis("off")
    fig.tight_layout()
    return _save(fig, Path(path))
