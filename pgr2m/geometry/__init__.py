"""Geometry: the project's conventions and the kinematics every other part builds on.

It imports nothing else of pgr2m but :mod:`pgr2m.errors`.

* :mod:`pgr2m.geometry.rotations` — quaternions ``(w, x, y, z)``, Euler orders, 6D rotations; metres, Y up,
  +Z forward, stated once
* :mod:`pgr2m.geometry.rotations_np` — the same conventions in NumPy, for the torch-free paths (export, BVH)
* :mod:`pgr2m.geometry.kinematics` — forward kinematics over a parent table (torch)
* :mod:`pgr2m.geometry.kinematics_np` — the same in NumPy, the rest pose and the child lists of a parent table
  (the one copy every torch-free user calls; tested against the torch one)
* :mod:`pgr2m.geometry.ik` — inverse kinematics: a rig (rest offsets, local rotations, translating root children)
  fitted to joint positions, exact for a rig's positions
* :mod:`pgr2m.geometry.realise` — project joint positions onto what that rig reproduces (generated motions)
* :mod:`pgr2m.geometry.skeleton` — ``Skeleton`` (names, parents, offsets) and the T2M / KIT skeletons
* :mod:`pgr2m.geometry.limb_ik` — two-bone inverse kinematics (arms and legs reaching for a target)
* :mod:`pgr2m.geometry.time_filters` — filters along time in NumPy: zero-phase Butterworth low-pass, Gaussian,
  running minimum (no ``scipy.signal`` / ``scipy.ndimage`` at start-up)
"""

__all__ = ["rotations", "rotations_np", "kinematics", "kinematics_np", "ik", "realise", "skeleton", "limb_ik",
           "time_filters"]
