"""Dataset readers on bad and unusual inputs: every error names the file and the expectation.

Each case of :data:`CASES` builds a tiny sequence folder in ``tmp_path``, breaks one file and
loads scan 0 the way every command does (``load_sequence(SEQ).frame(0)``). The same cases
generate ``docs/bad_inputs_data.md`` (``python tests/test_data_formats.py`` rewrites it; a test
checks it is current).
"""
from __future__ import annotations

import json
import re
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

if __name__ == "__main__":                      # run as a script: this checkout's sal_lite
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sal_lite.data import Camera, Frame, load_sequence, read_bin, write_frame, write_rig
from sal_lite.data.convert import convert_nuscenes, convert_toolbox_info
from sal_lite.data.kitti import DataWarning, read_image, write_layout

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "bad_inputs_data.md"
K = np.array([[50.0, 0, 16, 0], [0, 50.0, 8, 0], [0, 0, 1, 0]])
T = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])   # x-forward lidar -> camera


def make_seq(root: Path, cams=("CAM_FRONT", "CAM_BACK"), n: int = 12) -> Path:
    """A 2-scan sequence folder: n points, one 32x16 image per camera (multi-camera when > 1)."""
    rng = np.random.default_rng(0)
    for sid in ("000000", "000001"):
        cameras = [Camera(c, K, T, (32, 16), rng.integers(0, 255, (16, 32, 3), dtype=np.uint8)) for c in cams]
        write_frame(root, Frame(rng.normal(size=(n, 4)).astype(np.float32), cameras=cameras, scan_id=sid))
    write_rig(root, cameras)
    return root


def _cam_json(root: Path, edit) -> None:
    spec = json.loads((root / "cameras.json").read_text())
    edit(spec["cameras"][1])
    (root / "cameras.json").write_text(json.dumps(spec))


def _truncate_cameras(root):
    text = (root / "cameras.json").read_text()
    (root / "cameras.json").write_text(text[: len(text) // 2])


def _bad_png(root):
    (root / "CAM_BACK" / "000000.png").write_bytes(b"not an image at all")


def _five_columns(root):
    np.zeros((3, 5), np.float32).tofile(root / "velodyne" / "000000.bin")   # 60 bytes


def _layout_5(root):
    write_layout(root, 5)                                   # but the .bin files have 4 columns (N=12: 192 B)


#: (id, command / input, how the input is broken, expected message (regex), error type)
CASES = [
    ("truncated-bin", "`tour --data SEQ`, `velodyne/000000.bin` cut to 43 bytes",
     lambda r: (r / "velodyne" / "000000.bin").write_bytes(b"\0" * 43),
     r"velodyne/000000\.bin: size 43 bytes is not a multiple of 16 \(4 float32 columns", ValueError),
    ("5-column-bin", "a raw nuScenes `.pcd.bin` (5 columns) in a 4-column dataset",
     _five_columns, r"000000\.bin: size 60 bytes is not a multiple of 16 .*point_columns", ValueError),
    ("layout-5-but-4", "`layout.json` says `point_columns: 5`, scans have 4 columns",
     _layout_5, r"000000\.bin: size 192 bytes is not a multiple of 20 \(5 float32 columns", ValueError),
    ("layout-bad", "`layout.json` with `point_columns: 3`",
     lambda r: (r / "layout.json").write_text('{"point_columns": 3}'),
     r"layout\.json: point_columns is 3, expected an integer >= 4", ValueError),
    ("image-missing", "`CAM_BACK/000000.png` deleted",
     lambda r: (r / "CAM_BACK" / "000000.png").unlink(),
     r"CAM_BACK/000000\.png: image not found \(also tried \.jpg, \.jpeg\)", FileNotFoundError),
    ("image-garbage", "`CAM_BACK/000000.png` is not an image", _bad_png,
     r"CAM_BACK/000000\.png: not a readable image \(19 bytes; expected PNG or JPEG\)", ValueError),
    ("cameras-truncated", "`cameras.json` cut in half", _truncate_cameras,
     r"cameras\.json: not valid JSON \(.* at line \d+, column \d+\); expected", ValueError),
    ("cameras-P-3x3", "`cameras.json`: a camera's `P` is 3×3",
     lambda r: _cam_json(r, lambda c: c.update(P=np.eye(3).tolist())),
     r"cameras\.json: camera 1 \('CAM_BACK'\): key 'P': has shape \(3, 3\), expected \(3, 4\)", ValueError),
    ("cameras-K-3x4", "`cameras.json`: `K` given as 3×4 instead of `P`",
     lambda r: _cam_json(r, lambda c: c.update(K=c.pop("P"))),
     r"camera 1 \('CAM_BACK'\): key 'K': has shape \(3, 4\), expected \(3, 3\)", ValueError),
    ("cameras-T-3x4", "`cameras.json`: `T_cam_lidar` is 3×4",
     lambda r: _cam_json(r, lambda c: c.update(T_cam_lidar=c["T_cam_lidar"][:3])),
     r"camera 1 \('CAM_BACK'\): key 'T_cam_lidar': has shape \(3, 4\), expected \(4, 4\)", ValueError),
    ("cameras-no-size", "`cameras.json`: a camera without `size`",
     lambda r: _cam_json(r, lambda c: c.pop("size")),
     r"camera 1 \('CAM_BACK'\): key 'size' is missing \(has \['P', 'T_cam_lidar', 'image_dir', 'name'\]\)",
     ValueError),
    ("cameras-no-P", "`cameras.json`: a camera with neither `P` nor `K`",
     lambda r: _cam_json(r, lambda c: c.pop("P")),
     r"camera 1 \('CAM_BACK'\): key 'P' \(3x4\) or 'K' \(3x3\) is missing", ValueError),
    ("cameras-ragged", "`cameras.json`: a `P` row with 3 numbers",
     lambda r: _cam_json(r, lambda c: c["P"][0].pop()),
     r"camera 1 \('CAM_BACK'\): key 'P': not a numeric 3x4 matrix", ValueError),
    ("cameras-wrong-top", '`cameras.json` is `{"cams": [...]}`',
     lambda r: (r / "cameras.json").write_text('{"cams": []}'),
     r"""cameras\.json: expected \{"cameras": \[\.\.\.\]\} or a non-empty list of cameras, got dict with keys \['cams'\]""",
     ValueError),
    ("scan-index", "`tour --data SEQ --scan 99` (2 scans)", None,
     r"scan index 99 out of range; the sequence has 2 scans \(indices 0\.\.1, ids 000000\.\.000001\)", IndexError),
]

#: optional files: a warning naming the file, the scan still loads
WARN_CASES = [
    ("poses-bad", "`poses.txt` with a line of 11 values",
     lambda r: (r / "poses.txt").write_text(" ".join(["1"] * 11) + "\n"),
     r"poses\.txt:1: 11 values, expected 12 \(a 3x4 pose\); optional poses\.txt ignored"),
    ("poses-count", "`poses.txt` with 1 pose for 2 scans",
     lambda r: (r / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n"),
     r"poses\.txt: 1 poses for 2 scans in velodyne/; scans beyond the poses have no pose"),
    ("meta-bad", "`meta/000000.json` cut mid-file",
     lambda r: (r / "meta").mkdir() or (r / "meta" / "000000.json").write_text('{"instances": {'),
     r"meta/000000\.json: not valid JSON \(.*\); optional metadata ignored"),
]


def _pkl(tmp: Path, obj) -> Path:
    import pickle
    (tmp / "info.pkl").write_bytes(pickle.dumps(obj))
    return tmp / "info.pkl"


def _junk(path: Path) -> Path:
    path.write_bytes(b"junk")
    return path


def _no_lidar2cam(tmp: Path):
    np.zeros(10, np.float32).tofile(tmp / "scan.pcd.bin")
    convert_toolbox_info(_pkl(tmp, {"data_list": [{**_ITEM, "images": {"CAM_FRONT": {"img_path": "f.jpg"}}}]}),
                         tmp / "out")


def _no_devkit(tmp: Path):
    saved = {k: sys.modules.get(k) for k in ("nuscenes", "nuscenes.nuscenes")}
    sys.modules.update({k: None for k in saved})                # import now raises ImportError
    (tmp / "v1.0-mini").mkdir()
    try:
        convert_nuscenes(tmp, "v1.0-mini", tmp / "out")
    finally:
        for k, v in saved.items():
            sys.modules.pop(k) if v is None else sys.modules.__setitem__(k, v)


_ITEM = {"sample_idx": 0, "lidar_points": {"num_pts_feats": 5, "lidar_path": "scan.pcd.bin", "lidar2ego": np.eye(4)},
         "images": {"CAM_FRONT": {"img_path": "front.jpg", "cam2img": np.eye(3), "lidar2cam": np.eye(4)}}}


def _pkl_with_files(tmp: Path, scan_floats: int, image: bool) -> None:
    np.zeros(scan_floats, np.float32).tofile(tmp / "scan.pcd.bin")
    if image:
        cv2.imwrite(str(tmp / "front.jpg"), np.zeros((8, 8, 3), np.uint8))
    convert_toolbox_info(_pkl(tmp, {"metainfo": {}, "data_list": [_ITEM]}), tmp / "out")


#: (id, command / input, fn(tmp) that raises, expected message (regex), error type)
CONVERT_CASES = [
    ("pkl-junk", "`convert toolbox-info --info info.pkl`, not a pickle",
     lambda t: convert_toolbox_info(_junk(t / "info.pkl"), t / "out"),
     r"info\.pkl: not a readable pickle", ValueError),
    ("pkl-no-data-list", "`convert toolbox-info`, a pickle without `data_list`",
     lambda t: convert_toolbox_info(_pkl(t, {"infos": []}), t / "out"),
     r"info\.pkl: expected a dict with 'metainfo' and 'data_list' \(info version 1\.1\), got dict with keys \['infos'\]",
     ValueError),
    ("pkl-no-lidar2cam", "`convert toolbox-info`, a camera without `cam2img` / `lidar2cam`",
     _no_lidar2cam,
     r"info\.pkl: data_list\[0\]\['images'\]\['CAM_FRONT'\]: key 'cam2img' is missing", ValueError),
    ("pkl-scan-columns", "`convert toolbox-info`, a scan of 7 floats (`num_pts_feats` 5)",
     lambda t: _pkl_with_files(t, 7, True), r"scan\.pcd\.bin: size 28 bytes is not a multiple of 20 \(5 float32",
     ValueError),
    ("pkl-image-missing", "`convert toolbox-info`, an image file missing",
     lambda t: _pkl_with_files(t, 10, False), r"front\.jpg: image not found", FileNotFoundError),
    ("nusc-no-tables", "`convert nuscenes --dataroot D --version v1.0-mini`, no `D/v1.0-mini/`",
     lambda t: convert_nuscenes(t, "v1.0-mini", t / "out"),
     r"v1\.0-mini: no nuScenes tables \(expected .*/v1\.0-mini/scene\.json", FileNotFoundError),
    ("nusc-no-devkit", "`convert nuscenes ...` without nuscenes-devkit installed", _no_devkit,
     r"convert nuscenes needs the official nuScenes devkit \(nuscenes(\.nuscenes)? is missing\): pip install --no-deps "
     r"nuscenes-devkit==1\.2\.0 pyquaternion cachetools", ImportError),
]


@pytest.mark.parametrize("case", CONVERT_CASES, ids=[c[0] for c in CONVERT_CASES])
def test_convert_error_names_file_and_expectation(tmp_path, case):
    _, _, fn, pattern, exc = case
    with pytest.raises(exc, match=pattern):
        fn(tmp_path)


def _load(root: Path, case_id: str):
    seq = load_sequence(root)
    return seq.frame(99 if case_id == "scan-index" else 0)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_reader_error_names_file_and_expectation(tmp_path, case):
    cid, _, breaker, pattern, exc = case
    root = make_seq(tmp_path / "SEQ")
    if breaker:
        breaker(root)
    with pytest.raises(exc, match=pattern):
        _load(root, cid)


@pytest.mark.parametrize("case", WARN_CASES, ids=[c[0] for c in WARN_CASES])
def test_optional_file_warns_and_is_ignored(tmp_path, case):
    cid, _, breaker, pattern = case
    root = make_seq(tmp_path / "SEQ")
    breaker(root)
    with pytest.warns(DataWarning, match=pattern):
        f = _load(root, "")
    assert len(f.points) == 12 and f.meta == {}
    assert (f.pose is not None) == (cid == "poses-count")        # scan 0 has the one pose there is


def test_cameras_json_bare_list_and_K_form(tmp_path):
    """The documented forms: {"cameras": [...]}, a bare list, and K (3x3) for P = K·[I|0]."""
    root = make_seq(tmp_path / "SEQ")
    ref = load_sequence(root).frame(0)
    cams = json.loads((root / "cameras.json").read_text())["cameras"]
    for c in cams:
        c["K"] = np.asarray(c.pop("P"))[:, :3].tolist()
    (root / "cameras.json").write_text(json.dumps(cams))
    got = load_sequence(root).frame(0)
    assert [c.name for c in got.cameras] == ["CAM_FRONT", "CAM_BACK"]
    for a, b in zip(ref.cameras, got.cameras):
        assert np.array_equal(a.P, b.P) and np.array_equal(a.T_cam_lidar, b.T_cam_lidar)
        assert np.array_equal(a.image, b.image)


def test_point_columns_from_layout_and_argument(tmp_path):
    """Five-column scans (x y z remission ring) read through layout.json or the argument;
    frames keep the first four columns."""
    root = make_seq(tmp_path / "SEQ")
    pts5 = np.random.default_rng(1).normal(size=(12, 5)).astype(np.float32)   # 240 B: also a multiple of 16
    pts5.tofile(root / "velodyne" / "000000.bin")
    assert read_bin(root / "velodyne" / "000000.bin").shape == (15, 4)      # why the count must be given
    assert np.array_equal(load_sequence(root, point_columns=5).frame(0).points, pts5[:, :4])
    write_layout(root, 5)
    assert load_sequence(root).point_columns == 5
    assert np.array_equal(load_sequence(root).frame(0).points, pts5[:, :4])
    assert np.array_equal(read_bin(root / "velodyne" / "000000.bin", 5), pts5)


@pytest.mark.parametrize("ext", [".jpg", ".jpeg"])
def test_jpeg_images_are_read(tmp_path, ext):
    root = make_seq(tmp_path / "SEQ", cams=("image_2",))
    png = root / "image_2" / "000000.png"
    u, v = np.meshgrid(np.arange(32), np.arange(16))
    img = np.stack([u * 8, v * 16, 255 - u * 4], -1).astype(np.uint8)     # smooth: JPEG keeps it
    cv2.imwrite(str(png.with_suffix(ext)), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 100])
    png.unlink()
    got = load_sequence(root).frame(0).cameras[0].image
    assert got.shape == img.shape and np.abs(got.astype(int) - img).mean() < 3    # lossy, but the same picture


# --------------------------------------------------------------------------- docs/bad_inputs_data.md
def _message(tmp: Path, case) -> str:
    cid, _, breaker = case[:3]
    root = make_seq(tmp / "SEQ")
    if breaker:
        breaker(root)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        try:
            _load(root, cid)
        except Exception as e:  # noqa: BLE001 - the message is what we document
            return "error: " + str(e).replace(str(tmp) + "/", "")
    return "warning: " + str(w[0].message).replace(str(tmp) + "/", "") + " (the scan loads)"


def doc_table(tmp: Path) -> str:
    """The markdown table of every case: input, and the one-line message the tool prints."""
    rows = ["# Bad inputs: dataset readers (`sal_lite.data.kitti`)", "",
            "Generated by `python tests/test_data_formats.py` from its test cases; `SEQ` is a "
            "sequence folder, `D` the folder of a converter's input. Commands that read a dataset (`tour`, `pseudo-label`, `predict`, "
            "`train`, `evaluate`, `prompt`) go through the same readers.", "",
            "| command / input | message |", "|---|---|"]
    for i, case in enumerate(CASES + WARN_CASES):
        msg = _message(tmp / f"c{i}", case).replace("|", "\\|")
        rows.append(f"| {case[1]} | `{msg}` |")
    for i, (_, what, fn, _, _) in enumerate(CONVERT_CASES):
        (tmp / f"v{i}").mkdir()
        try:
            fn(tmp / f"v{i}")
        except Exception as e:  # noqa: BLE001
            rows.append(f"| {what} | `error: {str(e).replace(str(tmp / f'v{i}'), 'D')}` |")
    return "\n".join(rows) + "\n"


def test_bad_inputs_doc_is_current(tmp_path):
    assert DOC.is_file(), f"{DOC} missing: run python tests/test_data_formats.py"
    assert DOC.read_text() == doc_table(tmp_path), f"{DOC} is stale: run python tests/test_data_formats.py"


if __name__ == "__main__":
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        DOC.parent.mkdir(exist_ok=True)
        DOC.write_text(doc_table(Path(d)))
    print(f"wrote {DOC}")
    sys.exit(0)
