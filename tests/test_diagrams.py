"""Tests of the block diagrams (sal_lite.viz.diagrams): the boxes the notebooks' captions name, in order,
joined by the arrows the method has, each arrow leaving its source box and entering its target."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from sal_lite.model.presets import CLASSROOM  # noqa: E402
from sal_lite.viz import diagrams  # noqa: E402


@pytest.fixture(autouse=True)
def _close():
    yield
    plt.close("all")


def _patches(fig):
    return {p.get_gid(): p for ax in fig.axes for p in ax.patches if p.get_gid()}


def _ends_inside(fig, src: str, dst: str, tol: float = 1e-3):
    """The arrow's path starts on the border of box ``src`` and ends on the border of box ``dst`` (data units)."""
    ps = _patches(fig)
    arrow = ps[f"arrow:{src}->{dst}"]
    (x0, y0), (x1, y1) = arrow._posA_posB
    for (x, y), name in (((x0, y0), src), ((x1, y1), dst)):
        b = ps[f"box:{name}"]
        bx, by, bw, bh = b.get_x(), b.get_y(), b.get_width(), b.get_height()
        assert bx - tol <= x <= bx + bw + tol and by - tol <= y <= by + bh + tol, (name, (x, y), (bx, by, bw, bh))


def test_pipeline_stages_in_order_and_chained():
    fig = diagrams.pipeline_figure()
    labels = diagrams.box_labels(fig)
    assert labels == ["camera image", "SAM masks", "flattening", "CLIP tokens", "unprojection", "DBSCAN",
                      "pseudo-labels", "student", "text prompts"]
    assert diagrams.arrow_pairs(fig) == list(zip(labels, labels[1:]))        # one chain, no skipped stage
    for a, b in zip(labels, labels[1:]):
        _ends_inside(fig, a, b)
    texts = {t.get_text() for t in fig.axes[0].texts}
    assert set(labels) <= texts                                             # every box is labelled


def test_pipeline_snake_layout():
    boxes = diagrams.pipeline_boxes()
    top, bottom = boxes[:5], boxes[5:]
    assert [b.x for b in top] == sorted(b.x for b in top)                   # top row left to right
    assert [b.x for b in bottom] == sorted((b.x for b in bottom), reverse=True)   # bottom row back
    assert top[-1].x == bottom[0].x and top[-1].y > bottom[0].y             # unprojection directly above DBSCAN


def test_architecture_flow_and_sizes():
    fig = diagrams.architecture_figure(CLASSROOM.model, token_dim=128)
    labels = diagrams.box_labels(fig)
    order = ["lidar points", "voxelisation", "sparse U-Net", "voxel features", "Transformer decoder"]
    assert [l for l in labels if l in order] == order
    pairs = diagrams.arrow_pairs(fig)
    for a, b in zip(order, order[1:]):                                      # the forward pass is a chain
        assert (a, b) in pairs
        _ends_inside(fig, a, b)
    heads = ("mask head", "objectness head", "CLIP token head")
    assert all(("Transformer decoder", h) in pairs for h in heads)
    assert ("learned queries", "Transformer decoder") in pairs
    # matching is class-agnostic (App. A.2): masks and objectness enter it, tokens only the loss
    assert ("mask head", "Hungarian matching") in pairs and ("objectness head", "Hungarian matching") in pairs
    assert ("CLIP token head", "Hungarian matching") not in pairs and ("CLIP token head", "losses") in pairs
    assert ("Hungarian matching", "losses") in pairs and ("voxel features", "mask head") in pairs
    texts = " ".join(t.get_text() for t in fig.axes[0].texts)
    m = CLASSROOM.model
    assert f"({m.num_queries}, 128), unit norm" in texts                   # the preset's sizes fill the shapes
    assert "-".join(map(str, m.channels)) in texts and f"{m.num_layers} layers" in texts


def test_architecture_symbolic_without_config():
    texts = " ".join(t.get_text() for t in diagrams.architecture_figure().axes[0].texts)
    assert "(Q, D), unit norm" in texts and "L layers" in texts
