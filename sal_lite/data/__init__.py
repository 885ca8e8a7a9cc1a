"""Data model, SemanticKITTI I/O, class tables and the synthetic sensor world (docs/design.md §4-5)."""
from .frame import Camera, Frame, Projection, frustum_mask, project_points
from .kitti import (Sequence, load_kitti_object_frame, load_sequence, read_bin, read_calib,
                    read_image, read_label, write_bin, write_frame, write_label, write_rig)
from .labels import (CLASS_NAMES, LEARNING_MAP, LEARNING_MAP_INV, STUFF_IDS, THING_IDS,
                     decode_labels, encode_labels, from_learning, to_learning)

__all__ = [
    "Camera", "Frame", "Projection", "frustum_mask", "project_points", "Sequence",
    "load_kitti_object_frame", "load_sequence", "read_bin", "read_calib", "read_image",
    "read_label", "write_bin", "write_frame", "write_label", "write_rig", "CLASS_NAMES",
    "LEARNING_MAP", "LEARNING_MAP_INV", "STUFF_IDS", "THING_IDS", "decode_labels",
    "encode_labels", "from_learning", "to_learning",
]
