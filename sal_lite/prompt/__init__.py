"""Zero-shot prompting (paper §3.4, §4.3, App. A.3): class vocabularies, prompt lists and
full-sentence templates (``sal_lite.tokens.vocab``: the text side, shared with LiteCLIP's captions),
matched against CLIP / LiteCLIP tokens."""
from ..tokens import vocab
from ..tokens.vocab import (NUSCENES, OOV_NAMES, SEMANTIC_KITTI, SUPER_CLASSES, TEMPLATES,
                    BACKGROUND_PROMPT, SUPER_CLASS_MEMBERS, expand_templates, get_vocabulary)

__all__ = ["vocab", "NUSCENES", "OOV_NAMES", "SEMANTIC_KITTI", "SUPER_CLASSES", "TEMPLATES",
           "BACKGROUND_PROMPT", "SUPER_CLASS_MEMBERS", "expand_templates", "get_vocabulary"]
