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


def test_pipeline_rows_in_order_and_chained():
    """Three rows (engine 7, student 6, prompting 5 boxes), each a chain left to right, the engine's last box
    feeding the student's pseudo-labels and the losses' checkpoint feeding the trained model."""
    fig = diagrams.pipeline_figure()
    labels = diagrams.box_labels(fig)
    rows = [[" ".join(t.split()) for t, _ in boxes] for _, _, boxes in diagrams.PIPELINE_ROWS]
    assert [len(r) for r in rows] == [7, 6, 5] and labels == sum(rows, [])
    assert rows[0][:2] == ["camera image", "SAM masks"] and rows[0][-1] == "fuse cameras"
    assert rows[1][0] == "pseudo-labels (frustum only)" and rows[2][0] == "full 360° scan"
    chains = [p for r in rows for p in zip(r, r[1:])]
    links = [("fuse cameras", "pseudo-labels (frustum only)"), ("losses: obj, mask, Dice, token", "trained model")]
    assert diagrams.arrow_pairs(fig) == chains + links                     # no skipped stage, no extra arrow
    for a, b in chains:
        _ends_inside(fig, a, b)
    ps = _patches(fig)
    elbows = {ln.get_gid(): ln.get_xydata() for ln in fig.axes[0].lines}
    for a, b in links:                      # dashed elbow down from a's box, then the arrow down into b's box
        (x0, y0), (xe, ye) = elbows[f"elbow:{a}->{b}"][[0, -1]]
        (xa, ya), (x1, y1) = ps[f"arrow:{a}->{b}"]._posA_posB
        box_a, box_b = ps[f"box:{a}"], ps[f"box:{b}"]
        assert box_a.get_x() < x0 < box_a.get_x() + box_a.get_width() and y0 < box_a.get_y()
        assert (xe, ye) == (xa, ya) and xa == x1 and box_b.get_x() < x1 < box_b.get_x() + box_b.get_width()
        assert y1 > box_b.get_y() + box_b.get_height() - 1e-3 and ya > y1 and y0 > ya
    for a, b in chains:                                                     # in a row: rightwards, level
        (x0, y0), (x1, y1) = ps[f"arrow:{a}->{b}"]._posA_posB
        assert x1 > x0 and y0 == y1
    texts = {t.get_text() for t in fig.axes[0].texts}
    assert {m for _, _, boxes in diagrams.PIPELINE_ROWS for _, m in boxes} <= texts   # each box names its module


def test_pipeline_command_writes_png(tmp_path):
    """``python -m sal_lite.viz.diagrams docs/pipeline.png`` (the README's figure) writes a PNG."""
    out = tmp_path / "p.png"
    assert diagrams.main([str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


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
