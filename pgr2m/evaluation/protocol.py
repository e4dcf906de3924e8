"""Generation metrics on text / motion embeddings (official code; Guo et al. 2022 as used by PGR²M).

Pure functions on embeddings (numpy, float64 inside):

* :func:`fid` — Fréchet distance between Gaussian fits of two embedding sets (scipy ``sqrtm``, 1e-6 diagonal
  jitter when the square root is not finite);
* :func:`matching_scores` — R-precision top-1/2/3 and MM-Dist within consecutive batches of 32
  (the remainder is left out, as the reference loader's ``drop_last``);
* :func:`diversity` — mean distance of 300 random pairs (two draws without replacement);
* :func:`multimodality` — per text, mean distance of 5 random pairs among its generations (PGR²M: 5 pairs,
  T2M-GPT: 10);
* :func:`confidence_interval` — mean ± 1.96·std/√R over R repetitions (population std, as the reference).

The driver :func:`evaluate_generation` runs a :data:`Generator` (texts, seeds → raw features) over a test split
(:class:`pgr2m.evaluation.matching_samples.MatchingSamples`: the evaluation loader's crop rules) for R passes and
scores it with
a :class:`pgr2m.evaluation.evaluator.Evaluator`; :func:`model_generator` wraps a trained PGR²M / CoMo model;
:class:`Reconstructor` scores a tokenizer's reconstructions instead; :func:`format_table` prints the paper's Table I
layout.

Shapes: N samples, D embedding width, R generations per text.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError

__all__ = [
    "EvalProtocol", "PAPER_PROTOCOL", "MatchingScores", "Interval",
    "gaussian_statistics", "frechet_distance", "fid", "distance_matrix", "matching_scores", "diversity",
    "multimodality", "confidence_interval", "Generator", "GenerationEval", "METRICS", "evaluate_generation",
    "format_table", "model_generator", "Reconstructor",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalProtocol:
    """The numbers of the evaluation protocol (official code)."""

    batch_size: int = 32  # R-precision / MM-Dist batch (eval loaders: batch 32, drop_last)
    top_k: int = 3  # R-precision top-1, 2, 3
    diversity_times: int = 300  # Diversity pairs
    mm_generations: int = 30  # MultiModality: generations per text (T2M-GPT style, all test texts)
    mm_times: int = 5  # MultiModality pairs per text (PGR²M 5; T2M-GPT 10)
    repeats: int = 20  # repetitions, reported as mean ± 1.96·std/√R
    max_motion_length: int = 196  # generated lengths are clipped to min(4n, 196)
    fid_jitter: float = 1e-6  # diagonal jitter when sqrtm is not finite


PAPER_PROTOCOL = EvalProtocol()


class MatchingScores(NamedTuple):
    """R-precision top-1…k (fractions in [0, 1]), MM-Dist, and how many samples were counted."""

    r_precision: tuple[float, ...]
    mm_dist: float
    samples: int


class Interval(NamedTuple):
    """Mean ± half-width of the 95 % confidence interval over ``repeats`` values."""

    mean: float
    ci: float
    repeats: int


def _embeddings(x, what: str) -> np.ndarray:
    a = np.asarray(x.detach().cpu().numpy() if hasattr(x, "detach") else x, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise InputError(f"{what} must be a non-empty (N, D) array of embeddings; got shape {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(f"{what} contains NaN or inf")
    return a


# --------------------------------------------------------------------------------------------------- FID

def gaussian_statistics(embeddings) -> tuple[np.ndarray, np.ndarray]:
    """(N, D) → mean (D,), covariance (D, D) (unbiased, ``np.cov(rowvar=False)`` as the reference)."""
    a = _embeddings(embeddings, "embeddings")
    if a.shape[0] < 2:
        raise InputError(f"a covariance needs at least 2 embeddings; got {a.shape[0]}")
    return a.mean(axis=0), np.atleast_2d(np.cov(a, rowvar=False))


def frechet_distance(mu1: np.ndarray, cov1: np.ndarray, mu2: np.ndarray, cov2: np.ndarray,
                     jitter: float = PAPER_PROTOCOL.fid_jitter) -> float:
    """‖μ₁ − μ₂‖² + tr(Σ₁ + Σ₂ − 2 (Σ₁Σ₂)^½); the imaginary part of the root is dropped."""
    from scipy import linalg

    mu1, mu2 = np.atleast_1d(np.asarray(mu1, np.float64)), np.atleast_1d(np.asarray(mu2, np.float64))
    cov1, cov2 = np.atleast_2d(np.asarray(cov1, np.float64)), np.atleast_2d(np.asarray(cov2, np.float64))
    if mu1.shape != mu2.shape or cov1.shape != cov2.shape or cov1.shape != (mu1.size, mu1.size):
        raise InputError(f"Fréchet distance needs matching shapes: means {mu1.shape}/{mu2.shape}, "
                         f"covariances {cov1.shape}/{cov2.shape}")
    diff = mu1 - mu2
    with warnings.catch_warnings():  # a singular product warns; the finiteness check below decides
        warnings.simplefilter("ignore", linalg.LinAlgWarning)
        covmean = linalg.sqrtm(cov1 @ cov2)
        if not np.isfinite(covmean).all():
            log.warning("FID: sqrtm of the covariance product is not finite; adding %g to the diagonals",
                        jitter)
            offset = np.eye(cov1.shape[0]) * jitter
            covmean = linalg.sqrtm((cov1 + offset) @ (cov2 + offset))
    if np.iscomplexobj(covmean):
        if not np.allclose(np.diagonal(covmean).imag, 0, atol=1e-3):
            log.warning("FID: sqrtm has an imaginary part of %.3g; dropping it",
                        float(np.max(np.abs(covmean.imag))))
        covmean = covmean.real
    return float(diff @ diff + np.trace(cov1) + np.trace(cov2) - 2.0 * np.trace(covmean))


def fid(real, generated, jitter: float = PAPER_PROTOCOL.fid_jitter) -> float:
    """FID between two embedding sets (N₁, D) and (N₂, D)."""
    mu1, cov1 = gaussian_statistics(real)
    mu2, cov2 = gaussian_statistics(generated)
    if mu1.shape != mu2.shape:
        raise InputError(f"FID needs embeddings of one width; got {mu1.size} and {mu2.size}")
    return frechet_distance(mu1, cov1, mu2, cov2, jitter)


# --------------------------------------------------------------------------------------- matching scores

def distance_matrix(a, b) -> np.ndarray:
    """Euclidean distances (N, D) × (M, D) → (N, M)."""
    a, b = _embeddings(a, "first embeddings"), _embeddings(b, "second embeddings")
    if a.shape[1] != b.shape[1]:
        raise InputError(f"embeddings of widths {a.shape[1]} and {b.shape[1]} cannot be compared")
    sq = (a * a).sum(1)[:, None] - 2.0 * a @ b.T + (b * b).sum(1)[None, :]
    return np.sqrt(np.maximum(sq, 0.0))


def matching_scores(text, motion, batch_size: int = PAPER_PROTOCOL.batch_size,
                    top_k: int = PAPER_PROTOCOL.top_k) -> MatchingScores:
    """R-precision and MM-Dist of matched rows ``text[i]`` ↔ ``motion[i]`` (N, D) each.

    Consecutive batches of ``batch_size`` rows; in each, the (text × motion) distance matrix ranks the motions
    for every text and a hit at rank < k counts for top-k (ties broken by the stable order of the rows).
    MM-Dist = the mean matched distance. A trailing partial batch is left out (reference: drop_last).
    """
    t, m = _embeddings(text, "text embeddings"), _embeddings(motion, "motion embeddings")
    if t.shape != m.shape:
        raise InputError(f"text and motion embeddings must pair up row by row; got {t.shape} and {m.shape}")
    if batch_size < top_k or top_k < 1:
        raise InputError(f"need 1 ≤ top_k ≤ batch_size; got top_k {top_k}, batch_size {batch_size}")
    n_batches = t.shape[0] // batch_size
    if n_batches == 0:
        raise InputError(f"R-precision needs at least one full batch of {batch_size} samples; got {t.shape[0]}")
    hits = np.zeros(top_k)
    matched = 0.0
    for b in range(n_batches):
        sl = slice(b * batch_size, (b + 1) * batch_size)
        d = distance_matrix(t[sl], m[sl])  # (batch, batch)
        order = np.argsort(d, axis=1, kind="stable")
        rank = np.argmax(order == np.arange(batch_size)[:, None], axis=1)  # rank of the true motion per text
        hits += np.array([(rank < k + 1).sum() for k in range(top_k)], dtype=np.float64)
        matched += float(np.trace(d))
    n = n_batches * batch_size
    return MatchingScores(tuple(float(h / n) for h in hits), matched / n, n)


# ------------------------------------------------------------------------------- diversity, multimodality

def diversity(embeddings, times: int = PAPER_PROTOCOL.diversity_times, seed: int | np.random.Generator = 0
              ) -> float:
    """Mean L2 distance of ``times`` pairs: two index draws without replacement (N ≤ times: two permutations)."""
    a = _embeddings(embeddings, "motion embeddings")
    n = a.shape[0]
    if n < 2:
        raise InputError(f"diversity needs at least 2 embeddings; got {n}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    k = min(int(times), n)
    first = rng.choice(n, k, replace=False)
    second = rng.choice(n, k, replace=False)
    return float(np.linalg.norm(a[first] - a[second], axis=1).mean())


def multimodality(embeddings, times: int = PAPER_PROTOCOL.mm_times, seed: int | np.random.Generator = 0
                  ) -> float:
    """(N texts, R generations, D) → mean distance of ``times`` random pairs of generations per text."""
    raw = embeddings.detach().cpu().numpy() if hasattr(embeddings, "detach") else embeddings
    a = np.asarray(raw, dtype=np.float64)
    if a.ndim != 3 or a.shape[0] == 0 or a.shape[1] < 2:
        raise InputError(f"multimodality needs (N, R ≥ 2, D) embeddings; got shape {a.shape}")
    if not np.isfinite(a).all():
        raise InputError("multimodality embeddings contain NaN or inf")
    r = a.shape[1]
    if times > r:
        raise InputError(f"multimodality draws {times} pairs without replacement from {r} generations per "
                         f"text; generate at least {times}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    first = rng.choice(r, times, replace=False)
    second = rng.choice(r, times, replace=False)
    return float(np.linalg.norm(a[:, first] - a[:, second], axis=2).mean())


def confidence_interval(values: Sequence[float]) -> Interval:
    """Mean and 1.96·std/√R of R repetition values (population std, numpy's default as the reference)."""
    v = np.asarray(list(values), dtype=np.float64)
    if v.ndim != 1 or v.size == 0:
        raise InputError("a confidence interval needs at least one value")
    return Interval(float(v.mean()), float(1.96 * v.std() / np.sqrt(v.size)), int(v.size))


# ------------------------------------------------------------------------------------------------ driver

#: ``generator(texts, seeds) -> [raw features (T_i, F)]``: one motion per text, de-normalised, any length ≥ 4
Generator = Callable[[Sequence[str], Sequence[int]], list[np.ndarray]]

METRICS = ("top1", "top2", "top3", "fid", "mm_dist", "diversity", "multimodality")
_LABELS = {"top1": "Top-1 ↑", "top2": "Top-2 ↑", "top3": "Top-3 ↑", "fid": "FID ↓", "mm_dist": "MM-Dist ↓",
           "diversity": "Diversity →", "multimodality": "MModality ↑"}


@dataclass(frozen=True)
class GenerationEval:
    """Metrics over ``repeats`` passes.

    ``generated`` and ``real`` (ground truth against itself: R-precision, MM-Dist, Diversity) as mean ± CI;
    ``samples`` pairs per pass; ``per_repeat`` the raw values."""

    generated: dict[str, Interval]
    real: dict[str, Interval]
    repeats: int
    samples: int
    per_repeat: tuple[dict[str, float], ...]
    protocol: EvalProtocol

    def as_dict(self) -> dict:
        """Return the results as the JSON ``pgr2m eval generation`` writes."""
        def block(d: dict[str, Interval]) -> dict:
            return {k: {"mean": v.mean, "ci95": v.ci} for k, v in d.items()}

        return {"generated": block(self.generated), "real": block(self.real), "repeats": self.repeats,
                "samples_per_repeat": self.samples, "per_repeat": list(self.per_repeat),
                "protocol": {f.name: getattr(self.protocol, f.name) for f in fields(self.protocol)}}


def _generation_seed(seed: int, repeat: int, position: int, k: int, per_text: int) -> int:
    return seed + repeat * 1_000_003 + position * per_text + k


class Reconstructor:
    """Reconstruction through a tokenizer (official code, eval_pg_tokenizer).

    Each ground-truth crop with its pose codes (parsed from the joints recovered from its features, frames
    0, 4, 8, …) is encoded and decoded with the first ``stages`` residual stages (None = all; 0 = pose
    codes only). :func:`evaluate_generation` calls it with the batch's items instead of texts.
    ``mean``/``std``: the tokenizer's feature normalisation."""

    def __init__(self, tokenizer, mean: np.ndarray, std: np.ndarray, convention: str = "body",
                 stages: int | None = None):
        self.tokenizer = tokenizer.eval()
        self.mean = np.asarray(mean, np.float32).reshape(-1)
        self.std = np.asarray(std, np.float32).reshape(-1)
        self.convention, self.stages = convention, stages

    def __call__(self, items) -> list[np.ndarray]:
        """Reconstruct each item's crop: raw features (T, F), one array per item."""
        import torch

        from pgr2m.data.features import features_to_joints
        from pgr2m.posecodes import parse

        f = self.tokenizer.config.factor
        out = []
        with torch.no_grad():
            for it in items:
                raw = np.asarray(it.features, np.float32)
                t = raw.shape[0] // f * f
                raw = raw[:t]
                pose = parse(features_to_joints(raw), convention=self.convention).multihot[::f][: t // f]
                motion = torch.from_numpy((raw - self.mean) / self.std)[None]  # (1, T, F)
                codes = self.tokenizer.encode(motion, pose[None].float())
                res = codes.residual_indices if self.tokenizer.num_stages else None
                rec = self.tokenizer.decode(codes.pose, res, self.stages)[0].cpu().numpy()
                out.append(rec * self.std + self.mean)
        return out


def evaluate_generation(evaluator, samples, generator: Generator | Reconstructor, *,
                        protocol: EvalProtocol = PAPER_PROTOCOL, repeats: int | None = None, mm: bool = False,
                        seed: int = 0, max_batches: int | None = None, progress: bool = False) -> GenerationEval:
    """Run ``generator`` over ``samples`` with the reference protocol and score it with ``evaluator``.

    ``samples`` is a :class:`pgr2m.evaluation.matching_samples.MatchingSamples` (the test split), ``evaluator`` a
    :class:`pgr2m.evaluation.evaluator.Evaluator`.

    Each pass reshuffles the pairs and redraws their captions and crops (seeded by ``seed`` and the pass), keeps
    whole batches of ``protocol.batch_size`` (at most ``max_batches``), generates one motion per text (with
    ``mm``: ``protocol.mm_generations``, the first of them feeding the other metrics), and embeds texts, ground
    truth and generations. Generated motions are cut to ``protocol.max_motion_length`` frames. Motion k of the
    text at position i of pass r is drawn with seed ``seed + r·1000003 + i·G + k`` (G generations per text).
    """
    repeats = protocol.repeats if repeats is None else int(repeats)
    if repeats < 1:
        raise InputError(f"repeats must be ≥ 1; got {repeats}")
    bs = protocol.batch_size
    n_batches = len(samples) // bs
    if max_batches is not None:
        n_batches = min(n_batches, int(max_batches))
    if n_batches < 1:
        raise InputError(f"the split has {len(samples)} pairs, fewer than one batch of {bs}; lower the batch size")
    if mm and isinstance(generator, Reconstructor):
        raise InputError("MultiModality needs a generator; a reconstruction is deterministic")
    per_text = protocol.mm_generations if mm else 1
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=repeats * n_batches, desc="eval generation", unit="batch", dynamic_ncols=True)
    rows: list[dict[str, float]] = []
    real_rows: list[dict[str, float]] = []
    for r in range(repeats):
        samples.reseed(seed * 7919 + r)
        order = np.random.default_rng([seed, r]).permutation(len(samples))
        texts_e, gt_e, gen_e = [], [], []
        for b in range(n_batches):
            items = [samples[int(i)] for i in order[b * bs: (b + 1) * bs]]
            texts = [it.text for it in items]
            texts_e.append(evaluator.embed_texts(texts, [it.tokens for it in items]))
            gt_e.append(evaluator.embed_motions([it.features for it in items]))
            gens = []
            for k in range(per_text):
                seeds = [_generation_seed(seed, r, b * bs + j, k, per_text) for j in range(len(items))]
                feats = generator(items) if isinstance(generator, Reconstructor) else generator(texts, seeds)
                if len(feats) != len(items):
                    raise InputError(f"the generator returned {len(feats)} motions for {len(items)} texts")
                gens.append(evaluator.embed_motions([np.asarray(f)[: protocol.max_motion_length] for f in feats]))
            gen_e.append(np.stack(gens, axis=1))  # (B, G, D)
            if bar is not None:
                bar.update(1)
        t, gt, gen = np.concatenate(texts_e), np.concatenate(gt_e), np.concatenate(gen_e)
        first = gen[:, 0]
        div_rng = np.random.default_rng([seed, r, 1])
        real, ours = matching_scores(t, gt, bs, protocol.top_k), matching_scores(t, first, bs, protocol.top_k)
        real_rows.append({**{f"top{k + 1}": v for k, v in enumerate(real.r_precision)}, "mm_dist": real.mm_dist,
                          "diversity": diversity(gt, protocol.diversity_times, div_rng)})
        row = {**{f"top{k + 1}": v for k, v in enumerate(ours.r_precision)}, "fid": fid(gt, first),
               "mm_dist": ours.mm_dist, "diversity": diversity(first, protocol.diversity_times, div_rng)}
        if mm:
            row["multimodality"] = multimodality(gen, protocol.mm_times, np.random.default_rng([seed, r, 2]))
        rows.append(row)
        log.info("eval pass %d/%d: %s", r + 1, repeats, ", ".join(f"{k} {v:.4f}" for k, v in row.items()))
    if bar is not None:
        bar.close()

    def summarise(table: list[dict[str, float]]) -> dict[str, Interval]:
        return {k: confidence_interval([row[k] for row in table]) for k in METRICS if k in table[0]}

    return GenerationEval(summarise(rows), summarise(real_rows), repeats, n_batches * bs, tuple(rows), protocol)


def format_table(results: Sequence[tuple[str, GenerationEval]], real: bool = True) -> str:
    """Format a Markdown table like the paper's Table I: one row per method (and ``Real motion`` first)."""
    if not results:
        raise InputError("nothing to tabulate")
    keys = [k for k in METRICS if any(k in ev.generated for _, ev in results)]
    lines = ["| Method | " + " | ".join(_LABELS[k] for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]

    def cell(d: dict[str, Interval], k: str) -> str:
        if k not in d:
            return "–"
        v = d[k]
        return f"{v.mean:.3f}±{v.ci:.3f}" if v.repeats > 1 else f"{v.mean:.3f}"

    if real:
        lines.append("| Real motion | " + " | ".join(cell(results[0][1].real, k) for k in keys) + " |")
    for name, ev in results:
        lines.append(f"| {name} | " + " | ".join(cell(ev.generated, k) for k in keys) + " |")
    return "\n".join(lines)


def model_generator(model, backend: str = "pgr2m", greedy: bool = False, temperature: float = 1.0,
                    max_length: int = PAPER_PROTOCOL.max_motion_length, guidance: float | None = None,
                    threads=None, precision: str | None = None, refine_guidance: float | None = None) -> Generator:
    """Make a :class:`Generator` of a :class:`pgr2m.pipeline.generate.TextToMotionModel`.

    Codes go through the backend's decoder (``model.decoder_for``, as
    :func:`pgr2m.pipeline.generate.decode_codes`) → the model's de-normalisation (raw features), each motion
    decoded alone and cut to ``max_length`` frames. ``threads``: as :func:`pgr2m.pipeline.generate.generate`
    (a count for every stage, a plan, or None: chosen per stage). ``precision``: of the base and refine
    Transformers, ``"fp32"`` or ``"int8"`` (None: the model's own; ``TextToMotionModel.with_precision``).
    ``guidance``/``refine_guidance``: as :func:`pgr2m.pipeline.generate.generate_codes`; with ``guidance`` None
    each caption samples as ``generate`` would sample it (:func:`pgr2m.pipeline.generate.prompt_guidance`: the
    model's default, or the guidance measured for its nearest caption's (action, style))."""
    import torch

    from pgr2m.pipeline.generate import generate_codes, prompt_guidance
    from pgr2m.pipeline.threads import as_plan, stage_threads

    plan = as_plan(threads)
    model = model.with_precision(precision)
    decoder = model.decoder_for(backend)  # "como": the CoMo tokenizer when the model bundles one

    def run(texts: Sequence[str], seeds: Sequence[int]) -> list[np.ndarray]:
        matches = (model.vocabulary.match(list(texts), model.text_encoder, model_hash=model.model_hash)
                   if guidance is None and model.vocabulary is not None else None)
        scales = prompt_guidance(model, matches, guidance, len(texts))
        out: list[np.ndarray | None] = [None] * len(texts)
        for scale in dict.fromkeys(scales):                   # one batch per guidance, in the texts' order
            rows = [i for i, s in enumerate(scales) if s == scale]
            codes = generate_codes(model, [texts[i] for i in rows], [seeds[i] for i in rows], backend=backend,
                                   greedy=greedy, temperature=temperature, guidance=scale, threads=plan,
                                   refine_guidance=refine_guidance)
            with torch.no_grad(), stage_threads(plan, "decode", max_length, decoder.config.codec().width):
                for j, i in enumerate(rows):
                    tl = int(codes.lengths[j])
                    res = None if codes.residual is None else codes.residual[j: j + 1, :, :tl]
                    feats = decoder.decode(codes.pose[j: j + 1, :tl].float(), res)[0].cpu().numpy()
                    out[i] = (feats * model.std + model.mean)[:max_length]
        return out

    return run
