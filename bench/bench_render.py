"""Render speed: frames/s per back end, size and shadows; seconds for a 10 s two-figure comparison MP4.

Targets on the CPU with EGL at 640×480 (issue 7): ≥ 20 frames/s for one figure without shadows, ≥ 12 with;
a 10 s two-figure comparison MP4 in < 40 s end to end. Issue 20: the HumanML3D sample clip (170 frames) to a
960×960 GIF with shadows, end to end through ``render_to_file``, against the official renderer's kind of
output (target ≥ 2× its frames/s): ``_stick_figure_gif960`` draws the same clip the way the official code's
visualisation does (a new 960×960 matplotlib 3-D figure per frame, the five kinematic chains as lines, a GIF
through imageio). ``--pairs N`` runs ours (``--variants``: ``shadows`` or ``plain``, ``/w1`` ``/w2`` for the
worker count) and the stick figure alternated, each in a fresh process, and prints the ratio per pair; without
it the GIF case runs once per back end. Reported: wall-clock frames/s and CPU time per frame (this process with
llvmpipe's threads; child processes: render workers; ffmpeg for MP4), from after each side's imports (matplotlib and
imageio; pgr2m.render, the back-end probe and pyrender) and, in brackets, with them. Each back end runs in its own
process (PyOpenGL fixes its platform at import).

    .venv/bin/python bench/bench_render.py [--backends egl osmesa] [--frames 60] [--no-e2e] [--no-gif] [--clip X]
    .venv/bin/python bench/bench_render.py --pairs 3 --variants shadows/w1 plain/w1 shadows/w2
    .venv/bin/python bench/bench_render.py --pairs 4 --variants shadows/w1 shadows --before 1a855e5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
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
# the official code's stick figure (T2M-GPT's lineage, which PGR²M's visualisation keeps): HumanML3D's five
# kinematic chains (right leg, left leg, spine to head, right arm, left arm) and their colours
T2M_CHAINS = (
    (0, 2, 5, 8, 11),
    (0, 1, 4, 7, 10),
    (0, 3, 6, 9, 12, 15),
    (9, 14, 17, 19, 21),
    (9, 13, 16, 18, 20),
)
T2M_CHAIN_COLORS = ("red", "blue", "black", "red", "blue")


def _stick_figure_gif960(clip: str) -> dict:
    """The official renderer's way, as a baseline: per frame a new 10×10-inch, 96-dpi matplotlib figure (960×960)
    with a 3-D axes (elevation 110°, azimuth −90°, camera distance 7.5), a grey translucent floor, the root's
    trajectory so far and the five chains as 4-px lines, rasterised by Agg, then all frames written as one GIF
    (imageio over Pillow, 50 ms a frame). Root-centred, floor at the lowest joint, ±2 m limits, title on top."""
    import numpy as np

    i0 = time.perf_counter()
    import imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    imports = time.perf_counter() - i0
    data = np.load(clip).astype(np.float64).copy()  # (T, 22, 3)
    t0, p0 = time.perf_counter(), time.process_time()
    lo, hi = data.min(axis=(0, 1)), data.max(axis=(0, 1))
    data[..., 1] -= lo[1]
    path = data[:, 0, [0, 2]].copy()  # (T, 2) root on the floor
    data[..., 0] -= data[:, :1, 0]
    data[..., 2] -= data[:, :1, 2]
    frames = []
    for t in range(len(data)):
        fig = plt.figure(figsize=(10, 10), dpi=96)
        fig.suptitle(os.path.basename(clip), fontsize=16)
        ax = fig.add_subplot(projection="3d")
        ax.set_xlim(-2, 2)
        ax.set_ylim(-2, 2)
        ax.set_zlim(0, 2)
        ax.grid(False)
        ax.view_init(elev=110, azim=-90)
        ax.set_box_aspect(None, zoom=10 / 7.5)  # matplotlib's old default distance 10 over the official 7.5
        x0, x1 = lo[0] - path[t, 0], hi[0] - path[t, 0]
        z0, z1 = lo[2] - path[t, 1], hi[2] - path[t, 1]
        floor = Poly3DCollection([[[x0, 0, z0], [x0, 0, z1], [x1, 0, z1], [x1, 0, z0]]])
        floor.set_facecolor((0.5, 0.5, 0.5, 0.5))
        ax.add_collection3d(floor)
        if t > 1:
            tr = path[:t] - path[t]
            ax.plot3D(tr[:, 0], np.zeros(len(tr)), tr[:, 1], linewidth=1.0, color="blue")
        for chain, colour in zip(T2M_CHAINS, T2M_CHAIN_COLORS, strict=True):
            c = list(chain)
            ax.plot3D(data[t, c, 0], data[t, c, 1], data[t, c, 2], linewidth=4.0, color=colour)
        plt.axis("off")
        ax.set_xticklabels([])
        ax.set_yticklabels([])
        ax.set_zticklabels([])
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba()).copy())  # (960, 960, 4)
        plt.close(fig)
    with tempfile.TemporaryDirectory() as tmp:
        imageio.mimsave(os.path.join(tmp, "clip.gif"), frames, duration=50)
        if os.environ.get("PGR2M_BENCH_KEEP"):
            import shutil

            shutil.copy(os.path.join(tmp, "clip.gif"), os.environ["PGR2M_BENCH_KEEP"])
    wall, cpu = time.perf_counter() - t0, time.process_time() - p0
    return {
        "frames": len(frames),
        "fps": len(frames) / wall,
        "fps_imports": len(frames) / (wall + imports),
        "import_s": imports,
        "cpu_ms": 1000 * cpu / len(frames),
    }


def _gif960(clip: str, shadows: bool = True, workers: int | None = None) -> dict:
    """The clip as a 960×960 GIF, end to end (load excluded): frames/s wall, CPU ms per frame.

    ``fps`` counts from after the imports (pgr2m.render, the back-end probe and pyrender, which the first render
    would import), as the stick figure's counts from after matplotlib's; ``fps_imports`` with them, for both.
    """
    import numpy  # noqa: F401 - imported before the clock starts, as for the stick figure

    i0 = time.perf_counter()
    from pgr2m.data.motion_io import load_motion
    from pgr2m.render import RenderConfig, StageConfig, Track, render_to_file, select_backend

    select_backend()
    import pyrender  # noqa: F401

    imports = time.perf_counter() - i0
    motion = load_motion(clip)
    with tempfile.TemporaryDirectory() as tmp:
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0, p0 = time.perf_counter(), time.process_time()
        res = render_to_file(
            [Track(motion, os.path.basename(clip))],
            os.path.join(tmp, "clip.gif"),
            RenderConfig(
                960,
                960,
                stage=StageConfig(shadows=shadows),
                **({} if workers is None else {"workers": workers}),
            ),
        )
        if os.environ.get("PGR2M_BENCH_KEEP"):
            import shutil

            shutil.copy(os.path.join(tmp, "clip.gif"), os.environ["PGR2M_BENCH_KEEP"])
        wall, cpu = time.perf_counter() - t0, time.process_time() - p0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    child = (c1.ru_utime + c1.ru_stime) - (c0.ru_utime + c0.ru_stime)
    return {
        "frames": res.frames,
        "fps": res.frames / wall,
        "fps_imports": res.frames / (wall + imports),
        "import_s": imports,
        "cpu_ms": 1000 * cpu / res.frames,
        "child_cpu_ms": 1000 * child / res.frames,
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


def _run_gif(clip: str, what: str, tree: str | None = None) -> dict:
    """One GIF run in a fresh process; ``tree``: an older checkout (``--before``) whose own bench and code run it."""
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env.setdefault("OMP_NUM_THREADS", "1")
    bench = __file__
    if tree is not None:
        env["PYTHONPATH"] = tree  # ahead of the editable install of this checkout
        bench = os.path.join(tree, "bench", "bench_render.py")
    load = os.getloadavg()[0]
    proc = subprocess.run(
        [sys.executable, bench, "--inner-gif", what, "--clip", clip],
        capture_output=True,
        text=True,
        env=env,
        cwd=tree,
    )
    if proc.returncode != 0:
        raise SystemExit(f"{what}: failed: {proc.stderr.strip()[-800:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["load"] = (load + os.getloadavg()[0]) / 2
    return res


def _old_tree(commit: str, into: str) -> str:
    """Extract ``commit`` of this repository (``git archive``; the repository is only read) as an importable tree."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    archive = subprocess.run(["git", "-C", root, "archive", commit], capture_output=True)
    if archive.returncode != 0:
        raise SystemExit(f"--before {commit}: {archive.stderr.decode(errors='replace').strip()}")
    subprocess.run(["tar", "-x", "-C", into], input=archive.stdout, check=True)
    for sub in ("render", "exporters"):  # installed as pgr2m.render, pgr2m.exporters (pyproject's package-dir)
        if os.path.isdir(os.path.join(into, sub)) and not os.path.exists(os.path.join(into, "pgr2m", sub)):
            os.symlink(os.path.join("..", sub), os.path.join(into, "pgr2m", sub))
    return into


def _pairs(clip: str, pairs: int, variants: list[str], before: str | None = None) -> None:
    """Ours (each variant) and the official-style stick figure, alternated, each in a fresh process; ratios per
    pair (the machine's load changes between pairs, not within one). ``before``: a commit whose renderer (one
    process, shadows) runs in each pair too, after the stick figure."""
    if not os.path.exists(clip):
        raise SystemExit(f"{clip} not found (give --clip)")
    if before is not None:
        with tempfile.TemporaryDirectory() as tmp:
            _pairs_in(clip, pairs, variants, _old_tree(before, tmp), before)
    else:
        _pairs_in(clip, pairs, variants, None, None)


def _pairs_in(clip: str, pairs: int, variants: list[str], tree: str | None, before: str | None) -> None:
    print(
        f"960x960 GIF of {os.path.basename(clip)}, end to end; {pairs} alternated pairs; {os.cpu_count()} CPUs"
    )
    print("frames/s from after the imports, then [with the imports]; ratios likewise")
    ratios: dict[str, list[float]] = {v: [] for v in variants}
    with_imports: dict[str, list[float]] = {v: [] for v in variants}
    old_ratios: list[float] = []
    for i in range(pairs):
        stick = _run_gif(clip, "stick")
        print(
            f"pair {i + 1}  stick figure    {stick['fps']:6.2f} [{stick['fps_imports']:5.2f}] frames/s  "
            f"({stick['cpu_ms']:4.0f} CPU-ms/frame, imports {stick['import_s']:.2f} s, load {stick['load']:.1f})",
            flush=True,
        )
        if tree is not None:
            old = _run_gif(clip, "shadows/w1", tree)
            old_ratios.append(old["fps"] / stick["fps"])
            print(
                f"pair {i + 1}  before {before[:9]:9s} {old['fps']:6.2f} frames/s  ({old['cpu_ms']:4.0f} CPU-ms/frame + "
                f"{old.get('child_cpu_ms', old.get('ffmpeg_cpu_ms', 0.0)):.0f} in child processes, "
                f"load {old['load']:.1f})  ×{old_ratios[-1]:.2f}",
                flush=True,
            )
        for v in variants:
            ours = _run_gif(clip, v)
            ratios[v].append(ours["fps"] / stick["fps"])
            with_imports[v].append(ours["fps_imports"] / stick["fps_imports"])
            print(
                f"pair {i + 1}  pgr2m {v:9s} {ours['fps']:6.2f} [{ours['fps_imports']:5.2f}] frames/s  "
                f"({ours['cpu_ms']:4.0f} CPU-ms/frame + {ours['child_cpu_ms']:.0f} in child processes (workers), "
                f"imports {ours['import_s']:.2f} s, load {ours['load']:.1f})  ×{ratios[v][-1]:.2f} "
                f"[×{with_imports[v][-1]:.2f}]",
                flush=True,
            )
    if old_ratios:
        r = sorted(old_ratios)
        print(f"before ({before}): ×{r[0]:.2f}–{r[-1]:.2f} the stick figure's frames/s (median ×{statistics.median(r):.2f})")
    for v in variants:
        r, ri = sorted(ratios[v]), sorted(with_imports[v])
        print(
            f"pgr2m {v}: ×{r[0]:.2f}–{r[-1]:.2f} the stick figure's frames/s (median ×{statistics.median(r):.2f}); "
            f"with the imports ×{ri[0]:.2f}–{ri[-1]:.2f} (median ×{statistics.median(ri):.2f})"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backends", nargs="+", default=["egl", "osmesa"])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--no-e2e", action="store_true")
    ap.add_argument("--no-gif", action="store_true", help="skip the 960×960 GIF of the HumanML3D clip")
    ap.add_argument("--clip", default=SAMPLE_CLIP, help="joints (T, 22, 3) .npy for the 960×960 GIF case")
    ap.add_argument(
        "--pairs",
        type=int,
        default=0,
        help="only the 960×960 GIF: N alternated runs, ours and the stick figure",
    )
    ap.add_argument(
        "--variants", nargs="+", default=["shadows"], help="ours in --pairs: shadows, plain, shadows/w1, …"
    )
    ap.add_argument(
        "--before",
        metavar="COMMIT",
        help="with --pairs: also run the renderer of COMMIT (git archive of this repository) in each pair",
    )
    ap.add_argument("--inner", help=argparse.SUPPRESS)
    ap.add_argument("--inner-gif", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inner_gif:
        if args.inner_gif == "stick":
            res = _stick_figure_gif960(args.clip)
        else:
            kind, _, w = args.inner_gif.partition("/")
            res = _gif960(args.clip, shadows=kind == "shadows", workers=int(w[1:]) if w else None)
        print(json.dumps(res))
        return
    if args.pairs:
        _pairs(args.clip, args.pairs, args.variants, args.before)
        return
    if args.inner:
        print(
            json.dumps(_inner(args.inner, args.frames, not args.no_e2e, None if args.no_gif else args.clip))
        )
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
                f"{g['child_cpu_ms']:.0f} in child processes; the stick figure: --pairs)"
            )


if __name__ == "__main__":
    main()
