"""The evaluation report: the paper's Table I on our data, as a committed Markdown page with PNG plots.

The inputs are what the other commands already write; this module only reads, tabulates and plots them:

* a *generation* JSON from ``pgr2m eval generation --out`` (:func:`load_generation`): per method key
  (``reconstruction:RUN``, ``como``, ``pgr2m``) the metrics as mean ± 95 % CI over R passes, and the ground truth
  against itself (``real``);
* a *tokenizer* JSON from ``pgr2m eval tokenizer --json`` (:func:`load_tokenizer_eval`): per run MPJPE with
  0 … S residual stages, per-stage perplexity, orthogonality;
* training run folders (:func:`load_training_run`): ``train_log.csv`` / ``val_log.csv`` and ``last/config.json``.

:func:`build_report` gathers them into a :class:`Report`; :func:`write_report` writes ``README.md`` and the plots
``generation.png``, ``reconstruction.png`` and (with runs) ``training.png`` into a folder, each atomically.
Everything written is a function of the inputs only (no dates, no host names; PNGs without a ``Software``
stamp), so the same inputs give byte-identical files and a committed report diffs cleanly.

Table I's rows are Real motion, the tokenizer reconstructions (CoMo, then PGR²M), then the generations (CoMo,
then PGR²M); cells are ``mean ± ci95`` with 3 decimals (the mean alone when there was a single pass, where no
interval exists). Malformed inputs raise :class:`pgr2m.errors.InputError` naming the file and what was expected.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .errors import InputError, require
from .files import atomic_path, sha256_file, write_text_atomic

__all__ = [
    "Metric", "MethodRow", "GenerationResults", "TokenizerResult", "Curve", "TrainingRun", "Report",
    "ReportFiles", "TABLE_COLUMNS", "load_generation", "load_tokenizer_eval", "load_training_run",
    "build_report", "render_markdown", "plot_generation", "plot_reconstruction", "plot_training",
    "write_report",
]

log = logging.getLogger(__name__)

GENERATION_WRITER = "'pgr2m eval generation --out'"
TOKENIZER_WRITER = "'pgr2m eval tokenizer --json'"

#: Table I's columns: (metric key, header, which way is better: "up", "down" or "real" = closer to Real motion)
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("top1", "Top-1 ↑", "up"), ("top2", "Top-2 ↑", "up"), ("top3", "Top-3 ↑", "up"), ("fid", "FID ↓", "down"),
    ("mm_dist", "MM-Dist ↓", "down"), ("diversity", "Diversity →", "real"), ("multimodality", "MModality ↑", "up"),
)
_PLOT_TITLES = {"top1": "R-precision Top-1 ↑", "top2": "R-precision Top-2 ↑", "top3": "R-precision Top-3 ↑",
                "fid": "FID ↓", "mm_dist": "MM-Dist ↓", "diversity": "Diversity → (closer to real)",
                "multimodality": "MultiModality ↑"}
_BACKEND_NAMES = {"como": "CoMo", "pgr2m": "PGR²M"}
_COLOURS = {"como": "#d9822b", "pgr2m": "#2b6cb0", None: "#777777"}
_LIGHT = {"como": "#f3c99b", "pgr2m": "#a9c6ea", None: "#cccccc"}
_EXTRA_COLOURS = ("#2f855a", "#6b46c1", "#b83280", "#975a16")  # further runs of one backend
_DPI = 100


# ------------------------------------------------------------------------------------------ records

@dataclass(frozen=True)
class Metric:
    """Mean and half-width of the 95 % confidence interval over the passes."""

    mean: float
    ci95: float


@dataclass(frozen=True)
class MethodRow:
    """One row of Table I. ``family``: "como", "pgr2m" or None (unknown); ``reconstruction``: a tokenizer
    reconstruction rather than a generation; ``key``: the method's key in the generation JSON."""

    name: str
    key: str
    family: str | None
    reconstruction: bool
    metrics: dict[str, Metric]


@dataclass(frozen=True)
class GenerationResults:
    """A generation JSON: ``real`` (Real motion) and the method ``rows`` in table order, ``repeats`` passes of
    ``samples`` pairs each, and where they came from."""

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


@dataclass(frozen=True)
class TokenizerResult:
    """One run of a tokenizer JSON. ``mpjpe_mm[s]``: MPJPE decoding with the first s residual stages;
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


# ------------------------------------------------------------------------------------------ reading

def _read_json(path: Path, expected: str) -> Any:
    if not path.is_file():
        raise InputError(f"{path}: no such file (expected {expected})")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc}); expected {expected}") from exc


def _number(value: Any, where: str, path: Path, expected: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{path}: {where} should be a number, got {value!r}; expected {expected}")
    return float(value)


def _metrics(block: Any, where: str, path: Path) -> dict[str, Metric]:
    expected = f"the JSON written by {GENERATION_WRITER}"
    if not isinstance(block, dict):
        raise InputError(f"{path}: {where} should be an object of metrics; expected {expected}")
    out = {}
    for name, value in block.items():
        if not isinstance(value, dict) or "mean" not in value or "ci95" not in value:
            raise InputError(f"{path}: {where}.{name} should be {{'mean': …, 'ci95': …}}; expected {expected}")
        out[name] = Metric(_number(value["mean"], f"{where}.{name}.mean", path, expected),
                           _number(value["ci95"], f"{where}.{name}.ci95", path, expected))
    return out


def _same_run(a: str, b: str) -> bool:
    return a == b or os.path.normpath(os.path.abspath(a)) == os.path.normpath(os.path.abspath(b))


def _method(key: str, tokenizer_backends: dict[str, str]) -> tuple[str, str | None, bool]:
    """(name, family, reconstruction) of a generation-JSON key."""
    if key in _BACKEND_NAMES:
        return _BACKEND_NAMES[key], key, False
    if key.startswith("reconstruction:"):
        run = key.split(":", 1)[1]
        backend = next((b for r, b in tokenizer_backends.items() if _same_run(r, run)), None)
        if backend in _BACKEND_NAMES:
            return f"{_BACKEND_NAMES[backend]} reconstruction", backend, True
        log.warning("reconstruction run %s is not in the tokenizer JSON; its backend is unknown", run)
        return f"Reconstruction ({Path(run).name or run})", None, True
    return key, None, False


def _row_order(row: MethodRow) -> tuple[int, int]:
    family = {"como": 0, "pgr2m": 1, None: 2}[row.family]
    return (0 if row.reconstruction else 1, family)


def _unique_names(rows: list[MethodRow]) -> list[MethodRow]:
    """Two rows with one name (two PGR²M tokenizers, say) get their JSON key appended."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r.name] = counts.get(r.name, 0) + 1
    return [replace(r, name=f"{r.name} ({Path(r.key.split(':', 1)[-1]).name})") if counts[r.name] > 1 else r
            for r in rows]


def load_generation(path: str | os.PathLike, tokenizer_backends: dict[str, str] | None = None
                    ) -> GenerationResults:
    """Read a ``pgr2m eval generation --out`` JSON. ``tokenizer_backends`` (run → "como"/"pgr2m", from the
    tokenizer JSON) names the reconstruction rows."""
    path = Path(path)
    expected = f"the JSON written by {GENERATION_WRITER}"
    doc = _read_json(path, expected)
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), dict):
        hint = (f" (it looks like a tokenizer JSON from {TOKENIZER_WRITER}; pass it as --tokenizer)"
                if isinstance(doc, dict) and _looks_like_tokenizer_eval(doc) else "")
        raise InputError(f"{path}: no 'results' object; expected {expected}{hint}")
    if not doc["results"]:
        raise InputError(f"{path}: 'results' is empty; expected at least one evaluated method ({expected})")
    backends = tokenizer_backends or {}
    rows, real, repeats, samples, protocol = [], None, set(), set(), {}
    for key in sorted(doc["results"]):
        entry = doc["results"][key]
        if not isinstance(entry, dict) or "generated" not in entry or "real" not in entry:
            raise InputError(f"{path}: results.{key} should have 'generated' and 'real' metrics; expected {expected}")
        name, family, recon = _method(key, backends)
        rows.append(MethodRow(name, key, family, recon, _metrics(entry["generated"], f"results.{key}.generated",
                                                                 path)))
        this_real = _metrics(entry["real"], f"results.{key}.real", path)
        if real is None:
            real = this_real
        elif any(k in this_real and not math.isclose(v.mean, this_real[k].mean, rel_tol=1e-9, abs_tol=1e-12)
                 for k, v in real.items()):
            log.warning("%s: the Real motion metrics of %s differ from the other methods'; showing the first",
                        path, key)
        repeats.add(int(_number(entry.get("repeats"), f"results.{key}.repeats", path, expected)))
        samples.add(int(_number(entry.get("samples_per_repeat"), f"results.{key}.samples_per_repeat", path,
                                expected)))
        protocol = protocol or dict(entry.get("protocol") or {})
    if len(repeats) > 1 or len(samples) > 1:
        log.warning("%s: the methods were evaluated with different passes %s / pairs per pass %s",
                    path, sorted(repeats), sorted(samples))
    rows.sort(key=_row_order)
    seed = doc.get("seed")
    return GenerationResults(
        path=path, sha256=sha256_file(path), real=MethodRow("Real motion", "real", None, False, real or {}),
        rows=tuple(_unique_names(rows)), repeats=min(repeats), samples=min(samples),
        data=str(doc.get("data", "?")), split=str(doc.get("split", "?")), evaluator=str(doc.get("evaluator", "?")),
        model=None if doc.get("model") is None else str(doc["model"]),
        model_hash=None if doc.get("model_hash") is None else str(doc["model_hash"]),
        seed=int(seed) if isinstance(seed, int) else None, mm=bool(doc.get("mm", False)), protocol=protocol)


def _looks_like_tokenizer_eval(doc: dict) -> bool:
    return bool(doc) and all(isinstance(v, dict) and "mpjpe_mm" in v for v in doc.values())


def _optional_number(rec: dict, key: str, where: str, path: Path, expected: str) -> float | None:
    return None if rec.get(key) is None else _number(rec[key], f"{where}.{key}", path, expected)


def load_tokenizer_eval(path: str | os.PathLike) -> tuple[TokenizerResult, ...]:
    """Read a ``pgr2m eval tokenizer --json`` file: one :class:`TokenizerResult` per run, CoMo first."""
    path = Path(path)
    expected = f"the JSON written by {TOKENIZER_WRITER}: {{run: {{backend, mpjpe_mm, …}}}}"
    doc = _read_json(path, expected)
    if isinstance(doc, dict) and "results" in doc:
        raise InputError(f"{path}: this is a generation JSON from {GENERATION_WRITER} (it has 'results'); "
                         f"expected {expected}")
    if not isinstance(doc, dict) or not doc:
        raise InputError(f"{path}: expected a non-empty object, {expected}")
    out = []
    for run in sorted(doc):
        rec = doc[run]
        where = f"[{run!r}]"
        if not isinstance(rec, dict):
            raise InputError(f"{path}: {where} should be an object; expected {expected}")
        missing = [k for k in ("backend", "num_stages", "mpjpe_mm", "orthogonality_categories") if k not in rec]
        if missing:
            raise InputError(f"{path}: {where} lacks {', '.join(missing)}; expected {expected}")
        mpjpe = rec["mpjpe_mm"]
        if not isinstance(mpjpe, list) or not mpjpe:
            raise InputError(f"{path}: {where}.mpjpe_mm should be a non-empty list (MPJPE with 0…S stages); "
                             f"expected {expected}")
        stages = int(_number(rec["num_stages"], f"{where}.num_stages", path, expected))
        if len(mpjpe) != stages + 1:
            log.warning("%s: %s has %d MPJPE values for %d stages (evaluated with 0 and S stages only?)",
                        path, run, len(mpjpe), stages)
        ppl = rec.get("perplexity_stages_whole_set")
        if ppl is not None and not isinstance(ppl, list):
            raise InputError(f"{path}: {where}.perplexity_stages_whole_set should be a list; expected {expected}")
        backend = str(rec["backend"])
        out.append(TokenizerResult(
            label=_BACKEND_NAMES.get(backend, backend), run=str(run), backend=backend, num_stages=stages,
            split=str(rec["split"]) if "split" in rec else None,
            clips=int(_optional_number(rec, "clips", where, path, expected) or 0),
            frames=int(_optional_number(rec, "frames", where, path, expected) or 0),
            mpjpe_mm=tuple(_number(v, f"{where}.mpjpe_mm", path, expected) for v in mpjpe),
            recon_loss=_optional_number(rec, "recon_loss", where, path, expected),
            perplexity_stages=None if ppl is None else tuple(
                _number(v, f"{where}.perplexity_stages_whole_set", path, expected) for v in ppl),
            perplexity_whole_set=_optional_number(rec, "perplexity_whole_set", where, path, expected),
            perplexity_per_clip=_optional_number(rec, "perplexity_per_clip", where, path, expected),
            orthogonality_categories=_number(rec["orthogonality_categories"], f"{where}.orthogonality_categories",
                                             path, expected),
            orthogonality_codes=_optional_number(rec, "orthogonality_codes", where, path, expected)))
    out.sort(key=lambda t: ({"como": 0, "pgr2m": 1}.get(t.backend, 2), t.run))
    labels = [t.label for t in out]
    return tuple(replace(t, label=f"{t.label} ({Path(t.run).name or t.run})") if labels.count(t.label) > 1 else t
                 for t in out)


def _read_log(path: Path) -> list[dict[str, str]]:
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: not a readable CSV log ({exc}); expected the training loop's log") from exc
    if rows and "step" not in rows[0]:
        raise InputError(f"{path}: no 'step' column; expected a training log (split, step, loss, …)")
    return rows


def _curve(rows: list[dict[str, str]], column: str) -> Curve:
    pts = []
    for r in rows:
        try:
            step, value = float(r["step"]), float(r.get(column) or "nan")
        except (TypeError, ValueError):
            continue
        if math.isfinite(step) and math.isfinite(value):
            pts.append((step, value))
    pts.sort()
    return Curve(column, tuple(p[0] for p in pts), tuple(p[1] for p in pts))


def _loss_columns(train_cols: Sequence[str], val_cols: Sequence[str]) -> tuple[str | None, str | None]:
    """The validation loss column and the train column comparable with it (``val_X`` ↔ ``X``)."""
    val = next((c for c in ("val_loss", "val_recon_loss") if c in val_cols),
               next((c for c in val_cols if c.startswith("val_") and c.endswith("loss")), None))
    partner = val[len("val_"):] if val else None
    train = partner if partner in train_cols else ("loss" if "loss" in train_cols else
                                                   next((c for c in train_cols if c.endswith("loss")), None))
    return train, val


def _run_config(folder: Path) -> dict:
    for cand in (folder / "last" / "config.json", folder / "best" / "config.json"):
        if cand.is_file():
            doc = _read_json(cand, "a pgr2m checkpoint's config.json")
            return doc if isinstance(doc, dict) else {}
    log.info("%s: no last/config.json; the run table shows what the logs say", folder)
    return {}


def load_training_run(name: str, folder: str | os.PathLike) -> TrainingRun:
    """A training run folder (``train_log.csv``, optional ``val_log.csv`` and ``last/config.json``)."""
    folder = Path(folder)
    expected = "a training run folder with train_log.csv (and val_log.csv, last/config.json)"
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder (run {name!r}); expected {expected}")
    train_path, val_path = folder / "train_log.csv", folder / "val_log.csv"
    if not train_path.is_file():
        raise InputError(f"{folder}: no train_log.csv (run {name!r}); expected {expected}")
    train_rows = _read_log(train_path)
    val_rows = _read_log(val_path) if val_path.is_file() else []
    train_col, val_col = _loss_columns(list(train_rows[0]) if train_rows else [],
                                       list(val_rows[0]) if val_rows else [])
    if train_col is None:
        raise InputError(f"{train_path}: no loss column (run {name!r}); expected 'loss' or a '*loss' column")
    train = _curve(train_rows, train_col)
    if not train.steps:
        raise InputError(f"{train_path}: no logged values of {train_col!r} (run {name!r}); expected {expected}")
    val = _curve(val_rows, val_col) if val_col else None
    cfg = _run_config(folder)
    extra = cfg.get("extra") if isinstance(cfg.get("extra"), dict) else {}
    step = extra.get("step")
    best = extra.get("best")
    return TrainingRun(
        name=name, folder=folder, kind=cfg.get("kind") if isinstance(cfg.get("kind"), str) else None,
        config_name=extra.get("config_name") if isinstance(extra.get("config_name"), str) else None,
        step=int(step) if isinstance(step, (int, float)) and not isinstance(step, bool) else int(train.steps[-1]),
        select=extra.get("select") if isinstance(extra.get("select"), str) else None,
        best=float(best) if isinstance(best, (int, float)) and not isinstance(best, bool) else None,
        train=train, val=val if val and val.steps else None)


def with_multimodality(gen: GenerationResults, mm: GenerationResults) -> GenerationResults:
    """``gen`` with each method's MultiModality taken from ``mm`` (matched by method key; same data, split,
    evaluator and model required). A single-pass ``mm`` gives means without an interval (ci95 = NaN)."""
    if not mm.mm:
        raise InputError(f"{mm.path}: not an --mm run (no MultiModality); expected 'pgr2m eval generation --mm'")
    for field in ("data", "split", "evaluator", "model_hash"):
        if getattr(gen, field) != getattr(mm, field):
            raise InputError(f"{mm.path}: its {field} {getattr(mm, field)!r} differs from {gen.path}'s "
                             f"{getattr(gen, field)!r}; both must evaluate the same model on the same data")
    found = {r.key: r.metrics["multimodality"] for r in mm.rows if "multimodality" in r.metrics}
    if not found:
        raise InputError(f"{mm.path}: no method has a multimodality value")

    def take(m: Metric) -> Metric:
        return m if mm.repeats > 1 else Metric(m.mean, math.nan)

    rows = tuple(replace(r, metrics={**r.metrics, "multimodality": take(found[r.key])})
                 if r.key in found and "multimodality" not in r.metrics else r for r in gen.rows)
    protocol = {**gen.protocol, **{k: v for k, v in mm.protocol.items() if k.startswith("mm_")}}
    return replace(gen, rows=rows, mm=True, protocol=protocol,
                   mm_source=(mm.path, mm.sha256, mm.repeats, mm.samples))


def build_report(generation: str | os.PathLike, tokenizer: str | os.PathLike,
                 runs: Sequence[tuple[str, str | os.PathLike]] = (), *, title: str | None = None,
                 commands: Sequence[str] = (), notes: str | None = None,
                 mm_generation: str | os.PathLike | None = None) -> Report:
    """Read the inputs into a :class:`Report`. ``runs``: (name, folder) pairs; ``commands``: the commands that
    made the inputs, shown verbatim; ``notes``: Markdown for the Discussion section; ``mm_generation``: a second
    generation JSON (an ``--mm`` run, typically over fewer batches) whose MultiModality fills that column."""
    tok_path = Path(tokenizer)
    tokenizers = load_tokenizer_eval(tok_path)
    gen = load_generation(generation, {t.run: t.backend for t in tokenizers})
    if mm_generation is not None:
        gen = with_multimodality(gen, load_generation(mm_generation, {t.run: t.backend for t in tokenizers}))
    names = [n for n, _ in runs]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"run name(s) given twice: {', '.join(dup)}; each --runs NAME must be unique")
    loaded = tuple(load_training_run(n, f) for n, f in runs)
    title = title or f"PGR²M vs CoMo on the {gen.split} split"
    return Report(title=title, generation=gen, tokenizer_path=tok_path, tokenizer_sha256=sha256_file(tok_path),
                  tokenizers=tokenizers, runs=loaded, commands=tuple(commands),
                  notes=None if notes is None or not notes.strip() else notes.strip())


# ----------------------------------------------------------------------------------------- Markdown

def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _fmt(m: Metric | None, repeats: int) -> str:
    if m is None:
        return "–"
    return f"{m.mean:.3f} ± {m.ci95:.3f}" if repeats > 1 and not math.isnan(m.ci95) else f"{m.mean:.3f}"


def _opt(value: float | None, spec: str) -> str:
    return "–" if value is None else format(value, spec)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str = "r") -> list[str]:
    sep = ["---"] + [("---:" if align == "r" else "---")] * (len(header) - 1)
    return ["| " + " | ".join(header) + " |", "|" + "|".join(sep) + "|",
            *("| " + " | ".join(_cell(c) for c in row) + " |" for row in rows)]


def _fence(lines: Sequence[str]) -> str:
    """A code fence longer than any run of backticks in ``lines``."""
    longest = max([0] + [len(s) for ln in lines for s in _backtick_runs(ln)])
    return "`" * max(3, longest + 1)


def _backtick_runs(line: str) -> list[str]:
    runs, cur = [], ""
    for ch in line:
        if ch == "`":
            cur += ch
        elif cur:
            runs.append(cur)
            cur = ""
    return runs + ([cur] if cur else [])


def _setup_section(gen: GenerationResults) -> list[str]:
    p = gen.protocol
    ci = (f"mean ± 95 % confidence interval (1.96·σ/√R) over R = {gen.repeats} passes"
          if gen.repeats > 1 else "a single pass, so no confidence interval (the paper uses R = 20)")
    model = f"`{gen.model}`" if gen.model else "none (reconstructions only)"
    lines = ["## Setup", "",
             f"- Data: `{gen.data}`, **{gen.split}** split; {gen.samples} text–motion pairs per pass "
             f"(whole batches of {p.get('batch_size', '?')}).",
             f"- Evaluator: `{gen.evaluator}`.",
             f"- Model: {model}" + (f", hash `{gen.model_hash}`." if gen.model_hash else "."),
             f"- Numbers: {ci}; seed {gen.seed if gen.seed is not None else '?'}.",
             "- MultiModality: " + (f"{p.get('mm_generations', '?')} generations per text, "
                                    f"{p.get('mm_times', '?')} pairs" + (
                                        f", from the separate run `{gen.mm_source[0]}` ({gen.mm_source[2]} "
                                        f"pass{'es' if gen.mm_source[2] != 1 else ''} of {gen.mm_source[3]} "
                                        "pairs; sha256 " + gen.mm_source[1][:12] + "…)."
                                        if gen.mm_source else ".") if gen.mm else
                                    "not measured (run `pgr2m eval generation --mm`)."),
             ""]
    return lines


def _table_i(gen: GenerationResults) -> list[str]:
    header = ["Method", *(label for _, label, _ in TABLE_COLUMNS)]
    rows = [[row.name, *(_fmt(row.metrics.get(k), gen.repeats) for k, _, _ in TABLE_COLUMNS)]
            for row in (gen.real, *gen.rows)]
    return ["## Table I: generation and reconstruction", "",
            f"The paper's Table I on our data ({gen.split} split). ↑ higher is better, ↓ lower is better, "
            "→ closer to Real motion is better. Real motion is the ground truth scored against its own captions; "
            "the reconstructions encode and decode the ground truth through each tokenizer (all residual stages); "
            "CoMo and PGR²M generate from the captions (pose codes only, and pose + residual codes).", "",
            *_table(header, rows), "", "![Table I metrics, CoMo vs PGR²M](generation.png)", ""]


def _reconstruction_section(report: Report) -> list[str]:
    toks = report.tokenizers
    s_max = max(len(t.mpjpe_mm) for t in toks) - 1
    mpjpe_rows = [[t.label, *(f"{t.mpjpe_mm[s]:.1f}" if s < len(t.mpjpe_mm) else "–" for s in range(s_max + 1))]
                  for t in toks]
    summary = [[t.label, str(t.num_stages), f"{t.mpjpe_mm[-1]:.1f}", _opt(t.recon_loss, ".4f"),
                _opt(t.perplexity_whole_set, ".1f"), _opt(t.perplexity_per_clip, ".1f"),
                f"{t.orthogonality_categories:.4f}", _opt(t.orthogonality_codes, ".4f")] for t in toks]
    clips = sorted({(t.clips, t.frames) for t in toks})
    where = "; ".join(f"{c} clips, {f} frames" for c, f in clips)
    splits = sorted({t.split for t in toks if t.split})
    where = (f"**{'/'.join(splits)}** split, " if splits else "") + where
    if not splits:
        where += "; the file does not record the split, see *How this was made*"
    lines = ["## Reconstruction", "",
             f"From `{report.tokenizer_path}` ({where}). MPJPE on the joints recovered from the features, "
             "root-aligned, in millimetres; stage 0 decodes the pose codes alone, stage s adds the first s residual "
             "stages.", "",
             *_table(["Tokenizer", *(f"{s} stage{'s' if s != 1 else ''}" for s in range(s_max + 1))], mpjpe_rows),
             "",
             *_table(["Tokenizer", "Residual stages", "MPJPE all stages (mm) ↓", "Recon. loss ↓",
                      "Perplexity, whole set ↑", "Perplexity, per clip ↑", "Orthogonality, 70 categories ↓",
                      "Orthogonality, 392 codes ↓"], summary), ""]
    ppl = [t for t in toks if t.perplexity_stages]
    if ppl:
        n = max(len(t.perplexity_stages or ()) for t in ppl)
        rows = [[t.label, *(f"{v:.1f}" for v in t.perplexity_stages or ()),
                 *("–" for _ in range(n - len(t.perplexity_stages or ())))] for t in ppl]
        lines += ["Codebook perplexity per residual stage (whole set; the codebook size is the maximum):", "",
                  *_table(["Tokenizer", *(f"Stage {s + 1}" for s in range(n))], rows), ""]
    lines += ["Perplexity: exp of the entropy of the code usage (higher = more of the codebook used). "
              "Orthogonality: mean squared cosine between the pose-code embeddings (lower = more independent).", "",
              "![MPJPE against residual stages](reconstruction.png)", ""]
    return lines


def _training_section(runs: Sequence[TrainingRun]) -> list[str]:
    rows = []
    for r in runs:
        last_val = f"{r.val.values[-1]:.4g} (`{r.val.column}`)" if r.val else "–"
        best = f"{r.best:.4g}" + (f" (`{r.select}`)" if r.select else "") if r.best is not None else "–"
        rows.append([r.name, r.kind or "?", r.config_name or "?", str(r.step) if r.step is not None else "?",
                     f"{r.train.values[-1]:.4g} (`{r.train.column}`)", last_val, best, f"`{r.folder}`"])
    return ["## Training", "",
            *_table(["Run", "Kind", "Config", "Steps", "Last train loss", "Last val loss", "Best (selected on)",
                     "Folder"], rows, align="l"), "",
            "![Training and validation losses](training.png)", ""]


def render_markdown(report: Report) -> str:
    """The report page (``README.md``), with relative links to the plots."""
    gen = report.generation
    lines = [f"# {report.title}", "",
             "Written by `pgr2m eval report` from the evaluation files listed under *How this was made*; "
             "edit the inputs or the notes and regenerate rather than editing this page.", ""]
    lines += _setup_section(gen)
    lines += _table_i(gen)
    lines += _reconstruction_section(report)
    if report.runs:
        lines += _training_section(report.runs)
    lines += ["## Discussion", "", "<!-- free text: pgr2m eval report --notes FILE.md -->", "",
              report.notes if report.notes else "_No discussion yet._", ""]
    inputs = [f"- generation: `{gen.path}` (sha256 `{gen.sha256}`)",
              f"- tokenizer: `{report.tokenizer_path}` (sha256 `{report.tokenizer_sha256}`)",
              *(f"- run {r.name}: `{r.folder}`" for r in report.runs)]
    lines += ["## How this was made", "", "Inputs:", "", *inputs, ""]
    if report.commands:
        fence = _fence(report.commands)
        lines += ["Commands:", "", fence + "sh", *report.commands, fence, ""]
    else:
        lines += ["Commands: not recorded (pass `--command \"…\"` to `pgr2m eval report`).", ""]
    return "\n".join(lines)


# -------------------------------------------------------------------------------------------- plots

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
    """MPJPE (mm) against the residual stages used (0 … S) per tokenizer with stages; single-stage ones (CoMo)
    as horizontal lines."""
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
    """A log y axis when the losses span a decade or more (plain labels: 2, 5, 10, 20, …), else linear."""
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
