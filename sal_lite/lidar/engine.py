"""The pseudo-label engine, ``pseudo_label_scan`` (paper Alg. 1 end to end, §3.2, App. A.1).

Per scan: ground removal + DBSCAN ensemble -> cluster pool (once per scan); per camera:
masks -> flatten (NMS by area) -> [optional image erosion, the paper's baseline] ->
unproject -> tokens of the surviving masks -> refine (replace | filter | none) ->
insert_or_merge; finally overlapping fused masks are resolved into per-point ids.

The foundation models and the lidar clustering enter through :class:`Stages` (plain
callables), built from an :class:`EngineConfig` by :func:`build_stages`; tests and
notebooks can pass their own. Tokens are computed only for masks that reach the lidar
(per-crop tokens are independent, so this gives the same tokens as encoding all masks
first, as Alg. 1 L8 does, at lower cost).

Bad input never crashes deep inside numpy: a frame without cameras, a camera with no
masks or with no point in its image (e.g. a calibration that puts every point behind
it) is reported in ``stats["warnings"]`` (and logged) and yields an empty-but-valid result.
"""
from __future__ import annotations

import hashlib
import logging
from dataclasses import asdict, dataclass, field, replace as dc_replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..data.frame import Frame, project_points
from ..masks.records import DEFAULT_PRESET
from ..utils import seed_everything, timer
from .dbscan import PAPER_RADII
from .fusion import FusedMasks, insert_or_merge
from .refine import MODES, refine
from .unproject import ids_to_masks, label_point_cloud, to_instance

log = logging.getLogger(__name__)
CALIB_REFINE = ("none", "edges")        # EngineConfig.calib_refine
STAGE_KEYS = ("masks", "tokens", "unprojection", "ground", "dbscan", "refine", "fusion")


@dataclass(frozen=True)
class EngineConfig:
    """All settings of one pseudo-labelling run (stored in every output file)."""

    mask_backend: str = "litesam"        # "litesam" (learned stand-in for SAM) | "classical" (hierarchy) | "sam"
    mask_preset: str = "paper"            # mask generator preset (sal_lite.masks; Table A.1)
    points_per_side: int | None = None    # click grid of the mask generator (None: its preset's; Table A.1: 32)
    sam_checkpoint: str | None = None     # SAM or LiteSAM weights (None: $SAL_SAM_CHECKPOINT / shipped LiteSAM)
    token_backend: str = "liteclip"       # "liteclip" (shipped) | "openclip"
    clip_checkpoint: str | None = None
    flatten_sort: str = "area"            # NMS order, paper App. A.1 ("area" beats "score")
    nms_iou: float = 0.01                 # NMS IoU threshold, Table A.1
    erode_px: int = 0                     # image-erosion baseline (paper Table 4, "SAM+Erosion"); 0 = off
    min_points: int = 5                   # lidar points a mask needs (not in the paper)
    occlusion_cell_px: int = 0            # z-buffer test (not in the paper); 0 = off
    deskew: bool = False                  # motion compensation before unprojection (ours; motion.py)
    calib_refine: str = "none"            # "edges": per-sequence rotation refinement (ours; calibration.py)
    fusion_iou: float = 0.01              # multi-view IoU threshold, Table A.1
    token_weighting: str = "mean"         # plain mean over views (see fusion.py)
    refine: str = "replace"               # "replace" (paper) | "filter" | "none"
    dbscan_iou: float = 0.5               # DBSCAN IoU overlap threshold, Table A.1
    ground: str = "patchworkpp"           # ground removal, paper App. A.1 (Patchwork++)
    radii: tuple[float, ...] = PAPER_RADII
    min_samples: int = 1                  # DBSCAN min_samples
    cameras: tuple[str, ...] | None = None  # camera names to use; None = all of the frame
    seed: int = 0

    def __post_init__(self) -> None:
        if self.refine not in MODES:
            raise ValueError(f"refine must be one of {MODES}, got {self.refine!r}")
        if self.calib_refine not in CALIB_REFINE:
            raise ValueError(f"calib_refine must be one of {CALIB_REFINE}, got {self.calib_refine!r}")
        if self.flatten_sort not in ("area", "score"):
            raise ValueError(f"flatten_sort must be 'area' or 'score', got {self.flatten_sort!r}")
        pps = self.points_per_side
        if pps is not None and (not isinstance(pps, int) or isinstance(pps, bool) or pps < 1):
            raise ValueError(f"points_per_side must be a positive integer or None, got {self.points_per_side!r}")
        if pps is not None and self.mask_backend in ("classical", "offline"):
            raise ValueError(f"points_per_side (--points-per-side) {self.points_per_side}: the click grid belongs to "
                             f"the litesam / sam mask generators; the {self.mask_backend!r} backend has none")
        if self.sam_checkpoint is not None and self.mask_backend in ("classical", "offline"):
            raise ValueError(f"sam_checkpoint (--sam-checkpoint) {self.sam_checkpoint}: the weights of the litesam / "
                             f"sam mask generators; the {self.mask_backend!r} backend uses none")


def _from_stage_presets(preset: str, **overrides: Any) -> EngineConfig:
    """The engine preset built from the stage presets of the same name: ground removal
    (:data:`sal_lite.lidar.ground.PRESETS`, method; its parameters are applied by the ground
    stage) and DBSCAN (:data:`sal_lite.lidar.dbscan.PRESETS`, radii and min_samples)."""
    from .dbscan import PRESETS as DBSCAN_PRESETS
    from .ground import PRESETS as GROUND_PRESETS
    dbs = DBSCAN_PRESETS[preset]
    return EngineConfig(ground=GROUND_PRESETS[preset].method, radii=dbs.radii, min_samples=dbs.min_samples,
                        **overrides)


PRESETS: dict[str, EngineConfig] = {
    # paper: Table A.1 values (NMS 0.01, multi-view 0.01, DBSCAN IoU 0.5, six radii),
    # NMS by area, DBSCAN replace, Patchwork++ ground removal; backends as the user has them.
    "paper": _from_stage_presets("paper"),
    # classroom: same thresholds (they cost nothing); the mask generator's small CPU preset;
    # RANSAC-plane ground (no C++ extension needed); all six radii (the shared-tree DBSCAN
    # ensemble costs little more than one radius).
    "classroom": _from_stage_presets("classroom", mask_preset="classroom"),
}


#: ours, not in the paper (issue #40, docs/design.md "Where stuff loses its label"): the engine steps aimed at
#: the causes :mod:`sal_lite.lidar.attribution` finds — motion compensation, the calibration refinement and a
#: 64 x 64 click grid for thin structures; ``get_config(preset, **STUFF_FIXES)``
STUFF_FIXES: dict[str, Any] = dict(deskew=True, calib_refine="edges", points_per_side=64)


def get_config(preset: str = DEFAULT_PRESET, **overrides: Any) -> EngineConfig:
    """A named preset with keyword overrides (``None`` values are ignored); without a
    ``mask_backend`` override, ``$SAL_MASK_BACKEND`` picks the mask backend when set."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    import os
    from ..masks import ENV_BACKEND
    if overrides.get("mask_backend") is None and os.environ.get(ENV_BACKEND):
        overrides["mask_backend"] = os.environ[ENV_BACKEND]     # $SAL_MASK_BACKEND, as the notebooks say
    return dc_replace(PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None})


@dataclass
class Stages:
    """The model / clustering callables the engine runs (see :func:`build_stages`).

    Only the models are bound here (backend, preset, checkpoint); every threshold the
    callables need is passed by the engine from the :class:`EngineConfig` of the call.
    """

    generate: Callable[[np.ndarray], list]                  # image -> SAM records
    flatten: Callable[[list, str, float], list]             # records, sort_by, iou -> disjoint
    encode: Callable[[np.ndarray, list], np.ndarray]        # image, records -> (M, D)
    ground: Callable[[np.ndarray, str], np.ndarray]         # xyz, method -> (N,) bool, True = ground
    cluster: Callable[[np.ndarray, tuple, int], list]       # xyz, radii, min_samples -> index arrays
    dim: int
    erode: Callable[[list, int], list] | None = None        # records, kernel_px -> records


def _cluster(xyz: np.ndarray, radii: tuple, min_samples: int) -> list:
    from .dbscan import cluster_pool, dbscan_ensemble
    return cluster_pool(xyz, dbscan_ensemble(xyz, radii=radii, min_samples=min_samples))


def _ground(xyz: np.ndarray, method: str) -> np.ndarray:
    """Ground mask by ``method`` with the parameters of its preset (sal_lite.lidar.ground.PRESETS)."""
    from .ground import PRESETS as GROUND_PRESETS, remove_ground
    params = next((p.params for p in GROUND_PRESETS.values() if p.method == method), {})
    return remove_ground(xyz, method=method, **params)


def build_stages(config: EngineConfig) -> Stages:
    """Wire the sal_lite backends named by ``config`` (imports happen here, not at import)."""
    from .. import masks as M, tokens as T
    grid = {} if config.points_per_side is None else {"points_per_side": config.points_per_side}
    gen = M.get_mask_generator(backend=config.mask_backend, checkpoint=config.sam_checkpoint,
                               preset=config.mask_preset, **grid)
    enc = T.get_encoder(backend=config.token_backend, checkpoint=config.clip_checkpoint)
    return Stages(generate=gen.generate,
                  flatten=lambda ms, sort_by, iou: M.flatten_masks(ms, sort_by=sort_by, iou_threshold=iou),
                  encode=lambda img, ms: T.mask_tokens(enc, img, ms),
                  ground=_ground, cluster=_cluster, dim=int(enc.dim), erode=M.erode_masks)


def file_digest(path: str | Path | None) -> str | None:
    """SHA-256 of a weights file (files over 200 MB: size and mtime only), None if absent."""
    if not path or not Path(path).is_file():
        return None
    st = Path(path).stat()
    if st.st_size > 200_000_000:
        return f"size={st.st_size},mtime={int(st.st_mtime)}"
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def model_fingerprint(config: EngineConfig) -> dict[str, Any]:
    """Which model weights a run uses (stored in every file; the runner redoes a scan whose
    file was made with other weights). Loads no model."""
    clip = config.clip_checkpoint
    if clip is None and config.token_backend == "liteclip":
        from ..tokens.liteclip import ASSET
        clip = ASSET
    sam = config.sam_checkpoint if config.mask_backend in ("sam", "litesam") else None
    if sam is None and config.mask_backend == "litesam":
        from ..masks.litesam import default_checkpoint
        sam = default_checkpoint()
    return {"clip_weights": file_digest(clip), "sam_weights": file_digest(sam)}


def with_mask_cache(stages: Stages) -> Stages:
    """The same stages, with ``generate`` memoised per image content (for comparing variants
    on the same images: NMS area/score, erosion, refine modes, calibration errors)."""
    import hashlib
    cache: dict[bytes, list] = {}

    def generate(image: np.ndarray) -> list:
        key = hashlib.blake2b(np.ascontiguousarray(image).tobytes(), digest_size=16).digest()
        if key not in cache:
            cache[key] = stages.generate(image)
        return cache[key]
    return dc_replace(stages, generate=generate)


@dataclass
class PseudoLabel:
    """Engine output for one scan: instance (N,) int32 (0 = none, 1..K), tokens (K, D) float32."""

    instance: np.ndarray
    tokens: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)

    def settings(self, config: EngineConfig) -> dict[str, Any]:
        """The ``settings`` dict stored in the file: config + statistics, without the timings
        (they vary from run to run; the runner logs them beside the files)."""
        return {"config": asdict(config), **{k: v for k, v in self.stats.items() if k != "timings"}}


def _warn(stats: dict, msg: str) -> None:
    log.warning(msg)
    stats["warnings"].append(msg)


def build_pool(xyz: np.ndarray, stages: Stages, config: EngineConfig, t: dict, trace: dict | None = None) -> list:
    """Ground removal, then the DBSCAN pool on non-ground points (indices into the full scan).
    ``trace`` (optional): receives the ground mask as ``trace["ground"]``."""
    with timer(t, "ground"):
        ground = np.asarray(stages.ground(xyz, config.ground), bool)
    if ground.shape != (len(xyz),):
        raise ValueError(f"ground removal returned shape {ground.shape}, expected ({len(xyz)},)")
    if trace is not None:
        trace["ground"] = ground
    keep = np.flatnonzero(~ground)
    with timer(t, "dbscan"):
        pool = stages.cluster(xyz[keep], tuple(config.radii), config.min_samples) if len(keep) else []
    return [keep[np.asarray(c, np.int64)] for c in pool]


def camera_masks(frame: Frame, cam, stages: Stages, config: EngineConfig, t: dict, stats: dict,
                 trace: dict | None = None) -> tuple[list, np.ndarray]:
    """Alg. 1 L6-L10 for one camera -> (lidar masks, (K, D) tokens); empty on bad input.
    ``trace`` (optional, for :mod:`sal_lite.lidar.attribution`): receives ``covered`` (N,) bool, the
    points whose pixel lies in a flattened mask, before the ``min_points`` filter."""
    where = f"scan {frame.scan_id!r}, camera {cam.name}"
    if cam.image is None:
        raise ValueError(f"{where}: no image loaded (the engine needs the camera image)")
    empty = ([], np.zeros((0, stages.dim), np.float32))
    n_in = int(project_points(frame.xyz, cam).valid.sum())
    with timer(t, "masks"):
        raw = stages.generate(cam.image)
        flat = stages.flatten(raw, config.flatten_sort, config.nms_iou) if raw else []
        if config.erode_px > 0 and flat:
            if stages.erode is None:
                raise ValueError(f"config.erode_px = {config.erode_px} but the stages have no erode function")
            flat = stages.erode(flat, config.erode_px)
    cs = {"camera": cam.name, "points_in_image": n_in, "masks_raw": len(raw), "masks_flat": len(flat)}
    stats["cameras"].append(cs)
    if n_in == 0:
        _warn(stats, f"{where}: no lidar point projects into the image (check the calibration: "
                     f"all points behind the camera or outside {cam.size[0]}x{cam.size[1]})")
    if not flat:
        _warn(stats, f"{where}: the mask generator returned no masks")
    if n_in == 0 or not flat:
        cs["masks_lidar"] = 0
        return empty
    with timer(t, "unprojection"):
        ids, kept = label_point_cloud(frame.xyz, flat, cam, config.min_points, config.occlusion_cell_px)
        masks = ids_to_masks(ids, len(kept))
    if trace is not None:
        trace["covered"] = label_point_cloud(frame.xyz, flat, cam, 1, config.occlusion_cell_px)[0] > 0
    cs["masks_lidar"] = len(kept)
    with timer(t, "tokens"):
        tokens = np.asarray(stages.encode(cam.image, [flat[i] for i in kept]), np.float32)
    if tokens.shape != (len(kept), stages.dim):
        raise ValueError(f"{where}: encoder returned tokens {tokens.shape}, expected ({len(kept)}, {stages.dim})")
    return masks, tokens


def pseudo_label_scan(frame: Frame, stages: Stages, config: EngineConfig | None = None,
                      trace: dict | None = None, sequence=None, cache: dict | None = None) -> PseudoLabel:
    """Pseudo-label one scan (paper Alg. 1). ``frame`` needs its camera images loaded.

    Returns instance (N,) int32 (0 = unlabelled, 1..K contiguous) and tokens (K, D) float32;
    ``stats`` holds per-stage seconds (``timings``), per-camera mask counts, the number of
    replaced masks, label coverage and any warnings. ``trace`` (optional, a dict; the diagnostic
    :func:`sal_lite.lidar.attribution.trace_scan` reads it) receives what each stage did to each
    point: ``ground`` (N,) bool, ``frame`` (the frame as labelled, after :mod:`sal_lite.lidar.prepare`) and,
    per camera, ``cameras[i]`` = {``covered``, ``unprojected`` (the lidar masks before refinement),
    ``refined``} (no change to the result).

    ``sequence`` (the scan's :class:`~sal_lite.data.kitti.Sequence`) is needed when ``config.deskew`` or
    ``config.calib_refine`` is on (:mod:`sal_lite.lidar.prepare`: poses, times and the other scans);
    ``cache``: a dict kept across the scans of a run, so a sequence's calibration is refined once. The
    corrections applied are in ``stats["calib_correction"]``.
    """
    config = config or PRESETS["classroom"]
    seed_everything(config.seed)
    calib: dict = {}
    if config.deskew or config.calib_refine != "none":
        if sequence is None:
            raise ValueError(f"scan {frame.scan_id!r}: deskew / calib_refine need the scan's sequence "
                             f"(pseudo_label_scan(..., sequence=seq), as the runner passes it)")
        from .prepare import prepare_frame
        frame, calib = prepare_frame(frame, sequence, config, cache)
    n = len(frame.points)
    t: dict[str, float] = {k: 0.0 for k in STAGE_KEYS}
    stats: dict[str, Any] = {"scan_id": frame.scan_id, "n_points": n, "cameras": [], "warnings": [],
                             "replaced": 0, "pool_size": 0}
    if calib:
        stats["calib_correction"] = calib
    cams = [c for c in frame.cameras if config.cameras is None or c.name in config.cameras]
    if not cams:
        _warn(stats, f"scan {frame.scan_id!r}: no camera to pseudo-label from "
                     f"(frame has {[c.name for c in frame.cameras]}, config.cameras={config.cameras})")
    in_any = any(project_points(frame.xyz, c).valid.any() for c in cams) if n else False
    pool = build_pool(frame.xyz, stages, config, t, trace) if config.refine != "none" and in_any else []
    stats["pool_size"] = len(pool)
    fused = FusedMasks(n, stages.dim)
    if trace is not None:
        trace.setdefault("ground", np.zeros(n, bool))
        trace["frame"], trace["cameras"] = frame, []
    for cam in cams:
        cam_trace = None if trace is None else {"covered": np.zeros(n, bool)}
        masks, tokens = camera_masks(frame, cam, stages, config, t, stats, cam_trace)
        if cam_trace is not None:
            cam_trace["unprojected"] = list(masks)
            trace["cameras"].append(cam_trace)
        with timer(t, "refine"):
            masks, kept, n_rep = refine(masks, pool, n, config.refine, config.dbscan_iou)
        if cam_trace is not None:
            cam_trace["refined"] = list(masks)
        stats["replaced"] += n_rep
        stats["cameras"][-1]["masks_refined"] = len(masks)
        with timer(t, "fusion"):
            fused = insert_or_merge(fused, masks, tokens[kept], config.fusion_iou, config.token_weighting)
    instance, kept = to_instance(fused.masks, n)
    stats["timings"] = {k: round(v, 4) for k, v in t.items()} | {"total": round(sum(t.values()), 4)}
    stats["n_instances"] = int(len(kept))
    stats["coverage"] = float((instance > 0).mean()) if n else 0.0
    if not len(kept):
        _warn(stats, f"scan {frame.scan_id!r}: no point received a pseudo-label (empty result)")
    return PseudoLabel(instance, fused.tokens[kept].astype(np.float32), stats)
