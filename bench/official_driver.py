"""Time the official PGR²M code's generation path at the paper's sizes, random weights, on the CPU.

Run inside an official checkout (``bench_paper_config.py --official PATH`` does; the checkout's own
requirements, e.g. ``einops``, importable)::

    cd OFFICIAL && OMP_NUM_THREADS=1 PGR2M_BENCH_BATCH=1 python /path/to/pgr2m/bench/official_driver.py

It builds the official base Transformer (``models/t2m_trans.py`` ``BaseTrans``), refine Transformer
(``models/rt2m_trans.py`` ``RefineTrans``) and tokenizer (``models/pg_tokenizer.py``
``PoseGuidedTokenizer``) with the sizes of the official README's command lines (options-file defaults where
a flag is absent): base width 1024, 9 + 9 blocks, 16 heads, block size 62, 11 keywords; refine width 1024, 6
blocks, 8 heads, shared weights, 6 stages × 512 codes; tokenizer width 512, code width 512, 2 down-samplings,
depth 3, soft RVQ. It then runs the path the official fast evaluation runs — ``BaseTrans.sample_fast`` (no KV
cache: every step re-runs the whole sequence), ``RefineTrans.sample_fast`` (6 stages, sampled),
``PoseGuidedTokenizer.inference`` one motion at a time — for ``PGR2M_BENCH_BATCH`` motions of 196 frames (49
pose-code frames), and prints each stage's wall time and ``official total X s`` (model building and imports
excluded, as in ours). Random text features (B, 12, 512) stand in for CLIP (the official code has no text
encoder of its own in this path; ours times MiniLM as a stage of its own).

Two things the official loop needs to run with random weights: ``sample_fast`` runs ``block_size −
num_keywords`` steps and drops the last token, so the wrapper's ``block_size`` is set to 61 (its tables keep
62 rows): 50 passes, 49 tokens kept, as the official loop computes one token it discards; the soft
quantiser's codebooks start at zero (filled from the encoder in training), so they get N(0, 1) values. No
official file is changed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.getcwd())                      # the official checkout

import torch  # noqa: E402

torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))

import models.pg_tokenizer as pg_tokenizer  # noqa: E402
import models.rt2m_trans as rt2m_trans  # noqa: E402
import models.t2m_trans as t2m_trans  # noqa: E402

BATCH = int(os.environ.get("PGR2M_BENCH_BATCH", "1"))
TOKENS = 49                 # 196 frames / 4
KEYWORDS = 11               # prefix = sentence + 11 keywords
CLIP_DIM = 512


def build():
    """Return the official (base, refine, tokenizer) at the paper's sizes, random weights, eval mode."""
    torch.manual_seed(0)
    base = t2m_trans.BaseTrans(num_vq=392, embed_dim=1024, clip_dim=CLIP_DIM, block_size=62, num_layers=9,
                               n_head=16, drop_out_rate=0.1, fc_rate=4, num_key=KEYWORDS, mode=None)
    refine = rt2m_trans.RefineTrans(num_vq=392, num_rvq=512, embed_dim=1024, clip_dim=CLIP_DIM, block_size=62,
                                    num_layers=6, n_head=8, drop_out_rate=0.1, fc_rate=4, num_key=KEYWORDS,
                                    mode=None, num_quantizer=6, share_weight=True)
    tok = pg_tokenizer.PoseGuidedTokenizer(
        argparse.Namespace(dataname="t2m"), 392, 512, 392, 2, 2, 512, 3, 3, "relu", None, None,
        aggregate_mode=None, num_quantizers=6, shared_codebook=False, quantize_dropout_prob=0.2,
        quantize_dropout_cutoff_index=0, rvq_nb_code=512, mu=0.99, resi_beta=1.0, quantizer_type="soft",
        params_soft_ent_loss=0.01, use_ema=False, init_method="enc")
    with torch.no_grad():
        for layer in tok.rvq.layers:
            layer.codebook.normal_()
    for m in (base, refine, tok):
        m.eval().requires_grad_(False)
    base.block_size = KEYWORDS + TOKENS + 1
    return base, refine, tok


class _Sampled:
    """Hands the separately timed base sample to ``RefineTrans.sample_fast`` (which would sample it again)."""

    def __init__(self, codes):
        self.codes = codes

    def sample_fast(self, clip_feature, if_categorial=False, m_length=None):
        return self.codes


@torch.no_grad()
def run(base, refine, tok, text):
    """Generate one batch; return {stage: seconds} and the motion features (B, 196, 263)."""
    t0 = time.perf_counter()
    codes = base.sample_fast(text, if_categorial=True)
    t1 = time.perf_counter()
    pose, residual, _ = refine.sample_fast(text, _Sampled(codes), if_categorial=True,
                                           if_residual_categorical=True, offset=KEYWORDS)
    pose = pose[:, :, :-2]
    t2 = time.perf_counter()
    motion = torch.cat([tok.inference(residual[k:k + 1].float(), pose[k:k + 1].float())
                        for k in range(pose.shape[0])])
    t3 = time.perf_counter()
    return {"base": t1 - t0, "refine": t2 - t1, "decode": t3 - t2, "total": t3 - t0}, motion


def main() -> None:
    base, refine, tok = build()
    counts = {k: sum(p.numel() for p in m.parameters()) for k, m in (("base", base), ("refine", refine),
                                                                       ("tokenizer", tok))}
    print("official parameters " + ", ".join(f"{k} {v / 1e6:.1f}M" for k, v in counts.items()))
    text = torch.randn(BATCH, KEYWORDS + 1, CLIP_DIM)
    times, motion = run(base, refine, tok, text)
    assert motion.shape == (BATCH, 4 * TOKENS, 263), motion.shape
    print(f"batch {BATCH}, threads {torch.get_num_threads()}, torch {torch.__version__}")
    for stage, seconds in times.items():
        print(f"official {stage} {seconds:.3f} s")


if __name__ == "__main__":
    main()
