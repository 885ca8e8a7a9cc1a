"""Packaging hook: a built (non-editable) wheel carries ``data_samples/`` as ``sal_lite/data_samples``.

Everything else is in ``pyproject.toml``. The samples live at the repository root (the notebooks and
the README point there); this copies them into the package when a wheel is built, so that
``pip install .`` followed by ``python -m sal_lite demo`` in any folder finds them
(:func:`sal_lite.data.samples.samples_root`). An editable install or a checkout reads the root folder.
"""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

SAMPLES = Path(__file__).resolve().parent / "data_samples"


class BuildPyWithSamples(build_py):
    def run(self):
        super().run()
        if not getattr(self, "editable_mode", False) and SAMPLES.is_dir():
            shutil.copytree(SAMPLES, Path(self.build_lib) / "sal_lite" / "data_samples", dirs_exist_ok=True)


setup(cmdclass={"build_py": BuildPyWithSamples})
