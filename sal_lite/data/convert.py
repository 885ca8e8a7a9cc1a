"""Converters from nuScenes data to the project's multi-camera sequence layout; ``convert`` command.

Pipeline stage: data (paper §3.1: a lidar scan with calibrated cameras; §4: the paper also
pseudo-labels nuScenes). Two sources, one output:

* ``python -m sal_lite convert nuscenes --dataroot D --version v1.0-mini --out OUT
  [--scenes scene-0061 ...]``: a nuScenes dataroot read with the official ``nuscenes-devkit``
  (optional: ``pip install --no-deps nuscenes-devkit==1.2.0 pyquaternion cachetools``), one
  sequence per scene, one scan per keyframe;
* ``python -m sal_lite convert toolbox-info --info PKL --out OUT``: the info ``.pkl`` (version
  1.1: ``{metainfo, data_list}``, ``cam2img``, ``lidar2cam``, ``lidar2ego``, ``ego2global``,
  ``instances``) of a widely used 3D-detection toolbox; file paths relative to the pkl's folder.
  The pickle is read by :class:`InfoUnpickler` (plain containers, numbers, strings and numpy
  arrays only: a crafted file cannot run code), and every camera name and ``sample_idx`` is
  checked (a plain name; non-negative, unique) before anything is written.

Both refuse an ``--out`` that holds other files, or a conversion of another input
(:func:`~sal_lite.utils.claim_out_dir`; ``--overwrite`` writes into it anyway), and never
write outside ``--out``.

Output: ``OUT/sequences/NN/`` exactly as :mod:`sal_lite.data.kitti` reads it (the layout of
``data_samples/nuscenes/sequences/00``): ``velodyne/NNNNNN.bin`` (N, 4) float32 x y z
remission with remission = intensity / 255 in 0..1; ``<CAM>/NNNNNN.png``; ``cameras.json``
(``P = K · [I | 0]``, ``T_cam_lidar``); ``poses.txt`` (lidar -> global); ``meta/NNNNNN.json``
(source tokens, box names); and, where boxes exist, ``labels/NNNNNN.label``.

**Axes.** nuScenes' lidar frame is x right, y forward, z up; the project's is x forward,
y left, z up. Points are rotated by :data:`R_XFWD_NUSC` (90° about z) and every transform
is composed with it, so all downstream code keeps one convention:
``T_cam_lidar = T_cam_lidar_nusc · R_XFWD_NUSC⁻¹`` and ``pose = pose_nusc · R_XFWD_NUSC⁻¹``.

**Cameras.** Camera and lidar are exposed at different instants (up to ~43 ms), while the
ego vehicle moves, so the lidar -> camera transform goes through the global frame:
``T_cam_lidar_nusc = (cam2ego)⁻¹ · (ego2global at camera time)⁻¹ · (ego2global at lidar
time) · lidar2ego`` (the toolbox's ``lidar2cam`` is this product already).

**Box-derived labels** (for class-agnostic evaluation of *things*): a point inside a 3D box
gets the box's SemanticKITTI original class id and instance id = box index + 1; all other
points get 0 (unlabelled). Categories (devkit name / toolbox name -> SemanticKITTI id):

============================================================  ==========================
nuScenes category                                             SemanticKITTI id
============================================================  ==========================
vehicle.car / car, vehicle.emergency.police                   10 car
vehicle.bicycle / bicycle (with or without rider)             11 bicycle
vehicle.bus.bendy, vehicle.bus.rigid / bus                    13 bus
vehicle.motorcycle / motorcycle (with or without rider)       15 motorcycle
vehicle.truck / truck                                         18 truck
vehicle.trailer / trailer, vehicle.construction /             20 other-vehicle
construction_vehicle, vehicle.emergency.ambulance
human.pedestrian.* / pedestrian                               30 person
movable_object.* (traffic_cone, barrier, ...), static_object  99 other-object (not a
.*, animal, anything else                                     thing: ignored in evaluation)
============================================================  ==========================
"""
from __future__ import annotations

import argparse
import json
import pickle
from pathlib import Path

import numpy as np

from ..errors import MissingPackageError
from ..utils import atomic_write, claim_out_dir, float_in, inside, relative_name
from .frame import Camera, Frame
from .kitti import read_bin, read_image, write_frame, write_lidar_poses, write_rig
from .labels import encode_labels
from .rig import _json_matrix

#: (4, 4) nuScenes lidar frame (x right, y forward, z up) -> project lidar frame (x forward, y left, z up)
R_XFWD_NUSC = np.array([[0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], np.float64)
INTENSITY_MAX = 255.0          # nuScenes lidar intensity range 0..255 -> remission 0..1

#: nuScenes category prefix -> SemanticKITTI original id (first matching prefix wins)
CATEGORY_TO_SEMKITTI: tuple[tuple[str, int], ...] = (
    ("vehicle.car", 10), ("car", 10), ("vehicle.emergency.police", 10),
    ("vehicle.bicycle", 11), ("bicycle", 11), ("vehicle.bus", 13), ("bus", 13),
    ("vehicle.motorcycle", 15), ("motorcycle", 15), ("vehicle.truck", 18), ("truck", 18),
    ("vehicle.trailer", 20), ("trailer", 20), ("vehicle.construction", 20),
    ("construction_vehicle", 20), ("vehicle.emergency.ambulance", 20),
    ("human.pedestrian", 30), ("pedestrian", 30),
)
OTHER_OBJECT = 99
INFO_VERSIONS = ("1.1",)       # toolbox info versions read (metainfo['info_version'], when present)


def semkitti_id(category: str) -> int:
    """SemanticKITTI original id of a nuScenes category name (devkit or toolbox spelling)."""
    for prefix, sid in CATEGORY_TO_SEMKITTI:
        if category == prefix or category.startswith(prefix + "."):
            return sid
    return OTHER_OBJECT


# --------------------------------------------------------------------------- geometry
def to_xforward(points: np.ndarray) -> np.ndarray:
    """(N, >=4) nuScenes lidar points (x right, y forward; intensity 0..255 in column 3) ->
    (N, 4) float32 project frame (x forward, y left, z up, metres; remission 0..1)."""
    xyz = points[:, :3].astype(np.float64) @ R_XFWD_NUSC[:3, :3].T
    rem = np.clip(points[:, 3] / INTENSITY_MAX, 0.0, 1.0)
    return np.c_[xyz, rem].astype(np.float32)


def camera_from_nusc(name: str, K: np.ndarray, T_cam_lidar_nusc: np.ndarray, image: np.ndarray,
                     image_scale: float = 1.0) -> Camera:
    """A project camera from nuScenes intrinsics K (3, 3) and a lidar(nuScenes) -> camera (4, 4).

    image_scale < 1 resizes the image (area interpolation) and scales the first two rows of
    ``P = K · [I | 0]`` by the same factor (pixel u spans [u, u+1), as in :func:`project_points`).
    """
    P = np.c_[np.asarray(K, np.float64).reshape(3, 3), np.zeros(3)]
    T = np.asarray(T_cam_lidar_nusc, np.float64) @ np.linalg.inv(R_XFWD_NUSC)
    if image_scale != 1.0:
        if not 0 < image_scale <= 1:
            raise ValueError(f"image_scale must be in (0, 1], got {image_scale}")
        import cv2
        w, h = round(image.shape[1] * image_scale), round(image.shape[0] * image_scale)
        P[0] *= w / image.shape[1]
        P[1] *= h / image.shape[0]
        image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    return Camera(name, P, T, (image.shape[1], image.shape[0]), image)


def lidar_to_camera(lidar2ego: np.ndarray, ego2global_lidar: np.ndarray, ego2global_cam: np.ndarray,
                    cam2ego: np.ndarray) -> np.ndarray:
    """(4, 4) lidar -> camera through the global frame (ego pose at each sensor's own time)."""
    return np.linalg.inv(cam2ego) @ np.linalg.inv(ego2global_cam) @ ego2global_lidar @ lidar2ego


def points_in_boxes(xyz: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(N,) int64 index of the first box containing each point, -1 for none.

    xyz: (N, 3) metres; boxes: (B, 7) x y z (box centre) l w h yaw (rad, about z, from the
    x axis to the box's length axis), same frame as xyz.
    """
    out = np.full(len(xyz), -1, np.int64)
    for b in range(len(boxes) - 1, -1, -1):           # reverse: the first box wins
        x, y, z, l, w, h, yaw = boxes[b]
        d = xyz - np.array([x, y, z])
        c, s = np.cos(yaw), np.sin(yaw)
        u, v = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]      # box-local axes
        inside = (np.abs(u) <= l / 2) & (np.abs(v) <= w / 2) & (np.abs(d[:, 2]) <= h / 2)
        out[inside] = b
    return out


def box_labels(box_index: np.ndarray, categories: list[str]) -> np.ndarray:
    """(N,) uint32 SemanticKITTI labels from per-point box indices (-1 = none): instance =
    box index + 1, class = :func:`semkitti_id` of its category; 0 outside every box."""
    sem_of_box = np.array([semkitti_id(c) for c in categories] + [0], np.int64)   # [-1] -> 0
    sem = sem_of_box[box_index]
    inst = np.where(box_index >= 0, box_index + 1, 0)
    return encode_labels(sem, inst)


def write_scan(root: str | Path, frame: Frame, out: str | Path | None = None) -> Path:
    """Write one converted scan (multi-camera layout, calibration in ``cameras.json``);
    with ``out``, first check that every folder written resolves inside it."""
    root = Path(root)
    for c in frame.cameras:
        relative_name(c.name, f"scan {frame.scan_id}: camera name", single=True)
    if out is not None:
        for sub in ["velodyne", *(c.name for c in frame.cameras)]:
            inside(root / sub, out, "--out")
    write_frame(root, frame, multi_camera=True)
    write_rig(root, frame.cameras, multi_camera=True)
    return root


# --------------------------------------------------------------------------- toolbox info .pkl
class InfoUnpickler(pickle.Unpickler):
    """Unpickles plain values only: dicts, lists, tuples, sets, strings, bytes, numbers and
    numpy arrays / scalars / dtypes. Any other global (a class, a function such as
    ``os.system``) raises ``pickle.UnpicklingError`` before it is looked up, so a crafted
    file cannot run code."""

    ALLOWED = {
        ("builtins", n) for n in ("set", "frozenset", "bytearray", "complex", "slice", "range")
    } | {("collections", "OrderedDict"), ("_codecs", "encode")} | {
        (m, n) for m in ("numpy.core.multiarray", "numpy._core.multiarray") for n in ("_reconstruct", "scalar")
    } | {("numpy", "ndarray"), ("numpy", "dtype")}

    def find_class(self, module: str, name: str):
        if (module, name) in self.ALLOWED or (module == "numpy.dtypes" and name.endswith("DType")):
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"needs {module}.{name}")


def read_toolbox_info(path: str | Path) -> dict:
    """Load a toolbox info ``.pkl`` ({metainfo, data_list}) with :class:`InfoUnpickler`;
    errors name the file and the key (a supported ``info_version`` only)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: info file not found")
    with open(path, "rb") as f:
        try:
            info = InfoUnpickler(f).load()
        except pickle.UnpicklingError as e:
            if str(e).startswith("needs "):
                raise ValueError(f"{path}: expected a toolbox info .pkl of plain values and numpy arrays, got a "
                                 f"pickle that {e}; refused: loading it could run code") from None
            raise ValueError(f"{path}: not a readable pickle (UnpicklingError: {e})") from None
        except Exception as e:  # noqa: BLE001 - any unpickling failure is a bad file
            raise ValueError(f"{path}: not a readable pickle ({type(e).__name__}: {e})") from None
    if not isinstance(info, dict) or "data_list" not in info:
        raise ValueError(f"{path}: expected a dict with 'metainfo' and 'data_list' (info version 1.1), "
                         f"got {type(info).__name__}" + (f" with keys {sorted(info)}" if isinstance(info, dict) else ""))
    meta = info.get("metainfo", {})
    version = meta.get("info_version") if isinstance(meta, dict) else None
    if version is not None and str(version) not in INFO_VERSIONS:
        raise ValueError(f"{path}: metainfo['info_version'] is {version!r}, expected one of {list(INFO_VERSIONS)}")
    if not isinstance(info["data_list"], list):
        raise ValueError(f"{path}: 'data_list' is a {type(info['data_list']).__name__}, expected a list of samples")
    if not info["data_list"]:
        raise ValueError(f"{path}: data_list is empty, expected at least one sample")
    check_samples(info["data_list"], str(path))
    return info


def check_samples(data_list: list, where: str) -> None:
    """Before anything is written: each entry is a dict, its ``sample_idx`` (default 0) a
    non-negative integer unique in the list, its camera names plain names (they become
    folders). Raises ValueError naming ``where`` and the entry."""
    seen: dict[int, int] = {}
    for i, item in enumerate(data_list):
        w = f"{where}: data_list[{i}]"
        if not isinstance(item, dict):
            raise ValueError(f"{w}: expected a dict, got {type(item).__name__}")
        idx = item.get("sample_idx", 0)
        if isinstance(idx, bool) or not isinstance(idx, (int, np.integer)) or idx < 0:
            raise ValueError(f"{w}: sample_idx is {idx!r}, expected a non-negative integer (it names the scan file)")
        if int(idx) in seen:
            raise ValueError(f"{w}: sample_idx {int(idx)} is also data_list[{seen[int(idx)]}]'s; "
                             f"expected one sample per index")
        seen[int(idx)] = i
        images = item.get("images", {})
        if isinstance(images, dict):
            for name in images:
                relative_name(name, f"{w}['images']: camera name", single=True)


def _need(d: dict, key: str, where: str):
    if key not in d:
        raise ValueError(f"{where}: key {key!r} is missing (has {sorted(d)})")
    return d[key]


def _input_file(path: Path, what: str) -> Path:
    """``path`` exists as a non-empty file, or FileNotFoundError / ValueError naming it."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} not found")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty {what} file (0 bytes)")
    return path


def check_item(item: dict, folder: Path, where: str) -> None:
    """Every input check of one ``data_list`` entry that :func:`toolbox_frame` would make,
    run before ``--out`` is claimed (so that a bad entry writes nothing): the keys, the
    matrices by shape and finiteness (``cam2img`` 3x3, ``lidar2cam`` / ``lidar2ego`` /
    ``ego2global`` 4x4), the scan read in full (size, columns, finite values), each image a
    non-empty file in a format OpenCV reads, and the boxes' fields. Raises naming ``where``."""
    lp = _need(item, "lidar_points", where)
    wl = f"{where}['lidar_points']"
    if not isinstance(lp, dict):
        raise ValueError(f"{wl}: expected a dict, got {type(lp).__name__}")
    cols = lp.get("num_pts_feats", 5)
    if isinstance(cols, bool) or not isinstance(cols, (int, np.integer)) or cols < 4:
        raise ValueError(f"{wl}['num_pts_feats']: is {cols!r}, expected an integer >= 4 (x y z intensity ...)")
    read_bin(folder / str(_need(lp, "lidar_path", wl)), int(cols))
    _json_matrix(_need(lp, "lidar2ego", wl), (4, 4), f"{wl}['lidar2ego']")
    if "ego2global" in item:
        _json_matrix(item["ego2global"], (4, 4), f"{where}['ego2global']")
    images = _need(item, "images", where)
    if not isinstance(images, dict) or not images:
        got = "an empty dict" if isinstance(images, dict) else f"a {type(images).__name__}"
        raise ValueError(f"{where}['images']: expected a dict of at least one camera, got {got}")
    import cv2
    for name, im in images.items():
        w = f"{where}['images'][{name!r}]"
        if not isinstance(im, dict):
            raise ValueError(f"{w}: expected a dict, got {type(im).__name__}")
        _json_matrix(_need(im, "cam2img", w), (3, 3), f"{w}['cam2img']")
        _json_matrix(_need(im, "lidar2cam", w), (4, 4), f"{w}['lidar2cam']")
        img = _input_file(folder / str(_need(im, "img_path", w)), "image")
        if not cv2.haveImageReader(str(img)):
            raise ValueError(f"{img}: not a readable image ({img.stat().st_size} bytes; expected PNG or JPEG)")
    boxes = item.get("instances", [])
    if not isinstance(boxes, list):
        raise ValueError(f"{where}['instances']: expected a list of boxes, got {type(boxes).__name__}")
    for j, b in enumerate(boxes):
        wb = f"{where}['instances'][{j}]"
        if not isinstance(b, dict):
            raise ValueError(f"{wb}: expected a dict, got {type(b).__name__}")
        if not b.get("bbox_3d_isvalid", True):
            continue
        try:
            box = np.asarray(_need(b, "bbox_3d", wb), np.float64).ravel()
            int(_need(b, "bbox_label_3d", wb))
        except (TypeError, ValueError) as e:
            if "is missing" in str(e):
                raise
            raise ValueError(f"{wb}: bbox_3d / bbox_label_3d not numeric") from None
        if len(box) < 7 or not np.isfinite(box[:7]).all():
            raise ValueError(f"{wb}['bbox_3d']: expected 7 finite numbers (x y z l w h yaw), got {len(box)}")


def toolbox_frame(item: dict, folder: Path, categories: list[str], where: str,
                  image_scale: float = 1.0) -> tuple[Frame, np.ndarray]:
    """One ``data_list`` entry -> (Frame in the project's frame, (4, 4) lidar -> global pose)."""
    lp = _need(item, "lidar_points", where)
    cols = int(lp.get("num_pts_feats", 5))
    raw = read_bin(folder / _need(lp, "lidar_path", f"{where}['lidar_points']"), cols)   # (N, cols)
    cams = []
    for name, im in _need(item, "images", where).items():
        w = f"{where}['images'][{name!r}]"
        K = _json_matrix(_need(im, "cam2img", w), (3, 3), f"{w}['cam2img']")   # checked before any reading
        T = _json_matrix(_need(im, "lidar2cam", w), (4, 4), f"{w}['lidar2cam']")
        cams.append(camera_from_nusc(name, K, T, read_image(folder / _need(im, "img_path", w)), image_scale))
    boxes = [b for b in item.get("instances", []) if b.get("bbox_3d_isvalid", True)]
    labels, names = None, {}
    if boxes:
        bb = np.array([b["bbox_3d"][:7] for b in boxes], np.float64)  # (B, 7) lidar frame, z = centre
        cats = [categories[k] if 0 <= (k := int(b["bbox_label_3d"])) < len(categories) else "unknown"
                for b in boxes]                                        # -1: a class outside the list
        labels = box_labels(points_in_boxes(raw[:, :3].astype(np.float64), bb), cats)
        names = {str(i + 1): {"name": c, "label": semkitti_id(c)} for i, c in enumerate(cats)}
    pose = np.asarray(item.get("ego2global", np.eye(4)), np.float64) @ np.asarray(
        _need(lp, "lidar2ego", f"{where}['lidar_points']"), np.float64)
    meta = {"source": "toolbox-info", "token": item.get("token", ""), "instances": names}
    sid = f"{int(item.get('sample_idx', 0)):06d}"
    return Frame(to_xforward(raw), labels, cams, pose @ np.linalg.inv(R_XFWD_NUSC), sid, meta), pose


def convert_toolbox_info(info: str | Path, out: str | Path, sequence: str = "00",
                         image_scale: float = 1.0, overwrite: bool = False) -> Path:
    """Convert every sample of a toolbox info ``.pkl`` into ``out/sequences/<sequence>``; returns it.

    image_scale: resize factor of the images (calibration scaled to match), 1 = as recorded.
    ``out`` is claimed (:func:`~sal_lite.utils.claim_out_dir`) once the file has been read
    and every entry checked (:func:`check_item`: a bad matrix, a missing scan or image writes
    nothing): new, empty, or this very conversion's, unless ``overwrite``.
    """
    info = Path(info)
    spec = read_toolbox_info(info)
    cat_map = spec.get("metainfo", {}).get("categories", {})
    categories = [n for n, _ in sorted(cat_map.items(), key=lambda kv: kv[1])]
    for i, item in enumerate(spec["data_list"]):                  # every input check before --out is claimed
        check_item(item, info.parent, f"{info}: data_list[{i}]")
    claim_out_dir(out, "convert", overwrite, settings={"source": "toolbox-info", "info": str(info.resolve()),
                                                       "sequence": sequence, "image_scale": image_scale})
    root = Path(out) / "sequences" / sequence
    poses = []
    for i, item in enumerate(spec["data_list"]):
        frame, _ = toolbox_frame(item, info.parent, categories, f"{info}: data_list[{i}]", image_scale)
        write_scan(root, frame, out)
        poses.append(frame.pose)
    write_lidar_poses(root, np.stack(poses), None)
    return root


# --------------------------------------------------------------------------- nuScenes devkit
def _devkit():
    """Import the official nuScenes devkit lazily, with a clear message when it is missing."""
    try:
        from nuscenes.nuscenes import NuScenes
        from nuscenes.utils.geometry_utils import points_in_box, transform_matrix
        from pyquaternion import Quaternion
    except ImportError as e:
        raise MissingPackageError(f"convert nuscenes needs the official nuScenes devkit ({e.name} is missing): "
                          "pip install --no-deps nuscenes-devkit==1.2.0 pyquaternion cachetools") from None
    return NuScenes, points_in_box, transform_matrix, Quaternion


def _pose(record: dict, transform_matrix, Quaternion) -> np.ndarray:
    return transform_matrix(record["translation"], Quaternion(record["rotation"]))


def nuscenes_frame(nusc, sample: dict, sid: str, image_scale: float = 1.0) -> tuple[Frame, np.ndarray]:
    """One keyframe (``sample`` record) -> (Frame in the project's frame, (4, 4) lidar -> global)."""
    _, points_in_box, transform_matrix, Quaternion = _devkit()
    from nuscenes.utils.data_classes import LidarPointCloud
    lidar = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
    l2e = _pose(nusc.get("calibrated_sensor", lidar["calibrated_sensor_token"]), transform_matrix, Quaternion)
    e2g_l = _pose(nusc.get("ego_pose", lidar["ego_pose_token"]), transform_matrix, Quaternion)
    path, boxes, _ = nusc.get_sample_data(lidar["token"])             # boxes in the lidar frame
    raw = LidarPointCloud.from_file(path).points.T                     # (N, 4) x y z intensity
    cams = []
    for ch in sorted(c for c, t in sample["data"].items() if nusc.get("sample_data", t)["sensor_modality"] == "camera"):
        sd = nusc.get("sample_data", sample["data"][ch])
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        T = lidar_to_camera(l2e, e2g_l, _pose(nusc.get("ego_pose", sd["ego_pose_token"]), transform_matrix, Quaternion),
                            _pose(cs, transform_matrix, Quaternion))
        image = read_image(nusc.get_sample_data_path(sd["token"]), (sd["width"], sd["height"]))
        cams.append(camera_from_nusc(ch, cs["camera_intrinsic"], T, image, image_scale))
    index = np.full(len(raw), -1, np.int64)
    for b in range(len(boxes) - 1, -1, -1):                            # the first box wins
        index[points_in_box(boxes[b], raw[:, :3].T.astype(np.float64))] = b
    cats = [b.name for b in boxes]
    meta = {"source": "nuscenes", "token": sample["token"], "lidar_token": lidar["token"],
            "instances": {str(i + 1): {"name": c, "label": semkitti_id(c), "token": b.token}
                          for i, (c, b) in enumerate(zip(cats, boxes))}}
    pose = e2g_l @ l2e
    return Frame(to_xforward(raw), box_labels(index, cats) if boxes else None, cams,
                 pose @ np.linalg.inv(R_XFWD_NUSC), sid, meta), pose


def convert_nuscenes(dataroot: str | Path, version: str, out: str | Path,
                     scenes: list[str] | None = None, image_scale: float = 1.0,
                     overwrite: bool = False) -> list[Path]:
    """Convert the keyframes of each scene (all, or those named) into ``out/sequences/NN``.

    image_scale: resize factor of the images (calibration scaled to match), 1 = as recorded.
    ``out`` is claimed as in :func:`convert_toolbox_info` once the tables are read.
    Writes ``out/scenes.json`` (sequence -> scene name, sample tokens); returns the sequence folders.
    """
    dataroot = Path(dataroot)
    if not (dataroot / version).is_dir():
        raise FileNotFoundError(f"{dataroot / version}: no nuScenes tables (expected "
                                f"{dataroot}/{version}/scene.json, sample.json, ...)")
    NuScenes = _devkit()[0]
    nusc = NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    chosen = [s for s in nusc.scene if scenes is None or s["name"] in scenes]
    missing = sorted(set(scenes or []) - {s["name"] for s in chosen})
    if missing:
        raise ValueError(f"{dataroot / version}/scene.json: no scene {missing} (has "
                         f"{[s['name'] for s in nusc.scene][:10]}...)")
    for scene in chosen:                                           # every file present before --out is claimed
        token = scene["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            for ch, t in sample["data"].items():
                if nusc.get("sample_data", t)["sensor_modality"] in ("lidar", "camera"):
                    _input_file(Path(nusc.get_sample_data_path(t)), f"{scene['name']} {ch} file")
            token = sample["next"]
    claim_out_dir(out, "convert", overwrite, settings={"source": "nuscenes", "dataroot": str(dataroot.resolve()),
                                                       "version": version, "scenes": scenes, "image_scale": image_scale})
    index, roots = {}, []
    for k, scene in enumerate(chosen):
        root = Path(out) / "sequences" / f"{k:02d}"
        tokens, poses, token = [], [], scene["first_sample_token"]
        while token:
            sample = nusc.get("sample", token)
            frame, _ = nuscenes_frame(nusc, sample, f"{len(tokens):06d}", image_scale)
            write_scan(root, frame, out)
            poses.append(frame.pose)
            tokens.append(token)
            token = sample["next"]
        write_lidar_poses(root, np.stack(poses), None)
        index[f"{k:02d}"] = {"scene": scene["name"], "samples": tokens}
        roots.append(root)
    atomic_write(Path(out) / "scenes.json", json.dumps(index, indent=1).encode())
    return roots


# --------------------------------------------------------------------------- CLI
def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="source", required=True, metavar="SOURCE")
    n = sub.add_parser("nuscenes", help="a nuScenes dataroot (official devkit)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    n.add_argument("--dataroot", required=True, help="folder holding v1.0-*/ tables, samples/, sweeps/")
    n.add_argument("--version", default="v1.0-mini", help="table version folder")
    n.add_argument("--out", required=True, help="output root (sequences/NN/, one per scene)")
    n.add_argument("--scenes", nargs="*", default=None, help="scene names (default: all)")
    n.add_argument("--image-scale", type=float_in(0, 1, lo_open=True), default=1.0,
                   help="resize images (and calibration) by this factor")
    n.add_argument("--overwrite", action="store_true", help="write into an --out that holds other files")
    t = sub.add_parser("toolbox-info", help="a 3D-detection toolbox info .pkl (version 1.1)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    t.add_argument("--info", required=True, help="the .pkl; lidar and image paths are relative to its folder")
    t.add_argument("--out", required=True, help="output root (sequences/00/)")
    t.add_argument("--image-scale", type=float_in(0, 1, lo_open=True), default=1.0,
                   help="resize images (and calibration) by this factor")
    t.add_argument("--overwrite", action="store_true", help="write into an --out that holds other files")


def run(args: argparse.Namespace) -> int:
    if args.source == "nuscenes":
        roots = convert_nuscenes(args.dataroot, args.version, args.out, args.scenes, args.image_scale, args.overwrite)
    else:
        roots = [convert_toolbox_info(args.info, args.out, image_scale=args.image_scale, overwrite=args.overwrite)]
    for r in roots:
        print(f"wrote {r} ({len(list((r / 'velodyne').glob('*.bin')))} scans)")
    return 0
