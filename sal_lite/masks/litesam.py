"""LiteSAM: a small promptable, class-agnostic segmenter with SAM's interface (paper §3.2, Alg. 1 L6).

The offline stand-in for SAM (Kirillov et al., "Segment Anything", ICCV 2023), in the
same three pieces, each much smaller (≈ 1 M parameters instead of ≈ 640 M):

1. **Image encoder**, run once per image: a small U-Net over the RGB image at half
   resolution (plus one channel with the row's relative height, a horizon prior)
   giving ``C``-channel features at stride 4 of the full image (SAM: ViT, stride 16).
2. **Prompt encoder** for point prompts: random-Fourier positional encoding of the
   point (as SAM) + a learned point embedding + the image feature under the point.
3. **Mask decoder**: from the prompt token, for each of **three granularities**
   (sub-part, part, whole: SAM's "multimask" outputs) a dynamic kernel ``k_l`` and
   relative-position weights ``w_l`` (the two curvatures kept positive); the mask logit at stride-4 pixel x is

   $$ z_l(x) = \\tau_l\\,(k_l + E_l(p))\\cdot E_l(x) + w_l\\cdot\\phi\\!\\left(\\tfrac{x-p}{s}\\right) + b_l ,
      \\qquad \\phi(d) = (d_x, d_y, -d_x^2, -d_y^2), $$

   with ``E_l`` a per-granularity unit-length pixel embedding (``D`` channels), ``τ_l`` a
   learned scale and ``p`` the prompt;
   the ``E_l(p)·E_l(x)`` term starts the kernel as "pixels that look like the clicked
   one", the relative-position term is a locality prior (docs/design.md §7: it is what a small
   model needs most). An **IoU head** predicts each mask's IoU with its target (SAM's
   ``iou_predictions``), used by the automatic mask generator (:mod:`.amg`) to filter.

Interface (SAM's ``SamPredictor``): :meth:`LiteSAM.encode` an image once, then
:meth:`LiteSAM.decode` any number of point prompts in batches: logits ``(P, 3, h, w)``
at stride 4 and IoU predictions ``(P, 3)``; :func:`upsample_logits` brings logits to the
image size. Trained by :mod:`.litesam_train` (``python -m sal_lite train-sam``) on
synthetic images only; weights ship in ``sal_lite/assets/litesam.pt`` and load with
``torch.load(weights_only=True)`` (:func:`load_litesam`).

Honest differences from SAM: it knows only the synthetic street world it was trained on
(on real photographs bring SAM's weights: backend ``sam``); its masks are computed at
stride 4 and upsampled (SAM: stride 4 too, from 256×256 low-res masks); no box or mask
prompts; it was trained with all three nested targets known per click, so each output
is supervised by its own granularity (SAM's SA-1B has one mask per click, hence SAM's
best-of-three loss; :mod:`.litesam_train` documents the choice).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .records import check_image

ARCH = "litesam-v3"
ARCHS_READ = ("litesam-v2", "litesam-v3")   # v2: short-range affinities only (long_range = ())


@dataclass(frozen=True)
class LiteSAMConfig:
    """Architecture sizes (all ours; SAM's ViT-H has 632 M encoder parameters)."""

    widths: tuple = (24, 48, 80, 112, 144)  # encoder channels at strides 2, 4, 8, 16, 32 of the half image
    feat: int = 64           # C: decoder feature channels at stride 2 of the half image (4 of the full)
    embed: int = 32          # D: pixel-embedding channels per granularity
    token: int = 128         # prompt-token width
    pe_freqs: int = 16       # random Fourier features of the point position (SAM: 128)
    rel_scale: float = 24.0  # s: relative-position unit, in stride-4 pixels
    input_scale: float = 0.5  # images are reduced to this fraction before the encoder
    long_range: tuple = (4, 12)  # extra affinity offsets (stride-4 px) beside the neighbour's (1)


def _cbr(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class _Res(nn.Module):
    """Two 3×3 conv-BN layers with a skip connection (He et al., 2016)."""

    def __init__(self, c: int, dilation: int = 1):
        super().__init__()
        self.a = nn.Sequential(nn.Conv2d(c, c, 3, 1, dilation, dilation, bias=False), nn.BatchNorm2d(c),
                               nn.ReLU(inplace=True), nn.Conv2d(c, c, 3, 1, dilation, dilation, bias=False),
                               nn.BatchNorm2d(c))

    def forward(self, x):
        return F.relu(x + self.a(x))


class ImageEncoder(nn.Module):
    """(B, 4, H, W) half-resolution RGB + row height -> (B, C, H/2, W/2) features (U-Net)."""

    def __init__(self, cfg: LiteSAMConfig):
        super().__init__()
        w = cfg.widths
        self.stem = nn.Sequential(_cbr(4, w[0], 2), _cbr(w[0], w[0]))                     # /2
        self.down = nn.ModuleList([nn.Sequential(_cbr(w[i], w[i + 1], 2), _Res(w[i + 1]),
                                                 *([_Res(w[i + 1], 2)] if i >= 2 else []))
                                   for i in range(len(w) - 1)])                              # /4 ... /32
        self.context = nn.Linear(w[-1], w[-1])                                               # global pooling
        self.lat = nn.ModuleList([nn.Conv2d(c, cfg.feat, 1) for c in w[:-1]])
        self.top = nn.Conv2d(w[-1], cfg.feat, 1)
        self.smooth = nn.ModuleList([_cbr(cfg.feat, cfg.feat) for _ in w[:-1]])

    def forward(self, x):
        skips = [self.stem(x)]
        for d in self.down:
            skips.append(d(skips[-1]))
        top = skips.pop()
        top = top + self.context(top.mean((2, 3)))[:, :, None, None]
        y = self.top(top)
        for lat, sm, s in zip(reversed(self.lat), reversed(self.smooth), reversed(skips)):
            y = sm(lat(s) + F.interpolate(y, size=s.shape[-2:], mode="bilinear", align_corners=False))
        return y                                                                             # (B, C, H/2, W/2)


class LiteSAM(nn.Module):
    """The promptable segmenter (see the module docstring). Coordinates are full-image pixels (x, y)."""

    def __init__(self, cfg: LiteSAMConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or LiteSAMConfig()
        self.encoder = ImageEncoder(cfg)
        self.embed = nn.Conv2d(cfg.feat, 3 * cfg.embed, 1)                       # E_l, l = sub, part, whole
        self.register_buffer("pe_matrix", torch.randn(2, cfg.pe_freqs, generator=torch.Generator().manual_seed(0)))
        self.point_embed = nn.Parameter(torch.zeros(cfg.token))                  # learned "point prompt" embedding
        self.token = nn.Sequential(nn.Linear(cfg.feat + 3 * cfg.embed + 2 * cfg.pe_freqs, cfg.token), nn.ReLU(),
                                   nn.Linear(cfg.token, cfg.token), nn.ReLU())
        self.kernel = nn.Linear(cfg.token, 3 * cfg.embed)
        self.rel = nn.Linear(cfg.token, 3 * 5)                                   # w_l (4) and b_l per level
        self.iou = nn.Sequential(nn.Linear(cfg.token, cfg.token), nn.ReLU(), nn.Linear(cfg.token, 3))
        self.logit_scale = nn.Parameter(torch.full((3,), 10.0))                  # τ_l: similarity -> logit
        self.offsets = (1,) + tuple(int(d) for d in cfg.long_range)                # affinity offsets d
        self.affinity = nn.Sequential(_cbr(cfg.feat, cfg.feat),                  # A_l(d) right / down
                                      nn.Conv2d(cfg.feat, 3 * 2 * len(self.offsets), 3, 1, 1))
        nn.init.zeros_(self.kernel.weight)
        nn.init.zeros_(self.kernel.bias)

    # --- image side -------------------------------------------------------------------------
    def encode(self, x: torch.Tensor) -> dict:
        """(B, 4, H, W) network input (:func:`prepare_image`) -> image state for :meth:`decode`:
        ``feat`` (B, C, h, w) and ``emb`` (B, 3, D, h, w), stride 4 of the full image."""
        feat = self.encoder(x)
        B, _, h, w = feat.shape
        emb = F.normalize(self.embed(feat).view(B, 3, self.cfg.embed, h, w), dim=2)
        aff = self.affinity(feat).view(B, 3, 2 * len(self.offsets), h, w)         # logits: same region as the
        return {"feat": feat, "emb": emb, "aff": aff, "offsets": self.offsets,     # pixel d to the right / below
                "stride": 1.0 / (self.cfg.input_scale * 0.5)}

    # --- prompt side ------------------------------------------------------------------------
    def _sample(self, t: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
        """Bilinear samples of (B, K, h, w) at grid (B, P, 2) in [-1, 1] -> (B, P, K)."""
        return F.grid_sample(t, grid[:, :, None, :], mode="bilinear", align_corners=False)[..., 0].transpose(1, 2)

    def decode(self, state: dict, points: torch.Tensor, image_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
        """Masks for point prompts.

        ``points`` (B, P, 2) float full-image pixel coordinates (x, y) (pixel centres at +0.5);
        ``image_size`` (H, W) of the full image. Returns logits (B, P, 3, h, w) at stride 4
        (levels sub-part, part, whole) and IoU predictions (B, P, 3) in [0, 1].

        The locality prior is a quadratic in (x - p) with negative curvature (a Gaussian in
        probability), so it is folded into the kernel product: five basis maps
        (X², X, Y², Y, 1 in units of ``s``) with per-prompt coefficients, one matrix product
        for everything.
        """
        feat, emb, stride = state["feat"], state["emb"], state["stride"]
        B, _, h, w = feat.shape
        H, W = image_size
        D = self.cfg.embed
        grid = torch.stack([points[..., 0] / W * 2 - 1, points[..., 1] / H * 2 - 1], -1)   # (B, P, 2)
        f_p = self._sample(feat, grid)                                                      # (B, P, C)
        e_p = self._sample(emb.flatten(1, 2), grid)                                         # (B, P, 3D)
        proj = (grid @ self.pe_matrix) * (2 * math.pi)
        pe = torch.cat([proj.sin(), proj.cos()], -1)                                        # (B, P, 2F)
        tok = self.token(torch.cat([f_p, e_p, pe], -1)) + self.point_embed                  # (B, P, T)
        P = tok.shape[1]
        k = (self.kernel(tok) + e_p).view(B, P, 3, D) * self.logit_scale[:, None]          # (B, P, 3, D)
        s = self.cfg.rel_scale * stride
        px, py = (points[..., 0] / s)[..., None], (points[..., 1] / s)[..., None]           # (B, P, 1)
        r = self.rel(tok).view(B, P, 3, 5)
        a, b, e = r[..., 0], r[..., 1], r[..., 4]
        c, d = -F.softplus(r[..., 2]), -F.softplus(r[..., 3])                               # curvatures < 0
        coef = torch.stack([c, a - 2 * c * px, d, b - 2 * d * py,
                            e - a * px - b * py + c * px ** 2 + d * py ** 2], -1)           # (B, P, 3, 5)
        X = ((torch.arange(w, dtype=feat.dtype) + 0.5) * stride / s)[None, :].expand(h, w)
        Y = ((torch.arange(h, dtype=feat.dtype) + 0.5) * stride / s)[:, None].expand(h, w)
        basis = torch.stack([X ** 2, X, Y ** 2, Y, torch.ones_like(X)]).flatten(1)         # (5, h*w)
        K = torch.cat([k, coef], -1)                                                        # (B, P, 3, D+5)
        M = torch.cat([emb.flatten(3), basis[None, None].expand(B, 3, 5, h * w)], 2)        # (B, 3, D+5, h*w)
        z = torch.einsum("bplk,blkn->bpln", K, M).view(B, P, 3, h, w)
        return z, torch.sigmoid(self.iou(tok))

    def components(self, state: dict, threshold: float = 0.0) -> np.ndarray:
        """(3, h, w) int region ids of the first image: per granularity, the connected
        components of the stride-4 grid whose neighbour links have affinity logit > ``threshold``
        (the *affinity decoder*: a click's mask is the component under it)."""
        from .regions import link_components
        aff = state["aff"][0].double().numpy()                                     # (3, 2·offsets, h, w)
        limit = 1.0 / (1.0 + np.exp(threshold))                                   # logit > t <=> σ(−logit) < σ(−t)
        return np.stack([link_components(1.0 / (1.0 + np.exp(aff[l, 0, :, :-1])),
                                         1.0 / (1.0 + np.exp(aff[l, 1, :-1, :])), limit) for l in range(3)])

    def forward(self, x, points, image_size):
        return self.decode(self.encode(x), points, image_size)


def prepare_image(image: np.ndarray, scale: float = 0.5, pad_to: int = 32) -> tuple[torch.Tensor, tuple[int, int]]:
    """(H, W, 3) uint8 RGB -> network input (1, 4, h', w') float32 and the reduced size (h, w).

    The image is reduced by ``scale`` with area averaging, normalised to about zero mean /
    unit range, given a fourth channel = row height in [-1, 1] of the *full* image, and
    zero-padded at the bottom/right to a multiple of ``pad_to``.
    """
    image = check_image(image)
    H, W = image.shape[:2]
    w, h = int(round(W * scale)), int(round(H * scale))
    small = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA) if (w, h) != (W, H) else image
    return to_input(small, 0, H, scale, pad_to), (h, w)


def to_input(small: np.ndarray, y0: float, full_height: int, scale: float, pad_to: int = 32) -> torch.Tensor:
    """(h, w, 3) uint8 working-size image whose first row is full-image row ``y0`` -> (1, 4, h', w')."""
    h, w = small.shape[:2]
    x = torch.from_numpy(np.ascontiguousarray(small)).permute(2, 0, 1).float() / 127.5 - 1.0
    rows = ((torch.arange(h, dtype=torch.float32) + 0.5) / scale + y0) / full_height * 2 - 1
    x = torch.cat([x, rows[None, :, None].expand(1, h, w)], 0)
    ph, pw = (-h) % pad_to, (-w) % pad_to
    return F.pad(x, (0, pw, 0, ph))[None]


def upsample_logits(logits: torch.Tensor, stride: float, image_size: tuple[int, int]) -> torch.Tensor:
    """(..., h, w) stride-``stride`` logits -> (..., H, W) logits at the image's pixel centres (bilinear)."""
    H, W = image_size
    lead = logits.shape[:-2]
    z = logits.reshape(-1, 1, *logits.shape[-2:])
    h, w = int(math.ceil(H / stride)), int(math.ceil(W / stride))
    z = z[..., :h, :w]
    z = F.interpolate(z, scale_factor=stride, mode="bilinear", align_corners=False)[..., :H, :W]
    return z.reshape(*lead, H, W)


def upsample_partition(lab: np.ndarray, stride: float, image_size: tuple[int, int]) -> np.ndarray:
    """(h, w) int region ids (>= 1) at stride ``stride`` -> (H, W) int32 ids at the image's pixels, 0 = none.

    Exactly the masks that thresholding :func:`upsample_logits` of each region's indicator
    logits (``8·[lab == r] − 4``) at 0 gives, for every region at once: a pixel gets region r
    when r's cells carry more than half of its four bilinear weights (at most one region can),
    else 0. Bilinear weights at an integer stride are multiples of 1 / (2·stride) per axis, so
    both computations are exact and agree to the pixel (tests/test_litesam.py checks it
    against ``upsample_logits``). Integer strides only (LiteSAM's is 4).
    """
    s = int(round(stride))
    if s != stride or s < 1:
        raise ValueError(f"upsample_partition: expected an integer stride, got {stride}")
    H, W = image_size
    h, w = int(math.ceil(H / s)), int(math.ceil(W / s))
    lab = np.asarray(lab)[:h, :w]

    def axis(n_in: int, n_out: int):
        # torch's bilinear source index (align_corners=False): (o + 0.5) / s - 0.5, clamped at 0,
        # here in units of 1 / (2 s): integer numerators, weights (2s - f, f) out of 2s
        num = np.maximum(2 * np.arange(n_out) + 1 - s, 0)
        i0 = num // (2 * s)
        f = num - i0 * 2 * s
        return i0, np.minimum(i0 + 1, n_in - 1), 2 * s - f, f

    y0, y1, wy0, wy1 = axis(lab.shape[0], H)
    x0, x1, wx0, wx1 = axis(lab.shape[1], W)
    labs = [lab[y0][:, x0], lab[y0][:, x1], lab[y1][:, x0], lab[y1][:, x1]]
    out = np.where((labs[0] == labs[1]) & (labs[0] == labs[2]) & (labs[0] == labs[3]), labs[0], 0).astype(np.int32)
    mixed = np.nonzero(out == 0)                             # pixels whose four cells are not one region
    ry, rx = mixed
    labs = [lb[mixed] for lb in labs]
    wts = [wy0[ry] * wx0[rx], wy0[ry] * wx1[rx], wy1[ry] * wx0[rx], wy1[ry] * wx1[rx]]   # out of 4 s²
    for k in range(4):
        share = sum(wt * (lb == labs[k]) for lb, wt in zip(labs, wts))
        win = 2 * share > 4 * s * s
        out[ry[win], rx[win]] = labs[k][win]
    return out


def save_litesam(model: LiteSAM, path: str | Path, meta: dict) -> None:
    """Write weights + config + ``meta`` as plain tensors / containers (loadable weights-only), atomically."""
    from ..utils import atomic_write
    import io

    buf = io.BytesIO()
    torch.save({"arch": ARCH, "config": {k: list(v) if isinstance(v, tuple) else v
                                          for k, v in asdict(model.cfg).items()},
                "state_dict": model.state_dict(), "meta": meta}, buf)
    atomic_write(Path(path), buf.getvalue())


def default_checkpoint() -> Path:
    """The shipped weights: ``sal_lite/assets/litesam.pt`` (:func:`sal_lite.data.samples.asset`)."""
    from ..data.samples import asset
    return asset("litesam.pt", must_exist=False)


def load_litesam(path: str | Path | None = None) -> tuple[LiteSAM, dict]:
    """(model in eval mode, meta) from a LiteSAM checkpoint (default: the shipped one).

    Loads with ``torch.load(weights_only=True)``: a file holding anything but tensors and
    plain containers is refused. A missing file, a corrupt file or a checkpoint of another
    model raises ``FileNotFoundError`` / ``ValueError`` naming the file and what was expected.
    """
    from ..utils import load_checkpoint
    path = Path(path) if path is not None else default_checkpoint()
    if not path.exists():
        raise FileNotFoundError(f"{path}: LiteSAM checkpoint not found (rebuild it with "
                                f"`python -m sal_lite train-sam --seed 0`)")
    ck = load_checkpoint(path, "LiteSAM checkpoint")
    if ck.get("arch") not in ARCHS_READ:
        raise ValueError(f"{path}: expected a LiteSAM checkpoint (arch {ARCH!r}), got arch "
                         f"{ck.get('arch')!r} (is this another model's checkpoint?)")
    conf = dict(ck["config"])
    if ck["arch"] == "litesam-v2":
        conf.setdefault("long_range", ())
    cfg = LiteSAMConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in conf.items()})
    model = LiteSAM(cfg)
    try:
        model.load_state_dict(ck["state_dict"])
    except RuntimeError as e:
        raise ValueError(f"{path}: LiteSAM weights do not fit {ARCH} "
                         f"({str(e).splitlines()[0][:200]})") from None
    return model.eval(), dict(ck.get("meta", {}))
