"""``pgr2m export``: write a motion as USD, BVH, glTF or FBX for an animation tool.

    pgr2m export MOTION OUT.{usda,usdc,usd,usdz,bvh,glb,gltf,fbx} [OUT2 …] [--target blender|maya|unreal|unity|
                 omniverse|houdini] [--up-axis Y|Z] [--units m|cm] [--fps native|24|30|60] [--naming smpl|humanik|
                 mixamo] [--root-motion hips|in_place|ground] [--rotation-order ZXY] [--rest-frame]
                 [--no-mannequin] [--segments 12] [--allow-error MM]

MOTION is anything :func:`pgr2m.data.motion_io.load_motion` reads (.npz Motion, features or joints .npy, .bvh). Each OUT
is written atomically in the format of its extension; options override the target preset (docs/exporters.md). The
IK runs once for all outputs; when the rig cannot reproduce the motion's joints within 1 mm (non-rigid bones) the
command names the joints and exits 2 unless ``--allow-error MM``. For each file it prints the importer settings for
the target.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from pgr2m.errors import InputError
from pgr2m.files import not_utf8

DEFAULT_ALLOWED_MM = 1.0  # exported joints must be within this of the motion's, unless --allow-error says


def _fps(text: str) -> float | str:
    if text.lower() == "native":
        return "native"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected 'native' or a frame rate such as 24, 30, 60; got {text!r}") from None
    from pgr2m.data.motion_io import MAX_FPS, MIN_FPS  # the rates a motion may have

    if not MIN_FPS <= value <= MAX_FPS:
        raise argparse.ArgumentTypeError(f"frame rate must be {MIN_FPS:g} to {MAX_FPS:g} fps; got {text!r}")
    return value


def _rig_error(path: str, names: tuple[str, ...], ik, allowed_mm: float) -> InputError:
    worst = sorted(range(len(names)), key=lambda k: -float(ik.bone_error_m[k]))
    worst = [k for k in worst if ik.bone_error_m[k] * 1000 > 0.5 * allowed_mm][:4]
    joints = ", ".join(f"{names[k]} {ik.bone_error_m[k] * 1000:.1f} mm" for k in worst)
    error_mm = float(ik.position_error_m.max()) * 1000
    from pgr2m.geometry.skeleton import KIT

    kit = (" It was read as KIT-ML's 21 joints (a (T, 21, 3) array); HumanML3D's T2M joints are (T, 22, 3)."
           if tuple(names) == tuple(KIT.joint_names) else "")
    return InputError(
        f"{path}: the rig cannot follow this motion: its joints come out up to {error_mm:.1f} mm off (more than "
        f"the {allowed_mm:g} mm allowed) because these joints do not keep a fixed offset from their parent "
        f"(non-rigid bones): {joints}.{kit} Export anyway with --allow-error {np.ceil(error_mm):g}"
    )


def _with_recommended_suffix(out: str, target: str | None) -> str:
    """OUT without an extension, with a target: the format that application imports best (RECOMMENDED_FORMAT)."""
    from pathlib import PurePath

    from pgr2m.exporters.presets import RECOMMENDED_FORMAT

    if target is None or PurePath(out).suffix:
        return out
    return out + RECOMMENDED_FORMAT[target]


def checked_outputs(outs: list[str], target: str | None, formats, what: str) -> list[str]:
    """Give output paths without a suffix the target's recommended one, and check every suffix.

    Each path must end in one of ``formats`` (else an InputError naming ``what`` was unknown); with several, one
    of them .fbx, Blender is found first (a MissingExtraError before any is written).
    """
    outs = [_with_recommended_suffix(out, target) for out in outs]
    for out in outs:
        suffix = "." + out.rsplit(".", 1)[-1].lower() if "." in out else ""
        if not_utf8(out):                                    # usd-core and Blender take UTF-8 paths only
            raise InputError(f"{out!r}: the file name holds bytes that are not UTF-8; expected a UTF-8 name")
        if suffix not in formats:
            raise InputError(f"{out}: unknown {what} {suffix or '(no extension)'!r}; expected one of "
                             f"{', '.join(formats)}")
    seen: dict[str, str] = {}
    for out in outs:                                         # the same file named twice was written twice
        key = os.path.normcase(os.path.abspath(out))
        if key in seen:
            raise InputError(f"{out}: named twice as an output ({seen[key]!r} and {out!r}); expected each once")
        seen[key] = out
    if len(outs) > 1 and any(o.lower().endswith(".fbx") for o in outs):
        from pgr2m.exporters.fbx import blender_python

        blender_python()          # before any output is written: all of them or none (an audit: .bvh, then no FBX)
    return outs


def run(args: argparse.Namespace) -> int:
    """Run ``pgr2m export`` with the parsed ``args``; return the exit status."""
    from pgr2m.cli.values import not_an_input, replacing
    from pgr2m.data.motion_io import load_motion
    from pgr2m.exporters import FORMATS, export, fit, prepare
    from pgr2m.exporters.presets import importer_settings

    args.out = checked_outputs(args.out, args.target, FORMATS, "export format")
    for out in args.out:
        not_an_input(out, [args.motion, getattr(args, "character", None)], "output")
    if args.allow_error is not None and not args.allow_error >= 0:
        raise InputError(f"--allow-error must be a distance in millimetres (>= 0); got {args.allow_error}")
    motion = load_motion(args.motion)
    options = dict(
        up_axis=args.up_axis, units=args.units, fps=args.fps, naming=args.naming, root_motion=args.root_motion,
        rotation_order=args.rotation_order, rest_frame=True if args.rest_frame else None,
        mannequin=False if args.no_mannequin else None, segments=args.segments,
    )  # fmt: skip
    options = {k: v for k, v in options.items() if v is not None}
    if args.character:  # onto the animator's own character (pgr2m retarget)
        from pgr2m.character.skeleton import read_character
        from pgr2m.character.writers import on_own_joints, own_units, retarget_for_output
        from pgr2m.cli.cmd_retarget import write_and_report
        from pgr2m.exporters.presets import resolve_options

        character = read_character(args.character)
        if on_own_joints(motion, character) and args.target is None:   # a take back onto its file: its units, up
            units, up = own_units(character)
            options.setdefault("units", units)
            options.setdefault("up_axis", up)
        opts = resolve_options(args.target, **options)
        res = retarget_for_output(motion, character, opts)           # one transfer for every output
        write_and_report(res, args.out, opts, args.target)
        return 0
    try:
        ik = fit(motion)  # once for every output
    except InputError as exc:  # name the input in the one-line error
        raise InputError(f"{args.motion}: {exc}") from None
    allowed = DEFAULT_ALLOWED_MM if args.allow_error is None else float(args.allow_error)
    error_mm = float(ik.position_error_m.max()) * 1000
    if error_mm > allowed:
        raise _rig_error(args.motion, motion.joint_names, ik, allowed)
    for out in args.out:
        fmt = FORMATS["." + out.rsplit(".", 1)[-1].lower()]
        given = dict(options)
        if fmt in ("glb", "gltf"):  # glTF is metres, Y up whatever the preset says
            given.update(units="m", up_axis="Y")
        rig = prepare(motion, args.target, ik=ik, **given)
        was = replacing(out)
        path = export(motion, out, args.target, ik=ik, **options)
        print(f"{path}  {rig.num_frames} frames @ {rig.fps:g} fps  {rig.units}, {rig.up_axis} up  "
              f"max error {error_mm:.4f} mm vs the motion's joints{was}")
        print("  " + importer_settings(args.target, fmt, rig.units, rig.up_axis, rig.fps, rig.num_frames))
    return 0


def register(cli) -> None:
    """Add ``pgr2m export`` and its options to the command line."""
    from pgr2m.exporters.presets import NAMINGS, ROOT_MOTIONS, TARGETS, UNITS

    p = cli.command("export", run)
    p.add_argument("motion", help="input motion (.npz Motion, features/joints .npy, .bvh)")
    p.add_argument("out", nargs="+", help="output file(s): .usda .usdc .usd .usdz .bvh .glb .gltf .fbx (FBX: Blender's "
                   "bpy); no extension with --target: the format that application imports best")
    p.add_argument("--target", choices=TARGETS, help="application preset (up axis, units, fps, names, root)")
    p.add_argument("--up-axis", choices=("Y", "Z"), help="up axis (default Y; glTF is always Y)")
    p.add_argument("--units", choices=tuple(UNITS), help="linear units (default m; glTF is always m)")
    p.add_argument("--fps", type=_fps, help="'native' (default) or a frame rate to resample to (slerp)")
    p.add_argument("--naming", choices=NAMINGS, help="joint names (default smpl)")
    p.add_argument("--root-motion", choices=ROOT_MOTIONS,
                   help="hips: travel on the pelvis (default); in_place: none; ground: a floor root joint")
    p.add_argument("--rotation-order", help="BVH Euler channel order (default ZXY; YXZ when Z is up: the same turns)")
    p.add_argument("--rest-frame", action="store_true", help="prepend one frame in the rest pose (T-pose)")
    p.add_argument("--no-mannequin", action="store_true", help="USD/glTF: skeleton only, no body mesh")
    p.add_argument("--segments", type=int, help="mannequin tessellation (default 12)")
    p.add_argument("--allow-error", type=float, metavar="MM",
                   help=f"export even when the rig is up to MM millimetres off the motion's joints (default "
                        f"{DEFAULT_ALLOWED_MM:g}: fail, exit 2)")
    p.add_argument("--character", help="retarget onto this character (.glb/.gltf/.bvh) first (see pgr2m retarget)")
