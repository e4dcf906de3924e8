"""Export time for a 10 s clip: in-process per format (target under 0.2 s each), and ``pgr2m export`` as a
process writing several formats in one call (target under 1 s; it must not import torch).

    .venv/bin/python bench/bench_export.py [--seconds 10] [--repeats 5] [--target maya]

Prints one line per format: best and median wall time of ``pgr2m.exporters.export`` (IK, rig, writer, atomic file
write) over the repeats, after one warm-up export (imports, first-call caches), and the file size; then the
wall time of whole ``python -m pgr2m export CLIP.npz`` processes (one output, and .usda + .bvh + .glb at once,
one IK solve) and whether the process imported torch.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from pgr2m.data.procedural import walk
from pgr2m.exporters import export, prepare

FORMATS = (".bvh", ".usda", ".usdc", ".usdz", ".glb", ".gltf")
TARGET_S = 0.2
PROCESS_TARGET_S = 1.0
# run inside the timed process after the export: did it load torch?
_PROBE = (
    "import sys; from pgr2m.cli import main; rc = main(sys.argv[1:]); "
    "print('TORCH' if 'torch' in sys.modules else 'no-torch'); raise SystemExit(rc)"
)


def _process_times(argv: list[str], repeats: int) -> tuple[list[float], list[float], str]:
    """Wall and CPU (user + system) seconds of each run of a ``pgr2m`` process, and its torch state."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    walls, cpus, torch_state = [], [], ""
    for _ in range(repeats):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", _PROBE, *argv], capture_output=True, text=True, env=env,
                             check=True)
        walls.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
        torch_state = out.stdout.strip().splitlines()[-1]
    return walls, cpus, torch_state


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--target", default=None, help="export preset (default: none, native 20 fps)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    motion = walk(seconds=args.seconds, turn_deg=180.0)
    t0 = time.perf_counter()
    rig = prepare(motion, args.target)
    t_rig = time.perf_counter() - t0
    print(
        f"clip: {args.seconds:g} s, {motion.num_frames} frames @ {motion.fps:g} fps, {motion.num_joints} joints; "
        f"target preset: {args.target or 'none'} → {rig.num_frames} frames @ {rig.fps:g} fps; "
        f"torch threads {args.threads}"
    )
    print(
        f"IK + rig alone: {t_rig * 1000:.1f} ms (first call); IK max error {rig.ik_error_m.max() * 1000:.4f} mm"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in FORMATS:
            path = Path(tmp) / f"clip{suffix}"
            export(motion, path, args.target)  # warm-up
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                export(motion, path, args.target)
                times.append(time.perf_counter() - t0)
            best, med = min(times), statistics.median(times)
            flag = "ok" if med < TARGET_S else f"SLOWER than {TARGET_S} s"
            print(
                f"{suffix:6s} best {best * 1000:7.1f} ms  median {med * 1000:7.1f} ms  "
                f"{path.stat().st_size / 1024:8.1f} KiB  {flag}"
            )
        clip = motion.save(Path(tmp) / "clip.npz")
        target = ["--target", args.target] if args.target else []
        for outs in ([".bvh"], [".usda", ".bvh", ".glb"]):
            argv = ["export", str(clip), *(str(Path(tmp) / f"p{o}") for o in outs), *target]
            times, cpus, torch_state = _process_times(argv, args.repeats)
            med = statistics.median(times)
            flag = "ok" if med < PROCESS_TARGET_S and torch_state == "no-torch" else "NOT ok"
            print(f"process 'pgr2m export clip.npz {' '.join('p' + o for o in outs)}': wall best {min(times):.3f} s"
                  f"  median {med:.3f} s; CPU median {statistics.median(cpus):.3f} s  ({torch_state})  {flag}")


if __name__ == "__main__":
    main()
