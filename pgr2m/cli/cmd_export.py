"""``pgr2m export``: write a motion as USD, BVH, glTF or FBX for an animation tool.

    pgr2m export MOTION OUT.{usda,usdc,usd,usdz,bvh,glb,gltf,fbx} [OUT2 …] [--target blender|maya|unreal|unity|
                 omniverse|houdini] [--up-axis Y|Z] [--units m|cm] [--fps native|24|30|60] [--naming smpl|humanik|
                 mixamo] [--root-motion hips|in_place|ground] [--rotation-order ZXY] [--rest-frame]
                 [--no-mannequin] [--segments 12]

MOTION is anything :func:`pgr2m.data.motion_io.load_motion` reads (.npz Motion, features or joints .npy, .bvh). Each OUT
is written atomically in the format of its extension; options override the target preset (docs/exporters.md).
"""

from __future__ import annotations

import argparse

from pgr2m.errors import InputError


def _fps(text: str) -> float | str:
    if text.lower() == "native":
        return "native"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'native' or a frame rate such as 24, 30, 60; got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"frame rate must be positive; got {text!r}")
    return value


def run(args: argparse.Namespace) -> int:
    from pgr2m.data.motion_io import load_motion
    from pgr2m.exporters import FORMATS, export, prepare

    for out in args.out:
        suffix = "." + out.rsplit(".", 1)[-1].lower() if "." in out else ""
        if suffix not in FORMATS:
            raise InputError(f"{out}: unknown export format {suffix or '(no extension)'!r}; expected one of "
                             f"{', '.join(FORMATS)}")
    motion = load_motion(args.motion)
    options = dict(
        up_axis=args.up_axis, units=args.units, fps=args.fps, naming=args.naming, root_motion=args.root_motion,
        rotation_order=args.rotation_order, rest_frame=True if args.rest_frame else None,
        mannequin=False if args.no_mannequin else None, segments=args.segments,
    )  # fmt: skip
    options = {k: v for k, v in options.items() if v is not None}
    rig = prepare(motion, args.target, **options)
    for out in args.out:
        path = export(motion, out, args.target, **options)
        print(f"{path}  {rig.num_frames} frames @ {rig.fps:g} fps  {rig.units}, {rig.up_axis} up  "
              f"IK max error {rig.ik_error_m.max() * 1000:.3f} mm")
    return 0


def register(cli) -> None:
    from pgr2m.exporters.presets import NAMINGS, ROOT_MOTIONS, TARGETS, UNITS

    p = cli.command("export", run)
    p.add_argument("motion", help="input motion (.npz Motion, features/joints .npy, .bvh)")
    p.add_argument("out", nargs="+", help="output file(s): .usda .usdc .usd .usdz .bvh .glb .gltf .fbx (FBX: Blender's bpy)")
    p.add_argument("--target", choices=TARGETS, help="application preset (up axis, units, fps, names, root)")
    p.add_argument("--up-axis", choices=("Y", "Z"), help="up axis (default Y; glTF is always Y)")
    p.add_argument("--units", choices=tuple(UNITS), help="linear units (default m; glTF is always m)")
    p.add_argument("--fps", type=_fps, help="'native' (default) or a frame rate to resample to (slerp)")
    p.add_argument("--naming", choices=NAMINGS, help="joint names (default smpl)")
    p.add_argument("--root-motion", choices=ROOT_MOTIONS,
                   help="hips: travel on the pelvis (default); in_place: none; ground: a floor root joint")
    p.add_argument("--rotation-order", help="BVH Euler channel order (default ZXY)")
    p.add_argument("--rest-frame", action="store_true", help="prepend one frame in the rest pose (T-pose)")
    p.add_argument("--no-mannequin", action="store_true", help="USD/glTF: skeleton only, no body mesh")
    p.add_argument("--segments", type=int, help="mannequin tessellation (default 12)")
