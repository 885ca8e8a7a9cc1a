"""sal_lite.experiments.streets: rendered + pseudo-labelled streets are built once and never half-reused."""
import json

import numpy as np

from sal_lite.experiments import streets as st
from sal_lite.lidar.pseudo_io import read_pseudo


def test_street_is_built_once_complete_and_rebuilt_when_settings_differ(tmp_path):
    d = st.street(61999, tmp_path, n_scans=2)
    seq = st.sequence_of(d)
    npz = sorted((st.pseudo_root_of(d) / "sequences" / "00" / "pseudo").glob("*.npz"))
    assert [p.stem for p in npz] == ["000000", "000001"]
    pts = np.fromfile(seq / "velodyne" / "000000.bin", np.float32).reshape(-1, 4)
    inst, tok, _ = read_pseudo(npz[0], len(pts))
    assert inst.max() >= 5 and tok.shape[0] == inst.max()          # a street holds objects with tokens
    assert json.loads((d / "street.json").read_text())["n_scans"] == 2
    stamp = npz[0].stat().st_mtime_ns
    assert st.street(61999, tmp_path, n_scans=2) == d and npz[0].stat().st_mtime_ns == stamp   # reused
    (d / "street.json").write_text(json.dumps({"seed": 61999, "n_scans": 3}))                   # stale marker
    st.street(61999, tmp_path, n_scans=2)
    assert npz[0].stat().st_mtime_ns != stamp and not any(p.name.endswith(".partial") for p in tmp_path.iterdir())
