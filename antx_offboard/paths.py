"""Where the bundled configs live (repo checkout / editable install)."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["config_dir", "default_config_path", "default_model_path", "experiments_dir"]


def config_dir() -> Path:
    env = os.environ.get("ANTX_CONFIG_DIR")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent / "configs"


def default_config_path() -> Path:
    return config_dir() / "default.yaml"


def default_model_path() -> Path:
    return config_dir() / "models" / "antx.yaml"


def experiments_dir() -> Path:
    return config_dir() / "experiments"
