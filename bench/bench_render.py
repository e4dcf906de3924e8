"""Render speed: frames/s per back end, size and shadows; seconds for a 10 s two-figure comparison MP4.

Targets on the CPU with EGL at 640×480 (issue 7): ≥ 20 frames/s for one figure without shadows, ≥ 12 with;
a 10 s two-figure comparison MP4 in < 40 s end to end. Issue 20: the HumanML3D sample clip (170 frames) to a
960×960 GIF with shadows, end to end through ``render_to_file``, against the official matplotlib stick-figure
renderer's 8.3–9.7 frames/s on this machine (target ≥ 2× that); it runs when the clip is there (``--clip``),
and reports wall-clock frames/s and CPU time per frame (this process, llvmpipe's threads, and ffmpeg). Each back
end runs in its own process (PyOpenGL fixes its platform at import).

    .venv/bin/python bench/bench_render.py [--backends egl osmesa] [--frames 60] [--no-e2e] [--no-gif] [--clip X]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time


def _rate(frames) -> tuple[float, float]:
    """(frames/s wall clock, CPU ms per frame over all threads) after the first frame (scene build, shaders)."""
    next(frames)
    t0, c0 = time.perf_counter(), time.process_time()
    n = sum(1 for _ in frames)
    return n / (time.perf_counter() - t0), 1000 * (time.process_time() - c0) / n


SAMPLE_CLIP = "/work/shared/data/humanml3d-sample/new_joints/012314.npy"


def _gif960(clip: str) -> dict:
    """The clip as a 960×960 GIF with shadows, end to end (load excluded): frames/s wall, CPU ms per frame."""
    from pgr2m.data.motion_io import load_motion
    from pgr2m.render import RenderConfig, StageConfig, Track, render_to_file

    motion = load_motion(clip)
    with tempfile.TemporaryDirectory() as tmp:
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0, p0 = time.perf_counter(), time.process_time()
        res = render_to_file(
            [Track(motion, os.path.basename(clip))],
            os.path.join(tmp, "clip.gif"),
            RenderConfig(960, 960, stage=StageConfig(shadows=True)),
        )
        wall, cpu = time.perf_counter() - t0, time.process_time() - p0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    child = (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)
    return {
        "frames": res.frames,
        "fps": res.frames / wall,
        "cpu_ms": 1000 * cpu / res.frames,
        "ffmpeg_cpu_ms": 1000 * child / res.frames,
    }


def _inner(backend: str, frames: int, e2e: bool, clip: str | None = None) -> dict:
    from pgr2m.data.procedural import walk, wave
    from pgr2m.render import RenderConfig, StageConfig, Track, render_frames, render_to_file, select_backend

    select_backend(backend)
    out: dict = {"backend": backend, "fps": {}}
    one = walk(seconds=frames / 20.0)
    for w, h in ((640, 480), (1280, 720)):
        for shadows in (False, True):
            cfg = RenderConfig(w, h, stage=StageConfig(shadows=shadows), captions=False, timeline=False)
            out["fps"][f"{w}x{h}{' shadows' if shadows else ''}"] = _rate(render_frames([Track(one)], cfg))
        cfg = RenderConfig(w, h, stage=StageConfig(shadows=True))
        out["fps"][f"{w}x{h} shadows+overlay"] = _rate(render_frames([Track(one, "walk")], cfg))
    if e2e:
        a, b = walk(seconds=10.0), wave(seconds=10.0)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = render_to_file(
                [Track(a, "CoMo"), Track(b, "PGR²M")],
                os.path.join(tmp, "cmp.mp4"),
                RenderConfig(640, 480),
                caption=["a person walks forward"],
            )
            out["e2e_s"] = time.perf_counter() - t0
            out["e2e_frames"] = res.frames
    if clip:
        out["gif960"] = _gif960(clip)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backends", nargs="+", default=["egl", "osmesa"])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--no-e2e", action="store_true")
    ap.add_argument("--no-gif", action="store_true", help="skip the 960×960 GIF of the HumanML3D clip")
    ap.add_argument("--clip", default=SAMPLE_CLIP, help="joints (T, 22, 3) .npy for the 960×960 GIF case")
    ap.add_argument("--inner", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inner:
        print(json.dumps(_inner(args.inner, args.frames, not args.no_e2e, None if args.no_gif else args.clip)))
        return
    if not args.no_gif and not os.path.exists(args.clip):
        print(f"960x960 GIF case skipped: {args.clip} not found (give --clip, or --no-gif)")
        args.no_gif = True
    print(
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (the targets assume an idle machine)"
    )
    for backend in args.backends:
        env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
        cmd = [sys.executable, __file__, "--inner", backend, "--frames", str(args.frames)]
        if args.no_e2e:
            cmd.append("--no-e2e")
        cmd += ["--no-gif"] if args.no_gif else ["--clip", args.clip]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            print(f"{backend}: failed: {proc.stderr.strip().splitlines()[-1:]}")
            continue
        res = json.loads(proc.stdout.strip().splitlines()[-1])
        for key, (fps, cpu) in res["fps"].items():
            print(f"{backend:7s} {key:26s} {fps:6.1f} frames/s  ({cpu:5.1f} CPU-ms/frame)")
        if "e2e_s" in res:
            print(
                f"{backend:7s} 10 s two-figure MP4 640x480 {res['e2e_s']:6.1f} s end to end "
                f"({res['e2e_frames']} frames)"
            )
        if "gif960" in res:
            g = res["gif960"]
            print(
                f"{backend:7s} clip → 960x960 GIF shadows  {g['fps']:6.2f} frames/s end to end "
                f"({g['frames']} frames; {g['cpu_ms']:.0f} CPU-ms/frame render, "
                f"{g['ffmpeg_cpu_ms']:.0f} ffmpeg; official stick figure 8.3–9.7)"
            )


if __name__ == "__main__":
    main()
