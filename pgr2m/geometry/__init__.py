"""Geometry: the project's conventions and the kinematics every other part builds on (imports nothing else of pgr2m
but :mod:`pgr2m.errors`).

* :mod:`pgr2m.geometry.rotations` — quaternions ``(w, x, y, z)``, Euler orders, 6D rotations; metres, Y up,
  +Z forward, stated once
* :mod:`pgr2m.geometry.kinematics` — forward kinematics over a parent table
* :mod:`pgr2m.geometry.skeleton` — ``Skeleton`` (names, parents, offsets) and the T2M / KIT skeletons
"""

__all__ = ["rotations", "kinematics", "skeleton"]
