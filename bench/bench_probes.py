"""Probe suite: does the model do what an in-vocabulary prompt asks? Prompts × seeds × a measurable check each.

    .venv/bin/python bench/bench_probes.py [--seeds 5] [--seconds 4] [--model default] [--temperature 1]
        [--greedy] [--guidance G] [--real /work/data-bn] [--only walk-back,bye] [--precision fp32 int8]
    .venv/bin/python bench/bench_probes.py --real /work/data-bn --reconstruct
    .venv/bin/python bench/bench_probes.py --extended --only guide,call --seeds 20 --calibrate [--record]

For each probe (an action of the training vocabulary, a prompt worded as its captions, a kinematic check), it
generates ``--seeds`` motions per backend (PGR²M and CoMo, the same pose codes' seeds) and prints the pass table
with the measured value of each motion. ``--real DIR`` first runs every check on the real (unmirrored) clips of
the same action in an imported HumanML3D-layout folder, so a check is known to pass on real motion before it
judges a generated one (the real pass rate and median value are printed beside each probe), and on the clips
one of whose captions is the prompt word for word ("own clip": what the model was shown for exactly this text).

``--precision fp32 int8``: the suite once per precision of the base and refine Transformers (same seeds; int8:
:mod:`pgr2m.model.int8`), each table in turn, then the pass counts per probe side by side.

``--record`` keeps the fp32 pass counts in the model bundle's vocabulary (``vocab/vocab.json``, "measured", tied
to the model's hash): each probe under its prompt's nearest caption's (action, style), per backend. ``generate``
then warns about a prompt by what was measured of its (action, style) — fewer than 80 % of the seeds passing,
the suite's bar of 4 in 5 — instead of by its clip counts (:mod:`pgr2m.pipeline.vocabulary`). Record with the
bundle's own sampling (no ``--guidance``, ``--temperature``, ``--greedy``) and enough seeds to mean something:

    .venv/bin/python bench/bench_probes.py --seeds 20 --record

``--extended`` adds probes of the ten other actions (dash, bye-bye, waving both hands, raising the left / right
hand, guiding, calling over, a punch, a sword slash, the short dance; ``EXTENDED``), outside the 13-probe suite
whose totals the docs quote: with them every action of the Bandai Namco training vocabulary has a check.

``--calibrate`` chooses a guidance per action PGR²M does poorly at the bundle's default: each scale of
``--ladder`` (2, 3, 4, 6, 8, 12, 16) on seeds ``--first-seed`` … + ``--seeds`` − 1, the one passing most often
(the smaller on a tie), then measured again on the next ``--seeds`` seeds, held out; with ``--record`` the scales
that pass there are kept in the vocabulary ("guidance", per (action, style)) with those counts, and ``generate``
samples such prompts at them. Without ``--record`` it only prints the ladder and the held-out counts:

    .venv/bin/python bench/bench_probes.py --extended --only guide,call,punch,slash,dance-short --seeds 20 \
        --calibrate --record

The default run samples those prompts at their kept guidance (its header lists them); ``--guidance G`` samples
every prompt at G.

``--reconstruct`` asks where a failure starts: instead of generating, it runs each check on those real clips
tokenised with their own codes and decoded again — by the PGR²M tokenizer with all residual stages, with pose
codes only, and by the CoMo tokenizer. A check that fails there fails before any Transformer is involved.

Checks (body frame from the first frame: forward = the hips' left × up, conventions of pgr2m.geometry.rotations):
forward / backward / leftward / rightward root speed, speed band, wrist above shoulder for a fraction of the
frames, a waving wrist above its elbow, torso lean, heading change (left turns positive), an arm held out, a fist
thrust forward at shoulder height, a wrist swung after rising over the head, hands and feet moving in place.

"Waves goodbye" is checked as a wave (a wrist moving ≥ 3 cm RMS faster than 0.7 Hz, above its elbow in over half
the frames), not as a wrist above the shoulder: the training clip captioned "a person waves goodbye" (the normal
style) waves with the wrist below the shoulder in every frame, and so do the model's goodbyes.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pgr2m.pipeline.generate import (  # noqa: E402
    TextToMotionModel,
    check_guidance,
    check_refine_guidance,
    generate,
)

FPS = 20.0
L_HIP, R_HIP, NECK, HEAD, L_SHO, R_SHO, L_ELB, R_ELB, L_WRI, R_WRI = 1, 2, 12, 15, 16, 17, 18, 19, 20, 21
L_ANK, R_ANK = 7, 8


def _frame(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward and left unit vectors (ground plane) of the body in the first frames. p (T, J, 3)."""
    left = (p[:5, L_HIP] - p[:5, R_HIP]).mean(0)
    left[1] = 0
    left /= np.linalg.norm(left) + 1e-9
    fwd = np.cross(left, [0.0, 1.0, 0.0])
    return fwd, left


def _velocity(p: np.ndarray, axis: str) -> float:
    """Mean root velocity (m/s) along the first frame's forward or left direction."""
    fwd, left = _frame(p)
    d = p[-1, 0] - p[0, 0]
    secs = (p.shape[0] - 1) / FPS
    return float(np.dot(d, fwd if axis == "forward" else left) / secs)


def _speed(p: np.ndarray) -> float:
    d = np.linalg.norm(np.diff(p[:, 0, [0, 2]], axis=0), axis=-1)
    return float(d.sum() / ((p.shape[0] - 1) / FPS))


def _above(p: np.ndarray, wrist: int, shoulder: int) -> float:
    return float((p[:, wrist, 1] > p[:, shoulder, 1]).mean())


def _wave(p: np.ndarray) -> float:
    """Share of frames a waving wrist is above its elbow (0 when neither wrist waves).

    A wrist waves when its motion relative to its shoulder, faster than 0.7 Hz, is at least 3 cm RMS."""
    from pgr2m.cleanup.smoothing import low_pass

    best = 0.0
    for wrist, elbow, shoulder in ((L_WRI, L_ELB, L_SHO), (R_WRI, R_ELB, R_SHO)):
        rel = (p[:, wrist] - p[:, shoulder]).astype(np.float64)
        fast = rel - low_pass(rel, FPS, 0.7)
        if np.sqrt((fast ** 2).sum(-1).mean()) >= 0.03:
            best = max(best, float((p[:, wrist, 1] > p[:, elbow, 1]).mean()))
    return best


def _lean(p: np.ndarray) -> float:
    v = p[:, NECK] - p[:, 0]
    return float(np.degrees(np.arccos(np.clip(v[:, 1] / np.linalg.norm(v, axis=1), -1, 1))).max())


def _turn(p: np.ndarray) -> float:
    """Heading change (degrees), left turns positive: the hips' left vector turning toward the old forward."""
    left = p[:, L_HIP] - p[:, R_HIP]
    fwd = np.cross(left, [0.0, 1.0, 0.0])
    yaw = np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 2]))
    return float(np.degrees(yaw[-5:].mean() - yaw[:5].mean()))


def _arm_out(p: np.ndarray) -> float:
    """Share of frames an arm is held out: its wrist ≥ 0.35 m from its shoulder across the ground and no lower
    than 0.25 m below it (the better arm)."""
    best = 0.0
    for wrist, shoulder in ((L_WRI, L_SHO), (R_WRI, R_SHO)):
        d = p[:, wrist] - p[:, shoulder]
        best = max(best, float(((np.linalg.norm(d[:, [0, 2]], axis=1) >= 0.35) & (d[:, 1] >= -0.25)).mean()))
    return best


def _thrust(p: np.ndarray) -> float:
    """Fastest forward speed (m/s, body frame of each frame) of a wrist relative to the pelvis while the wrist is
    within 0.25 m of its shoulder's height: a punch."""
    left = p[:, L_HIP] - p[:, R_HIP]
    left[:, 1] = 0
    left /= np.linalg.norm(left, axis=1, keepdims=True) + 1e-9
    fwd = np.cross(left, [0.0, 1.0, 0.0])[1:]
    best = 0.0
    for wrist, shoulder in ((L_WRI, L_SHO), (R_WRI, R_SHO)):
        v = np.diff(p[:, wrist] - p[:, 0], axis=0) * FPS                           # (T-1, 3)
        level = np.abs(p[1:, wrist, 1] - p[1:, shoulder, 1]) <= 0.25
        best = max(best, float(np.where(level, (v * fwd).sum(1), 0.0).max()))
    return best


def _swing(p: np.ndarray) -> float:
    """Fastest wrist speed (m/s) relative to the pelvis, 0 unless a wrist rises above the head: a swung blade."""
    if not (p[:, [L_WRI, R_WRI], 1] > p[:, HEAD, 1:2]).any():
        return 0.0
    return float((np.linalg.norm(np.diff(p[:, [L_WRI, R_WRI]] - p[:, :1], axis=0), axis=-1) * FPS).max())


def _dance(p: np.ndarray) -> float:
    """The slower of the wrists' and the ankles' mean speed (m/s) relative to the pelvis, 0 when the root
    travels ≥ 1 m/s: hands and feet both moving, in place."""
    if _speed(p) >= 1.0:
        return 0.0
    v = np.linalg.norm(np.diff(p - p[:, :1], axis=0), axis=-1) * FPS                 # (T-1, J)
    return float(min(v[:, [L_WRI, R_WRI]].mean(), v[:, [L_ANK, R_ANK]].mean()))


@dataclass(frozen=True)
class Probe:
    action: str                       # the Bandai Namco content label (real clips: dataset-*_<action>_*)
    prompt: str
    measure: Callable[[np.ndarray], float]
    unit: str
    passes: Callable[[float], bool]
    rule: str


PROBES = (
    Probe("walk", "a person walks forward", lambda p: _velocity(p, "forward"), "m/s", lambda v: v > 0.4,
          "forward > 0.4 m/s"),
    Probe("walk-back", "a person walks backward", lambda p: _velocity(p, "forward"), "m/s", lambda v: v < -0.2,
          "forward < -0.2 m/s"),
    Probe("walk-left", "a person walks to the left", lambda p: _velocity(p, "left"), "m/s", lambda v: v > 0.2,
          "leftward > 0.2 m/s"),
    Probe("walk-right", "a person walks to the right", lambda p: _velocity(p, "left"), "m/s",
          lambda v: v < -0.2, "leftward < -0.2 m/s"),
    Probe("run", "a person runs forward", lambda p: _velocity(p, "forward"), "m/s", lambda v: v > 1.5,
          "forward > 1.5 m/s"),
    Probe("walk-turn-left", "a person walks and turns left", _turn, "deg", lambda v: v > 30, "turn > +30 deg"),
    Probe("walk-turn-right", "a person walks and turns right", _turn, "deg", lambda v: v < -30,
          "turn < -30 deg"),
    Probe("wave-right-hand", "a person waves the right hand", lambda p: _above(p, R_WRI, R_SHO), "frac",
          lambda v: v > 0.2, "right wrist above shoulder > 20%"),
    Probe("wave-left-hand", "a person waves the left hand", lambda p: _above(p, L_WRI, L_SHO), "frac",
          lambda v: v > 0.2, "left wrist above shoulder > 20%"),
    Probe("raise-up-both-hands", "a person raises both hands",
          lambda p: min(_above(p, L_WRI, L_SHO), _above(p, R_WRI, R_SHO)), "frac", lambda v: v > 0.2,
          "both wrists above shoulders > 20%"),
    Probe("bye", "a person waves goodbye", _wave, "frac", lambda v: v > 0.5, "waving wrist above elbow > 50%"),
    Probe("bow", "a person bows", _lean, "deg", lambda v: v > 20, "torso lean > 20 deg"),
    Probe("walk", "a person walks like an elderly person", _speed, "m/s", lambda v: 0.3 < v < 1.2,
          "speed 0.3-1.2 m/s"),
)


# More of the vocabulary's actions, outside the suite whose totals the docs quote (``--extended`` adds them)
EXTENDED = (
    Probe("dash", "a person dashes forward", lambda p: _velocity(p, "forward"), "m/s", lambda v: v > 2.5,
          "forward > 2.5 m/s"),
    Probe("byebye", "a person waves bye bye", _wave, "frac", lambda v: v > 0.5, "waving wrist above elbow > 50%"),
    Probe("wave-both-hands", "a person waves both hands",
          lambda p: min(_above(p, L_WRI, L_SHO), _above(p, R_WRI, R_SHO)), "frac", lambda v: v > 0.2,
          "both wrists above shoulders > 20%"),
    Probe("raise-up-left-hand", "a person raises the left hand", lambda p: _above(p, L_WRI, L_SHO), "frac",
          lambda v: v > 0.2, "left wrist above shoulder > 20%"),
    Probe("raise-up-right-hand", "a person raises the right hand", lambda p: _above(p, R_WRI, R_SHO), "frac",
          lambda v: v > 0.2, "right wrist above shoulder > 20%"),
    Probe("guide", "a person gestures to guide someone", _arm_out, "frac", lambda v: v > 0.25,
          "an arm held out > 25%"),
    Probe("call", "a person calls someone over", _wave, "frac", lambda v: v > 0.3, "waving wrist above elbow > 30%"),
    Probe("punch", "a person throws a punch", _thrust, "m/s", lambda v: v > 2.0, "fist thrust > 2 m/s"),
    Probe("slash", "a person slashes with a sword", _swing, "m/s", lambda v: v > 2.5,
          "wrist over head, swung > 2.5 m/s"),
    Probe("dance-short", "a person dances briefly", _dance, "m/s", lambda v: v > 0.4,
          "hands and feet > 0.4 m/s in place"),
)


def _real_files(root: Path, probe: Probe, limit: int = 12) -> list[Path]:
    """The real unmirrored clips (joints .npy) of the probe's action, at most ``limit``."""
    styles = ("_old_", "_elderly_") if "elderly" in probe.prompt else ("",)
    return sorted(p for p in (root / "new_joints").glob(f"dataset-*_{probe.action}_*.npy")
                  if any(s in p.name for s in styles))[:limit]


def _own_clips(root: Path, prompt: str) -> list[Path]:
    """The real clips (joints .npy; mirrors included) one of whose captions is the prompt word for word."""
    return _captioned(root).get(prompt, [])


@lru_cache(maxsize=2)
def _captioned(root: Path) -> dict[str, list[Path]]:
    """{caption: the clips (joints .npy) that have it}, read once from ``root/texts``."""
    out: dict[str, list[Path]] = {}
    for f in sorted((root / "texts").glob("*.txt")):
        joints = root / "new_joints" / f"{f.stem}.npy"
        if not joints.exists():
            continue
        for caption in dict.fromkeys(line.split("#", 1)[0].strip() for line in f.read_text().splitlines()):
            out.setdefault(caption, []).append(joints)
    return out


def _summary(probe: Probe, vals: list[float]) -> str:
    """Return "passed/clips median" of a check's values."""
    if not vals:
        return "no clips"
    return f"{sum(probe.passes(v) for v in vals)}/{len(vals)} {float(np.median(vals)):+.2f}"


def _real(root: Path, probe: Probe, limit: int = 12) -> tuple[float, float, int]:
    """(pass rate, median value, clips) of a check on the real unmirrored clips of the probe's action."""
    vals = [probe.measure(np.load(f)) for f in _real_files(root, probe, limit)]
    if not vals:
        return float("nan"), float("nan"), 0
    return float(np.mean([probe.passes(v) for v in vals])), float(np.median(vals)), len(vals)


def _reconstruct(model: TextToMotionModel, root: Path, probes: list[Probe]) -> None:
    """Print each check on the real clips and on their tokenizer reconstructions from their own codes."""
    from pgr2m.data.features import features_to_joints
    from pgr2m.posecodes import parse

    decoders = (("PGR2M, 6 stages", model.tokenizer, None), ("PGR2M, pose only", model.tokenizer, 0),
                ("CoMo", model.decoder_for("como"), None))
    print("checks on real clips and on their reconstructions from their own codes (passed/clips, median)")
    print(f"{'prompt':42s} {'check':34s} {'real':>12s} " + " ".join(f"{n:>16s}" for n, _, _ in decoders))
    for probe in probes:
        real, rec = [], {n: [] for n, _, _ in decoders}
        for f in _real_files(root, probe):
            raw = np.load(root / "new_joint_vecs" / f.name).astype(np.float32)     # (T, F)
            raw = raw[: raw.shape[0] // 4 * 4]
            pose = parse(features_to_joints(raw)).multihot[::4][None].float()       # (1, T′, P)
            x = torch.from_numpy((raw - model.mean) / model.std)[None]              # (1, T, F)
            residual = model.tokenizer.encode(x, pose).residual_indices             # (1, S, T′)
            real.append(probe.measure(features_to_joints(raw)))
            for name, tok, stages in decoders:
                res = residual if tok.num_stages else None
                feats = tok.decode(pose, res, stages)[0].numpy() * model.std + model.mean
                rec[name].append(probe.measure(features_to_joints(feats)))
        print(f"{probe.prompt[:42]:42s} {probe.rule:34s} {_summary(probe, real):>12s} "
              + " ".join(f"{_summary(probe, rec[n]):>16s}" for n, _, _ in decoders))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--model", default="default")
    ap.add_argument("--temperature", type=float, default=1.0)
    ap.add_argument("--greedy", action="store_true")
    ap.add_argument("--guidance", type=float, default=None,
                    help="classifier-free guidance of the base Transformer (default: the model's own; other than 1 "
                         "needs a base trained with --cond-drop)")
    ap.add_argument("--refine-guidance", type=float, default=None,
                    help="the same for the refine Transformer (default: the model's own; other than 1 needs a "
                         "refine trained with --cond-drop)")
    ap.add_argument("--real", help="an imported HumanML3D-layout folder: validate each check on real clips")
    ap.add_argument("--only", help="comma-separated actions to probe")
    ap.add_argument("--reconstruct", action="store_true",
                    help="with --real: run the checks on the real clips' tokenizer reconstructions instead")
    ap.add_argument("--precision", nargs="+", default=["fp32"], choices=("fp32", "int8"),
                    help="precisions of the base and refine Transformers to run the suite at (default fp32)")
    ap.add_argument("--extended", action="store_true",
                    help="also the probes of the ten other actions (EXTENDED: dash, bye-bye, waving both hands, "
                         "raising one hand, guide, call, punch, slash, the short dance), outside the 13-probe suite")
    ap.add_argument("--record", action="store_true",
                    help="keep the fp32 pass counts in the bundle's vocabulary (its measured checks)")
    ap.add_argument("--prompt", action="append", default=[],
                    help="ACTION=PROMPT: probe ACTION's check with another wording (repeatable)")
    ap.add_argument("--first-seed", type=int, default=0, help="seeds FIRST .. FIRST + SEEDS - 1 (default 0)")
    ap.add_argument("--calibrate", action="store_true",
                    help="for each probe PGR2M does poorly at the model's default guidance, choose the guidance of "
                         "--ladder that passes most often on these seeds (the smaller on a tie), then measure it on "
                         "the next --seeds seeds; with --record keep it, where those pass too, and those counts in "
                         "the bundle's vocabulary")
    ap.add_argument("--ladder", default="2,3,4,6,8,12,16", help="guidance scales --calibrate tries")
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = TextToMotionModel.load(args.model)
    probes = list(PROBES) + (list(EXTENDED) if args.extended else [])
    if args.only:
        keep = set(args.only.split(","))
        probes = [p for p in probes if p.action in keep or p.prompt in keep]
    checks = {p.action: p for p in (*PROBES, *EXTENDED)}
    for spec in args.prompt:
        action, _, text = spec.partition("=")
        if action not in checks or not text.strip():
            ap.error(f"--prompt {spec!r}: expected ACTION=PROMPT with ACTION one of {', '.join(checks)}")
        base = checks[action]
        probes.append(Probe(base.action, text, base.measure, base.unit, base.passes, base.rule))
    if args.reconstruct:
        if not args.real:
            ap.error("--reconstruct needs --real DIR (the clips to reconstruct)")
        with torch.no_grad():
            print(f"model {args.model}")
            _reconstruct(model, Path(args.real), probes)
        return
    if args.record:
        if args.greedy or args.temperature != 1.0 or args.guidance is not None or args.refine_guidance is not None \
                or args.prompt or "fp32" not in args.precision:
            ap.error("--record measures the bundle's own sampling at fp32: leave out --greedy, --temperature, "
                     "--guidance, --refine-guidance and --prompt, and keep fp32 in --precision")
        if model.vocabulary is None or "vocabulary" not in model.sources:
            ap.error(f"--record: {args.model} is not a model bundle with a vocabulary")
    if args.calibrate:
        if args.guidance is not None:
            ap.error("--calibrate chooses the guidance: leave out --guidance")
        _calibrate(model, probes, args)
        return
    passed = {precision: _suite(model, probes, args, precision) for precision in args.precision}
    if args.record:
        _record(model, probes, passed["fp32"], args)
    if len(passed) > 1:
        print("\npasses per probe (PGR2M, CoMo) at each precision")
        print(f"{'prompt':42s} " + " ".join(f"{p:>12s}" for p in passed))
        for i, probe in enumerate(probes):
            print(f"{probe.prompt[:42]:42s} " + " ".join(
                f"{passed[p][(i, 'pgr2m')]:>5d} {passed[p][(i, 'como')]:>5d} " for p in passed))
        print(f"{'overall':42s} " + " ".join(
            f"{sum(v for (_, b), v in passed[p].items() if b == 'pgr2m'):>5d} "
            f"{sum(v for (_, b), v in passed[p].items() if b == 'como'):>5d} " for p in passed))


def _record(model: TextToMotionModel, probes: list[Probe], passed: dict[tuple[int, str], int],
            args: argparse.Namespace) -> None:
    """Keep each probe's pass count in the bundle's vocabulary under its prompt's nearest (action, style)."""
    from datetime import date

    from pgr2m.pipeline.vocabulary import MeasuredCheck

    vocab = model.vocabulary
    matches = vocab.match([p.prompt for p in probes], model.text_encoder)
    for backend in ("pgr2m", "como"):
        checks = {}
        for i, (probe, m) in enumerate(zip(probes, matches, strict=True)):
            if not m.known or m.action is None:
                print(f"not recorded: {probe.prompt!r} has no labelled caption in the vocabulary")
                continue
            checks[(m.action, m.style)] = MeasuredCheck(probe.prompt, probe.rule, passed[(i, backend)], args.seeds,
                                                        guidance=m.guidance)    # the scale it was sampled at
        vocab.record_checks(model.model_hash, backend, checks, {
            "command": f"bench/bench_probes.py --seeds {args.seeds} --seconds {args.seconds:g} --record"
                       + (" --extended" if args.extended else "") + (f" --only {args.only}" if args.only else ""),
            "seconds": args.seconds, "precision": "fp32", "date": date.today().isoformat()})
    folder = vocab.save(model.sources["vocabulary"])
    print(f"recorded {len(checks)} checks per backend in {folder} (model {model.model_hash[:12]})")


def _values(model: TextToMotionModel, probes: list[Probe], args: argparse.Namespace, precision: str = "fp32",
            guidance: float | None = None, first_seed: int | None = None,
            backends: tuple[str, ...] = ("pgr2m", "como")) -> dict[tuple[int, str], list[float]]:
    """Generate ``args.seeds`` motions per probe and backend; return each probe's measured values per backend.

    ``guidance`` None: as ``generate`` samples (the model's default, or an action's measured guidance)."""
    texts = [p.prompt for p in probes]
    first = args.first_seed if first_seed is None else first_seed
    rows = {}
    for backend in backends:
        motions = generate(texts, model, backend=backend, seconds=args.seconds, seed=first, n=args.seeds,
                           greedy=args.greedy, temperature=args.temperature, precision=precision,
                           guidance=guidance, refine_guidance=args.refine_guidance)
        for i, probe in enumerate(probes):
            rows[(i, backend)] = [probe.measure(m.positions) for m in motions[i * args.seeds:(i + 1) * args.seeds]]
    return rows


def _calibrate(model: TextToMotionModel, probes: list[Probe], args: argparse.Namespace) -> None:
    """Find, per probe done poorly at the default guidance, the ladder's scale that passes most often (see --help)."""
    import logging
    from datetime import date

    from pgr2m.pipeline.vocabulary import MEASURED_PASS_SHARE, MeasuredCheck

    logging.getLogger("pgr2m.pipeline.generate").setLevel(logging.ERROR)   # the prompts' flags, once per scale
    default = check_guidance(model, None)
    ladder = sorted({check_guidance(model, float(g)) for g in args.ladder.split(",")})   # ascending: ties → smaller
    bar = MEASURED_PASS_SHARE * args.seeds
    first, held_out = args.first_seed, args.first_seed + args.seeds
    print(f"model {args.model} (hash {model.model_hash[:12]}): guidance {default:g} by default; ladder "
          f"{', '.join(f'{g:g}' for g in ladder)}; chosen on seeds {first}-{held_out - 1}, measured on "
          f"{held_out}-{held_out + args.seeds - 1}")
    at_default = _values(model, probes, args, guidance=default, backends=("pgr2m",))
    passed = {i: sum(map(p.passes, at_default[(i, "pgr2m")])) for i, p in enumerate(probes)}   # at the default
    todo = [i for i in passed if passed[i] < bar]
    best: dict[int, tuple[int, float]] = {}           # probe → (passes, scale): the most passes, the smaller scale
    for g in ladder if todo else ():
        vals = _values(model, [probes[i] for i in todo], args, guidance=g, backends=("pgr2m",))
        line = []
        for j, i in enumerate(todo):
            n = sum(map(probes[i].passes, vals[(j, "pgr2m")]))
            line.append(f"{probes[i].action} {n}/{args.seeds}")
            if n >= bar and n > best.get(i, (-1, 0.0))[0]:
                best[i] = (n, g)
        print(f"guidance {g:g}: " + ", ".join(line))
    chosen = {i: g for i, (_, g) in best.items()}
    results = {}
    picked = sorted(chosen)
    for g in dict.fromkeys(chosen[i] for i in picked):
        group = [i for i in picked if chosen[i] == g]
        vals = _values(model, [probes[i] for i in group], args, guidance=g, first_seed=held_out)
        for j, i in enumerate(group):
            results[i] = {b: sum(map(probes[i].passes, vals[(j, b)])) for b in ("pgr2m", "como")}
    print(f"{'prompt':42s} {'check':34s} {'default':>8s} {'chosen':>7s} {'PGR2M':>6s} {'CoMo':>6s}  (held-out seeds)")
    for i, probe in enumerate(probes):
        base = f"{passed[i]}/{args.seeds}"
        if i in results:
            r = results[i]
            print(f"{probe.prompt[:42]:42s} {probe.rule:34s} {base:>8s} {chosen[i]:>7g} {r['pgr2m']:>3d}/{args.seeds:<2d}"
                  f" {r['como']:>3d}/{args.seeds:<2d}" + ("" if r["pgr2m"] >= bar else "  (fails on held-out seeds)"))
        elif passed[i] < bar:
            print(f"{probe.prompt[:42]:42s} {probe.rule:34s} {base:>8s} {'none':>7s}  (no scale of the ladder passes)")
    if not args.record:
        return
    vocab = model.vocabulary
    matches = vocab.match([probes[i].prompt for i in results], model.text_encoder)
    keep = {i: m for i, m in zip(results, matches, strict=True) if m.known and m.action is not None
            and results[i]["pgr2m"] >= bar}
    if not keep:
        print("nothing recorded: no scale passed on the held-out seeds")
        return
    vocab.record_guidance(model.model_hash, {(m.action, m.style): chosen[i] for i, m in keep.items()})
    for backend in ("pgr2m", "como"):
        for i, m in keep.items():
            vocab.record_checks(model.model_hash, backend, {(m.action, m.style): MeasuredCheck(
                probes[i].prompt, probes[i].rule, results[i][backend], args.seeds, guidance=chosen[i])}, {
                "command": f"bench/bench_probes.py --calibrate --seeds {args.seeds} --seconds {args.seconds:g} "
                           f"--ladder {args.ladder} --record" + (" --extended" if args.extended else "")
                           + (f" --only {args.only}" if args.only else ""),
                "seconds": args.seconds, "precision": "fp32", "date": date.today().isoformat(),
                "chosen_on_seeds": [first, held_out - 1], "measured_on_seeds": [held_out, held_out + args.seeds - 1],
                "at_default_guidance": {"guidance": default, "pgr2m_passed": passed[i]}})
    folder = vocab.save(model.sources["vocabulary"])
    print(f"recorded the guidance of {len(keep)} (action, style) pairs in {folder} (model {model.model_hash[:12]})")


def _suite(model: TextToMotionModel, probes: list[Probe], args: argparse.Namespace,
           precision: str) -> dict[tuple[int, str], int]:
    """Generate and check every probe at ``precision``; print its table; return the passes per (probe, backend)."""
    rows = _values(model, probes, args, precision, guidance=args.guidance)
    totals = {b: sum(probes[i].passes(v) for (i, bb), vals in rows.items() if bb == b for v in vals)
              for b in ("pgr2m", "como")}
    guidance = check_guidance(model, args.guidance)
    refine_guidance = check_refine_guidance(model, args.refine_guidance)
    print(f"model {args.model} (hash {model.model_hash[:12]}), precision {precision}, {args.seeds} seeds, "
          f"{args.seconds:g} s, {'greedy' if args.greedy else f'temperature {args.temperature:g}'}, "
          f"guidance {guidance:g}, refine guidance {refine_guidance:g}")
    if args.guidance is None and model.vocabulary is not None:
        table = model.vocabulary.guidance_table(model.model_hash)
        if table:
            print("measured guidance, which these actions' prompts sample at: "
                  + ", ".join(f"{k.split('|')[0]} {g:g}" for k, g in sorted(table.items())))
    head = (f"{'prompt':42s} {'check':34s} {'real':>12s} {'own clip':>12s} {'PGR2M':>6s} {'CoMo':>6s}  "
            "values (PGR2M | CoMo)")
    print(head)
    for i, probe in enumerate(probes):
        real = own = ""
        if args.real:
            rate, med, n = _real(Path(args.real), probe)
            real = f"{rate * n:.0f}/{n} {med:+.2f}" if n else "no clips"
            own = _summary(probe, [probe.measure(np.load(f)) for f in _own_clips(Path(args.real), probe.prompt)])
            own = "none" if own == "no clips" else own
        cells = []
        for backend in ("pgr2m", "como"):
            vals = rows[(i, backend)]
            cells.append(f"{sum(probe.passes(v) for v in vals)}/{len(vals)}")
        vals = " ".join(f"{v:+.2f}" for v in rows[(i, "pgr2m")]) + " | " + \
            " ".join(f"{v:+.2f}" for v in rows[(i, "como")])
        print(f"{probe.prompt[:42]:42s} {probe.rule:34s} {real:>12s} {own:>12s} {cells[0]:>6s} {cells[1]:>6s}  {vals}")
    n = len(probes) * args.seeds
    print(f"overall: PGR2M {totals['pgr2m']}/{n}, CoMo {totals['como']}/{n}")
    return {(i, b): sum(probe.passes(v) for v in rows[(i, b)]) for i, probe in enumerate(probes)
            for b in ("pgr2m", "como")}


if __name__ == "__main__":
    main()
