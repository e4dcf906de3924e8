"""Reading and validating the report's inputs.

They are the generation JSON (:func:`load_generation`), the tokenizer JSON
(:func:`load_tokenizer_eval`), training run folders (:func:`load_training_run`), a separate MultiModality run
(:func:`with_multimodality`), and :func:`build_report`, which gathers them into a :class:`~.records.Report`.
Malformed inputs raise :class:`pgr2m.errors.InputError` naming the file and what was expected; Table I's rows
are put in order here (Real motion, reconstructions CoMo then PGR²M, generations CoMo then PGR²M).
"""

from __future__ import annotations

import csv
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from pgr2m.errors import InputError
from pgr2m.files import read_json, sha256_file
from pgr2m.report.records import (
    Curve,
    GenerationResults,
    MethodRow,
    Metric,
    Report,
    TokenizerResult,
    TrainingRun,
)

__all__ = ["load_generation", "load_tokenizer_eval", "load_training_run", "with_multimodality", "build_report"]

log = logging.getLogger(__name__)

GENERATION_WRITER = "'pgr2m eval generation --out'"
TOKENIZER_WRITER = "'pgr2m eval tokenizer --json'"
_BACKEND_NAMES = {"como": "CoMo", "pgr2m": "PGR²M"}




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
    """Read a ``pgr2m eval generation --out`` JSON.

    ``tokenizer_backends`` (run → "como"/"pgr2m", from the tokenizer JSON) names the reconstruction rows."""
    path = Path(path)
    expected = f"the JSON written by {GENERATION_WRITER}"
    doc = read_json(path, expected)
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
        seed=int(seed) if isinstance(seed, int) else None, mm=bool(doc.get("mm", False)), protocol=protocol,
        feet=doc["feet"] if isinstance(doc.get("feet"), dict) else None)


def _looks_like_tokenizer_eval(doc: dict) -> bool:
    return bool(doc) and all(isinstance(v, dict) and "mpjpe_mm" in v for v in doc.values())


def _optional_number(rec: dict, key: str, where: str, path: Path, expected: str) -> float | None:
    return None if rec.get(key) is None else _number(rec[key], f"{where}.{key}", path, expected)


def load_tokenizer_eval(path: str | os.PathLike) -> tuple[TokenizerResult, ...]:
    """Read a ``pgr2m eval tokenizer --json`` file: one :class:`TokenizerResult` per run, CoMo first."""
    path = Path(path)
    expected = f"the JSON written by {TOKENIZER_WRITER}: {{run: {{backend, mpjpe_mm, …}}}}"
    doc = read_json(path, expected)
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
    """Pick the validation loss column and the train column comparable with it (``val_X`` ↔ ``X``)."""
    val = next((c for c in ("val_loss", "val_recon_loss") if c in val_cols),
               next((c for c in val_cols if c.startswith("val_") and c.endswith("loss")), None))
    partner = val[len("val_"):] if val else None
    train = partner if partner in train_cols else ("loss" if "loss" in train_cols else
                                                   next((c for c in train_cols if c.endswith("loss")), None))
    return train, val


def _run_config(folder: Path) -> dict:
    for cand in (folder / "last" / "config.json", folder / "best" / "config.json"):
        if cand.is_file():
            doc = read_json(cand, "a pgr2m checkpoint's config.json")
            return doc if isinstance(doc, dict) else {}
    log.info("%s: no last/config.json; the run table shows what the logs say", folder)
    return {}


def load_training_run(name: str, folder: str | os.PathLike) -> TrainingRun:
    """Read a training run folder (``train_log.csv``, optional ``val_log.csv`` and ``last/config.json``)."""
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
    """Return ``gen`` with each method's MultiModality taken from ``mm``.

    Methods are matched by key; same data, split, evaluator and model are required. A single-pass ``mm``
    gives means without an interval (ci95 = NaN)."""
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
    """Read the inputs into a :class:`Report`.

    ``runs``: (name, folder) pairs; ``commands``: the commands that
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
