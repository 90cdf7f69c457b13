"""Build hook: ship the UGV firmware inside the ``ground`` package of the wheel.

The firmware lives at ``firmware/ugv/`` in the repository (its files go to a board's
root, so it is not a Python package of the ground station), but ``agc sim`` runs it
and ``agc flash`` copies it, so an installed agc (``pip install .``, ``pipx install .``)
must carry it: ``build_py`` copies ``firmware/ugv/**`` to ``ground/_firmware/ugv/`` in
the build, where ``ground.infra.firmware_files`` finds it.  Everything else is in
pyproject.toml.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

HERE = Path(__file__).resolve().parent


class build_py_with_firmware(build_py):  # noqa: N801 - setuptools command naming
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install uses the checkout's firmware/ugv directly
        src = HERE / "firmware" / "ugv"
        dst = Path(self.build_lib) / "ground" / "_firmware" / "ugv"
        # Start clean: a file deleted from the firmware must not survive in build/.
        shutil.rmtree(dst, ignore_errors=True)
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": build_py_with_firmware})
