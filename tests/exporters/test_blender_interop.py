"""Slow tier: tools/blender_interop.py imports every format and preset into real Blender (bpy 5.0.1 in its own
venv) and compares every bone head with the Motion's joints at every frame; skipped when that venv is absent."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
VENV_PY = Path.home() / ".cache" / "pgr2m" / "blender-venv" / "bin" / "python"


@pytest.mark.slow
def test_blender_imports_match_the_motion_at_every_frame():
    if not VENV_PY.exists() or subprocess.run([str(VENV_PY), "-c", "import bpy"], capture_output=True).returncode:
        pytest.skip(f"needs Blender's bpy in {VENV_PY.parent.parent} (tools/blender_interop.py creates it)")
    out = subprocess.run(
        [sys.executable, str(REPO / "tools" / "blender_interop.py"), "--no-generated", "--targets", "none",
         "blender", "unreal"],
        capture_output=True, text=True, timeout=1800, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-4000:]
    rows = [ln for ln in out.stdout.splitlines() if " mm " in ln]
    assert len(rows) >= 15 and all("FAILED" not in r for r in rows)
    blender = [r for r in rows if " blender " in r]
    assert blender and all(r.rstrip().endswith("yes") for r in blender), "--target blender plays right"
