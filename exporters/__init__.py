"""Motion exporters: USD (UsdSkel), BVH, glTF/GLB, FBX (through Blender). Installed as ``pgr2m.exporters``.

Contents
--------
* :func:`export` — ``export(motion, path, target=None, **options) -> Path``: write a Motion to ``path``, the
  format chosen by the extension (``.bvh``, ``.usda``, ``.usdc``, ``.usd``, ``.usdz``, ``.glb``, ``.gltf``,
  ``.fbx``), atomically. FBX needs Blender's ``bpy`` in its own environment (:mod:`.fbx`, the ``fbx`` extra).
* :func:`to_bvh` (→ str), :func:`to_usd_stage` (→ an in-memory ``pxr.Usd.Stage``), :func:`to_glb` (→ bytes),
  :func:`to_gltf` (→ JSON text with the buffer embedded): the data, without touching the file system.
* :func:`prepare` — the :class:`~.rig.Rig` (IK'd skeleton + animation in output units) an export would write;
  :func:`fit` — the motion's IK (:func:`pgr2m.geometry.ik.solve_ik`), to pass as ``ik=`` to every call above so
  several outputs of one motion solve it once.
* ``presets`` — :class:`~.presets.ExportOptions` and the ``--target`` presets (blender, maya, unreal, unity,
  omniverse, houdini); ``rig`` — IK (:mod:`pgr2m.geometry.ik`) + root mode + resampling
  + units/axes (``build_rig``); ``bone_frames`` — joint frames turned along the bones (glTF, USD, FBX: the
  tools that draw a bone from its joint's +Y); ``mannequin`` — the procedural body:
  ``mannequin_mesh(rest_positions, parents, segments=12) -> Mesh`` and
  ``skin(mesh, rest, world_positions, world_rotations)`` (also for the renderer); ``soles`` — its feet shaped to
  stand on the floor where the motion's feet stand;
  ``bvh_writer``, ``usd``, ``gltf``, ``fbx`` — the writers; :data:`WRITERS` — the registry (file extension →
  :class:`FormatWriter`) that :func:`export` dispatches on; :data:`FORMATS` — extension → format name.

Options (keyword arguments, all optional; a target preset fills the ones not given): ``up_axis`` "Y"|"Z",
``units`` "m"|"cm", ``fps`` (a rate such as 24/30/60; "native" keeps the motion's even under a preset; not
given: native or the preset's), ``naming`` "smpl"|"humanik"|"mixamo",
``root_motion`` "hips"|"in_place"|"ground", ``rotation_order`` (BVH, e.g. "ZXY"), ``rest_frame`` (prepend a
T-pose frame), ``mannequin`` (mesh on/off), ``segments`` (mesh tessellation). docs/exporters.md has the
details.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, NamedTuple

from pgr2m.errors import InputError
from pgr2m.exporters.bone_frames import bone_frames
from pgr2m.exporters.presets import PRESETS, TARGETS, ExportOptions, resolve_options
from pgr2m.exporters.rig import Rig, build_rig, fit
from pgr2m.files import atomic_path
from pgr2m.geometry.ik import IKResult
from pgr2m.motion import Motion

__all__ = [
    "export",
    "prepare",
    "fit",
    "to_bvh",
    "to_usd_stage",
    "to_glb",
    "to_gltf",
    "FORMATS",
    "WRITERS",
    "FormatWriter",
    "TARGETS",
    "PRESETS",
    "ExportOptions",
    "Rig",
    "resolve_options",
]

log = logging.getLogger(__name__)



def _check_motion(motion: Any) -> Motion:
    if not isinstance(motion, Motion):
        raise InputError(
            f"export needs a pgr2m Motion; got {type(motion).__name__} (load files with "
            "pgr2m.data.motion_io.load_motion)"
        )
    return motion


def _options(target: str | None, options: dict[str, Any] | ExportOptions) -> ExportOptions:
    if isinstance(options, ExportOptions):
        return options
    return resolve_options(target, **options)


def prepare(motion: Motion, target: str | None = None, *, ik: IKResult | None = None, **options: Any) -> Rig:
    """Build the rig (skeleton, rest pose, animation in output units/axes) an export with these options writes."""
    return build_rig(_check_motion(motion), _options(target, options), ik)


def to_bvh(motion: Motion, target: str | None = None, *, ik: IKResult | None = None, **options: Any) -> str:
    """Return the BVH text for ``motion``."""
    from pgr2m.exporters.bvh_writer import bvh_text

    opts = _options(target, options)
    return bvh_text(build_rig(_check_motion(motion), opts, ik), opts.bvh_order)


def to_usd_stage(motion: Motion, target: str | None = None, *, ik: IKResult | None = None, **options: Any):
    """Build an in-memory ``pxr.Usd.Stage`` with the SkelRoot, Skeleton, SkelAnimation and skinned mannequin."""
    from pgr2m.exporters.usd import usd_stage

    opts = _options(target, options)
    if opts.naming == "mixamo":
        raise InputError(
            "naming 'mixamo' puts ':' in joint names, which USD paths cannot hold; "
            "use naming 'humanik' (the same names without the 'mixamorig:' prefix) for USD"
        )
    return usd_stage(bone_frames(build_rig(_check_motion(motion), opts, ik)), opts)


def _gltf_options(opts: ExportOptions) -> ExportOptions:
    if opts.up_axis != "Y" or opts.units != "m":
        log.info(
            "glTF is always Y up in metres (the importer converts): ignoring up_axis=%s units=%s",
            opts.up_axis,
            opts.units,
        )
        return replace(opts, up_axis="Y", units="m")
    return opts


def to_glb(motion: Motion, target: str | None = None, *, ik: IKResult | None = None, **options: Any) -> bytes:
    """Return the binary glTF (GLB) for ``motion``."""
    from pgr2m.exporters.gltf import glb_bytes

    opts = _gltf_options(_options(target, options))
    return glb_bytes(bone_frames(build_rig(_check_motion(motion), opts, ik)), opts)


def to_gltf(motion: Motion, target: str | None = None, *, ik: IKResult | None = None, **options: Any) -> str:
    """Return the glTF JSON for ``motion``, its buffer embedded as a base64 data URI (one self-contained file)."""
    from pgr2m.exporters.gltf import gltf_text

    opts = _gltf_options(_options(target, options))
    return gltf_text(bone_frames(build_rig(_check_motion(motion), opts, ik)), opts)


def export(
    motion: Motion,
    path: str | os.PathLike,
    target: str | None = None,
    *,
    ik: IKResult | None = None,
    **options: Any,
) -> Path:
    """Write ``motion`` to ``path`` in the format of its extension (see :data:`FORMATS`), atomically.

    ``target`` is a preset name (:data:`TARGETS`) or None; ``options`` override it (see the module docstring);
    ``ik`` is the motion's :func:`fit`, for writing several files of one motion with one IK solve.
    Returns the path written. Raises :class:`~pgr2m.errors.InputError` for an unknown extension, an unknown
    option or target, and motions that cannot be exported (NaNs, zero-length bones, fewer than 2 frames).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITERS:
        raise InputError(
            f"{path}: unknown export format {suffix or '(no extension)'!r}; expected one of "
            f"{', '.join(FORMATS)}"
        )
    motion = _check_motion(motion)
    WRITERS[suffix].write(motion, path, _options(target, options), ik)
    log.info("wrote %s", path)
    return path


def _as_kwargs(opts: ExportOptions) -> dict[str, Any]:
    return {f: getattr(opts, f) for f in ExportOptions.__dataclass_fields__}


# ------------------------------------------------------------------------------------------ writer registry
class FormatWriter(NamedTuple):
    """How one file format is written: ``write(motion, path, options, ik)`` puts the file at ``path``."""

    format: str  # the format's name ("bvh", "usd", "usdz", "glb", "gltf", "fbx")
    write: Callable[[Motion, Path, ExportOptions, IKResult | None], None]


def _write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _write_bvh(motion: Motion, path: Path, opts: ExportOptions, ik: IKResult | None) -> None:
    _write_text(path, to_bvh(motion, ik=ik, **_as_kwargs(opts)))


def _write_gltf(motion: Motion, path: Path, opts: ExportOptions, ik: IKResult | None) -> None:
    _write_text(path, to_gltf(motion, ik=ik, **_as_kwargs(opts)))


def _write_glb(motion: Motion, path: Path, opts: ExportOptions, ik: IKResult | None) -> None:
    data = to_glb(motion, ik=ik, **_as_kwargs(opts))
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _usd_writer(usdz: bool) -> Callable[[Motion, Path, ExportOptions, IKResult | None], None]:
    def write(motion: Motion, path: Path, opts: ExportOptions, ik: IKResult | None) -> None:
        from pgr2m.exporters.usd import save_stage

        stage = to_usd_stage(motion, ik=ik, **_as_kwargs(opts))
        with atomic_path(path) as tmp:
            save_stage(stage, tmp, usdz=usdz)

    return write


def _write_fbx(motion: Motion, path: Path, opts: ExportOptions, ik: IKResult | None) -> None:
    from pgr2m.exporters.fbx import write_fbx

    # Blender imports the rig's GLB (metres, Y up) and its FBX exporter converts to the options' axes/units
    write_fbx(bone_frames(build_rig(motion, replace(opts, up_axis="Y", units="m"), ik)), opts, path)


# file extension → its writer; :func:`export` dispatches on this table
WRITERS: dict[str, FormatWriter] = {
    ".bvh": FormatWriter("bvh", _write_bvh),
    ".usda": FormatWriter("usd", _usd_writer(usdz=False)),
    ".usdc": FormatWriter("usd", _usd_writer(usdz=False)),
    ".usd": FormatWriter("usd", _usd_writer(usdz=False)),
    ".usdz": FormatWriter("usdz", _usd_writer(usdz=True)),
    ".glb": FormatWriter("glb", _write_glb),
    ".gltf": FormatWriter("gltf", _write_gltf),
    ".fbx": FormatWriter("fbx", _write_fbx),  # through Blender's FBX exporter (optional: pgr2m[fbx], fbx.py)
}

# extension → format name (the registry's view that the CLI and docs list)
FORMATS: dict[str, str] = {suffix: w.format for suffix, w in WRITERS.items()}
