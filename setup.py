"""Build hook: copy the top-level ``configs/`` and ``models/`` into the wheel as package data.

They stay at the top of the repository (the single source of truth, and the paths the docs and
commands use); the wheel carries them as ``merge_env/_data/{configs,models}``, where
``merge_env.resources`` finds them. Everything else is declared in pyproject.toml.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent
# (source directory, files that ship) -- keep in step with merge_env/resources.py.
DATA = {
    "configs": ("*.yaml",),
    "models": ("*.zip", "*.normalize.json", "*.config.yaml"),
}


class BuildPyWithData(build_py):
    """``build_py`` plus the data trees under ``merge_env/_data``."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:  # an editable install reads the source tree directly
            return
        for kind, patterns in DATA.items():
            src = ROOT / kind
            dest = Path(self.build_lib) / "merge_env" / "_data" / kind
            for pattern in patterns:
                for path in sorted(src.rglob(pattern)):
                    target = dest / path.relative_to(src)
                    target.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copy2(path, target)


setup(cmdclass={"build_py": BuildPyWithData})
