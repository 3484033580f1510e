"""The figures the README and docs/ quote from ``docs/results/``, written from those files.

``python -m egofusion.report.docs_tables --write`` rewrites every generated block of the pages
in :data:`PAGES`; ``--check`` (what ``tests/test_docs_tables.py`` runs) writes nothing and
fails, naming the page, the block and the first differing line, where a page is out of date.
A block is the text between two HTML comments, invisible in the rendered page::

    <!-- generated: results-at-a-glance (python -m egofusion.report.docs_tables --write) -->
    ...
    <!-- end generated -->

Blocks may sit on one line, inside a sentence (the fresh-clone time in the README). Figures in
the prose around the blocks are listed in :data:`QUOTES`, each with the file and key it comes
from; ``--check`` fails where the page no longer holds the figure its file gives.

Studies are picked up from :data:`STUDIES`, a table of (folder -> label); a folder that does
not exist yet (a study not run, such as ``augmentation/``) is skipped, so that re-running the
studies only needs ``--write`` afterwards. Every generated table names the file(s) it came
from and, where the results carry a provenance block (``provenance.json`` of a report, the
``provenance`` of a bench JSON; :mod:`egofusion.provenance`), its commit and CPU.

One module per stage: :mod:`.results` (reading docs/results: reports, CSVs, provenance, bench
JSONs), :mod:`.formatting`, the blocks of each page family (:mod:`.readme`, :mod:`.studies`
for docs/STUDIES.md and docs/EVALUATION.md, :mod:`.performance`), :mod:`.pages` (which block
is written by which function), :mod:`.quotes` and :mod:`.check` (render, check, write and the
command line).
"""

from egofusion.report.docs_tables.check import (
    BLOCK_RE,
    Mismatch,
    check,
    main,
    render_page,
    write,
)
from egofusion.report.docs_tables.pages import (
    BLOCKS,
    EVALUATION,
    PAGES,
    PERFORMANCE,
    README,
    REAL_KITTI,
    STUDIES_MD,
)
from egofusion.report.docs_tables.performance import (
    BENCH_ROWS,
    bench_by_cpu,
    engine_overlap,
    epoch_parts,
    train_step_options,
)
from egofusion.report.docs_tables.quotes import AMD_QUICK, AVX512_QUICK, QUOTES, Quote
from egofusion.report.docs_tables.readme import fresh_clone, main_job_table, results_at_a_glance
from egofusion.report.docs_tables.results import (
    BENCH,
    COMMAND,
    DEFAULT_ARM,
    REPO,
    RESULTS,
    ROBUSTNESS,
    STUDIES,
    Study,
    per_sequence,
    study_summary,
)
from egofusion.report.docs_tables.studies import robustness_table

__all__ = [
    "AMD_QUICK",
    "AVX512_QUICK",
    "BENCH",
    "BENCH_ROWS",
    "BLOCKS",
    "BLOCK_RE",
    "COMMAND",
    "DEFAULT_ARM",
    "EVALUATION",
    "PAGES",
    "PERFORMANCE",
    "QUOTES",
    "README",
    "REAL_KITTI",
    "REPO",
    "RESULTS",
    "ROBUSTNESS",
    "STUDIES",
    "STUDIES_MD",
    "Mismatch",
    "Quote",
    "Study",
    "bench_by_cpu",
    "engine_overlap",
    "epoch_parts",
    "check",
    "fresh_clone",
    "main",
    "main_job_table",
    "per_sequence",
    "render_page",
    "results_at_a_glance",
    "robustness_table",
    "study_summary",
    "train_step_options",
    "write",
]
