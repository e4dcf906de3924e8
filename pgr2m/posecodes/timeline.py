"""A timeline picture of pose codes: the 70 categories (rows) × pose-code frames (columns), as a PNG.

Each cell is coloured by its bin, scaled to the category's range (dark = bin 0, light = last bin); a legend on
the right of each kind says what dark and light mean, and a cell shows its bin number when the bin changes
from the previous column (or in every cell for short clips), so the picture reads without the tables. Colours
and legends are true of the body: bins of the "official" convention are converted first (relX/relZ b → 2 − b).

Needs matplotlib (the ``render`` extra). Rendering uses the Agg canvas directly (no pyplot state) and writes
the file atomically, without a timestamp, so the same bins give the same bytes.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pgr2m.errors import InputError, require
from pgr2m.files import atomic_path
from pgr2m.posecodes.binning import kind_slices
from pgr2m.posecodes.parser import MODEL_STRIDE, PARSER_FPS, convert_bins
from pgr2m.posecodes.tables import CATEGORIES, KINDS, NUM_CATEGORIES, KindName, check_convention

__all__ = ["TimelineConfig", "draw_timeline", "OFFICIAL_NOTE"]


@dataclass(frozen=True)
class TimelineConfig:
    """Sizes and colours of the pose-code timeline figure."""

    row_in: float = 0.17  # height of one category row, inches
    col_in: float = 0.16  # width of one frame column, inches (shrinks for long clips)
    max_plot_in: float = 18.0  # widest plot area, inches
    label_in: float = 3.6  # room for the category names, inches
    legend_in: float = 1.9  # room for the per-kind legends, inches
    dpi: int = 130
    cmap: str = "viridis"
    numbers_every_cell_below: int = 40  # columns: below this, every cell shows its bin number
    numbers_min_col_in: float = 0.12  # narrower columns show no numbers


OFFICIAL_NOTE = "\nofficial codes drawn as body-true bins: relX/relZ official bin = 2 − the number shown"

# what the two ends of each kind's colour scale mean (true of the body)
_ENDS = {
    KindName.ANGLE: ("bent (0-10°)", "straight"),
    KindName.DISTANCE: ("close (<0.1 m)", "far (>0.9 m)"),
    KindName.REL_X: ("to the right of", "to the left of"),
    KindName.REL_Y: ("below", "above"),
    KindName.REL_Z: ("behind", "in front of"),
    KindName.REL_V: ("vertical", "horizontal"),
    KindName.GROUND: ("on the ground", "off the ground"),
}


def draw_timeline(bins: np.ndarray, path: str | os.PathLike, *,
                  frames: Sequence[int] | None = None, fps: float = PARSER_FPS, convention: str = "body",
                  title: str = "", config: TimelineConfig = TimelineConfig()) -> Path:
    """Draw bins (T′, 70) to ``path`` (.png) and return the path.

    ``frames`` are the source frame numbers of the T′ columns at ``fps``, for the axis; by default the columns
    are pose-code frames 0, 4, 8, … (every :data:`MODEL_STRIDE`-th source frame).
    """
    check_convention(convention)
    b = np.asarray(bins)  # a tensor too: NumPy reads it through its array interface
    if b.ndim != 2 or b.shape[1] != NUM_CATEGORIES or b.shape[0] == 0:
        raise InputError(f"timeline bins must have shape (T, {NUM_CATEGORIES}) with T >= 1; "
                         f"got {tuple(b.shape)}")
    b = convert_bins(b.astype(np.int64), convention, "body")
    t = b.shape[0]
    frames = [MODEL_STRIDE * i for i in range(t)] if frames is None else [int(f) for f in frames]
    if len(frames) != t:
        raise InputError(f"timeline got {t} columns but {len(frames)} frame numbers")
    if Path(path).suffix.lower() != ".png":
        raise InputError(f"{path}: the timeline is written as PNG; use a .png file name")
    mpl = require("matplotlib", "render", "the pose-code timeline")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    top = NUM_CATEGORIES - 1
    nb = np.array([c.num_bins for c in CATEGORIES])
    frac = b / (nb - 1)[None, :]  # (T′, 70) in [0, 1]

    plot_w = min(config.max_plot_in, max(4.0, config.col_in * t))
    plot_h = config.row_in * NUM_CATEGORIES
    fig_w = config.label_in + plot_w + config.legend_in
    fig_h = plot_h + 1.3
    fig = Figure(figsize=(fig_w, fig_h), dpi=config.dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((config.label_in / fig_w, 0.75 / fig_h, plot_w / fig_w, plot_h / fig_h))
    cmap = mpl.colormaps[config.cmap]
    ax.imshow(frac.T, aspect="auto", cmap=cmap, vmin=0.0, vmax=1.0, interpolation="nearest",
              extent=(-0.5, t - 0.5, top + 0.5, -0.5))

    # bin numbers: in every cell for short clips, else where the bin changes
    every = t < config.numbers_every_cell_below
    font = 5.0 if every else 4.5
    if plot_w / t >= config.numbers_min_col_in:
        for j in range(NUM_CATEGORIES):
            for i in range(t):
                if every or i == 0 or b[i, j] != b[i - 1, j]:
                    ax.text(i, j, str(b[i, j]), ha="center", va="center", fontsize=font,
                            color="black" if frac[i, j] > 0.6 else "white")

    ax.set_yticks(range(NUM_CATEGORIES))
    ax.set_yticklabels([f"{c.name}  {c.index:2d}" for c in CATEGORIES], fontsize=6.2)
    ax.tick_params(axis="y", length=0, pad=2)
    step = max(1, int(np.ceil(t / 24)))
    ticks = list(range(0, t, step))
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{frames[i]}\n{frames[i] / fps:.1f}s" for i in ticks], fontsize=6)
    ax.set_xlabel(f"source frame / time at {fps:g} fps (one column per pose-code frame)", fontsize=7)
    for kind, sl in kind_slices():
        if sl.start:
            ax.axhline(sl.start - 0.5, color="white", linewidth=1.6)
        mid = (sl.start + sl.stop - 1) / 2
        lo, hi = _ENDS[kind]
        spec = KINDS[kind]
        middle = f"\nmiddle: {spec.bin_labels[1]}" if spec.num_bins == 3 else ""
        ax.text(t - 0.5 + 0.25 * t / plot_w, mid,
                f"{kind.value} ({spec.num_bins} bins)\ndark: {lo}{middle}\nlight: {hi}",
                fontsize=6, va="center", ha="left", clip_on=False)
    note = OFFICIAL_NOTE if convention == "official" else ""
    ax.set_title((title or f"pose codes, {t} frames") + note, fontsize=9, loc="left")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})
    return Path(path)
