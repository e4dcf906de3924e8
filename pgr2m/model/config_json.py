"""A frozen config dataclass as a JSON object and back: what a checkpoint's ``config.json`` stores.

Tuples are written as lists and come back as tuples where the field is a tuple; nested dataclasses nest;
fields missing from the JSON keep their defaults (a newer config may have added fields), and a value of the
wrong kind or a key that is no field is an :class:`~pgr2m.errors.InputError` naming it.
"""

from __future__ import annotations

import dataclasses
import logging
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from pgr2m.errors import InputError

__all__ = ["config_to_dict", "config_from_dict", "jsonable"]

log = logging.getLogger(__name__)

C = TypeVar("C")


def jsonable(value: Any) -> Any:
    """``value`` as JSON-ready data: dataclasses as dicts, tuples as lists, paths as strings."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, Path):
        return str(value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise InputError(f"config value {value!r} of type {type(value).__name__} cannot be stored in JSON; "
                     "expected numbers, strings, booleans, lists or nested dataclasses")


def config_to_dict(config: Any) -> dict[str, Any]:
    """Convert a frozen config dataclass (or a mapping) to a JSON-ready dict; tuples become lists."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return jsonable(config)
    if isinstance(config, Mapping):
        return {str(k): jsonable(v) for k, v in config.items()}
    raise InputError(f"a checkpoint config must be a dataclass instance or a dict, "
                     f"got {type(config).__name__}")


def _coerce(value: Any, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint) and isinstance(value, Mapping):
        return config_from_dict(hint, value)
    if (hint is tuple or origin is tuple) and isinstance(value, list):
        args = typing.get_args(hint)
        if args and args[-1] is not Ellipsis and len(args) == len(value):
            return tuple(_coerce(v, a) for v, a in zip(value, args, strict=True))
        inner = args[0] if args else Any
        return tuple(_coerce(v, inner) for v in value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in _SCALARS and not (isinstance(value, hint) and (hint is bool or not isinstance(value, bool))):
        raise InputError(f"{value!r} is not a {_SCALARS[hint]}")
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        for arg in typing.get_args(hint):
            if arg is type(None):
                continue
            if (arg is tuple or typing.get_origin(arg) is tuple) and isinstance(value, list):
                return _coerce(value, arg)
    return value


_SCALARS = {int: "whole number", float: "number", bool: "true or false", str: "string"}


def config_from_dict(cls: type[C], data: Mapping[str, Any], *, strict: bool = True) -> C:
    """Rebuild config dataclass ``cls`` from :func:`config_to_dict` output.

    Lists go back to tuples where the field is a tuple. Fields missing from ``data`` keep their defaults (a
    newer config may have added fields); unknown keys raise :class:`InputError` when ``strict``, else are
    dropped with a warning.
    """
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        msg = f"config keys {unknown} are not fields of {cls.__name__} (expected some of {sorted(names)})"
        if strict:
            raise InputError(msg)
        log.warning("%s; ignoring them", msg)
    kwargs = {}
    for k, v in data.items():
        if k in names:
            try:
                kwargs[k] = _coerce(v, hints.get(k, Any))
            except InputError as exc:
                raise InputError(f"{cls.__name__}.{k}: {exc}") from None
    try:
        return cls(**kwargs)
    except (TypeError, ValueError, ZeroDivisionError) as exc:
        raise InputError(f"cannot build {cls.__name__} from the stored config: {exc}") from exc
