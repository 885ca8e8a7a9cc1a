"""The SAL pipeline as a diagram (paper §3, Fig. 2; docs/design.md §1): the pseudo-label engine, the
student model trained on its labels, and zero-shot prompting, each box naming the module that runs it.

    python -m sal_lite.viz.pipeline docs/pipeline.png      # the figure of the README and notebook 00
"""
from __future__ import annotations

import sys

import matplotlib.pyplot as plt
from matplotlib.patches import FancyBboxPatch

#: rows of the diagram: (title, colour, [(box text, module), ...]); arrows run left to right in a row
ROWS = (
    ("pseudo-label engine (paper Alg. 1)", "#dbe9f6",
     [("camera image", "data"), ("SAM masks", "masks"), ("flatten:\nNMS by area", "masks.flatten"),
      ("one CLIP token\nper mask", "tokens.crops"), ("unproject\nto lidar points", "lidar.unproject"),
      ("replace with\nDBSCAN clusters", "lidar.refine"), ("fuse cameras", "lidar.fusion")]),
    ("student model (paper §3.4)", "#e3f1df",
     [("pseudo-labels\n(frustum only)", "lidar.pseudo_io"), ("FrankenFrustum", "model.augment"),
      ("sparse U-Net", "model.backbone"), ("Transformer\ndecoder", "model.decoder"),
      ("Hungarian\nmatching", "model.matching"), ("losses: obj, mask,\nDice, token", "model.losses")]),
    ("zero-shot prompting (paper §4.3)", "#fbe5d6",
     [("full 360° scan", "data"), ("trained model", "model.infer"), ("instances +\none token each", "model.infer"),
      ("text prompts\n(+ \"other\")", "tokens.vocab"), ("classes / any-text\nquery hits", "prompt")]),
)


def pipeline_figure():
    """The diagram as a matplotlib figure (three rows of boxes with arrows; module names in grey)."""
    w, h, gap_x, gap_y = 1.55, 0.72, 0.35, 1.25
    fig, ax = plt.subplots(figsize=(13.5, 4.6), dpi=100)
    for r, (title, colour, boxes) in enumerate(ROWS):
        y = -r * gap_y
        ax.text(-0.12, y, title.replace(" (", "\n("), fontsize=9, fontweight="bold", va="center", ha="right")
        for i, (text, module) in enumerate(boxes):
            x = i * (w + gap_x)
            ax.add_patch(FancyBboxPatch((x, y - h / 2), w, h, boxstyle="round,pad=0.02,rounding_size=0.08",
                                        fc=colour, ec="0.35", lw=1.0))
            ax.text(x + w / 2, y + 0.06, text, ha="center", va="center", fontsize=8.5)
            ax.text(x + w / 2, y - h / 2 + 0.09, module, ha="center", va="center", fontsize=6.5, color="0.4",
                    family="monospace")
            if i:
                ax.annotate("", (x, y), (x - gap_x, y), arrowprops=dict(arrowstyle="->", lw=1.2))
    # the engine's labels train the student; the student's checkpoint is the prompted model: an elbow
    # from the bottom of a box of one row to the top of a box of the next, between the rows
    for r, (src, dst, label) in enumerate(((6, 0, "its labels train the student"), (5, 1, "its checkpoint"))):
        x0, x1 = (src * (w + gap_x) + w / 2, dst * (w + gap_x) + w / 2)
        y0, y1 = -r * gap_y - h / 2 - 0.02, -(r + 1) * gap_y + h / 2 + 0.02
        ym = (y0 + y1) / 2
        ax.plot([x0, x0, x1], [y0, ym, ym], ls="--", lw=1.0, color="0.3")
        ax.annotate("", (x1, y1), (x1, ym), arrowprops=dict(arrowstyle="->", lw=1.0, ls="--", color="0.3"))
        ax.text((x0 + x1) / 2, ym + 0.03, label, fontsize=8, color="0.3", ha="center", va="bottom")
    ax.set(xlim=(-2.0, 7 * (w + gap_x)), ylim=(-2 * gap_y - h / 2 - 0.1, h / 2 + 0.1))
    ax.axis("off")
    fig.tight_layout()
    return fig


def main(argv: list[str] | None = None) -> int:
    """Write the diagram to the path given (default ``docs/pipeline.png``)."""
    import matplotlib
    matplotlib.use("Agg")
    argv = sys.argv[1:] if argv is None else argv
    out = argv[0] if argv else "docs/pipeline.png"
    pipeline_figure().savefig(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
