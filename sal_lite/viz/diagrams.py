"""Block diagrams of SAL: the whole pipeline (paper Fig. 2) and the zero-shot model (App. A.2, Fig. A.1).

Boxes and arrows drawn with matplotlib, no data involved; notebook 00 shows the pipeline,
notebook 06 the architecture.

    from sal_lite import viz
    viz.diagrams.pipeline_figure()
    viz.diagrams.architecture_figure(preset.model, token_dim=128)

Each box patch carries ``gid = "box:<label>"`` and each arrow ``gid = "arrow:<from>-><to>"``,
so a figure can be checked without looking at pixels (``tests/test_diagrams.py``).
"""
from __future__ import annotations

from dataclasses import dataclass

import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

# colour per part of the method
ENGINE, MODEL, TRAIN, PROMPT = "#dbe9f6", "#fde2c8", "#e3f1dc", "#eadcf2"


@dataclass(frozen=True)
class Box:
    label: str               # bold first line; also the box's gid
    detail: str              # second line: what it is, shapes, notebook
    x: float                 # centre, axes units (0..1)
    y: float
    color: str


# (label, detail, colour) in pipeline order; laid out as a snake of two rows
PIPELINE_STAGES = (
    ("camera image", "$I_k$, calibrated\n(nb 00, §3.1)", ENGINE),
    ("SAM masks", "overlapping hierarchy\n(nb 01, Alg. 1 L6)", ENGINE),
    ("flattening", "NMS sorted by area\n(nb 01, Alg. 1 L7)", ENGINE),
    ("CLIP tokens", "one per mask\n(nb 02, Alg. 1 L8)", ENGINE),
    ("unprojection", "pixels → lidar points\n(nb 03, Alg. 1 L9–12)", ENGINE),
    ("DBSCAN", "refine in 3D\n(nb 04, App. A.1)", ENGINE),
    ("pseudo-labels", "instances + tokens,\ncamera frustum only", ENGINE),
    ("student", "sparse U-Net + decoder, trained\non them (nb 05–06, §3.4)", MODEL),
    ("text prompts", "any vocabulary → panoptic\n(nb 07, App. A.3)", PROMPT),
)


def _draw_box(ax, b: Box, w: float, h: float):
    patch = FancyBboxPatch((b.x - w / 2, b.y - h / 2), w, h, boxstyle="round,pad=0.005,rounding_size=0.015",
                           fc=b.color, ec="0.25", lw=1.0, gid=f"box:{b.label}")
    ax.add_patch(patch)
    ax.text(b.x, b.y + 0.22 * h, b.label, ha="center", va="center", fontsize=9, weight="bold")
    ax.text(b.x, b.y - 0.18 * h, b.detail, ha="center", va="center", fontsize=7.5, color="0.2")
    return patch


def _arrow(ax, a: Box, b: Box, w: float, h: float, text: str = "", rad: float = 0.0):
    """An arrow from the edge of box ``a`` to the edge of box ``b`` (the side facing the other box)."""
    dx, dy = b.x - a.x, b.y - a.y
    if abs(dx) * h >= abs(dy) * w:                 # mostly horizontal: leave / enter through the sides
        sx = 1 if dx > 0 else -1
        start, end = (a.x + sx * w / 2, a.y), (b.x - sx * w / 2, b.y)
    else:                                          # mostly vertical: top / bottom
        sy = 1 if dy > 0 else -1
        start, end = (a.x, a.y + sy * h / 2), (b.x, b.y - sy * h / 2)
    arr = FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=12, lw=1.2, color="0.2",
                          connectionstyle=f"arc3,rad={rad}", gid=f"arrow:{a.label}->{b.label}")
    ax.add_patch(arr)
    if text:
        ax.text((start[0] + end[0]) / 2, (start[1] + end[1]) / 2 + 0.03, text, ha="center", va="bottom",
                fontsize=7, color="0.3", style="italic")
    return arr


def _canvas(figsize, title: str):
    fig, ax = plt.subplots(figsize=figsize, dpi=80)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    ax.set_title(title, fontsize=11)
    return fig, ax


def pipeline_boxes() -> list[Box]:
    """The pipeline's boxes in order: five left to right on top, four right to left below."""
    top, bottom = PIPELINE_STAGES[:5], PIPELINE_STAGES[5:]
    xs = [0.1 + 0.2 * i for i in range(5)]
    boxes = [Box(l, d, x, 0.72, c) for (l, d, c), x in zip(top, xs)]
    boxes += [Box(l, d, x, 0.25, c) for (l, d, c), x in zip(bottom, xs[::-1])]
    return boxes


def pipeline_figure(figsize=(13, 4.2)):
    """SAL end to end: the pseudo-label engine (blue, camera → lidar, no training), the student it
    trains (orange) and zero-shot prompting (purple). Returns the figure."""
    fig, ax = _canvas(figsize, "SAL: pseudo-label engine (blue) → zero-shot lidar model (orange) → text prompts (purple)")
    w, h = 0.16, 0.3
    boxes = pipeline_boxes()
    for b in boxes:
        _draw_box(ax, b, w, h)
    for a, b in zip(boxes, boxes[1:]):
        _arrow(ax, a, b, w, h)
    fig.tight_layout()
    return fig


def architecture_boxes(model=None, token_dim: int | None = None) -> list[Box]:
    """The model's blocks, in data-flow order. ``model``: a :class:`sal_lite.model.presets.ModelConfig`
    (its sizes fill the shapes; symbols otherwise), ``token_dim``: D of the CLIP tokens."""
    C = model.channels[0] if model else "C"
    levels = "-".join(str(c) for c in model.channels) if model else "C, 2C, 4C"
    Q = model.num_queries if model else "Q"
    L = model.num_layers if model else "L"
    vs = f"{model.voxel_size:g} m voxels" if model else "voxels"
    D = token_dim or "D"
    return [
        Box("lidar points", "(N, 4) x y z remission", 0.065, 0.62, MODEL),
        Box("voxelisation", f"{vs}\nfeatures (V, 7)", 0.205, 0.62, MODEL),
        Box("sparse U-Net", f"submanifold convs\nchannels {levels}", 0.345, 0.62, MODEL),
        Box("voxel features", f"(V, {C}), stride 1\n+ positions", 0.485, 0.62, MODEL),
        Box("learned queries", f"{Q} queries\n(Q, d_model)", 0.625, 0.36, MODEL),
        Box("Transformer decoder", f"{L} layers: masked\ncross-attn, self-attn, FFN", 0.625, 0.62, MODEL),
        Box("mask head", f"query · voxel features\n({Q}, V) logits", 0.765, 0.86, MODEL),
        Box("objectness head", f"({Q},) logits", 0.765, 0.62, MODEL),
        Box("CLIP token head", f"({Q}, {D}), unit norm", 0.765, 0.36, MODEL),
        Box("pseudo-labels", "targets: segments\n+ teacher tokens", 0.925, 0.86, TRAIN),
        Box("Hungarian matching", "queries ↔ segments\nobj + BCE + Dice cost", 0.925, 0.62, TRAIN),
        Box("losses", "obj, mask BCE, Dice,\ntoken cosine (+ aux)", 0.925, 0.36, TRAIN),
    ]


# (from, to, note) of the architecture diagram
ARCHITECTURE_EDGES = (
    ("lidar points", "voxelisation", ""),
    ("voxelisation", "sparse U-Net", ""),
    ("sparse U-Net", "voxel features", ""),
    ("voxel features", "Transformer decoder", ""),
    ("learned queries", "Transformer decoder", ""),
    ("Transformer decoder", "mask head", ""),
    ("Transformer decoder", "objectness head", ""),
    ("Transformer decoder", "CLIP token head", ""),
    ("mask head", "Hungarian matching", ""),
    ("objectness head", "Hungarian matching", ""),
    ("pseudo-labels", "Hungarian matching", ""),
    ("Hungarian matching", "losses", ""),
    ("CLIP token head", "losses", ""),
)


def architecture_figure(model=None, token_dim: int | None = None, figsize=(13, 4.6)):
    """The SAL zero-shot model (App. A.2, Fig. A.1): sparse U-Net backbone → voxel features →
    Transformer decoder with learned queries → per-query mask, objectness and CLIP-token heads,
    trained through Hungarian matching. The mask head's logits are dot products of each query
    embedding with every voxel's features (dashed). Returns the figure."""
    fig, ax = _canvas(figsize, "SAL zero-shot model: every query predicts one segment (mask), "
                               "whether it is an object (objectness) and its CLIP token")
    w, h = 0.118, 0.19
    boxes = {b.label: b for b in architecture_boxes(model, token_dim)}
    for b in boxes.values():
        _draw_box(ax, b, w, h)
    for a, b, note in ARCHITECTURE_EDGES:
        _arrow(ax, boxes[a], boxes[b], w, h, note)
    vf, mh = boxes["voxel features"], boxes["mask head"]     # the dot product with the voxel features
    ax.add_patch(FancyArrowPatch((vf.x, vf.y + h / 2), (mh.x - w / 2, mh.y + 0.04), arrowstyle="-|>",
                                 mutation_scale=12, lw=1.0, ls="--", color="0.35",
                                 gid="arrow:voxel features->mask head"))
    ax.text(0.5, 0.16, "at inference: masks with objectness above a threshold become the segments; "
            "each segment keeps its query's token (notebook 07 prompts them)", ha="center", fontsize=8, color="0.3")
    fig.tight_layout()
    return fig


def box_labels(fig) -> list[str]:
    """Labels of the boxes of a diagram, in drawing order (tests and captions)."""
    return [p.get_gid()[4:] for ax in fig.axes for p in ax.patches if (p.get_gid() or "").startswith("box:")]


def arrow_pairs(fig) -> list[tuple[str, str]]:
    """(from, to) of every arrow of a diagram, in drawing order."""
    return [tuple(p.get_gid()[6:].split("->")) for ax in fig.axes for p in ax.patches
            if (p.get_gid() or "").startswith("arrow:")]
