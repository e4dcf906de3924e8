"""pgr2m — text to character animation with PGR²M (pose codes + residual codes), offline.

Table of contents — one folder per layer, lower layers never import higher ones (heavy parts load on first use):

* :mod:`pgr2m.api` — the common jobs, also as ``pgr2m.load_model``, ``pgr2m.generate``,
  ``pgr2m.generate_shot``, ``pgr2m.edit``,
  ``pgr2m.export``, ``pgr2m.render_motions``, ``pgr2m.load_motion``
* :mod:`pgr2m.errors`, :mod:`pgr2m.files` (atomic writes), :mod:`pgr2m.motion` (``Motion``, the hand-off record
  to exporters and renderer)
* :mod:`pgr2m.geometry` — conventions (rotations), kinematics, skeletons
* :mod:`pgr2m.data` — BVH, retargeting profiles, HumanML3D features, captions, import, datasets, motion files,
  procedural clips
* :mod:`pgr2m.posecodes` — the pose parser (70 categories, 392 codes), measurement, binning, timelines, code edits
* :mod:`pgr2m.model` — the networks: motion codec, quantizers, pose-code encoder, tokenizer, text encoder,
  Transformer blocks, base and refine Transformers, checkpoints
* :mod:`pgr2m.interop` — official checkpoints and evaluator → our modules
* :mod:`pgr2m.training` — the training loop, the tokenizer's and the evaluator's training
* :mod:`pgr2m.pipeline` — model bundles and the default model, generation, editing, pose moves
* :mod:`pgr2m.evaluation` — the matching evaluator, metrics, the paper's protocol; :mod:`pgr2m.report`
* :mod:`pgr2m.recipe` — batch recipes and the demo (the built-in main job)
* :mod:`pgr2m.exporters`, :mod:`pgr2m.render` — USD / BVH / glTF, offscreen rendering
* :mod:`pgr2m.cli` — the thin command line
* ``pgr2m/weights/default`` — the shipped model's files (data, not code)

Shape glossary, used in docstrings and at every reshape; each letter has this one meaning:

====  ==========================================================
B     batch
T     frames (20 fps for HumanML3D)
T′    latent frames, T′ = T / 4 (written ``Tl`` in code)
J     joints (22 for HumanML3D, 21 for KIT-ML)
F     features per frame (263 for HumanML3D, 251 for KIT-ML)
D     model width
S     RVQ (residual) stages
K     codebook size of one RVQ stage
P     pose codes (392)
C     pose categories (70)
L     text tokens (L_c: the fixed rows of a Transformer's text prefix)
====  ==========================================================

Subscripts name a part: D_text, D_word (vector widths), J_f (foot joints), T′_c (context rows). Sizes without a
letter are written out (``n_texts``, ``(n_faces, 3)``) or are N, a plain count of rows. The paper's symbols that
would clash with a letter above are set in bold or script, as in the paper: 𝐅 the fused latent (eq. 7), 𝐂 the
pose codebook (eq. 2), ℰ / 𝒟 the motion encoder / decoder, 𝐐 𝐊 𝐕 attention queries, keys and values.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    # the common jobs (pgr2m.api): load the default model, generate, edit, export, render, read a motion file
    "load_model": "pgr2m.api",
    "generate": "pgr2m.api",
    "generate_shot": "pgr2m.api",
    "edit": "pgr2m.api",
    "export": "pgr2m.api",
    "render_motions": "pgr2m.api",  # (pgr2m.render is the renderer package)
    "load_motion": "pgr2m.api",
    # records and errors
    "Motion": "pgr2m.motion",
    "Skeleton": "pgr2m.geometry.skeleton",
    "T2M": "pgr2m.geometry.skeleton",
    "KIT": "pgr2m.geometry.skeleton",
    "PGR2MError": "pgr2m.errors",
    "InputError": "pgr2m.errors",
    "joints_to_features": "pgr2m.data.features",
    "features_to_joints": "pgr2m.data.features",
    "TextToMotionModel": "pgr2m.pipeline.text_to_motion",
}

__all__ = ["__version__", *_LAZY]


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pgr2m' has no attribute {name!r}")
