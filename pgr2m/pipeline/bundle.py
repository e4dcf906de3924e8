"""Where the built-in default model lives, and how a ``--model`` / ``model=`` argument names a model.

A model is named by a path (a ``pgr2m train refine`` run, a checkpoint folder, or a bundle folder with
``model.json``) or by the word ``"default"``: the bundle shipped in ``pgr2m/weights/default``. ``None`` means
the default too. The folder used to be ``pgr2m/models/default``; a path that still names it resolves to the
shipped bundle.
"""

from __future__ import annotations

import os
from pathlib import Path

from pgr2m.errors import InputError

__all__ = ["DEFAULT_MODEL_DIR", "DEFAULT_MODEL_NAME", "default_model_path", "resolve_model_arg"]

DEFAULT_MODEL_DIR = Path(__file__).resolve().parents[1] / "weights" / "default"
DEFAULT_MODEL_NAME = "default"
_OLD_DEFAULT = ("pgr2m", "models", "default")


def default_model_path() -> Path | None:
    """Return the built-in default model's folder (a bundle: ``model.json`` naming its parts), if any."""
    return DEFAULT_MODEL_DIR if (DEFAULT_MODEL_DIR / "model.json").exists() else None


def resolve_model_arg(model: str | os.PathLike | None) -> Path:
    """Resolve a model argument to a folder: a path as given, or the built-in default for None / "default"."""
    if model is not None and not isinstance(model, (str, os.PathLike)):
        raise InputError(f"a model is a loaded model, a path or {DEFAULT_MODEL_NAME!r}; got {model!r:.60}")
    if model is not None and str(model) != DEFAULT_MODEL_NAME:
        path = Path(model)
        if path.exists() or tuple(path.parts[-3:]) != _OLD_DEFAULT:
            return path
    path = default_model_path()
    if path is None:
        raise InputError(f"no model given and no built-in default model is installed ({DEFAULT_MODEL_DIR}); "
                         "pass --model RUN (a 'pgr2m train refine' run or a model bundle)")
    return path
