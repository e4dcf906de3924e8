"""Blender interop check: import each export format into real Blender and compare bone positions.

    .venv/bin/python tools/blender_interop.py [--venv ~/.cache/pgr2m/blender-venv] [--keep DIR] [--target blender]

Outside the default test suite (it downloads Blender as the PyPI wheel ``bpy==5.0.1``, 374 MB, Python 3.11 only,
which needs ``numpy<2`` and so lives in its own virtual environment, created on first use).

Steps:
1. export a procedural walk (turning) as .bvh, .glb, .usda, .usdc, .usdz and .fbx with the project's exporters, and write the
   positions each file should produce (the rig's forward kinematics, converted to Blender's Z-up world in metres);
2. in the Blender venv, for each file: a factory-empty scene at the rig's fps, the format's importer, then at
   several frames the world position of every bone's head (``armature.matrix_world @ pose_bone.head``);
3. compare: per format, the frame offset that Blender's importer applies (BVH frame 0 lands on scene frame 1) and
   the largest bone-head distance in millimetres.

Exit status 0 when every format is within 1 mm at every compared frame, 1 otherwise, 2 when Blender is unavailable.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import numpy as np

BPY = "bpy==5.0.1"
DEFAULT_VENV = Path.home() / ".cache" / "pgr2m" / "blender-venv"
FORMATS = (".bvh", ".glb", ".usda", ".usdc", ".usdz", ".fbx")
TOLERANCE_MM = 1.0

# Runs inside the Blender venv: imports one file per format and prints bone-head world positions as JSON.
INNER = textwrap.dedent(
    """
    import json, sys
    import bpy

    job = json.load(open(sys.argv[1]))
    out = {}
    for item in job["files"]:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        scene.render.fps = int(round(job["fps"]))
        scene.render.fps_base = scene.render.fps / job["fps"]
        path, kind = item["path"], item["kind"]
        if kind == ".bvh":
            z_up = item["up_axis"] == "Z"
            bpy.ops.import_anim.bvh(filepath=path, global_scale=item["meters_per_unit"], frame_start=1,
                                    use_fps_scale=False, rotate_mode="NATIVE",
                                    axis_forward="Y" if z_up else "-Z", axis_up="Z" if z_up else "Y")
        elif kind in (".glb", ".gltf"):
            bpy.ops.import_scene.gltf(filepath=path)
        elif kind == ".fbx":
            bpy.ops.import_scene.fbx(filepath=path, use_anim=True, ignore_leaf_bones=False,
                                     automatic_bone_orientation=False)
        else:
            bpy.ops.wm.usd_import(filepath=path)
        arms = [o for o in scene.objects if o.type == "ARMATURE"]
        if not arms:
            out[kind] = {"error": "no armature after import"}
            continue
        arm = arms[0]
        names = item["names"]
        missing = [n for n in names if n not in arm.pose.bones]
        if missing:
            out[kind] = {"error": "bones missing: " + ", ".join(missing[:5]),
                         "bones": [b.name for b in arm.pose.bones][:30]}
            continue
        frames = {}
        for f in job["frames"]:
            scene.frame_set(f)
            bpy.context.view_layer.update()
            mw = arm.matrix_world
            frames[str(f)] = [list(mw @ arm.pose.bones[n].head) for n in names]
        out[kind] = {"frames": frames, "scene_frames": [scene.frame_start, scene.frame_end]}
    print("PGR2M-RESULT " + json.dumps(out))
    """
)


def ensure_venv(venv: Path) -> Path:
    py = venv / "bin" / "python"
    if py.exists() and subprocess.run([str(py), "-c", "import bpy"], capture_output=True).returncode == 0:
        return py
    if sys.version_info[:2] != (3, 11):
        print(f"note: {BPY} needs Python 3.11; creating the venv with python3.11", file=sys.stderr)
    print(f"creating {venv} with {BPY} (a 374 MB download, once) …", file=sys.stderr)
    venv.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run(["python3.11", "-m", "venv", str(venv)], check=True)
    subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", BPY, "numpy<2"], check=True
    )
    return py


def blender_world(positions_y_up: np.ndarray) -> np.ndarray:
    """Our Y-up metres (…, 3) → Blender's Z-up world: (x, y, z) → (x, −z, y)."""
    p = np.asarray(positions_y_up, dtype=np.float64)
    return np.stack((p[..., 0], -p[..., 2], p[..., 1]), axis=-1)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--venv", type=Path, default=DEFAULT_VENV, help=f"the Blender venv (default {DEFAULT_VENV})"
    )
    ap.add_argument("--keep", type=Path, help="keep the exported files in this folder")
    ap.add_argument("--target", default="blender", help="export preset (default blender)")
    ap.add_argument("--frames", type=int, nargs="*", default=[0, 7, 19, 33], help="output frames to compare")
    args = ap.parse_args()

    from pgr2m.data.procedural import walk
    from pgr2m.exporters import export, prepare

    try:
        py = ensure_venv(args.venv)
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        print(f"Blender (the {BPY} wheel) is not available: {exc}", file=sys.stderr)
        return 2
    motion = walk(seconds=2.0, turn_deg=60.0)
    rig = prepare(motion, args.target)
    frames = [f for f in args.frames if 0 <= f < rig.num_frames]
    want: dict[str, np.ndarray] = {}
    with tempfile.TemporaryDirectory(prefix="pgr2m-blender-") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        files = []
        for suffix in FORMATS:
            path = export(motion, folder / f"walk{suffix}", args.target)
            # what the exporter writes for this format (BVH: no ground root; glTF: Y up, metres)
            overrides = {
                ".bvh": {"root_motion": "hips"} if rig.animated_translation != (0,) else {},
                ".glb": {"up_axis": "Y", "units": "m"},
            }.get(suffix, {})
            frig = prepare(motion, args.target, **overrides)
            world = frig.world_positions() * frig.meters_per_unit  # metres, the file's up axis
            want[suffix] = blender_world(world) if frig.up_axis == "Y" else world  # Blender is Z up
            files.append(
                {
                    "path": str(path),
                    "kind": suffix,
                    "names": list(frig.joint_names),
                    "up_axis": frig.up_axis,
                    "meters_per_unit": frig.meters_per_unit,
                }
            )
        # Blender frames to read: our frame f may land on f or f + 1 depending on the importer
        scene_frames = sorted({f + d for f in frames for d in (0, 1)})
        job = Path(tmp) / "job.json"
        job.write_text(json.dumps({"files": files, "fps": rig.fps, "frames": scene_frames}))
        inner = Path(tmp) / "inner.py"
        inner.write_text(INNER)
        env = dict(os.environ, PYTHONNOUSERSITE="1")
        proc = subprocess.run([str(py), str(inner), str(job)], capture_output=True, text=True, env=env)
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("PGR2M-RESULT ")]
        if proc.returncode != 0 or not lines:
            print(proc.stdout[-3000:], proc.stderr[-3000:], sep="\n", file=sys.stderr)
            return 1
        result = json.loads(lines[-1].split(" ", 1)[1])
    print(
        f"motion: {motion.num_frames} frames @ {motion.fps:g} fps → preset {args.target!r}: {rig.num_frames} frames "
        f"@ {rig.fps:g} fps, {rig.units}, {rig.up_axis} up; compared frames {frames}"
    )
    ok = True
    for suffix in FORMATS:
        r = result.get(suffix, {})
        if "error" in r:
            print(f"{suffix:6s} FAILED: {r['error']} {r.get('bones', '')}")
            ok = False
            continue
        per_offset = {}
        for off in (0, 1):
            errs = [
                np.linalg.norm(np.array(r["frames"][str(f + off)]) - want[suffix][f], axis=-1).max()
                for f in frames
            ]
            per_offset[off] = float(max(errs)) * 1000.0
        offset = min(per_offset, key=per_offset.get)
        worst, other = per_offset[offset], per_offset[1 - offset]
        status = "ok" if worst < TOLERANCE_MM else "MISMATCH"
        ok &= worst < TOLERANCE_MM
        print(
            f"{suffix:6s} scene frame = our frame + {offset}; max bone-head error {worst:8.3f} mm over "
            f"{len(frames)} frames × {len(want[suffix][0])} bones  {status}  (one frame off: {other:.1f} mm; "
            f"scene range {r['scene_frames']})"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
