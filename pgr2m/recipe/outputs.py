"""A recipe job's outputs: where each goes, how the render is set, made in a staging folder and moved in at once.

:func:`output_paths` names a job's movies and stills under ``out/<job>/`` (exports under ``motions/``, one file
stem per track label); :func:`render_config` turns the job's options into a
:class:`pgr2m.render.RenderConfig`; :func:`make_outputs` renders and exports into a staging folder beside the job's
folder, and :func:`move_in` moves them to their places all or none, the last run's files put back if a move
fails. :func:`backend_name` is the render back-end a record names.
"""

from __future__ import annotations

import os
from pathlib import Path

from pgr2m.errors import InputError
from pgr2m.files import file_stem
from pgr2m.recipe.schema import EXPORT_KINDS, MOVIE_KINDS, Job

__all__ = ["output_paths", "render_config", "make_outputs", "move_in", "backend_name"]


def output_paths(job: Job, out: Path) -> dict[str, Path]:
    """Return where each of the job's rendered outputs (movies, still, filmstrip) goes under ``out/<job>/``."""
    folder = out / job.name
    paths: dict[str, Path] = {}
    for kind in job.options["outputs"]:
        if kind in MOVIE_KINDS:
            paths[kind] = folder / f"{job.name}.{kind}"
        elif kind == "png":
            paths[kind] = folder / f"{job.name}.png"
        elif kind == "filmstrip":
            paths[kind] = folder / f"{job.name}_filmstrip.png"
    return paths


def render_config(job: Job):
    """Return the :class:`pgr2m.render.RenderConfig` the job's options (defaults applied) ask for."""
    from pgr2m.render import RenderConfig, StageConfig, camera_config

    o = job.options
    w, h = (int(x) for x in o.get("size", "640x480").split("x"))
    return RenderConfig(
        width=w,
        height=h,
        fps=o.get("fps"),
        layout=o.get("layout", "grid"),
        camera=camera_config(o.get("camera", "auto")),
        stage=StageConfig(shadows=bool(o.get("shadows", True))),
        captions=bool(o.get("captions", True)),
        filmstrip_poses=int(o.get("poses", 6)),
    )


def move_in(made: list[Path], stage: Path, folder: Path) -> None:
    """Move the outputs made in ``stage`` to their places in ``folder``, all or none.

    The last run's files are put aside in the staging folder first; if a move fails (a locked folder, a full
    disk), those moved in are taken out and the last run's put back, and the error names the output."""
    import contextlib

    folders = [f for f in made if f.is_dir()]
    if folders:                                            # not replaced by a file: refused before any move
        raise InputError(f"{folders[0]}: is a folder where the job writes a file; move it away (nothing of the job "
                         "was replaced)")
    aside = stage / ".replaced"
    placed: list[tuple[Path, Path | None]] = []
    for final in made:
        rel = final.relative_to(folder)
        old = None
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            if final.exists():
                old = aside / rel
                old.parent.mkdir(parents=True, exist_ok=True)
                os.replace(final, old)
            os.replace(stage / rel, final)
        except OSError as exc:
            if old is not None:                            # this output's last-run file, back
                with contextlib.suppress(OSError):
                    os.replace(old, final)
            for f, o in reversed(placed):                  # those moved in: out, the last run's back
                with contextlib.suppress(OSError):
                    f.unlink()
                    if o is not None:
                        os.replace(o, f)
            raise InputError(f"{final}: cannot be written ({exc.strerror or exc}); the job's outputs are left as the "
                             "last run made them") from None
        placed.append((final, old))


def make_outputs(job: Job, out: Path, tracks: list, config, caption: list[str], span, stage: Path) -> list[Path]:
    """Render and export the job's outputs into ``stage``; return the final paths they are made for."""
    from dataclasses import replace

    from pgr2m.render import render_to_file

    folder = out / job.name
    made: list[Path] = []

    def staged(final: Path) -> Path:
        made.append(final)
        return stage / final.relative_to(folder)

    for kind, path in output_paths(job, out).items():
        cfg = replace(config, layout="filmstrip") if kind == "filmstrip" else config
        render_to_file(tracks, staged(path), cfg, caption, span)
    exports = [k for k in job.options["outputs"] if k in EXPORT_KINDS]
    used: set[str] = set()
    for tr in tracks if exports else ():
        slug = file_stem(tr.label, "-", None)
        while slug in used:
            slug += "-2"
        used.add(slug)
        for kind in exports:
            path = staged(folder / "motions" / f"{slug}.{kind}")
            if kind == "npz":
                tr.motion.save(path)
            elif job.options.get("character"):  # onto the recipe's character (pgr2m retarget)
                from pgr2m.character import retarget_to_file

                retarget_to_file(tr.motion, job.options["character"], path)
            else:
                from pgr2m.exporters import export

                export(tr.motion, path)
    return made


def backend_name() -> str | None:
    """Return the name of the render back-end in use (None: none started yet)."""
    from pgr2m.render import current_backend

    backend = current_backend()
    return backend.name if backend else None
