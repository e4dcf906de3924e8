"""Shared test fixtures. Tests that need ../shared data use ``shared_path`` and skip with a reason without it.

The tests mirror the package: ``tests/<folder>/`` tests ``pgr2m/<folder>/`` (``tests/exporters`` and
``tests/render`` the two installed folders); tests of top-level modules and of the whole package sit here. Helpers
shared across folders (``bvh_fixtures``, ``motion_cases``, ``tiny_dataset``) sit here too and are imported by
module name: pytest puts this folder on ``sys.path`` when it loads this conftest (the default prepend import mode;
test folders have no ``__init__.py``, so test file names stay unique).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("PGR2M_SHARED", REPO.parent / "shared"))

torch.set_num_threads(1)


def shared_path(*parts: str) -> Path:
    """Path under ../shared, or skip the test with a reason when it is absent."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"needs {p} (the project's shared data folder, ../shared); not present here")
    return p


@pytest.fixture(scope="session")
def walk_motion():
    from pgr2m.data.procedural import walk

    return walk(seconds=3.0)


@pytest.fixture(scope="session")
def wave_motion():
    from pgr2m.data.procedural import wave

    return wave(seconds=2.0, side="right")
