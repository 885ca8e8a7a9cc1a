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
import io
import os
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
    return e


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

    def args(self, env: dict[str, Path]) -> list[str]:
        """argv with the placeholders filled in."""
        return [a.format(**{k: str(v) for k, v in env.items()}) for a in self.argv]


PL = ("pseudo-label", "--no-progress")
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
