"""The pose-code rules as typed tables: 7 measurement kinds, 70 categories, 392 codes (paper Sec. III-B).

Every number here comes from the reference (official code), which read it from the official
PGR²M/CoMo parser. A *kind* says how a value is measured and binned (thresholds in the kind's unit); a
*category* says which joints a kind is applied to; a *code* is one bin of one category. Code id =
``category.code_start + bin``.

Two sets of names exist:

* ours (``Category.name`` + ``Kind.bin_labels``), true of the body in the "body" convention, e.g.
  ``"left elbow: straight"`` or ``"left hand vs right hand sideways: to the left"``;
* the official codebook's (``Category.official_label`` + ``Kind.official_bin_labels``), e.g.
  ``"L-hand vs R-hand relX at the right of"``. Those are kept verbatim for compatibility: categories 31–33
  carry the official names of the wrong rows (official code: 31 measures the knees but is called "L-ankle vs
  neck"), and the relX/relZ bin names are inverted with respect to the body because the official parser turns
  every frame 180° (official code). ``Category.official_label_is_wrong`` marks the three rows.

Joint indices refer to the 27-joint array of :mod:`pgr2m.posecodes.measure` (the 22 HumanML3D joints + 5
derived).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

__all__ = [
    "KindName", "Kind", "AngleKind", "LengthKind", "Category", "KINDS", "CATEGORIES", "NUM_CATEGORIES", "NUM_CODES",
    "JOINTS27", "code_names", "category_names", "official_code_names", "official_category_names",
    "category_of_code", "check_convention",
]


class KindName(str, Enum):  # noqa: UP042 - str() and format() stay as they were (not StrEnum's)
    """The six kinds of pose category."""

    ANGLE = "angle"
    DISTANCE = "distance"
    REL_X = "relX"
    REL_Y = "relY"
    REL_Z = "relZ"
    REL_V = "relV"
    GROUND = "ground"


@dataclass(frozen=True)
class Kind:
    """Describe how one kind of category is measured and binned (the unit-free part).

    :class:`AngleKind` and :class:`LengthKind` give the units.

    A value ``v`` lands in the smallest bin ``i`` with ``v <= thresholds[i]``, else in the last bin
    (right-closed intervals, official code). ``noise`` is the half-width of the official uniform jitter, in the
    value's unit.
    """

    name: KindName
    bin_labels: tuple[str, ...]  # ours, true of the body in the "body" convention
    official_bin_labels: tuple[str, ...]  # utils/codebook.py labels, verbatim
    mirrored_by_turn: bool  # True for relX/relZ: the official 180° turn maps bin b to 2 − b

    @property
    def thresholds(self) -> tuple[float, ...]:
        """Upper bin edges, in the kind's unit (one fewer than the bins)."""
        raise NotImplementedError

    @property
    def noise(self) -> float:
        """Half-width of the official uniform jitter, in the kind's unit."""
        raise NotImplementedError

    @property
    def unit(self) -> str:
        """The unit of values and thresholds ("deg" or "m")."""
        raise NotImplementedError

    @property
    def num_bins(self) -> int:
        """Number of bins: one more than the thresholds."""
        return len(self.thresholds) + 1


@dataclass(frozen=True)
class AngleKind(Kind):
    """A kind measured in degrees (angle, relV)."""

    thresholds_deg: tuple[float, ...]  # ascending; len = number of bins − 1
    jitter_deg: float  # official "random_max_offset" (official code)

    @property
    def thresholds(self) -> tuple[float, ...]:
        """Upper bin edges in degrees."""
        return self.thresholds_deg

    @property
    def noise(self) -> float:
        """Jitter half-width in degrees."""
        return self.jitter_deg

    @property
    def unit(self) -> str:
        """Degrees."""
        return "deg"


@dataclass(frozen=True)
class LengthKind(Kind):
    """A kind measured in metres (distance, relX/relY/relZ, ground)."""

    thresholds_m: tuple[float, ...]  # ascending; len = number of bins − 1
    jitter_m: float  # official "random_max_offset" (official code)

    @property
    def thresholds(self) -> tuple[float, ...]:
        """Upper bin edges in metres."""
        return self.thresholds_m

    @property
    def noise(self) -> float:
        """Jitter half-width in metres."""
        return self.jitter_m

    @property
    def unit(self) -> str:
        """Metres."""
        return "m"


def _angle_labels() -> tuple[str, ...]:
    # bin k < 17 holds (10k, 10k + 10] degrees; bin 17 is (170, 180] = "straight" (official code)
    return tuple(f"bent {10 * k}-{10 * k + 10} deg" for k in range(17)) + ("straight",)


def _distance_labels() -> tuple[str, ...]:
    # bin k < 9 holds (0.1k, 0.1k + 0.1] m, bin 9 holds > 0.9 m (official code)
    return tuple(f"{k / 10:.1f}-{(k + 1) / 10:.1f} m" for k in range(9)) + ("over 0.9 m",)


_REL_THR_M = (-0.15, 0.15)  # PoseScript's relative-position thresholds, kept by CoMo/PGR²M (official code)

KINDS: dict[KindName, Kind] = {
    k.name: k
    for k in (
        AngleKind(KindName.ANGLE, _angle_labels(), tuple(str(i) for i in range(18)), False,
                  thresholds_deg=tuple(float(10 * i) for i in range(1, 18)), jitter_deg=5.0),
        LengthKind(KindName.DISTANCE, _distance_labels(), tuple(str(i) for i in range(10)), False,
                   thresholds_m=tuple(i / 10 for i in range(1, 10)), jitter_m=0.05),
        # relX: v = x_A − x_B; the body's left is +X (first frame): v <= −0.15 m means A is to its right
        LengthKind(KindName.REL_X, ("to the right", "aligned", "to the left"),
                   ("at the right of", "x-ignored", "at the left of"), True,
                   thresholds_m=_REL_THR_M, jitter_m=0.05),
        LengthKind(KindName.REL_Y, ("below", "level", "above"), ("below", "y-ignored", "above"), False,
                   thresholds_m=_REL_THR_M, jitter_m=0.05),
        # relZ: v = z_A − z_B; the body faces +Z (first frame), so v > 0.15 m means A is in front of B
        LengthKind(KindName.REL_Z, ("behind", "aligned", "in front"), ("behind", "z-ignored", "in front of"), True,
                   thresholds_m=_REL_THR_M, jitter_m=0.05),
        # relV: unsigned angle between the segment and the vertical axis, 0–90 degrees (official code)
        AngleKind(KindName.REL_V, ("vertical", "oblique", "horizontal"), ("vertical", "ignored", "horizontal"),
                  False, thresholds_deg=(10.0, 80.0), jitter_deg=5.0),
        # ground: height above the lowest of the 27 joints of the same frame (official code)
        LengthKind(KindName.GROUND, ("on the ground", "off the ground"), ("on the ground", "ground-ignored"),
                   False, thresholds_m=(0.10,), jitter_m=0.05),
    )
}

# The 27-joint array: HumanML3D's 22 joints, then the derived ones (official code).
JOINTS27: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_middle2", "right_middle2", "left_hand", "right_hand", "torso",
)


@dataclass(frozen=True)
class Category:
    """One row of official code: a kind applied to a joint set.

    ``joints``: angle (a, b, c) with the vertex b; distance/relX/relY/relZ (A, B), value = f(A) − f(B); relV
    (A, B), the segment A→B; ground (J,). ``name`` is ours (unique); ``official_label`` the codebook's (not
    unique across kinds, wrong for 31–33).
    """

    index: int
    kind: KindName
    joints: tuple[int, ...]
    name: str
    official_label: str
    code_start: int
    official_label_is_wrong: bool = False

    @property
    def spec(self) -> Kind:
        """The kind's measuring and binning rules."""
        return KINDS[self.kind]

    @property
    def num_bins(self) -> int:
        """Number of bins (codes) of this category."""
        return KINDS[self.kind].num_bins

    @property
    def code_ids(self) -> range:
        """The category's code ids among the P = 392 codes."""
        return range(self.code_start, self.code_start + self.num_bins)

    def label(self, bin_index: int, convention: str = "body") -> str:
        """Our label of ``bin_index``; in the official convention relX/relZ bin b means body bin 2 − b."""
        labels = self.spec.bin_labels
        if convention == "official" and self.spec.mirrored_by_turn:
            return labels[self.num_bins - 1 - bin_index]
        return labels[bin_index]


# joint short names for our category names
_J = {i: n.replace("_", " ") for i, n in enumerate(JOINTS27)}
_J[10], _J[11] = "left foot", "right foot"  # toe base (joints 10/11)
_OFF = {  # codebook abbreviations
    0: "pelvis", 1: "L-hip", 2: "R-hip", 4: "L-knee", 5: "R-knee", 7: "L-ankle", 8: "R-ankle", 10: "L-foot",
    11: "R-foot", 12: "neck", 16: "L-shoulder", 17: "R-shoulder", 18: "L-elbow", 19: "R-elbow", 20: "L-wrist",
    21: "R-wrist", 24: "L-hand", 25: "R-hand", 26: "torso",
}

# (kind, joints) in the official (measured) order of official code
_ROWS: tuple[tuple[KindName, tuple[int, ...]], ...] = (
    *((KindName.ANGLE, j) for j in ((1, 4, 7), (2, 5, 8), (16, 18, 20), (17, 19, 21))),
    *((KindName.DISTANCE, j) for j in (
        (18, 19), (24, 25), (4, 5), (10, 11), (24, 16), (24, 17), (25, 17), (25, 16), (24, 19), (25, 18),
        (24, 4), (24, 5), (25, 5), (25, 4), (24, 10), (24, 11), (25, 11), (25, 10))),
    *((KindName.REL_X, j) for j in ((24, 25), (12, 0), (24, 16), (25, 17), (10, 1), (11, 2))),
    *((KindName.REL_Y, j) for j in (
        (16, 17), (18, 19), (24, 25), (4, 5), (7, 12), (8, 12), (1, 4), (2, 5), (24, 16), (25, 17), (10, 1),
        (11, 2), (20, 12), (21, 12), (24, 1), (25, 2))),
    *((KindName.REL_Z, j) for j in (
        (16, 17), (18, 19), (24, 25), (4, 5), (12, 0), (24, 26), (25, 26), (10, 26), (11, 26))),
    *((KindName.REL_V, j) for j in (
        (1, 4), (2, 5), (4, 7), (5, 8), (16, 18), (17, 19), (18, 20), (19, 21), (0, 16), (0, 17), (0, 12),
        (24, 25), (10, 11))),
    *((KindName.GROUND, (j,)) for j in (4, 5, 10, 11)),
)

# official codebook labels of categories 31, 32, 33 (they belong to the rows 32, 33, 31: official code)
_WRONG_OFFICIAL = {31: "L-ankle vs neck", 32: "R-ankle vs neck", 33: "L-knee vs R-knee"}

# PoseScript's body-part names for the relV segments (official code, in parentheses)
_SEGMENTS = {
    (1, 4): "left thigh", (2, 5): "right thigh", (4, 7): "left shin", (5, 8): "right shin",
    (16, 18): "left upper arm", (17, 19): "right upper arm",
    (18, 20): "left forearm", (19, 21): "right forearm",
    (0, 16): "left back diagonal (pelvis to left shoulder)",
    (0, 17): "right back diagonal (pelvis to right shoulder)",
    (0, 12): "torso (pelvis to neck)", (24, 25): "hand-to-hand line", (10, 11): "foot-to-foot line",
}

_AXIS_WORD = {KindName.REL_X: "sideways", KindName.REL_Y: "height", KindName.REL_Z: "depth"}


def _name(kind: KindName, joints: tuple[int, ...]) -> str:
    if kind is KindName.ANGLE:
        return _J[joints[1]]
    if kind is KindName.DISTANCE:
        return f"{_J[joints[0]]} to {_J[joints[1]]} distance"
    if kind in _AXIS_WORD:
        return f"{_J[joints[0]]} vs {_J[joints[1]]} {_AXIS_WORD[kind]}"
    if kind is KindName.REL_V:
        return f"{_SEGMENTS[joints]} orientation"
    return f"{_J[joints[0]]} ground contact"


def _official(kind: KindName, joints: tuple[int, ...]) -> str:
    if kind is KindName.ANGLE:
        return _OFF[joints[1]]
    if kind is KindName.GROUND:
        return _OFF[joints[0]]
    return f"{_OFF[joints[0]]} vs {_OFF[joints[1]]}"


def _build() -> tuple[Category, ...]:
    cats, start = [], 0
    for i, (kind, joints) in enumerate(_ROWS):
        wrong = i in _WRONG_OFFICIAL
        label = _WRONG_OFFICIAL.get(i, _official(kind, joints))
        cats.append(Category(i, kind, joints, _name(kind, joints), label, start, wrong))
        start += KINDS[kind].num_bins
    return tuple(cats)


CATEGORIES: tuple[Category, ...] = _build()
NUM_CATEGORIES: int = len(CATEGORIES)  # C = 70
NUM_CODES: int = sum(c.num_bins for c in CATEGORIES)  # P = 392
assert NUM_CATEGORIES == 70 and NUM_CODES == 392
assert len({c.name for c in CATEGORIES}) == NUM_CATEGORIES

_CONVENTIONS = ("body", "official")


def check_convention(convention: str) -> str:
    """Return ``convention`` if it is "body" or "official"; an InputError otherwise."""
    if convention not in _CONVENTIONS:
        from pgr2m.errors import InputError

        raise InputError(f"unknown pose-code convention {convention!r}; "
                         f"expected one of {', '.join(_CONVENTIONS)}")
    return convention


def category_names() -> list[str]:
    """Our 70 category names, in category order (e.g. "left elbow", "left hand to right hand distance")."""
    return [c.name for c in CATEGORIES]


def code_names(convention: str = "body") -> list[str]:
    """Name the 392 codes "<category>: <bin label>", in code-id order, true of the body.

    With ``convention="official"`` the names describe what each official code id means for the body: relX/relZ
    codes of bin b get the label of body bin 2 − b.
    """
    check_convention(convention)
    return [f"{c.name}: {c.label(b, convention)}" for c in CATEGORIES for b in range(c.num_bins)]


def official_category_names(fixed: bool = False) -> list[str]:
    """Return the codebook's 70 category labels; ``fixed=True`` corrects 31–33 to the joints they measure."""
    return [_official(c.kind, c.joints) if fixed else c.official_label for c in CATEGORIES]


def official_code_names(full: bool = True, fixed: bool = False) -> list[str]:
    """Return the codebook's 392 names: "<label> <kind> <bin>" (e.g. "L-knee angle 0") or short "<label> <bin>".

    Verbatim by default (relX/relZ bin names relative to the turned frame, 31–33 mislabelled); ``fixed=True``
    corrects only the 31–33 category labels.
    """
    labels = official_category_names(fixed)
    out = []
    for c in CATEGORIES:
        for b in range(c.num_bins):
            mid = f" {c.kind.value}" if full else ""
            out.append(f"{labels[c.index]}{mid} {c.spec.official_bin_labels[b]}")
    return out


def category_of_code(code_id: int) -> int:
    """Return the category index of a code id 0..391."""
    if not 0 <= code_id < NUM_CODES:
        raise IndexError(f"code id {code_id} is out of range 0..{NUM_CODES - 1}")
    return next(c.index for c in CATEGORIES if code_id < c.code_start + c.num_bins)
