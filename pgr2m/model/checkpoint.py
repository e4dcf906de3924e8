"""Checkpoints: a folder of safetensors weights plus a JSON config, never a pickle.

Layout of a checkpoint folder (every file written atomically; ``config.json`` last, so a folder whose
``config.json`` exists and whose recorded hash matches ``model.safetensors`` is complete):

* ``model.safetensors`` — the model's ``state_dict`` (tied / aliased tensors are stored once per name);
* ``optimizer.safetensors`` + ``optimizer.json`` — optional optimizer state: tensors in the first, the
  structure (param groups, non-tensor per-parameter values) in the second;
* ``state.safetensors`` — optional extra tensors of the training loop (RNG states and the like);
* ``config.json`` — ``{"format", "version", "kind", "config", "extra", "model_sha256"}``.

``kind`` names the model family (``"tokenizer"``, ``"base_transformer"``, …) so a loader can refuse the wrong
folder with a clear message. ``config`` is a flat JSON object of the model's frozen config dataclass
(:mod:`pgr2m.model.config_json` writes it and rebuilds the dataclass).
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import torch
from safetensors.torch import load_file, save_file

from pgr2m.errors import InputError
from pgr2m.files import atomic_path, sha256_file, write_text_atomic
from pgr2m.model.config_json import config_from_dict, config_to_dict, jsonable

__all__ = [
    "CHECKPOINT_VERSION", "MODEL_FILE", "CONFIG_FILE", "Checkpoint", "save_checkpoint", "load_checkpoint",
    "load_optimizer_state", "model_hash", "is_checkpoint", "resolve_run",
    "weights_to_be_loaded", "model_from_checkpoint",
]

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "pgr2m-checkpoint"
CHECKPOINT_VERSION = 1
MODEL_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
OPTIMIZER_FILE = "optimizer.safetensors"
OPTIMIZER_META = "optimizer.json"
STATE_FILE = "state.safetensors"


@dataclass(frozen=True)
class Checkpoint:
    """What :func:`load_checkpoint` returns; ``state_dict`` holds CPU (or ``map_location``) tensors."""

    kind: str
    config: dict[str, Any]
    state_dict: dict[str, torch.Tensor]
    extra: dict[str, Any]
    folder: Path
    version: int = CHECKPOINT_VERSION
    tensors: dict[str, torch.Tensor] = field(default_factory=dict)
    sha256: str = ""               # model.safetensors' digest as checked on loading ("" when not checked)

    @property
    def has_optimizer(self) -> bool:
        """Whether the folder holds an optimizer state to resume from."""
        return (self.folder / OPTIMIZER_FILE).is_file() and (self.folder / OPTIMIZER_META).is_file()


# the in-place initialisers that torch.nn's layers and our own modules draw their starting weights with
_INITIALISERS = ("uniform_", "normal_", "trunc_normal_", "constant_", "ones_", "zeros_", "kaiming_uniform_",
                 "kaiming_normal_", "xavier_uniform_", "xavier_normal_", "orthogonal_")
_INIT_LOCK = threading.Lock()


@contextmanager
def weights_to_be_loaded() -> Iterator[None]:
    """Build modules without drawing their random starting weights: every parameter is about to be replaced.

    Inside, ``torch.nn.init``'s initialisers leave their tensor as it is (allocated, not filled), so a model
    built here holds arbitrary values until its ``load_state_dict`` — use it only where every parameter and
    persistent buffer is then loaded (a strict load, or a check that nothing was missing). Buffers computed
    directly (sinusoid tables, masks) are built as usual, and the global random state is not advanced.
    Building the default model's modules drew random numbers for 0.14 s that its weights then overwrote. One
    thread at a time: the initialisers are ``torch.nn.init``'s module attributes while it lasts."""
    import torch.nn.init as init

    with _INIT_LOCK:
        saved = {name: getattr(init, name) for name in _INITIALISERS}

        def _leave(tensor, *args, **kwargs):
            return tensor

        try:
            for name in _INITIALISERS:
                setattr(init, name, _leave)
            yield
        finally:
            for name, fn in saved.items():
                setattr(init, name, fn)


# ------------------------------------------------------------------------------------------- tensors

def _module_state(model: torch.nn.Module | Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    if isinstance(model, torch.nn.Module):
        model = getattr(model, "module", model)  # unwrap DistributedDataParallel / DataParallel
        state = model.state_dict()
    else:
        state = dict(model)
    return _storable(state)


def _storable(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Detached contiguous CPU copies; aliased tensors (tied weights) get their own storage each."""
    out: dict[str, torch.Tensor] = {}
    seen: set[tuple[int, int]] = set()
    for name in sorted(state):
        t = state[name]
        if not isinstance(t, torch.Tensor):
            raise InputError(f"state entry {name!r} is a {type(t).__name__}, expected a tensor")
        t = t.detach().to("cpu")
        key = (t.untyped_storage().data_ptr(), t.storage_offset()) if t.numel() else (id(t), 0)
        if key in seen or not t.is_contiguous():
            t = t.clone(memory_format=torch.contiguous_format)
        else:
            # a fresh copy: safetensors refuses tensors that share memory with another entry
            t = t.clone()
        seen.add(key)
        out[name] = t
    return out


def _write_tensors(path: Path, tensors: Mapping[str, torch.Tensor],
                   metadata: dict[str, str] | None = None) -> None:
    with atomic_path(path) as tmp:
        save_file(dict(tensors), str(tmp), metadata=metadata)


def _read_tensors(path: Path, map_location: str | torch.device) -> dict[str, torch.Tensor]:
    try:
        return load_file(str(path), device=str(map_location))
    except Exception as exc:  # safetensors raises its own error types
        raise InputError(f"{path}: not a readable safetensors file ({exc})") from exc


# ----------------------------------------------------------------------------------------- optimizer

def _encode_value(value: Any) -> Any:
    if isinstance(value, tuple):
        return {"__tuple__": [_encode_value(v) for v in value]}
    if isinstance(value, list):
        return [_encode_value(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _encode_value(v) for k, v in value.items()}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise InputError(f"optimizer value {value!r} ({type(value).__name__}) cannot be stored in JSON")


def _decode_value(value: Any) -> Any:
    if isinstance(value, Mapping):
        if set(value) == {"__tuple__"}:
            return tuple(_decode_value(v) for v in value["__tuple__"])
        return {k: _decode_value(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_decode_value(v) for v in value]
    return value


def _split_optimizer(state: Mapping[str, Any]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """torch optimizer state dict → (tensors "state.<param>.<name>", JSON structure)."""
    tensors: dict[str, torch.Tensor] = {}
    per_param: dict[str, dict[str, Any]] = {}
    for pid, entries in state["state"].items():
        plain: dict[str, Any] = {}
        for name, value in entries.items():
            if isinstance(value, torch.Tensor):
                tensors[f"state.{pid}.{name}"] = value
            else:
                plain[name] = _encode_value(value)
        per_param[str(pid)] = plain
    meta = {"param_groups": _encode_value(state["param_groups"]), "plain_state": per_param,
            "param_ids": [str(k) for k in state["state"]]}
    return _storable(tensors), meta


def _join_optimizer(tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any]) -> dict[str, Any]:
    state: dict[int, dict[str, Any]] = {}
    for pid in meta["param_ids"]:
        state[int(pid)] = {k: _decode_value(v) for k, v in meta["plain_state"].get(pid, {}).items()}
    for key, value in tensors.items():
        _, pid, name = key.split(".", 2)
        state.setdefault(int(pid), {})[name] = value
    return {"state": state, "param_groups": _decode_value(meta["param_groups"])}


# ---------------------------------------------------------------------------------------------- API

def save_checkpoint(folder: str | os.PathLike, model: torch.nn.Module | Mapping[str, torch.Tensor],
                    config: Any, kind: str, extra: Mapping[str, Any] | None = None,
                    optimizer: torch.optim.Optimizer | None = None,
                    tensors: Mapping[str, torch.Tensor] | None = None) -> Path:
    """Write ``model``'s weights and ``config`` (a dataclass or dict) to ``folder``; returns the folder.

    ``extra`` is free JSON (training step, metrics, data hashes…); ``optimizer`` adds its state; ``tensors``
    adds loose tensors (RNG states). Identical inputs give identical bytes.
    """
    if not kind or not isinstance(kind, str):
        raise InputError(f"checkpoint kind must be a non-empty string, got {kind!r}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cfg = config_to_dict(config)
    extra_json = jsonable(dict(extra or {}))
    # one metadata key only: safetensors writes metadata in arbitrary order, which would break byte equality
    _write_tensors(folder / MODEL_FILE, _module_state(model), metadata={"format": "pt"})
    if optimizer is not None:
        opt_tensors, opt_meta = _split_optimizer(optimizer.state_dict())
        _write_tensors(folder / OPTIMIZER_FILE, opt_tensors, metadata={"format": "pt"})
        write_text_atomic(folder / OPTIMIZER_META, json.dumps(opt_meta, indent=1, sort_keys=True) + "\n")
    if tensors:
        _write_tensors(folder / STATE_FILE, _storable(tensors), metadata={"format": "pt"})
    doc = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "kind": kind, "config": cfg,
           "extra": extra_json, "model_sha256": sha256_file(folder / MODEL_FILE)}
    write_text_atomic(folder / CONFIG_FILE, json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return folder


def is_checkpoint(folder: str | os.PathLike) -> bool:
    """Tell whether ``folder`` holds a pgr2m checkpoint (its config JSON and model safetensors)."""
    folder = Path(folder)
    return (folder / CONFIG_FILE).is_file() and (folder / MODEL_FILE).is_file()


def resolve_run(path: str | os.PathLike) -> Path:
    """Resolve a checkpoint folder itself, or a training run's ``best`` (else ``last``) checkpoint."""
    p = Path(path)
    for cand in (p, p / "best", p / "last"):
        if is_checkpoint(cand):
            return cand
    if not p.exists():
        where = "" if p.is_absolute() else f" (relative to {Path.cwd()})"
        raise InputError(f"{p}: no such file or folder{where}; expected a checkpoint folder, a training run or a "
                         "model bundle")
    raise InputError(f"{p}: neither a checkpoint folder nor a training run (no best/ or last/ checkpoint)")


def _read_config(folder: Path) -> dict[str, Any]:
    if not folder.is_dir():
        raise InputError(f"{folder}: checkpoint folder not found (expected a folder with {CONFIG_FILE} and "
                         f"{MODEL_FILE})")
    path = folder / CONFIG_FILE
    if not path.is_file():
        raise InputError(f"{folder}: no {CONFIG_FILE}; not a pgr2m checkpoint folder "
                         "(or an interrupted save)")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{path}: not a pgr2m checkpoint config (expected format {CHECKPOINT_FORMAT!r})")
    if int(doc.get("version", 0)) > CHECKPOINT_VERSION:
        raise InputError(f"{path}: checkpoint version {doc['version']} is newer than this pgr2m understands "
                         f"({CHECKPOINT_VERSION}); upgrade pgr2m")
    return doc


def load_checkpoint(folder: str | os.PathLike, kind: str | None = None,
                    map_location: str | torch.device = "cpu", verify: bool = True) -> Checkpoint:
    """Read a folder written by :func:`save_checkpoint`.

    ``kind`` (if given) must match the stored kind. ``verify`` checks the weights' hash against the config,
    which catches a folder whose save was interrupted between files.
    """
    folder = Path(folder)
    doc = _read_config(folder)
    if kind is not None and doc.get("kind") != kind:
        raise InputError(f"{folder}: holds a {doc.get('kind')!r} checkpoint, expected a {kind!r} one")
    model_path = folder / MODEL_FILE
    if not model_path.is_file():
        raise InputError(f"{folder}: {MODEL_FILE} is missing")
    digest = sha256_file(model_path) if verify else ""
    if digest and doc.get("model_sha256") and digest != doc["model_sha256"]:
        raise InputError(f"{folder}: {MODEL_FILE} does not match the hash in {CONFIG_FILE} "
                         "(an interrupted or mixed save); use an intact checkpoint")
    state = _read_tensors(model_path, map_location)
    loose = _read_tensors(folder / STATE_FILE, map_location) if (folder / STATE_FILE).is_file() else {}
    return Checkpoint(kind=str(doc["kind"]), config=dict(doc.get("config", {})), state_dict=state,
                      extra=dict(doc.get("extra", {})), folder=folder, version=int(doc["version"]),
                      tensors=loose, sha256=digest)


M = TypeVar("M", bound=torch.nn.Module)


def model_from_checkpoint(ck: Checkpoint, model_cls: type[M], config_cls: type[Any]) -> M:
    """Build ``model_cls`` from the checkpoint's stored config and load its weights, strictly.

    A damaged ``config.json`` (a width of a million, zero heads, a negative depth, a word for a number) is an
    InputError naming the checkpoint and what does not fit, not an error from inside the model's code: the
    module is built without drawing its starting weights (nothing is written into memory it asks for, so a
    huge config costs address space, not RAM, or fails to allocate at once) and its tensor names and shapes
    are compared with the stored weights before they are loaded."""
    try:
        config = config_from_dict(config_cls, ck.config)
    except InputError as exc:
        raise InputError(f"{ck.folder}/{CONFIG_FILE}: {exc}") from None
    try:
        with weights_to_be_loaded():                    # every tensor is loaded below, strictly
            model = model_cls(config)
    except (ValueError, TypeError, ZeroDivisionError, RuntimeError, AssertionError, OverflowError,
            MemoryError) as exc:
        said = str(exc).splitlines()[0][:160] if str(exc) else ""
        raise InputError(f"{ck.folder}: the config in {CONFIG_FILE} cannot build a {model_cls.__name__} "
                         f"({type(exc).__name__}: {said}); the checkpoint is damaged") from None
    want = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    have = {k: tuple(v.shape) for k, v in ck.state_dict.items()}
    missing = sorted(set(want) - set(have))
    unexpected = sorted(set(have) - set(want))
    wrong = [f"{k} {have[k]} where the config builds {want[k]}" for k in sorted(set(want) & set(have))
             if want[k] != have[k]]
    if missing or unexpected or wrong:
        said = [f"{len(missing)} missing ({', '.join(missing[:3])})" if missing else "",
                f"{len(unexpected)} not in the model ({', '.join(unexpected[:3])})" if unexpected else "",
                f"{len(wrong)} of another shape ({'; '.join(wrong[:2])})" if wrong else ""]
        raise InputError(f"{ck.folder}: {MODEL_FILE} does not fit the config in {CONFIG_FILE}: "
                         f"{', '.join(x for x in said if x)}; the checkpoint is damaged or mixed")
    own = model.state_dict()
    for k, v in ck.state_dict.items():     # a NaN weight made every motion the same meaningless one, exit 0
        mine = own[k].dtype
        if v.dtype.is_floating_point != mine.is_floating_point or (not mine.is_floating_point and v.dtype != mine):
            raise InputError(f"{ck.folder}: {MODEL_FILE} holds {k} as {v.dtype}, where the model's is {mine}; "
                             "the checkpoint is damaged")
        if v.dtype.is_floating_point and not bool(torch.isfinite(v).all()):
            raise InputError(f"{ck.folder}: {MODEL_FILE} holds NaN or infinite values in {k}; the checkpoint is "
                             "damaged (the save of a diverged training run?)")
    model.load_state_dict(ck.state_dict)
    return model


def load_optimizer_state(folder: str | os.PathLike, optimizer: torch.optim.Optimizer) -> bool:
    """Restore ``optimizer`` from the folder's optimizer files; returns False when the folder has none."""
    folder = Path(folder)
    if not ((folder / OPTIMIZER_FILE).is_file() and (folder / OPTIMIZER_META).is_file()):
        return False
    meta = json.loads((folder / OPTIMIZER_META).read_text(encoding="utf-8"))
    tensors = _read_tensors(folder / OPTIMIZER_FILE, "cpu")
    try:
        optimizer.load_state_dict(_join_optimizer(tensors, meta))
    except (ValueError, KeyError, RuntimeError) as exc:
        raise InputError(f"{folder}: optimizer state does not fit this optimizer ({exc})") from exc
    return True


def model_hash(folder: str | os.PathLike) -> str:
    """sha256 hex digest of the folder's ``model.safetensors`` (identifies a trained model)."""
    path = Path(folder) / MODEL_FILE
    if not path.is_file():
        raise InputError(f"{folder}: {MODEL_FILE} not found")
    return sha256_file(path)
