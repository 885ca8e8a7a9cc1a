"""The synthetic sensor world (docs/design.md §5): procedural streets ray-cast with Open3D.

Public API::

    render_frame(rig="kitti", seed=0, scan_index=0, calib_rot_deg=0.0, calib_trans_m=0.0,
                 rolling_shutter=True, **knobs) -> Frame
    render_frame_gt(...same...) -> (Frame, {camera: (sem (H,W) uint16, inst (H,W) uint16)})
    generate_sequence(out, rig="kitti", n_scans=16, seed=0, progress=False, **knobs) -> Path
    load_gt2d(seq_root, scan_id, camera) -> (sem (H,W) uint16, inst (H,W) uint16)
    point_times(points, period_s=0.1) -> (N,) firing time of each point, seconds
    RIGS / get_rig(name); ASSETS (fine-grained object name -> (SemanticKITTI label, builder))
    PRESETS["samples"] / PRESETS["ideal"]: realism knob sets (the shipped samples use "samples")

knobs: ego_speed_mps=10.0, range_noise_m=0.02, dropout=0.05, azimuth_steps=None (1024),
scan_interval_s=0.5, image_scale=1.0, shadows=True. A scan's ray casting is cached (last four
scans), so re-rendering it with another calibration error takes milliseconds.
``python -m sal_lite synth --help``.
"""
from .assets import ASSETS
from .lidar import point_times
from .render import PRESETS, render_frame, render_frame_gt
from .rigs import RIGS, get_rig
from .sequence import generate_sequence, load_gt2d

__all__ = ["ASSETS", "PRESETS", "RIGS", "generate_sequence", "get_rig", "load_gt2d", "point_times",
           "render_frame", "render_frame_gt"]
