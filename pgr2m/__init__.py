"""pgr2m — text to character animation with PGR²M (pose codes + residual codes), offline.

Table of contents (import what you need; heavy parts load on first use):

* conventions and records: :mod:`pgr2m.rotations`, :mod:`pgr2m.skeleton`, :mod:`pgr2m.motion` (``Motion``)
* HumanML3D representation: :mod:`pgr2m.features` (joints ↔ 263/251-dim features), :mod:`pgr2m.kinematics`
* data: :mod:`pgr2m.bvh` (reader + FK), :mod:`pgr2m.retarget` (profiles), :mod:`pgr2m.dataset` (loaders),
  :mod:`pgr2m.data_import` (BVH → HumanML3D layout), :mod:`pgr2m.captions`, :mod:`pgr2m.motion_io`
* the pose parser: :mod:`pgr2m.posecodes`
* the model: :mod:`pgr2m.motion_codec`, :mod:`pgr2m.quantize`, :mod:`pgr2m.tokenizer` (pose-guided RVQ),
  :mod:`pgr2m.text_encoder`, :mod:`pgr2m.transformer_blocks`, :mod:`pgr2m.base_transformer`,
  :mod:`pgr2m.refine_transformer`; training: :mod:`pgr2m.training`, :mod:`pgr2m.tokenizer_training`,
  :mod:`pgr2m.checkpoint`
* generation and editing: :mod:`pgr2m.generate`, :mod:`pgr2m.edit` (pose-code edits), :mod:`pgr2m.edit_poses`
  (the instruction rules' pose moves), :mod:`pgr2m.demo`, :mod:`pgr2m.recipe` (batch figures)
* exporters and renderer: :mod:`pgr2m.exporters`, :mod:`pgr2m.render`
* test and demo clips: :mod:`pgr2m.procedural`
* evaluation: :mod:`pgr2m.evaluation` (Table I metrics), :mod:`pgr2m.report` (the committed Markdown + PNG
  report from the evaluation JSONs and training runs)

Shape glossary, used in docstrings and at every reshape:

====  ==========================================================
B     batch
T     frames (20 fps for HumanML3D)
T′    latent frames, T′ = T / 4 (written ``Tl`` in code)
J     joints (22 for HumanML3D, 21 for KIT-ML)
F     features per frame (263 for HumanML3D, 251 for KIT-ML)
D     model width
S     RVQ (residual) stages
K     codebook size of one RVQ stage
P     pose codes (392), in C = 70 pose categories
====  ==========================================================
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "Motion": "pgr2m.motion",
    "Skeleton": "pgr2m.skeleton",
    "T2M": "pgr2m.skeleton",
    "KIT": "pgr2m.skeleton",
    "PGR2MError": "pgr2m.errors",
    "InputError": "pgr2m.errors",
    "load_motion": "pgr2m.motion_io",
    "joints_to_features": "pgr2m.features",
    "features_to_joints": "pgr2m.features",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'pgr2m' has no attribute {name!r}")
