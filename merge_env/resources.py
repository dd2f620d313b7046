"""Where the shipped data lives: ``configs/`` (scenarios, mpc, rl) and ``models/``.

The repository's top-level ``configs/`` and ``models/`` are the single source of truth. A wheel
carries copies made at build time (``setup.py``'s ``build_py``) under
``merge_env/_data/configs`` and ``merge_env/_data/models``; a source checkout or an editable
install has no ``_data`` directory and reads the top-level directories directly. So a lookup
works from any working directory either way (docs/packaging.md).

Overrides: ``MERGE_ENV_CONFIGS=DIR`` replaces the whole configs tree (``DIR/scenarios``,
``DIR/mpc``, ``DIR/rl``), ``MERGE_ENV_MODELS=DIR`` the shipped models.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

Kind = Literal["configs", "models"]

ENV_VARS: dict[str, str] = {"configs": "MERGE_ENV_CONFIGS", "models": "MERGE_ENV_MODELS"}

# Only these files of models/ ship: the archive, its observation normalisation and its config.
MODEL_SUFFIXES = (".zip", ".normalize.json", ".config.yaml")
CONFIG_SUFFIXES = (".yaml",)

_PACKAGE_DIR = Path(__file__).resolve().parent


def packaged_dir(kind: Kind) -> Path:
    """Where a wheel puts ``kind`` (exists only in an installed wheel)."""
    return _PACKAGE_DIR / "_data" / kind


def source_dir(kind: Kind) -> Path:
    """``kind`` at the top of a source checkout."""
    return _PACKAGE_DIR.parent / kind


def data_dir(kind: Kind) -> Path:
    """The directory that holds ``kind``: the override variable, else the wheel's copy, else the
    source checkout's."""
    if kind not in ENV_VARS:
        raise ValueError(f"kind must be one of {sorted(ENV_VARS)}, got {kind!r}")
    override = os.environ.get(ENV_VARS[kind])
    if override:
        return Path(override)
    packaged = packaged_dir(kind)
    return packaged if packaged.is_dir() else source_dir(kind)


def config_dir() -> Path:
    """The configs tree (``scenarios/``, ``mpc/``, ``rl/``)."""
    return data_dir("configs")


def models_dir() -> Path:
    """The shipped RL models (``NAME.zip`` with ``NAME.normalize.json``)."""
    return data_dir("models")


def shipped_model_names() -> list[str]:
    """Names of the shipped models (``ppo``, ``sac``): archives with their normalisation."""
    root = models_dir()
    return sorted(p.stem for p in root.glob("*.zip")
                  if p.with_suffix(".normalize.json").is_file())


def shipped_model(name: str) -> Path | None:
    """The archive of shipped model ``name``, or None if there is none of that name."""
    return models_dir() / f"{name}.zip" if name in shipped_model_names() else None


def config_file(kind: str, spec: str | Path) -> Path | None:
    """A configuration YAML by path or by name: ``spec`` itself if it is an existing ``.yaml``
    or ``.yml`` file, else ``configs/<kind>/<spec>.yaml`` (``kind``: scenarios, mpc, rl,
    robustness, sweeps) if that exists; None if neither does. The one owner of that lookup."""
    text = str(spec)
    path = Path(text)
    if text.endswith((".yaml", ".yml")) and path.is_file():
        return path
    named = config_dir() / kind / f"{text}.yaml"
    return named if named.is_file() else None


def config_names(kind: str) -> list[str]:
    """The names of ``configs/<kind>/*.yaml``, sorted."""
    return sorted(p.stem for p in (config_dir() / kind).glob("*.yaml"))
