"""Write T2M motions as Bandai-Namco-style BVH text (position + rotation channels on every joint, centimetres).

With zero rotations and per-joint position channels, the file's FK reproduces the given world positions exactly,
so import tests can compare against the motion they started from.
"""

from __future__ import annotations

import numpy as np

from pgr2m.geometry.skeleton import T2M

# Bandai Namco joint → T2M joint (joint_Root sits on the floor under the hips)
BN_JOINTS = [
    ("joint_Root", None, None), ("Hips", "joint_Root", "pelvis"), ("Spine", "Hips", "spine1"),
    ("Chest", "Spine", "spine3"), ("Neck", "Chest", "neck"), ("Head", "Neck", "head"),
    ("Shoulder_L", "Chest", "left_collar"), ("UpperArm_L", "Shoulder_L", "left_shoulder"),
    ("LowerArm_L", "UpperArm_L", "left_elbow"), ("Hand_L", "LowerArm_L", "left_wrist"),
    ("Shoulder_R", "Chest", "right_collar"), ("UpperArm_R", "Shoulder_R", "right_shoulder"),
    ("LowerArm_R", "UpperArm_R", "right_elbow"), ("Hand_R", "LowerArm_R", "right_wrist"),
    ("UpperLeg_L", "Hips", "left_hip"), ("LowerLeg_L", "UpperLeg_L", "left_knee"),
    ("Foot_L", "LowerLeg_L", "left_ankle"), ("Toes_L", "Foot_L", "left_foot"),
    ("UpperLeg_R", "Hips", "right_hip"), ("LowerLeg_R", "UpperLeg_R", "right_knee"),
    ("Foot_R", "LowerLeg_R", "right_ankle"), ("Toes_R", "Foot_R", "right_foot"),
]


def bandai_namco_bvh(positions_m: np.ndarray, fps: float = 30.0, root: str = "floor",
                     end_site_cm: float = 0.0) -> str:
    """(T, 22, 3) metres → BVH text in the Bandai Namco layout (centimetres).

    ``root``: "floor" — joint_Root on the floor under the hips, following them; "origin" — joint_Root stays at
    the origin while Hips travels (as the real Bandai Namco files); "none" — no joint_Root, Hips is the root and
    carries the body. Leaves end in an End Site ``end_site_cm`` along +Y (0: a zero offset, as the real files).
    """
    t = positions_m.shape[0]
    layout = BN_JOINTS if root != "none" else [
        (n, None if p == "joint_Root" else p, j) for n, p, j in BN_JOINTS[1:]
    ]
    world = {}
    for name, _parent, t2m in layout:
        if t2m is None:
            p = positions_m[:, 0].copy()
            p[:, 1] = 0.0
            if root == "origin":
                p[:] = 0.0
            world[name] = p * 100.0
        else:
            world[name] = positions_m[:, T2M.joint_names.index(t2m)] * 100.0
    children: dict[str | None, list[str]] = {}
    for name, parent, _ in layout:
        children.setdefault(parent, []).append(name)
    parent_of = {n: p for n, p, _ in layout}
    lines: list[str] = ["HIERARCHY"]
    order: list[str] = []

    def emit(name: str, depth: int) -> None:
        ind = "  " * depth
        lines.append(f"{ind}{'ROOT' if depth == 0 else 'JOINT'} {name}")
        lines.append(f"{ind}{{")
        par = parent_of[name]
        off = world[name][0] - (world[par][0] if par else 0.0)
        lines.append(f"{ind}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        order.append(name)
        kids = children.get(name, [])
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET 0 {end_site_cm:g} 0")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    emit(layout[0][0], 0)
    lines += ["MOTION", f"Frames: {t}", f"Frame Time: {1.0 / fps:.7f}"]
    for f in range(t):
        vals = []
        for name in order:
            par = parent_of[name]
            local = world[name][f] - (world[par][f] if par else 0.0)
            vals += [f"{v:.5f}" for v in local] + ["0", "0", "0"]
        lines.append(" ".join(vals))
    return "\n".join(lines) + "\n"
