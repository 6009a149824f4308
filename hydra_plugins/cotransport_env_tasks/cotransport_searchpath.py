"""Lets BenchMARL's own command run cotransport-env's tasks:

    python -m benchmarl.run algorithm=mappo task=cotransport/paper_robust

BenchMARL's ``run.py`` composes its Hydra config from its own ``conf/`` and then looks the task
up in ``benchmarl.environments.task_config_registry``; both know only BenchMARL's tasks.  Hydra
imports every module of the ``hydra_plugins`` namespace package (this one ships in the wheel)
and lets each ``SearchPathPlugin`` extend the search path before it composes.  This plugin acts
only for an app whose primary config is BenchMARL's: it appends the folder of
``task/cotransport/<task>.yaml`` and registers the tasks and their schemas
(:func:`cotransport_env.integrations.benchmarl.register`).  For any other Hydra app it does
nothing and imports nothing, so that it costs them no torch import.
"""

from __future__ import annotations

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


def _is_benchmarl(search_path: ConfigSearchPath) -> bool:
    """True if the primary config is BenchMARL's ``conf/`` (``python -m benchmarl.run`` gives
    ``pkg://benchmarl.conf``, ``python benchmarl/run.py`` a file path)."""
    return any(e.provider == "main" and (e.path == "pkg://benchmarl.conf"
                                         or e.path.rstrip("/").endswith("benchmarl/conf"))
               for e in search_path.get_path())


class CoTransportSearchPath(SearchPathPlugin):
    """Appends cotransport-env's BenchMARL task configs to BenchMARL's search path."""

    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        """Register the tasks and append their ``conf/`` when the app is BenchMARL's."""
        if not _is_benchmarl(search_path):
            return
        from cotransport_env.integrations.benchmarl import CONF_DIR, register

        register()
        search_path.append(provider="cotransport-env", path=f"file://{CONF_DIR}")
