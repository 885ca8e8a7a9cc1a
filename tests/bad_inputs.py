"""Bad inputs given to ``python -m sal_lite`` and the one-line message each must print.

Used by ``tests/test_bad_inputs.py`` (each case through :func:`sal_lite.cli.main`
in-process: exit code != 0, one ``error:`` line with the key words, no traceback) and to
regenerate ``docs/bad_inputs.md`` from what the code prints:

    python tests/bad_inputs.py            # rewrites docs/bad_inputs.md (about 20 s)

Inputs are tiny and made under one temporary folder (:func:`make_env`): two scans of
``data_samples/kitti/sequences/00`` with their calibration, images and labels, plus broken
copies. Paths in the table are written relative to that folder as ``$TMP``.
"""
from __future__ import annotations

import contextlib
import copy
import io
import os
import pickle
import shutil
import sys
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "data_samples" / "kitti" / "sequences" / "00"
ASSETS = ROOT / "sal_lite" / "assets"
CKPT = ASSETS / "sal_classroom_pseudo.pt"
DOC = ROOT / "docs" / "bad_inputs.md"
SCANS = ("000012", "000013")


class Payload:
    """A pickle that creates a marker file when unpickled (a crafted checkpoint)."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def copy_sequence(dst: Path, scans=SCANS, images: bool = True) -> Path:
    """A SemanticKITTI sequence folder at ``dst`` with ``scans`` of the shipped sample."""
    for sub in ("velodyne", "labels", "image_2", "meta"):
        (dst / sub).mkdir(parents=True, exist_ok=True)
    shutil.copy(SAMPLE / "calib.txt", dst / "calib.txt")
    for s in scans:
        shutil.copy(SAMPLE / "velodyne" / f"{s}.bin", dst / "velodyne")
        shutil.copy(SAMPLE / "labels" / f"{s}.label", dst / "labels")
        shutil.copy(SAMPLE / "meta" / f"{s}.json", dst / "meta")
        if images:
            shutil.copy(SAMPLE / "image_2" / f"{s}.png", dst / "image_2")
    return dst


def _points(seq: Path, edit) -> Path:
    """Rewrite the first scan of ``seq`` with ``edit(points)``; -> seq."""
    f = seq / "velodyne" / f"{SCANS[0]}.bin"
    pts = np.fromfile(f, np.float32).reshape(-1, 4)
    edit(pts)
    pts.tofile(f)
    return seq


def _calib(seq: Path, edit) -> Path:
    """Rewrite ``Tr`` of ``seq/calib.txt`` with ``edit(T (4, 4)) -> T``; -> seq."""
    lines = (seq / "calib.txt").read_text().splitlines()
    for i, line in enumerate(lines):
        if line.startswith("Tr:"):
            T = np.eye(4)
            T[:3] = np.array(line.split()[1:], float).reshape(3, 4)
            lines[i] = "Tr: " + " ".join(f"{v:.12e}" for v in edit(T)[:3].ravel())
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    return seq


def _inverted_rig(dst: Path) -> Path:
    """The first scan of ``data_samples/nuscenes`` with every ``T_cam_lidar`` of its
    cameras.json inverted (camera->lidar given); -> the sequence folder."""
    import json
    src = ROOT / "data_samples" / "nuscenes" / "sequences" / "00"
    spec = json.loads((src / "cameras.json").read_text())
    (dst / "velodyne").mkdir(parents=True)
    shutil.copy(src / "velodyne" / "000000.bin", dst / "velodyne")
    for cam in spec["cameras"]:
        cam["T_cam_lidar"] = np.linalg.inv(np.array(cam["T_cam_lidar"])).tolist()
        (dst / cam["image_dir"]).mkdir()
        shutil.copy(src / cam["image_dir"] / "000000.png", dst / cam["image_dir"])
    (dst / "cameras.json").write_text(json.dumps(spec))
    return dst


def _half_images(seq: Path) -> Path:
    """Replace the images of ``seq`` by half-size copies (calibration unchanged); -> seq."""
    import cv2
    for f in (seq / "image_2").glob("*.png"):
        img = cv2.imread(str(f))
        cv2.imwrite(str(f), cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2)))
    return seq


def _other_settings(seq: Path, out: Path) -> Path:
    """A finished pseudo-label file of ``seq``'s first scan in ``out`` made with ``--refine
    filter`` (same inputs and weights); -> out."""
    from sal_lite.lidar.engine import get_config, model_fingerprint
    from sal_lite.lidar.pseudo_io import pseudo_path, write_pseudo
    from sal_lite.lidar.runner import inputs_sha256
    cfg = get_config("classroom", refine="filter")
    n = (seq / "velodyne" / f"{SCANS[0]}.bin").stat().st_size // 16
    write_pseudo(pseudo_path(out, seq.name, SCANS[0]), np.zeros(n, np.int32), np.zeros((0, 128), np.float32),
                 {"config": asdict(cfg), "inputs_sha256": inputs_sha256(seq, SCANS[0]),
                  "models": model_fingerprint(cfg)})
    return out


def make_env(tmp: Path) -> dict[str, Path]:
    """All inputs of :data:`CASES` under ``tmp``; -> name -> path."""
    import torch

    from sal_lite.lidar.pseudo_io import write_pseudo
    e = {"tmp": tmp, "seq": copy_sequence(tmp / "seq"), "ckpt": CKPT,
         "liteclip": ASSETS / "liteclip.pt", "marker": tmp / "PWNED"}
    e["empty"] = tmp / "empty"
    (e["empty"] / "velodyne").mkdir(parents=True)
    e["afile"] = tmp / "afile.txt"
    e["afile"].write_text("not a folder\n")
    e["trunc_bin"] = _points(copy_sequence(tmp / "trunc_bin", images=False), lambda p: None)
    f = e["trunc_bin"] / "velodyne" / f"{SCANS[0]}.bin"
    f.write_bytes(f.read_bytes()[:-6])
    e["nan"] = _points(copy_sequence(tmp / "nan", images=False), lambda p: p.__setitem__((5, 0), np.nan))
    e["far"] = _points(copy_sequence(tmp / "far", images=False), lambda p: p.__setitem__((5, 0), 1e30))
    e["rem255"] = _points(copy_sequence(tmp / "rem255"), lambda p: p.__setitem__((slice(None), 3), p[:, 3] * 255))
    e["inverted"] = _calib(copy_sequence(tmp / "inverted"), np.linalg.inv)
    e["inverted_rig"] = _inverted_rig(tmp / "inverted_rig")
    e["half"] = _half_images(copy_sequence(tmp / "half"))
    e["badlabel"] = copy_sequence(tmp / "badlabel", images=False)
    lab = e["badlabel"] / "labels" / f"{SCANS[0]}.label"
    lab.write_bytes(lab.read_bytes()[:-40])
    e["nopseudo"] = copy_sequence(tmp / "nopseudo", scans=SCANS[:1], images=False)
    e["corrupt_ckpt"] = tmp / "corrupt.pt"
    e["corrupt_ckpt"].write_bytes(b"this is not a checkpoint" * 10)
    e["trunc_ckpt"] = tmp / "truncated.pt"
    e["trunc_ckpt"].write_bytes(CKPT.read_bytes()[:4000])
    e["empty_ckpt"] = tmp / "empty.pt"
    e["empty_ckpt"].write_bytes(b"")
    e["crafted"] = tmp / "crafted.pt"
    torch.save({"model": Payload(e["marker"]), "preset": {}, "token_dim": 0}, e["crafted"])
    e["foreign_npz"] = tmp / f"{SCANS[0]}.npz"
    np.savez(e["foreign_npz"], points=np.zeros((3, 4), np.float32))
    e["trunc_npz"] = tmp / "trunc" / f"{SCANS[0]}.npz"
    e["trunc_npz"].parent.mkdir()
    with zipfile.ZipFile(e["trunc_npz"], "w") as z:
        z.writestr("instance.npy", b"\x93NUMPY")
    e["trunc_npz"].write_bytes(e["trunc_npz"].read_bytes()[:30])
    e["object_npz"] = tmp / "obj" / f"{SCANS[0]}.npz"
    e["object_npz"].parent.mkdir()
    np.savez(e["object_npz"], instance=np.array([{"a": 1}], dtype=object), tokens=np.zeros((0, 2), np.float32),
             version=np.int64(1), settings=np.array("{}"))
    e["short_npz"] = tmp / "short" / f"{SCANS[0]}.npz"
    write_pseudo(e["short_npz"], np.ones(10, np.int32), np.ones((1, 128), np.float32), {})
    e["other_settings"] = _other_settings(copy_sequence(tmp / "other_settings", scans=SCANS[:1]), tmp / "os_out")
    e["existing"] = tmp / "existing.pt"              # a checkpoint 'train' would overwrite
    e["existing"].write_bytes(b"")
    e["resume"] = tmp / "resume.pt"                  # the classroom preset at lr 3e-3 (epochs 0)
    ck = torch.load(CKPT, weights_only=True)
    torch.save(ck, e["resume"])
    e["outdir"] = tmp / "outdir"
    _round_two_env(e, tmp)
    make_env_part_b(tmp, e)
    return e


def _calib_key(seq: Path, key: str, values) -> Path:
    """Replace the values of ``key`` in ``seq/calib.txt`` by ``values`` (12 numbers); -> seq."""
    lines = (seq / "calib.txt").read_text().splitlines()
    lines = [f"{key}: " + " ".join(str(v) for v in values) if ln.startswith(f"{key}:") else ln for ln in lines]
    (seq / "calib.txt").write_text("\n".join(lines) + "\n")
    return seq


def _resized_images(seq: Path, scale: float) -> Path:
    """Replace the images of ``seq`` by copies resized by ``scale`` (calibration unchanged); -> seq."""
    import cv2
    for f in (seq / "image_2").glob("*.png"):
        img = cv2.imread(str(f))
        cv2.imwrite(str(f), cv2.resize(img, (round(img.shape[1] * scale), round(img.shape[0] * scale))))
    return seq


def _rig(dst: Path, edit) -> Path:
    """The first scan of ``data_samples/nuscenes`` with ``edit(spec)`` applied to its cameras.json
    (``edit`` may return bytes to write instead); -> the sequence folder."""
    import json
    src = ROOT / "data_samples" / "nuscenes" / "sequences" / "00"
    spec = json.loads((src / "cameras.json").read_text())
    (dst / "velodyne").mkdir(parents=True)
    shutil.copy(src / "velodyne" / "000000.bin", dst / "velodyne")
    for cam in spec["cameras"]:
        (dst / cam["image_dir"]).mkdir()
        shutil.copy(src / cam["image_dir"] / "000000.png", dst / cam["image_dir"])
    out = edit(spec)
    (dst / "cameras.json").write_bytes(out if isinstance(out, bytes) else json.dumps(spec).encode())
    return dst


def _edited_ckpt(src: Path, dst: Path, edit) -> Path:
    """A copy of checkpoint ``src`` at ``dst`` with ``edit(checkpoint dict)`` applied; -> dst."""
    import torch
    ck = torch.load(src, weights_only=True)
    edit(ck)
    torch.save(ck, dst)
    return dst


BINARY = b"\xff\xd8\xff\xe0 JFIF binary, not text \x00\x01"
POSE_I = "1 0 0 0 0 1 0 0 0 0 1 0"


def make_env_part_b(tmp: Path, e: dict[str, Path]) -> None:
    """The inputs of the round-two (part B) cases, added to ``e``: data that disagrees with
    its calibration, missing or binary calibration files, checkpoints of another shape."""
    e["resized80"] = _resized_images(copy_sequence(tmp / "resized80"), 0.8)
    e["no_image_dir"] = copy_sequence(tmp / "no_image_dir", images=False)
    shutil.rmtree(e["no_image_dir"] / "image_2")
    e["no_calib"] = copy_sequence(tmp / "no_calib")
    (e["no_calib"] / "calib.txt").unlink()
    e["p2_zero"] = _calib_key(copy_sequence(tmp / "p2_zero"), "P2", [0] * 12)
    e["tr_nan"] = _calib_key(copy_sequence(tmp / "tr_nan"), "Tr", [1, 0, 0, 0, 0, "nan", 0, 0, 0, 0, 1, 0])
    e["tr_zero"] = _calib_key(copy_sequence(tmp / "tr_zero", images=False), "Tr", [0] * 12)
    shutil.rmtree(e["tr_zero"] / "image_2")
    (e["tr_zero"] / "poses.txt").write_text(f"{POSE_I}\n{POSE_I}\n")
    e["empty_bin"] = copy_sequence(tmp / "empty_bin", images=False)
    (e["empty_bin"] / "velodyne" / f"{SCANS[0]}.bin").write_bytes(b"")
    e["binary_calib"] = copy_sequence(tmp / "binary_calib")
    (e["binary_calib"] / "calib.txt").write_bytes(BINARY)
    e["binary_layout"] = copy_sequence(tmp / "binary_layout", images=False)
    (e["binary_layout"] / "layout.json").write_bytes(BINARY)
    e["binary_rig"] = _rig(tmp / "binary_rig", lambda spec: BINARY)
    e["rig_p_zero"] = _rig(tmp / "rig_p_zero", lambda spec: spec["cameras"][2].__setitem__("P", [[0] * 4] * 3))
    e["rig_t_scaled"] = _rig(tmp / "rig_t_scaled", lambda spec: spec["cameras"][0].__setitem__(
        "T_cam_lidar", (2 * np.array(spec["cameras"][0]["T_cam_lidar"])).tolist()))
    e["seqs_is_file"] = tmp / "seqs_is_file"                    # an --out whose sequences/ is a file
    e["seqs_is_file"].mkdir()
    (e["seqs_is_file"] / "sequences").write_text("a file\n")
    e["long_name"] = tmp / ("x" * 300)
    e["empty_info"] = tmp / "empty_info.pkl"                    # a toolbox info .pkl without samples
    e["empty_info"].write_bytes(pickle.dumps({"metainfo": {"version": "1.1"}, "data_list": []}))
    e["info_3x3"] = tmp / "info_3x3" / "info.pkl"              # a camera's lidar2cam given 3x3 (no translation)
    e["info_3x3"].parent.mkdir()
    np.zeros((10, 5), np.float32).tofile(e["info_3x3"].parent / "lidar.bin")
    cam = {"img_path": "cam.png", "cam2img": np.eye(3).tolist(), "lidar2cam": np.eye(3).tolist()}
    e["info_3x3"].write_bytes(pickle.dumps({"metainfo": {"version": "1.1"}, "data_list": [
        {"lidar_points": {"lidar_path": "lidar.bin", "num_pts_feats": 5, "lidar2ego": np.eye(4).tolist()},
         "images": {"CAM_FRONT": cam}, "sample_idx": 0}]}))
    info2 = tmp / "info2"                                      # convert: bad inputs found only past the first read
    info2.mkdir()
    e["info_no_image"] = _tiny_info(info2, "no_image.pkl", [_info_item() | {"images": {"CAM_FRONT": {
        "img_path": "missing.jpg", "cam2img": np.eye(3), "lidar2cam": np.eye(4)}}}])
    e["info_second_k"] = _tiny_info(info2, "second_k.pkl", [_info_item(0), _info_item(1) | {"images": {"CAM_FRONT": {
        "img_path": "front.jpg", "cam2img": np.eye(2), "lidar2cam": np.eye(4)}}}])
    e["gt_ckpt"] = ASSETS / "sal_classroom_gt.pt"
    e["ckpt_dmodel"] = _edited_ckpt(CKPT, tmp / "d_model_128.pt", lambda ck: ck["preset"]["model"].update(
        d_model=128, ffn_dim=256))
    e["ckpt_token_dim"] = _edited_ckpt(CKPT, tmp / "token_dim_64.pt", lambda ck: ck.update(token_dim=64))
    e["ckpt_missing"] = _edited_ckpt(CKPT, tmp / "missing_tensor.pt", lambda ck: ck["model"].pop("mem_proj.weight"))
    e["ckpt_nan"] = _edited_ckpt(CKPT, tmp / "nan_weights.pt", lambda ck: ck["model"]["mem_proj.weight"].fill_(np.nan))
    e["ckpt_no_d_model"] = _edited_ckpt(CKPT, tmp / "no_d_model.pt", lambda ck: ck["preset"]["model"].pop("d_model"))
    e["sam_setting"] = _edited_ckpt(ASSETS / "litesam.pt", tmp / "litesam_setting.pt",
                                    lambda ck: ck["config"].update(unknown_setting=1))
    e["clip_missing"] = _edited_ckpt(ASSETS / "liteclip.pt", tmp / "liteclip_missing.pt",
                                     lambda ck: ck["state_dict"].pop(sorted(ck["state_dict"])[0]))
    e["sam_shape"] = _edited_ckpt(ASSETS / "litesam.pt", tmp / "litesam_shape.pt", lambda ck: ck["state_dict"].update(
        {k: v[:1].clone() for k, v in list(ck["state_dict"].items())[:1]}))
    e["resume_other"] = _edited_ckpt(ASSETS / "sal_classroom_gt.pt", tmp / "resume_other.pt", lambda ck: ck.update(
        model=copy.deepcopy(ck["model"]) | {"mem_proj.weight": ck["model"]["mem_proj.weight"][:, :8].clone()}))


def _tiny_info(tmp: Path, name: str, items: list[dict], metainfo: dict | None = None) -> Path:
    """A toolbox info .pkl ``tmp/name`` beside a 2-point scan and an 8x8 image."""
    import pickle

    import cv2
    np.zeros(10, np.float32).tofile(tmp / "scan.pcd.bin")
    cv2.imwrite(str(tmp / "front.jpg"), np.zeros((8, 8, 3), np.uint8))
    (tmp / name).write_bytes(pickle.dumps({"metainfo": metainfo or {"info_version": "1.1"}, "data_list": items}))
    return tmp / name


def _info_item(idx=0, cam="CAM_FRONT") -> dict:
    return {"sample_idx": idx, "lidar_points": {"num_pts_feats": 5, "lidar_path": "scan.pcd.bin",
                                                "lidar2ego": np.eye(4)},
            "images": {cam: {"img_path": "front.jpg", "cam2img": np.eye(3), "lidar2cam": np.eye(4)}}}


def _round_two_env(e: dict[str, Path], tmp: Path) -> None:
    """Inputs of the round-two (part A) cases: existing output folders, untrusted .pkl files,
    a cameras.json pointing outside its sequence, a lock held by another run."""
    import json
    import pickle

    from sal_lite.lidar.pseudo_io import pseudo_path, write_pseudo
    e["dataset_root"] = tmp / "dataset_root"                          # an existing KITTI-layout root
    copy_sequence(e["dataset_root"] / "sequences" / "00", scans=SCANS[:1])
    e["pseudo_root"] = tmp / "pseudo_root"                            # an existing pseudo-label root
    write_pseudo(pseudo_path(e["pseudo_root"], "00", SCANS[0]), np.zeros(4, np.int32), np.zeros((0, 8), np.float32), {})
    (e["pseudo_root"] / ".sal_lite_out.json").write_text(json.dumps({"command": "pseudo-label", "settings": None}))
    info = tmp / "info"
    info.mkdir()
    e["info_ok"] = _tiny_info(info, "ok.pkl", [_info_item()])
    e["info_cam_dotdot"] = _tiny_info(info, "cam_dotdot.pkl", [_info_item(cam="../../../ESCAPED")])
    e["info_neg_idx"] = _tiny_info(info, "neg_idx.pkl", [_info_item(idx=-1)])
    e["info_dup_idx"] = _tiny_info(info, "dup_idx.pkl", [_info_item(0), _info_item(0)])
    e["info_v2"] = _tiny_info(info, "v2.pkl", [_info_item()], {"info_version": "2.0"})
    e["info_crafted"] = info / "crafted.pkl"
    e["info_crafted"].write_bytes(pickle.dumps({"metainfo": {}, "data_list": [Payload(e["marker"])]}))
    e["conv_out"] = tmp / "conv_out"
    e["image_dir_up"] = _inverted_rig(tmp / "image_dir_up")
    spec = json.loads((e["image_dir_up"] / "cameras.json").read_text())
    spec["cameras"][0]["image_dir"] = "../../.."
    (e["image_dir_up"] / "cameras.json").write_text(json.dumps(spec))
    e["locked"] = tmp / "locked"                                      # a run on another host holds the lock
    e["locked"].mkdir()
    (e["locked"] / ".sal_lite.lock.shard0of1").write_text(json.dumps(
        {"pid": 4242, "host": "otherhost", "command": "python -m sal_lite pseudo-label --data d --out locked"}))


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv`` (with ``{name}`` placeholders for :func:`make_env` paths),
    the key words the error line must contain, and what is wrong, for the table."""

    name: str
    what: str
    argv: tuple[str, ...]
    words: tuple[str, ...]
    code: int = 2
    absent: str = ""               # a module that must not be installed for the case (else it is skipped)

    def args(self, env: dict[str, Path]) -> list[str]:
        """argv with the placeholders filled in."""
        return [a.format(**{k: str(v) for k, v in env.items()}) for a in self.argv]


PL = ("pseudo-label", "--no-progress")
PRED = ("predict", "--ckpt", "{ckpt}", "--data", "{seq}", "--out", "{outdir}")
TRAIN = ("train", "--data", "{seq}", "--labels", "gt", "--out", "{outdir}/t.pt")
QUERY = ("prompt", "--ckpt", "{ckpt}", "--data", "{seq}", "--scan", "000012", "car")
CASES: tuple[Case, ...] = (
    Case("missing_data", "--data does not exist", (*PL, "--data", "{tmp}/nope", "--out", "{outdir}"),
         ("nope", "velodyne")),
    Case("data_is_file", "--data is a file", (*PL, "--data", "{afile}", "--out", "{outdir}"),
         ("afile.txt", "got a file")),
    Case("empty_velodyne", "velodyne/ has no scans", (*PL, "--data", "{empty}", "--out", "{outdir}"),
         ("empty", "got none")),
    Case("truncated_bin", "a .bin cut short (not 16 bytes per point)",
         (*PL, "--data", "{trunc_bin}", "--out", "{outdir}"), ("000012.bin", "multiple of 16")),
    Case("nan_points", "a NaN coordinate", ("predict", "--ckpt", "{ckpt}", "--data", "{nan}", "--out", "{outdir}"),
         ("000012.bin", "NaN")),
    Case("point_1e30_predict", "a point at 1e30 m (predict)",
         ("predict", "--ckpt", "{ckpt}", "--data", "{far}", "--out", "{outdir}"), ("000012.bin", "1000 m")),
    Case("point_1e30_pseudo", "a point at 1e30 m (pseudo-label)",
         (*PL, "--data", "{far}", "--out", "{outdir}"), ("000012.bin", "1000 m")),
    Case("point_1e30_train", "a point at 1e30 m (train)",
         ("train", "--data", "{far}", "--labels", "gt", "--out", "{outdir}/t.pt"), ("000012.bin", "1000 m")),
    Case("label_wrong_length", "a .label with fewer entries than points",
         ("evaluate", "--data", "{badlabel}"), ("000012.label", "expected")),
    Case("shard_5_of_4", "--shard 5/4", (*PL, "--data", "{seq}", "--out", "{outdir}", "--shard", "5/4"),
         ("--shard", "0 <= K < N")),
    Case("shard_0_of_0", "--shard 0/0", (*PL, "--data", "{seq}", "--out", "{outdir}", "--shard", "0/0"),
         ("--shard", "N >= 1")),
    Case("shard_text", "--shard not K/N", (*PL, "--data", "{seq}", "--out", "{outdir}", "--shard", "half"),
         ("--shard", "K/N")),
    Case("workers_0", "--workers 0", (*PL, "--data", "{seq}", "--out", "{outdir}", "--workers", "0"),
         ("--workers", "positive")),
    Case("workers_neg", "--workers -1", (*PL, "--data", "{seq}", "--out", "{outdir}", "--workers", "-1"),
         ("--workers", "positive")),
    Case("limit_neg", "predict --limit -1 (used to skip the last scan)",
         ("predict", "--ckpt", "{ckpt}", "--data", "{seq}", "--limit", "-1"), ("--limit", "positive")),
    Case("train_limit_0", "train --limit 0", ("train", "--data", "{seq}", "--out", "{outdir}/t.pt", "--limit", "0"),
         ("--limit", "positive")),
    Case("synth_scans_0", "synth --scans 0", ("synth", "--scans", "0", "--out", "{outdir}"), ("--scans", "positive")),
    Case("demo_scans_0", "demo --scans 0", ("demo", "--data", "{seq}", "--scans", "0", "--out", "{outdir}"),
         ("--scans", "N >= 1")),
    Case("demo_scans_missing", "demo --scans with an id not in the data",
         ("demo", "--data", "{seq}", "--scans", "000099", "--out", "{outdir}"), ("--scans", "000099")),
    Case("out_is_file_pseudo", "pseudo-label --out is a file", (*PL, "--data", "{seq}", "--out", "{afile}"),
         ("--out", "afile.txt", "is a file")),
    Case("out_under_file_predict", "predict --out under a file (not creatable)",
         ("predict", "--ckpt", "{ckpt}", "--data", "{seq}", "--out", "{afile}/pred"), ("--out", "afile.txt")),
    Case("out_under_file_train", "train --out under a file",
         ("train", "--data", "{seq}", "--labels", "gt", "--out", "{afile}/m.pt"), ("--out", "afile.txt")),
    Case("out_is_dir_train", "train --out is a folder", ("train", "--data", "{seq}", "--labels", "gt", "--out", "{tmp}"),
         ("--out", "folder")),
    Case("out_under_file_synth", "synth --out under a file", ("synth", "--out", "{afile}/s"), ("--out", "afile.txt")),
    Case("out_under_file_demo", "demo --out under a file", ("demo", "--data", "{seq}", "--out", "{afile}/d"),
         ("--out", "afile.txt")),
    Case("out_under_file_clip", "train-clip --out under a file", ("train-clip", "--out", "{afile}/c.pt"),
         ("--out", "afile.txt")),
    Case("out_under_file_prompt", "prompt --out (figure) under a file",
         ("prompt", "--ckpt", "{ckpt}", "--data", "{seq}", "--scan", "000012", "car", "--out", "{afile}/q.png"),
         ("--out", "afile.txt")),
    Case("train_existing", "train onto an existing checkpoint (no --resume / --overwrite)",
         ("train", "--data", "{seq}", "--labels", "gt", "--out", "{existing}"), ("existing.pt", "--overwrite")),
    Case("resume_changed_lr", "train --resume with a changed --lr",
         ("train", "--data", "{seq}", "--labels", "gt", "--out", "{resume}", "--resume", "--lr", "0.5"),
         ("resume.pt", "train.lr", "0.5", "--force")),
    Case("corrupt_ckpt", "a checkpoint that is random bytes",
         ("predict", "--ckpt", "{corrupt_ckpt}", "--data", "{seq}", "--out", "{outdir}"), ("corrupt.pt", "expected")),
    Case("truncated_ckpt", "a checkpoint cut short",
         ("predict", "--ckpt", "{trunc_ckpt}", "--data", "{seq}", "--out", "{outdir}"), ("truncated.pt", "truncated")),
    Case("empty_ckpt", "an empty checkpoint file",
         ("predict", "--ckpt", "{empty_ckpt}", "--data", "{seq}", "--out", "{outdir}"), ("empty.pt", "expected")),
    Case("missing_ckpt", "predict --ckpt does not exist",
         ("predict", "--ckpt", "{tmp}/none.pt", "--data", "{seq}", "--out", "{outdir}"), ("none.pt", "not found")),
    Case("ckpt_is_dir", "predict --ckpt is a folder",
         ("predict", "--ckpt", "{tmp}", "--data", "{seq}", "--out", "{outdir}"), ("directory",)),
    Case("foreign_ckpt", "a checkpoint of another kind (liteclip.pt given to predict)",
         ("predict", "--ckpt", "{liteclip}", "--data", "{seq}", "--out", "{outdir}"), ("liteclip.pt", "SAL model")),
    Case("crafted_predict", "a crafted pickle (would create a file) to predict",
         ("predict", "--ckpt", "{crafted}", "--data", "{seq}", "--out", "{outdir}"), ("crafted.pt", "refused")),
    Case("crafted_prompt", "a crafted pickle to prompt --ckpt",
         ("prompt", "--ckpt", "{crafted}", "--data", "{seq}", "--scan", "000012", "car"), ("crafted.pt", "refused")),
    Case("crafted_resume", "a crafted pickle to train --resume",
         ("train", "--data", "{seq}", "--labels", "gt", "--out", "{crafted}", "--resume"), ("crafted.pt", "refused")),
    Case("crafted_clip", "a crafted pickle as the LiteCLIP checkpoint",
         ("prompt", "--ckpt", "{ckpt}", "--data", "{seq}", "--scan", "000012", "car", "--clip-checkpoint", "{crafted}"),
         ("crafted.pt", "refused")),
    Case("corrupt_clip_workers", "pseudo-label --workers 2 with a corrupt --clip-checkpoint",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--workers", "2", "--clip-checkpoint", "{corrupt_ckpt}"),
         ("corrupt.pt", "LiteCLIP")),
    Case("missing_sam", "pseudo-label --backend sam with a missing --sam-checkpoint",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--backend", "sam", "--sam-checkpoint", "{tmp}/sam.pth"),
         ("--sam-checkpoint", "sam.pth")),
    Case("foreign_npz", "an .npz that is not a pseudo-label file (prompt --labels)",
         ("prompt", "--labels", "{foreign_npz}", "--data", "{seq}", "car"), ("000012.npz", "missing keys")),
    Case("truncated_npz", "a truncated pseudo-label .npz",
         ("prompt", "--labels", "{trunc_npz}", "--data", "{seq}", "car"), ("000012.npz", "corrupt")),
    Case("object_npz", "an .npz with pickled (object) arrays",
         ("prompt", "--labels", "{object_npz}", "--data", "{seq}", "car"), ("000012.npz", "pickled")),
    Case("npz_wrong_length", "a pseudo-label file with fewer entries than the scan has points",
         ("prompt", "--labels", "{short_npz}", "--data", "{seq}", "car"), ("000012.npz", "10 entries")),
    Case("out_other_settings", "pseudo-label into an --out made with other settings",
         (*PL, "--data", "{tmp}/other_settings", "--out", "{other_settings}"), ("000012.npz", "--overwrite")),
    Case("predict_empty", "predict on a velodyne/ with no scans",
         ("predict", "--ckpt", "{ckpt}", "--data", "{empty}", "--out", "{outdir}"), ("empty", "got none")),
    Case("train_empty", "train on a velodyne/ with no scans",
         ("train", "--data", "{empty}", "--labels", "gt", "--out", "{outdir}/t.pt"), ("empty", "got none")),
    Case("no_pseudo_labels", "train --labels pseudo without pseudo-label files",
         ("train", "--data", "{nopseudo}", "--labels", "pseudo", "--out", "{outdir}/t.pt"), ("000012.npz", "missing")),
    Case("evaluate_no_predictions", "evaluate without prediction files", ("evaluate", "--data", "{seq}"),
         ("000012.label", "predictions")),
    Case("evaluate_missing_data", "evaluate --data does not exist", ("evaluate", "--data", "{tmp}/nope"),
         ("nope", "velodyne")),
    Case("tour_scan_missing", "tour --scan 000099 (not in the data)",
         ("tour", "--data", "{seq}", "--scan", "000099", "--out", "{outdir}"), ("000099",)),
    Case("tour_scan_index", "tour --scan 99 (an index past the end)",
         ("tour", "--data", "{seq}", "--scan", "99", "--out", "{outdir}"), ("scan index 99", "out of range")),
    Case("prompt_scan_missing", "prompt --scan not in the data",
         ("prompt", "--ckpt", "{ckpt}", "--data", "{seq}", "--scan", "000099", "car"), ("--scan", "000099")),
    Case("prompt_no_scan", "prompt --ckpt without --scan", ("prompt", "--ckpt", "{ckpt}", "--data", "{seq}", "car"),
         ("--scan",)),
    Case("prompt_camera", "prompt --camera not in the rig",
         ("prompt", "--ckpt", "{ckpt}", "--data", "{seq}", "--scan", "000012", "car", "--camera", "CAM_X"),
         ("--camera", "CAM_X")),
    Case("prompt_empty_text", "prompt with an empty text",
         ("prompt", "--ckpt", "{ckpt}", "--data", "{seq}", "--scan", "000012", ""), ("empty prompt",)),
    Case("unknown_backend", "pseudo-label --backend unknown",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--backend", "magic"), ("--backend", "magic")),
    Case("unknown_preset", "train --preset unknown",
         ("train", "--data", "{seq}", "--labels", "gt", "--preset", "huge", "--out", "{outdir}/t.pt"),
         ("preset", "huge")),
    Case("unknown_command", "an unknown command", ("segment",), ("segment",)),
    Case("remission_255", "remission 0-255 instead of 0-1", (*PL, "--data", "{rem255}", "--out", "{outdir}"),
         ("000012.bin", "remission", "255")),
    Case("inverted_transform", "calib.txt Tr given camera->lidar (inverted)",
         (*PL, "--data", "{inverted}", "--out", "{outdir}"), ("calib.txt", "inverse")),
    Case("inverted_rig", "a six-camera cameras.json with every T_cam_lidar inverted",
         (*PL, "--data", "{inverted_rig}", "--out", "{outdir}"), ("cameras.json", "inverse")),
    Case("remission_255_predict", "remission 0-255 given to predict",
         ("predict", "--ckpt", "{ckpt}", "--data", "{rem255}", "--out", "{outdir}"), ("000012.bin", "remission")),
    Case("half_size_images", "images at half the size P2 was made for",
         (*PL, "--data", "{half}", "--out", "{outdir}"), ("image_2", "621x187")),
    # round two (part A): writes, security
    Case("predict_onto_pseudo_root", "predict --out onto an existing pseudo-label root (would replace its files)",
         ("predict", "--ckpt", "{ckpt}", "--data", "{seq}", "--out", "{pseudo_root}"),
         ("--out", "pseudo_root", "expected an empty or new folder", "written by 'pseudo-label'", "--overwrite")),
    Case("predict_onto_dataset", "predict --out onto a dataset root (no marker file)",
         ("predict", "--ckpt", "{ckpt}", "--data", "{seq}", "--out", "{dataset_root}"),
         ("--out", "dataset_root", "found 5 files", "sequences/00/calib.txt", "--overwrite")),
    Case("synth_onto_dataset", "synth --out onto an existing dataset (would mix two seeds)",
         ("synth", "--scans", "1", "--out", "{dataset_root}"), ("--out", "dataset_root", "expected an empty or new folder")),
    Case("pseudo_onto_dataset", "pseudo-label --out onto a dataset root",
         (*PL, "--data", "{seq}", "--out", "{dataset_root}"), ("--out", "dataset_root", "expected an empty or new folder")),
    Case("convert_onto_dataset", "convert toolbox-info --out onto an existing KITTI root",
         ("convert", "toolbox-info", "--info", "{info_ok}", "--out", "{dataset_root}"),
         ("--out", "dataset_root", "expected an empty or new folder")),
    Case("tour_onto_dataset", "tour --out onto a dataset folder",
         ("tour", "--data", "{seq}", "--out", "{dataset_root}"), ("--out", "dataset_root", "expected an empty or new folder")),
    Case("demo_onto_dataset", "demo --out onto a dataset folder (the demo cleans its own pseudo/ there)",
         ("demo", "--data", "{seq}", "--scans", "000012", "--out", "{dataset_root}", "--no-progress"),
         ("--out", "dataset_root", "expected an empty or new folder")),
    Case("reproduce_onto_dataset", "reproduce --out onto a dataset folder",
         ("reproduce", "--quick", "--out", "{dataset_root}"), ("--out", "dataset_root", "expected an empty or new folder")),
    Case("out_locked", "pseudo-label into an --out another run (another host) is writing",
         (*PL, "--data", "{seq}", "--out", "{locked}"),
         ("--out", "locked", "another run is writing into it", "pid 4242 on otherhost", ".sal_lite.lock.shard0of1")),
    Case("convert_crafted_pkl", "convert toolbox-info --info a crafted pickle (would create a file)",
         ("convert", "toolbox-info", "--info", "{info_crafted}", "--out", "{conv_out}"),
         ("crafted.pkl", "needs", "open", "refused")),
    Case("convert_camera_dotdot", "a camera name '../../../ESCAPED' in the .pkl (would write outside --out)",
         ("convert", "toolbox-info", "--info", "{info_cam_dotdot}", "--out", "{conv_out}"),
         ("cam_dotdot.pkl", "camera name", "ESCAPED", "plain name")),
    Case("convert_negative_idx", "a negative sample_idx in the .pkl (would write -00001.bin)",
         ("convert", "toolbox-info", "--info", "{info_neg_idx}", "--out", "{conv_out}"),
         ("neg_idx.pkl", "sample_idx is -1", "non-negative")),
    Case("convert_duplicate_idx", "two samples with one sample_idx (the second would overwrite the first)",
         ("convert", "toolbox-info", "--info", "{info_dup_idx}", "--out", "{conv_out}"),
         ("dup_idx.pkl", "data_list[1]", "sample_idx 0")),
    Case("convert_info_version", "info_version 2.0 in the .pkl",
         ("convert", "toolbox-info", "--info", "{info_v2}", "--out", "{conv_out}"), ("v2.pkl", "info_version", "1.1")),
    Case("image_dir_outside", "a cameras.json image_dir of '../../..' (outside the sequence)",
         (*PL, "--data", "{image_dir_up}", "--out", "{outdir}"), ("cameras.json", "image_dir", "../../..")),
    # round two (part B): checks and messages
    Case("synth_azimuth_0", "synth --azimuth-steps 0 (was ignored: 1024 used)",
         ("synth", "--azimuth-steps", "0", "--out", "{outdir}"), ("--azimuth-steps", "integer >= 8", "'0'")),
    Case("synth_dropout_1", "synth --dropout 1 (every ray lost)", ("synth", "--dropout", "1", "--out", "{outdir}"),
         ("--dropout", "[0, 1)")),
    Case("synth_seed_neg", "synth --seed -1", ("synth", "--seed", "-1", "--out", "{outdir}"), ("--seed", "2**32")),
    Case("synth_scale_0", "synth --image-scale 0", ("synth", "--image-scale", "0", "--out", "{outdir}"),
         ("--image-scale", "[0.01, 4]")),
    Case("erode_neg", "pseudo-label --erode-px -3 (was stored in the settings)",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--erode-px", "-3"), ("--erode-px", ">= 0", "'-3'")),
    Case("obj_threshold_nan", "predict --obj-threshold nan (was 0 instances, exit 0)",
         (*PRED, "--obj-threshold", "nan"), ("--obj-threshold", "[0, 1]", "'nan'")),
    Case("obj_threshold_5", "predict --obj-threshold 5", (*PRED, "--obj-threshold", "5"),
         ("--obj-threshold", "[0, 1]", "'5'")),
    Case("overlap_inf", "predict --overlap-threshold inf", (*PRED, "--overlap-threshold", "inf"),
         ("--overlap-threshold", "[0, 1]")),
    Case("predict_threads_neg", "predict --threads -2 (was a torch traceback)", (*PRED, "--threads", "-2"),
         ("--threads", ">= 0", "'-2'")),
    Case("point_columns_3", "predict --point-columns 3", (*PRED, "--point-columns", "3"),
         ("--point-columns", ">= 4")),
    Case("train_queries_0", "train --queries 0 (was ignored: the preset's Q used)", (*TRAIN, "--queries", "0"),
         ("--queries", "positive", "'0'")),
    Case("loss_weights_nan", "train --loss-weights with a NaN (failed only after training started)",
         (*TRAIN, "--loss-weights", "1", "1", "nan", "1", "1"), ("--loss-weights", ">= 0", "'nan'")),
    Case("loss_weights_zero", "train --loss-weights all 0 (nothing to learn)",
         (*TRAIN, "--loss-weights", "0", "0", "0", "0", "0"), ("--loss-weights", "at least one")),
    Case("train_lr_0", "train --lr 0", (*TRAIN, "--lr", "0"), ("--lr", "> 0")),
    Case("train_franken_p", "train --franken-p 1.5", (*TRAIN, "--franken-p", "1.5"), ("--franken-p", "[0, 1]")),
    Case("evaluate_min_points", "evaluate --min-points -1", ("evaluate", "--data", "{seq}", "--min-points", "-1"),
         ("--min-points", ">= 0")),
    Case("tour_point_columns", "tour --point-columns 2", ("tour", "--data", "{seq}", "--point-columns", "2"),
         ("--point-columns", ">= 4")),
    Case("convert_scale_0", "convert toolbox-info --image-scale 0",
         ("convert", "toolbox-info", "--info", "{tmp}/x.pkl", "--out", "{outdir}", "--image-scale", "0"),
         ("--image-scale", "(0, 1]")),
    Case("convert_scale_2", "convert toolbox-info --image-scale 2 (images are only shrunk)",
         ("convert", "toolbox-info", "--info", "{tmp}/x.pkl", "--out", "{outdir}", "--image-scale", "2"),
         ("--image-scale", "(0, 1]", "'2'")),
    Case("probe_c_0", "probe --C 0", ("probe", "--ckpt", "{ckpt}", "--C", "0"), ("--C", "> 0")),
    Case("long_range_1", "train-sam --long-range 1 (the neighbour)",
         ("train-sam", "--long-range", "1", "--out", "{outdir}/s.pt"),
         ("--long-range", ">= 2")),
    Case("clip_threads_0", "train-clip --threads 0", ("train-clip", "--threads", "0"), ("--threads", "positive")),
    Case("table1_seed_neg", "table1 --seeds -1", ("table1", "--seeds", "-1"), ("--seeds", "seed")),
    Case("demo_threads_neg", "demo --threads -1", ("demo", "--threads", "-1"), ("--threads", ">= 0")),
    Case("train_device_unknown", "train --device foo (was a torch traceback after loading the data)",
         (*TRAIN, "--device", "foo"), ("--device", "torch device", "'foo'")),
    Case("resume_and_overwrite", "train --resume --overwrite (one was ignored)",
         (*TRAIN, "--resume", "--overwrite"), ("--overwrite", "not allowed with", "--resume")),
    Case("force_without_resume", "train --force without --resume", (*TRAIN, "--force"), ("--force", "--resume")),
    Case("gt_franken_mix", "train --labels gt --franken mix (FrankenFrustum acts on partial labels only)",
         (*TRAIN, "--franken", "mix"), ("--franken mix", "partially labelled", "--labels gt")),
    Case("labels_root_gt", "train --labels gt --labels-root (pseudo-labels not read)",
         (*TRAIN, "--labels-root", "{tmp}"), ("--labels-root", "--labels gt")),
    Case("table2_fresh_ship", "table2 --fresh with --ship (was ignored)", ("table2", "--fresh", "31415", "--ship"),
         ("--ship", "--fresh")),
    Case("background_and_none", "prompt --no-background --background X (one was ignored)",
         (*QUERY, "--no-background", "--background", "road"), ("--background", "not allowed with", "--no-background")),
    Case("camera_without_out", "prompt --camera without --out (no figure to draw it in)",
         (*QUERY, "--camera", "image_2"), ("--camera", "--out")),
    Case("classical_sam_ckpt", "pseudo-label --backend classical --sam-checkpoint X (was ignored)",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--backend", "classical", "--sam-checkpoint", "{ckpt}"),
         ("--sam-checkpoint", "classical")),
    Case("classical_grid", "pseudo-label --backend classical --points-per-side 16",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--backend", "classical", "--points-per-side", "16"),
         ("--points-per-side", "classical")),
    Case("ckpt_d_model", "a SAL checkpoint whose tensors are not of its config's d_model",
         ("predict", "--ckpt", "{ckpt_dmodel}", "--data", "{seq}", "--out", "{outdir}"),
         ("d_model_128.pt", "tensor", "has shape", "the model wants")),
    Case("ckpt_token_dim", "a SAL checkpoint whose token head is not of its token_dim",
         ("predict", "--ckpt", "{ckpt_token_dim}", "--data", "{seq}", "--out", "{outdir}"),
         ("token_dim_64.pt", "tensor", "has shape", "(128")),
    Case("ckpt_missing_tensor", "a SAL checkpoint with a tensor missing",
         ("predict", "--ckpt", "{ckpt_missing}", "--data", "{seq}", "--out", "{outdir}"),
         ("missing_tensor.pt", "mem_proj.weight", "missing")),
    Case("ckpt_nan_weights", "a SAL checkpoint with NaN weights",
         ("prompt", "--ckpt", "{ckpt_nan}", "--data", "{seq}", "--scan", "000012", "car"),
         ("nan_weights.pt", "mem_proj.weight", "NaN")),
    Case("ckpt_setting_missing", "a SAL checkpoint whose stored preset lacks d_model (was: a TypeError traceback)",
         ("predict", "--ckpt", "{ckpt_no_d_model}", "--data", "{seq}", "--out", "{outdir}"),
         ("no_d_model.pt", "settings", "d_model")),
    Case("litesam_unknown_setting", "a LiteSAM checkpoint with a setting this version does not know",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--sam-checkpoint", "{sam_setting}"),
         ("litesam_setting.pt", "LiteSAM", "unknown_setting")),
    Case("resume_other_shape", "train --resume from a checkpoint whose tensors do not fit",
         ("train", "--data", "{seq}", "--labels", "gt", "--out", "{resume_other}", "--resume", "--force"),
         ("resume_other.pt", "mem_proj.weight", "the model wants")),
    Case("liteclip_missing_tensor", "a LiteCLIP checkpoint with a tensor missing",
         (*QUERY, "--clip-checkpoint", "{clip_missing}"), ("liteclip_missing.pt", "LiteCLIP", "missing")),
    Case("litesam_shape", "a LiteSAM checkpoint with a tensor of another shape",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--sam-checkpoint", "{sam_shape}"),
         ("litesam_shape.pt", "LiteSAM", "the model wants")),
    Case("images_80_percent", "images resized to 80 % with the calibration unchanged (was: silent)",
         (*PL, "--data", "{resized80}", "--out", "{outdir}"), ("image_2", "994x300", "resized")),
    Case("no_image_dir", "image_2/ missing (was: a warning and empty labels, exit 0)",
         (*PL, "--data", "{no_image_dir}", "--out", "{outdir}"), ("no_image_dir", "image_2", "missing")),
    Case("no_calib", "calib.txt missing (was: a warning and empty labels, exit 0)",
         (*PL, "--data", "{no_calib}", "--out", "{outdir}"), ("calib.txt", "missing")),
    Case("no_calib_frustum", "train --labels gt-frustum without calib.txt (was: no labels)",
         ("train", "--data", "{no_calib}", "--labels", "gt-frustum", "--out", "{outdir}/t.pt"),
         ("calib.txt", "gt-frustum")),
    Case("p2_zero", "calib.txt P2 all zeros (was: empty labels, exit 0)",
         (*PL, "--data", "{p2_zero}", "--out", "{outdir}"), ("calib.txt", "P2", "all zeros")),
    Case("tr_nan", "calib.txt Tr with a NaN (was: empty labels, exit 0)",
         (*PL, "--data", "{tr_nan}", "--out", "{outdir}"), ("calib.txt", "Tr", "NaN")),
    Case("tr_zero_poses", "calib.txt Tr all zeros, with poses.txt (was: 'Singular matrix')",
         ("predict", "--ckpt", "{ckpt}", "--data", "{tr_zero}", "--out", "{outdir}"), ("calib.txt", "Tr", "rigid")),
    Case("empty_bin", "a zero-byte .bin (was: an empty result)",
         ("predict", "--ckpt", "{ckpt}", "--data", "{empty_bin}", "--out", "{outdir}"), ("000012.bin", "0 bytes")),
    Case("binary_calib", "a binary calib.txt (was: 'utf-8' codec can't decode)",
         (*PL, "--data", "{binary_calib}", "--out", "{outdir}"), ("calib.txt", "binary file")),
    Case("binary_layout", "a binary layout.json", ("predict", "--ckpt", "{ckpt}", "--data", "{binary_layout}",
                                                   "--out", "{outdir}"), ("layout.json", "binary file")),
    Case("binary_rig", "a binary cameras.json", (*PL, "--data", "{binary_rig}", "--out", "{outdir}"),
         ("cameras.json", "binary file")),
    Case("rig_p_zero", "cameras.json: a camera's P all zeros", (*PL, "--data", "{rig_p_zero}", "--out", "{outdir}"),
         ("cameras.json", "camera 2", "all zeros")),
    Case("rig_t_scaled", "cameras.json: a T_cam_lidar that is not rigid (scaled by 2)",
         (*PL, "--data", "{rig_t_scaled}", "--out", "{outdir}"), ("cameras.json", "T_cam_lidar", "rotation")),
    Case("out_sequences_file", "synth --overwrite --out whose sequences/ is a file (was: '[Errno 20] Not a directory'; "
         "without --overwrite the folder is refused as another's)",
         ("synth", "--scans", "1", "--out", "{seqs_is_file}", "--overwrite"), ("--out", "sequences", "is a file")),
    Case("out_sequences_file_pl", "pseudo-label --overwrite --out whose sequences/ is a file",
         (*PL, "--data", "{seq}", "--out", "{seqs_is_file}", "--overwrite"), ("--out", "sequences", "is a file")),
    Case("tour_out_is_file", "tour --out is a file (was: '[Errno 17] File exists')",
         ("tour", "--data", "{seq}", "--out", "{afile}"), ("--out", "afile.txt", "is a file")),
    Case("out_name_too_long", "an --out path component over 255 characters (was: a traceback)",
         ("synth", "--scans", "1", "--out", "{long_name}"), ("xxxxxxxxxxxxxxxx", "300 bytes", "255")),
    Case("data_name_too_long", "a --data path component over 255 characters",
         ("predict", "--ckpt", "{ckpt}", "--data", "{long_name}", "--out", "{outdir}"), ("300 bytes",)),
    Case("convert_no_samples", "convert toolbox-info with an empty data_list (was: 'need at least one array to stack')",
         ("convert", "toolbox-info", "--info", "{empty_info}", "--out", "{outdir}"),
         ("empty_info.pkl", "data_list", "empty")),
    Case("convert_lidar2cam_3x3",
         "convert toolbox-info: a camera's lidar2cam 3x3 (was: 'matmul: Input operand 1 has a mismatch')",
         ("convert", "toolbox-info", "--info", "{info_3x3}", "--out", "{conv_out}"), ("info.pkl", "lidar2cam", "(4, 4)")),
    Case("prompt_out_bin", "prompt --out a .bin (was refused only after the work)",
         (*QUERY, "--out", "{outdir}/q.bin"), ("--out", "q.bin", ".png")),
    Case("sam_not_installed", "--backend sam without segment_anything (was: a traceback, then the hint)",
         (*PL, "--data", "{seq}", "--out", "{outdir}", "--backend", "sam"), ("segment_anything", "setup_foundation"),
         absent="segment_anything"),
    Case("openclip_not_installed", "prompt --clip openclip without open_clip (was: a traceback, then the hint)",
         (*QUERY, "--clip", "openclip"), ("open_clip", "pip install"), absent="open_clip"),
    Case("refit_rotations_zero", "refit-tokens --rotations 0",
         ("refit-tokens", "--ckpt", "{ckpt}", "--data", "{seq}", "--out", "{outdir}/r.pt", "--rotations", "0"),
         ("--rotations", "positive integer", "0")),
    Case("refit_sharpen_negative", "refit-tokens --sharpen -1 (the namer's calibration)",
         ("refit-tokens", "--ckpt", "{ckpt}", "--data", "{seq}", "--out", "{outdir}/r.pt", "--sharpen", "-1"),
         ("--sharpen", "[0, 10]", "-1")),
    Case("bench_tokens_street_neg", "bench tokens --streets -5 (a street seed)", ("bench", "tokens", "--streets", "-5"),
         ("--streets", "seed", "'-5'")),
    Case("convert_second_cam2img", "convert toolbox-info: the second sample's cam2img 2x2 (was: checked after --out "
         "was claimed, leaving it empty with a marker)",
         ("convert", "toolbox-info", "--info", "{info_second_k}", "--out", "{conv_out}"),
         ("second_k.pkl", "data_list[1]", "cam2img", "(3, 3)")),
    Case("convert_missing_image", "convert toolbox-info: an image the .pkl names is missing (was: after --out was claimed)",
         ("convert", "toolbox-info", "--info", "{info_no_image}", "--out", "{conv_out}"), ("missing.jpg", "not found")),
    Case("report_out_existing", "report --measure --out an existing file (was: replaced after the minute of measuring)",
         ("report", "--measure", "--out", "{afile}"), ("--out", "afile.txt", "existing file", "--overwrite")),
    Case("report_out_folder", "report --measure --out a folder (was: found only after measuring)",
         ("report", "--measure", "--out", "{tmp}"), ("--out", "expected a file path", "folder")),
    Case("report_overwrite_alone", "report --overwrite without --out", ("report", "--overwrite"),
         ("--overwrite", "--out")),
    Case("refit_out_is_ckpt", "refit-tokens --out the --ckpt itself (would replace the model refitted)",
         ("refit-tokens", "--ckpt", "{resume}", "--data", "{seq}", "--out", "{resume}"),
         ("--out", "resume.pt", "--ckpt", "--overwrite")),
    Case("refit_foreign_ckpt", "refit-tokens --ckpt a LiteCLIP checkpoint (checked before the scans are read)",
         ("refit-tokens", "--ckpt", "{liteclip}", "--data", "{seq}", "--out", "{outdir}/r.pt"),
         ("liteclip.pt", "SAL model checkpoint")),
    Case("refit_no_token_head", "refit-tokens --ckpt a GT-trained model (no token head)",
         ("refit-tokens", "--ckpt", "{gt_ckpt}", "--data", "{seq}", "--out", "{outdir}/r.pt"),
         ("sal_classroom_gt.pt", "no token head")),
    Case("refit_ckpt_shape", "refit-tokens --ckpt whose tensors do not fit its settings (before the scans are read)",
         ("refit-tokens", "--ckpt", "{ckpt_dmodel}", "--data", "{seq}", "--out", "{outdir}/r.pt"),
         ("d_model_128.pt", "tensor", "the model wants")),
)


def run_case(case: Case, env: dict[str, Path]) -> tuple[int, str]:
    """Run ``case`` through :func:`sal_lite.cli.main` in-process -> (exit code, stderr)."""
    from sal_lite.cli import main
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = main(case.args(env))
    return code, err.getvalue()


def error_lines(stderr: str) -> list[str]:
    """The lines of ``stderr`` that carry an ``error:`` (argparse's or ours)."""
    return [ln for ln in stderr.splitlines() if "error:" in ln]


def table(env: dict[str, Path]) -> str:
    """The markdown table of every case: what, command, exit code, message (paths as $TMP)."""
    tmp = str(env["tmp"])
    rows = ["| # | bad input | command | exit | message |", "|---|---|---|---|---|"]
    for i, c in enumerate(CASES, 1):
        code, err = run_case(c, env)
        msg = (error_lines(err) or ["(no error line)"])[0]
        cmd = "python -m sal_lite " + " ".join(a if a and " " not in a else repr(a) for a in c.args(env))
        rows.append(f"| {i} | {c.what} | `{_cell(cmd, tmp)}` | {code} | {_cell(msg, tmp)} |")
    return "\n".join(rows)


def _cell(text: str, tmp: str) -> str:
    """``text`` for a table cell: temp folder as $TMP, repository paths relative, pipes escaped."""
    return text.replace(tmp, "$TMP").replace(str(ROOT) + "/", "").replace("|", "\\|")


HEADER = """# Bad inputs and what the tool says

Each row is one bad input given to `python -m sal_lite`; the message is the one line the
tool prints to stderr (exit code 2, no traceback; `--debug` or `SAL_DEBUG=1` shows it).
Generated by `python tests/bad_inputs.py` from the cases in `tests/bad_inputs.py`;
`tests/test_bad_inputs.py` runs the same cases and checks that this file is current.
`$TMP` is the temporary folder of tiny inputs (copies of two sample scans, broken on purpose).
Data-format cases (point-file column count, JPEG images, a malformed `convert` input) are in
`docs/bad_inputs_data.md`.

"""


def main(argv: list[str] | None = None) -> int:
    """Regenerate :data:`DOC` (``--print``: to stdout instead)."""
    import tempfile
    argv = sys.argv[1:] if argv is None else argv
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    with tempfile.TemporaryDirectory() as tmp:
        text = HEADER + table(make_env(Path(tmp))) + "\n"
    if "--print" in argv:
        print(text)
    else:
        DOC.parent.mkdir(exist_ok=True)
        DOC.write_text(text)
        print(f"wrote {DOC} ({len(CASES)} cases)")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
