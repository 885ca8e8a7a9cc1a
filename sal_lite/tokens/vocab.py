"""Class vocabularies and prompt templates for zero-shot classification, as data.

Paper App. A.3 ("Text Prompt Engineering") and Table E.1 ("Dataset vocabulary text
prompts"): every class is prompted not only by its name but by a list of prompts
(``car`` -> car, jeep, SUV, van), each wrapped in full-sentence templates following
CLIP (Radford et al. 2021), "which results in text prompts like *a photo of a car*".
A class's score is the best over its prompts (docs/design.md §1). A single-prompt query
gets the extra background prompt ``"other"`` (App. A.3). The six super-classes
(vehicle, human, ground, structure, nature, object) are prompted with the union of
their members' prompts; the lists below are Table E.1's, verbatim (including its
spelling ``gras``).

The paper does not list its templates: it says only that it follows CLIP's prompt
ensembling and gives ``a photo of a {}`` as the example. :data:`TEMPLATES` is a short
CLIP-style street-scene list chosen by this repo (the first entry is the paper's).
"""
from __future__ import annotations

#: SemanticKITTI's 19 classes (learning-id order) -> prompts, paper Table E.1
SEMANTIC_KITTI: dict[str, tuple[str, ...]] = {
    "car": ("car", "jeep", "SUV", "van"),
    "bicycle": ("bicycle", "bike"),
    "motorcycle": ("motorcycle", "moped"),
    "truck": ("truck", "pickup truck"),
    "other-vehicle": ("other-vehicle", "caravan", "trailer", "bus", "tram", "train"),
    "person": ("person", "pedestrian"),
    "bicyclist": ("bicyclist", "bicycle rider"),
    "motorcyclist": ("motorcyclist", "motorcycle rider"),
    "road": ("road", "lane"),
    "parking": ("parking", "parking lot"),
    "sidewalk": ("sidewalk", "curb", "driveway"),
    "other-ground": ("other-ground", "traffic island"),
    "building": ("building", "garage", "wall", "window", "stair"),
    "fence": ("fence", "separator", "small wall", "crash barrier"),
    "vegetation": ("vegetation", "bush", "shrub", "foliage", "treetop"),
    "trunk": ("trunk", "tree trunk"),
    "terrain": ("terrain", "gras", "soil"),
    "pole": ("pole", "lamp post", "traffic-sign pole"),
    "traffic-sign": ("traffic-sign", "traffic-sign mounting"),
}

#: nuScenes' 16 lidarseg classes -> prompts, paper Table E.1
NUSCENES: dict[str, tuple[str, ...]] = {
    "bicycle": ("bicycle", "bike"),
    "bus": ("bus",),
    "car": ("car", "jeep", "SUV", "van"),
    "construction vehicle": ("construction vehicle", "crane", "excavator"),
    "motorcycle": ("motorcycle", "moped"),
    "pedestrian": ("pedestrian", "person"),
    "trailer": ("trailer",),
    "truck": ("truck", "pickup truck"),
    "barrier": ("barrier", "fence", "separator", "small wall", "crash barrier"),
    "traffic cone": ("traffic cone",),
    "driveable surface": ("driveable surface", "road", "service lanes", "bike lanes"),
    "flat surface": ("flat surface", "ground"),
    "sidewalk": ("sidewalk", "curbs", "driveways"),
    "terrain": ("terrain", "gras", "soil"),
    "manmade": ("manmade", "building", "garage", "walls", "windows", "stairs", "bench"),
    "vegetation": ("vegetation", "bush", "shrub", "foliage", "treetop"),
}

#: super-classes -> prompts, paper Table E.1 verbatim (the union of the members' prompts
#: of both datasets plus the super-class name; Table E.1 writes some nuScenes prompts in
#: the singular, "driveable area", "service lane", "bike lane", and leaves out "lane")
SUPER_CLASSES: dict[str, tuple[str, ...]] = {
    "vehicle": ("vehicle", "car", "truck", "bicycle", "motorcycle", "other-vehicle", "jeep",
                "SUV", "van", "bike", "moped", "pickup truck", "caravan", "trailer", "bus",
                "tram", "train", "construction vehicle", "crane", "excavator"),
    "human": ("human", "person", "bicyclist", "motorcyclist", "pedestrian", "bicycle rider",
              "motorcycle rider"),
    "ground": ("ground", "road", "sidewalk", "parking", "other-ground", "driveable area",
               "service lane", "bike lane", "parking lot", "curb", "driveway", "traffic island"),
    "structure": ("structure", "building", "garage", "wall", "window", "stair"),
    "nature": ("nature", "vegetation", "trunk", "terrain", "bush", "shrub", "foliage", "treetop",
               "tree trunk", "gras", "soil"),
    "object": ("object", "fence", "pole", "traffic-sign", "lamp post", "traffic-sign pole",
               "traffic-sign mounting", "separator", "small wall", "crash barrier",
               "traffic cone", "bench"),
}

#: SemanticKITTI class -> super-class (the categories of Behley et al., ICCV 2019, as the
#: paper groups them in Table E.1: fence, pole and traffic-sign are "object")
SUPER_CLASS_MEMBERS: dict[str, tuple[str, ...]] = {
    "vehicle": ("car", "bicycle", "motorcycle", "truck", "other-vehicle"),
    "human": ("person", "bicyclist", "motorcyclist"),
    "ground": ("road", "parking", "sidewalk", "other-ground"),
    "structure": ("building",),
    "nature": ("vegetation", "trunk", "terrain"),
    "object": ("fence", "pole", "traffic-sign"),
}

#: object names outside the SemanticKITTI vocabulary queried in the paper (Fig. 1, Fig. A.9:
#: trash bin, streetcar, tram) plus those placed in the synthetic world
OOV_NAMES: tuple[str, ...] = ("trash bin", "fire hydrant", "traffic cone", "bench", "tram",
                              "streetcar", "mailbox")

#: App. A.3: "all predicted CLIP tokens are prompted with the target text and the word other"
BACKGROUND_PROMPT = "other"

#: full-sentence templates ("{}" = prompt); CLIP-style, the first is the paper's example
TEMPLATES: tuple[str, ...] = (
    "a photo of a {}.",
    "a photo of the {}.",
    "a cropped photo of a {}.",
    "a close-up photo of a {}.",
    "a blurry photo of a {}.",
    "a bright photo of a {}.",
    "a dark photo of a {}.",
    "a photo of a {} in the street.",
)

_VOCABULARIES = {"semantic_kitti": SEMANTIC_KITTI, "nuscenes": NUSCENES, "super": SUPER_CLASSES}


def get_vocabulary(name: str, engineered: bool = True) -> dict[str, tuple[str, ...]]:
    """Class -> prompts of vocabulary ``name`` ("semantic_kitti", "nuscenes", "super").

    ``engineered=False`` gives the vanilla vocabulary: each class prompted by its name only
    (the "without text prompt engineering" rows of paper Table A.2).
    """
    if name not in _VOCABULARIES:
        raise ValueError(f"unknown vocabulary {name!r}; expected one of {sorted(_VOCABULARIES)}")
    vocab = _VOCABULARIES[name]
    return dict(vocab) if engineered else {c: (c,) for c in vocab}


def expand_templates(prompt: str, templates: tuple[str, ...] | None = TEMPLATES) -> list[str]:
    """Wrap one prompt into full sentences: ``"car"`` -> ``["a photo of a car.", ...]``.

    ``templates=None`` or ``()`` returns ``[prompt]`` (no template).
    """
    if not templates:
        return [prompt]
    bad = [t for t in templates if t.count("{}") != 1]
    if bad:
        raise ValueError(f"templates must contain exactly one '{{}}', got {bad}")
    return [t.format(prompt) for t in templates]
