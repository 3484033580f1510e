"""Input modalities, one declaration each: rgb, flow, depth and imu first, then any plugin.

``rgb.py``, ``flow.py`` and ``depth.py`` declare the dissertation's three inputs
(:class:`~egofusion.modalities.base.Modality`), ``imu.py`` the accelerometer and gyroscope
between two frames (a sequence modality); ``registry.py`` holds the name ->
declaration table that the data module, the cache, the dataset and the fusion stages derive
from. docs/EXTENDING.md walks through adding one.
"""

from egofusion.modalities.base import ENCODER_FAMILIES, KINDS, Modality
from egofusion.modalities.registry import (
    ENTRY_POINT_GROUP,
    MODALITIES,
    available_modalities,
    get_modality,
    load_entry_points,
    load_plugins,
    register_modality,
    unregister_modality,
)

__all__ = [
    "ENCODER_FAMILIES",
    "ENTRY_POINT_GROUP",
    "KINDS",
    "MODALITIES",
    "Modality",
    "available_modalities",
    "get_modality",
    "load_entry_points",
    "load_plugins",
    "register_modality",
    "unregister_modality",
]
