"""The modality registry: name -> :class:`~egofusion.modalities.base.Modality`, in order.

rgb, flow, depth and imu are registered first (their modules are imported on the first look-up).
A user's modality joins from outside ``src/`` in one of three ways, all ending in
:func:`register_modality`:

- a module path or ``.py`` file in ``data.modality_plugins`` (the data module imports it,
  :func:`load_plugins`), e.g. ``data.modality_plugins=[my_project.imu]``;
- an installed package's entry point in the group ``egofusion.modalities`` (loaded on the first
  look-up, so ``eval.py`` finds it before any data module exists);
- a direct call in code that runs before the model and data are built.

Pure Python: no numpy, torch or Hydra at import.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from egofusion.modalities.base import Modality

__all__ = [
    "ENTRY_POINT_GROUP",
    "MODALITIES",
    "ModalityNames",
    "register_modality",
    "unregister_modality",
    "get_modality",
    "available_modalities",
    "load_plugins",
    "load_entry_points",
]

ENTRY_POINT_GROUP = "egofusion.modalities"
_BUILTINS = ("rgb", "flow", "depth", "imu")
_REGISTRY: dict[str, Modality] = {}
_loaded = False


def _ensure_loaded() -> None:
    global _loaded
    if _loaded:
        return
    _loaded = True
    for name in _BUILTINS:  # each module registers its declaration on import
        importlib.import_module(f"egofusion.modalities.{name}")
    load_entry_points()


def load_entry_points() -> list[str]:
    """Import every installed ``egofusion.modalities`` entry point (a module that registers its
    modalities, e.g. ``[project.entry-points."egofusion.modalities"] imu = "my_pkg.imu"``);
    returns the modalities they added. Run once, on the first look-up."""
    from importlib.metadata import entry_points

    before = set(_REGISTRY)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as err:
            raise ImportError(
                f"modality plugin entry point {ep.name!r} ({ep.value}) of group "
                f"{ENTRY_POINT_GROUP!r} failed to load: {err}"
            ) from err
    return [n for n in _REGISTRY if n not in before]


def register_modality(modality: Modality, *, replace: bool = False) -> Modality:
    """Add ``modality`` to the registry (after the ones already there); returns it.

    A second declaration under a taken name raises, unless ``replace`` (for tests and reloads).
    """
    if not isinstance(modality, Modality):
        raise TypeError(f"register_modality takes a Modality, got {type(modality).__name__}")
    if modality.name in _REGISTRY and not replace and _REGISTRY[modality.name] != modality:
        raise ValueError(f"modality {modality.name!r} is already registered")
    _REGISTRY[modality.name] = modality
    return modality


def unregister_modality(name: str) -> None:
    """Remove a registered plugin modality (tests); rgb, flow, depth and imu stay."""
    if name in _BUILTINS:
        raise ValueError(f"modality {name!r} is built in and cannot be removed")
    _REGISTRY.pop(name, None)


def available_modalities() -> tuple[str, ...]:
    """Registered names: rgb, flow, depth, imu, then plugins in registration order.

    The built-ins keep their order whichever of their modules was imported first: it is the
    canonical order of the inputs, so of the branches and of the features the head reads.
    """
    _ensure_loaded()
    return tuple(n for n in _BUILTINS if n in _REGISTRY) + tuple(
        n for n in _REGISTRY if n not in _BUILTINS
    )


def get_modality(name: str) -> Modality:
    """The declaration of ``name``; a KeyError names the registered ones and how to add one."""
    _ensure_loaded()
    if name not in _REGISTRY:
        raise KeyError(
            f"unknown modality {name!r}; registered: {list(_REGISTRY)}. A modality of your own "
            "is registered by its module: list it in data.modality_plugins (a module path or a "
            f".py file), or install it under the entry point group {ENTRY_POINT_GROUP!r} "
            "(docs/EXTENDING.md)"
        )
    return _REGISTRY[name]


def load_plugins(plugins: Iterable[str]) -> list[str]:
    """Import each plugin (a module path such as ``pkg.mod`` or a path to a ``.py`` file) so its
    :func:`register_modality` calls run; returns the modalities it added."""
    _ensure_loaded()
    before = set(_REGISTRY)
    for plugin in plugins:
        plugin = str(plugin)
        if plugin.endswith(".py"):
            path = Path(plugin).expanduser().resolve()
            if not path.is_file():
                raise FileNotFoundError(f"data.modality_plugins: {plugin} is not a file")
            mod_name = f"egofusion_modality_plugin_{path.stem}"
            if mod_name in sys.modules:
                continue
            spec = importlib.util.spec_from_file_location(mod_name, path)
            module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
            sys.modules[mod_name] = module
            spec.loader.exec_module(module)  # type: ignore[union-attr]
        else:
            try:
                importlib.import_module(plugin)
            except ModuleNotFoundError as err:
                raise ModuleNotFoundError(
                    f"data.modality_plugins: cannot import {plugin!r} ({err}); give an "
                    "importable module path or a .py file"
                ) from err
    return [n for n in _REGISTRY if n not in before]


class ModalityNames(Sequence[str]):
    """A live, read-only view of the registered names (``constants.MODALITIES``).

    Behaves as the tuple of :func:`available_modalities` at the time of each use, so modalities
    registered after an import of it are seen.
    """

    def _names(self) -> tuple[str, ...]:
        return available_modalities()

    def __getitem__(self, i):  # type: ignore[override]
        return self._names()[i]

    def __len__(self) -> int:
        return len(self._names())

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __contains__(self, name: object) -> bool:
        return name in self._names()

    def __eq__(self, other: object) -> bool:
        if isinstance(other, ModalityNames):
            return True
        return isinstance(other, (tuple, list)) and tuple(other) == self._names()

    def __hash__(self) -> int:
        return hash(ModalityNames)

    def __repr__(self) -> str:
        return repr(self._names())


MODALITIES = ModalityNames()
