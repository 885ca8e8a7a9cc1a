"""Block diagrams of SAL: the whole pipeline (paper §3, Fig. 2; docs/design.md §1) and the zero-shot
model (App. A.2, Fig. A.1).

Boxes and arrows drawn with matplotlib, no data involved; the README and notebook 00 show the
pipeline, notebook 06 the architecture.

    python -m sal_lite.viz.diagrams docs/pipeline.png      # the figure of the README and notebook 00
    from sal_lite import viz
    viz.diagrams.pipeline_figure()
    viz.diagrams.architecture_figure(preset.model, token_dim=128)

Each box patch carries ``gid = "box:<label>"`` and each arrow ``gid = "arrow:<from>-><to>"``,
so a figure can be checked without looking at pixels (``tests/test_diagrams.py``).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass

import matplotlib.pyplot as plt
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch

# colour per part of the method
ENGINE, MODEL, TRAIN, PROMPT = "#dbe9f6", "#fde2c8", "#e3f1dc", "#fbe5d6"


@dataclass(frozen=True)
class Box:
    label: str               # bold first line; also the box's gid
    detail: str              # second line: what it is, shapes, notebook
    x: float                 # centre, axes units (0..1)
    y: float
    color: str


def _draw_box(ax, b: Box, w: float, h: float):
    patch = FancyBboxPatch((b.x - w / 2, b.y - h / 2), w, h, boxstyle="round,pad=0.005,rounding_size=0.015",
                           fc=b.color, ec="0.25", lw=1.0, gid=f"box:{b.label}")
    ax.add_patch(patch)
    ax.text(b.x, b.y + 0.22 * h, b.label, ha="center", va="center", fontsize=9, weight="bold")
    ax.text(b.x, b.y - 0.18 * h, b.detail, ha="center", va="center", fontsize=7.5, color="0.2")
    return patch


def _arrow(ax, a: Box, b: Box, w: float, h: float):
    """An arrow from the edge of box ``a`` to the edge of box ``b`` (the side facing the other box)."""
    dx, dy = b.x - a.x, b.y - a.y
    if abs(dx) * h >= abs(dy) * w:                 # mostly horizontal: leave / enter through the sides
        sx = 1 if dx > 0 else -1
        start, end = (a.x + sx * w / 2, a.y), (b.x - sx * w / 2, b.y)
    else:                                          # mostly vertical: top / bottom
        sy = 1 if dy > 0 else -1
        start, end = (a.x, a.y + sy * h / 2), (b.x, b.y - sy * h / 2)
    arr = FancyArrowPatch(start, end, arrowstyle="-|>", mutation_scale=12, lw=1.2, color="0.2",
                          gid=f"arrow:{a.label}->{b.label}")
    ax.add_patch(arr)
    return arr


def _canvas(figsize, title: str):
    fig, ax = plt.subplots(figsize=figsize, dpi=80)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.axis("off")
    ax.set_title(title, fontsize=11)
    return fig, ax


#: rows of the pipeline figure: (title, colour, [(box text, module), ...]); arrows run left to right in a row
PIPELINE_ROWS = (
    ("pseudo-label engine (paper Alg. 1)", ENGINE,
     [("camera image", "data"), ("SAM masks", "masks"), ("flatten:\nNMS by area", "masks.flatten"),
      ("one CLIP token\nper mask", "tokens.crops"), ("unproject\nto lidar points", "lidar.unproject"),
      ("replace with\nDBSCAN clusters", "lidar.refine"), ("fuse cameras", "lidar.fusion")]),
    ("student model (paper §3.4)", TRAIN,
     [("pseudo-labels\n(frustum only)", "lidar.pseudo_io"), ("FrankenFrustum", "model.augment"),
      ("sparse U-Net", "model.backbone"), ("Transformer\ndecoder", "model.decoder"),
      ("Hungarian\nmatching", "model.matching"), ("losses: obj, mask,\nDice, token", "model.losses")]),
    ("zero-shot prompting (paper §4.3)", PROMPT,
     [("full 360° scan", "data"), ("trained model", "model.infer"), ("instances +\none token each", "model.infer"),
      ("text prompts\n(+ \"other\")", "tokens.vocab"), ("classes / any-text\nquery hits", "prompt")]),
)
#: the links between rows: (row, box of that row, box of the next row, label); dashed elbows
PIPELINE_LINKS = ((0, 6, 0, "its labels train the student"), (1, 5, 1, "its checkpoint"))


def _stage(r: int, i: int) -> str:
    """Box ``i`` of pipeline row ``r`` on one line (its gid's label)."""
    return " ".join(PIPELINE_ROWS[r][2][i][0].split())


def pipeline_figure():
    """SAL end to end (paper Fig. 2): the pseudo-label engine (blue), the student trained on its labels
    (green) and zero-shot prompting (orange), three rows of boxes, each naming the module that runs it
    (grey). Box gids are ``box:<text on one line>``; a link between rows is a dashed line
    (``elbow:<from>-><to>``) that ends in an arrow (``arrow:<from>-><to>``). Returns the figure."""
    w, h, gap_x, gap_y = 1.55, 0.72, 0.35, 1.25
    fig, ax = plt.subplots(figsize=(13.5, 4.6), dpi=100)
    for r, (title, colour, boxes) in enumerate(PIPELINE_ROWS):
        y = -r * gap_y
        ax.text(-0.12, y, title.replace(" (", "\n("), fontsize=9, fontweight="bold", va="center", ha="right")
        for i, (text, module) in enumerate(boxes):
            x = i * (w + gap_x)
            ax.add_patch(FancyBboxPatch((x, y - h / 2), w, h, boxstyle="round,pad=0.02,rounding_size=0.08",
                                        fc=colour, ec="0.35", lw=1.0, gid=f"box:{_stage(r, i)}"))
            ax.text(x + w / 2, y + 0.06, text, ha="center", va="center", fontsize=8.5)
            ax.text(x + w / 2, y - h / 2 + 0.09, module, ha="center", va="center", fontsize=6.5, color="0.4",
                    family="monospace")
            if i:
                ax.add_patch(FancyArrowPatch((x - gap_x, y), (x, y), arrowstyle="->", mutation_scale=12, lw=1.2,
                                             shrinkA=0, shrinkB=0, gid=f"arrow:{_stage(r, i - 1)}->{_stage(r, i)}"))
    # an elbow from the bottom of a box of one row to the top of a box of the next, between the rows
    for r, src, dst, label in PIPELINE_LINKS:
        x0, x1 = (src * (w + gap_x) + w / 2, dst * (w + gap_x) + w / 2)
        y0, y1 = -r * gap_y - h / 2 - 0.02, -(r + 1) * gap_y + h / 2 + 0.02
        ym = (y0 + y1) / 2
        ax.plot([x0, x0, x1], [y0, ym, ym], ls="--", lw=1.0, color="0.3",
                gid=f"elbow:{_stage(r, src)}->{_stage(r + 1, dst)}")
        ax.add_patch(FancyArrowPatch((x1, ym), (x1, y1), arrowstyle="->", mutation_scale=12, lw=1.0, ls="--",
                                     color="0.3", shrinkA=0, shrinkB=0,
                                     gid=f"arrow:{_stage(r, src)}->{_stage(r + 1, dst)}"))
        ax.text((x0 + x1) / 2, ym + 0.03, label, fontsize=8, color="0.3", ha="center", va="bottom")
    ax.set(xlim=(-2.0, 7 * (w + gap_x)), ylim=(-2 * gap_y - h / 2 - 0.1, h / 2 + 0.1))
    ax.axis("off")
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


# (from, to) of the architecture diagram
ARCHITECTURE_EDGES = (
    ("lidar points", "voxelisation"),
    ("voxelisation", "sparse U-Net"),
    ("sparse U-Net", "voxel features"),
    ("voxel features", "Transformer decoder"),
    ("learned queries", "Transformer decoder"),
    ("Transformer decoder", "mask head"),
    ("Transformer decoder", "objectness head"),
    ("Transformer decoder", "CLIP token head"),
    ("mask head", "Hungarian matching"),
    ("objectness head", "Hungarian matching"),
    ("pseudo-labels", "Hungarian matching"),
    ("Hungarian matching", "losses"),
    ("CLIP token head", "losses"),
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
    for a, b in ARCHITECTURE_EDGES:
        _arrow(ax, boxes[a], boxes[b], w, h)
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


def main(argv: list[str] | None = None) -> int:
    """Write the pipeline figure to the path given (default ``docs/pipeline.png``)."""
    import matplotlib
    matplotlib.use("Agg")
    argv = sys.argv[1:] if argv is None else argv
    out = argv[0] if argv else "docs/pipeline.png"
    pipeline_figure().savefig(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
