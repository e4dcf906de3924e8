"""``Motion``: the one small record handed from the model to the exporters and the renderer.

A Motion is joint names, parents, world positions (T, J, 3) in metres with Y up, the frame rate, optional local
rotations (T, J, 4) as (w, x, y, z) quaternions (conventions in :mod:`pgr2m.geometry.rotations`), and free-form metadata
(text, seed, backend, model id, …). It is saved and loaded as ``.npz`` without pickles.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pgr2m.errors import InputError
from pgr2m.files import write_bytes_atomic
from pgr2m.geometry.skeleton import T2M, Skeleton

__all__ = ["Motion", "MOTION_FORMAT_VERSION", "MAX_JOINT_M", "frames_for_duration", "resample_positions",
           "frames_around", "positions_at"]

MOTION_FORMAT_VERSION = 1
MAX_JOINT_M = 1e4  # joints farther than 10 km from the origin are not a character's (readers refuse them too)


def frames_around(times: np.ndarray, num_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the frames before and after each fractional frame time (n,) of ``num_frames``, and how far between.

    (lo, hi, f): frame indices (n,) clipped into the motion and f = times − lo in [0, 1] (a time past the last
    frame is the last frame's, one before the first the first's)."""
    lo = np.clip(np.floor(times).astype(np.int64), 0, num_frames - 1)
    hi = np.minimum(lo + 1, num_frames - 1)
    return lo, hi, np.clip(times - lo, 0.0, 1.0)


def positions_at(positions: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``positions`` (T, J, 3) at fractional frame ``times`` (n,): linearly between the two frames around each.

    A whole frame's time gives that frame exactly."""
    lo, hi, f = frames_around(times, positions.shape[0])
    w = f[:, None, None].astype(positions.dtype)
    return positions[lo] * (1 - w) + positions[hi] * w


def frames_for_duration(num_frames: int, fps_in: float, fps_out: float) -> int:
    """Return the frames at ``fps_out`` of a clip of ``num_frames`` at ``fps_in``, keeping its duration T / fps.

    80 frames at 20 fps are 96 at 24 and 120 at 30 (the exporters' and retargeting's ``fps``; the last frames
    hold the last pose, as :func:`resample_positions` with ``num_frames`` does)."""
    return max(int(round(num_frames * fps_out / fps_in)), 1)


def resample_positions(positions: np.ndarray, fps_in: float, fps_out: float,
                       num_frames: int | None = None) -> np.ndarray:
    """Linear interpolation in time of (T, J, 3) sampled at ``fps_in`` onto frames i / ``fps_out``.

    By default the output covers the same duration (⌊(T − 1) · fps_out / fps_in⌋ + 1 frames); with ``num_frames``
    it has exactly that many, holding the last pose past the end.
    """
    t = positions.shape[0]
    if num_frames is None:
        if t < 2 or abs(fps_in - fps_out) < 1e-9 * fps_out:
            return positions
        num_frames = int(np.floor((t - 1) / fps_in * fps_out + 1e-6)) + 1
    return positions_at(positions, np.clip(np.arange(num_frames) * (fps_in / fps_out), 0, t - 1))


@dataclass(frozen=True)
class Motion:
    """A skeletal motion. ``positions`` (T, J, 3) float32 metres, Y up; ``rotations`` (T, J, 4) or None."""

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    positions: np.ndarray
    fps: float
    rotations: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    up_axis: str = "Y"
    units: str = "m"

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float32)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "joint_names", tuple(str(n) for n in self.joint_names))
        object.__setattr__(self, "parents", tuple(int(p) for p in self.parents))
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise InputError(f"Motion positions must have shape (T, J, 3); got {pos.shape}")
        t, j, _ = pos.shape
        if len(self.joint_names) != j or len(self.parents) != j:
            raise InputError(
                f"Motion has {j} joints in positions but {len(self.joint_names)} names and {len(self.parents)} parents"
            )
        for i, p in enumerate(self.parents):
            if not (p == -1 and i == 0) and not (0 <= p < i):
                raise InputError(
                    f"Motion parents must list the root (-1) first and every parent before its child; "
                    f"joint {i} ({self.joint_names[i]}) has parent {p}"
                )
        self.check_values()
        if not (self.fps > 0 and np.isfinite(self.fps)):
            raise InputError(f"Motion fps must be a positive number; got {self.fps}")
        if self.rotations is not None:
            rot = np.asarray(self.rotations, dtype=np.float32)
            if rot.shape != (t, j, 4):
                raise InputError(f"Motion rotations must have shape {(t, j, 4)}; got {rot.shape}")
            object.__setattr__(self, "rotations", rot)
        if self.up_axis != "Y" or self.units != "m":
            raise InputError("Motion positions are always metres with Y up; convert at the format boundary")

    def check_values(self) -> None:
        """Raise InputError where a position is NaN/inf or a joint farther than :data:`MAX_JOINT_M` from the origin.

        The constructor checks; so do the exporters and the renderer, for positions changed in place since."""
        pos = self.positions
        if not np.isfinite(pos).all():
            bad = np.argwhere(~np.isfinite(pos))[0]
            raise InputError(f"Motion positions contain NaN/inf (first at frame {bad[0]}, joint {bad[1]})")
        far = np.abs(pos) > MAX_JOINT_M
        if far.any():
            bad = np.argwhere(far)[0]
            raise InputError(f"Motion positions reach {float(np.abs(pos).max()):.3g} m (first at frame {bad[0]}, "
                             f"joint {bad[1]}); expected joints within {MAX_JOINT_M:g} m of the origin (metres?)")

    # ------------------------------------------------------------------ constructors and views
    @classmethod
    def from_joints(
        cls, positions: np.ndarray, fps: float = 20.0, skeleton: Skeleton = T2M, **metadata: Any
    ) -> Motion:
        """Make a motion on a known skeleton (default HumanML3D's 22 joints) from positions (T, J, 3)."""
        return cls(skeleton.joint_names, skeleton.parents, np.asarray(positions), float(fps), metadata=dict(metadata))

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.positions.shape[0])

    @property
    def num_joints(self) -> int:
        """Number of joints J."""
        return int(self.positions.shape[1])

    @property
    def duration_s(self) -> float:
        """Length in seconds: T / fps."""
        return self.num_frames / self.fps

    def resampled(self, fps: float) -> Motion:
        """Return the same motion at ``fps`` (positions interpolated linearly; rotations are dropped)."""
        if abs(fps - self.fps) < 1e-9 * fps:
            return self
        return replace(self, positions=resample_positions(self.positions, self.fps, fps), fps=float(fps),
                       rotations=None)

    def with_metadata(self, **extra: Any) -> Motion:
        """Return a copy whose metadata has ``extra`` added (replacing keys of the same name)."""
        return replace(self, metadata={**self.metadata, **extra})

    def frames(self, start: int, stop: int) -> Motion:
        """Return frames ``start:stop`` (positions and, if present, rotations)."""
        rot = None if self.rotations is None else self.rotations[start:stop]
        return replace(self, positions=self.positions[start:stop], rotations=rot)

    # ------------------------------------------------------------------ .npz
    def to_npz_bytes(self) -> bytes:
        """Serialise to the bytes of a versioned ``.npz`` (no pickle; metadata as JSON), deterministic."""
        arrays: dict[str, np.ndarray] = {
            "format_version": np.array(MOTION_FORMAT_VERSION, dtype=np.int64),
            "joint_names": np.array(self.joint_names, dtype=np.str_),
            "parents": np.array(self.parents, dtype=np.int64),
            "positions": self.positions,
            "fps": np.array(self.fps, dtype=np.float64),
            "metadata_json": np.array(json.dumps(self.metadata, sort_keys=True, default=_json_default)),
        }
        if self.rotations is not None:
            arrays["rotations"] = self.rotations
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        return buf.getvalue()

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``path`` (.npz) atomically."""
        return write_bytes_atomic(path, self.to_npz_bytes())

    @classmethod
    def load(cls, path: str | os.PathLike) -> Motion:
        """Read a motion ``.npz`` written by :meth:`save`; an InputError names what is wrong with the file."""
        path = Path(path)
        try:
            if Path(path).is_file() and not zipfile.is_zipfile(path):   # numpy took it for a pickle and said so
                raise InputError(f"{path}: not an .npz (zip) archive; expected an .npz written by Motion.save")
            with np.load(path, allow_pickle=False) as z:
                missing = {"joint_names", "parents", "positions", "fps"} - set(z.files)
                if missing:
                    raise InputError(
                        f"{path}: not a pgr2m Motion file (missing {', '.join(sorted(missing))}); "
                        "expected an .npz written by Motion.save"
                    )
                version = int(z["format_version"]) if "format_version" in z.files else 1
                if version > MOTION_FORMAT_VERSION:
                    raise InputError(f"{path}: Motion format version {version} is newer than this pgr2m reads "
                                     f"({MOTION_FORMAT_VERSION})")
                meta = json.loads(str(z["metadata_json"])) if "metadata_json" in z.files else {}
                if not isinstance(meta, dict):
                    raise InputError(f"{path}: metadata_json holds a {type(meta).__name__}; expected a JSON object")
                if z["fps"].shape != () or not np.issubdtype(z["fps"].dtype, np.number):
                    raise InputError(f"{path}: fps has shape {z['fps'].shape} and dtype {z['fps'].dtype}; "
                                     "expected one number")
                if z["positions"].ndim != 3 or not np.issubdtype(z["positions"].dtype, np.floating):
                    raise InputError(f"{path}: positions have shape {z['positions'].shape} and dtype "
                                     f"{z['positions'].dtype}; expected floats of shape (T, J, 3)")
                if z["joint_names"].ndim != 1 or z["parents"].ndim != 1:
                    raise InputError(f"{path}: joint_names and parents must be 1-D lists")
                return cls(
                    tuple(z["joint_names"].tolist()),
                    tuple(z["parents"].tolist()),
                    z["positions"],
                    float(z["fps"]),
                    rotations=z["rotations"] if "rotations" in z.files else None,
                    metadata=meta,
                )
        except FileNotFoundError:
            raise InputError(f"{path}: no such file") from None
        except IsADirectoryError:
            raise InputError(f"{path}: is a folder; expected a Motion .npz file") from None
        except InputError:
            raise
        except Exception as exc:  # noqa: BLE001 - zero-byte, truncated or foreign files are the user's input
            msg = str(exc).splitlines()[0][:200] if str(exc) else "truncated or empty"
            raise InputError(f"{path}: cannot read as a Motion .npz ({type(exc).__name__}: {msg}); expected an "
                             ".npz written by Motion.save") from None


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"metadata value of type {type(obj).__name__} is not JSON-serialisable")
