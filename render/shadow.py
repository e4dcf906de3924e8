"""The planar shadow: the figures' silhouette seen along the key light, rasterised on the CPU into a floor mask.

The floor's shader (:mod:`pgr2m.render.floor`) reads the mask.

A directional light projects a point P onto the floor (y = 0) along its direction d; with u, v an orthonormal
basis of the plane ⊥ d, that floor point has the same (u·P, v·P) as P itself, because the projection moves P only
along d. So the shadow, expressed in (u, v) coordinates of the floor, is exactly the orthographic silhouette of the
figures seen along d — in which a capsule of radius r is a 2-D stadium of radius r and a sphere a disc. The mask
is the union (maximum) of those shapes' coverages, with an edge ramp ``softness`` metres wide (a penumbra), drawn
in a window that follows the figures and snaps to whole texels so the drawing does not shimmer as it moves.

This replaces shadow mapping (a depth pass from the light and 3×3 filtered look-ups on every shaded fragment,
≈ 60 % of a 960×960 frame on llvmpipe) by ≈ 2 ms of NumPy and one texture look-up per floor fragment. What it
does not do: figures cast no shadow on themselves or on each other; only the floor is shadowed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from pgr2m.errors import InputError

__all__ = ["LightFrame", "Casters", "ShadowWindow", "shadow_window", "shadow_mask"]


class Casters(NamedTuple):
    """Shadow-casting capsules of one frame.

    Segment ends ``a``, ``b`` (N, 3) in metres and radii ``r`` (N,); a sphere is a capsule with a = b.
    """

    a: np.ndarray
    b: np.ndarray
    r: np.ndarray


@dataclass(frozen=True)
class LightFrame:
    """The plane ⊥ the light direction ``d`` (unit, pointing down): ``u``, ``v`` orthonormal in it."""

    d: np.ndarray
    u: np.ndarray
    v: np.ndarray

    @staticmethod
    def of(direction: np.ndarray) -> LightFrame:
        """Build the frame of a light shining along ``direction`` (pointing down)."""
        d = np.asarray(direction, np.float64)
        d = d / np.linalg.norm(d)
        if d[1] > -0.05:
            raise InputError(f"the key light must point down onto the floor; got direction {d.tolist()}")
        u = np.cross(d, [0.0, 0.0, 1.0])
        u /= np.linalg.norm(u)
        v = np.cross(u, d)
        return LightFrame(d, u, v)

    def project(self, p: np.ndarray) -> np.ndarray:
        """Points (..., 3) → their (u, v) coordinates (..., 2)."""
        return np.stack((p @ self.u, p @ self.v), -1)

    def floor_point(self, uv: np.ndarray) -> np.ndarray:
        """(u, v) coordinates (..., 2) → the floor points (y = 0) that have them (..., 3)."""
        p = uv[..., :1] * self.u + uv[..., 1:] * self.v
        return p - (p[..., 1:2] / self.d[1]) * self.d


class ShadowWindow(NamedTuple):
    """The mask's extent.

    ``texel`` metres a side, ``shape`` (rows along v, columns along u) and, per frame, the (u, v) of its corner
    texel's outer corner, ``origin`` (T, 2), multiples of ``texel``.
    """

    texel: float
    shape: tuple[int, int]
    origin: np.ndarray


def shadow_window(
    frame: LightFrame, casters: list[Casters], softness: float, texel: float = 0.005, max_texels: int = 1024
) -> ShadowWindow:
    """Place a window per frame that holds every caster's silhouette plus its penumbra, one size for the clip.

    ``casters``: per frame t, all figures' capsules. The texel is ``texel`` metres unless the silhouette would
    then need more than ``max_texels`` a side (wide grids), in which case it grows to fit.
    """
    lo = np.empty((len(casters), 2))
    hi = np.empty((len(casters), 2))
    for t, c in enumerate(casters):
        pa, pb = frame.project(c.a), frame.project(c.b)
        lo[t] = np.minimum(pa.min(0), pb.min(0)) - c.r.max()
        hi[t] = np.maximum(pa.max(0), pb.max(0)) + c.r.max()
    margin = softness + 0.02
    extent = (hi - lo).max(0) + 2 * margin  # (2,) u, v
    h = max(texel, float(extent.max()) / max_texels)
    cols, rows = (int(np.ceil(e / h)) + 2 for e in extent)
    centre = (lo + hi) / 2
    origin = np.round((centre - np.array([cols, rows]) * h / 2) / h) * h
    return ShadowWindow(h, (rows, cols), origin)


def shadow_mask(
    frame: LightFrame, casters: Casters, window: ShadowWindow, t: int, softness: float
) -> np.ndarray:
    """Rasterise the silhouette's coverage (rows, cols) float32 in [0, 1] for frame ``t``.

    Per capsule, 1 inside radius r − softness/2 of its segment falling linearly to 0 at r + softness/2; the
    union is the maximum.
    """
    rows, cols = window.shape
    h = window.texel
    out = np.zeros((rows, cols), np.float32)
    pa = (frame.project(casters.a) - window.origin[t]) / h  # in texels from the window's corner
    pb = (frame.project(casters.b) - window.origin[t]) / h
    rad = casters.r / h
    soft = max(softness / h, 1e-3)
    reach = rad + soft / 2
    lo = np.floor(np.minimum(pa, pb) - reach[:, None]).astype(int)
    hi = np.ceil(np.maximum(pa, pb) + reach[:, None]).astype(int) + 1
    lo = np.clip(lo, 0, [cols, rows])
    hi = np.clip(hi, 0, [cols, rows])
    for k in range(len(rad)):
        (c0, r0), (c1, r1) = lo[k], hi[k]
        if c1 <= c0 or r1 <= r0:
            continue
        x = np.arange(c0, c1) + 0.5 - pa[k, 0]  # texel centres relative to the segment's start
        y = np.arange(r0, r1)[:, None] + 0.5 - pa[k, 1]
        seg = pb[k] - pa[k]
        n2 = float(seg @ seg)
        if n2 > 1e-12:
            s = np.clip((x * seg[0] + y * seg[1]) / n2, 0.0, 1.0)
            dx, dy = x - s * seg[0], y - s * seg[1]
        else:
            dx, dy = x, y
        cov = np.clip((reach[k] - np.sqrt(dx * dx + dy * dy)) / soft, 0.0, 1.0).astype(np.float32)
        np.maximum(out[r0:r1, c0:c1], cov, out=out[r0:r1, c0:c1])
    return out
