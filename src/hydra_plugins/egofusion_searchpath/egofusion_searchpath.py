"""Hydra SearchPathPlugin: the studies in ``sweeps/`` become the config group ``study``.

A plugin (rather than ``hydra.searchpath`` in conf/config.yaml) because eval.yaml composes
config.yaml, and Hydra only accepts ``hydra.searchpath`` in the primary config.
"""

from __future__ import annotations

from pathlib import Path

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin

from egofusion.config_path import CONFIG_DIR, SWEEPS_DIR


class EgofusionSearchPathPlugin(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        conf = Path(CONFIG_DIR)
        sweeps = Path(SWEEPS_DIR)
        ours = any(
            elem.path and Path(elem.path.removeprefix("file://")).resolve() == conf
            for elem in search_path.get_path()
        )
        if ours and sweeps.is_dir():
            search_path.append(provider="egofusion-sweeps", path=f"file://{sweeps}")
