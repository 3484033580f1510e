"""The stages both entry points run: build, fit, test and evaluate, baselines, summaries.

``train.py`` (``egofusion.train``) and ``eval.py`` (``egofusion.eval``) are a few named calls
into this package. It is the entry points' shared half: it turns the composed Hydra config into
objects (``hydra.utils.instantiate``) and runs the stages; everything below it (data, models,
training, evaluation, metrics) takes typed arguments and knows nothing of Hydra.

One module per stage:

- :mod:`.runtime`: log handlers, warnings, threads per job, seeds, config checks;
- :mod:`.builders`: data module, network, LightningModule, callbacks, logger, trainer;
- :mod:`.ddp`: the one-device test trainer after a multi-process fit, and the validation
  history carried back to the launching process;
- :mod:`.resume`: the checkpoint ``fit`` continues from;
- :mod:`.baselines`: the baseline registry;
- :mod:`.testing`: the test stage and the KITTI submission files;
- :mod:`.robustness`: the robustness study;
- :mod:`.tensorboard`: HPARAMS, CUSTOM SCALARS and TEXT;
- :mod:`.summary`: the optimised metric, ``summary.json``, ``outputs/latest.txt``;
- :mod:`.console`: the test metrics table.

Only rank 0 of a multi-process run tests, runs baselines and writes outputs; the test stage runs
on one device, so every test frame is predicted exactly once.

The names below are re-exported for the entry points (``pipeline.build_datamodule(...)``). A
test that monkeypatches one must patch the module that owns it (``pipeline.baselines``), since
the other modules import it from there.
"""

from egofusion.pipeline.baselines import BASELINE_RUNNERS, run_baselines
from egofusion.pipeline.builders import (
    best_checkpoint,
    build_callbacks,
    build_datamodule,
    build_logger,
    build_module,
    build_network,
    build_trainer,
    method_name,
)
from egofusion.pipeline.console import print_summary
from egofusion.pipeline.ddp import ValidationHistoryCarrier, recover_val_history, test_trainer
from egofusion.pipeline.resume import find_last_checkpoint, resolve_checkpoint
from egofusion.pipeline.robustness import robustness
from egofusion.pipeline.runtime import (  # the two private names: tests/test_console.py
    _drop_tips,  # noqa: F401
    _warning_as_log_line,  # noqa: F401
    configure_branch_threads,
    configure_runtime,
    is_multirun,
    quiet_lightning,
    resolve_threads,
    validate_config,
)
from egofusion.pipeline.summary import (
    RunResult,
    optimized_value,
    record_latest,
    run_provenance,
    tested_checkpoint,
    write_summary,
)
from egofusion.pipeline.tensorboard import log_hparams, run_hparams, tensorboard_writer
from egofusion.pipeline.testing import test_and_evaluate, write_submission

__all__ = [
    "BASELINE_RUNNERS",
    "RunResult",
    "ValidationHistoryCarrier",
    "best_checkpoint",
    "build_callbacks",
    "build_datamodule",
    "build_logger",
    "build_module",
    "build_network",
    "build_trainer",
    "configure_branch_threads",
    "configure_runtime",
    "find_last_checkpoint",
    "is_multirun",
    "log_hparams",
    "method_name",
    "optimized_value",
    "print_summary",
    "quiet_lightning",
    "record_latest",
    "run_provenance",
    "recover_val_history",
    "resolve_checkpoint",
    "resolve_threads",
    "robustness",
    "run_baselines",
    "run_hparams",
    "tensorboard_writer",
    "test_and_evaluate",
    "test_trainer",
    "tested_checkpoint",
    "validate_config",
    "write_submission",
    "write_summary",
]
