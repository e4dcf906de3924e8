"""The mannequin's soles where the motion stands: a planted foot's underside flat on the floor.

The mannequin is built in the rest pose, its feet cut flat at the rest pose's lowest joint; but a foot stands
otherwise than it rests. HumanML3D's rest foot is level with the ankle, while a standing foot's ankle is some 10 cm
over the floor and its toe joint on it; a real actor's toe joint stands 2–4 cm up. Skinned, the generated walk's
mannequin went down to 33 mm under the floor (more than 5 mm on 158 of its 176 frames), a standing wave 15–30 mm
under on every frame, and a Bandai Namco walk's feet hung 15–44 mm over it, never touching (an audit: UsdSkel's
own skinning and Blender's importers agreed).

:func:`stand_soles` finds, for each foot (the joint driving the bone to one of the two lowest chain ends, those
under :data:`TOE_LOW_M` on a tenth of the frames: the ankle over its toe), the frames where it stands flat (its
joint and its toe within :data:`FLAT_M` of the lowest they go, the toe slower than :data:`STILL_MPS`), and there
the floor's plane in the foot's rest frame. The foot's own vertices (those it drives most) under that plane are
lifted onto it and those facing down are brought down to it: a sole, flat on the floor wherever the foot stands
flat, a heel under the ankle, springing up ahead of the toe joint (:data:`TOE_SPRING_DEG`). The foot's pitch
varies while it stands, so the plane is then moved by the median of the posed sole's lowest point over those
frames. A foot that never stands flat, or stands far from the floor (a motion not on y = 0), keeps the rest
pose's cut. docs/exporters.md ("The mannequin") has the measures.

Shapes: T frames, J joints, V vertices; quaternions (w, x, y, z). Lengths in the rig's units.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pgr2m.exporters.mannequin import Mesh
from pgr2m.geometry.kinematics_np import children as child_lists
from pgr2m.geometry.kinematics_np import descendants
from pgr2m.geometry.rotations_np import qinv, qmul, qrot, quat_to_matrix

__all__ = ["stand_soles", "FLAT_M", "STILL_MPS", "MAX_ANKLE_M", "MIN_FLAT_FRAMES", "TOE_LOW_M", "TOE_SPRING_DEG"]

FLAT_M = 0.02           # a foot stands flat where its joint and its toe are this close to the lowest they go …
STILL_MPS = 0.2         # … and its toe moves slower than this
MAX_ANKLE_M = 0.3       # a foot standing with its joint higher over y = 0 than this is not on that floor
MIN_FLAT_FRAMES = 3     # fewer flat frames: the rest pose's cut stays
TOE_LOW_M = 0.12        # a foot's end: a leaf joint at least this low on a tenth of the frames (the two lowest)
TOE_SPRING_DEG = 30.0   # ahead of the toe joint the sole rises at this angle (a shoe's toe spring)
FACING_DOWN = 0.5       # a vertex whose normal points this much down (cos) is on the underside


def stand_soles(mesh: Mesh, rest: np.ndarray, parents: Sequence[int], positions: np.ndarray,
                rotations: np.ndarray, rest_rotations: np.ndarray | None, up: np.ndarray,
                meters_per_unit: float, fps: float) -> Mesh:
    """Return ``mesh`` (rest pose, joint indices into ``rest``) with each foot's sole on the floor where it stands.

    ``positions`` (T, J, 3) and ``rotations`` (T, J, 4) are the joints' world transforms per frame,
    ``rest_rotations`` (J, 4) their rest world rotations (None: the identity), ``up`` (3,) the up axis, ``fps``
    the frame rate; the floor is the plane through the origin across ``up``."""
    rest = np.asarray(rest, dtype=np.float64)
    unit = 1.0 / meters_per_unit
    up = np.asarray(up, dtype=np.float64)
    kids = child_lists(parents)
    if positions.shape[0] < 2:
        return mesh
    lifted = positions @ up                                          # (T, J) heights over the floor
    leaves = [k for k in range(len(parents)) if not kids[k] and parents[k] >= 0
              and np.percentile(lifted[:, k], 10) < TOE_LOW_M * unit]
    toes = sorted(leaves, key=lambda k: float(np.median(lifted[:, k])))[:2]   # the two lowest: the feet's
    if not toes:
        return mesh
    turn = np.asarray(rotations, dtype=np.float64)                    # rest → posed, per joint and frame
    if rest_rotations is not None:
        turn = qmul(turn, qinv(np.asarray(rest_rotations, dtype=np.float64))[None])
    dominant = mesh.joint_indices[np.arange(mesh.joint_indices.shape[0]), mesh.joint_weights.argmax(axis=1)]
    verts = mesh.vertices.astype(np.float64)
    normals = mesh.normals.astype(np.float64)
    for d in sorted({parents[k] for k in toes}):
        below = descendants(parents, d)
        foot = [k for k in below if k in toes]
        pace = np.linalg.norm(np.diff(positions[:, foot], axis=0), axis=-1).max(axis=1)   # (T − 1,) per frame
        still = np.concatenate(([pace[0]], pace)) < STILL_MPS * unit / fps
        flat = np.all(lifted[:, [d, *foot]] - lifted[:, [d, *foot]].min(axis=0) < FLAT_M * unit, axis=1) & still
        if flat.sum() < MIN_FLAT_FRAMES or lifted[flat, d].mean() > MAX_ANKLE_M * unit:
            continue
        n = qrot(qinv(turn[flat, d]), np.broadcast_to(up, (int(flat.sum()), 3)))   # the floor's up, rest frame
        n = n.mean(axis=0)
        n /= np.linalg.norm(n)
        h = float(lifted[flat, d].mean())                            # the foot's joint over the floor there
        mine = np.isin(dominant, [d, *below])                          # the foot's own vertices
        moved, nm = _sole(verts[mine], normals[mine], rest, d, foot, n, h)
        # the foot's pitch varies from frame to frame where it stands: its lowest point, posed, was under the
        # floor by some millimetres at the median (a standing wave's 2.9); the sole goes up or down by that
        posed = np.einsum("tab,vb->tva", quat_to_matrix(turn[flat, d]), moved - rest[d]) + positions[flat, d][:, None]
        h += float(np.median((posed @ up).min(axis=1)))
        verts[mine], normals[mine] = _sole(verts[mine], normals[mine], rest, d, foot, n, h)
    return mesh._replace(vertices=verts.astype(np.float32), normals=normals.astype(np.float32))


def _sole(verts: np.ndarray, normals: np.ndarray, rest: np.ndarray, d: int, foot: list[int], n: np.ndarray,
          h: float) -> tuple[np.ndarray, np.ndarray]:
    """Give the foot's vertices (V, 3) and normals a sole on the plane ``h`` below joint ``d`` along ``n``.

    Vertices under the plane are lifted onto it and those facing down brought down to it; ahead of each toe
    joint the sole springs up at :data:`TOE_SPRING_DEG`, as a shoe's: the foot rolls over its toe joint as it
    pushes off, and a flat sole ahead of it went through the floor (a walk's: 21 mm)."""
    moved, nm = verts.copy(), normals.copy()
    s = (moved - rest[d]) @ n + h                                    # each vertex's height when standing flat
    under = (s < 0) | ((nm @ n) < -FACING_DOWN)
    moved[under] -= s[under, None] * n
    nm[under] = -n
    for t in foot:
        forward = rest[t] - rest[d]
        forward = forward - (forward @ n) * n
        if np.linalg.norm(forward) < 1e-12:
            continue
        forward /= np.linalg.norm(forward)
        pivot = rest[t] - ((rest[t] - rest[d]) @ n + h) * n                # the toe joint, down on the sole
        ahead = (moved - pivot) @ forward
        need = np.tan(np.radians(TOE_SPRING_DEG)) * ahead - ((moved - rest[d]) @ n + h)
        lift = (ahead > 0) & (need > 0)
        moved[lift] += need[lift, None] * n
    return moved, nm
