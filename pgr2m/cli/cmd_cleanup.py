"""``pgr2m cleanup``: planted feet, a floor at y = 0 and no jitter for any motion file.

    pgr2m cleanup MOTION --out OUT.{npz,bvh,usda,glb,fbx,…} [--contacts FEATURES.npy] [--cutoff-hz 5]
        [--fast-floor-mm 12] [--keep-floor]

MOTION is anything :func:`pgr2m.data.motion_io.load_motion` reads (.npz, joints or features .npy, .bvh). A features
``.npy`` input (T, 263) also gives the clean-up its foot-contact channels. Writes ``OUT`` — a Motion ``.npz``, or
any format ``pgr2m export`` writes (.bvh, .usda/.usdc/.usd/.usdz, .glb/.gltf, .fbx) with its default options; a BVH
take is written back onto its own skeleton (its joints, hierarchy and joint OFFSETs, in its own units and up axis, posed
exactly: ``export --character take.bvh``) — and ``OUT.cleanup.json`` (the report: contacts, floor, measures before /
after).
A motion with no foot contact at all (a jump's flight) is written unchanged, and the command says so; so is a motion
pgr2m has cleaned already (a ``generate``, ``edit`` or recipe output: its provenance records the clean-up), unless
``--again``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from pgr2m.errors import InputError
from pgr2m.files import sha256_file, write_text_atomic


def run(args: argparse.Namespace) -> int:
    """Run ``pgr2m cleanup`` with the parsed ``args``; return the exit status."""
    from pgr2m.cleanup import CleanupConfig, cleanup_motion
    from pgr2m.cli.values import not_an_input
    from pgr2m.data.motion_io import load_motion
    from pgr2m.exporters import FORMATS, export

    out = Path(args.out)
    not_an_input(out, [args.motion, getattr(args, "contacts", None)])
    if out.suffix.lower() != ".npz" and out.suffix.lower() not in FORMATS:
        raise InputError(f"--out {out}: unknown output {out.suffix or '(no extension)'!r}; expected .npz (a Motion) "
                         f"or one of {', '.join(FORMATS)}")
    motion = load_motion(args.motion)
    contacts = None
    source = Path(args.contacts or args.motion)
    if source.suffix.lower() == ".npy":
        arr = np.load(source, allow_pickle=False)
        if arr.ndim == 2 and arr.shape[1] == 263:
            contacts = arr[:, -4:]
        elif args.contacts:
            raise InputError(f"{source}: --contacts needs HumanML3D features (T, 263); got shape {arr.shape}")
    kept = motion.metadata.get("foot_contacts")           # a motion generate left raw keeps the model's own
    if contacts is None and isinstance(kept, list) and len(kept) == motion.num_frames:
        arr = np.asarray(kept, dtype=np.float32)
        if arr.shape == (motion.num_frames, 4) and np.isfinite(arr).all():
            contacts = arr
    if contacts is not None and contacts.shape[0] != motion.num_frames:
        raise InputError(f"{source}: {contacts.shape[0]} frames of contact features for a {motion.num_frames}-frame "
                         "motion")
    cutoff = CleanupConfig().cutoff_hz          # the default: skipped by the filter where the rate is too low
    if args.cutoff_hz is not None:              # a value the user gave: refused where it cannot be what they meant
        if not (np.isfinite(args.cutoff_hz) and args.cutoff_hz >= 0):
            raise InputError(f"--cutoff-hz {args.cutoff_hz}: expected a frequency in Hz, 0 (no smoothing) or more")
        nyquist = 0.5 * motion.fps
        if args.cutoff_hz >= 0.9 * nyquist:
            raise InputError(f"--cutoff-hz {args.cutoff_hz:g}: at {motion.fps:g} fps a low-pass must stay under "
                             f"{0.9 * nyquist:g} Hz (90 % of half the frame rate); 0 turns smoothing off")
        cutoff = args.cutoff_hz
    if args.fast_floor_mm is not None and not (np.isfinite(args.fast_floor_mm) and args.fast_floor_mm >= 0):
        raise InputError(f"--fast-floor-mm {args.fast_floor_mm}: expected a size in mm, 0 or more")
    fast = None if args.fast_floor_mm is None else args.fast_floor_mm / 1000.0
    config = replace(CleanupConfig(), cutoff_hz=cutoff, floor_to_zero=not args.keep_floor, fast_floor_m=fast)
    from pgr2m.cleanup.stage import fast_floor_m

    settings = {"cutoff_hz": config.cutoff_hz, "keep_floor": bool(args.keep_floor),
                "fast_floor_mm": 1000.0 * fast_floor_m(config, contacts is not None),
                "contact_channels": contacts is not None}
    earlier = _cleaned_by_pgr2m(motion.metadata) or _cleaned_file(Path(args.motion))
    if earlier is not None and not args.again:
        # cleaned already (generate, edit and recipes clean what they make): a second pass is not a no-op on
        # its soft filters — 1.4–6.4 mm on average on Bandai Namco takes — so the motion is kept as it is
        final = motion
        said = {"already_cleaned": earlier, "changed": False, "settings": settings}
        summary = ("already cleaned up by pgr2m (the motion's provenance records it"
                   f"{', or the report beside it' if earlier.get('report') else ''}): written unchanged; --again "
                   "cleans it once more")
    else:
        res = cleanup_motion(motion, config, contacts=contacts)
        final, summary = res.motion, res.report.summary()
        said = {**res.report.as_dict(), "settings": settings}
    from pgr2m.cli.values import replacing

    was = replacing(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    units, up = "m", "Y"                                   # what an export file is in (the exporters' default)
    unchanged = "already_cleaned" in said and out.suffix.lower() == Path(args.motion).suffix.lower()
    if unchanged:                                          # written unchanged: the very bytes
        from pgr2m.files import write_bytes_atomic

        write_bytes_atomic(out, Path(args.motion).read_bytes())
        if out.suffix.lower() == ".bvh":
            from pgr2m.character.skeleton import read_character
            from pgr2m.character.writers import own_units

            units, up = own_units(read_character(args.motion))
    elif out.suffix.lower() == ".npz":
        final.save(out)
    elif Path(args.motion).suffix.lower() == ".bvh":      # back onto the take's own skeleton, exactly
        from pgr2m.character.skeleton import read_character
        from pgr2m.character.writers import own_units, write_on_own_file

        try:
            character = read_character(args.motion)
            write_on_own_file(final, character, out)           # in the take's own units and up axis
            units, up = own_units(character)
        except InputError as exc:                              # a skeleton the mapping does not know
            print(f"not on the take's own skeleton ({exc}); written on a rig fitted to its joints instead")
            export(final, out)
    else:
        export(final, out)
    report = out.with_suffix(".cleanup.json")
    was_report = replacing(report)            # X.bvh's and X.npz's reports are one file: the second run says so
    # the output's own hash: a BVH or USD file carries no provenance, so cleaning it again is known by this
    said["output"] = {"file": out.name, "sha256": sha256_file(out)}
    write_text_atomic(report, json.dumps(said, indent=1, default=float) + "\n")
    print(summary)
    print(f"wrote {out}{was}")
    print(f"wrote {report}{was_report}")
    fmt = FORMATS.get(out.suffix.lower())
    if fmt is not None:                                   # how to import it: its units, axis, rate and frames
        from pgr2m.exporters.presets import importer_settings

        if fmt in ("glb", "gltf"):
            units, up = "m", "Y"
        print("  " + importer_settings(None, fmt, units, up, final.fps, final.num_frames))
    return 0


def _cleaned_file(path: Path) -> dict | None:
    """Return the clean-up record of a file this command wrote, as it wrote it (its report beside it says so).

    A cleaned BVH carries no provenance: ``cleanup clean.bvh`` cleaned it again, silently (joints moved up to
    1.2–3.8 cm, the skating figure worse; an audit). ``clean.cleanup.json`` holds the hash of the file it was
    written for; a file with that hash is the cleaned one."""
    report = path.with_suffix(".cleanup.json")
    try:
        said = json.loads(report.read_text(encoding="utf-8"))
        out = said["output"]
        if out["file"] == path.name and out["sha256"] == sha256_file(path):
            return {"by": "pgr2m cleanup", "report": report.name}
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return None


def _cleaned_by_pgr2m(meta: dict) -> dict | None:
    """Return what a motion's provenance says of its clean-up when every frame of it was cleaned (else None).

    ``generate`` records ``cleanup: true``, this command the clean-up's own record; an edit made with
    ``--no-cleanup`` left its span as made, so a motion with such an edit is not taken as cleaned."""
    said = meta.get("cleanup")
    if said is not True and not isinstance(said, dict):
        return None
    edits = meta.get("edits") or []
    if not isinstance(edits, list) or any(not isinstance(e, dict) or e.get("cleanup") is False for e in edits):
        return None
    return said if isinstance(said, dict) else {"by": "generate"}


def register(cli) -> None:
    """Add ``pgr2m cleanup`` and its options to the command line."""
    p = cli.command("cleanup", run)
    p.add_argument("motion", help="motion file (.npz, joints/features .npy, .bvh)")
    p.add_argument("--out", required=True, help="output: a Motion .npz, or .bvh/.usda/.glb/.fbx… (a BVH take: on its "
                   "own skeleton); the report goes next to it, .cleanup.json")
    p.add_argument("--contacts", help="HumanML3D features .npy (T, 263) whose last 4 channels are foot contacts")
    p.add_argument("--cutoff-hz", type=float, default=None,
                   help="jitter low-pass cutoff in Hz (default 5; 0: no smoothing)")
    p.add_argument("--fast-floor-mm", type=float, default=None,
                   help="motion above the cutoff is kept where it is larger than this, in mm of local RMS "
                   "(default: 12 for a take without the model's contact channels — mocap, a file — so that a hit "
                   "keeps its snap, 0 for a model's; 0: the plain low-pass, for noisy capture)")
    p.add_argument("--keep-floor", action="store_true", help="do not move the motion so that its floor is y = 0")
    p.add_argument("--again", action="store_true", help="clean up a motion pgr2m has cleaned already (its "
                   "provenance says so; default: written unchanged)")
