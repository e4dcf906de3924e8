"""The main job (``./run demo`` → ``pgr2m demo``): one folder that shows what pgr2m does, end to end.

With a text-to-motion model (the built-in default model in ``pgr2m/weights/default`` or ``--model RUN``):

1. generate a few prompts with both backends, PGR²M and CoMo, same seed (``motions/*.npz``), cleaned up
   (:mod:`pgr2m.cleanup`: planted feet, a floor at y = 0, no jitter) as ``generate`` does by default;
2. parse their pose codes (``posecodes/*.json`` and timeline pictures);
3. export each PGR²M motion as USD, BVH and GLB (``export/``);
4. render the CoMo vs PGR²M comparison (``videos/comparison.mp4``), a filmstrip (``videos/filmstrip.png``) and
   an edit before/after clip (``videos/edit_before_after.mp4``, the edited span marked).

Without a model the same steps run on procedural clips (walk, wave, squat) and the generation and editing steps
say what is missing. Everything is written atomically; the function returns what went where.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pgr2m.files import file_stem, write_text_atomic
from pgr2m.motion import Motion
from pgr2m.pipeline.bundle import DEFAULT_MODEL_DIR, default_model_path, resolve_model_arg

__all__ = ["DEMO_PROMPTS", "DEFAULT_MODEL_DIR", "DemoReport", "run_demo", "default_model_path", "resolve_model_arg"]

log = logging.getLogger(__name__)

DEMO_PROMPTS = (
    "a person waves the right hand",
    "a person walks forward looking exhausted",
    "a person raises both hands",
)
EDIT = {"frames": (20, 60), "instruction": "raise the left arm"}


@dataclass
class DemoReport:
    """What the demo made: its output files by group, notes and the time it took."""

    out: Path
    model: str | None
    outputs: dict[str, list[str]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def add(self, group: str, path: Path) -> None:
        """Record ``path`` (inside the output folder) under ``group``."""
        self.outputs.setdefault(group, []).append(str(path.relative_to(self.out)))


def _motions(report: DemoReport, model_path: Path | None, seconds: float, seed: int
             ) -> tuple[list[tuple[str, Motion, Motion | None]], object | None]:
    """(name, PGR²M-or-procedural motion, CoMo motion or None) triples, and the loaded model."""
    if model_path is not None:
        from pgr2m.pipeline.generate import TextToMotionModel, generate

        model = TextToMotionModel.load(model_path)
        ours = generate(list(DEMO_PROMPTS), model, backend="pgr2m", seconds=seconds, seed=seed)
        como = generate(list(DEMO_PROMPTS), model, backend="como", seconds=seconds, seed=seed)
        return [(file_stem(t), a, b) for t, a, b in zip(DEMO_PROMPTS, ours, como, strict=True)], model
    from pgr2m.data.procedural import squat, walk, wave

    report.notes.append("no text-to-motion model is installed (pgr2m/weights/default); the demo used procedural "
                        "clips — pass --model RUN to use a trained one")
    clips = [("walk", walk(seconds=seconds)), ("wave_right", wave(seconds=seconds, side="right")),
             ("squat", squat(seconds=seconds))]
    return [(name, m, None) for name, m in clips], None


def run_demo(out: str | os.PathLike = "pgr2m-demo", model: str | os.PathLike | None = None, seconds: float = 4.0,
             seed: int = 0, size: tuple[int, int] = (640, 480),
             progress: Callable[[str], None] | None = None) -> DemoReport:
    """Run the built-in main job into ``out``: generate, edit, export and render with ``model`` (the default).

    ``progress`` is called with a line per step; the report lists every file written.
    """
    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    step = progress or (lambda msg: log.info(msg))
    model_path = Path(model) if model is not None else default_model_path()
    report = DemoReport(out, str(model_path) if model_path else None)

    step("motions")
    triples, loaded = _motions(report, model_path, seconds, seed)
    for name, ours, como in triples:
        report.add("motions", ours.save(out / "motions" / f"{name}.npz"))
        if como is not None:
            report.add("motions", como.save(out / "motions" / f"{name}.como.npz"))

    step("pose codes")
    from pgr2m.posecodes.document import codes_document, document_json, model_frame_codes
    from pgr2m.posecodes.timeline import draw_timeline

    for name, ours, _ in triples:
        track = model_frame_codes(ours.resampled(20.0).positions)
        doc = codes_document(track, source=f"motions/{name}.npz")
        report.add("posecodes", write_text_atomic(out / "posecodes" / f"{name}.json", document_json(doc)))
        png = out / "posecodes" / f"{name}.png"
        draw_timeline(track.codes.bins, png, frames=track.frames, title=ours.metadata.get("text", name))
        report.add("posecodes", png)

    step("export")
    from pgr2m.exporters import export

    for name, ours, _ in triples:
        for ext in ("usda", "bvh", "glb"):
            report.add("export", export(ours, out / "export" / f"{name}.{ext}"))

    step("render")
    from pgr2m.render import RenderConfig, Track, render_to_file

    cfg = RenderConfig(width=size[0], height=size[1])
    first_name, first, first_como = triples[0]
    if first_como is not None:
        tracks = [Track(first_como, label="CoMo (pose codes)"), Track(first, label="PGR²M (pose + residual)")]
        caption = [f'"{first.metadata.get("text", "")}"', f"seed {seed}"]
    else:
        tracks = [Track(m, label=name) for name, m, _ in triples]
        caption = ["procedural clips (no model installed)"]
    report.add("videos", render_to_file(tracks, out / "videos" / "comparison.mp4", cfg, caption=caption).path)
    strip = RenderConfig(width=size[0] * 2, height=size[1] // 2, layout="filmstrip")
    report.add("videos", render_to_file([Track(first, label=first.metadata.get("text") or first_name)],
                                        out / "videos" / "filmstrip.png",
                                        strip).path)

    step("edit")
    if loaded is not None:
        from pgr2m.pipeline.edit import edit

        res = edit(first, loaded, frames=EDIT["frames"], instruction=EDIT["instruction"],
                   text=first.metadata.get("text"), seed=seed, cleanup=True)
        report.add("motions", res.motion.save(out / "motions" / f"{first_name}.edited.npz"))
        # tint what the edit moved: the joints that went more than 1 cm from the source somewhere in the span
        moved = np.linalg.norm(res.motion.positions - res.before.positions, axis=-1).max(axis=0)    # (J,)
        tracks = [Track(res.before, label="before (the generated motion)"),
                  Track(res.motion, label=f"after: \"{EDIT['instruction']}\"",
                        highlight=frozenset(n for n, d in zip(res.motion.joint_names, moved, strict=True)
                                            if d > 0.01))]
        a, b = EDIT["frames"]
        caption = [f'edit frames {a}:{b}: "{EDIT["instruction"]}"',
                   f"outside the span: the source exactly (max change {res.report.max_outside_change_m:.3g} m)"]
        report.add("videos", render_to_file(tracks, out / "videos" / "edit_before_after.mp4", cfg,
                                            caption=caption, span=EDIT["frames"]).path)
        report.notes.append("edit: " + res.report.summary())
    else:
        report.notes.append("edit before/after skipped: pose-code editing needs a trained model")

    report.seconds = time.perf_counter() - t0
    index = {"model": report.model, "outputs": report.outputs, "notes": report.notes,
             "seconds": round(report.seconds, 1)}
    report.add("index", write_text_atomic(out / "index.json", json.dumps(index, indent=2) + "\n"))
    return report
