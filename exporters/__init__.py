"""Motion exporters: USD (UsdSkel), BVH, glTF/GLB. Installed as ``pgr2m.exporters``."""
