"""egofusion's Optuna sweeper for Hydra: ``hydra/sweeper=egofusion_optuna``.

Hydra discovers the plugin by importing every module under the ``hydra_plugins`` namespace:
``config`` registers the structured config, ``optuna_sweeper`` holds the Sweeper. Nothing is
re-exported here, so that discovery sees the Sweeper class once.
"""
