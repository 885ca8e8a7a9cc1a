"""Presets of the SAL zero-shot model and its training (paper App. A.2, Table A.1).

``paper`` records Table A.1 ("SAL hyperparameters", zero-shot model part); values the
paper does not state (it defers to MaskPLS, Marcuzzi et al., RA-L 2023) are our assumptions,
each marked "assumed ... (not in Table A.1)".
``classroom`` is small enough to train in minutes on two CPU cores. The token dimension is
never part of a preset: it comes from the training labels (the token encoder in use).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace


@dataclass(frozen=True)
class ModelConfig:
    voxel_size: float        # metres, input voxel edge
    channels: tuple          # U-Net channels per level (stride 1, 2, 4, ...)
    blocks: int              # residual blocks per U-Net level
    d_model: int             # decoder width
    heads: int               # attention heads
    num_queries: int         # Q learned object queries
    num_layers: int          # L decoder layers (masked cross-attn -> self-attn -> FFN)
    ffn_dim: int             # decoder FFN hidden size
    coord_scale: float = 50.0  # metres; xyz / coord_scale feeds the voxel features and positions
    pos_freqs: int = 0       # 0: positions enter the MLP encodings as xyz; F > 0: as F Fourier frequencies per axis
                             # (sin, cos; wavelengths from 2·coord_scale down to pos_min_wavelength, geometric)
    pos_min_wavelength: float = 2.0  # metres, shortest Fourier wavelength (used when pos_freqs > 0)
    final_token_head: bool = False  # ours (not in the paper): the last decoder layer's CLIP token comes from a head
                                    # of its own; the shared head (deep supervision) still serves the earlier layers
    segment_namer: int = 0  # ours: > 0, each segment's token comes from the segment namer (model.namer), which reads
                            # this many of its points; fitted by refit-tokens after training, never by train (0 = off)


@dataclass(frozen=True)
class TrainConfig:
    lr: float
    epochs: int
    lr_drop: int             # epoch at which lr is multiplied by 0.1
    batch_size: int
    loss_weights: tuple      # (obj, mask BCE, dice, token, token_aux)
    loss_points: int         # points sampled per scan for mask BCE + Dice (MaskPLS)
    min_target_points: int = 50  # segments with fewer points are not targets (SemanticKITTI evaluator min_points 50; not in
                                 # Table A.1; the classroom preset says 10)
    max_targets: int = 0         # at most this many targets per cloud, the largest (0 = all); paper Table 1
                                 # "# Queries / # Inst. 300 / 100" for the FrankenFrustum rows; which 100 is assumed
    drop_non_targets: bool = False  # segments that are not targets (min_target_points, max_targets) leave the
                                    # cloud with the unlabelled points; False: they stay, negatives of every mask
    frustum_filter: bool = True  # remove unlabelled points before training (paper §3.4); False = "naive" (kept as background)
    franken_p: float = 0.5   # probability of FrankenFrustum on a partially labelled scan (both presets: 1.0)
    franken_mix_p: float = 0.5  # probability that copies come from other scans ("mix")
    seq_labels: int = 0          # our addition (off in both presets; the label factorial's recipe): > 0 labels each
                                 # partially labelled scan's unlabelled points from the frustum labels of the scans up
                                 # to this many before / after it, moved by the poses (model.propagate; 0 = off)
    seq_radius: float = 0.5      # metres: a carried-over label reaches points this close to a labelled one
    rot: bool = True         # random rotation about z
    flip: bool = True        # random x / y flips
    scale: tuple = (0.95, 1.05)   # uniform scale range
    translate: float = 0.2   # metres, std of a random xyz translation
    weight_decay: float = 1e-4   # AdamW decay (assumed; not in Table A.1)
    grad_clip: float = 1.0       # max gradient norm (assumed; not in Table A.1)
    seed: int = 0                # model init, augmentation and sampling seed


@dataclass(frozen=True)
class InferConfig:
    obj_threshold: float     # queries with objectness below this are dropped
    overlap_threshold: float  # min fraction of a mask kept after flattening (0.0 = off)


@dataclass(frozen=True)
class Preset:
    name: str
    model: ModelConfig
    train: TrainConfig
    infer: InferConfig = field(default_factory=lambda: InferConfig(0.5, 0.0))

    def to_dict(self) -> dict:
        return asdict(self)


PAPER = Preset(
    name="paper",
    model=ModelConfig(
        voxel_size=0.05,            # assumed: 5 cm, the usual Minkowski/MaskPLS resolution (not in Table A.1)
        channels=(32, 64, 128, 256, 256),  # assumed: Minkowski U-Net-like widths (not in Table A.1)
        blocks=2,                   # assumed: MinkUNet-like depth (not in Table A.1)
        d_model=256,                # assumed: Mask2Former/MaskPLS-like width (not in Table A.1)
        heads=8,                    # assumed: Mask2Former-like (not in Table A.1)
        num_queries=300,            # Table A.1 "Number of queries 300"
        num_layers=6,               # assumed (not in Table A.1; one feature scale, App. A.2)
        ffn_dim=1024,               # assumed: 4 x d_model (not in Table A.1)
    ),
    train=TrainConfig(
        lr=3e-4,                    # Table A.1 "Learning rate 0.0003"
        epochs=30,                  # Table A.1 "Number of epochs 30"
        lr_drop=15,                 # Table A.1 "LR drop 15"
        batch_size=24,              # Table A.1 "Batch size 24 (3 per GPU)", 8 GPUs
        loss_weights=(2.0, 5.0, 5.0, 5.0, 2.0),  # Table A.1 "Loss weights" (obj, mask, dice, token, token_aux)
        loss_points=50000,          # assumed: MaskPLS-style point sampling for the mask losses (not in Table A.1)
        drop_non_targets=True,      # assumed (the paper is silent): as the classroom preset
        franken_p=1.0,              # assumed (the paper is silent): as the classroom preset
    ),
    infer=InferConfig(
        obj_threshold=0.5,          # assumed: objectness cut (not in Table A.1)
        overlap_threshold=0.0,      # Table A.1 "Overlap threshold 0.0" (filter off)
    ),
)

CLASSROOM = Preset(
    name="classroom",
    model=ModelConfig(
        voxel_size=0.3,             # coarse voxels: ~60k-point scans -> ~20-30k voxels, CPU-fast
        channels=(16, 32, 64),      # three levels, small widths (2 CPU cores)
        blocks=1,                   # one residual block per level
        d_model=64,                 # small decoder width
        heads=4,                    # 16 dims per head
        num_queries=300,            # as the paper (Table A.1): FrankenFrustum clouds hold 100-130 targets
        num_layers=2,               # two decoder layers (+ the initial prediction)
        ffn_dim=128,                # 2 x d_model
        pos_freqs=10,               # our assumption: Fourier positions, 10 wavelengths from 100 m down to
        pos_min_wavelength=1.0,     # 1 m (docs/research_log.md)
    ),
    train=TrainConfig(
        lr=3e-3,                    # our assumption: 10x the paper's 3e-4 for few steps and a small batch
                                    # (docs/research_log.md)
        epochs=160,                 # 12 scans x 160 epochs / batch 2 = 960 steps, ~10-12 min on one core
        lr_drop=120,                # drop at 3/4 of training (paper drops at 1/2)
        batch_size=2,               # CPU memory / speed
        loss_weights=(2.0, 5.0, 5.0, 5.0, 2.0),  # same as the paper (Table A.1)
        loss_points=16384,          # our assumption, together with min_target_points 10 (docs/research_log.md)
        min_target_points=10,       # our assumption: targets from 10 points (the evaluator counts segments from 50): below
                                    # 50 sit 60 % of the pseudo-labelled vegetation and 84 % of the poles, below 10 4 % /
                                    # 12 % (the sample's 12 training scans; notebook 06, appendix)
        drop_non_targets=True,      # our assumption (the paper is silent): segments that are not targets (below
                                    # min_target_points, beyond max_targets) leave the cloud instead of being negatives
                                    # of every mask (docs/research_log.md)
        franken_p=1.0,              # our assumption (the paper is silent on how often): FrankenFrustum on every partially
                                    # labelled step (docs/research_log.md)
    ),
    infer=InferConfig(
        obj_threshold=0.5,          # same cut as the paper preset
        overlap_threshold=0.0,      # Table A.1: filter off
    ),
)

PRESETS = {p.name: p for p in (PAPER, CLASSROOM)}


def get_preset(name: str) -> Preset:
    """Preset by name; raises ValueError listing the known names."""
    if name not in PRESETS:
        raise ValueError(f"unknown model preset {name!r}; known: {sorted(PRESETS)}")
    return PRESETS[name]


#: training options that were removed (off in both presets; the measurements: docs/research_log.md),
#: each with the value that turned it off; the git tag :data:`REMOVED_AT` is the last commit that has them
REMOVED_TRAIN = {"ignore_non_targets": False, "small_as_one": False, "franken_join": 0.0, "franken_inward": 0.0,
                 "franken_slide": 0.0, "token_temperature": 0.0, "seq_p": 1.0, "seq_best_view": False,
                 "seq_min_fragment": 0, "ema": 0.0,
                 "token_deep_supervision": True}
REMOVED_AT = "pre-cleanup"


def removed_settings(d: dict) -> list[str]:
    """``"train.NAME = VALUE"`` for each removed training option (:data:`REMOVED_TRAIN`) that a stored
    preset dict ``d`` (a checkpoint's ``preset``) has switched on; an option at its "off" value is not listed."""
    return [f"train.{k} = {d['train'][k]!r}" for k, off in REMOVED_TRAIN.items()
            if k in d["train"] and d["train"][k] != off]


def check_removed(d: dict, source: str = "preset") -> None:
    """ValueError naming ``source``, the option and the git tag that still has it if the stored preset
    dict ``d`` switches on a removed training option (:func:`removed_settings`)."""
    on = removed_settings(d)
    if on:
        raise ValueError(f"{source}: trained with {on[0]}, an option removed from sal_lite after git tag "
                         f"{REMOVED_AT} (git checkout {REMOVED_AT} to use this checkpoint)")


def preset_from_dict(d: dict, source: str = "preset") -> Preset:
    """Inverse of :meth:`Preset.to_dict` (tuples restored). Removed training options
    (:data:`REMOVED_TRAIN`) at their "off" value are dropped; one switched on: :func:`check_removed`."""
    check_removed(d, source)
    m = dict(d["model"], channels=tuple(d["model"]["channels"]))
    t = {k: v for k, v in d["train"].items() if k not in REMOVED_TRAIN}
    t.update(loss_weights=tuple(t["loss_weights"]), scale=tuple(t["scale"]))
    return Preset(d["name"], ModelConfig(**m), TrainConfig(**t), InferConfig(**d["infer"]))


__all__ = ["ModelConfig", "TrainConfig", "InferConfig", "Preset", "PAPER", "CLASSROOM",
           "PRESETS", "REMOVED_TRAIN", "REMOVED_AT", "check_removed", "get_preset", "preset_from_dict", "removed_settings", "replace"]
