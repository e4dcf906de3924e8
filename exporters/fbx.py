"""FBX export through Blender's own FBX exporter, run headless from the ``bpy`` package in its own environment.

FBX is the format Maya, Unreal and Unity import natively. Its SDK is closed, so pgr2m does not write FBX
itself: it writes the rig as a GLB (:mod:`.gltf`, exact: rest offsets, per-frame local rotations, the skinned
mannequin, inverse bind matrices), has Blender import that GLB and export it with its FBX exporter, with no
curve simplification, no added leaf bones, one key per frame, at the rig's frame rate, and with the
preset's up axis and units:

* units "m": the file's values are metres and its ``UnitScaleFactor`` is 100 (1 unit = 100 cm);
* units "cm": the values are centimetres and ``UnitScaleFactor`` is 1;
* up "Y": +Y up, the body facing +Z; up "Z": +Z up, the body facing −Y (the same axes as the other writers).

Blender (the PyPI wheel ``bpy==5.0.1``) needs Python 3.11 and ``numpy<2``, so it lives in its own virtual
environment, by default ``~/.cache/pgr2m/blender-venv`` (the one ``tools/blender_interop.py`` uses); create it
with ``python -m pgr2m.exporters.fbx --install``. ``PGR2M_BLENDER_PYTHON`` names another interpreter that has
``bpy``; an interpreter where ``import bpy`` works (``pip install 'pgr2m[fbx]'`` on Python 3.11) is used too.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

from pgr2m.errors import InputError, MissingExtraError, PGR2MError
from pgr2m.exporters.presets import ExportOptions
from pgr2m.exporters.rig import Rig, provenance
from pgr2m.files import atomic_path, staging_folder

log = logging.getLogger(__name__)

__all__ = ["BPY", "DEFAULT_VENV", "blender_python", "install_blender", "fbx_axes", "write_fbx", "fbx_to_glb"]

BPY = "bpy==5.0.1"
DEFAULT_VENV = Path.home() / ".cache" / "pgr2m" / "blender-venv"
ENV_VAR = "PGR2M_BLENDER_PYTHON"
TIMEOUT_S = 600
#: how far the rest frame of a bone whose moving child Blender's FBX importer would connect to it is turned (INNER)
TILT_RAD = 1e-4

INSTALL_HINT = (
    f"install it once with `python -m pgr2m.exporters.fbx --install` (creates {DEFAULT_VENV} with "
    f"python3.11 and pip install '{BPY}' 'numpy<2', a ~370 MB download), or set {ENV_VAR} to a Python that has bpy"
)

# Runs inside Blender's Python: GLB in, FBX out. Prints one JSON line with what it did.
INNER = textwrap.dedent(
    """
    import json, sys
    import bpy

    job = json.load(open(sys.argv[-1]))
    # deterministic files: the exporter stamps the current time into the header (ids come from str hashes,
    # fixed by PYTHONHASHSEED=0 in the environment); stamp the Unix epoch instead
    import datetime, types
    import io_scene_fbx.export_fbx_bin as fbx_bin

    class _Epoch(datetime.datetime):
        @classmethod
        def now(cls, tz=None):
            return cls(1970, 1, 1)

    fbx_bin.datetime = types.SimpleNamespace(datetime=_Epoch)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    fps = float(job["fps"])
    scene.render.fps = max(1, int(round(fps)))
    scene.render.fps_base = scene.render.fps / fps
    bpy.ops.import_scene.gltf(filepath=job["glb"])
    arms = [o for o in scene.objects if o.type == "ARMATURE"]
    if len(arms) != 1:
        raise SystemExit(f"expected one armature after the glTF import, found {len(arms)}")
    arm = arms[0]
    # the glTF importer adds a display shape for bones (an icosphere object): not part of the character
    for pb in arm.pose.bones:
        pb.custom_shape = None
    keep = [arm] + [o for o in scene.objects
                    if o.type == "MESH" and any(md.type == "ARMATURE" for md in o.modifiers)]
    # what is kept stays where its parents placed it (an Empty above the armature, moved and turned, is removed)
    for obj in keep:
        if obj.parent is not None and obj.parent not in keep:
            world = obj.matrix_world.copy()
            obj.parent = None
            obj.matrix_world = world
    for obj in list(scene.objects):
        if obj not in keep:
            bpy.data.objects.remove(obj, do_unlink=True)
    arm.name = job["armature_name"]
    arm.data.name = job["armature_name"]
    for key, value in job["custom"].items():
        arm[key] = value
    action = arm.animation_data.action if arm.animation_data else None
    if action is None:
        raise SystemExit("the glTF import made no action")
    first, last = action.frame_range
    scene.frame_start, scene.frame_end = int(round(first)), int(round(last))
    # Blender's FBX importer connects a bone to its parent when it stands where it puts the parent's tail (the
    # parent's +Y at its children's mean distance) and then ignores the bone's location keys: a pelvis straight
    # above its root (an Unreal-style rig from a BVH) stood still through a walk. Such a parent's rest frame is
    # turned by TILT rad about its own X (its tail 0.1 mm per metre aside) and its keys with it (basis turned to
    # Q^-1 B Q), so that every joint, the mesh and the other bones' frames stay where they were.
    from mathutils import Matrix

    moving = set(job["translating"])
    unnamed = sorted(moving - {b.name for b in arm.data.bones})      # renamed by the glTF import: not checked
    tilted = []
    for bone in arm.data.bones:
        par = bone.parent
        if par is None or bone.name not in moving or par.name in tilted:
            continue
        size = sum((c.head_local - par.head_local).length for c in par.children) / len(par.children)
        tail = par.head_local + par.matrix_local.to_3x3().col[1].normalized() * size
        if (tail - bone.head_local).length <= 1e-5 * max(size, 1e-9):
            tilted.append(par.name)
    if tilted:
        tilt = Matrix.Rotation(job["tilt"], 4, "X")
        frames = range(scene.frame_start, scene.frame_end + 1)
        kept = {}
        for f in frames:
            scene.frame_set(f)
            kept[f] = {n: arm.pose.bones[n].matrix_basis.copy() for n in tilted}
        bpy.context.view_layer.objects.active = arm
        bpy.ops.object.mode_set(mode="EDIT")
        for n in tilted:
            eb = arm.data.edit_bones[n]
            eb.matrix = eb.matrix @ tilt
        bpy.ops.object.mode_set(mode="OBJECT")
        for n in tilted:
            pb = arm.pose.bones[n]
            rot = "rotation_quaternion" if pb.rotation_mode == "QUATERNION" else (
                "rotation_axis_angle" if pb.rotation_mode == "AXIS_ANGLE" else "rotation_euler")
            for f in frames:
                pb.matrix_basis = tilt.inverted() @ kept[f][n] @ tilt
                pb.keyframe_insert("location", frame=f)
                pb.keyframe_insert(rot, frame=f)
    bpy.ops.export_scene.fbx(
        filepath=job["fbx"], use_selection=False, object_types={"ARMATURE", "MESH"},
        axis_forward=job["axis_forward"], axis_up=job["axis_up"], global_scale=1.0, apply_unit_scale=True,
        apply_scale_options=job["apply_scale_options"], bake_space_transform=False,
        add_leaf_bones=False, primary_bone_axis="Y", secondary_bone_axis="X", use_armature_deform_only=False,
        armature_nodetype="NULL", use_custom_props=True, mesh_smooth_type="FACE", use_mesh_modifiers=False,
        bake_anim=True, bake_anim_use_all_bones=True, bake_anim_use_nla_strips=False,
        bake_anim_use_all_actions=False, bake_anim_force_startend_keying=True, bake_anim_step=1.0,
        bake_anim_simplify_factor=0.0, path_mode="AUTO", embed_textures=False)
    print("PGR2M-FBX " + json.dumps({"frames": [first, last], "fps": fps, "bones": len(arm.data.bones),
                                     "meshes": sum(o.type == "MESH" for o in scene.objects), "tilted": tilted,
                                     "unnamed": unnamed}))
    """
)


def _has_bpy(python: str | os.PathLike) -> bool:
    code = "import importlib.util, sys; sys.exit(importlib.util.find_spec('bpy') is None)"
    try:
        return subprocess.run([str(python), "-c", code], capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def blender_python(venv: Path = DEFAULT_VENV) -> Path:
    """Find a Python interpreter with ``bpy`` to run Blender in; MissingExtraError (how to install) if none."""
    named = os.environ.get(ENV_VAR)
    if named:
        if not _has_bpy(named):
            raise MissingExtraError(f"{ENV_VAR}={named} cannot import bpy; {INSTALL_HINT}")
        return Path(named)
    if importlib.util.find_spec("bpy") is not None:
        return Path(sys.executable)
    py = venv / "bin" / "python"
    if py.exists() and _has_bpy(py):
        return py
    raise MissingExtraError(
        f"FBX export needs Blender's Python module bpy, which is not installed; {INSTALL_HINT}"
    )


def install_blender(venv: Path = DEFAULT_VENV) -> Path:
    """Create ``venv`` with Python 3.11 and install ``bpy`` and ``numpy<2`` into it; returns its python."""
    py = venv / "bin" / "python"
    if py.exists() and _has_bpy(py):
        return py
    base = shutil.which("python3.11")
    if base is None:
        raise MissingExtraError(f"{BPY} needs Python 3.11 and no python3.11 is on PATH")
    venv.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([base, "-m", "venv", str(venv)], check=True)
    subprocess.run(
        [str(py), "-m", "pip", "install", "--disable-pip-version-check", BPY, "numpy<2"], check=True
    )
    return py


def fbx_axes(up_axis: str) -> tuple[str, str]:
    """Blender FBX exporter (axis_forward, axis_up) for an output up axis.

    Blender's scene is Z up with the imported body facing −Y. Y up: Blender (x, y, z) → FBX (x, z, −y), so the
    body faces +Z (pgr2m's own frame). Z up: FBX keeps Blender's axes (the other writers' Z-up frame).
    """
    return ("-Z", "Y") if up_axis == "Y" else ("Y", "Z")


def write_fbx(rig_m: Rig, options: ExportOptions, path: str | os.PathLike, glb: bytes | None = None) -> Path:
    """Write ``path`` (.fbx) from a rig in metres, Y up (the glTF frame), converting to ``options``' axes/units.

    ``glb`` is the rig's GLB (:func:`.gltf.glb_bytes`; built here when None). Raises MissingExtraError when
    Blender is not installed and PGR2MError when Blender fails.
    """
    from pgr2m.exporters.gltf import glb_bytes

    if rig_m.up_axis != "Y" or rig_m.units != "m":
        raise PGR2MError(
            "write_fbx needs the rig in metres, Y up (it converts to the options' axes and units)"
        )
    python = blender_python()
    path = Path(path)
    forward, up = fbx_axes(options.up_axis)
    custom = {k: v for k, v in provenance(rig_m).items()}
    custom["pgr2m_fps"] = float(rig_m.fps)
    custom["pgr2m_rest_frame"] = bool(rig_m.has_rest_frame)
    # Blender's inputs beside the output, in a hidden staging folder: one that a killed run leaves (SIGKILL: no
    # clean-up runs) is removed by the next write into that folder; in /tmp it stayed (an audit)
    with staging_folder(path.parent, path.name) as tmpdir:
        (tmpdir / "rig.glb").write_bytes(glb if glb is not None else glb_bytes(rig_m, options))
        (tmpdir / "inner.py").write_text(INNER, encoding="utf-8")
        with atomic_path(path) as out:
            job = {
                "glb": str(tmpdir / "rig.glb"),
                "fbx": str(out),
                "fps": float(rig_m.fps),
                "armature_name": "Armature",
                "translating": [rig_m.joint_names[j] for j in rig_m.animated_translation],
                "tilt": TILT_RAD,
                "custom": custom,
                "axis_forward": forward,
                "axis_up": up,
                # m: values stay metres, the file says 1 unit = 100 cm; cm: values in centimetres, 1 unit = 1 cm
                "apply_scale_options": "FBX_SCALE_UNITS" if options.units == "m" else "FBX_SCALE_NONE",
            }
            (tmpdir / "job.json").write_text(json.dumps(job), encoding="utf-8")
            cmd = [str(python), str(tmpdir / "inner.py"), str(tmpdir / "job.json")]
            try:
                env = dict(os.environ, PYTHONHASHSEED="0", PYTHONNOUSERSITE="1")
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S, env=env)
            except subprocess.TimeoutExpired as exc:
                raise PGR2MError(f"Blender's FBX export of {path} took over {TIMEOUT_S} s") from exc
            lines = [x for x in proc.stdout.splitlines() if x.startswith("PGR2M-FBX ")]
            if proc.returncode != 0 or not lines or not out.exists() or out.stat().st_size == 0:
                raise PGR2MError(f"Blender's FBX export of {path} failed (exit {proc.returncode}): "
                                 f"{blender_error(proc)}")
            said = json.loads(lines[-1].split(" ", 1)[1])
            if said.get("unnamed"):
                log.warning("FBX %s: Blender renamed the moving bones %s, so whether its FBX importer would "
                            "connect them to their parents (and drop their location keys) was not checked",
                            path, ", ".join(said["unnamed"]))
    return path


# Runs inside Blender's Python: an FBX character in, the same character as a GLB (skin, bind pose, rest pose) out.
FBX_TO_GLB = textwrap.dedent(
    """
    import json, sys
    import bpy

    job = json.load(open(sys.argv[-1]))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=job["fbx"], use_anim=False, ignore_leaf_bones=False,
                             automatic_bone_orientation=False)
    arms = [o for o in bpy.context.scene.objects if o.type == "ARMATURE"]
    if not arms:
        raise SystemExit("the FBX has no armature (skeleton)")
    bpy.ops.export_scene.gltf(filepath=job["glb"], export_format="GLB", export_yup=True, export_skins=True,
                              export_animations=False, export_apply=False, export_def_bones=False)
    print("PGR2M-GLB " + json.dumps({"bones": len(arms[0].data.bones)}))
    """
)


FBX_MAGIC = b"Kaydara FBX Binary  \x00"


def check_fbx_file(path: Path) -> None:
    """Refuse, before Blender starts, a file that is not a binary FBX (Blender reads no other kind)."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(FBX_MAGIC))
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder; expected an FBX file") from None
    if head == FBX_MAGIC:
        return
    if not head:
        raise InputError(f"{path}: empty file (0 bytes); expected a binary FBX")
    if head.lstrip().startswith(b";") or b"FBXHeaderExtension" in head:
        raise InputError(f"{path}: an ASCII FBX, which Blender's importer does not read; save it as binary FBX "
                         "(FBX 7.x) from the program that made it")
    raise InputError(f"{path}: not an FBX file (it starts with {head[:12]!r}; a binary FBX starts with "
                     f"{FBX_MAGIC[:18].decode()!r})")


def blender_error(proc: subprocess.CompletedProcess) -> str:
    """Return the line of a failed Blender run that says what went wrong, without the traceback around it."""
    lines = [x.strip() for x in (proc.stderr or proc.stdout or "").splitlines() if x.strip()]
    for line in reversed(lines):
        m = re.match(r"^(?:[A-Za-z_.]*(?:Error|Exception)|SystemExit): (?:Error: )?(.+)$", line)
        if m:
            return m.group(1)
    return lines[-1] if lines else "no message"


def fbx_to_glb(path: str | os.PathLike) -> bytes:
    """Convert an FBX character to GLB with Blender (its importer, then its glTF exporter).

    The GLB keeps the skeleton, rest pose and skinned meshes. Raises InputError for a file that is no binary
    FBX (before starting Blender) or that Blender cannot read, MissingExtraError without Blender."""
    path = Path(path)
    check_fbx_file(path)
    python = blender_python()
    with tempfile.TemporaryDirectory(prefix="pgr2m-fbx-") as tmp:
        tmpdir = Path(tmp)
        job = {"fbx": str(path.resolve()), "glb": str(tmpdir / "character.glb")}
        (tmpdir / "job.json").write_text(json.dumps(job), encoding="utf-8")
        (tmpdir / "inner.py").write_text(FBX_TO_GLB, encoding="utf-8")
        env = dict(os.environ, PYTHONHASHSEED="0", PYTHONNOUSERSITE="1")
        try:
            proc = subprocess.run([str(python), str(tmpdir / "inner.py"), str(tmpdir / "job.json")],
                                  capture_output=True, text=True, timeout=TIMEOUT_S, env=env)
        except subprocess.TimeoutExpired as exc:
            raise PGR2MError(f"Blender's reading of {path} took over {TIMEOUT_S} s") from exc
        out = tmpdir / "character.glb"
        if proc.returncode != 0 or not out.exists():
            raise InputError(f"{path}: Blender could not read the FBX character: {blender_error(proc)}")
        return out.read_bytes()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="pgr2m's FBX export: Blender (bpy) in its own environment")
    ap.add_argument("--install", action="store_true", help=f"create {DEFAULT_VENV} with {BPY}")
    ap.add_argument("--venv", type=Path, default=DEFAULT_VENV, help="the Blender venv")
    args = ap.parse_args(argv)
    if args.install:
        print(install_blender(args.venv))
        return 0
    try:
        print(blender_python(args.venv))
    except MissingExtraError as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
