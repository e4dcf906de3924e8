"""Captions for labelled mocap clips, written in HumanML3D's text format.

A HumanML3D text line is ``caption#tokens#start#end``: ``tokens`` are ``word/POS`` pairs (lemmatised, Universal
POS tags) and ``start``/``end`` in seconds (0.0 for the whole clip). The Bandai Namco clips carry a content label
(walk, wave-right-hand, …) and a style label (tired, happy, …); :func:`bandai_namco_captions` turns them into
several natural phrasings. Each template word carries its own lemma and tag, so the tokens are exact without a
tagger. Left and right in the words are the performer's own (the body's left is +X in the canonical frame).

``mirror_caption`` swaps left and right words, for HumanML3D-style mirror augmentation; ``without_forward`` leaves
out the words "forward" and "ahead" (people write a forward walk as "walks", which no Bandai Namco caption does);
``caption_label`` names a caption's (content, style) and ``without_style`` gives the plain wordings of its content
(people write "a person walks to the left" for a left walk of any style).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cache

__all__ = ["Caption", "bandai_namco_captions", "format_text_line", "parse_text_line", "mirror_caption",
           "without_forward", "caption_label", "without_style", "BANDAI_NAMCO_CONTENTS", "BANDAI_NAMCO_STYLES"]


@dataclass(frozen=True)
class Caption:
    """One HumanML3D caption line: the text, its "word/POS" tokens and the span it describes (0, 0: the clip)."""

    text: str
    tokens: tuple[str, ...]  # "word/POS"
    start_s: float = 0.0
    end_s: float = 0.0


# Each phrase is a list of "surface|lemma|POS" words; "{S}" is replaced by the subject.
# Contents of datasets 1 and 2 (README of the data); unknown hands are not guessed.
BANDAI_NAMCO_CONTENTS: dict[str, tuple[str, ...]] = {
    "walk": ("walks forward", "is walking ahead", "takes a walk forward"),
    "run": ("runs forward", "is running ahead", "jogs forward"),
    "dash": ("dashes forward", "sprints ahead", "runs forward at full speed"),
    "walk-back": ("walks backward", "steps backward", "is walking backwards"),
    "walk-left": ("walks to the left", "walks toward the left", "moves to the left while walking"),
    "walk-right": ("walks to the right", "walks toward the right", "moves to the right while walking"),
    "walk-turn-left": ("walks and turns left", "walks forward then turns to the left", "walks in a left turn"),
    "walk-turn-right": ("walks and turns right", "walks forward then turns to the right", "walks in a right turn"),
    "bow": ("bows", "bows forward politely", "takes a bow"),
    "bye": ("waves goodbye", "says goodbye with a wave", "waves a hand to say bye"),
    "byebye": ("waves bye bye", "waves goodbye over and over", "says bye bye with a wave"),
    "guide": ("gestures to guide someone", "shows someone the way with a hand", "points the way for someone"),
    "respond": ("responds with a gesture", "answers with a nod and a gesture", "reacts to someone"),
    "call": ("calls someone over", "beckons someone to come", "calls out to someone"),
    "punch": ("throws a punch", "punches forward", "strikes with a fist"),
    "kick": ("kicks", "kicks forward with a leg", "does a kick"),
    "slash": ("slashes with a sword", "swings a blade", "makes a slashing attack"),
    "dance-long": ("dances", "performs a long dance", "dances energetically"),
    "dance-short": ("dances briefly", "performs a short dance", "does a quick dance"),
    "wave-both-hands": ("waves both hands", "waves with both arms", "waves both of the hands"),
    "wave-left-hand": ("waves the left hand", "waves with the left arm", "waves the left hand in the air"),
    "wave-right-hand": ("waves the right hand", "waves with the right arm", "waves the right hand in the air"),
    "raise-up-both-hands": ("raises both hands", "lifts both arms up", "puts both hands up"),
    "raise-up-left-hand": ("raises the left hand", "lifts the left arm up", "puts the left hand up"),
    "raise-up-right-hand": ("raises the right hand", "lifts the right arm up", "puts the right hand up"),
}

BANDAI_NAMCO_STYLES: dict[str, tuple[str, ...]] = {
    "normal": ("", "", "normally"),
    "happy": ("happily", "in a happy way", "cheerfully"),
    "sad": ("sadly", "in a sad way", "looking sad"),
    "angry": ("angrily", "in an angry way", "looking angry"),
    "proud": ("proudly", "in a proud way", "looking proud"),
    "not-confident": ("timidly", "without confidence", "looking unsure"),
    "masculinity": ("in a masculine way", "in a manly way", "with a masculine style"),
    "masculine": ("in a masculine way", "in a manly way", "with a masculine style"),
    "feminine": ("in a feminine way", "gracefully", "with a feminine style"),
    "childish": ("like a child", "in a childish way", "playfully"),
    "old": ("like an old person", "slowly like an elderly person", "with an aged posture"),
    "elderly": ("like an elderly person", "slowly like an old person", "with an aged posture"),
    "tired": ("looking tired", "wearily", "in a tired way"),
    "exhausted": ("looking exhausted", "wearily", "as if exhausted"),
    "active": ("energetically", "actively", "with a lot of energy"),
    "youthful": ("in a youthful way", "energetically like a young person", "with youthful energy"),
    "musical": ("like in a musical", "theatrically", "in a musical style"),
    "giant": ("like a giant", "with heavy giant steps", "in a heavy lumbering way"),
    "chimpira": ("like a street thug", "in a thuggish way", "with a swaggering attitude"),
}

_SUBJECTS = ("a person", "someone", "a man", "the person")

# lemma and Universal POS tag of the words that templates use; anything else is tagged NOUN with itself as lemma
_LEXICON: dict[str, tuple[str, str]] = {
    "a": ("a", "DET"), "an": ("a", "DET"), "the": ("the", "DET"), "person": ("person", "NOUN"),
    "someone": ("someone", "PRON"), "man": ("man", "NOUN"), "is": ("be", "AUX"), "of": ("of", "ADP"),
    "to": ("to", "ADP"), "toward": ("toward", "ADP"), "with": ("with", "ADP"), "in": ("in", "ADP"),
    "like": ("like", "ADP"), "at": ("at", "ADP"), "for": ("for", "ADP"), "as": ("as", "ADP"),
    "if": ("if", "SCONJ"), "while": ("while", "SCONJ"), "then": ("then", "ADV"), "and": ("and", "CCONJ"),
    "without": ("without", "ADP"), "over": ("over", "ADP"), "up": ("up", "ADP"), "forward": ("forward", "ADV"),
    "ahead": ("ahead", "ADV"), "backward": ("backward", "ADV"), "backwards": ("backwards", "ADV"),
    "left": ("left", "ADJ"), "right": ("right", "ADJ"), "both": ("both", "DET"), "hand": ("hand", "NOUN"),
    "hands": ("hand", "NOUN"), "arm": ("arm", "NOUN"), "arms": ("arm", "NOUN"), "leg": ("leg", "NOUN"),
    "air": ("air", "NOUN"), "way": ("way", "NOUN"), "style": ("style", "NOUN"), "bye": ("bye", "INTJ"),
    "goodbye": ("goodbye", "INTJ"), "wave": ("wave", "NOUN"), "full": ("full", "ADJ"), "speed": ("speed", "NOUN"),
    "turn": ("turn", "NOUN"), "walk": ("walk", "NOUN"), "punch": ("punch", "NOUN"), "kick": ("kick", "NOUN"),
    "bow": ("bow", "NOUN"), "fist": ("fist", "NOUN"), "sword": ("sword", "NOUN"), "blade": ("blade", "NOUN"),
    "gesture": ("gesture", "NOUN"), "nod": ("nod", "NOUN"), "dance": ("dance", "NOUN"), "child": ("child", "NOUN"),
    "steps": ("step", "NOUN"), "posture": ("posture", "NOUN"), "energy": ("energy", "NOUN"),
    "lot": ("lot", "NOUN"), "attitude": ("attitude", "NOUN"), "attack": ("attack", "NOUN"),
    "confidence": ("confidence", "NOUN"), "giant": ("giant", "NOUN"), "thug": ("thug", "NOUN"),
    "street": ("street", "NOUN"), "musical": ("musical", "NOUN"), "quick": ("quick", "ADJ"), "short": ("short", "ADJ"),
    "long": ("long", "ADJ"), "slashing": ("slashing", "ADJ"), "happy": ("happy", "ADJ"), "sad": ("sad", "ADJ"),
    "angry": ("angry", "ADJ"), "proud": ("proud", "ADJ"), "unsure": ("unsure", "ADJ"), "tired": ("tired", "ADJ"),
    "exhausted": ("exhausted", "ADJ"), "old": ("old", "ADJ"), "elderly": ("elderly", "ADJ"),
    "aged": ("aged", "ADJ"), "young": ("young", "ADJ"), "masculine": ("masculine", "ADJ"),
    "manly": ("manly", "ADJ"), "feminine": ("feminine", "ADJ"), "childish": ("childish", "ADJ"),
    "youthful": ("youthful", "ADJ"), "heavy": ("heavy", "ADJ"), "lumbering": ("lumbering", "ADJ"),
    "thuggish": ("thuggish", "ADJ"), "swaggering": ("swaggering", "ADJ"), "slowly": ("slowly", "ADV"),
}
_VERBS = {
    "walks": "walk", "walking": "walk", "takes": "take", "runs": "run", "running": "run", "jogs": "jog",
    "dashes": "dash", "sprints": "sprint", "steps": "step", "moves": "move", "turns": "turn", "bows": "bow",
    "waves": "wave", "says": "say", "gestures": "gesture", "guide": "guide", "shows": "show", "points": "point",
    "responds": "respond", "answers": "answer", "reacts": "react", "calls": "call", "beckons": "beckon",
    "come": "come", "throws": "throw", "punches": "punch", "strikes": "strike", "kicks": "kick", "does": "do",
    "slashes": "slash", "swings": "swing", "makes": "make", "dances": "dance", "performs": "perform",
    "raises": "raise", "lifts": "lift", "puts": "put", "looking": "look",
}
_ADVERB = re.compile(r"^[a-z]+ly$")


def _tokens(sentence: str) -> tuple[str, ...]:
    out = []
    for word in re.findall(r"[a-z]+", sentence.lower()):
        if word in _VERBS:
            out.append(f"{_VERBS[word]}/VERB")
        elif word in _LEXICON:
            lemma, pos = _LEXICON[word]
            out.append(f"{lemma}/{pos}")
        elif _ADVERB.match(word):
            out.append(f"{word}/ADV")
        else:
            out.append(f"{word}/NOUN")
    return tuple(out)


def _caption(text: str, start_s: float = 0.0, end_s: float = 0.0) -> Caption:
    return Caption(text, _tokens(text), start_s, end_s)


# the style words that lead the last phrasing, where they are not the style's first adverb
_LEADS = {"normal": "calmly", "masculinity": "in a masculine way"}


def bandai_namco_captions(content: str, style: str) -> list[Caption]:
    """Three or more phrasings of a (content, style) pair, e.g. ("wave-right-hand", "tired")."""
    if content not in BANDAI_NAMCO_CONTENTS:
        raise KeyError(f"unknown Bandai Namco content {content!r}; known: {', '.join(BANDAI_NAMCO_CONTENTS)}")
    if style not in BANDAI_NAMCO_STYLES:
        raise KeyError(f"unknown Bandai Namco style {style!r}; known: {', '.join(BANDAI_NAMCO_STYLES)}")
    verbs = BANDAI_NAMCO_CONTENTS[content]
    styles = BANDAI_NAMCO_STYLES[style]
    out = []
    for k, verb in enumerate(verbs):
        subject = _SUBJECTS[k % len(_SUBJECTS)]
        adv = styles[k % len(styles)]
        out.append(_caption(" ".join(p for p in (subject, verb, adv) if p)))
    # one more with the style first, as people also write
    lead = _LEADS.get(style, styles[0])
    out.append(_caption(f"{lead}, {_SUBJECTS[3]} {verbs[0]}" if lead else f"{_SUBJECTS[3]} {verbs[0]}"))
    return out


def format_text_line(c: Caption) -> str:
    """Write a caption as a HumanML3D ``texts/*.txt`` line: ``text#tokens#start#end``."""
    return f"{c.text}#{' '.join(c.tokens)}#{c.start_s:.1f}#{c.end_s:.1f}"


def parse_text_line(line: str, source: str = "") -> Caption:
    """Read a HumanML3D ``texts/*.txt`` line; an InputError names ``source`` when it is malformed."""
    parts = line.rstrip("\n").split("#")
    if len(parts) != 4:
        raise ValueError(f"{source}: a text line must be 'caption#tokens#start#end'; got {line.strip()!r}")
    text, tokens, start, end = parts
    try:
        s, e = float(start) if start else 0.0, float(end) if end else 0.0
    except ValueError:
        raise ValueError(f"{source}: start/end must be numbers in {line.strip()!r}") from None
    s = 0.0 if s != s else s  # HumanML3D writes nan for whole clips in a few files
    e = 0.0 if e != e else e
    return Caption(text.strip(), tuple(tokens.split()), s, e)


_SWAP = {"left": "right", "right": "left", "Left": "Right", "Right": "Left", "clockwise": "counterclockwise",
         "counterclockwise": "clockwise"}


def mirror_caption(c: Caption) -> Caption:
    """Swap left and right (HumanML3D's mirror augmentation of texts)."""
    def swap(s: str) -> str:
        return re.sub(r"\b(left|right|Left|Right|clockwise|counterclockwise)\b", lambda m: _SWAP[m.group(1)], s)

    return Caption(swap(c.text), tuple(swap(t) for t in c.tokens), c.start_s, c.end_s)


_FORWARD = re.compile(r"\s*\b(?:forward|forwards|ahead)\b", re.I)
_FORWARD_WORDS = frozenset({"forward", "forwards", "ahead"})


def without_forward(c: Caption) -> Caption | None:
    """Return the caption with the words "forward", "forwards" and "ahead" left out, or None when it has none.

    "a person walks forward like an elderly person" → "a person walks like an elderly person"; the tokens lose
    the same words."""
    text, n = _FORWARD.subn("", c.text)
    if not n:
        return None
    tokens = tuple(t for t in c.tokens if t.split("/")[0].lower() not in _FORWARD_WORDS)
    return Caption(re.sub(r"\s+,", ",", text).strip(), tokens, c.start_s, c.end_s)


@cache
def _label_table() -> dict[str, tuple[str, str]]:
    """Caption text (lower case) → (action, style) for every Bandai Namco caption, and its mirror."""
    table: dict[str, tuple[str, str]] = {}
    for content in BANDAI_NAMCO_CONTENTS:
        for style in BANDAI_NAMCO_STYLES:
            for cap in bandai_namco_captions(content, style):
                table.setdefault(cap.text.lower(), (content, style))
    for content in BANDAI_NAMCO_CONTENTS:           # mirrors: "waves the left hand" ↔ the right-hand action
        for style in BANDAI_NAMCO_STYLES:
            for cap in bandai_namco_captions(content, style):
                m = mirror_caption(cap).text.lower()
                if m not in table:
                    swapped = content.replace("left", "\0").replace("right", "left").replace("\0", "right")
                    table[m] = (swapped if swapped in BANDAI_NAMCO_CONTENTS else content, style)
    return table


def caption_label(text: str) -> tuple[str, str] | None:
    """Label a Bandai Namco caption with its (action, style), or None for a caption of another kind."""
    return _label_table().get(text.strip().lower())


def without_style(text: str) -> tuple[Caption, ...] | None:
    """Return the plain wordings of a styled Bandai Namco caption's content, or None.

    "a person walks to the left energetically" → "a person walks to the left", "someone walks toward the left":
    the normal style's wordings that carry no style word (not "… while walking normally", "calmly, …", which
    stay the normal style's own); None for a caption of the normal style or not from the tables. Mirrored
    captions map to their mirrored content (their label)."""
    label = caption_label(text)
    if label is None or label[1] == "normal":
        return None
    return _plain_wordings(label[0]) or None


@cache
def _plain_wordings(content: str) -> tuple[Caption, ...]:
    """Return the normal style's phrasings of ``content`` without any of its style words ("normally", "calmly")."""
    style_words = set(" ".join(BANDAI_NAMCO_STYLES["normal"]).split()) | set(_LEADS["normal"].split())
    return tuple(c for c in bandai_namco_captions(content, "normal")
                 if not style_words & set(re.findall(r"[a-z]+", c.text.lower())))
