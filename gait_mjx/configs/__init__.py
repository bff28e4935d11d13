"""Named training configs: ``gait_mjx/configs/<name>.py``, each a ``config() -> TrainConfig`` built from
:func:`gait_mjx.training.config.default_train_config` (the rig of ``rehab_env_config``).

``build_config(name, overrides)`` is what ``gait-mjx train --config NAME --set KEY=VALUE`` builds;
``default_config_name()`` picks ``gpu`` when JAX runs on a GPU, else ``cpu``. A new named config is a new
module here and one line in ``NAMED``. This package sits above ``gait_mjx.training.config`` (its configs
import it; it imports none of them).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

from gait_mjx.config import ConfigError, apply_overrides
from gait_mjx.configs import cpu, gpu, paper
from gait_mjx.training.config import TrainConfig

NAMED: dict[str, Callable[[], TrainConfig]] = {"cpu": cpu.config, "gpu": gpu.config, "paper": paper.config}


def available_configs() -> list[str]:
    return sorted(NAMED)


def load_named_config(name: str) -> TrainConfig:
    """The named config ``name`` (its ``name`` field set); ConfigError names the available ones."""
    if name not in NAMED:
        raise ConfigError(f"unknown config name {name!r}; available: {', '.join(available_configs())} (gait_mjx/configs/)")
    cfg = NAMED[name]()
    if not isinstance(cfg, TrainConfig):
        raise ConfigError(f"gait_mjx.configs.{name}.config() returned {type(cfg).__name__}, expected TrainConfig")
    return dataclasses.replace(cfg, name=name)


def default_config_name() -> str:
    import jax

    return "gpu" if jax.default_backend() == "gpu" else "cpu"


def build_config(name: str | None, overrides: list[str] | tuple[str, ...] = ()) -> TrainConfig:
    """The named config (default: :func:`default_config_name`) with dotted overrides, validated."""
    cfg = load_named_config(name or default_config_name())
    return apply_overrides(cfg, list(overrides)).validate()
