"""The errors every layer raises, and the warn-once registry: the bottom of the import graph (it imports nothing of ulrzoo).

Layers, bottom up (each imports only from the ones below it):
errors -> io -> weights (registry, lookup) -> compose (config tree, resolvers) -> plan -> config (validate)
-> stages -> run; inference sits beside the pipeline and feeds predict, eval, bench.
"""

from __future__ import annotations

import warnings
from collections.abc import Hashable, Iterable


class ConfigError(ValueError):
    """An incompatible or incomplete configuration; the message names the keys involved."""


class CheckpointFormatError(ValueError):
    """The file is not a model file ulrzoo can load (wrong format, missing parts, weights that do not fit)."""


# Keys of warnings already issued in this process (warn-once registry).
_WARNED: set[Hashable] = set()


def warn_once(key: Hashable, message: str, category: type[Warning] = UserWarning) -> bool:
    """Issue ``message`` as a warning the first time ``key`` is seen in this process.

    Returns True when the warning was issued, False when it had been issued before.
    """
    if key in _WARNED:
        return False
    _WARNED.add(key)
    warnings.warn(message, category, stacklevel=3)
    return True


def unseen_keys(keys: Iterable[Hashable]) -> list[Hashable]:
    """Mark ``keys`` as warned about and return those not seen before (for one warning listing many files)."""
    fresh = [key for key in dict.fromkeys(keys) if key not in _WARNED]
    _WARNED.update(fresh)
    return fresh


def reset_warn_once() -> None:
    """Forget every warn-once key (for tests)."""
    _WARNED.clear()
