"""Export options and the per-application presets (``--target``), as typed tables.

Without a target an export is metres, Y up, the motion's native fps, SMPL joint names and the root on the
hips. A preset sets up axis, units, fps, naming and root-motion mode for one application; explicit options
override it. docs/exporters.md explains each choice.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from pgr2m.errors import InputError
from pgr2m.geometry.rotations_np import EULER_ORDERS

__all__ = [
    "ExportOptions",
    "PRESETS",
    "TARGETS",
    "RECOMMENDED_FORMAT",
    "NAMINGS",
    "ROOT_MOTIONS",
    "RETARGET_STARTS",
    "UNITS",
    "resolve_options",
    "joint_display_names",
    "GROUND_ROOT_NAME",
    "importer_settings",
]

UNITS = {"m": 1.0, "cm": 100.0}  # output units per metre
ROOT_MOTIONS = ("hips", "in_place", "ground")
RETARGET_STARTS = ("character", "motion")  # where a retargeted motion starts (RetargetConfig.start)
NAMINGS = ("smpl", "humanik", "mixamo")
UP_AXES = ("Y", "Z")
GROUND_ROOT_NAME = "root"


@dataclass(frozen=True)
class ExportOptions:
    """Everything an exporter needs to know besides the motion. Field defaults are the no-target defaults."""

    up_axis: str = "Y"  # "Y" or "Z" (Z up: the body stands along +Z and faces −Y)
    units: str = "m"  # "m" or "cm"
    fps: float | None = None  # None: the motion's own rate; else resampled (slerp) to this rate (24/30/60 …)
    naming: str = (
        "smpl"  # "smpl" (pelvis, left_hip …), "humanik" (Hips, LeftUpLeg …), "mixamo" (mixamorig:Hips …)
    )
    root_motion: str = "hips"  # "hips": translation on the pelvis; "in_place": no horizontal travel;
    # "ground": a separate root joint on the floor under the pelvis carries the horizontal travel
    # BVH Euler channel order (intrinsic, as pgr2m.geometry.rotations); None: the up axis's (bvh_order)
    rotation_order: str | None = None
    rest_frame: bool = False  # prepend one frame in the rest pose (T-pose), e.g. for retargeting set-ups
    mannequin: bool = True  # USD/glTF: include the skinned mannequin mesh
    segments: int = 12  # mannequin tessellation

    def __post_init__(self) -> None:
        if self.up_axis not in UP_AXES:
            raise InputError(f"up_axis must be one of {', '.join(UP_AXES)}; got {self.up_axis!r}")
        if self.units not in UNITS:
            raise InputError(f"units must be one of {', '.join(UNITS)}; got {self.units!r}")
        if self.fps is not None and not (float(self.fps) > 0 and float(self.fps) < 1000):
            raise InputError(
                f"fps must be a positive frame rate (e.g. 24, 30, 60) or None for native; got {self.fps}"
            )
        if self.naming not in NAMINGS:
            raise InputError(f"naming must be one of {', '.join(NAMINGS)}; got {self.naming!r}")
        if self.root_motion not in ROOT_MOTIONS:
            raise InputError(
                f"root_motion must be one of {', '.join(ROOT_MOTIONS)}; got {self.root_motion!r}"
            )
        if self.rotation_order is not None and str(self.rotation_order).upper() not in EULER_ORDERS:
            raise InputError(
                f"rotation_order must be one of {', '.join(EULER_ORDERS)}; got {self.rotation_order!r}"
            )
        if int(self.segments) < 3:
            raise InputError(f"segments (mannequin tessellation) must be at least 3; got {self.segments}")
        if self.rotation_order is not None:
            object.__setattr__(self, "rotation_order", str(self.rotation_order).upper())

    @property
    def bvh_order(self) -> str:
        """The BVH rotation order written: the one asked, else ZXY for Y up and YXZ for Z up.

        YXZ about Z up is ZXY about Y up (the turn about the up axis first, then the side axis, then the
        third), so the two files' curves are the same angles; ZXY about Z up put the body's side axis in the
        middle near 90° for the collars, and Blender's BVH import keyed a walk's left collar 34.6° apart in one
        frame (17.2° with YXZ; a Y-up file, 17.6°: an audit, a walk exported with --target unreal)."""
        if self.rotation_order is not None:
            return self.rotation_order
        return "YXZ" if self.up_axis == "Z" else "ZXY"

    @property
    def scale(self) -> float:
        """Output units per metre."""
        return UNITS[self.units]

    @property
    def meters_per_unit(self) -> float:
        """Metres in one output unit."""
        return 1.0 / UNITS[self.units]


@dataclass(frozen=True)
class Preset:
    target: str
    options: dict[str, Any]
    why: str


PRESETS: dict[str, Preset] = {
    p.target: p
    for p in (
        Preset(
            "blender",
            dict(up_axis="Y", units="m", fps=24.0, naming="smpl", root_motion="hips"),
            "Blender's importers convert Y-up BVH/glTF/USD to its Z-up scene; metres; 24 fps, its default",
        ),
        Preset(
            "maya",
            dict(up_axis="Y", units="cm", fps=30.0, naming="humanik", root_motion="hips"),
            "Maya's default scene is Y up in centimetres at 30 fps; HumanIK names characterise automatically",
        ),
        Preset(
            "unreal",
            dict(up_axis="Z", units="cm", fps=30.0, naming="smpl", root_motion="ground"),
            "Unreal is Z up in centimetres; root motion wants a root joint on the floor under the pelvis",
        ),
        Preset(
            "unity",
            dict(up_axis="Y", units="m", fps=30.0, naming="humanik", root_motion="hips"),
            "Unity is Y up in metres; its Humanoid avatar maps HumanIK/Mixamo names, root motion from hips",
        ),
        Preset(
            "omniverse",
            dict(up_axis="Y", units="cm", fps=30.0, naming="smpl", root_motion="hips"),
            "USD's fallback up axis (Y) and Omniverse's fallback linear unit (centimetres)",
        ),
        Preset(
            "houdini",
            dict(up_axis="Y", units="m", fps=24.0, naming="smpl", root_motion="hips"),
            "Houdini is Y up in metres at 24 fps (KineFX reads UsdSkel, BVH and glTF)",
        ),
    )
}
TARGETS = tuple(PRESETS)

# the file each application imports best (docs/exporters.md, "Which file for which tool"); `pgr2m export --target
# X OUT` with no extension on OUT writes this one
RECOMMENDED_FORMAT: dict[str, str] = {
    "blender": ".glb", "maya": ".fbx", "unreal": ".fbx", "unity": ".fbx", "omniverse": ".usdc", "houdini": ".usdc",
}  # fmt: skip

_OPTION_NAMES = tuple(f.name for f in fields(ExportOptions))


def resolve_options(target: str | None = None, **options: Any) -> ExportOptions:
    """Resolve the options of ``target`` (None: the defaults), overridden by ``options`` (None: not given)."""
    unknown = sorted(set(options) - set(_OPTION_NAMES))
    if unknown:
        raise InputError(f"unknown export option(s) {', '.join(unknown)}; known: {', '.join(_OPTION_NAMES)}")
    base = ExportOptions()
    if target is not None:
        key = str(target).lower()
        if key not in PRESETS:
            raise InputError(f"unknown export target {target!r}; expected one of {', '.join(TARGETS)}")
        base = replace(base, **PRESETS[key].options)
    given = {k: v for k, v in options.items() if v is not None}
    if "fps" in given and given["fps"] in ("native", 0):
        given.pop("fps")
        base = replace(base, fps=None)
    return replace(base, **given)


# T2M (SMPL) joint name → HumanIK / Mixamo name (Mixamo adds the "mixamorig:" prefix)
_HUMANIK = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "Spine",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine1", "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot", "spine3": "Spine2", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "neck": "Neck", "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
    "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand",
    GROUND_ROOT_NAME: "Reference",
}  # fmt: skip


def joint_display_names(names: tuple[str, ...], naming: str) -> tuple[str, ...]:
    """Joint names in the chosen style. Names without a HumanIK equivalent are kept as they are."""
    if naming == "smpl":
        return tuple(names)
    mapped = tuple(_HUMANIK.get(n, n) for n in names)
    if naming == "mixamo":
        return tuple(f"mixamorig:{n}" for n in mapped)
    return mapped


_APPS = {
    "blender": "Blender", "maya": "Maya", "unreal": "Unreal", "unity": "Unity", "omniverse": "Omniverse",
    "houdini": "Houdini",
}  # fmt: skip


def importer_settings(
    target: str | None, fmt: str, units: str, up_axis: str, fps: float, frames: int, root_joint: str = "root"
) -> str:
    """Tell the user in one line how to import a file written for ``target`` (None: any tool).

    Following it, the motion lands at the right size, orientation and speed. ``fmt`` is a format name of
    ``pgr2m.exporters.FORMATS``; the rest are the file's own units, up axis, frame rate and frame count, and
    the joint that carries the root motion (a retargeted character's own: its root above the pelvis).
    The Blender lines for BVH, FBX, glTF and USD are what Blender 5's importers were measured to do
    (tools/blender_interop.py); otherwise the line states the file's facts."""
    span = f"{fps:g} fps, frames 0–{frames - 1}"
    if target == "blender":
        if fmt == "bvh":
            scale = "1.0" if units == "m" else "0.01"
            axes = "Forward -Z, Up Y" if up_axis == "Y" else "Forward Y, Up Z"
            return (
                f"Blender: File > Import > Motion Capture (.bvh) with Scale {scale}, {axes}; tick 'Update Scene "
                f"FPS' (the file is {fps:g} fps); the clip lands on frames 1–{frames}: set the scene's frame "
                f"range to that ('Update Scene Duration' only ever lengthens the scene)"
            )
        if fmt in ("glb", "gltf"):
            return (
                f"Blender: File > Import > glTF 2.0 with the defaults (metres, Y up are converted); with the "
                f"scene at {fps:g} fps every key lands on a whole frame 0–{frames - 1}: set the frame range to "
                f"that (glTF cannot)"
            )
        if fmt == "fbx":
            return (
                f"Blender: File > Import > FBX with the defaults (it sets the scene to the file's {fps:g} fps); the "
                f"clip lands on frames 1–{frames}: set the scene's frame range to that (the importer leaves it)"
            )
        if fmt in ("usd", "usdz"):
            return (
                f"Blender: File > Import > Universal Scene Description with the defaults ('Set Frame Range' "
                f"sets 0–{frames - 1}; {units}, {up_axis} up are converted); the scene must be at {fps:g} fps "
                f"(the importer keeps the scene's rate)"
            )
    size = "metres" if units == "m" else "centimetres"
    facts = f"the file is {size}, {up_axis} up, {span}"
    kind = {"bvh": "BVH", "glb": "glTF", "gltf": "glTF", "usd": "USD", "usdz": "USD", "fbx": "FBX"}.get(fmt, fmt)
    if target == "maya":
        if fmt == "fbx":
            return (f"Maya: set Preferences > Settings > Time to {fps:g} fps and the working units to {size}, then "
                    f"File > Import the .fbx; {facts}")
        if fmt in ("usd", "usdz"):
            return f"Maya: File > Import with the Maya USD plug-in, the scene at {fps:g} fps; {facts}"
        return (f"Maya has no built-in {kind} importer: write .fbx (or .usd, with the Maya USD plug-in) for Maya; "
                f"{facts}")
    if target in ("unreal", "unity") and kind == "BVH":
        return f"{_APPS[target]} has no built-in BVH importer: write .fbx for it; {facts}"
    if target == "unreal":
        return (f"Unreal: Content Browser > Import as a Skeletal Mesh with Import Animations on, the project at "
                f"{fps:g} fps; with the ground root (the unreal target's) root motion comes from the "
                f"'{root_joint}' joint; {facts}")
    if target == "unity":
        extra = {"glTF": " (glTF needs a glTF package)", "USD": " (USD needs the USD package)"}.get(kind, "")
        return (f"Unity: drop it into Assets{extra}; Model tab: Scale Factor 1, Convert Units on; Rig tab: Animation "
                f"Type Humanoid; {fps:g} fps; {facts}")
    if target == "omniverse" and fmt in ("usd", "usdz"):
        return (f"Omniverse: open or reference it in USD Composer; the stage carries its up axis, metersPerUnit and "
                f"timeCodesPerSecond, nothing to set ({facts})")
    if target == "houdini":
        sop = {"USD": "USD Character Import", "FBX": "FBX Character Import", "glTF": "glTF Character Import"}
        how = f"KineFX {sop[kind]} SOP; " if kind in sop else ""
        return f"Houdini: {how}set the scene to {fps:g} fps; {facts}"
    app = _APPS.get(target or "", "Any tool")
    ones = f" (Blender's BVH and FBX importers put them on 1–{frames})" if kind in ("BVH", "FBX") else ""
    return f"{app}: {facts}{ones}; set the scene to {fps:g} fps before importing"
