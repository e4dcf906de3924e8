"""Data: motion files in, the HumanML3D representation, datasets.

* :mod:`pgr2m.data.bvh` — BVH reader and its forward kinematics
* :mod:`pgr2m.data.retarget` — joint-map profiles (Bandai Namco, CMU, Mixamo) onto the 22-joint skeleton
* :mod:`pgr2m.data.features` — joints (T, J, 3) ↔ HumanML3D features (T, F = 263)
* :mod:`pgr2m.data.recovery` — features → joints in NumPy (the torch-free twin, for reading feature files)
* :mod:`pgr2m.data.captions` — captions for imported clips
* :mod:`pgr2m.data.importer` — ``pgr2m data import-bvh``: BVH → the HumanML3D folder layout
* :mod:`pgr2m.data.import_sources` — the files, folders and archives an import reads, and their clip ids
* :mod:`pgr2m.data.dataset` — loaders over that layout
* :mod:`pgr2m.data.motion_io` — ``load_motion``: any MOTION argument (npz, npy, bvh) → ``Motion``
* :mod:`pgr2m.data.procedural` — small procedural clips for tests and the model-less demo
"""

__all__ = ["bvh", "retarget", "features", "recovery", "captions", "importer", "import_sources", "dataset", "motion_io",
           "procedural"]
