"""SemanticKITTI class tables: original label ids, the 19 learning classes, colours.

Pipeline stage: data (paper §4, docs/design.md §4). Facts from the SemanticKITTI
dataset definition (``semantic-kitti.yaml`` of the semantic-kitti-api; Behley
et al., ICCV 2019): original ids (10 car, 40 road, ...), the ``learning_map``
onto 19 evaluation classes (0 = ignored), its inverse, and the colour map.

Label files store ``uint32`` per point: ``sem = l & 0xFFFF``, ``inst = l >> 16``.
"""
from __future__ import annotations

import numpy as np

#: original SemanticKITTI label id -> name
LABEL_NAMES: dict[int, str] = {
    0: "unlabeled", 1: "outlier", 10: "car", 11: "bicycle", 13: "bus",
    15: "motorcycle", 16: "on-rails", 18: "truck", 20: "other-vehicle",
    30: "person", 31: "bicyclist", 32: "motorcyclist", 40: "road",
    44: "parking", 48: "sidewalk", 49: "other-ground", 50: "building",
    51: "fence", 52: "other-structure", 60: "lane-marking", 70: "vegetation",
    71: "trunk", 72: "terrain", 80: "pole", 81: "traffic-sign",
    99: "other-object", 252: "moving-car", 253: "moving-bicyclist",
    254: "moving-person", 255: "moving-motorcyclist", 256: "moving-on-rails",
    257: "moving-bus", 258: "moving-truck", 259: "moving-other-vehicle",
}

#: original id -> learning id (0 = ignored), as in semantic-kitti.yaml
LEARNING_MAP: dict[int, int] = {
    0: 0, 1: 0, 10: 1, 11: 2, 13: 5, 15: 3, 16: 5, 18: 4, 20: 5, 30: 6,
    31: 7, 32: 8, 40: 9, 44: 10, 48: 11, 49: 12, 50: 13, 51: 14, 52: 0,
    60: 9, 70: 15, 71: 16, 72: 17, 80: 18, 81: 19, 99: 0, 252: 1, 253: 7,
    254: 6, 255: 8, 256: 5, 257: 5, 258: 4, 259: 5,
}

#: learning id -> original id (used when writing prediction files)
LEARNING_MAP_INV: dict[int, int] = {
    0: 0, 1: 10, 2: 11, 3: 15, 4: 18, 5: 20, 6: 30, 7: 31, 8: 32, 9: 40,
    10: 44, 11: 48, 12: 49, 13: 50, 14: 51, 15: 70, 16: 71, 17: 72, 18: 80,
    19: 81,
}

#: the 19 evaluation classes, index = learning id - 1
CLASS_NAMES: tuple[str, ...] = (
    "car", "bicycle", "motorcycle", "truck", "other-vehicle", "person",
    "bicyclist", "motorcyclist", "road", "parking", "sidewalk", "other-ground",
    "building", "fence", "vegetation", "trunk", "terrain", "pole",
    "traffic-sign",
)
NUM_CLASSES = len(CLASS_NAMES)  # 19 (+ 0 = ignored)

#: learning ids of "things" (countable instances) and "stuff"
THING_IDS: tuple[int, ...] = tuple(range(1, 9))
STUFF_IDS: tuple[int, ...] = tuple(range(9, 20))

#: colours in RGB, from semantic-kitti.yaml's BGR color_map (learning id -> RGB)
_BGR = {
    0: (0, 0, 0), 1: (245, 150, 100), 2: (245, 230, 100), 3: (150, 60, 30),
    4: (180, 30, 80), 5: (255, 0, 0), 6: (30, 30, 255), 7: (200, 40, 255),
    8: (90, 30, 150), 9: (255, 0, 255), 10: (255, 150, 255), 11: (75, 0, 75),
    12: (75, 0, 175), 13: (0, 200, 255), 14: (50, 120, 255), 15: (0, 175, 0),
    16: (0, 60, 135), 17: (80, 240, 150), 18: (150, 240, 255), 19: (0, 0, 255),
}
CLASS_COLORS_RGB = np.array([_BGR[i][::-1] for i in range(NUM_CLASSES + 1)], np.uint8)  # (20, 3)

_MAX_ID = 260
_LUT = np.full(_MAX_ID, -1, np.int64)
for _k, _v in LEARNING_MAP.items():
    _LUT[_k] = _v
_INV_LUT = np.array([LEARNING_MAP_INV[i] for i in range(NUM_CLASSES + 1)], np.uint32)


def class_name(learning_id: int) -> str:
    """Name of a learning id (0 -> 'unlabeled')."""
    return "unlabeled" if learning_id == 0 else CLASS_NAMES[learning_id - 1]


def is_thing(learning_id: int) -> bool:
    return learning_id in THING_IDS


def encode_labels(sem: np.ndarray, inst: np.ndarray) -> np.ndarray:
    """Pack semantic (original ids) and instance ids into SemanticKITTI uint32.

    sem, inst: (N,) integer arrays; sem < 2**16, inst < 2**16.
    Returns (N,) uint32 ``(inst << 16) | sem``.
    """
    sem = np.asarray(sem)
    inst = np.asarray(inst)
    if sem.shape != inst.shape:
        raise ValueError(f"sem {sem.shape} and inst {inst.shape} must have the same shape")
    if sem.size and (sem.min() < 0 or sem.max() >= 1 << 16):
        raise ValueError(f"semantic ids must be in [0, 65535], got [{sem.min()}, {sem.max()}]")
    if inst.size and (inst.min() < 0 or inst.max() >= 1 << 16):
        raise ValueError(f"instance ids must be in [0, 65535], got [{inst.min()}, {inst.max()}]")
    return (inst.astype(np.uint32) << 16) | sem.astype(np.uint32)


def decode_labels(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split SemanticKITTI uint32 labels into (sem original ids, inst ids), both (N,) uint32."""
    labels = np.asarray(labels, dtype=np.uint32)
    return labels & 0xFFFF, labels >> 16


def to_learning(sem_original: np.ndarray, source: str = "labels") -> np.ndarray:
    """Map original SemanticKITTI ids to learning ids 0..19 ((N,) int64).

    Raises ValueError naming ``source`` and the offending ids if any id is not in the map.
    """
    sem = np.asarray(sem_original).astype(np.int64)
    bad = (sem < 0) | (sem >= _MAX_ID)
    out = np.full(sem.shape, -1, np.int64)
    out[~bad] = _LUT[sem[~bad]]
    bad |= out < 0
    if bad.any():
        ids = np.unique(sem[bad])[:10].tolist()
        raise ValueError(f"{source}: label ids {ids} are not in the SemanticKITTI learning_map")
    return out


def from_learning(learning_ids: np.ndarray) -> np.ndarray:
    """Map learning ids 0..19 back to original ids ((N,) uint32), for prediction files."""
    ids = np.asarray(learning_ids).astype(np.int64)
    if ids.size and (ids.min() < 0 or ids.max() > NUM_CLASSES):
        raise ValueError(f"learning ids must be in [0, {NUM_CLASSES}], got [{ids.min()}, {ids.max()}]")
    return _INV_LUT[ids]
