"""A robust BVH reader and its forward kinematics.

Reads any rotation channel order per joint, position channels on any joint (they replace that joint's OFFSET, as
most tools do), End Sites, CRLF line ends, tabs and blank lines. A malformed file raises :class:`BVHError` naming the
file and line, and so does one outside sane limits (:data:`LIMITS`: file size, hierarchy depth and joint count,
frame time, duration, the magnitude of offsets and channel values), so nothing downstream sizes memory or
statistics from a hostile file. Rotation channels are intrinsic in the listed order (``Zrotation Xrotation
Yrotation`` means
``Rz @ Rx @ Ry``, see :mod:`pgr2m.geometry.rotations`), in degrees.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pgr2m.errors import InputError
from pgr2m.geometry.kinematics_np import children, forward_kinematics_np
from pgr2m.geometry.rotations_np import euler_to_quat, qrot
from pgr2m.motion import Motion

__all__ = ["BVHError", "BVHJoint", "BVHClip", "BVHLimits", "LIMITS", "parse_bvh", "read_bvh"]

_CHANNELS = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")


@dataclass(frozen=True)
class BVHLimits:
    """What a BVH file may contain; anything beyond is refused with the file and line."""

    max_bytes: int = 256 * 2**20  # a 256 MB text file is hours of dense mocap
    max_depth: int = 128  # joints from the root to the deepest leaf
    max_joints: int = 1024
    min_frame_time: float = 1e-4  # 10 000 fps
    max_frame_time: float = 1.0  # 1 fps
    max_seconds: float = 3600.0  # (frames - 1) x Frame Time
    max_abs_value: float = 1e6  # offsets and channel values (file units, degrees)


LIMITS = BVHLimits()


class BVHError(InputError):
    """A malformed BVH file; the message names the file and line."""


@dataclass(frozen=True)
class BVHJoint:
    """One joint of a BVH hierarchy: name, parent index, offset in file units, channels, End Site."""

    name: str
    parent: int  # -1 for the root
    offset: tuple[float, float, float]
    channels: tuple[str, ...]
    end_site: tuple[float, float, float] | None = None  # offset of its End Site, if it has one

    @property
    def rotation_order(self) -> str:
        """The rotation channels' axes in file order, e.g. "ZXY" (intrinsic)."""
        return "".join(c[0].upper() for c in self.channels if c.endswith("rotation"))


def _whole_rate(text: str) -> float:
    """Return a Frame Time's seconds; one that is 1/N s to the digits written (0.0333333) is 1/N exactly.

    Files write 1/30 s rounded (Bandai Namco's 0.0333333): read as it is, the rate was 30.00003 fps, and every
    tool given it (an FBX's time mode, Blender's fps_base 0.999999) put the keys off whole frames (the 63 s
    dance's last at 1900.998). A value that is not such a rounding is kept as written."""
    from decimal import Decimal, InvalidOperation

    value = float(text)
    try:
        exponent = Decimal(text).as_tuple().exponent
    except InvalidOperation:
        return value
    if not isinstance(exponent, int) or exponent >= 0:
        return value
    half = 0.5 * 10.0 ** exponent                      # half the last digit written
    if not LIMITS.min_frame_time <= value <= LIMITS.max_frame_time or half > 1e-4 * value:
        return value                                   # (out of range, NaN included: refused by the caller)
    n = round(1.0 / value)
    if n >= 1 and abs(value - 1.0 / n) <= half * (1 + 1e-9):
        return 1.0 / n                                 # (enough digits that the rounding is the only doubt)
    return value


@dataclass(frozen=True)
class BVHClip:
    """A parsed BVH file: joints (parents first), frame time, and the channel values (T, C) as written."""

    joints: tuple[BVHJoint, ...]
    frame_time: float
    values: np.ndarray  # (T, C) float64, channels in joint order
    source: str = ""

    @property
    def fps(self) -> float:
        """Frames per second: 1 / frame time."""
        return 1.0 / self.frame_time

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.values.shape[0])

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Joint names, parents first."""
        return tuple(j.name for j in self.joints)

    @property
    def parents(self) -> tuple[int, ...]:
        """Parent index of every joint (−1 for the root)."""
        return tuple(j.parent for j in self.joints)

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame local rotations (T, J, 4) and translations (T, J, 3), float64, file units."""
        t = self.num_frames
        rots, trans = [], []
        col = 0
        for j in self.joints:
            block = self.values[:, col : col + len(j.channels)]
            col += len(j.channels)
            tr = np.tile(np.asarray(j.offset, dtype=np.float64), (t, 1))
            ang = []
            for k, ch in enumerate(j.channels):
                if ch.endswith("position"):
                    tr[:, "XYZ".index(ch[0])] = block[:, k]
                else:
                    ang.append(block[:, k])
            angles = np.stack(ang, -1) if ang else np.zeros((t, 0))
            rots.append(euler_to_quat(np.deg2rad(angles), j.rotation_order))  # intrinsic, in the listed order
            trans.append(tr)
        return np.stack(rots, 1), np.stack(trans, 1)

    def world_positions(self, include_end_sites: bool = False) -> np.ndarray:
        """Forward kinematics: (T, J, 3) world positions in file units (plus End Sites appended, if asked)."""
        pos, rot = forward_kinematics_np(*self.local_transforms(), self.parents)
        if include_end_sites:
            ends = [pos[:, i] + qrot(rot[:, i], np.broadcast_to(np.asarray(j.end_site, np.float64), pos[:, i].shape))
                    for i, j in enumerate(self.joints) if j.end_site is not None]
            if ends:
                pos = np.concatenate((pos, np.stack(ends, 1)), 1)
        return pos

    def to_motion(self, scale: float | None = None) -> Motion:
        """Return the clip as a Motion in metres, Y up.

        A Z-up file (:func:`guess_up_axis`: its figure in the first frame stands along Z, as pgr2m's own
        ``--up-axis Z`` export writes it) is turned to Y up; the file units are guessed from the figure's height
        unless ``scale``."""
        pos = self.world_positions()
        meta = {"source": self.source} if self.source else {}
        if pos.shape[0] and guess_up_axis(pos[0], self.parents) == "Z":
            pos = z_up_to_y_up(pos)
            meta["source_up_axis"] = "Z"
        if scale is None:
            scale = guess_scale_to_metres(pos)
        return Motion(self.joint_names, self.parents, (pos * scale).astype(np.float32), self.fps, metadata=meta)


def figure_joints(parents: tuple[int, ...] | list[int]) -> list[int]:
    """Return the joints of a skeleton's figure: from its first joint with more than one child (the hips) down.

    A ground joint above the hips, and the hips' OFFSET, place the figure (a Bandai Namco take starts 4 m out
    along Z) rather than measure it."""
    kids = children(parents)
    top = 0
    while len(kids[top]) == 1:
        top = kids[top][0]
    out, todo = [], [top]
    while todo:
        j = todo.pop()
        out.append(j)
        todo += kids[j]
    return sorted(out)


def guess_up_axis(pose: np.ndarray, parents: tuple[int, ...] | list[int]) -> str:
    """Return "Z" when the figure of ``pose`` (J, 3) stands along Z (its extent there 1.5 × that along Y), else "Y".

    BVH carries no up axis; a figure's first pose is taken to stand (a take that begins lying down along Z in a
    Y-up file would be read as Z up)."""
    ext = np.ptp(np.asarray(pose, dtype=np.float64)[figure_joints(parents)], axis=0)
    return "Z" if ext[2] > 1.5 * ext[1] else "Y"


def z_up_to_y_up(p: np.ndarray) -> np.ndarray:
    """Return points (…, 3) of a Z-up frame in pgr2m's Y-up one: (x, y, z) → (x, z, −y).

    The inverse of the exporters' Y-up → Z-up turn (+90° about X, :func:`pgr2m.exporters.rig.axis_conversion`)."""
    p = np.asarray(p)
    return np.stack((p[..., 0], p[..., 2], -p[..., 1]), axis=-1)


def guess_scale_to_metres(positions: np.ndarray) -> float:
    """Metres per file unit from the figure's height in frame 0: centimetres if it is taller than ~4 units."""
    height = float(np.ptp(positions[0, :, 1])) if positions.size else 0.0
    if height > 400.0:
        return 0.001  # millimetres
    if height > 4.0:
        return 0.01  # centimetres
    return 1.0


# ---------------------------------------------------------------------------------------------- parsing
_NUM = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


class _Lines:
    def __init__(self, text: str, source: str) -> None:
        self.lines = text.lstrip("\ufeff").replace("\r\n", "\n").replace("\r", "\n").split("\n")
        self.i = 0
        self.source = source

    def error(self, msg: str, line: int | None = None) -> BVHError:
        return BVHError(f"{self.source}:{(self.i if line is None else line)}: {msg}")

    def next(self, what: str) -> list[str]:
        while self.i < len(self.lines):
            self.i += 1
            toks = self.lines[self.i - 1].split()
            if toks:
                return toks
        raise self.error(f"unexpected end of file; expected {what}")


def _show(text: str, limit: int = 40) -> str:
    """Quote a token for an error message, cut short (a hostile file can hold one huge token)."""
    return repr(text if len(text) <= limit else text[:limit] + "…")


def _floats(toks: list[str], n: int, lines: _Lines, what: str) -> tuple[float, ...]:
    if len(toks) != n or not all(_NUM.match(t) for t in toks):
        raise lines.error(f"expected {n} numbers for {what}; got {_show(' '.join(toks) or 'nothing')}")
    vals = tuple(float(t) for t in toks)
    if not all(abs(v) <= LIMITS.max_abs_value for v in vals):
        raise lines.error(f"{what} {' '.join(toks)} is out of range; expected finite values within "
                          f"±{LIMITS.max_abs_value:g}")
    return vals


def _parse_joint(lines: _Lines, name: str, parent: int, joints: list[BVHJoint], depth: int = 1) -> None:
    if depth > LIMITS.max_depth:
        raise lines.error(f"the hierarchy is deeper than {LIMITS.max_depth} joints; expected a character skeleton")
    if len(joints) >= LIMITS.max_joints:
        raise lines.error(f"more than {LIMITS.max_joints} joints; expected a character skeleton")
    if lines.next("'{'") != ["{"]:
        raise lines.error(f"expected '{{' after joint {name!r}")
    toks = lines.next("OFFSET")
    if toks[0].upper() != "OFFSET":
        raise lines.error(f"expected OFFSET in joint {_show(name)}; got {_show(toks[0])}")
    offset = _floats(toks[1:], 3, lines, "OFFSET")
    toks = lines.next("CHANNELS")
    channels: tuple[str, ...] = ()
    if toks[0].upper() == "CHANNELS":
        if len(toks) < 2 or not toks[1].isdigit() or int(toks[1]) != len(toks) - 2:
            raise lines.error(f"CHANNELS of joint {name!r} must give a count followed by that many names")
        norm = {c.lower(): c for c in _CHANNELS}
        bad = [c for c in toks[2:] if c.lower() not in norm]
        if bad:
            raise lines.error(f"unknown channel {_show(bad[0])} in joint {_show(name)}; expected "
                              f"{', '.join(_CHANNELS)}")
        channels = tuple(norm[c.lower()] for c in toks[2:])
        if len(set(channels)) != len(channels):
            raise lines.error(f"joint {name!r} lists a channel twice")
        toks = lines.next("JOINT, End Site or '}'")
    index = len(joints)
    joints.append(BVHJoint(name, parent, offset, channels))  # type: ignore[arg-type]
    end_site = None
    while True:
        head = toks[0].upper()
        if head == "}":
            break
        if head == "JOINT":
            if len(toks) < 2:
                raise lines.error("JOINT without a name")
            _parse_joint(lines, " ".join(toks[1:]), index, joints, depth + 1)
        elif head == "END":
            if lines.next("'{'") != ["{"]:
                raise lines.error("expected '{' after End Site")
            t2 = lines.next("OFFSET")
            if t2[0].upper() != "OFFSET":
                raise lines.error(f"expected OFFSET in End Site; got {_show(t2[0])}")
            end_site = _floats(t2[1:], 3, lines, "End Site OFFSET")
            if lines.next("'}'") != ["}"]:
                raise lines.error("expected '}' to close End Site")
        else:
            raise lines.error(f"expected JOINT, End Site or '}}' in joint {_show(name)}; got {_show(toks[0])}")
        toks = lines.next("'}'")
    if end_site is not None:
        j = joints[index]
        joints[index] = BVHJoint(j.name, j.parent, j.offset, j.channels, end_site)  # type: ignore[arg-type]


def parse_bvh(text: str, source: str = "<bvh>") -> BVHClip:
    """Parse BVH text; raises :class:`BVHError` with ``source:line`` on malformed input."""
    if len(text) > LIMITS.max_bytes:
        raise BVHError(f"{source}: {len(text) / 2**20:.0f} MB of text; expected a BVH of at most "
                       f"{LIMITS.max_bytes / 2**20:.0f} MB (split longer takes)")
    lines = _Lines(text, source)
    toks = lines.next("HIERARCHY")
    if toks[0].upper() != "HIERARCHY" or len(toks) != 1:
        raise lines.error(f"expected HIERARCHY at the start; got {_show(' '.join(toks))}")
    toks = lines.next("ROOT")
    if toks[0].upper() != "ROOT" or len(toks) < 2:
        raise lines.error("expected 'ROOT <name>'")
    joints: list[BVHJoint] = []
    _parse_joint(lines, " ".join(toks[1:]), -1, joints)
    toks = lines.next("MOTION")
    if toks[0].upper() != "MOTION" or len(toks) != 1:
        raise lines.error(f"expected MOTION after the hierarchy (one ROOT only); got {_show(' '.join(toks))}")
    toks = lines.next("Frames:")
    if toks[0].lower() != "frames:" or len(toks) != 2 or not toks[1].isdigit():
        raise lines.error("expected 'Frames: <count>'")
    n_frames = int(toks[1])
    toks = lines.next("Frame Time:")
    if len(toks) != 3 or toks[0].lower() != "frame" or toks[1].lower() != "time:" or not _NUM.match(toks[2]):
        raise lines.error("expected 'Frame Time: <seconds>'")
    frame_time = _whole_rate(toks[2])
    if not LIMITS.min_frame_time <= frame_time <= LIMITS.max_frame_time:
        raise lines.error(f"Frame Time {toks[2]} is out of range; expected {LIMITS.min_frame_time:g} to "
                          f"{LIMITS.max_frame_time:g} seconds ({1 / LIMITS.max_frame_time:g} to "
                          f"{1 / LIMITS.min_frame_time:g} fps)")
    if (n_frames - 1) * frame_time > LIMITS.max_seconds:
        raise lines.error(f"{n_frames} frames at {frame_time:g} s last {(n_frames - 1) * frame_time:.6g} s; "
                          f"expected at most {LIMITS.max_seconds:g} s (split longer takes)")
    n_ch = sum(len(j.channels) for j in joints)
    start = lines.i
    rows = [ln for ln in lines.lines[start:] if ln.strip()]
    if len(rows) < n_frames:
        raise lines.error(f"'Frames: {n_frames}' but only {len(rows)} frame lines follow", line=len(lines.lines))
    try:
        values = np.array(" ".join(rows[:n_frames]).split(), dtype=np.float64)
    except ValueError:
        values = None
    if values is None or values.size != n_frames * n_ch:
        # find the offending line for the message
        for k, ln in enumerate(lines.lines[start:], start=start + 1):
            if not ln.strip():
                continue
            parts = ln.split()
            if len(parts) != n_ch:
                raise lines.error(f"frame line has {len(parts)} values; expected {n_ch} (one per channel)", line=k)
            bad = next((p for p in parts if not _NUM.match(p)), None)
            if bad is not None:
                raise lines.error(f"frame line has a non-number {_show(bad)}; expected {n_ch} numbers", line=k)
        raise lines.error("frame data does not match the channel count")
    if len(rows) > n_frames and any(r.split() for r in rows[n_frames:]):
        raise lines.error(f"more frame lines than 'Frames: {n_frames}'", line=len(lines.lines))
    values = values.reshape(n_frames, n_ch)
    finite = np.isfinite(values)
    if not finite.all() or np.abs(values).max(initial=0.0) > LIMITS.max_abs_value:
        bad = np.argwhere(~finite | (np.abs(np.where(finite, values, 0.0)) > LIMITS.max_abs_value))[0]
        raise lines.error(f"frame {bad[0]} channel {bad[1] + 1} is {values[bad[0], bad[1]]:g}; expected finite "
                          f"values within ±{LIMITS.max_abs_value:g}", line=_frame_line(lines, start, int(bad[0])))
    if n_frames == 0:
        raise lines.error("the file has no frames")
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise lines.error(f"joint name {_show(dup)} is used twice")
    return BVHClip(tuple(joints), frame_time, values, source)


def _frame_line(lines: _Lines, start: int, frame: int) -> int:
    """Return the 1-based line number of frame ``frame`` (frame lines start after line ``start``)."""
    seen = -1
    for k in range(start, len(lines.lines)):
        if lines.lines[k].strip():
            seen += 1
            if seen == frame:
                return k + 1
    return len(lines.lines)


def read_bvh(path: str | os.PathLike) -> BVHClip:
    """Read a BVH file; an InputError names the line and what was expected when it is malformed."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if path.is_dir():
            raise InputError(f"{path}: is a folder; expected a .bvh file")
        if size > LIMITS.max_bytes:
            raise BVHError(f"{path}: the file is {size / 2**20:.0f} MB; expected a BVH of at most "
                           f"{LIMITS.max_bytes / 2**20:.0f} MB (split longer takes)")
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except PermissionError:
        raise InputError(f"{path}: permission denied; expected a readable .bvh file") from None
    return parse_bvh(text, source=str(path))
