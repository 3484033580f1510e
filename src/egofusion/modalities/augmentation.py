"""Training augmentation as the ``augment=`` config group sees it: arms, their checks, draws.

An *arm* (``conf/augment/<name>.yaml``: ``dissertation``, ``none``, ``strong``) is a mapping::

    {"name": "strong", "unlisted": "declared",
     "rgb": {...}, "depth": {...}, "flow": {...}}

``<modality>: {...}`` are the parameters of that modality's ``Modality.augmentation``
(``rgb.photometric``, ``depth.depth_augmentation``, ``flow.flow_augmentation``, a plugin's own);
``<modality>: null`` switches it off. A registered modality the arm does not name gets its
declaration's ``augmentation_params`` (``unlisted: declared``) or no augmentation
(``unlisted: none``, the ``none`` arm). :func:`resolve_augment` turns an arm (and the deprecated
``data.color_jitter``) into that normal form; :func:`modality_params` into the per-modality
parameters the dataset hands to the declarations.

Draws use the torch RNG (``torch.manual_seed`` / Lightning's ``seed_everything``), one draw per
sample, as RGB's ColorJitter always has. Per-pixel fields (noise, dropout masks) come from a
private generator seeded by one draw, so a draw costs the global stream a fixed number of
numbers whatever the image size, and each row (frame t, t+1, every sample of a window) gets its
own field under the draw's shared strength.

A draw is applied in one of two ways, with the same result: alone, to its sample's
``(k, *row)`` rows (``draw(x)``), or with the draws of a whole batch, to ``(B, T, k, *row)`` at
once (a declaration's ``augmentation_batch``; :func:`per_sample` and :func:`on_samples` are its
helpers). The dataset draws per sample and applies per batch (``data/datasets.py``).

Pure Python at import (torch inside the functions), as the rest of ``modalities/``.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping, Sequence
from typing import Any

__all__ = [
    "ARM_KEYS",
    "UNLISTED",
    "DISSERTATION_JITTER",
    "resolve_augment",
    "modality_params",
    "uniform",
    "coin",
    "check_range",
    "check_p",
    "check_keys",
    "checked_once",
    "field_generator",
    "per_sample",
    "on_samples",
]

#: Keys of an arm that are not modality names.
ARM_KEYS = ("name", "unlisted")
#: What a registered modality the arm does not name gets.
UNLISTED = ("declared", "none")
#: The dissertation's ColorJitter (§3.2): the ``dissertation`` arm's rgb and today's default.
DISSERTATION_JITTER = {"brightness": 0.2, "contrast": 0.2, "saturation": 0.2}


def _plain(node: Any) -> Any:
    """Mappings and sequences as dicts and lists (OmegaConf nodes included), for comparison."""
    if isinstance(node, Mapping):
        return {str(k): _plain(v) for k, v in node.items()}
    if isinstance(node, Sequence) and not isinstance(node, str | bytes):
        return [_plain(v) for v in node]
    return node


def resolve_augment(
    augment: Mapping[str, Any] | None, color_jitter: Mapping[str, float] | None = None
) -> dict[str, Any]:
    """The normal form of an arm: ``name``, ``unlisted`` and the modalities it names.

    ``augment`` None is the ``dissertation`` arm (checkpoints written before the group existed
    hold only ``data.color_jitter``). ``color_jitter`` (deprecated ``data.color_jitter``)
    replaces the arm's rgb parameters; where it changes them the arm is named ``custom``, so a
    report never groups it with the arm it started from.
    """
    arm = _plain(dict(augment)) if augment is not None else None
    if arm is None:
        arm = {"name": "dissertation", "unlisted": "declared", "rgb": dict(DISSERTATION_JITTER)}
    arm.setdefault("name", "custom")
    arm.setdefault("unlisted", "declared")
    if arm["unlisted"] not in UNLISTED:
        raise ValueError(
            f"augment.unlisted={arm['unlisted']!r}: expected one of {UNLISTED} (what a modality "
            "the arm does not name gets: its declaration's defaults, or no augmentation)"
        )
    for key, value in arm.items():
        if key not in ARM_KEYS and value is not None and not isinstance(value, Mapping):
            raise ValueError(
                f"augment.{key}={value!r}: expected the parameters of modality {key!r}'s "
                "augmentation as a mapping, or null to switch it off"
            )
    if color_jitter is not None:
        jitter = _plain(dict(color_jitter))
        if jitter != arm.get("rgb"):
            arm = {**arm, "rgb": jitter, "name": "custom"}
    return arm


def modality_params(arm: Mapping[str, Any], name: str, declared: Mapping[str, Any]) -> Any:
    """Parameters of modality ``name``'s augmentation under ``arm`` (normal form), or None for
    none: the arm's entry, else ``declared`` (the declaration's defaults) or None."""
    if name in arm:
        value = arm[name]
        return None if value is None else dict(value)
    return dict(declared) if arm.get("unlisted", "declared") == "declared" else None


# --------------------------------------------------------------------------- draw helpers


def check_keys(where: str, params: Mapping[str, Any], known: Sequence[str]) -> None:
    """Raise naming ``where`` and the unknown keys of ``params`` (a typo is never ignored)."""
    bad = sorted(set(params) - set(known))
    if bad:
        raise ValueError(f"{where}: unknown key(s) {bad}; expected some of {sorted(known)}")


def check_range(where: str, value: Any, lo: float = 0.0, hi: float = float("inf")) -> tuple:
    """``[a, b]`` with ``lo <= a <= b <= hi`` as a float pair; raises naming ``where``."""
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}={value!r}: expected a range [low, high]") from None
    if not lo <= a <= b <= hi:
        raise ValueError(f"{where}={[a, b]}: expected {lo} <= low <= high <= {hi}")
    return a, b


def check_p(where: str, value: Any) -> float:
    """A probability in [0, 1]."""
    p = float(value)
    if not 0.0 <= p <= 1.0:
        raise ValueError(f"{where}={value!r}: expected a probability in [0, 1]")
    return p


def checked_once(where: str, params: Mapping[str, Any], check: Callable[[Any], Any]) -> Any:
    """``check(params)``, kept for the next call with the same ``params`` object while it is
    equal to what was checked: a dataset draws with the same parameters for every sample, and
    re-checking them would cost more than the draw. The result must be read-only."""
    key = (where, id(params))
    hit = _CHECKED.get(key)
    if hit is not None and hit[0] == params:
        return hit[1]
    value = check(params)
    if len(_CHECKED) >= 256:
        _CHECKED.clear()
    _CHECKED[key] = (_plain(params), value)
    return value


_CHECKED: dict[tuple[str, int], tuple[Any, Any]] = {}


def checked_steps(
    where: str,
    params: Mapping[str, Any],
    table: Mapping[str, Sequence[str]],
    limits: Callable[[str, str], tuple[float, Sequence[float]]],
) -> dict[str, dict[str, Any]]:
    """The optional steps of a modality's parameters, checked: name -> ``{"p": p, key: (low,
    high)}``. ``table`` maps a step to its keys (``p`` first, then its ranges); ``limits(step,
    key)`` gives a range's upper bound and its default. A step left out, or at ``p`` 0, is
    absent. Draws nothing: the caller draws in the table's order."""
    out: dict[str, dict[str, Any]] = {}
    for name, keys in table.items():
        node = params.get(name)
        if node is None:
            continue
        at = f"{where}.{name}"
        if not isinstance(node, Mapping):
            raise ValueError(f"{at}={node!r}: expected a mapping of {list(keys)}")
        check_keys(at, node, keys)
        step: dict[str, Any] = {"p": check_p(f"{at}.p", node.get("p", 1.0))}
        for key in keys[1:]:
            hi, default = limits(name, key)
            step[key] = check_range(f"{at}.{key}", node.get(key, default), 0.0, hi)
        if step["p"] > 0:
            out[name] = step
    return out


def uniform(lo: float, hi: float) -> float:
    """One number uniform in ``[lo, hi]`` from the torch RNG (one draw even where lo == hi)."""
    import torch

    return float(torch.empty(1).uniform_(lo, hi))


def coin(p: float) -> bool:
    """True with probability ``p`` (one torch RNG draw): ``torch.rand(1) < p``, compared as
    torch compares a float32 tensor with a Python number (in float32) without a tensor op."""
    import torch

    return float(torch.rand(1)) < _float32(p)


def _float32(value: float) -> float:
    """``value`` rounded to float32 (as torch rounds a Python number against a float32 tensor)."""
    return struct.unpack("f", struct.pack("f", value))[0]


def field_generator() -> Any:
    """A CPU generator seeded by one draw of the torch RNG: per-pixel fields (noise, masks)
    cost the global stream one number whatever the size of the image."""
    import torch

    gen = torch.Generator()
    gen.manual_seed(int(torch.randint(0, 2**62, (1,))))
    return gen


# --------------------------------------------------------------------------- batched applies


def per_sample(values: Sequence[float], like: Any) -> Any:
    """One value per sample as a ``(n, 1, ..., 1)`` tensor of ``like``'s dtype that broadcasts
    over ``like`` (``(n, T, k, *row)``). A float32 value equals the Python float a draw holds
    (uniform draws are float32 numbers), so ``factor * x`` is bitwise the scalar product."""
    import torch

    shape = (len(values),) + (1,) * (like.ndim - 1)
    return torch.tensor(list(values), dtype=like.dtype).view(shape)


def on_samples(
    x: Any, rows: Sequence[int], fn: Callable[[Any], Any], *, inplace: bool = False
) -> Any:
    """``x`` (B, ...) with ``fn`` applied to the samples at positions ``rows`` (ascending) and the
    others unchanged: ``x`` itself where ``rows`` is empty, ``fn(x)`` where it is every sample,
    else ``x`` with those samples replaced (in place with ``inplace``, else a copy)."""
    import torch

    if not rows:
        return x
    if len(rows) == x.shape[0]:
        return fn(x)
    idx = torch.tensor(list(rows), dtype=torch.long)
    sub = fn(x.index_select(0, idx))
    return x.index_copy_(0, idx, sub) if inplace else x.index_copy(0, idx, sub)
