"""BVH import into the HumanML3D directory layout.

``import_bvh(sources, out, profile)`` reads BVH files (single files, folders searched recursively, or
``.tar``/``.tar.gz``/``.tar.xz`` archives), retargets each to the 22-joint skeleton through a profile
(:mod:`pgr2m.data.retarget`), converts units to metres and the up axis to Y, resamples to 20 fps, and runs the HumanML3D
feature process. The result has the form of HumanML3D::

    OUT/new_joint_vecs/<id>.npy   (T, 263) float32 features
    OUT/new_joints/<id>.npy       (T, 22, 3) float32, recovered from the features as HumanML3D does
    OUT/texts/<id>.txt            caption#tokens#start#end lines
    OUT/train.txt val.txt test.txt all.txt     deterministic 80/5/15 split of clip ids (mirrors follow their clip)
    OUT/Mean.npy Std.npy          HumanML3D statistics of the train split (group-averaged std)
    OUT/meta/mean.npy std.npy     the same with root and contact std divided by 5 (Guo et al.'s feat_bias),
                                  the normalisation PGR²M's models train with (official code)
    OUT/import.json               what was imported, failures, timing

A malformed file (or an unreadable one, or a truncated archive) is reported with its file and line, nothing is
written for it, and the import goes on, whatever went wrong with that file. Clip ids are unique: a file stem
shared by several sources takes its folders as a prefix (``a_walk``, ``b_walk``), and with ``mirror`` a real clip
whose id is a mirror's (``Mwalk`` beside ``walk``) is renamed (``Mwalk_bvh``), so no file is overwritten. Every
output file is written atomically; the finished-dataset files (splits, statistics, ``import.json`` last) are
removed when an import starts and written only when it succeeds, so a failed or killed import leaves nothing that
looks finished. Clips are bounded in length by the BVH reader (:data:`pgr2m.data.bvh.LIMITS`) and must be
physically plausible after retargeting (joints within :data:`MAX_REACH_M` of the pelvis, the pelvis slower than
:data:`MAX_SPEED_MPS`).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import re
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from pgr2m.data.bvh import parse_bvh
from pgr2m.data.captions import (
    Caption,
    bandai_namco_captions,
    format_text_line,
    mirror_caption,
    parse_text_line,
)
from pgr2m.data.features import features_to_joints, joints_to_features
from pgr2m.data.import_sources import SourceItem, assign_ids, error_line, iter_sources
from pgr2m.data.retarget import RetargetProfile, load_profile, resample, retarget_positions
from pgr2m.errors import InputError
from pgr2m.files import write_bytes_atomic, write_text_atomic
from pgr2m.geometry.skeleton import T2M

__all__ = ["ImportReport", "import_bvh", "split_ids", "dataset_statistics", "mirror_joints"]

log = logging.getLogger(__name__)

TARGET_FPS = 20.0
MAX_REACH_M = 10.0  # no joint further than this from the pelvis
MAX_SPEED_MPS = 100.0  # pelvis speed between frames at 20 fps
_FINISHED = ("import.json", "train.txt", "val.txt", "test.txt", "all.txt", "Mean.npy", "Std.npy",
             "meta/mean.npy", "meta/std.npy")
_BN_NAME = re.compile(r"^dataset-(\d)_(?P<content>[a-z-]+)_(?P<style>[a-z-]+)_(?P<take>\d+)$")
_BN_DATASET1_CONTENTS = ("walk", "run", "dash", "walk-back", "walk-left", "walk-right", "bow", "bye", "guide",
                         "byebye", "respond", "call", "punch", "kick", "slash", "dance-long", "dance-short")
_BN_DATASET1_STYLES = ("normal", "happy", "sad", "angry", "proud", "not-confident", "masculinity", "feminine",
                       "childish", "old", "tired", "active", "musical", "giant", "chimpira")
_BN_DATASET2_CONTENTS = ("walk", "walk-turn-left", "walk-turn-right", "run", "wave-both-hands", "wave-left-hand",
                         "wave-right-hand", "raise-up-both-hands", "raise-up-left-hand", "raise-up-right-hand")
_BN_DATASET2_STYLES = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")


@dataclass
class ImportReport:
    """What an import wrote: clips, source files, frames, hours, time taken and the files that failed."""

    clips: int = 0  # clips written (mirrors included)
    source_files: int = 0
    frames: int = 0
    hours: float = 0.0
    seconds_taken: float = 0.0
    failures: list[tuple[str, str]] = field(default_factory=list)
    splits: dict[str, int] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------- captions
def _captions_for(item: SourceItem, profile: RetargetProfile) -> list[Caption]:
    if profile.name == "bandai-namco":
        m = _BN_NAME.match(item.name)
        if m:
            content, style = m.group("content"), m.group("style")
            if item.sidecar:
                _check_bn_labels(item, m.group(1), content, style)
            return bandai_namco_captions(content, style)
    if item.sidecar and not item.sidecar.lstrip().startswith("{"):
        lines = [ln for ln in item.sidecar.splitlines() if ln.strip()]
        return [parse_text_line(ln, item.source) if ln.count("#") == 3 else Caption(ln.strip(), ()) for ln in lines]
    words = re.sub(r"[_\-]+", " ", item.name).strip()
    return [Caption(f"a person performs {words}", ())]


def _check_bn_labels(item: SourceItem, dataset: str, content: str, style: str) -> None:
    try:
        labels = json.loads(item.sidecar or "{}")
    except json.JSONDecodeError:
        return
    contents, styles = ((_BN_DATASET1_CONTENTS, _BN_DATASET1_STYLES) if dataset == "1"
                        else (_BN_DATASET2_CONTENTS, _BN_DATASET2_STYLES))
    ci, si = labels.get("content"), labels.get("style")
    if isinstance(ci, int) and isinstance(si, int) and ci < len(contents) and si < len(styles):
        if (contents[ci], styles[si]) != (content, style):
            log.warning("%s: file name says %s/%s but its labels say %s/%s; using the file name", item.source,
                        content, style, contents[ci], styles[si])


# ---------------------------------------------------------------------------------------------- one clip
def mirror_joints(joints: np.ndarray) -> np.ndarray:
    """HumanML3D mirroring: negate x, then swap the left and right joints. (T, 22, 3) → (T, 22, 3)."""
    out = joints.copy()
    out[..., 0] *= -1
    return out[:, T2M.mirror_permutation()]


def _process(item: SourceItem, profile: RetargetProfile, mirror: bool) -> list[tuple[str, np.ndarray, np.ndarray,
                                                                              list[Caption]]]:
    clip = parse_bvh(item.text, item.source)
    pos = retarget_positions(clip.world_positions(), clip.joint_names, profile, item.source)
    pos = resample(pos, clip.fps, TARGET_FPS)
    if pos.shape[0] < 2:
        raise InputError(f"{item.source}: too short ({clip.num_frames} frames at {clip.fps:.3g} fps)")
    _check_plausible(pos, item.source)
    captions = _captions_for(item, profile)
    out = []
    cid = item.clip_id or item.name
    variants = [(cid, pos, captions)]
    if mirror:
        variants.append(("M" + cid, mirror_joints(pos), [mirror_caption(c) for c in captions]))
    for name, joints, caps in variants:
        feats = joints_to_features(joints)
        out.append((name, feats, features_to_joints(feats), caps))
    return out


def _check_plausible(pos: np.ndarray, source: str) -> None:
    """Refuse a clip no body makes: (T, 22, 3) metres at 20 fps."""
    if not np.isfinite(pos).all():
        raise InputError(f"{source}: the retargeted joints are not finite; expected finite positions")
    reach = np.linalg.norm(pos - pos[:, :1], axis=-1).max(axis=1)  # (T,)
    if reach.max() > MAX_REACH_M:
        f = int(reach.argmax())
        raise InputError(f"{source}: at frame {f} (20 fps) a joint is {reach[f]:.3g} m from the pelvis; expected a "
                         f"body within {MAX_REACH_M:g} m (wrong units or a corrupt value?)")
    if pos.shape[0] > 1:
        speed = np.linalg.norm(np.diff(pos[:, 0], axis=0), axis=-1) * TARGET_FPS
        if speed.max() > MAX_SPEED_MPS:
            f = int(speed.argmax())
            raise InputError(f"{source}: the pelvis moves at {speed[f]:.3g} m/s at frame {f} (20 fps); expected at "
                             f"most {MAX_SPEED_MPS:g} m/s (wrong units or a corrupt value?)")


def _worker_init() -> None:
    import signal

    import torch

    torch.set_num_threads(1)
    # a forked worker inherits the command's SIGTERM handler (pgr2m.cli.entry), which turns the signal into an
    # exception its task would catch; a worker the pool terminates should end
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _process_safe(args):
    item, profile, mirror = args
    try:
        return item.clip_id or item.name, item.source, _process(item, profile, mirror), None
    except Exception as exc:  # noqa: BLE001 - RecursionError, IndexError, MemoryError …: skip the file, say why
        return item.clip_id or item.name, item.source, None, error_line(item.source, exc)


# ---------------------------------------------------------------------------------------------- splits and stats
def split_ids(base_ids: Iterable[str], fractions: tuple[float, float, float] = (0.8, 0.05, 0.15)
              ) -> dict[str, list[str]]:
    """Deterministic train/val/test split: ids ordered by a hash, then cut at the fractions."""
    ids = sorted(set(base_ids), key=lambda s: hashlib.sha1(s.encode()).hexdigest())
    n = len(ids)
    n_train = int(round(fractions[0] * n))
    n_val = int(round(fractions[1] * n))
    return {"train": sorted(ids[:n_train]), "val": sorted(ids[n_train:n_train + n_val]),
            "test": sorted(ids[n_train + n_val:])}


def dataset_statistics(features: list[np.ndarray], num_joints: int = 22, feat_bias: float = 5.0
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, HumanML3D std (group-averaged) and the meta std (root and contacts divided by ``feat_bias``)."""
    data = np.concatenate(features, axis=0).astype(np.float64)
    mean = data.mean(0)
    std = data.std(0)
    j = num_joints
    groups = [slice(0, 1), slice(1, 3), slice(3, 4), slice(4, 4 + 3 * (j - 1)),
              slice(4 + 3 * (j - 1), 4 + 9 * (j - 1)), slice(4 + 9 * (j - 1), 4 + 9 * (j - 1) + 3 * j),
              slice(4 + 9 * (j - 1) + 3 * j, None)]
    hml = std.copy()
    for g in groups:
        hml[g] = std[g].mean()
    hml = np.maximum(hml, 1e-6)
    meta = hml.copy()
    for g in (groups[0], groups[1], groups[2], groups[6]):
        meta[g] = hml[g] / feat_bias
    return mean.astype(np.float32), hml.astype(np.float32), meta.astype(np.float32)


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


# ---------------------------------------------------------------------------------------------- the import
def import_bvh(sources: Iterable[str | os.PathLike], out: str | os.PathLike, profile: str | RetargetProfile,
               mirror: bool = False, workers: int = 1,
               progress: Callable[[Iterable], Iterable] | None = None) -> ImportReport:
    """Import BVH ``sources`` into ``out`` (HumanML3D layout); returns the report (also saved as import.json)."""
    t0 = time.perf_counter()
    sources = [str(s) for s in sources]
    prof = profile if isinstance(profile, RetargetProfile) else load_profile(profile)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: is a file; expected a folder for the dataset")
    read_failures: list[tuple[str, str]] = []
    items = assign_ids(list(iter_sources(sources, read_failures)), mirror)
    if not items:
        first = f"; first failure: {read_failures[0][1]}" if read_failures else ""
        raise InputError(f"no .bvh files could be read from the given sources{first}")
    for sub in ("new_joint_vecs", "new_joints", "texts", "meta"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    for name in _FINISHED:  # a stale finished marker must not outlive a failed import
        (out / name).unlink(missing_ok=True)
    report = ImportReport(source_files=len(items) + len(read_failures))
    report.failures.extend(read_failures)
    jobs = [(it, prof, mirror) for it in items]
    if workers > 1:
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
        results: Iterable = pool.map(_process_safe, jobs, chunksize=8)
    else:
        pool = None
        results = map(_process_safe, jobs)
    if progress is not None:
        results = progress(results)
    train_candidates: dict[str, list[str]] = {}
    feats_by_id: dict[str, np.ndarray] = {}
    try:
        for base, source, clips, err in results:
            if err is not None:
                report.failures.append((source, err))
                log.warning("skipped %s", err)
                continue
            for name, feats, joints, caps in clips:
                write_bytes_atomic(out / "new_joint_vecs" / f"{name}.npy", _npy_bytes(feats))
                write_bytes_atomic(out / "new_joints" / f"{name}.npy", _npy_bytes(joints))
                write_text_atomic(out / "texts" / f"{name}.txt", "\n".join(format_text_line(c) for c in caps) + "\n")
                train_candidates.setdefault(base, []).append(name)
                feats_by_id[name] = feats
                report.clips += 1
                report.frames += feats.shape[0]
    finally:
        if pool is not None:
            pool.shutdown()
    if not feats_by_id:
        raise InputError(f"no clip could be imported; {len(report.failures)} failures, first: "
                         f"{report.failures[0][1] if report.failures else '-'}")
    splits = split_ids(train_candidates)
    for split, bases in splits.items():
        ids = [n for b in bases for n in train_candidates[b]]
        write_text_atomic(out / f"{split}.txt", "".join(f"{i}\n" for i in ids))
        report.splits[split] = len(ids)
    write_text_atomic(out / "all.txt", "".join(f"{i}\n" for b in sorted(train_candidates)
                                               for i in train_candidates[b]))
    train_ids = [n for b in splits["train"] for n in train_candidates[b]] or list(feats_by_id)
    mean, std, meta_std = dataset_statistics([feats_by_id[i] for i in train_ids])
    write_bytes_atomic(out / "Mean.npy", _npy_bytes(mean))
    write_bytes_atomic(out / "Std.npy", _npy_bytes(std))
    write_bytes_atomic(out / "meta" / "mean.npy", _npy_bytes(mean))
    write_bytes_atomic(out / "meta" / "std.npy", _npy_bytes(meta_std))
    report.hours = report.frames / TARGET_FPS / 3600.0
    report.seconds_taken = time.perf_counter() - t0
    info = {"profile": prof.name, "mirror": mirror, "fps": TARGET_FPS, "sources": sources,
            **asdict(report)}
    if prof.name == "bandai-namco":
        info["licence"] = ("Bandai Namco Research Motion datasets, CC BY-NC 4.0 (non-commercial, attribution): "
                           "Kobayashi, Liao, Inoue, Yojima, Takahashi. 'Motion Capture Dataset for Practical Use "
                           "of AI-based Motion Editing and Stylization', arXiv 2306.08861, 2023.")
    write_text_atomic(out / "import.json", json.dumps(info, indent=2) + "\n")
    return report
