"""The mask generator's click grid as an engine setting (``EngineConfig.points_per_side``,
``pseudo-label --points-per-side``): checked, passed to the generator, and compatible with
pseudo-label files written before the setting existed."""
from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pytest

from sal_lite.data import load_sequence, samples
from sal_lite.lidar.engine import build_stages, get_config
from sal_lite.lidar.runner import _same_config
from sal_lite.lidar.unproject import mask_stack
from sal_lite.masks import get_mask_generator


@pytest.mark.parametrize("bad", [0, -3, 2.5])
def test_points_per_side_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match="points_per_side must be a positive integer"):
        get_config("classroom", points_per_side=bad)


def test_classical_backend_has_no_click_grid():
    with pytest.raises(ValueError, match="the 'classical' backend has none"):
        get_config("classroom", mask_backend="classical", points_per_side=64)


def test_the_grid_reaches_the_generator():
    assert build_stages(get_config("classroom", points_per_side=64)).generate.__self__.params["points_per_side"] == 64
    assert build_stages(get_config("classroom")).generate.__self__.params["points_per_side"] == 32   # preset's


def test_files_without_the_setting_count_as_its_default():
    """Files written before ``points_per_side`` existed lack the key: they match the default config
    (the preset's grid, which they used), not an explicit other grid."""
    old = json.loads(json.dumps(asdict(get_config("classroom"))))
    del old["points_per_side"]
    assert _same_config({"config": old}, get_config("classroom"))
    assert not _same_config({"config": old}, get_config("classroom", points_per_side=64))


def test_a_finer_grid_covers_more_of_the_image(one_torch_thread):
    """LiteSAM's region decoder outputs the regions under the clicks: a 64 x 64 grid reaches regions
    (thin poles, trunks) that the 32 x 32 one steps over, so more masks and more covered pixels."""
    image = load_sequence(samples.kitti_sequence()).frame("000000", images=True, labels=False).cameras[0].image
    cover = {}
    for n in (32, 64):
        masks = get_mask_generator("litesam", preset="classroom", points_per_side=n).generate(image)
        cover[n] = (len(masks), float(mask_stack(masks, (image.shape[1], image.shape[0])).any(0).mean()))
    assert cover[64][0] > cover[32][0]
    assert cover[64][1] > cover[32][1]
