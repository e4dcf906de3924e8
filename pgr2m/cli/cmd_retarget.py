"""``pgr2m retarget``: put a motion on the animator's own character.

    pgr2m retarget MOTION --to CHARACTER.{glb,gltf,fbx,bvh,usd*} --out OUT.{glb,gltf,bvh,usda,usdc,usd,usdz,fbx}
                   [OUT2 …] [--map MAP.json] [--target blender|maya|unreal|unity|omniverse|houdini]
                   [--fps native|24|30|60] [--units m|cm] [--up-axis Y|Z] [--root-motion hips|in_place] [--rest-frame]
                   [--no-foot-ik]

The character's joints are mapped automatically (built-in profiles: Mixamo, Unreal mannequin, SMPL, CMU,
Bandai Namco; else by name); ``--map`` overrides. A glTF character is written with its own mesh animated.
"""

from __future__ import annotations

import argparse


def run(args: argparse.Namespace) -> int:
    from pgr2m.character import map_joints, read_character
    from pgr2m.character.transfer import RetargetConfig, retarget
    from pgr2m.character.writers import OUTPUT_SUFFIXES, write_retargeted
    from pgr2m.cli.cmd_export import _fps, _with_recommended_suffix
    from pgr2m.data.motion_io import load_motion
    from pgr2m.errors import InputError
    from pgr2m.exporters.presets import resolve_options
    from pgr2m.motion import Motion, resample_positions

    args.out = [_with_recommended_suffix(out, args.target) for out in args.out]
    for out in args.out:
        suffix = "." + out.rsplit(".", 1)[-1].lower() if "." in out else ""
        if suffix not in OUTPUT_SUFFIXES:
            raise InputError(f"{out}: unknown retarget output format {suffix or '(no extension)'!r}; expected one of "
                             f"{', '.join(OUTPUT_SUFFIXES)}")
    fps = _fps(args.fps) if args.fps else None
    opts = resolve_options(args.target, up_axis=args.up_axis, units=args.units, fps=fps,
                           root_motion=args.root_motion, rest_frame=True if args.rest_frame else None)
    motion = load_motion(args.motion)
    character = read_character(args.to)
    jmap = map_joints(character, args.map)
    if opts.fps is not None and abs(float(opts.fps) - motion.fps) > 1e-9:
        motion = Motion(motion.joint_names, motion.parents,
                        resample_positions(motion.positions, motion.fps, float(opts.fps)), float(opts.fps),
                        metadata=dict(motion.metadata))
    res = retarget(motion, character, jmap, RetargetConfig(foot_ik=not args.no_foot_ik))
    print(f"{character.name}: {len(jmap.mapped())} of 22 joints mapped ({jmap.profile}), "
          f"{character.num_joints - len(jmap.mapped())} left at rest; root path ×{res.scale:.3f} (leg length)")
    for out in args.out:
        path = write_retargeted(res, out, opts)
        print(f"{path}  {res.num_frames} frames @ {res.fps:g} fps  {opts.units}, {opts.up_axis} up")
    return 0


def register(cli) -> None:
    from pgr2m.exporters.presets import TARGETS, UNITS

    p = cli.command("retarget", run)
    p.add_argument("motion", help="input motion (.npz Motion, features/joints .npy) on HumanML3D's 22 joints")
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
    p.add_argument("--root-motion", choices=("hips", "in_place"), help="in_place: no horizontal travel")
    p.add_argument("--rest-frame", action="store_true", help="prepend one frame in the character's rest pose")
    p.add_argument("--no-foot-ik", action="store_true", help="no leg IK onto the motion's scaled ankle paths")
