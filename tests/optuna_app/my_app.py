"""A cheap Hydra task for the Optuna sweeper tests: minimise (x - 2)^2 + y, with faults on demand."""

import math
import os
import time
from pathlib import Path

import hydra
import optuna
from omegaconf import DictConfig

from egofusion.training.pruning import current_trial

_calls = 0


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> float | None:
    global _calls
    _calls += 1
    flag = Path(hydra.utils.get_original_cwd()) / cfg.kill_flag
    if cfg.kill_on_call == _calls and not flag.exists():
        flag.touch()
        os._exit(1)  # like SIGKILL: no cleanup, the trial stays RUNNING in storage
    if cfg.raise_when_y is not None and cfg.y == cfg.raise_when_y:
        raise RuntimeError(f"injected failure for y={cfg.y}")
    if cfg.nan_when_y is not None and cfg.y == cfg.nan_when_y:
        return math.nan
    time.sleep(cfg.sleep_s)  # long enough for concurrent sweeps to overlap
    value = (cfg.x - 2.0) ** 2 + cfg.y
    trial = current_trial()
    if cfg.prune is not None and trial is not None:
        trial.report(value, step=0)
        if trial.should_prune():
            if cfg.prune == "raise":
                raise optuna.TrialPruned(f"pruned at value {value}")
            return None
    return value


if __name__ == "__main__":
    main()
