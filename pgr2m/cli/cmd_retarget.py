"""``pgr2m retarget``: put a motion on the animator's own character.

    pgr2m retarget MOTION --to CHARACTER.{glb,gltf,fbx,bvh,usd*} --out OUT.{glb,gltf,bvh,usda,usdc,usd,usdz,fbx}
                   [OUT2 …] [--map MAP.json] [--target blender|maya|unreal|unity|omniverse|houdini]
                   [--fps native|24|30|60] [--units m|cm] [--up-axis Y|Z] [--root-motion hips|in_place|ground]
                   [--rest-frame] [--no-foot-ik]

The character's joints are mapped automatically (built-in profiles: Mixamo, Unreal mannequin, SMPL, CMU,
Bandai Namco; else by name); ``--map`` overrides. A glTF character is written with its own mesh animated.
"""

from __future__ import annotations

import argparse

from pgr2m.errors import InputError


def run(args: argparse.Namespace) -> int:
    """Run ``pgr2m retarget`` with the parsed ``args``; return the exit status."""
    from pgr2m.character.skeleton import read_character
    from pgr2m.character.writers import OUTPUT_SUFFIXES, on_own_joints, own_units, retarget_for_output
    from pgr2m.cli.cmd_export import _fps, checked_outputs
    from pgr2m.data.motion_io import load_motion, to_t2m
    from pgr2m.exporters.presets import resolve_options

    args.out = checked_outputs(args.out, args.target, OUTPUT_SUFFIXES, "retarget output format")
    from pgr2m.cli.values import not_an_input

    for out in args.out:
        not_an_input(out, [args.motion, args.to, getattr(args, "map", None)])
    try:
        fps = _fps(args.fps) if args.fps else None
    except argparse.ArgumentTypeError as exc:
        raise InputError(f"--fps: {exc}") from None
    options = dict(up_axis=args.up_axis, units=args.units, fps=fps, root_motion=args.root_motion,
                   rest_frame=True if args.rest_frame else None)
    given = load_motion(args.motion)
    character = read_character(args.to)
    own = on_own_joints(given, character)           # a take put back on its own file: posed there, not moved
    if own and args.target is None:                 # ... in the file's own units and up axis (as export does)
        units, up = own_units(character)
        options = {"units": units, "up_axis": up} | {k: v for k, v in options.items() if v is not None}
    opts = resolve_options(args.target, **{k: v for k, v in options.items() if v is not None})
    motion = given if own else to_t2m(given, args.motion)   # here, so that a rig it cannot read names the file
    res = retarget_for_output(motion, character, opts, args.map, foot_ik=not args.no_foot_ik, start=args.start)
    write_and_report(res, args.out, opts, args.target)
    return 0


def write_and_report(res, outs: list[str], opts, target: str | None) -> None:
    """Write the transfer ``res`` to each of ``outs`` and say what was written and how to import it.

    The joints mapped and the root path's scale, then per file its frames, rate, units and up axis and the
    importer's settings (``pgr2m retarget`` and ``pgr2m export --character`` alike)."""
    from pathlib import Path

    from pgr2m.character.writers import write_retargeted
    from pgr2m.exporters import FORMATS
    from pgr2m.exporters.presets import importer_settings

    character, jmap = res.character, res.joint_map
    open_ = [n for n, i in jmap.joints.items() if i is None]
    print(f"{character.name}: {len(jmap.mapped())} of 22 joints mapped ({jmap.profile}"
          f"{'; not on it: ' + ', '.join(open_) if open_ else ''}), "
          f"{character.num_joints - len(jmap.mapped())} left at rest; root path ×{res.scale:.3f} (leg length)")
    if {"left_foot", "right_foot"} & set(open_):
        print("  no toe joint mapped: the feet turn as the motion's do, in one piece (map the toes with --map FILE "
              "if the character has them)")
    from pgr2m.cli.values import replacing

    for out in outs:
        was = replacing(out)
        path = write_retargeted(res, out, opts)
        fmt = FORMATS.get(Path(path).suffix.lower(), "")
        own = ("gltf" if character.gltf is not None and character.has_mesh else
               "usd" if character.mesh is not None else None)
        if own == "gltf" and fmt in ("usd", "usdz") or own == "usd" and fmt in ("glb", "gltf", "fbx"):
            into = ".glb, .gltf and .fbx" if own == "gltf" else ".usd*"
            print(f"  {Path(path).name}: pgr2m's mannequin on the character's skeleton, not its own mesh (that "
                  f"goes into {into})")
        units, up = ("m", "Y") if fmt in ("glb", "gltf") else (opts.units, opts.up_axis)
        frames = res.num_frames + (1 if opts.rest_frame else 0)      # --rest-frame: the rest pose first
        rest = " (the first the rest pose)" if opts.rest_frame else ""
        print(f"{path}  {frames} frames{rest} @ {res.fps:g} fps  {units}, {up} up{was}")
        if fmt:
            pelvis = jmap.mapped()["pelvis"]                   # the ground root: the skeleton's root above it
            carrier = character.joint_names[(character.ancestors(pelvis) or [pelvis])[0]]
            print("  " + importer_settings(target, fmt, units, up, res.fps, frames, root_joint=carrier))


def register(cli) -> None:
    """Add ``pgr2m retarget`` and its options to the command line."""
    from pgr2m.exporters.presets import RETARGET_STARTS, ROOT_MOTIONS, TARGETS, UNITS

    p = cli.command("retarget", run)
    p.add_argument("motion", help="input motion (.npz Motion, features/joints .npy, .bvh) on HumanML3D's 22 joints "
                                  "or a rig of a known import profile (Bandai Namco, CMU, Mixamo)")
    p.add_argument("--to", required=True,
                   help="the character: .glb/.gltf (skinned), .fbx (read through Blender), .usd* (UsdSkel) or .bvh")
    p.add_argument("--out", required=True, nargs="+",
                   help="output file(s): .glb .gltf (the character's own mesh) .bvh .usda .usdc .usd .usdz .fbx; no "
                        "extension with --target: the format that application imports best")
    p.add_argument("--map", help='JSON joint map overriding the automatic one: {"joints": {"left_knee": "Knee.L"}}')
    p.add_argument("--target", choices=TARGETS, help="application preset (up axis, units, fps)")
    p.add_argument("--fps", help="'native' (default) or a frame rate to resample to")
    p.add_argument("--units", choices=tuple(UNITS), help="linear units (BVH/USD/FBX; glTF is always m)")
    p.add_argument("--up-axis", choices=("Y", "Z"), help="up axis (BVH/USD/FBX; glTF is always Y)")
    p.add_argument("--root-motion", choices=ROOT_MOTIONS,
                   help="hips: the travel on the pelvis (default); in_place: none; ground: the root along the floor "
                        "under the pelvis (the unreal target's default)")
    p.add_argument("--rest-frame", action="store_true", help="prepend one frame in the character's rest pose")
    p.add_argument("--no-foot-ik", action="store_true", help="no leg IK onto the motion's scaled ankle paths")
    p.add_argument("--start", choices=RETARGET_STARTS, default="character",
                   help="character (default): the first frame's pelvis over the character's root, the path and "
                        "heading as the motion's; motion: where the motion has it (a take where the actor stood in "
                        "the capture volume), scaled with the legs about the origin")
