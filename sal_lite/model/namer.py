"""Segment namer (ours, not in the paper): each predicted segment's CLIP token from its own points.

Why. The paper's model reads a segment's token from its decoder query (§3.4). Our classroom
student's queries carry *where* an object is as much as *what* it is (the Fourier positions): the
tokens it predicts outside the camera frustum, where no pseudo-label ever gave it a target, name
poorly (close facades beside the car, seen face-on, come out as "other-vehicle"), and inside the
frustum they share an offset that the refit of the token head (:mod:`.token_refit`) only partly
removes. A segment's shape does not depend on its azimuth. The namer reads the segment alone, in
a frame turned about z so that its centroid lies straight ahead, and so sees a side facade as it
sees a facade ahead.

What. A PointNet (Qi et al. 2017, arXiv:1612.00593): a shared per-point MLP over ``set_points``
points drawn from the segment, max- and mean-pooled, joined with the segment's global features,
then an MLP to the token (unit length). Per point: offset from the centroid in the turned frame
(radial, tangential, up; metres), height z, remission; per segment: range and height of the
centroid, log of its point count, its standard deviation along the three turned axes (normalised with
the statistics of the fit's sets). Segments are named after the model has made them, so segments
(and class-agnostic PQ) are unchanged to the bit.

Fit (``refit-tokens``, after training): pairs (segment points, teacher token) from the training
scans' pseudo-labels — every labelled segment of ≥ ``min_points`` points, and every predicted
segment of the model that matches one (the pairs of the token-head refit, whose segments are the
ones the namer meets at inference) — fitted with the paper's token loss ``1 − cos``, AdamW, cosine
learning-rate decay, random point draws and mirror images (tangential axis) as augmentation.
Deterministic for a fixed seed on CPU; the draws at inference use a fixed seed per scan.

Calibration (ours). Fitted with ``1 − cos``, a namer unsure of a segment answers with the mean of the
tokens it might mean, and every segment's token carries the namer's mean token (its tokens over the
predicted segments of the training scans sit at mean pairwise cosine ≈ 0.40, the teacher's at 0.32);
the mean favours generic names ("other-vehicle" took 44 % of the building points outside the camera
on the development streets). At inference each token is moved onto the teacher's mean and its
deviation scaled, ``t ← normalise(m_teacher + a · (t − m_namer))``, with ``m_namer`` the namer's mean
token over every predicted segment of the training scans (one view each), ``m_teacher`` the mean teacher token of
their pseudo-labels and ``a`` = :data:`SHARPEN` (our assumption, chosen on development streets; both
means are fitted by ``refit-tokens`` on the training scans only, never on scans it is evaluated on).
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

POINT_FEATURES = 5    # radial, tangential, up offsets from the centroid (turned frame), height z, remission
GLOBAL_FEATURES = 6   # centroid range, centroid height, log point count, spread (std) along the 3 turned axes
SHARPEN = 1.5         # calibration: the scale of a token's deviation from the namer's mean (module docstring)


def segment_sets(points: np.ndarray, inst: np.ndarray, k: int, set_points: int,
                 rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Segments 1..k of one scan ((N, 4) points, (N,) ids 0..k) -> (sets (k, set_points, 5),
    globals (k, 6)), float32 (module docstring). Each set draws ``set_points`` of the segment's
    points in random order, without replacement where it has as many (a smaller segment's points
    repeat); ``rng`` defaults to a fixed seed, so one scan always gives the same sets. The globals are
    the whole segment's (the spread along each turned axis is its standard deviation). An empty
    segment id gives zeros."""
    rng = np.random.default_rng(0) if rng is None else rng
    points = np.asarray(points, np.float32)
    inst = np.asarray(inst, np.int64)
    if len(inst) == 0:
        return np.zeros((k, set_points, POINT_FEATURES), np.float32), np.zeros((k, GLOBAL_FEATURES), np.float32)
    counts = np.bincount(inst, minlength=k + 1)[:k + 1]
    n = np.maximum(counts[1:], 1).astype(np.float64)
    xyz = points[:, :3].astype(np.float64)

    def seg_mean(v):
        return np.bincount(inst, v, minlength=k + 1)[1:k + 1] / n
    c = np.stack([seg_mean(xyz[:, j]) for j in range(3)], 1)                  # (k, 3) centroids
    az = np.arctan2(c[:, 1], c[:, 0])
    ca, sa = np.cos(az), np.sin(az)
    cxx = seg_mean(xyz[:, 0] ** 2) - c[:, 0] ** 2
    cyy = seg_mean(xyz[:, 1] ** 2) - c[:, 1] ** 2
    cxy = seg_mean(xyz[:, 0] * xyz[:, 1]) - c[:, 0] * c[:, 1]
    czz = seg_mean(xyz[:, 2] ** 2) - c[:, 2] ** 2
    spread = np.sqrt(np.maximum(np.stack([ca * ca * cxx + 2 * ca * sa * cxy + sa * sa * cyy,    # radial
                                          sa * sa * cxx - 2 * ca * sa * cxy + ca * ca * cyy,    # tangential
                                          czz], 1), 0))
    order = np.argsort(inst + rng.random(len(inst)) * 0.5)                    # by segment, random within
    starts = np.cumsum(counts)[:k]                                            # first point of segments 1..k
    real = counts[1:] > 0
    within = np.arange(set_points)[None] % np.maximum(counts[1:], 1)[:, None]  # cycles through a small segment
    pick = order[np.minimum(starts[:, None] + within, len(order) - 1)]        # (an empty one: zeroed below)
    drawn = points[pick].astype(np.float64)
    d = drawn[..., :3] - c[:, None]
    cs, sn = ca[:, None], sa[:, None]
    loc = np.stack([cs * d[..., 0] + sn * d[..., 1], -sn * d[..., 0] + cs * d[..., 1], d[..., 2]], -1)
    sets = np.concatenate([loc, drawn[..., 2:4]], -1)
    glob = np.concatenate([np.hypot(c[:, 0], c[:, 1])[:, None], c[:, 2:3], np.log(n)[:, None], spread], 1)
    sets[~real], glob[~real] = 0, 0
    return sets.astype(np.float32), glob.astype(np.float32)


class SegmentNamer(nn.Module):
    """(sets (K, S, 5), globals (K, 6)) -> raw unit tokens (K, token_dim); :meth:`name_segments` gives
    the calibrated ones (module docstring)."""

    def __init__(self, token_dim: int, width: int = 256, hidden: int = 256, set_points: int = 128):
        super().__init__()
        self.token_dim, self.set_points = int(token_dim), int(set_points)
        self.point = nn.Sequential(nn.Linear(POINT_FEATURES, 64), nn.ReLU(), nn.Linear(64, 128), nn.ReLU(),
                                   nn.Linear(128, width))
        self.head = nn.Sequential(nn.Linear(2 * width + GLOBAL_FEATURES, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, self.token_dim))
        self.register_buffer("glob_mean", torch.zeros(GLOBAL_FEATURES))
        self.register_buffer("glob_std", torch.ones(GLOBAL_FEATURES))
        # calibration (module docstring); these defaults leave the tokens as they are
        self.register_buffer("namer_mean", torch.zeros(self.token_dim))
        self.register_buffer("teacher_mean", torch.zeros(self.token_dim))
        self.register_buffer("sharpen", torch.ones(()))

    def forward(self, sets: torch.Tensor, glob: torch.Tensor) -> torch.Tensor:
        """Raw unit tokens (before calibration: what the fit fits)."""
        f = self.point(sets)
        z = torch.cat([f.max(1).values, f.mean(1), (glob - self.glob_mean) / self.glob_std], 1)
        return F.normalize(self.head(z), dim=-1)

    def calibrate(self, tokens: torch.Tensor) -> torch.Tensor:
        """Raw unit tokens (K, D) -> calibrated unit tokens (module docstring)."""
        return F.normalize(self.teacher_mean + self.sharpen * (tokens - self.namer_mean), dim=-1)

    @torch.no_grad()
    def raw_tokens(self, sets: np.ndarray, glob: np.ndarray, batch: int = 4096) -> torch.Tensor:
        """Raw unit tokens (M, D) of ``sets`` (M, S, 5) / ``glob`` (M, 6), in batches."""
        dev = self.glob_mean.device
        if not len(sets):
            return torch.zeros((0, self.token_dim), device=dev)
        return torch.cat([self(torch.from_numpy(sets[i:i + batch]).to(dev), torch.from_numpy(glob[i:i + batch]).to(dev))
                          for i in range(0, len(sets), batch)])

    @torch.no_grad()
    def set_calibration(self, raw: torch.Tensor, teacher_tokens: np.ndarray, sharpen: float = SHARPEN) -> None:
        """Fit the calibration (module docstring): ``namer_mean`` = the mean of ``raw`` (the raw tokens of
        every predicted segment of the training scans, :meth:`raw_tokens`), ``teacher_mean`` = the mean of
        the unit ``teacher_tokens``, ``sharpen`` = ``sharpen`` (0: no calibration, tokens stay raw)."""
        if sharpen == 0:
            self.namer_mean.zero_()
            self.teacher_mean.zero_()
            self.sharpen.fill_(1.0)
            return
        if not len(raw) or not len(teacher_tokens):
            raise ValueError("namer calibration: no predicted segments or no teacher tokens")
        t = F.normalize(torch.as_tensor(np.ascontiguousarray(teacher_tokens, np.float32)), dim=1)
        self.namer_mean.copy_(raw.double().mean(0).float())
        self.teacher_mean.copy_(t.double().mean(0).float())
        self.sharpen.fill_(float(sharpen))

    @torch.no_grad()
    def name_segments(self, points: np.ndarray, inst: np.ndarray, k: int) -> np.ndarray:
        """Calibrated tokens (k, token_dim) float32 of segments 1..k of one scan (fixed-seed draws)."""
        if k == 0:
            return np.zeros((0, self.token_dim), np.float32)
        sets, glob = segment_sets(points, inst, k, self.set_points)
        return self.calibrate(self.raw_tokens(sets, glob)).cpu().numpy().astype(np.float32)


def fit_namer(sets: np.ndarray, glob: np.ndarray, tokens: np.ndarray, set_points: int = 128, steps: int = 3000,
              lr: float = 1e-3, batch: int = 128, weight_decay: float = 1e-4, seed: int = 0,
              progress: bool = False) -> SegmentNamer:
    """A fresh :class:`SegmentNamer` fitted to unit ``tokens`` (M, D) from ``sets`` (M, S ≥ set_points, 5)
    and ``glob`` (M, 6) with ``1 − cos`` (module docstring); each step draws ``set_points`` of a set's
    S points and mirrors half of the sets. Deterministic for a fixed ``seed`` on CPU."""
    from tqdm import tqdm
    if len(sets) == 0:
        raise ValueError("fit_namer: no (segment, token) pairs")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    t = F.normalize(torch.from_numpy(np.ascontiguousarray(tokens, np.float32)), dim=1)
    x = torch.from_numpy(np.ascontiguousarray(sets, np.float32))
    g = torch.from_numpy(np.ascontiguousarray(glob, np.float32))
    namer = SegmentNamer(t.shape[1], set_points=set_points)
    namer.glob_mean.copy_(g.mean(0))
    namer.glob_std.copy_(g.std(0) + 1e-3)
    opt = torch.optim.AdamW(namer.parameters(), lr=lr, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    S = x.shape[1]
    for _ in tqdm(range(steps), desc="namer: fit", unit="step", disable=not progress):
        idx = torch.from_numpy(rng.integers(0, len(x), batch))
        pick = torch.from_numpy(rng.integers(0, S, (batch, set_points)))
        xb = torch.gather(x[idx], 1, pick[..., None].expand(-1, -1, x.shape[2]))
        xb[torch.from_numpy(rng.random(batch) < 0.5), :, 1] *= -1                # mirror: tangential axis
        loss = (1 - (namer(xb, g[idx]) * t[idx]).sum(1)).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
    return namer.eval()
