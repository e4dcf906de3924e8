"""The Khronos glTF-Validator (tools/gltf-validator, installed by ./run setup) as a test helper.

Shared by the exporter and character tests; a test that needs it skips with the reason when Node.js or the
validator is missing.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

VALIDATOR = Path(__file__).resolve().parents[1] / "tools" / "gltf-validator"


def khronos_report(path: Path) -> dict:
    if shutil.which("node") is None:
        pytest.skip("the Khronos glTF-Validator needs Node.js (node) on PATH")
    if not (VALIDATOR / "node_modules" / "gltf-validator").is_dir():
        pytest.skip(
            f"the Khronos glTF-Validator is not installed: run 'cd {VALIDATOR} && npm install' "
            "(./run setup does it)"
        )
    out = subprocess.run(
        ["node", str(VALIDATOR / "validate.js"), str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    return json.loads(out.stdout)


def assert_valid(path: Path) -> dict:
    report = khronos_report(path)
    issues = report["issues"]
    errors = [m for m in issues["messages"] if m["severity"] == 0]
    assert issues["numErrors"] == 0, errors
    return report
