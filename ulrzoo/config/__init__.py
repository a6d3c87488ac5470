"""A run's configuration: composing ``ulrzoo/conf`` (``compose``), the checks that fail early (``validation``), the
plan of parts, losses and stages (``plan``), which overrides change a run (``identity``), the stage cache
(``stages``) and the data a model file is scored on (``eval_data``). Torch-free."""

from __future__ import annotations

import warnings


def __getattr__(name: str):
    # `from ulrzoo.config import validate, ConfigError, ...` named the old module ulrzoo/config.py, now
    # ulrzoo.config.validation: its names still resolve here for one release, with a warning.
    from ulrzoo.config import validation as _validate

    if name.startswith("__") or not hasattr(_validate, name):
        raise AttributeError(f"module 'ulrzoo.config' has no attribute {name!r}")
    warnings.warn(f"ulrzoo.config.{name} moved to ulrzoo.config.validation.{name}; the old path goes in the next release",
                  DeprecationWarning, stacklevel=2)
    return getattr(_validate, name)
