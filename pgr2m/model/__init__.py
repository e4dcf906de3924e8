"""The networks (no I/O beyond safetensors checkpoints, no argparse).

* :mod:`pgr2m.model.motion_codec` — the 1D-convolution motion encoder/decoder
* :mod:`pgr2m.model.quantize` — attention-based residual quantizers (RVQ) with residual dropout
* :mod:`pgr2m.model.pose_code_encoder` — pose codes (P = 392 multi-hot) → latent
* :mod:`pgr2m.model.tokenizer` — the pose-guided RVQ tokenizer (pose codes + residual codes)
* :mod:`pgr2m.model.text_encoder` — MiniLM / CLIP / hashed bag-of-words condition prefixes
* :mod:`pgr2m.model.blocks` — Transformer blocks and the cached incremental step
* :mod:`pgr2m.model.base_transformer` — text → pose codes
* :mod:`pgr2m.model.refine_transformer` — pose codes → residual codes
* :mod:`pgr2m.model.checkpoint` — self-describing safetensors + JSON checkpoints
* :mod:`pgr2m.model.config_json` — a frozen config dataclass as JSON and back (a checkpoint's config)
"""

__all__ = ["motion_codec", "quantize", "pose_code_encoder", "tokenizer", "text_encoder", "blocks",
           "base_transformer", "refine_transformer", "checkpoint", "config_json"]
