"""The project's YAML files: config, model and the experiment catalogue (shell).

The only module that reads or writes them. It turns a file into a plain mapping and hands it to
the pure parser of the package the file belongs to (:func:`antx_offboard.config.config_from_dict`,
:func:`antx_offboard.model.model_from_dict`,
:func:`antx_offboard.experiments.experiment_from_dict`), so the core packages never touch the
file system. Every problem is one :class:`~antx_offboard.errors.ConfigError` line naming the file
(and, from the parsers, the dotted field).
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from .config import Config, config_from_dict
from .errors import ConfigError
from .model import Model, model_from_dict, model_to_dict
from .paths import default_config_path, experiments_dir

if TYPE_CHECKING:   # the experiments import scipy.signal (0.6 s): the emulator loads models only
    from .experiments import Experiment

__all__ = [
    "catalogue",
    "experiment_names",
    "load_config",
    "load_experiment",
    "load_model",
    "load_yaml",
    "save_model",
]


def load_yaml(path: str | Path, what: str = "file") -> Any:
    """Read a YAML file; missing/unreadable/invalid -> ConfigError naming the file."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{p}: {what} not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: is a directory, expected a {what}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what} ({exc.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{p}: not valid YAML{where}") from None


# --------------------------------------------------------------------------- config


def load_config(path: str | Path | None = None) -> Config:
    """Load ``path`` (default: the bundled ``configs/default.yaml``) over the defaults."""
    p = Path(path) if path is not None else default_config_path()
    return config_from_dict(load_yaml(p, "config file"), p)


# --------------------------------------------------------------------------- model


def load_model(path: str | Path) -> Model:
    """Read and validate a model YAML file (``configs/models/*.yaml``)."""
    p = Path(path)
    return model_from_dict(load_yaml(p, "model file"), p)


def save_model(model: Model, path: str | Path) -> None:
    """Write ``model`` as a model YAML file that :func:`load_model` reads back unchanged."""
    Path(path).write_text(yaml.safe_dump(model_to_dict(model), sort_keys=False))


# --------------------------------------------------------------------------- experiments


def _display(path: Path) -> str:
    """The path as the user would type it: relative to the working directory when inside it."""
    try:
        if path.is_absolute():
            return str(path.resolve().relative_to(Path.cwd().resolve()))
        return str(path)
    except ValueError:
        return str(path)


def experiment_names() -> list[str]:
    """Names of the catalogue experiments (the YAML files in ``configs/experiments``), sorted."""
    d = experiments_dir()
    if not d.is_dir():
        return []
    return sorted(p.stem for p in d.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file())


def catalogue() -> list[Experiment]:
    """Every catalogue experiment, loaded and validated, sorted by name."""
    return [load_experiment(n) for n in experiment_names()]


def _looks_like_path(s: str) -> bool:
    return os.sep in s or "/" in s or s.endswith((".yaml", ".yml"))


def load_experiment(name_or_path: str | Path) -> Experiment:
    """Load a catalogue experiment by name (``long_sweep``) or any experiment file by path.

    Unknown name: ConfigError listing the known ones. Malformed file: ConfigError naming the
    file and the dotted field.
    """
    if isinstance(name_or_path, Path) or _looks_like_path(str(name_or_path)):
        path = Path(name_or_path)
    else:
        name = str(name_or_path)
        names = experiment_names()
        if name not in names:
            close = difflib.get_close_matches(name, names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            known = ", ".join(names) if names else f"none in {experiments_dir()}"
            raise ConfigError(f"unknown experiment {name!r} (known: {known}){hint}")
        d = experiments_dir()
        path = d / f"{name}.yaml"
        if not path.exists():
            path = d / f"{name}.yml"
    shown = _display(path)
    data = load_yaml(Path(shown), "experiment file")
    from .experiments import experiment_from_dict

    return experiment_from_dict(data, shown, default_name=path.stem)
