"""The common jobs in a few calls — what ``import pgr2m`` offers (the README's Python example uses exactly these).

    import pgr2m
    model = pgr2m.load_model()                               # the built-in default model
    walk, = pgr2m.generate("a person walks forward", model, seconds=4, seed=0)
    pgr2m.export(walk, "walk.glb", target="blender")         # also .usda/.usdc/.usdz/.bvh/.gltf
    pgr2m.render_motions([walk], "walk.mp4")                 # .mp4, .gif or .png
    raised = pgr2m.edit(walk, "raise the left arm", model, frames=(20, 60))
    shot = pgr2m.generate_shot("0-4: a person walks forward; 4-7: a person bows", model)   # any length

Each function is a thin front over the library (:mod:`pgr2m.pipeline`, :mod:`pgr2m.exporters`,
:mod:`pgr2m.render`); a model argument is a loaded ``TextToMotionModel``, a folder, or ``"default"``.
Optional parts (usd-core, the renderer) raise an ``InputError`` naming the extra to install when missing.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pgr2m.errors import InputError
from pgr2m.motion import Motion

if TYPE_CHECKING:  # pragma: no cover
    from pgr2m.pipeline.edit import EditResult
    from pgr2m.pipeline.text_to_motion import TextToMotionModel
    from pgr2m.render.compose import RenderResult

__all__ = ["load_model", "generate", "generate_shot", "edit", "export", "render_motions", "load_motion"]

_LOADED: dict[str, Any] = {}


def load_model(model: str | os.PathLike = "default", map_location: str = "cpu") -> TextToMotionModel:
    """Load a text-to-motion model: ``"default"`` (the shipped one), a ``pgr2m train refine`` run or a bundle.

    Each folder is loaded once per process.
    """
    from pgr2m.pipeline.bundle import resolve_model_arg
    from pgr2m.pipeline.text_to_motion import TextToMotionModel

    folder = str(resolve_model_arg(model).resolve())
    if folder not in _LOADED:
        _LOADED[folder] = TextToMotionModel.load(folder, map_location=map_location)
    return _LOADED[folder]


def _model(model) -> TextToMotionModel:
    return load_model(model) if model is None or isinstance(model, (str, os.PathLike)) else model


def generate(text: str | Sequence[str], model: Any = "default", **options: Any) -> list[Motion]:
    """Generate motions for ``text`` (one or several prompts).

    ``options`` as :func:`pgr2m.pipeline.generate.generate` (``backend``, ``seconds``, ``seed``, ``n``,
    ``temperature`` …).
    """
    from pgr2m.pipeline.generate import generate as _generate

    return _generate(text, _model(model), **options)


def generate_shot(timeline: str | Sequence[str], model: Any = "default", **options: Any) -> Motion:
    """One continuous motion of any length from a timeline, ``"0-4: a person walks forward; 4-7: a person bows"``.

    ``options`` as :func:`pgr2m.pipeline.shots.generate_shot` (``backend``, ``seed``, ``guidance`` …); what
    ``pgr2m generate --timeline`` makes.
    """
    from pgr2m.pipeline.shots import generate_shot as _shot

    if isinstance(timeline, tuple):
        timeline = list(timeline)
    return _shot(timeline, _model(model), **options)


def edit(motion: Motion, instruction: str | None = None, model: Any = "default", *,
         frames: tuple[int, int] | None = None, **options: Any) -> EditResult:
    """Edit ``motion`` over ``frames`` (start, stop) by an ``instruction`` in plain words and/or ``changes``.

    ``changes`` as ``["left elbow: straight", …]``; ``options`` as :func:`pgr2m.pipeline.edit.edit`. The span is
    cleaned up (planted feet, a floor, no jitter; every other frame kept bit-identical) unless ``cleanup=False``,
    as ``pgr2m edit`` does unless ``--no-cleanup``.
    """
    from pgr2m.pipeline.edit import edit as _edit

    return _edit(motion, _model(model), frames=frames, instruction=instruction, **options)


def export(motion: Motion, path: str | os.PathLike, target: str | None = None, **options: Any) -> Path:
    """Write ``motion`` to ``path`` in the format its extension names.

    ``target`` (blender, maya, unreal, unity, omniverse, houdini) sets units, axes and rate; without one the
    file is in metres, Y up, at the motion's own fps.
    """
    from pgr2m.exporters import export as _export

    return _export(motion, path, target=target, **options)


def render_motions(motions: Motion | Sequence[Motion], out: str | os.PathLike, *, layout: str = "grid",
           labels: Sequence[str] | None = None, size: tuple[int, int] = (640, 480),
           caption: Sequence[str] = (), span: tuple[int, int] | None = None) -> RenderResult:
    """Render motions side by side (``grid``), as ghosts (``overlay``) or as a ``filmstrip`` to .mp4/.gif/.png."""
    try:
        from pgr2m.render import RenderConfig, Track, render_to_file
    except ImportError as exc:
        raise InputError(f"rendering needs the renderer's packages ({exc.name} is missing); install them with "
                         "pip install 'pgr2m[render]'") from None
    motions = [motions] if isinstance(motions, Motion) else list(motions)
    if not motions:
        raise InputError("render needs at least one motion")
    labels = list(labels) if labels is not None else [str(m.metadata.get("backend", "")) for m in motions]
    if len(labels) != len(motions):
        raise InputError(f"got {len(labels)} labels for {len(motions)} motions")
    tracks = [Track(m, lab) for m, lab in zip(motions, labels, strict=True)]
    config = RenderConfig(width=int(size[0]), height=int(size[1]), layout=layout)
    return render_to_file(tracks, out, config, list(caption), span)


def load_motion(path: str | os.PathLike) -> Motion:
    """Read a Motion from a file.

    The file is an ``.npz`` (what ``generate`` writes), HumanML3D features ``.npy`` (T, 263), joints ``.npy``
    (T, 22, 3) in metres, or a ``.bvh``.
    """
    from pgr2m.data.motion_io import load_motion as _load

    return _load(path)
