"""Any-text queries of predicted instance tokens (paper §3.4, Fig. 1 iii-iv, App. A.3).

A query is one or more free-form texts ("trash bin"). Scored alone, a single text would
claim every instance (the argmax over one class is always that class), so App. A.3 appends
the background prompt **"other"**: "all predicted CLIP tokens are prompted with the target
text and the word other"; an instance matches a text only if that text beats "other" and
every other text. Texts and background are wrapped in the same templates and scored as in
:mod:`sal_lite.prompt.zeroshot` (template mean, cosine).

Instance-level precision / recall of a query against named GT instances (the synthetic
world names every object, ``frame.meta["instances"][str(id)]["name"]``): a predicted
instance matched to the query is a TP if it overlaps a GT instance of that name with
IoU > 0.5 (strict; such matches are unique, as in panoptic quality); unmatched predicted
(FP) and GT (FN) instances count only with >= ``min_points`` points, as in the
SemanticKITTI panoptic evaluator.
"""
from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..tokens.vocab import BACKGROUND_PROMPT, TEMPLATES
from .zeroshot import check_instance, classify_tokens


def _closed_tokenizer(encoder):
    """The word tokenizer of a closed-vocabulary encoder (LiteCLIP), else None (OpenCLIP's BPE
    encodes any text)."""
    tok = getattr(getattr(encoder, "model", None), "tokenizer", None)
    return tok if hasattr(tok, "unknown") and hasattr(tok, "words") else None


def unknown_words(encoder, text: str) -> list[str]:
    """Words of ``text`` outside a closed-vocabulary encoder (LiteCLIP); [] for open ones."""
    tok = _closed_tokenizer(encoder)
    return tok.unknown([text]) if tok is not None else []


def check_texts(texts: str | Sequence[str], encoder, what: str = "query") -> list[str]:
    """Validated list of query texts: non-empty, none blank, each with >= 1 word the
    encoder knows (LiteCLIP drops unknown words; a text of only unknown words would be
    matched by its template alone). Raises ValueError naming the text."""
    texts = [texts] if isinstance(texts, str) else list(texts)
    if not texts:
        raise ValueError(f"{what}: no text given; expected at least one prompt, e.g. 'trash bin'")
    for t in texts:
        if not isinstance(t, str) or not t.strip():
            raise ValueError(f"{what}: empty prompt {t!r}; expected a word or phrase")
        tok, unk = _closed_tokenizer(encoder), unknown_words(encoder, t)
        if tok is not None and set(_words(t)) <= set(unk):
            raise ValueError(f"{what}: prompt {t!r} has only words unknown to {encoder.name!r} "
                             f"({unk}); its vocabulary has {len(tok.words) - 2} words, e.g. "
                             f"{tok.words[2:12]} - rephrase, or use --clip openclip")
    return texts


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z]+", text.lower())


def query_scores(tokens: np.ndarray, texts: str | Sequence[str], encoder,
                 background: Sequence[str] = (BACKGROUND_PROMPT,),
                 templates: Sequence[str] | None = TEMPLATES) -> np.ndarray:
    """(K, T + B) float32 cosine scores of K tokens against T texts then B background prompts."""
    texts = check_texts(texts, encoder)
    bg = check_texts(list(background), encoder, "background") if len(background) else []
    vocab = {f"{i}:{t}": (t,) for i, t in enumerate(texts + bg)}   # keys unique if texts repeat
    return classify_tokens(tokens, vocab, encoder, True, templates)[1]


def query(tokens: np.ndarray, texts: str | Sequence[str], encoder,
          background: Sequence[str] = (BACKGROUND_PROMPT,),
          templates: Sequence[str] | None = TEMPLATES) -> np.ndarray:
    """(K,) int64 per instance: index of the best text, or -1 where a background prompt wins."""
    n_texts = len(check_texts(texts, encoder))
    best = query_scores(tokens, texts, encoder, background, templates).argmax(1)
    return np.where(best < n_texts, best, -1).astype(np.int64)


def query_points(instance: np.ndarray, match: np.ndarray) -> np.ndarray:
    """(N,) int64 per point: text index of its instance's match, -1 for background / unlabelled."""
    match = np.asarray(match, np.int64)
    inst = check_instance(instance, len(match))
    return np.concatenate([[-1], match])[inst]


@dataclass
class QueryPR:
    """Instance-level counts of one query text over scans; precision / recall NaN when undefined."""

    name: str
    tp: int = 0
    fp: int = 0
    fn: int = 0

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else math.nan

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else math.nan

    def add(self, other: "QueryPR") -> None:
        self.tp, self.fp, self.fn = self.tp + other.tp, self.fp + other.fp, self.fn + other.fn


def instance_pr(instance: np.ndarray, hit: np.ndarray, gt_inst: np.ndarray, gt_ids: Iterable[int],
                name: str = "query", min_points: int = 50, mask: np.ndarray | None = None) -> QueryPR:
    """Counts of one scan. instance: (N,) predicted ids 0..K; hit: (K,) bool, id i matched
    the query; gt_inst: (N,) GT instance ids; gt_ids: GT ids named like the query;
    mask: (N,) bool points to evaluate (frustum) or None."""
    hit = np.asarray(hit, bool)
    inst = check_instance(instance, len(hit))
    gt = np.asarray(gt_inst, np.int64)
    if gt.shape != inst.shape:
        raise ValueError(f"gt_inst {gt.shape} and instance {inst.shape} must be equal (N,)")
    if mask is not None:
        inst, gt = inst[np.asarray(mask, bool)], gt[np.asarray(mask, bool)]
    p = np.where(inst > 0, np.concatenate([[False], hit])[inst], False)   # (N,) point of a hit
    g = np.isin(gt, np.fromiter(gt_ids, np.int64))                        # (N,) point of a named GT
    p_ids, p_area = np.unique(inst[p], return_counts=True)
    g_ids, g_area = np.unique(gt[g], return_counts=True)
    pairs, inter = np.unique(np.stack([inst[p & g], gt[p & g]]), axis=1, return_counts=True)
    pa = p_area[np.searchsorted(p_ids, pairs[0])]
    ga = g_area[np.searchsorted(g_ids, pairs[1])]
    ok = inter / (pa + ga - inter) > 0.5                                  # (M,) matched pairs
    p_free = ~np.isin(p_ids, pairs[0][ok]) & (p_area >= min_points)
    g_free = ~np.isin(g_ids, pairs[1][ok]) & (g_area >= min_points)
    return QueryPR(name, int(ok.sum()), int(p_free.sum()), int(g_free.sum()))


def named_instances(meta: dict, name: str) -> list[int]:
    """GT instance ids whose synthetic name (``meta["instances"][id]["name"]``) is ``name``."""
    return [int(i) for i, v in meta.get("instances", {}).items() if v.get("name") == name]


# ----------------------------------------------------------------- one scan, for the prompt command
def predict_frame(ckpt: Path, frame, encoder) -> tuple[np.ndarray, np.ndarray]:
    """(instance (N,), tokens (K, D)) of one frame from a model checkpoint whose token size
    must equal the text encoder's."""
    from ..model.sources import checkpoint_source
    try:
        source = checkpoint_source(ckpt, encoder)
    except ValueError as e:
        if "token_dim" not in str(e):                      # not a token-size mismatch
            raise
        raise ValueError(f"--ckpt {ckpt}: {e}; choose it with --clip") from e
    return source(frame)


def load_instances(frame, encoder, ckpt: Path | None = None, labels: Path | None = None
                   ) -> tuple[np.ndarray, np.ndarray, str]:
    """(instance, tokens, source description) of ``frame`` from a checkpoint or a
    pseudo-label format ``.npz`` file."""
    if ckpt is not None:
        return (*predict_frame(ckpt, frame, encoder), f"model {ckpt}")
    from ..lidar.pseudo_io import read_pseudo
    instance, tokens, _ = read_pseudo(labels, len(frame.points))
    return instance, tokens, f"labels {labels}"


def gt_name(frame, points: np.ndarray) -> str:
    """Majority GT of the points: the synthetic instance name if named, else the class name."""
    from ..data.labels import class_name, to_learning
    g = int(np.bincount(frame.inst[points]).argmax())
    named = frame.meta.get("instances", {}).get(str(g), {}).get("name")
    if g and named:
        return named
    return class_name(int(np.bincount(to_learning(frame.sem[points])).argmax()))


def describe(frame, instance: np.ndarray, match: np.ndarray, texts: list[str]) -> list[str]:
    """One line per text: matched instances and points, and their majority GT when known."""
    lines = []
    for t, text in enumerate(texts):
        ids = np.flatnonzero(match == t) + 1
        line = f"{text!r}: {len(ids)} instance(s), {int(np.isin(instance, ids).sum())} points"
        if frame.labels is not None and len(ids):
            got = Counter(gt_name(frame, instance == i) for i in ids)
            line += "; majority GT: " + ", ".join(f"{k} x{v}" for k, v in got.most_common())
        lines.append(line)
    return lines
