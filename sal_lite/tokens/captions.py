"""Captions and training regions for LiteCLIP (docs/design.md §5: LiteCLIP stands in for CLIP's
web data; paper §3.2 uses CLIP, Radford et al. 2021).

A training pair is a crop of one ground-truth region of a synthetic photo (a thing
instance, an out-of-vocabulary object, or a connected component of a stuff class) and a
caption sampled from caption templates x synonyms (+ a colour word when the world
records one). Synonyms are the paper's prompt lists (Table E.1) minus the dataset jargon
``other-vehicle`` / ``other-ground`` (words no web caption uses, which is exactly why the
paper calls these class names ambiguous prompts, App. A.3), object names the world gives
(``bus``, ``tram``, ``trash bin`` ...) and their synonyms. Sometimes the caption names the
super-class (``vehicle`` ...) or is the broad word ``other``, as web text sometimes does.
"""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from ..data.labels import CLASS_NAMES, LEARNING_MAP, STUFF_IDS
from .vocab import (BACKGROUND_PROMPT, NUSCENES, OOV_NAMES, SEMANTIC_KITTI,
                            SUPER_CLASS_MEMBERS, SUPER_CLASSES, TEMPLATES)
from .crops import record_from_mask

#: caption grammar of the training data: the prompt templates plus web-like forms
CAPTION_TEMPLATES: tuple[str, ...] = TEMPLATES + (
    "{}", "a {}", "the {}", "a picture of a {}.", "a {} on the street.", "a {} next to the road.",
    "street scene with a {}.", "an image of the {}.")

#: colour words a caption may carry (when the world records an object's colour)
COLOURS: tuple[str, ...] = ("red", "blue", "green", "white", "black", "grey", "yellow",
                            "orange", "brown", "silver")

#: names the world may give objects -> caption nouns (synonyms; OOV objects included)
NAME_SYNONYMS: dict[str, tuple[str, ...]] = {
    "trash bin": ("trash bin", "trash can", "garbage bin"),
    "fire hydrant": ("fire hydrant", "hydrant"),
    "traffic cone": ("traffic cone", "cone"),
    "bench": ("bench", "park bench"),
    "tram": ("tram", "streetcar"),
    "streetcar": ("tram", "streetcar"),
    "mailbox": ("mailbox", "letter box"),
    "bus": ("bus",), "trailer": ("trailer",), "caravan": ("caravan",), "train": ("train",),
}

P_SUPER = 0.10   # probability that a caption names the super-class instead
P_OTHER = 0.03   # probability that a caption is the broad background word "other"
P_COLOUR = 0.5   # probability that a known colour is put in the caption
JARGON = ("other-vehicle", "other-ground")

_SUPER_OF = {c: s for s, members in SUPER_CLASS_MEMBERS.items() for c in members}


def caption_nouns(name: str) -> tuple[str, ...]:
    """Caption nouns for an object called ``name`` (a SemanticKITTI class or a world name)."""
    if name in NAME_SYNONYMS:
        return NAME_SYNONYMS[name]
    if name in SEMANTIC_KITTI:
        return tuple(p for p in SEMANTIC_KITTI[name] if p not in JARGON)
    return (name,)


def sample_caption(name: str, klass: str | None, rng: np.random.Generator,
                   colour: str | None = None) -> str:
    """One caption for a region named ``name`` of SemanticKITTI class ``klass`` (or None)."""
    u = rng.random()
    if u < P_OTHER:
        return BACKGROUND_PROMPT
    if klass in _SUPER_OF and u < P_OTHER + P_SUPER:
        noun = _SUPER_OF[klass]
    else:
        nouns = caption_nouns(name)
        noun = nouns[rng.integers(len(nouns))]
    if colour and rng.random() < P_COLOUR:
        noun = f"{colour} {noun}"
    template = CAPTION_TEMPLATES[rng.integers(len(CAPTION_TEMPLATES))]
    return template.format(noun)


def vocabulary_words() -> list[str]:
    """Every word LiteCLIP knows: prompt tables, OOV names, templates, captions, colours."""
    from .liteclip import split_words
    phrases = [p for v in (SEMANTIC_KITTI, NUSCENES, SUPER_CLASSES) for c, ps in v.items()
               for p in (c,) + tuple(ps)]
    phrases += list(OOV_NAMES) + [s for ss in NAME_SYNONYMS.values() for s in ss]
    phrases += list(CAPTION_TEMPLATES) + list(COLOURS) + [BACKGROUND_PROMPT]
    return sorted({w for p in phrases for w in split_words(p)})


def colour_word(pixels: np.ndarray) -> str | None:
    """Colour word of (K, 3) uint8 RGB pixels (median colour, HSV bins), None if unclear."""
    med = np.median(pixels.reshape(-1, 3), axis=0).astype(np.uint8)[None, None]
    h, s, v = cv2.cvtColor(med, cv2.COLOR_RGB2HSV_FULL)[0, 0].astype(float) * [360 / 255, 1 / 255, 1 / 255]
    if v < 0.18:
        return "black"
    if s < 0.2:
        return "white" if v > 0.75 else "grey"
    bins = [(15, "red"), (40, "brown" if v < 0.55 else "orange"), (70, "yellow"), (170, "green"),
            (260, "blue"), (330, None), (361, "red")]
    return next(name for hi, name in bins if h < hi)


def gt_regions(sem: np.ndarray, inst: np.ndarray, instances: dict, min_area: int = 200,
               image: np.ndarray | None = None) -> list[tuple[dict, str, str | None, str | None]]:
    """Ground-truth regions of one image: [(SAM record, name, class or None, colour or None)].

    sem, inst: (H, W) integer maps of original SemanticKITTI label ids / instance ids
    (0 = none); instances: instance id -> {"name", "label", optional "colour"}. Things and
    named objects are instances; stuff regions are connected components of one stuff class
    (8-connectivity). Regions under ``min_area`` pixels are skipped. With ``image`` (H, W, 3)
    uint8, an instance without a recorded colour gets :func:`colour_word` of its pixels.
    """
    if sem.shape != inst.shape or sem.ndim != 2:
        raise ValueError(f"sem {sem.shape} and inst {inst.shape} must be equal (H, W) maps")
    out = _instance_regions(inst, instances, min_area, image)
    learn = np.vectorize(lambda v: LEARNING_MAP.get(int(v), 0), otypes=[np.int64])
    lsem = learn(np.arange(int(sem.max()) + 1))[sem]                     # (H, W) learning ids
    for lid in STUFF_IDS:
        n, comp = cv2.connectedComponents((lsem == lid).astype(np.uint8), connectivity=8)
        for k in range(1, n):
            seg = comp == k
            if seg.sum() >= min_area:
                out.append((record_from_mask(seg), CLASS_NAMES[lid - 1], CLASS_NAMES[lid - 1], None))
    return out


def _instance_regions(inst: np.ndarray, instances: dict, min_area: int, image) -> list:
    out = []
    for iid in np.unique(inst[inst > 0]):
        meta = instances.get(int(iid)) or instances.get(str(int(iid)))
        seg = inst == iid
        if meta is None or seg.sum() < min_area:
            continue
        lid = LEARNING_MAP.get(int(meta["label"]), 0)
        klass = CLASS_NAMES[lid - 1] if lid and lid not in STUFF_IDS else None
        name = str(meta.get("name") or klass or "")
        if klass is None and name not in NAME_SYNONYMS:
            continue                          # a stuff-labelled or unnamed instance
        colour = meta.get("colour") or (colour_word(image[seg]) if image is not None else None)
        out.append((record_from_mask(seg), name, klass, colour))
    return out


def class_of_names(names: Sequence[str]) -> list[str | None]:
    """SemanticKITTI class of each region name (None for out-of-vocabulary objects)."""
    rev = {p: c for c, ps in SEMANTIC_KITTI.items() for p in ps}
    return [n if n in SEMANTIC_KITTI else rev.get(n) for n in names]
