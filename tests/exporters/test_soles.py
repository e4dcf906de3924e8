"""The mannequin's soles stand on the floor where the motion's feet stand (read back through UsdSkel's skinning).

The mannequin was cut flat at the rest pose's lowest joints; a HumanML3D foot stands with its ankle ~9 cm up and
its toe joint on the floor (the rest foot is level), and a real actor's toe joint stands a few cm up: the
skinned mesh went 15–33 mm under the floor, or hung 15–44 mm over it (an audit).
"""

from __future__ import annotations

import numpy as np
import pytest
from motion_cases import CASES

from pgr2m.exporters import export
from pgr2m.motion import Motion

pytest.importorskip("pxr")
from pxr import Usd, UsdGeom, UsdSkel  # noqa: E402


def _standing(ankle_m: float, toe_m: float) -> Motion:
    """The tests' standing wave with each foot pitched so its ankle is ``ankle_m`` and its toe ``toe_m`` up."""
    m = CASES["wave"]
    p = m.positions.astype(np.float64).copy()
    p[..., 1] += ankle_m - p[:, [7, 8], 1].min()
    for a, t in ((7, 10), (8, 11)):
        bone = p[:, t] - p[:, a]
        length = np.linalg.norm(bone, axis=-1, keepdims=True)
        flat = bone * np.array([1.0, 0.0, 1.0])
        flat /= np.linalg.norm(flat, axis=-1, keepdims=True)
        drop = (p[:, a, 1] - toe_m)[:, None]
        p[:, t] = p[:, a] + flat * np.sqrt(length ** 2 - drop ** 2) - drop * np.array([0.0, 1.0, 0.0])
    return Motion(m.joint_names, m.parents, p.astype(np.float32), m.fps)


def _lowest(path) -> np.ndarray:
    """(T,) the skinned mesh's lowest point per frame, metres (UsdSkel bakes the skinning)."""
    stage = Usd.Stage.Open(str(path))
    UsdSkel.BakeSkinning(stage.Traverse())
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Character/Mannequin"))
    times = range(int(stage.GetStartTimeCode()), int(stage.GetEndTimeCode()) + 1)
    return np.array([np.array(mesh.GetPointsAttr().Get(t))[:, 1].min() for t in times])


@pytest.mark.parametrize("ankle_m, toe_m", [(0.09, 0.0), (0.10, 0.05)])   # HumanML3D's feet; a real actor's
def test_a_standing_foots_sole_is_on_the_floor(tmp_path, monkeypatch, ankle_m, toe_m):
    import pgr2m.exporters.rig as rig_mod
    import pgr2m.exporters.usd as usd_mod

    m = _standing(ankle_m, toe_m)
    low = _lowest(export(m, tmp_path / "soles.usda"))
    assert np.abs(low).max() < 0.005, (low.min(), low.max())
    cut = rig_mod.mannequin_for
    monkeypatch.setattr(usd_mod, "mannequin_for", lambda rig, segments=12: cut(rig, segments, soles=False))
    before = _lowest(export(m, tmp_path / "cut.usda"))
    assert np.abs(before).min() > 0.01                          # (the rest pose's cut: under, or over the floor)
