"""The wheel ships every package: pyproject.toml lists its packages by hand (two of them live outside pgr2m/),
and a folder missing from that list is left out of a non-editable install (``pip install .``) without an error:
``pgr2m.cleanup`` was, so ``generate`` failed on import there."""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_for_the_wheel():
    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed, dirs = set(tool["packages"]), tool["package-dir"]
    found = set()
    for name, folder in dirs.items():
        root = REPO / folder
        for init in root.rglob("__init__.py"):
            if "__pycache__" in init.parts:
                continue
            rel = init.parent.relative_to(root).parts
            found.add(".".join((name, *rel)))
    # the model's data folders whose names are importable are packages too (setuptools warns on them otherwise)
    weights = REPO / "pgr2m" / "weights"
    for d in [weights, *weights.rglob("*")]:
        if d.is_dir() and d.name.isidentifier() and "__pycache__" not in d.parts:
            found.add(".".join(("pgr2m", *d.relative_to(REPO / "pgr2m").parts)))
    assert not found - listed, f"missing from pyproject.toml's packages: {sorted(found - listed)}"
    assert not listed - found, f"listed but not found: {sorted(listed - found)}"
