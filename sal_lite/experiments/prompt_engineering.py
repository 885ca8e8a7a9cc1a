"""Paper Table A.2 (``tab:ablation_semantics``): prompt engineering and super-classes.

The zero-shot block of Table 4 scored once more with bare class names as prompts (no Table
A.3 prompt lists; templates kept): table ``zero_shot_noeng``, same rows and metrics as
``zero_shot`` (:mod:`sal_lite.experiments.zero_shot`). The paper: super-class PQ 48.5 with
prompt engineering, 27.4 without.
"""
from __future__ import annotations

from typing import Mapping, Sequence

from .results import Table
from .zero_shot import zero_shot_result, zero_shot_rows


def without_prompt_engineering(seq, sources: Mapping, encoder, scans: Sequence[str] | None) -> tuple[Table, str]:
    """(``zero_shot_noeng`` table, text) of ``sources`` scored with class names only."""
    rows, text = zero_shot_rows(seq, sources, encoder, scans, prompt_engineering=False)
    return zero_shot_result(rows, "zero_shot_noeng", "Table A.2"), text
