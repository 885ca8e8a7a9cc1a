"""Zero-shot classification of image tokens with class prompts (paper §3.4, App. A.3).

Each prompt is wrapped in every full-sentence template and the template embeddings are
averaged and re-normalised (CLIP's prompt ensembling, Radford et al. 2021 §3.1.4, which the
paper follows); a class's score is the **best** cosine similarity over its prompts (App.
A.3: a class "is predictable not only by its own name but a set of additional prompts";
a max keeps a rare synonym from being washed out by the others, as a mean would):

$$ s_c(f) = \\max_{p \\in \\mathcal{P}_c} \\cos\\big(f, \\bar t_p\\big), \\qquad
   \\bar t_p = \\tfrac{1}{|T|} \\textstyle\\sum_{\\tau \\in T} E_{text}(\\tau(p)) . $$

The paper uses these scores on the lidar model's predicted tokens; on image crops they
serve **visualisation only** ("we never classify segments in the image domain", App. B).
"""
from __future__ import annotations

import weakref
from typing import Mapping, Sequence

import numpy as np

from .base import l2_normalise
from .vocab import TEMPLATES, expand_templates

_CACHE: dict[tuple, tuple] = {}       # key -> (weakref to encoder, emb (P, D), owner (P,))
_CACHE_MAX = 64
#: prompt aggregations: "max" (paper-style default), "mean" and "sentence_max" (ablations)
REDUCE = ("max", "mean", "sentence_max")


def prompt_embeddings(encoder, prompts: Sequence[str],
                      templates: Sequence[str] | None = TEMPLATES) -> np.ndarray:
    """(P, D) float32: per prompt, the re-normalised mean of its template embeddings."""
    sentences = [s for p in prompts for s in expand_templates(p, tuple(templates or ()))]
    emb = encoder.encode_text(sentences)                       # (P * T, D)
    t = max(1, len(templates or ()))
    return l2_normalise(emb.reshape(len(prompts), t, -1).mean(1))


def _units(vocab: Mapping[str, Sequence[str]], templates: tuple[str, ...], reduce: str
           ) -> tuple[list[str], tuple[str, ...], list[int]]:
    """(texts to embed, templates to average over, class index of each text) for ``reduce``."""
    if reduce == "sentence_max":        # every prompt x template sentence on its own
        texts = [[s for p in ps for s in expand_templates(p, templates)] for ps in vocab.values()]
        templates = ()
    else:
        texts = [list(ps) for ps in vocab.values()]
    return [t for ts in texts for t in ts], templates, [c for c, ts in enumerate(texts) for _ in ts]


def text_embeddings(encoder, vocab: Mapping[str, Sequence[str]],
                    templates: Sequence[str] | None = TEMPLATES, reduce: str = "max"
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(emb (P, D) float32 unit rows, owner (P,) int64 class index) of ``vocab``'s prompts,
    cached per (encoder, vocabulary, templates, reduce). reduce: "max" - one row per prompt
    (template mean; the default, see module doc); "mean" - one row per class (mean of its
    prompt rows); "sentence_max" - one row per prompt x template sentence."""
    if reduce not in REDUCE:
        raise ValueError(f"reduce must be one of {REDUCE}, got {reduce!r}")
    items = tuple((c, tuple(ps)) for c, ps in vocab.items())
    key = (id(encoder), getattr(encoder, "name", ""), items, tuple(templates or ()), reduce)
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is encoder:
        return hit[1], hit[2]
    texts, tpl, owner = _units(dict(items), tuple(templates or ()), reduce)
    emb, owner = prompt_embeddings(encoder, texts, tpl), np.asarray(owner, np.int64)   # (P, D)
    if reduce == "mean":
        emb = l2_normalise(np.stack([emb[owner == c].mean(0) for c in range(len(items))]))
        owner = np.arange(len(items))
    if len(_CACHE) >= _CACHE_MAX:
        _CACHE.clear()
    _CACHE[key] = (weakref.ref(encoder), emb, owner)
    return emb, owner


def best_of_prompts(f: np.ndarray, emb: np.ndarray, owner: np.ndarray, n_classes: int) -> np.ndarray:
    """(K, C) float32 class scores: per class the best cosine of tokens ``f`` (K, D) with its
    prompt rows of ``emb`` (P, D), ``owner`` (P,) the class of each row (paper App. A.3: max)."""
    sim = f @ emb.T                                                        # (K, P)
    scores = np.full((len(f), n_classes), -np.inf, np.float32)
    for c in range(n_classes):
        scores[:, c] = sim[:, owner == c].max(1)
    return scores


def class_scores(encoder, tokens: np.ndarray, vocab: Mapping[str, Sequence[str]],
                 templates: Sequence[str] | None = TEMPLATES, reduce: str = "max") -> np.ndarray:
    """(M, C) float32 scores of M tokens (M, D) for the C classes of ``vocab`` (class ->
    prompts); ``reduce`` over a class's prompts: "max" (the paper's) or "mean" (of the
    prompt embeddings, then one cosine). Tokens are used as given (crop tokens are unit rows)."""
    tokens = np.asarray(tokens, np.float32)
    if tokens.ndim != 2 or tokens.shape[1] != encoder.dim:
        raise ValueError(f"tokens must be (M, {encoder.dim}), got {tokens.shape}")
    if reduce not in ("max", "mean"):
        raise ValueError(f"reduce must be 'max' or 'mean', got {reduce!r}")
    emb, owner = text_embeddings(encoder, vocab, templates, reduce)
    return best_of_prompts(tokens, emb, owner, len(vocab))


def classify(encoder, tokens: np.ndarray, vocab: Mapping[str, Sequence[str]],
             templates: Sequence[str] | None = TEMPLATES, reduce: str = "max") -> np.ndarray:
    """(M,) int64 index (into ``list(vocab)``) of each token's best class."""
    return class_scores(encoder, tokens, vocab, templates, reduce).argmax(1)


def top1_accuracy(pred: np.ndarray, truth: Sequence[int]) -> float:
    """Fraction of ``pred`` equal to ``truth`` (both (M,) ints); M must be > 0."""
    pred, truth = np.asarray(pred), np.asarray(truth)
    if pred.shape != truth.shape or pred.size == 0:
        raise ValueError(f"pred {pred.shape} and truth {truth.shape} must be equal, non-empty")
    return float((pred == truth).mean())
