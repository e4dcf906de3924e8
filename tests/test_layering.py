"""The package's layers import only downwards: each folder's modules name no module of a higher layer, at module
level or inside functions (function-level imports used to hide two cycles)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FOLDERS = {"pgr2m.exporters": REPO / "exporters", "pgr2m.render": REPO / "render"}
FOLDERS.update({f"pgr2m.{d.name}": d for d in (REPO / "pgr2m").iterdir() if d.is_dir() and (d / "__init__.py").exists()})

#: what each layer may import (besides itself, pgr2m.errors, pgr2m.files and the standard library)
ALLOWED = {
    "pgr2m.geometry": set(),
    "pgr2m.posecodes": {"pgr2m.geometry"},
    "pgr2m.data": {"pgr2m.geometry", "pgr2m.motion", "pgr2m.posecodes"},
    "pgr2m.model": {"pgr2m.geometry", "pgr2m.data", "pgr2m.posecodes", "pgr2m.motion"},
    # evaluating generation runs the pipeline (model_generator)
    "pgr2m.evaluation": {"pgr2m.geometry", "pgr2m.data", "pgr2m.posecodes", "pgr2m.model", "pgr2m.motion",
                         "pgr2m.pipeline", "pgr2m.cleanup"},
    "pgr2m.exporters": {"pgr2m.geometry", "pgr2m.motion"},
    "pgr2m.render": {"pgr2m.geometry", "pgr2m.motion", "pgr2m.exporters"},
}
BASE = {"pgr2m.errors", "pgr2m.files", "pgr2m"}


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
    return {n for n in names if n == "pgr2m" or n.startswith("pgr2m.")}


def _layer(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else module


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layer_imports_only_downwards(layer):
    bad = []
    for path in sorted(FOLDERS[layer].rglob("*.py")):
        for name in _imports(path):
            target = _layer(name)
            if target not in BASE and target != layer and target not in ALLOWED[layer]:
                bad.append(f"{path.relative_to(REPO)} imports {name}")
    assert not bad, "\n".join(bad)
