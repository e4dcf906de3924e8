"""The one exception type for a user's mistake: bad input, a missing file, a missing optional part.

The CLI turns a :class:`PGR2MError` into a one-line message and a non-zero exit; anything else is a bug and keeps
its traceback.
"""

from __future__ import annotations

__all__ = ["PGR2MError", "InputError", "MissingExtraError", "require"]


class PGR2MError(Exception):
    """Base class: the message says what was wrong and what was expected."""


class InputError(PGR2MError, ValueError):
    """Malformed or inconsistent input (a bad file, a wrong shape, NaNs, an unknown key)."""


class MissingExtraError(PGR2MError, ImportError):
    """An optional dependency is not installed."""


def require(module: str, extra: str, what: str):
    """Import an optional module or fail with a message naming the extra that provides it."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{what} needs the Python package '{module.split('.')[0]}' ({exc}); install it with "
            f"pip install 'pgr2m[{extra}]'"
        ) from exc
