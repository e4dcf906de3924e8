"""Offscreen rendering (pyrender): MP4, GIF, PNG. Installed as ``pgr2m.render``."""
