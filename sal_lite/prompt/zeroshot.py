"""Zero-shot classification and zero-shot panoptic segmentation (paper §3.4, §4.3, App. A.3).

Pipeline stage: after class-agnostic segmentation (the SAL model, or the pseudo-labels of
the lifted baseline), each instance's CLIP token is matched against the text embeddings of
a class vocabulary (:mod:`sal_lite.tokens.vocab`, paper Table E.1).

**Aggregation.** Each prompt is wrapped in every full-sentence template; the template
embeddings are averaged and re-normalised (CLIP's prompt ensembling, Radford et al. 2021
§3.1.4, which App. A.3 says the paper follows: templates are paraphrases of *one* concept,
so averaging denoises them). A class's score is the **maximum** over its prompts (the
prompts of a class are *different* concepts - ``other-vehicle`` is caravan, trailer, bus,
tram, train; a mean would wash a rare type out, a max lets the token match any one of them):

$$ s_c(f) = \\max_{p \\in \\mathcal{P}_c} \\cos\\big(f, \\bar t_p\\big), \\qquad
   \\bar t_p \\propto \\textstyle\\sum_{\\tau \\in T} E_{text}(\\tau(p)) , \\qquad
   \\hat c(f) = \\arg\\max_c s_c(f). $$

The text side and the scoring are :mod:`sal_lite.tokens.zeroshot` (:func:`text_embeddings`,
:func:`best_of_prompts`: one code path for image crops and lidar tokens); this module adds
vocabulary resolution, label spaces and zero-shot panoptic segmentation. ``prompt_engineering=False`` prompts each class by
its name only (paper Table A.2, "CLIP token distillation and text prompt engineering",
rows without prompt engineering; label tab:ablation_semantics); the templates are a
separate argument (``templates=None`` drops them). ``reduce="mean"`` (one embedding per
class, the mean of its prompts) and ``reduce="sentence_max"`` (max over every prompt x
template sentence, no template averaging) are there to measure the choice.

**Label spaces.** Classes are numbered 1..C in vocabulary order, 0 = unlabelled. The
SemanticKITTI vocabulary's ids are the learning ids; the six super-classes get ids 1..6 and
the GT is mapped onto them through :data:`~sal_lite.tokens.vocab.SUPER_CLASS_MEMBERS`.
Things / stuff of the super-classes are *derived*: a super-class is a thing iff all its
members are SemanticKITTI things (vehicle, human), stuff iff all are stuff (ground,
structure, nature, object) - the grouping of Behley et al. (ICCV 2019) that paper §4.3 cites;
Table 4 / Table 5 report PQ-Th and PQ-St for super-classes without listing the split.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from ..data.labels import CLASS_NAMES, STUFF_IDS, THING_IDS
from ..evaluate import PanopticEvaluator
from ..tokens.base import l2_normalise
from ..tokens.vocab import SEMANTIC_KITTI, SUPER_CLASS_MEMBERS, SUPER_CLASSES, TEMPLATES, get_vocabulary
from ..tokens.zeroshot import REDUCE, best_of_prompts, text_embeddings  # noqa: F401 (re-exported)

Vocab = str | Mapping[str, Sequence[str]]


def resolve_vocab(vocab: Vocab, prompt_engineering: bool = True) -> dict[str, tuple[str, ...]]:
    """Class -> prompts from a vocabulary name ("semantic_kitti", "nuscenes", "super") or a
    mapping; ``prompt_engineering=False`` keeps the class name only."""
    if isinstance(vocab, str):
        return get_vocabulary(vocab, engineered=prompt_engineering)
    if not isinstance(vocab, Mapping) or not vocab:
        raise ValueError(f"vocab must be a vocabulary name or a non-empty class -> prompts "
                         f"mapping, got {type(vocab).__name__} {vocab!r:.80}")
    out = {str(c): tuple(ps) if prompt_engineering else (str(c),) for c, ps in vocab.items()}
    empty = [c for c, ps in out.items() if not ps or not all(str(p).strip() for p in ps)]
    if empty:
        raise ValueError(f"vocab: classes {empty} have no prompts or an empty prompt")
    return out


def check_token_dim(tokens: np.ndarray, encoder, source: str = "tokens") -> np.ndarray:
    """(K, D) float32 tokens, or ValueError if D differs from the text encoder's size."""
    tokens = np.asarray(tokens, np.float32)
    if tokens.ndim != 2:
        raise ValueError(f"{source}: expected (K, D) tokens, got shape {tokens.shape}")
    if tokens.shape[1] != encoder.dim:
        raise ValueError(f"{source}: tokens have size D = {tokens.shape[1]} but the text encoder "
                         f"{encoder.name!r} embeds D = {encoder.dim}; the tokens were made with a "
                         f"different CLIP backend (choose the one they were made with, e.g. "
                         f"--clip / $SAL_CLIP_BACKEND)")
    return tokens


def classify_tokens(tokens: np.ndarray, vocab: Vocab, encoder, prompt_engineering: bool = True,
                    templates: Sequence[str] | None = TEMPLATES, reduce: str = "max"
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Zero-shot class of each token: (index (K,) int64 into ``list(vocab)``, scores (K, C)
    float32 cosine scores, best over each class's prompts). tokens: (K, D), any norm.
    reduce: prompt aggregation, "max" (default), "mean" or "sentence_max" (ablations)."""
    classes = resolve_vocab(vocab, prompt_engineering)
    f = l2_normalise(check_token_dim(tokens, encoder))                    # (K, D)
    emb, owner = text_embeddings(encoder, classes, templates, reduce)
    scores = best_of_prompts(f, emb, owner, len(classes))                  # (K, C)
    return scores.argmax(1).astype(np.int64), scores


@dataclass(frozen=True)
class LabelSpace:
    """Evaluation classes of a vocabulary: ids 1..C in vocabulary order, 0 = unlabelled.

    gt_lut: (20,) int64, SemanticKITTI learning id -> id in this space (0 stays 0).
    things / stuff: ids of this space (partition of 1..C).
    """

    name: str
    class_names: tuple[str, ...]
    things: tuple[int, ...]
    stuff: tuple[int, ...]
    gt_lut: np.ndarray

    @property
    def n_classes(self) -> int:
        """C + 1 (with 0 = unlabelled)."""
        return len(self.class_names) + 1

    def gt(self, sem_learning: np.ndarray) -> np.ndarray:
        """(N,) int64: SemanticKITTI learning ids 0..19 mapped into this space."""
        return self.gt_lut[np.asarray(sem_learning, np.int64)]

    def evaluator(self, min_points: int = 50) -> PanopticEvaluator:
        return PanopticEvaluator(self.n_classes, min_points=min_points, things=self.things,
                                 stuff=self.stuff, class_names=self.class_names)


def _super_space() -> LabelSpace:
    names = tuple(SUPER_CLASS_MEMBERS)
    if names != tuple(SUPER_CLASSES):
        raise ValueError(f"vocab: super-class order {tuple(SUPER_CLASSES)} differs from the "
                         f"member table {names}")
    lut = np.zeros(len(CLASS_NAMES) + 1, np.int64)
    things, stuff = [], []
    for sid, (name, members) in enumerate(SUPER_CLASS_MEMBERS.items(), start=1):
        ids = [CLASS_NAMES.index(m) + 1 for m in members]
        lut[ids] = sid
        if set(ids) <= set(THING_IDS):
            things.append(sid)
        elif set(ids) <= set(STUFF_IDS):
            stuff.append(sid)
        else:
            raise ValueError(f"super-class {name!r} mixes things and stuff: {members}")
    return LabelSpace("super", names, tuple(things), tuple(stuff), lut)


def label_space(vocab: Vocab) -> LabelSpace:
    """The evaluation space of "semantic_kitti" or "super" (or a mapping with their classes)."""
    keys = tuple(vocab) if not isinstance(vocab, str) else None
    if vocab == "semantic_kitti" or keys == tuple(SEMANTIC_KITTI):
        if tuple(SEMANTIC_KITTI) != CLASS_NAMES:
            raise ValueError("vocab.SEMANTIC_KITTI is not in learning-id order of CLASS_NAMES")
        return LabelSpace("semantic_kitti", CLASS_NAMES, THING_IDS, STUFF_IDS,
                          np.arange(len(CLASS_NAMES) + 1, dtype=np.int64))
    if vocab == "super" or keys == tuple(SUPER_CLASSES):
        return _super_space()
    raise ValueError(f"vocab {vocab if isinstance(vocab, str) else keys!r:.120}: no mapping to "
                     f"SemanticKITTI ground truth; evaluation supports 'semantic_kitti' and "
                     f"'super' (classify_tokens works with any vocabulary)")


def check_instance(instance: np.ndarray, n_tokens: int, source: str = "instance") -> np.ndarray:
    """(N,) int64 instance ids in [0, K] (0 = unlabelled, id i <-> token row i-1)."""
    inst = np.asarray(instance)
    if inst.ndim != 1 or inst.dtype.kind not in "iu":
        raise ValueError(f"{source}: expected (N,) integer instance ids, got {inst.shape} {inst.dtype}")
    if inst.size and (inst.min() < 0 or inst.max() > n_tokens):
        raise ValueError(f"{source}: instance ids span [{inst.min()}, {inst.max()}], expected "
                         f"[0, {n_tokens}] (one token row per id)")
    return inst.astype(np.int64)


def zero_shot_segment(instance: np.ndarray, tokens: np.ndarray, encoder,
                      vocab: Vocab = "semantic_kitti", prompt_engineering: bool = True,
                      templates: Sequence[str] | None = TEMPLATES, reduce: str = "max"
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Zero-shot panoptic segmentation of one scan from class-agnostic instances + tokens.

    instance: (N,) int, 0 = unlabelled, ids 1..K; tokens: (K, D), row i-1 = id i.
    Returns (sem (N,) int64 class ids of :func:`label_space` (SemanticKITTI: learning ids;
    0 for unlabelled points), inst (N,) int64: thing instances keep their id, stuff points
    get 0, so each stuff class is one segment, as in SemanticKITTI's format).
    """
    space = label_space(vocab)
    tokens = check_token_dim(tokens, encoder)
    inst = check_instance(instance, len(tokens))
    cls, _ = classify_tokens(tokens, vocab, encoder, prompt_engineering, templates, reduce)
    return panoptic_from_classes(inst, cls + 1, space)


def panoptic_from_classes(instance: np.ndarray, classes: np.ndarray, space: "LabelSpace"
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Class-agnostic instances + one class per instance -> SemanticKITTI-style panoptic.

    instance: (N,) int 0..K; classes: (K,) ids of ``space`` (1..C), entry i-1 = instance i.
    Returns (sem (N,), inst (N,)): thing instances keep their id, stuff (and unlabelled)
    points get instance 0, so each stuff class is one segment.
    """
    per_id = np.concatenate([[0], np.asarray(classes, np.int64)])    # (K+1,) class of each id
    sem = per_id[instance]
    return sem, np.where(np.isin(sem, space.stuff) | (sem == 0), 0, instance)


def lifted_baseline(pseudo_file: str, encoder, vocab: Vocab = "semantic_kitti",
                    n_points: int | None = None, prompt_engineering: bool = True,
                    templates: Sequence[str] | None = TEMPLATES) -> tuple[np.ndarray, np.ndarray]:
    """SAM+DBS+CLIP (paper Table 4): the pseudo-labels' own image tokens classified directly,
    no model. Points seen by no camera are unlabelled in the file and stay class 0.
    Returns (sem (N,), inst (N,)) as :func:`zero_shot_segment`."""
    from ..lidar.pseudo_io import read_pseudo
    instance, tokens, _ = read_pseudo(pseudo_file, n_points)
    check_token_dim(tokens, encoder, str(pseudo_file))
    return zero_shot_segment(instance, tokens, encoder, vocab, prompt_engineering, templates)
