"""The report page, ``README.md``, from a :class:`~.records.Report`.

:func:`render_markdown` writes its sections (Setup, Table I, Feet and floor, Reconstruction, Training,
Discussion, How this was made), with relative links to the plots. Table I's cells are ``mean ± ci95`` with 3
decimals (the mean alone after a single pass, where no interval exists); table cells are escaped and the
command block gets a fence longer than any backtick run in it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from pgr2m.report.records import TABLE_COLUMNS, GenerationResults, Metric, Report, TrainingRun

__all__ = ["render_markdown"]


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
    """Return a code fence longer than any run of backticks in ``lines``."""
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


_FEET_ROWS = (
    ("foot skating, in place, mean (m/s)", "skating_in_place_mean_mps", 1.0, ".3f"),
    ("foot skating, locomotion, median (m/s)", "skating_locomotion_median_mps", 1.0, ".3f"),
    ("frames with a foot below the floor (%)", "penetration_frames", 100.0, ".1f"),
    ("frames with a foot > 1 cm below (%)", "deep_penetration_frames", 100.0, ".1f"),
    ("deepest penetration per clip, mean / max (cm)", ("penetration_clip_mean_m", "penetration_clip_max_m"),
     100.0, ".2f"),
    ("frames floating > 5 cm (%)", "floating_frames", 100.0, ".1f"),
    ("jitter, in place (m/s²)", "jitter_in_place_mps2", 1.0, ".2f"),
)


def _feet_section(gen: GenerationResults) -> list[str]:
    """Feet and floor (the JSON's ``feet`` block): real / CoMo / PGR²M, before and after clean-up."""
    feet = gen.feet or {}
    cols = [(k, n) for k, n in (("real", "Real"), ("como", "CoMo"), ("pgr2m", "PGR²M"))
            if isinstance(feet.get(k), dict) and feet[k].get("before")]
    if not cols:
        return []
    header = ["measure"] + [f"{n} {w}" for _, n in cols for w in ("before", "after")]

    def cell(block: dict, key, mul: float, spec: str) -> str:
        keys = key if isinstance(key, tuple) else (key,)
        vals = [block.get(k) for k in keys]
        if any(not isinstance(v, (int, float)) or math.isnan(v) for v in vals):
            return "–"
        return " / ".join(format(v * mul, spec) for v in vals)

    rows = [[label] + [cell(feet[k][w], key, mul, spec) for k, _ in cols for w in ("before", "after")]
            for label, key, mul, spec in _FEET_ROWS]
    clips = ", ".join(f"{n} {feet[k]['before'].get('clips', '?')}" for k, n in cols)
    scored = ("the matching metrics above are of the cleaned motions" if feet.get("matching_metrics_after_cleanup")
              else "the matching metrics above are of the motions before clean-up")
    return ["## Feet and floor", "",
            f"Foot joints (ankles, toes) within 5 cm of the floor count as in contact; clips per column: {clips}; "
            f"after = `pgr2m.cleanup` (on by default in `generate`); {scored}.", "",
            *_table(header, rows), ""]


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
    """Render the report page (``README.md``), with relative links to the plots."""
    gen = report.generation
    lines = [f"# {report.title}", "",
             "Written by `pgr2m eval report` from the evaluation files listed under *How this was made*; "
             "edit the inputs or the notes and regenerate rather than editing this page.", ""]
    lines += _setup_section(gen)
    lines += _table_i(gen)
    lines += _feet_section(gen)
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
