"""Panoptic evaluation (paper §4.1, docs/design.md §4): PQ / SQ / RQ / PQ† / mIoU.

``PanopticEvaluator`` accumulates scans with the SemanticKITTI panoptic evaluator's
definitions; ``semantic_oracle`` / ``merge_stuff`` / ``evaluate_class_agnostic`` score
class-agnostic segments (pseudo-labels, the class-agnostic model); ``write_predictions``
/ ``read_predictions`` use SemanticKITTI ``.label`` files; ``python -m sal_lite
evaluate`` is the command line (:mod:`sal_lite.evaluate.cli`).
"""
from .cli import evaluate_sequence
from .oracle import evaluate_class_agnostic, merge_stuff, prepare_class_agnostic, semantic_oracle
from .panoptic import PanopticEvaluator
from .predictions import prediction_path, read_predictions, write_predictions
from .table import PanopticResult

__all__ = [
    "PanopticEvaluator", "PanopticResult", "semantic_oracle", "merge_stuff",
    "prepare_class_agnostic", "evaluate_class_agnostic", "evaluate_sequence",
    "prediction_path", "read_predictions", "write_predictions",
]
