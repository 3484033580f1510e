"""Where the Hydra configs live, in a checkout and in an installed package alike.

``conf/`` and ``sweeps/`` sit at the repository root, where users edit them;
``src/egofusion/conf`` and ``src/egofusion/sweeps`` are links to them, so an editable install
reads the checkout's files and ``pip install .`` ships them as package data (``*.yaml``).
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
CONFIG_DIR = str((PACKAGE_DIR / "conf").resolve())
SWEEPS_DIR = str((PACKAGE_DIR / "sweeps").resolve())

__all__ = ["CONFIG_DIR", "SWEEPS_DIR"]
