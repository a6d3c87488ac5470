"""ulrzoo's Hydra plugins: the zoo sweeper and the `sweeps/` config search path.

Hydra instantiates plugins only from classes defined under the `hydra_plugins` namespace package and finds
them by scanning it, so these are thin, discoverable names for code that lives in `ulrzoo.train.sweeper`.
"""

from __future__ import annotations

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin

from ulrzoo.config.compose import CONF_DIR, SWEEPS_DIR
from ulrzoo.train import sweeper as _sweeper


class ZooSweeper(_sweeper.ZooSweeper):
    """`hydra/sweeper=zoo`: see ulrzoo.train.sweeper.ZooSweeper."""


class UlrzooSweepsSearchPath(SearchPathPlugin):
    """Adds `<repo>/sweeps` to ulrzoo's config search path, so `+sweep=NAME` works from any directory."""

    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        # Only for ulrzoo's own app (its conf/ is on the path): other Hydra apps in this environment are untouched.
        if any(str(element.path).rstrip("/").endswith(str(CONF_DIR)) for element in search_path.get_path()):
            search_path.append(provider="ulrzoo-sweeps", path=f"file://{SWEEPS_DIR}")
