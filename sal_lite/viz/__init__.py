"""All plotting of sal_lite (notebooks never define their own plot helpers).

One submodule per topic, imported on first use: ``viz.data`` (scans, images,
projections), ``viz.masks``, ``viz.lidar``, ``viz.model``, ``viz.report``, ``viz.diagrams``
(the pipeline figure and the model architecture).
"""
from __future__ import annotations

import importlib


def __getattr__(name: str):
    if name.startswith("_"):
        raise AttributeError(name)
    try:
        return importlib.import_module(f"{__name__}.{name}")
    except ModuleNotFoundError as e:
        raise AttributeError(f"sal_lite.viz has no submodule {name!r}") from e
