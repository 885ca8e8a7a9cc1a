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

from typing import Mapping, Sequence

import numpy as np

from .vocab import TEMPLATES, expand_templates
from .base import l2_normalise


def prompt_embeddings(encoder, prompts: Sequence[str],
                      templates: Sequence[str] | None = TEMPLATES) -> np.ndarray:
    """(P, D) float32: per prompt, the re-normalised mean of its template embeddings."""
    sentences = [s for p in prompts for s in expand_templates(p, tuple(templates or ()))]
    emb = encoder.encode_text(sentences)                       # (P * T, D)
    t = max(1, len(templates or ()))
    return l2_normalise(emb.reshape(len(prompts), t, -1).mean(1))


def class_scores(encoder, tokens: np.ndarray, vocab: Mapping[str, Sequence[str]],
                 templates: Sequence[str] | None = TEMPLATES, reduce: str = "max") -> np.ndarray:
    """(M, C) float32 scores of M tokens (M, D) for the C classes of ``vocab`` (class ->
    prompts); ``reduce`` over a class's prompts: "max" (the paper's) or "mean" (of the
    prompt embeddings, then one cosine)."""
    tokens = np.asarray(tokens, np.float32)
    if tokens.ndim != 2 or tokens.shape[1] != encoder.dim:
        raise ValueError(f"tokens must be (M, {encoder.dim}), got {tokens.shape}")
    if reduce not in ("max", "mean"):
        raise ValueError(f"reduce must be 'max' or 'mean', got {reduce!r}")
    prompts = [p for ps in vocab.values() for p in ps]
    owner = np.repeat(np.arange(len(vocab)), [len(ps) for ps in vocab.values()])
    emb = prompt_embeddings(encoder, prompts, templates)       # (P, D)
    out = np.empty((len(tokens), len(vocab)), np.float32)
    for c in range(len(vocab)):
        e = emb[owner == c]                                    # (P_c, D)
        if reduce == "mean":
            e = l2_normalise(e.mean(0, keepdims=True))
        out[:, c] = (tokens @ e.T).max(1)
    return out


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
