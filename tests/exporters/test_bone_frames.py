"""Joint frames along the bones (glTF, USD, FBX): every joint's +Y points down its bone, and nothing moves.

Blender draws a glTF, USD or FBX bone along its joint's +Y; with BVH's identity frames the thighs pointed up into
the torso (an audit). Checked on the rig and through the files themselves (the GLB's nodes and inverse bind
matrices read here from the spec; the USD's rest pose through usd-core's UsdSkel).
"""

from __future__ import annotations

import numpy as np
import pytest
from gltf_reader import _accessor, _load
from motion_cases import CASES

from pgr2m.exporters import export, prepare
from pgr2m.exporters.bone_frames import PAST_CHILD_RAD, bone_frames
from pgr2m.geometry.kinematics_np import children
from pgr2m.geometry.rotations_np import qrot, quat_to_matrix


def _along(frames_y: np.ndarray, rest: np.ndarray, parents, translating=()) -> float:
    """The largest angle (rad) between a joint's +Y and the bone it should point down (its best child's)."""
    kids = children(parents)
    worst = 0.0
    for j, p in enumerate(parents):
        bones = [(c, rest[c] - rest[j]) for c in kids[j] if np.linalg.norm(rest[c] - rest[j]) > 1e-9]
        if not bones and p >= 0:
            bones = [(-1, rest[j] - rest[p])]
        if not bones:
            continue
        best = min(np.arccos(np.clip(frames_y[j] @ (b / np.linalg.norm(b)), -1.0, 1.0))
                   - (PAST_CHILD_RAD if c in translating else 0.0) for c, b in bones)
        worst = max(worst, float(best))
    return worst


@pytest.mark.parametrize("name", sorted(CASES))
def test_joints_keep_their_places_and_point_down_their_bones(name):
    rig = prepare(CASES[name], "unreal" if name == "walk" else None)       # the walk with a ground root
    turned = bone_frames(rig)
    np.testing.assert_allclose(turned.world_positions(), rig.world_positions(), atol=1e-9)
    np.testing.assert_allclose(turned.rest_world_positions(), rig.rest_world_positions(), atol=1e-9)
    y = qrot(turned.rest_rotations, np.array([0.0, 1.0, 0.0]))
    assert _along(y, turned.rest_world_positions(), turned.parents, turned.animated_translation) < 1e-6
    bvh_frames = qrot(np.tile([1.0, 0.0, 0.0, 0.0], (rig.num_joints, 1)), np.array([0.0, 1.0, 0.0]))
    assert _along(bvh_frames, rig.rest_world_positions(), rig.parents) > 1.5        # (the legs, before: 180°)
    assert bone_frames(turned) is turned


def test_the_glb_rest_pose_and_inverse_binds_carry_the_frames(tmp_path):
    m = CASES["walk"]
    doc, binary = _load(export(m, tmp_path / "w.glb"))
    skin = doc["skins"][0]
    ibm = _accessor(doc, binary, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    nodes = doc["nodes"]
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    world = {}

    def rest_world(i: int) -> np.ndarray:                               # the nodes' rest TRS, composed
        if i not in world:
            n = nodes[i]
            local = np.eye(4)
            x, y, z, w = n.get("rotation", [0.0, 0.0, 0.0, 1.0])
            local[:3, :3] = quat_to_matrix(np.array([w, x, y, z]))
            local[:3, 3] = n.get("translation", [0.0, 0.0, 0.0])
            world[i] = (rest_world(parent[i]) if i in parent else np.eye(4)) @ local
        return world[i]

    joints = skin["joints"]
    mats = np.array([rest_world(i) for i in joints])
    np.testing.assert_allclose(ibm @ mats, np.tile(np.eye(4), (len(joints), 1, 1)), atol=1e-5)  # bind = rest
    rest = mats[:, :3, 3]
    parents = [joints.index(parent[i]) if parent.get(i) in joints else -1 for i in joints]
    assert _along(mats[:, :3, 1], rest, parents, translating=(0,)) < 1e-5


def test_the_usd_rest_pose_points_joints_down_their_bones(tmp_path):
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(export(CASES["walk"], tmp_path / "w.usda")))
    root = UsdSkel.Root(stage.GetDefaultPrim())
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(root.GetPath().AppendChild("Skeleton"))))
    mats = np.array([np.array(m) for m in query.ComputeJointWorldTransforms(UsdGeom.XformCache(), True)])
    rest = mats[:, 3, :3]                                  # row-vector matrices: the translation is the last row
    parents = list(query.GetTopology().GetParentIndices())
    assert _along(mats[:, 1, :3], rest, parents, translating=(0,)) < 1e-5
    binds = np.array([np.array(m) for m in UsdSkel.Skeleton(query.GetSkeleton()).GetBindTransformsAttr().Get()])
    np.testing.assert_allclose(binds, mats, atol=1e-5)                    # bind = rest (world)
