"""A corpus of malformed and edge-case inputs for the ``pgr2m`` command line, as a careless or hostile user makes them.

Independent of pgr2m: the files are written here with numpy, zipfile, tarfile and plain text (its own BVH writer
and its own 22-joint figure), so a bug in pgr2m's writers cannot hide one in its readers. Each :class:`Case` has a
group (the rows of issue #19's table), a name, how to make its inputs in a fresh folder, the command line, and
what must happen:

* ``"error"`` — exit 2 with exactly one line on stderr naming ``names`` (the input or option) — nothing else;
* ``"ok"`` — exit 0, its outputs written (``outputs``) and, where given, ``check(folder)`` true;
* ``"either"`` — one of the two (edge cases where refusing and accepting are both correct).

``cases()`` returns the whole corpus (deterministic); ``sample(n)`` a fixed spread of it for the fast tier.
"""

from __future__ import annotations

import io
import json
import tarfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Case", "cases", "sample", "GROUPS", "figure_joints", "bvh_text", "npz_bytes"]

GROUPS = ("malformed BVH × posecodes/export/render", "huge files", "data import-bvh", "npy / npz",
          "checkpoints / pickles", "CLI values", "recipes")


@dataclass(frozen=True)
class Case:
    group: str
    name: str
    make: Callable[[Path], None]  # writes the inputs into the case folder
    argv: tuple[str, ...]  # "{d}" is replaced by the case folder
    expect: str = "error"  # "error" | "ok" | "either"
    names: tuple[str, ...] = ()  # an error line must contain one of these (the input or the option)
    outputs: tuple[str, ...] = ()  # files an "ok" run must have written (relative to the folder)
    check: Callable[[Path], bool] | None = None
    slow: bool = False  # render or model work: several seconds
    tags: tuple[str, ...] = field(default_factory=tuple)

    def args(self, folder: Path) -> list[str]:
        return [a.replace("{d}", str(folder)) for a in self.argv]


# --------------------------------------------------------------------------------------------- a figure
T2M_NAMES = ("pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
             "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
             "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist")
T2M_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
_REST = np.array([
    [0, .93, 0], [.06, .84, 0], [-.06, .84, 0], [0, 1.04, 0], [.10, .47, 0], [-.10, .47, 0], [0, 1.17, 0],
    [.09, .07, -.03], [-.09, .07, -.03], [0, 1.22, 0], [.11, .02, .10], [-.11, .02, .10], [0, 1.44, 0],
    [.08, 1.35, 0], [-.08, 1.35, 0], [0, 1.60, .03], [.18, 1.39, 0], [-.18, 1.39, 0], [.43, 1.38, 0],
    [-.43, 1.38, 0], [.68, 1.38, 0], [-.68, 1.38, 0]], dtype=np.float64)


def figure_joints(frames: int = 60, fps: float = 20.0) -> np.ndarray:
    """(T, 22, 3) metres, Y up, facing +Z: a figure stepping forward and raising its left arm."""
    t = np.arange(frames) / fps
    pos = np.repeat(_REST[None], frames, axis=0)
    pos[:, :, 2] += 0.8 * t[:, None]  # forward travel
    lift = 0.5 * (1 - np.cos(np.pi * np.clip(t / max(t[-1], 1e-9), 0, 1)))  # 0 → 1
    for j, r in ((18, 0.25), (20, 0.5)):  # left elbow, left wrist swing up about the shoulder
        pos[:, j, 0] = _REST[16, 0] + r * np.cos(lift * np.pi / 2)
        pos[:, j, 1] = _REST[16, 1] + r * np.sin(lift * np.pi / 2)
    swing = 0.3 * np.sin(2 * np.pi * t)  # each leg turns rigidly about its hip (bones keep their lengths)
    for hip, chain, sign in ((1, (4, 7, 10), 1), (2, (5, 8, 11), -1)):
        c, s = np.cos(sign * swing), np.sin(sign * swing)
        for j in chain:
            v = _REST[j] - _REST[hip]
            pos[:, j, 1] = pos[:, hip, 1] + v[1] * c - v[2] * s
            pos[:, j, 2] = pos[:, hip, 2] + v[1] * s + v[2] * c
    return pos


# Bandai Namco layout: joint_Root on the floor, no spine2 (22 joints)
BN = (("joint_Root", None, None), ("Hips", "joint_Root", 0), ("Spine", "Hips", 3), ("Chest", "Spine", 9),
      ("Neck", "Chest", 12), ("Head", "Neck", 15), ("Shoulder_L", "Chest", 13), ("UpperArm_L", "Shoulder_L", 16),
      ("LowerArm_L", "UpperArm_L", 18), ("Hand_L", "LowerArm_L", 20), ("Shoulder_R", "Chest", 14),
      ("UpperArm_R", "Shoulder_R", 17), ("LowerArm_R", "UpperArm_R", 19), ("Hand_R", "LowerArm_R", 21),
      ("UpperLeg_L", "Hips", 1), ("LowerLeg_L", "UpperLeg_L", 4), ("Foot_L", "LowerLeg_L", 7),
      ("Toes_L", "Foot_L", 10), ("UpperLeg_R", "Hips", 2), ("LowerLeg_R", "UpperLeg_R", 5),
      ("Foot_R", "LowerLeg_R", 8), ("Toes_R", "Foot_R", 11))


def bvh_text(joints: np.ndarray | None = None, fps: float = 30.0, names: dict[str, str] | None = None,
             reverse_children: bool = False, newline: str = "\n", indent: str = "  ") -> str:
    """(T, 22, 3) metres → a centimetre BVH in the Bandai Namco layout, position channels on every joint (its FK
    gives the positions back exactly). ``names`` renames joints; ``reverse_children`` lists siblings backwards
    (the same skeleton, another file order)."""
    joints = figure_joints(45, fps) if joints is None else joints
    names = names or {}
    world = {}
    for n, _p, j in BN:
        if j is None:
            p = joints[:, 0].copy()
            p[:, 1] = 0.0
            world[n] = p * 100
        else:
            world[n] = joints[:, j] * 100
    kids: dict[str | None, list[str]] = {}
    for n, p, _ in BN:
        kids.setdefault(p, []).append(n)
    parent = {n: p for n, p, _ in BN}
    out = ["HIERARCHY"]
    order: list[str] = []

    def emit(n: str, depth: int) -> None:
        ind = indent * depth
        out.append(f"{ind}{'ROOT' if depth == 0 else 'JOINT'} {names.get(n, n)}")
        out.append(f"{ind}{{")
        off = world[n][0] - (world[parent[n]][0] if parent[n] else 0)
        out.append(f"{ind}{indent}OFFSET {off[0]:.5f} {off[1]:.5f} {off[2]:.5f}")
        out.append(f"{ind}{indent}CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        order.append(n)
        ch = kids.get(n, [])
        for k in (reversed(ch) if reverse_children else ch):
            emit(k, depth + 1)
        if not ch:
            out.extend([f"{ind}{indent}End Site", f"{ind}{indent}{{", f"{ind}{indent * 2}OFFSET 0 0 5",
                        f"{ind}{indent}}}"])
        out.append(f"{ind}}}")

    emit("joint_Root", 0)
    out += ["MOTION", f"Frames: {joints.shape[0]}", f"Frame Time: {1 / fps:.7f}"]
    for f in range(joints.shape[0]):
        vals = []
        for n in order:
            loc = world[n][f] - (world[parent[n]][f] if parent[n] else 0)
            vals += [f"{v:.4f}" for v in loc] + ["0", "0", "0"]
        out.append(" ".join(vals))
    return newline.join(out) + newline


def npz_bytes(**over) -> bytes:
    """A Motion .npz (format 1) of the figure, with any array replaced or removed (value None) by ``over``."""
    arrays = {"format_version": np.array(1, dtype=np.int64), "joint_names": np.array(T2M_NAMES),
              "parents": np.array(T2M_PARENTS, dtype=np.int64),
              "positions": figure_joints().astype(np.float32), "fps": np.array(20.0),
              "metadata_json": np.array(json.dumps({"text": "a person raises the left arm"}))}
    for k, v in over.items():
        if v is None:
            arrays.pop(k, None)
        else:
            arrays[k] = v
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _npy_bytes(arr: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def _w(name: str, data: bytes | str | Callable[[], bytes | str]) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        v = data() if callable(data) else data
        p = d / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(v.encode("utf-8") if isinstance(v, str) else v)
    return make


def _all(*makers: Callable[[Path], None]) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        for m in makers:
            m(d)
    return make


# --------------------------------------------------------------------------------------------- BVH mutations
def _sub(old: str, new: str, count: int = 1) -> Callable[[str], str]:
    return lambda s: s.replace(old, new, count)


def _frame_value(value: str, frame: int = 3, channel: int = 4) -> Callable[[str], str]:
    def f(s: str) -> str:
        lines = s.split("\n")
        k = next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time")) + 1 + frame
        parts = lines[k].split()
        parts[channel] = value
        lines[k] = " ".join(parts)
        return "\n".join(lines)
    return f


def _deep(depth: int) -> str:
    lines = ["HIERARCHY"]
    for i in range(depth):
        lines += [("ROOT" if i == 0 else "JOINT") + f" j{i}", "{", "OFFSET 0 1 0",
                  "CHANNELS 3 Zrotation Xrotation Yrotation" if i else "CHANNELS 6 Xposition Yposition Zposition "
                  "Zrotation Xrotation Yrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    n = 6 + 3 * (depth - 1)
    lines += ["MOTION", "Frames: 2", "Frame Time: 0.05", " ".join(["0"] * n), " ".join(["0"] * n)]
    return "\n".join(lines) + "\n"


def _flat(joints: int) -> str:
    lines = ["HIERARCHY", "ROOT r", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation "
             "Xrotation Yrotation"]
    for i in range(joints - 1):
        lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation", "}"]
    lines += ["}", "MOTION", "Frames: 1", "Frame Time: 0.05", " ".join(["0"] * (6 + 3 * (joints - 1)))]
    return "\n".join(lines) + "\n"


def _bvh_mutations() -> list[tuple[str, Callable[[], bytes | str], str]]:
    """(name, file contents, expect) for one BVH each."""
    base = bvh_text()

    def _on(edit: Callable[[str], str]) -> Callable[[], str]:
        return lambda: edit(base)

    lines = base.split("\n")
    head_end = next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time")) + 1
    m: list[tuple[str, Callable[[], bytes | str], str]] = [
        ("valid", lambda: base, "ok"),
        ("crlf", lambda: bvh_text(newline="\r\n"), "ok"),
        ("tabs", lambda: bvh_text(indent="\t"), "ok"),
        ("bom", lambda: "\ufeff" + base, "either"),
        ("siblings-reversed", lambda: bvh_text(reverse_children=True), "ok"),
        ("one-frame", lambda: bvh_text(figure_joints(1)), "either"),
        ("two-frames", lambda: bvh_text(figure_joints(2)), "either"),
        ("latin1-name", lambda: base.replace("JOINT Head", "JOINT T\xeate").encode("latin-1"), "either"),
        ("rotation-1e5-deg", _on(_frame_value("100000", channel=4)), "ok"),
        ("empty", lambda: b"", "error"),
        ("whitespace-only", lambda: "\n \n\t\n", "error"),
        ("binary", lambda: bytes(range(256)) * 64, "error"),
        ("nul-bytes", lambda: base.replace("MOTION", "MO\x00TION"), "error"),
        ("hierarchy-only", lambda: "HIERARCHY\n", "error"),
        ("no-motion", lambda: base.split("MOTION")[0], "error"),
        ("truncated-70pct", lambda: base[: int(len(base) * 0.7)], "error"),
        ("truncated-in-header", lambda: base[: len(base) // 20], "error"),
        ("frames-more-than-lines", _on(_sub("Frames: 45", "Frames: 46")), "error"),
        ("frames-fewer-than-lines", _on(_sub("Frames: 45", "Frames: 44")), "error"),
        ("frames-0", lambda: "\n".join(lines[:head_end]).replace("Frames: 45", "Frames: 0") + "\n", "error"),
        ("frames-negative", _on(_sub("Frames: 45", "Frames: -1")), "error"),
        ("frames-word", _on(_sub("Frames: 45", "Frames: many")), "error"),
        ("frames-huge", _on(_sub("Frames: 45", "Frames: 99999999999999999999")), "error"),
        ("frame-time-0", _on(_sub("Frame Time: 0.0333333", "Frame Time: 0")), "error"),
        ("frame-time-negative", _on(_sub("Frame Time: 0.0333333", "Frame Time: -0.0333")), "error"),
        ("frame-time-1e-300", _on(_sub("Frame Time: 0.0333333", "Frame Time: 1e-300")), "error"),
        ("frame-time-1e-320", _on(_sub("Frame Time: 0.0333333", "Frame Time: 1e-320")), "error"),
        ("frame-time-1000", _on(_sub("Frame Time: 0.0333333", "Frame Time: 1000")), "error"),
        ("frame-time-nan", _on(_sub("Frame Time: 0.0333333", "Frame Time: nan")), "error"),
        ("frame-time-inf", _on(_sub("Frame Time: 0.0333333", "Frame Time: inf")), "error"),
        ("frame-time-missing", _on(_sub("Frame Time: 0.0333333\n", "")), "error"),
        ("value-nan", _on(_frame_value("nan")), "error"),
        ("value-inf", _on(_frame_value("inf")), "error"),
        ("value-1e38", _on(_frame_value("1e38")), "error"),
        ("value-1e308", _on(_frame_value("1e308")), "error"),
        ("value-1e400", _on(_frame_value("1e400")), "error"),
        ("value-word", _on(_frame_value("abc")), "error"),
        ("value-hex", _on(_frame_value("0x10")), "error"),
        ("line-short", lambda: "\n".join(lines[:head_end + 2] + [" ".join(lines[head_end + 2].split()[:-1])]
                                         + lines[head_end + 3:]), "error"),
        ("line-long", lambda: "\n".join(lines[:head_end + 2] + [lines[head_end + 2] + " 0"]
                                        + lines[head_end + 3:]), "error"),
        ("channels-count-mismatch", _on(_sub("CHANNELS 6 Xposition", "CHANNELS 5 Xposition")), "error"),
        ("channels-unknown", _on(_sub("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation")), "error"),
        ("channels-duplicate", _on(_sub("Zrotation Xrotation Yrotation", "Zrotation Zrotation Yrotation")), "error"),
        ("channels-count-word", _on(_sub("CHANNELS 6", "CHANNELS six")), "error"),
        ("offset-two-numbers", lambda: base.replace("OFFSET 0 0 5", "OFFSET 0 5", 1), "error"),
        ("offset-nan", lambda: base.replace("OFFSET 0 0 5", "OFFSET 0 nan 5", 1), "error"),
        ("offset-1e38", lambda: base.replace("OFFSET 0 0 5", "OFFSET 0 1e38 5", 1), "error"),
        ("hierarchy-3000-deep", lambda: _deep(3000), "error"),
        ("hierarchy-200-deep", lambda: _deep(200), "error"),
        ("joints-5000-flat", lambda: _flat(5000), "error"),
        ("joint-name-twice", lambda: base.replace("JOINT Toes_R", "JOINT Toes_L"), "error"),
        ("two-roots", lambda: base.replace("MOTION", "ROOT second\n{\nOFFSET 0 0 0\n}\nMOTION"), "error"),
        ("missing-brace", lambda: base.replace("}\nMOTION", "MOTION", 1), "error"),
        ("extra-brace", lambda: base.replace("}\nMOTION", "}\n}\nMOTION", 1), "error"),
        ("end-site-no-brace", lambda: base.replace("End Site\n", "End Site\n  OFFSET 0 0 0\n", 1), "error"),
        ("huge-token", lambda: base.replace("HIERARCHY", "HIERARCHY" + "x" * 1_000_000), "error"),
        ("huge-line", lambda: base.replace("MOTION", "MOTION " + "1 " * 200_000), "error"),
        ("no-hierarchy-keyword", lambda: base.replace("HIERARCHY", "HIERARCY"), "error"),
        ("unknown-rig-22", lambda: bvh_text(names={n: f"bone{i:02d}" for i, (n, _, _) in enumerate(BN)}),
         "rig"),
    ]
    return m


def _posecodes_same_as_valid(d: Path) -> bool:
    """The reordered file gives the labels of the file in the usual order."""
    try:
        a = json.loads((d / "codes.json").read_text())["bins"]
        b = json.loads((d / "ref.json").read_text())["bins"]
    except (OSError, KeyError, ValueError):
        return False
    return a == b


def _bvh_cases() -> list[Case]:
    g = GROUPS[0]
    out: list[Case] = []
    render_for = {"valid", "value-1e38", "frame-time-1e-300", "truncated-70pct", "hierarchy-3000-deep",
                  "frames-0", "unknown-rig-22", "value-nan"}
    for name, data, expect in _bvh_mutations():
        make = _w("in.bvh", data)
        pc_expect = "error" if expect == "rig" else expect
        ex_expect = "ok" if expect == "rig" else expect
        out.append(Case(g, f"{name} posecodes", make, ("posecodes", "{d}/in.bvh", "-q", "--out", "{d}/codes.json"),
                        pc_expect, ("in.bvh",), ("codes.json",) if pc_expect == "ok" else ()))
        out.append(Case(g, f"{name} export glb", make, ("export", "{d}/in.bvh", "{d}/out.glb"), ex_expect,
                        ("in.bvh",), ("out.glb",) if ex_expect == "ok" else ()))
        if name in render_for:
            out.append(Case(g, f"{name} render png", make, ("render", "{d}/in.bvh", "--out", "{d}/out.png"),
                            ex_expect, ("in.bvh",), ("out.png",) if ex_expect == "ok" else (), slow=True))
    # the joint order of the file must not matter: same labels as the file in the usual order
    out.append(Case(g, "siblings-reversed posecodes match", _all(_w("in.bvh", lambda: bvh_text(
        reverse_children=True)), _w("ref.bvh", bvh_text)), ("posecodes", "{d}/in.bvh", "-q", "--out",
                    "{d}/codes.json", "&&", "posecodes", "{d}/ref.bvh", "-q", "--out", "{d}/ref.json"), "ok",
                    outputs=("codes.json", "ref.json"), check=_posecodes_same_as_valid))
    return out


# --------------------------------------------------------------------------------------------- huge files
def _sparse(name: str, size: int, head: bytes) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        (d / name).parent.mkdir(parents=True, exist_ok=True)
        with open(d / name, "wb") as f:
            f.write(head)
            f.truncate(size)
    return make


def _npy_header_only(shape: tuple[int, ...]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": "<f4", "fortran_order": False, "shape": shape})
    return buf.getvalue() + b"\0" * 64


def _huge_cases() -> list[Case]:
    g = GROUPS[1]
    long_time = bvh_text().replace("Frame Time: 0.0333333", "Frame Time: 1000")
    return [
        Case(g, "2 GB sparse BVH posecodes", _sparse("big.bvh", 2 * 2**30, b"HIERARCHY\nROOT " + b"x" * 1000),
             ("posecodes", "{d}/big.bvh", "-q"), "error", ("big.bvh",)),
        Case(g, "2 GB sparse BVH import", _sparse("src/big.bvh", 2 * 2**30, b"HIERARCHY\n"),
             ("data", "import-bvh", "{d}/src", "--out", "{d}/ds", "--quiet", "--workers", "1"), "error",
             ("big.bvh",)),
        Case(g, "Frame Time 1000 posecodes", _w("slow.bvh", long_time), ("posecodes", "{d}/slow.bvh", "-q"),
             "error", ("slow.bvh",)),
        Case(g, "Frame Time 1000 import beside a valid clip",
             _all(_w("src/slow.bvh", long_time), _w("src/good.bvh", bvh_text)),
             ("data", "import-bvh", "{d}/src", "--out", "{d}/ds", "--quiet", "--workers", "1", "--profile",
              "bandai-namco"), "partial", ("slow.bvh",), outputs=("ds/import.json", "ds/new_joints/good.npy")),
        Case(g, "npy header claims 1e9 frames", _w("big.npy", _npy_header_only((10**9, 22, 3))),
             ("export", "{d}/big.npy", "{d}/o.bvh"), "error", ("big.npy",)),
        Case(g, "npz fps 1e9 export", _w("fast.npz", lambda: npz_bytes(fps=np.array(1e9))),
             ("export", "{d}/fast.npz", "{d}/o.glb"), "error", ("fast.npz",)),
        Case(g, "npz 2 M frames", _w("long.npz", lambda: npz_bytes(positions=np.zeros((2_000_000, 22, 3),
                                                                                     np.float32))),
             ("posecodes", "{d}/long.npz", "-q"), "error", ("long.npz",)),
    ]


# --------------------------------------------------------------------------------------------- import-bvh
def _tar_xz(members: dict[str, str], truncate: float | None = None) -> Callable[[], bytes]:
    def make() -> bytes:
        buf = io.BytesIO()
        with tarfile.open(fileobj=buf, mode="w:xz", preset=0) as tar:
            for n, text in members.items():
                data = text.encode()
                info = tarfile.TarInfo(n)
                info.size = len(data)
                info.mtime = 0
                tar.addfile(info, io.BytesIO(data))
        raw = buf.getvalue()
        return raw if truncate is None else raw[: int(len(raw) * truncate)]
    return make


def _ids(d: Path, split: str = "all") -> list[str]:
    return (d / "ds" / f"{split}.txt").read_text().split()


def _import_cases() -> list[Case]:
    g = GROUPS[2]
    good = bvh_text
    imp = ("data", "import-bvh", "{d}/src", "--out", "{d}/ds", "--quiet", "--workers", "1")

    def n_files(d: Path) -> int:
        return len(list((d / "ds" / "new_joints").glob("*.npy")))

    def clean_import(expect_ids: int, mirror: bool = False) -> Callable[[Path], bool]:
        def check(d: Path) -> bool:
            ids = _ids(d)
            info = json.loads((d / "ds" / "import.json").read_text())
            return (len(ids) == len(set(ids)) == expect_ids == n_files(d) == info["clips"]
                    and np.isfinite(np.load(d / "ds" / "Std.npy")).all())
        return check

    def std_sane(d: Path) -> bool:
        return float(np.abs(np.load(d / "ds" / "Std.npy")).max()) < 1e3

    out = [
        Case(g, "same stem in two folders", _all(_w("src/a/walk.bvh", good), _w("src/b/walk.bvh", good)), imp, "ok",
             outputs=("ds/import.json",), check=clean_import(2)),
        Case(g, "same stem, mirrored", _all(_w("src/a/walk.bvh", good), _w("src/b/walk.bvh", good)),
             imp + ("--mirror",), "ok", outputs=("ds/import.json",), check=clean_import(4)),
        Case(g, "real Mwalk beside walk, mirrored", _all(_w("src/walk.bvh", good), _w("src/Mwalk.bvh", good)),
             imp + ("--mirror",), "ok", outputs=("ds/import.json",), check=clean_import(4)),
        Case(g, "same file twice", _w("src/walk.bvh", good),
             ("data", "import-bvh", "{d}/src/walk.bvh", "{d}/src/walk.bvh", "--out", "{d}/ds", "--quiet",
              "--workers", "1"), "ok", outputs=("ds/import.json",), check=clean_import(1)),
        Case(g, "1e38 value beside a valid clip",
             _all(_w("src/bad.bvh", _frame_value("1e38")(good())), _w("src/good.bvh", good)), imp, "partial",
             ("bad.bvh",), outputs=("ds/import.json",), check=std_sane),
        Case(g, "1e5 cm spike beside a valid clip",
             _all(_w("src/bad.bvh", _frame_value("100000", channel=0)(good())), _w("src/good.bvh", good)), imp,
             "partial", ("bad.bvh",), outputs=("ds/import.json",), check=std_sane),
        Case(g, "3000-deep hierarchy beside a valid clip",
             _all(_w("src/deep.bvh", _deep(3000)), _w("src/good.bvh", good)), imp, "partial", ("deep.bvh",),
             outputs=("ds/import.json", "ds/new_joints/good.npy")),
        Case(g, "Frame Time 1e-320 beside a valid clip",
             _all(_w("src/tiny.bvh", good().replace("Frame Time: 0.0333333", "Frame Time: 1e-320")),
                  _w("src/good.bvh", good)), imp, "partial", ("tiny.bvh",), outputs=("ds/import.json",)),
        Case(g, "truncated tar.xz", _w("src.tar.xz", _tar_xz({f"m/c{i}.bvh": good() for i in range(4)}, 0.6)),
             ("data", "import-bvh", "{d}/src.tar.xz", "--out", "{d}/ds", "--quiet", "--workers", "1"), "either",
             ("src.tar.xz",)),
        Case(g, "tar.xz with one bad member",
             _w("src.tar.xz", _tar_xz({"m/good.bvh": good(), "m/bad.bvh": "HIERARCHY\n"})),
             ("data", "import-bvh", "{d}/src.tar.xz", "--out", "{d}/ds", "--quiet", "--workers", "1"), "partial",
             ("bad.bvh",), outputs=("ds/import.json",)),
        Case(g, "only bad files", _all(_w("src/a.bvh", "HIERARCHY\n"), _w("src/b.bvh", "")), imp, "error",
             ("a.bvh", "b.bvh")),
        Case(g, "empty folder", lambda d: (d / "src").mkdir(), imp, "error", ("src", ".bvh")),
        Case(g, "missing source", lambda d: None, imp, "error", ("src",)),
        Case(g, "--out is a file", _all(_w("src/walk.bvh", good), _w("ds", "x")), imp, "error", ("ds",)),
        Case(g, "unknown profile", _w("src/walk.bvh", good), imp + ("--profile", "nope"), "error", ("nope",)),
        Case(g, "profile json garbage", _all(_w("src/walk.bvh", good), _w("p.json", "{not json")),
             imp + ("--profile", "{d}/p.json"), "error", ("p.json",)),
        Case(g, "profile json list", _all(_w("src/walk.bvh", good), _w("p.json", "[1, 2]")),
             imp + ("--profile", "{d}/p.json"), "error", ("p",)),
        Case(g, "a non-BVH file", _w("src.zip", b"PK\x05\x06" + b"\0" * 18),
             ("data", "import-bvh", "{d}/src.zip", "--out", "{d}/ds", "--quiet"), "error", ("src.zip",)),
        Case(g, "workers 0", _w("src/walk.bvh", good), imp[:-1] + ("0",), "error", ("--workers",)),
        Case(g, "rig without the profile's joints", _w("src/r.bvh", lambda: bvh_text(names={"Head": "Kopf"})),
             imp, "error", ("r.bvh",)),
    ]
    return out


# --------------------------------------------------------------------------------------------- npy / npz
def _npy_cases() -> list[Case]:
    g = GROUPS[3]
    joints = figure_joints().astype(np.float32)
    feats = np.zeros((40, 263), np.float32)
    feats[:, 3] = 0.9  # root height
    arrays: list[tuple[str, Callable[[], bytes], str]] = [
        ("joints", lambda: _npy_bytes(joints), "ok"),
        ("joints float16", lambda: _npy_bytes(joints.astype(np.float16)), "either"),
        ("joints int", lambda: _npy_bytes(np.round(joints).astype(np.int32)), "either"),
        ("joints float64", lambda: _npy_bytes(joints.astype(np.float64)), "ok"),
        ("features", lambda: _npy_bytes(feats), "either"),
        ("one frame", lambda: _npy_bytes(joints[:1]), "either"),
        ("zero frames", lambda: _npy_bytes(joints[:0]), "error"),
        ("zero-byte", lambda: b"", "error"),
        ("truncated header", lambda: _npy_bytes(joints)[:40], "error"),
        ("truncated data", lambda: _npy_bytes(joints)[:-100], "error"),
        ("text file", lambda: b"hello world\n", "error"),
        ("object array (pickle)", lambda: _npy_bytes(np.array([{"a": 1}], dtype=object), True), "error"),
        ("complex", lambda: _npy_bytes(joints.astype(np.complex64)), "error"),
        ("bool", lambda: _npy_bytes(joints > 0), "error"),
        ("strings", lambda: _npy_bytes(np.array(["a", "b"])), "error"),
        ("structured", lambda: _npy_bytes(np.zeros(5, dtype=[("x", "f4"), ("y", "f4")])), "error"),
        ("0-d", lambda: _npy_bytes(np.array(3.0)), "error"),
        ("1-d", lambda: _npy_bytes(np.zeros(66)), "error"),
        ("(T, 22)", lambda: _npy_bytes(joints[..., 0]), "error"),
        ("(T, 23, 3)", lambda: _npy_bytes(np.zeros((10, 23, 3))), "error"),
        ("(T, 22, 4)", lambda: _npy_bytes(np.zeros((10, 22, 4))), "error"),
        ("(T, 264)", lambda: _npy_bytes(np.zeros((10, 264))), "error"),
        ("4-d", lambda: _npy_bytes(np.zeros((2, 10, 22, 3))), "error"),
        ("nan", lambda: _npy_bytes(np.where(np.arange(joints.size).reshape(joints.shape) == 77, np.nan, joints)),
         "error"),
        ("inf", lambda: _npy_bytes(np.where(np.arange(joints.size).reshape(joints.shape) == 77, np.inf, joints)),
         "error"),
        ("1e30", lambda: _npy_bytes(joints * 1e30), "error"),
        ("features 1e30", lambda: _npy_bytes(feats + 1e30), "error"),
        ("fortran order", lambda: _npy_bytes(np.asfortranarray(joints)), "ok"),
        ("big endian", lambda: _npy_bytes(joints.astype(">f4")), "ok"),
    ]
    npzs: list[tuple[str, Callable[[], bytes], str]] = [
        ("valid", lambda: npz_bytes(), "ok"),
        ("zero-byte", lambda: b"", "error"),
        ("truncated", lambda: npz_bytes()[:-200], "error"),
        ("half", lambda: npz_bytes()[: len(npz_bytes()) // 2], "error"),
        ("not a zip", lambda: b"hello", "error"),
        ("empty zip", lambda: _empty_zip(), "error"),
        ("missing positions", lambda: npz_bytes(positions=None), "error"),
        ("missing fps", lambda: npz_bytes(fps=None), "error"),
        ("missing joint_names", lambda: npz_bytes(joint_names=None), "error"),
        ("fps array", lambda: npz_bytes(fps=np.array([20.0, 30.0])), "error"),
        ("fps string", lambda: npz_bytes(fps=np.array("twenty")), "error"),
        ("fps 0", lambda: npz_bytes(fps=np.array(0.0)), "error"),
        ("fps negative", lambda: npz_bytes(fps=np.array(-20.0)), "error"),
        ("fps nan", lambda: npz_bytes(fps=np.array(np.nan)), "error"),
        ("fps inf", lambda: npz_bytes(fps=np.array(np.inf)), "error"),
        ("fps 1e9", lambda: npz_bytes(fps=np.array(1e9)), "error"),
        ("fps 1e-9", lambda: npz_bytes(fps=np.array(1e-9)), "error"),
        ("fps int", lambda: npz_bytes(fps=np.array(30)), "ok"),
        ("metadata list", lambda: npz_bytes(metadata_json=np.array("[1, 2]")), "error"),
        ("metadata number", lambda: npz_bytes(metadata_json=np.array("5")), "error"),
        ("metadata bad json", lambda: npz_bytes(metadata_json=np.array("{oops")), "error"),
        ("metadata missing", lambda: npz_bytes(metadata_json=None), "ok"),
        ("positions int", lambda: npz_bytes(positions=np.zeros((10, 22, 3), np.int64)), "either"),
        ("positions 2-d", lambda: npz_bytes(positions=np.zeros((10, 66), np.float32)), "error"),
        ("positions zero frames", lambda: npz_bytes(positions=np.zeros((0, 22, 3), np.float32)), "error"),
        ("positions nan", lambda: npz_bytes(positions=np.full((10, 22, 3), np.nan, np.float32)), "error"),
        ("positions 1e30", lambda: npz_bytes(positions=np.full((10, 22, 3), 1e30, np.float32)), "error"),
        ("positions strings", lambda: npz_bytes(positions=np.array([["a"]])), "error"),
        ("parents cycle", lambda: npz_bytes(parents=np.array([-1] + [5] * 21)), "error"),
        ("parents too short", lambda: npz_bytes(parents=np.array([-1, 0])), "error"),
        ("names too short", lambda: npz_bytes(joint_names=np.array(["a"])), "error"),
        ("rotations wrong shape", lambda: npz_bytes(rotations=np.zeros((3, 4), np.float32)), "error"),
        ("format version 99", lambda: npz_bytes(format_version=np.array(99)), "error"),
        ("object array (pickle)", lambda: npz_bytes(positions=np.array([{"x": 1}], dtype=object)), "error"),
        ("joints shuffled names", lambda: npz_bytes(joint_names=np.array(T2M_NAMES[::-1])), "rig"),
    ]
    out = []
    for name, data, expect in arrays:
        for cmd in ("posecodes", "export"):
            argv = (("posecodes", "{d}/in.npy", "-q") if cmd == "posecodes" else ("export", "{d}/in.npy",
                                                                                 "{d}/o.bvh"))
            out.append(Case(g, f"npy {name} {cmd}", _w("in.npy", data), argv, expect, ("in.npy",),
                            ("o.bvh",) if expect == "ok" and cmd == "export" else ()))
    for name, data, expect in npzs:
        for cmd in ("posecodes", "export"):
            e = expect if expect != "rig" else "either"
            argv = (("posecodes", "{d}/in.npz", "-q") if cmd == "posecodes" else ("export", "{d}/in.npz",
                                                                                 "{d}/o.glb"))
            out.append(Case(g, f"npz {name} {cmd}", _w("in.npz", data), argv, e, ("in.npz",),
                            ("o.glb",) if e == "ok" and cmd == "export" else ()))
    out.append(Case(g, "npz zero frames render", _w("in.npz", lambda: npz_bytes(positions=np.zeros((0, 22, 3),
                                                                                               np.float32))),
                    ("render", "{d}/in.npz", "--out", "{d}/o.png"), "error", ("in.npz",)))
    out.append(Case(g, "npz is a folder", lambda d: (d / "in.npz").mkdir(), ("export", "{d}/in.npz", "{d}/o.glb"),
                    "error", ("in.npz",)))
    return out


def _empty_zip() -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w"):
        pass
    return buf.getvalue()


# --------------------------------------------------------------------------------------------- checkpoints
def _model_copy(mutate: Callable[[Path], None] | None = None) -> Callable[[Path], None]:
    def make(d: Path) -> None:
        import shutil

        src = Path(__file__).resolve().parents[3] / "pgr2m" / "weights" / "default"
        shutil.copytree(src, d / "model", ignore=shutil.ignore_patterns("*.md"))
        if mutate is not None:
            mutate(d / "model")
    return make


def _pickle_bomb() -> bytes:
    # a pickle that would run os.system if unpickled: reading it must never execute it
    return b"cos\nsystem\n(S'touch PWNED'\ntR."


def _ckpt_cases() -> list[Case]:
    g = GROUPS[4]
    gen = ("generate", "a person walks", "--model", "{d}/model", "--out", "{d}/o", "--seconds", "2", "--quiet")

    def trunc(rel: str, frac: float) -> Callable[[Path], None]:
        def m(p: Path) -> None:
            f = p / rel
            f.write_bytes(f.read_bytes()[: int(f.stat().st_size * frac)])
        return m

    def put(rel: str, data: bytes | str) -> Callable[[Path], None]:
        def m(p: Path) -> None:
            (p / rel).parent.mkdir(parents=True, exist_ok=True)
            (p / rel).write_bytes(data.encode() if isinstance(data, str) else data)
        return m

    def rm(rel: str) -> Callable[[Path], None]:
        return lambda p: (p / rel).unlink()

    def no_pwned(d: Path) -> bool:
        return not (d / "PWNED").exists() and not Path("PWNED").exists()

    muts = [
        ("intact", None, "ok"),
        ("base weights truncated", trunc("base/model.safetensors", 0.5), "error"),
        ("refine weights zero-byte", trunc("refine/model.safetensors", 0.0), "error"),
        ("tokenizer weights header cut", trunc("tokenizer/model.safetensors", 0.001), "error"),
        ("base config garbage", put("base/config.json", "{nope"), "error"),
        ("base config list", put("base/config.json", "[]"), "error"),
        ("base config empty", put("base/config.json", ""), "error"),
        ("model.json garbage", put("model.json", "not json"), "error"),
        ("model.json names a missing part", put("model.json", '{"refine": "nowhere"}'), "error"),
        ("model.json list", put("model.json", "[1]"), "error"),
        ("base weights missing", rm("base/model.safetensors"), "error"),
        ("refine config missing", rm("refine/config.json"), "error"),
        ("pickle in place of weights", put("base/model.safetensors", _pickle_bomb()), "error"),
        ("torch .pt pickle beside", put("base/model.pt", _pickle_bomb()), "either"),
        ("weights random bytes", put("tokenizer/model.safetensors", bytes(range(256)) * 40), "error"),
        ("weights of another part", lambda p: (p / "base/model.safetensors").write_bytes(
            (p / "tokenizer/model.safetensors").read_bytes()), "error"),
        ("state garbage", put("base/state.safetensors", b"\x00" * 16), "either"),
    ]
    out = []
    for name, mut, expect in muts:
        out.append(Case(g, f"generate, {name}", _model_copy(mut), gen, expect, ("model",),
                        ("o/generate.json",) if expect == "ok" else (), check=no_pwned, slow=True))
    out += [
        Case(g, "model folder missing", lambda d: None, gen, "error", ("model",)),
        Case(g, "model is a file", _w("model", "x"), gen, "error", ("model",)),
        Case(g, "model is an empty folder", lambda d: (d / "model").mkdir(), gen, "error", ("model",)),
        Case(g, "clip text encoder pickle", _all(_model_copy(), _w("clip/pytorch_model.bin", _pickle_bomb()),
                                                 _w("clip/config.json", "{}")),
             gen + ("--text-encoder", "clip:{d}/clip"), "error", ("clip", "--text-encoder"), check=no_pwned,
             slow=True),
        Case(g, "edit with truncated model", _all(_model_copy(trunc("refine/model.safetensors", 0.3)),
                                                  _w("in.npz", lambda: npz_bytes())),
             ("edit", "{d}/in.npz", "--model", "{d}/model", "--frames", "0:8", "--set", "left elbow: straight",
              "--out", "{d}/o"), "error", ("model", "refine"), slow=True),
    ]
    return out


# --------------------------------------------------------------------------------------------- CLI values
def _value_cases() -> list[Case]:
    g = GROUPS[5]
    motion = _w("m.npz", lambda: npz_bytes())
    bvh = _w("m.bvh", bvh_text)
    out: list[Case] = []

    def gen(opt: str, value: str, expect: str = "error") -> Case:
        return Case(g, f"generate {opt} {value}", lambda d: None,
                    ("generate", "a person walks", opt, value, "--out", "{d}/o", "--quiet")
                    + (() if opt == "--seconds" else ("--seconds", "1")), expect, (opt, "s is longer than this model's maximum"),
                    ("o/generate.json",) if expect == "ok" else (), slow=expect == "ok")

    for v in ("nan", "inf", "-inf", "-1", "0", "1e308", "abc", ""):
        out.append(gen("--temperature", v))
    out.append(gen("--temperature", "0.7", "ok"))
    for v in ("nan", "inf", "-1", "0", "1e7", "abc", "100"):
        out.append(gen("--seconds", v))
    out.append(gen("--seconds", "2", "ok"))
    for v in ("0", "-1", "1.5", "abc", "10000000"):
        out.append(gen("--n", v))
    for v in ("nan", "inf", "-1e9"):
        out.append(gen("--guidance", v))
    for v in ("-1", "abc", "1e400"):
        out.append(gen("--seed", v))
    out.append(Case(g, "generate no prompt", lambda d: None, ("generate", "--out", "{d}/o"), "error",
                    ("prompt",)))
    out.append(Case(g, "generate blank prompt", lambda d: None, ("generate", "   ", "--out", "{d}/o"), "error",
                    ("text", "prompt")))
    out.append(Case(g, "generate latin-1 prompts file", _w("p.txt", "caf\xe9 walk\n".encode("latin-1")),
                    ("generate", "--prompts", "{d}/p.txt", "--out", "{d}/o"), "error", ("p.txt",)))
    out.append(Case(g, "generate prompts file is a folder", lambda d: (d / "p.txt").mkdir(),
                    ("generate", "--prompts", "{d}/p.txt", "--out", "{d}/o"), "error", ("p.txt",)))
    out.append(Case(g, "generate --out names a file", _w("o", "x"),
                    ("generate", "a person walks", "--out", "{d}/o"), "error", ("o",)))
    out.append(Case(g, "generate --n 100 streams", lambda d: None,
                    ("generate", "a person walks", "--n", "100", "--seconds", "1", "--out", "{d}/o", "--quiet"),
                    "ok", outputs=("o/generate.json", "o/000_a_person_walks_s99.npz"), slow=True))
    for v in ("0", "-1", "100000", "abc", "2"):
        out.append(Case(g, f"export --segments {v}", motion, ("export", "{d}/m.npz", "{d}/o.glb", "--segments", v),
                        "error", ("--segments",)))
    out.append(Case(g, "export --segments 8", motion, ("export", "{d}/m.npz", "{d}/o.glb", "--segments", "8"),
                    "ok", outputs=("o.glb",)))
    for v in ("nan", "inf", "0", "-30", "1e9", "abc"):
        out.append(Case(g, f"export --fps {v}", motion, ("export", "{d}/m.npz", "{d}/o.bvh", "--fps", v), "error",
                        ("--fps", "fps")))
    out.append(Case(g, "export --fps 30", motion, ("export", "{d}/m.npz", "{d}/o.bvh", "--fps", "30"), "ok",
                    outputs=("o.bvh",)))
    out.append(Case(g, "export --rotation-order QQQ", motion,
                    ("export", "{d}/m.npz", "{d}/o.bvh", "--rotation-order", "QQQ"), "error", ("QQQ", "rotation")))
    out.append(Case(g, "export unknown suffix", motion, ("export", "{d}/m.npz", "{d}/o.xyz"), "error", ("o.xyz",)))
    out.append(Case(g, "export out is a folder", _all(motion, lambda d: (d / "o.glb").mkdir()),
                    ("export", "{d}/m.npz", "{d}/o.glb"), "error", ("o.glb",)))
    out.append(Case(g, "export out under a file", _all(motion, _w("f", "x")), ("export", "{d}/m.npz", "{d}/f/o.glb"),
                    "error", ("f",)))
    out.append(Case(g, "export missing motion", lambda d: None, ("export", "{d}/none.npz", "{d}/o.glb"), "error",
                    ("none.npz",)))
    out.append(Case(g, "export motion unknown type", _w("m.txt", "x"), ("export", "{d}/m.txt", "{d}/o.glb"), "error",
                    ("m.txt",)))
    # posecodes --frames: both ends refused alike
    for v, expect in (("0:10000", "error"), ("79:80", "error"), ("59:60", "ok"), ("0:60", "ok"), ("-1:5", "error"),
                      ("5:5", "error"), ("10:5", "error"), ("a:b", "error"), ("5", "error"), ("1:2:3", "error"),
                      (":", "ok"), ("60:", "error")):
        out.append(Case(g, f"posecodes --frames {v}", motion, ("posecodes", "{d}/m.npz", "-q", "--frames=" + v),
                        expect, ("--frames",)))
    out.append(Case(g, "posecodes --out .txt", motion, ("posecodes", "{d}/m.npz", "-q", "--out", "{d}/o.txt"),
                    "error", ("o.txt",)))
    out.append(Case(g, "posecodes --out is a folder", _all(motion, lambda d: (d / "o.json").mkdir()),
                    ("posecodes", "{d}/m.npz", "-q", "--out", "{d}/o.json"), "error", ("o.json",)))
    out.append(Case(g, "posecodes bvh piped to a closed reader", bvh, ("posecodes", "{d}/m.bvh", "|head"), "pipe"))
    # render values: refused before any rendering
    for opt, v in (("--size", "0x0"), ("--size", "100000x100000"), ("--size", "abc"), ("--fps", "nan"),
                   ("--fps", "0"), ("--fps", "1e9"), ("--poses", "0"), ("--poses", "100000"), ("--frame", "-1"),
                   ("--span", "9:3"), ("--span", "x"), ("--labels", "a"), ("--highlight", "tail")):
        argv = ("render", "{d}/m.npz", "{d}/m.npz", "--out", "{d}/o.png", opt, v)
        out.append(Case(g, f"render {opt} {v}", motion, argv, "error", (opt, v, "size", "span", "label", "tail")))
    out.append(Case(g, "render out is a folder", _all(motion, lambda d: (d / "o.mp4").mkdir()),
                    ("render", "{d}/m.npz", "--out", "{d}/o.mp4"), "error", ("o.mp4",)))
    out.append(Case(g, "render out unknown type", motion, ("render", "{d}/m.npz", "--out", "{d}/o.avi"), "error",
                    ("o.avi",)))
    out.append(Case(g, "render unknown procedural", lambda d: None, ("render", "procedural:fly", "--out", "{d}/o.png"),
                    "error", ("fly",)))
    # edit: spans refused alike at both ends
    for v in ("0:10000", "79:80", "-5:10", "10:5", "x"):
        out.append(Case(g, f"edit --frames {v}", motion, ("edit", "{d}/m.npz", "--frames", v, "--set",
                                                          "left elbow: straight", "--out", "{d}/o"), "error",
                        ("--frames", "frames", v), slow=True))
    out.append(Case(g, "edit unknown category", motion, ("edit", "{d}/m.npz", "--frames", "0:8", "--set",
                                                         "tail: wagging", "--out", "{d}/o"), "error",
                    ("tail",), slow=True))
    out.append(Case(g, "edit unknown-rig bvh", _w("r.bvh", lambda: bvh_text(names={n: f"b{i}" for i, (n, _, _) in
                                                                                  enumerate(BN)})),
                    ("edit", "{d}/r.bvh", "--frames", "0:8", "--set", "left elbow: straight", "--out", "{d}/o"),
                    "error", ("r.bvh",)))
    for v in ("0", "-2", "x"):
        out.append(Case(g, f"recipe run --workers {v}", _w("r.toml", _recipe_ok), ("recipe", "run", "{d}/r.toml",
                                                                                  "--out", "{d}/o", "--workers", v),
                        "error", ("--workers",)))
    for v in ("3/2", "x", "-1/2", "0/0"):
        out.append(Case(g, f"recipe run --shard {v}", _w("r.toml", _recipe_ok), ("recipe", "run", "{d}/r.toml",
                                                                                "--out", "{d}/o", "--shard", v),
                        "error", ("--shard", "shard", v)))
    out.append(Case(g, "unknown command", lambda d: None, ("fly",), "error", ("fly",)))
    out.append(Case(g, "unknown option", lambda d: None, ("export", "--bogus"), "error", ("--bogus", "arguments")))
    return out


# --------------------------------------------------------------------------------------------- recipes
_recipe_ok = """[recipe]
name = "t"
[[job]]
name = "walk"
procedural = "walk"
seconds = 1.0
outputs = ["npz"]
"""


def _recipe(body: str) -> str:
    return "[recipe]\nname = \"t\"\n" + body


def _recipe_cases() -> list[Case]:
    g = GROUPS[6]
    job = '[[job]]\nname = "j"\nprocedural = "walk"\noutputs = ["npz"]\n'
    bad = [
        ("fps 1e9", job + "fps = 1e9\n"),
        ("fps 0", job + "fps = 0\n"),
        ("fps nan", job + "fps = nan\n"),
        ("fps inf", job + "fps = inf\n"),
        ("fps string", job + 'fps = "fast"\n'),
        ("seconds string", job + 'seconds = "abc"\n'),
        ("seconds 1e7", job + "seconds = 1e7\n"),
        ("seconds -1", job + "seconds = -1\n"),
        ("seconds nan", job + "seconds = nan\n"),
        ("args seconds string", job + 'args = {seconds = "abc"}\n'),
        ("args seconds 1e7", job + "args = {seconds = 1e7}\n"),
        ("args unknown", job + "args = {wings = 2}\n"),
        ("args speed nan", job + "args = {speed_mps = nan}\n"),
        ("caption 5", job + "caption = 5\n"),
        ("caption list of numbers", job + "caption = [1, 2]\n"),
        ("color string", '[[job]]\nname = "j"\noutputs = ["npz"]\n[[job.track]]\nprocedural = "walk"\n'
                         'color = "red"\n'),
        ("color 4 values", '[[job]]\nname = "j"\noutputs = ["npz"]\n[[job.track]]\nprocedural = "walk"\n'
                           'color = [1, 0, 0, 1]\n'),
        ("seed string", job + 'seed = "x"\n'),
        ("seed negative", job + "seed = -1\n"),
        ("size 0x0", job + 'size = "0x0"\n'),
        ("size huge", job + 'size = "99999x99999"\n'),
        ("poses 0", job + "poses = 0\n"),
        ("poses 1e6", job + "poses = 1000000\n"),
        ("layout unknown", job + 'layout = "spiral"\n'),
        ("outputs unknown", '[[job]]\nname = "j"\nprocedural = "walk"\noutputs = ["avi"]\n'),
        ("outputs empty", '[[job]]\nname = "j"\nprocedural = "walk"\noutputs = []\n'),
        ("no jobs", ""),
        ("job not a table", "job = 5\n"),
        ("duplicate job names", job + job),
        ("job name with slash", '[[job]]\nname = "../x"\nprocedural = "walk"\noutputs = ["npz"]\n'),
        ("unknown key", job + "wings = 2\n"),
        ("unknown table", "[extra]\na = 1\n" + job),
        ("not toml", "[[job\nname = "),
        ("motion missing", '[[job]]\nname = "j"\nmotion = "none.npz"\noutputs = ["npz"]\n'),
        ("motion file malformed", '[[job]]\nname = "j"\nmotion = "bad.npz"\noutputs = ["npz"]\n'),
        ("procedural unknown", '[[job]]\nname = "j"\nprocedural = "fly"\noutputs = ["npz"]\n'),
        ("span reversed", job + 'span = "9:3"\n'),
        ("gif at 7 fps", '[[job]]\nname = "j"\nprocedural = "walk"\noutputs = ["gif"]\nfps = 7\n'),
        ("format 99", "format = 99\n" + job),
    ]
    out: list[Case] = []
    for name, body in bad:
        make = _all(_w("r.toml", _recipe(body)), _w("bad.npz", b"not a zip"))
        for sub in ("check", "run"):
            argv = ("recipe", sub, "{d}/r.toml") + (("--out", "{d}/o") if sub == "run" else ())
            out.append(Case(g, f"{name} {sub}", make, argv, "error", ("r.toml",)))
    out += [
        Case(g, "valid check", _w("r.toml", _recipe_ok), ("recipe", "check", "{d}/r.toml"), "ok"),
        Case(g, "valid run", _w("r.toml", _recipe_ok), ("recipe", "run", "{d}/r.toml", "--out", "{d}/o"), "ok",
             outputs=("o/manifest.json",)),
        Case(g, "check a folder", lambda d: (d / "r.toml").mkdir(), ("recipe", "check", "{d}/r.toml"), "error",
             ("r.toml",)),
        Case(g, "check a missing file", lambda d: None, ("recipe", "check", "{d}/r.toml"), "error", ("r.toml",)),
        Case(g, "check latin-1", _w("r.toml", _recipe(job).replace('"j"', '"j\xe9"').encode("latin-1")),
             ("recipe", "check", "{d}/r.toml"), "error", ("r.toml",)),
        Case(g, "check binary", _w("r.toml", bytes(range(256))), ("recipe", "check", "{d}/r.toml"), "error",
             ("r.toml",)),
        Case(g, "run --out is a file", _all(_w("r.toml", _recipe_ok), _w("o", "x")),
             ("recipe", "run", "{d}/r.toml", "--out", "{d}/o"), "error", ("o",)),
    ]
    return out


# --------------------------------------------------------------------------------------------- the corpus
def cases() -> list[Case]:
    """The whole corpus, in a fixed order."""
    return _bvh_cases() + _huge_cases() + _import_cases() + _npy_cases() + _ckpt_cases() + _value_cases() \
        + _recipe_cases()


def sample(n: int = 24) -> list[Case]:
    """A fixed spread of fast cases over every group (the default test tier)."""
    cheap = ("posecodes", "export", "recipe", "data")  # no model load, no rendering
    fast = [c for c in cases() if not c.slow and "huge" not in c.group and c.argv[0] in cheap
            and "run" not in c.argv[:2]]
    by_group: dict[str, list[Case]] = {}
    for c in fast:
        by_group.setdefault(c.group, []).append(c)
    picked: list[Case] = []
    k = 0
    while len(picked) < n and any(by_group.values()):
        for grp in GROUPS:
            lst = by_group.get(grp, [])
            if lst:
                step = max(1, len(lst) // max(1, n // len(GROUPS)))
                idx = (k * step + 1) % len(lst)
                picked.append(lst.pop(idx))
                if len(picked) >= n:
                    break
        k += 1
    return picked


if __name__ == "__main__":  # list the corpus
    for c in cases():
        print(f"{c.group:45s} {c.expect:7s} {c.name}")
    print(len(cases()), "cases")
