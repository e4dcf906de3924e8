"""A training run's logs: ``train_log.csv``, ``val_log.csv``, ``log.jsonl`` and ``curves.png`` under its folder.

:class:`TrainLogs` keeps the records (a resumed run reloads those up to its step) and rewrites every file
atomically at each flush (:mod:`pgr2m.training.loop` flushes on rank 0 only).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
from pathlib import Path
from typing import Any

import torch

from pgr2m.files import write_bytes_atomic, write_text_atomic

__all__ = ["TrainLogs", "write_csv", "plot_curves", "scalar"]

log = logging.getLogger(__name__)


def scalar(v: float | torch.Tensor) -> float:
    """Return a metric as a Python float (a tensor detached)."""
    return float(v.detach()) if isinstance(v, torch.Tensor) else float(v)


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """``rows`` as CSV at ``path`` (atomically): every key any row has, in first-seen order; floats to 6 digits."""
    keys: list[str] = []
    for r in rows:
        keys.extend(k for k in r if k not in keys)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    write_text_atomic(path, buf.getvalue())


def plot_curves(path: Path, train_rows: list[dict[str, Any]], val_rows: list[dict[str, Any]]) -> None:
    """Plot each logged metric, train and validation over the steps, as one PNG at ``path``.

    Needs matplotlib: without it, skipped and logged."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.info("matplotlib not installed; skipping %s", path.name)
        return
    skip = {"step", "time", "lr", "split", "steps_per_s"}
    names = [k for k in dict.fromkeys(k for r in train_rows + val_rows for k in r) if k not in skip]
    names = [k for k in names if any(isinstance(r.get(k), float) and math.isfinite(r[k])
                                     for r in train_rows + val_rows)]
    if not names:
        return
    cols = min(3, len(names))
    rows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.8 * rows), squeeze=False)
    for ax, name in zip(axes.flat, names, strict=False):
        for label, data, style in (("train", train_rows, "-"), ("val", val_rows, "o-")):
            pts = [(r["step"], r[name]) for r in data if isinstance(r.get(name), float)]
            if pts:
                ax.plot(*zip(*pts, strict=True), style, label=label, markersize=3)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        if name.endswith("loss") and all(r.get(name, 1) > 0 for r in train_rows if name in r):
            ax.set_yscale("log")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())


class TrainLogs:
    """train_log.csv, val_log.csv, log.jsonl and curves.png under OUT (rank 0 only)."""

    def __init__(self, out: Path):
        self.out = out
        self.train: list[dict[str, Any]] = []
        self.val: list[dict[str, Any]] = []

    def load(self, upto_step: int) -> None:
        """Reload the records of an earlier run up to ``upto_step`` (a resume); none when there is no log yet."""
        path = self.out / "log.jsonl"
        if not path.is_file():
            return
        for line in path.read_text(encoding="utf-8").splitlines():
            rec = json.loads(line)
            if rec.get("step", 0) <= upto_step:
                (self.val if rec.get("split") == "val" else self.train).append(rec)

    def add(self, record: dict[str, Any], split: str) -> None:
        """Keep one record of ``split`` ("train" or "val")."""
        record = {"split": split, **record}
        (self.val if split == "val" else self.train).append(record)

    def flush(self, plot: bool) -> None:
        """Rewrite the log files from every record kept (and the curves when ``plot``)."""
        records = sorted(self.train + self.val, key=lambda r: (r["step"], r["split"] == "val"))
        text = "".join(json.dumps(r, sort_keys=True) + "\n" for r in records)
        write_text_atomic(self.out / "log.jsonl", text)
        write_csv(self.out / "train_log.csv", self.train)
        if self.val:
            write_csv(self.out / "val_log.csv", self.val)
        if plot:
            plot_curves(self.out / "curves.png", self.train, self.val)
