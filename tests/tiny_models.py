"""A tiny random in-memory text-to-motion pipeline, shared by the generate, precision, edit and recipe tests."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from pgr2m.model.base_transformer import BASE_CONFIGS, BaseTransformer
from pgr2m.model.refine_transformer import REFINE_CONFIGS, RefineTransformer
from pgr2m.model.text_encoder import HashedBagOfWords
from pgr2m.model.tokenizer import Tokenizer, tokenizer_config
from pgr2m.pipeline.generate import TextToMotionModel


def tiny_pipeline(seed: int = 0, refine: bool = True) -> TextToMotionModel:
    """Tiny tokenizer, base and (with ``refine``) refine Transformer with random weights from ``seed``."""
    torch.manual_seed(seed)
    tok = Tokenizer(tokenizer_config("tiny"))
    base = BaseTransformer(BASE_CONFIGS["tiny"])
    ref = RefineTransformer(dataclasses.replace(REFINE_CONFIGS["tiny"], num_stages=tok.config.num_stages,
                                                codebook_size=tok.config.codebook_size)) if refine else None
    f = tok.config.feature_dim
    return TextToMotionModel(tokenizer=tok, base=base, refine=ref, text_encoder=HashedBagOfWords(16),
                             mean=np.zeros(f), std=np.full(f, 0.05))
