"""Fusion stages: where RGB, optical flow and LiDAR depth are merged (§2.3, Fig. 2.13).

- :class:`EarlyFusion`: raw inputs concatenated on channels -> one encoder -> head.
- :class:`IntermediateFusion` (the dissertation's model, §3.3): one encoder per branch,
  features concatenated -> head.
- :class:`LateFusion`: one full estimator (encoder + head) per branch; the branch poses are
  combined by input-dependent softmax confidences (or a plain mean).

Parts are injected (torchvision style): ``encoder`` is a factory called as
``encoder(in_channels=C)`` returning an :class:`~egofusion.models.encoders.Encoder`, and ``head``
a factory called as ``head(in_features=F)`` returning a module ``(B, F) -> (B, 3)``. Hydra builds
both with ``_partial_: true``.

Input: the data module's batch dict, one entry per modality as its declaration says
(:mod:`egofusion.modalities`): image modalities ``(B, C, H, W)`` (``"rgb" (B, 3, H, W)``,
``"flow" (B, 2, H, W)``, ``"depth" (B, 1, H, W)``), sequence modalities ``(B, T, C)``; only the
requested modalities need be present. Output: :class:`PoseOutput` with ``pose (B, 3)`` =
(dx, dz, dyaw).

Branches: ``grouping="paper"`` forms the declarations' groups (RGB | flow+depth, the
dissertation's two ResNet18s; a plugin modality is a branch of its own unless it names a group),
``"per_modality"`` one branch per modality; only present modalities form branches, so
``[flow, depth]`` is a single 3-channel ``flow_depth`` branch under the paper grouping. A branch
holds modalities of one kind: images are concatenated on channels, sequences on their last
axis. A sequence branch gets its declaration's encoder (a 1-D CNN or LSTM family) unless
``sequence_encoder`` (every sequence branch) or ``branch_encoders`` (one branch) names one;
early fusion stacks image channels only and gives each sequence modality its own encoder.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from functools import partial
from typing import NamedTuple

import torch
from torch import Tensor, nn

from egofusion.models.encoders import Encoder, build_encoder
from egofusion.models.parallel import branch_features

__all__ = [
    "MODALITIES",
    "MODALITY_CHANNELS",
    "GROUPINGS",
    "PoseOutput",
    "FusionStage",
    "build_branch_encoders",
    "sequence_encoder_factory",
    "branch_kind",
    "input_members",
    "normalize_modalities",
    "group_branches",
    "gather_modalities",
    "EarlyFusion",
    "IntermediateFusion",
    "LateFusion",
]

from egofusion.constants import MODALITIES  # noqa: E402
from egofusion.modalities import ENCODER_FAMILIES, Modality, get_modality  # noqa: E402

# "rgb_next" is frame t+1's image: an RGB-only model sees frames t and t+1 stacked (6
# channels), so that it has a motion signal at all (the data module serves it as pair_rgb).
RGB_NEXT = get_modality("rgb").next_name


def _declaration(name: str) -> Modality:
    """The declaration behind a batch key (a modality, or the next frame of one)."""
    for m in MODALITIES:
        d = get_modality(m)
        if name in (m, d.next_name):
            return d
    return get_modality(name)  # raises, naming the registered modalities


class _LiveTable(Mapping):
    """A read-only mapping recomputed from the modality declarations at each use, so that
    plugins registered after import are seen; subclasses say how in :meth:`_table`."""

    def _table(self) -> dict:
        raise NotImplementedError

    def __getitem__(self, key: str):
        return self._table()[key]

    def __iter__(self):
        return iter(self._table())

    def __len__(self) -> int:
        return len(self._table())

    def __repr__(self) -> str:
        return repr(self._table())


class _ChannelTable(_LiveTable):
    """Batch key -> channels, read from the modality declarations at each use (so plugins
    registered after import are counted): every modality and each declared next frame."""

    def _table(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for m in MODALITIES:
            d = get_modality(m)
            out[m] = d.channels
            if d.next_name is not None:
                out[d.next_name] = d.channels
        return out


class _GroupingTable(_LiveTable):
    """Grouping name -> branches of modalities, from the declarations at each use: ``paper``
    by each declaration's ``group`` (rgb | flow+depth), ``per_modality`` one branch each."""

    def _table(self) -> dict[str, tuple[tuple[str, ...], ...]]:
        groups: dict[str, list[str]] = {}
        for m in MODALITIES:
            groups.setdefault(get_modality(m).group or m, []).append(m)
        return {
            "paper": tuple(tuple(g) for g in groups.values()),
            "per_modality": tuple((m,) for m in MODALITIES),
        }


MODALITY_CHANNELS: Mapping[str, int] = _ChannelTable()
GROUPINGS: Mapping[str, tuple[tuple[str, ...], ...]] = _GroupingTable()


def input_members(present: tuple[str, ...]) -> tuple[str, ...]:
    """The batch keys a branch reads: a lone image modality with a declared next frame (RGB)
    becomes the frame pair (rgb, rgb_next)."""
    present = tuple(present)
    if len(present) == 1 and get_modality(present[0]).next_name is not None:
        return (present[0], get_modality(present[0]).next_name)
    return present


def branch_kind(members: Sequence[str], owner: str = "model") -> str:
    """``"image"`` or ``"sequence"``: the one kind of a branch's modalities."""
    kinds = {_declaration(m).kind for m in members}
    if len(kinds) != 1:
        raise ValueError(
            f"{owner}: modalities {list(members)} mix image and sequence kinds; a branch "
            "concatenates one kind only. Give the sequence modality its own group"
        )
    return kinds.pop()


EncoderFactory = Callable[..., Encoder]  # encoder(in_channels=C) -> Encoder
HeadFactory = Callable[..., nn.Module]  # head(in_features=F) -> module (B, F) -> (B, 3)


class PoseOutput(NamedTuple):
    """What every pose model returns.

    pose: ``(B, 3)`` (``(B, T, 3)`` for DeepVO), (dx, dz, dyaw).
    branch_poses: late fusion only, branch name -> ``(B, 3)``, for the auxiliary loss.
    branch_weights: late fusion only, ``(B, K, 3)`` per-DoF weights of the K branches (in the
        order of the model's ``branches``), summing to 1 over K.
    """

    pose: Tensor
    branch_poses: dict[str, Tensor] | None = None
    branch_weights: Tensor | None = None


def normalize_modalities(modalities: Sequence[str]) -> tuple[str, ...]:
    """Validate a non-empty subset of ``MODALITIES``; return it in registry order (rgb, flow,
    depth, then plugins)."""
    if isinstance(modalities, str):
        modalities = [modalities]
    mods = [str(m) for m in modalities]
    unknown = sorted(set(mods) - set(MODALITIES))
    if unknown:
        raise ValueError(f"unknown modalities {unknown}; choose from {list(MODALITIES)}")
    if not mods:
        raise ValueError(f"modalities must be a non-empty subset of {list(MODALITIES)}")
    if len(set(mods)) != len(mods):
        raise ValueError(f"duplicate modalities in {mods}")
    return tuple(m for m in MODALITIES if m in mods)


def group_branches(
    modalities: Sequence[str], grouping: str = "paper"
) -> dict[str, tuple[str, ...]]:
    """Branch name -> modalities of that branch, from the present modalities only.

    >>> group_branches(["flow", "depth", "rgb"])
    {'rgb': ('rgb',), 'flow_depth': ('flow', 'depth')}
    >>> group_branches(["depth"], "paper")
    {'depth': ('depth',)}
    """
    if grouping not in GROUPINGS:
        raise ValueError(f"unknown grouping {grouping!r}; choose from {list(GROUPINGS)}")
    present = normalize_modalities(modalities)
    if len(present) == 1 and input_members(present) != present:  # RGB alone: the frame pair
        return {f"{present[0]}_pair": input_members(present)}
    branches: dict[str, tuple[str, ...]] = {}
    for group in GROUPINGS[grouping]:
        members = tuple(m for m in group if m in present)
        if members:
            branch_kind(members, f"grouping {grouping!r}")
            branches["_".join(members)] = members
    return branches


def _channels(members: Sequence[str]) -> int:
    return sum(MODALITY_CHANNELS[m] for m in members)


def gather_modalities(
    batch: Mapping[str, Tensor], members: Sequence[str], owner: str = "model"
) -> Tensor:
    """Concatenate ``batch[m]`` for ``m`` in ``members``: images on channels,
    ``(B, sum C_m, H, W)``; sequences on their last axis, ``(B, T, sum C_m)``.

    Raises KeyError naming a missing modality and the keys present, ValueError on a wrong shape
    (each modality's as its declaration says).
    """
    kind = branch_kind(members, owner)
    tensors = []
    for m in members:
        if m not in batch:
            raise KeyError(
                f"{owner} needs modality {m!r} but the batch has keys {sorted(batch.keys())}; "
                f"request it in the data module's modalities"
            )
        x = batch[m]
        d = _declaration(m)
        if kind == "image":
            ok = x.ndim == 4 and x.shape[1] == d.channels
            want = f"(B, {d.channels}, H, W)"
        else:
            ok = x.ndim == 3 and x.shape[2] == d.channels
            want = f"(B, T, {d.channels})"
        if not ok:
            raise ValueError(f"{owner}: batch[{m!r}] must be {want}, got {tuple(x.shape)}")
        tensors.append(x)
    ref = tensors[0]
    # Images share B, H, W (channels at dim 1); sequences share B, T (channels last).
    cat_dim = 1 if kind == "image" else 2
    for m, x in zip(members, tensors, strict=True):
        same = [i for i in range(ref.ndim) if i != cat_dim]
        if any(x.shape[i] != ref.shape[i] for i in same):
            dims = "B, H, W" if kind == "image" else "B, T"
            raise ValueError(
                f"{owner}: modalities {list(members)} must share {dims} to be concatenated; "
                f"{members[0]!r} is {tuple(ref.shape)}, {m!r} is {tuple(x.shape)}"
            )
    return tensors[0] if len(tensors) == 1 else torch.cat(tensors, dim=cat_dim)


def _check_pose(owner: str, pose: Tensor, batch_size: int) -> Tensor:
    if pose.shape != (batch_size, 3):
        raise ValueError(f"{owner}: head must return ({batch_size}, 3), got {tuple(pose.shape)}")
    return pose


SequenceEncoder = str | EncoderFactory | None  # a registered encoder name, or a factory


def sequence_encoder_factory(
    members: Sequence[str], sequence_encoder: SequenceEncoder = None, owner: str = "model"
) -> EncoderFactory:
    """The encoder factory of a sequence branch: ``sequence_encoder`` (a registered name such as
    ``"bilstm"``, or a factory; the config's ``+fusion.sequence_encoder``) if given, else the
    encoder its first modality's declaration names (``Modality.encoder``, ``cnn1d`` for imu)."""
    if sequence_encoder is not None:
        if isinstance(sequence_encoder, str):
            return partial(build_encoder, sequence_encoder)
        return sequence_encoder
    declared = _declaration(members[0]).encoder
    if declared is None:
        raise ValueError(
            f"{owner} holds sequence modalities {list(members)} whose declaration names no "
            "encoder; set Modality.encoder, +fusion.sequence_encoder=<name> or "
            "+fusion.branch_encoders.<branch>=..."
        )
    return partial(build_encoder, declared)


def _check_family(enc: nn.Module, kind: str, what: str) -> None:
    family = getattr(enc, "family", "cnn2d")
    if family not in ENCODER_FAMILIES[kind]:
        raise ValueError(
            f"{what} got a {family} encoder ({type(enc).__name__}); {kind} inputs take "
            f"{list(ENCODER_FAMILIES[kind])}"
        )


def build_branch_encoders(
    branches: Mapping[str, tuple[str, ...]],
    encoder: EncoderFactory,
    overrides: Mapping[str, EncoderFactory] | None,
    sequence_encoder: SequenceEncoder = None,
) -> nn.ModuleDict:
    """One encoder per branch: the override by branch name, else ``encoder`` for an image
    branch, else ``sequence_encoder`` or the sequence declaration's own encoder
    (:func:`sequence_encoder_factory`); its family must take the branch."""
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(branches))
    if unknown:
        raise ValueError(
            f"branch_encoders names {unknown} are not branches of this model; "
            f"branches are {list(branches)}"
        )
    out = nn.ModuleDict()
    for name, members in branches.items():
        kind = branch_kind(members, f"branch {name!r}")
        factory = overrides.get(name)
        if factory is None and kind == "sequence":
            factory = sequence_encoder_factory(members, sequence_encoder, f"branch {name!r}")
        enc = (factory or encoder)(in_channels=_channels(members))
        _check_family(enc, kind, f"branch {name!r} ({kind} modalities {list(members)})")
        out[name] = enc
    return out


class FusionStage(nn.Module):
    """Base of every fusion stage (the three here and any user's, docs/EXTENDING.md): built from
    ``branch_modalities`` (name -> modalities, e.g. :func:`group_branches`); a subclass builds
    its encoders (:func:`build_branch_encoders`) and head and implements ``forward(batch) ->
    PoseOutput`` with ``pose (B, 3)``. Shared attributes: ``modalities`` (registry order),
    ``branches`` (name -> channels), ``branch_modalities`` (name -> modalities), ``window = 1``
    (single frame pairs) and ``pair_rgb`` (whether a branch reads ``rgb_next``)."""

    window: int = 1
    pair_rgb: bool = False
    #: Width F of :meth:`features` (stages with one fused feature vector and one ``head``).
    in_features: int

    def __init__(self, branch_modalities: Mapping[str, tuple[str, ...]]) -> None:
        super().__init__()
        self.branch_modalities = dict(branch_modalities)
        self.modalities = tuple(
            m for m in MODALITIES if any(m in g for g in branch_modalities.values())
        )
        self.branches = {name: _channels(g) for name, g in self.branch_modalities.items()}
        nexts = {get_modality(m).next_name for m in self.modalities} - {None}
        self.pair_rgb = any(n in g for g in self.branch_modalities.values() for n in nexts)

    def features(self, batch: Mapping[str, Tensor]) -> Tensor:
        """The fused features ``(B, in_features)`` that ``head`` maps to the pose, for stages
        whose ``forward`` is ``head(features(batch))`` (early and intermediate fusion). A
        temporal model (models/temporal.py) runs these per pair and its own layers over a
        window before the head. Stages without one fused vector (late fusion) raise."""
        raise NotImplementedError(
            f"{type(self).__name__} has no single fused feature vector (each branch has its own "
            "estimator); use fusion=intermediate or fusion=early"
        )


class IntermediateFusion(FusionStage):
    """One encoder per branch, features concatenated -> head (the dissertation's model).

    Args:
        modalities: non-empty subset of the registered modalities (rgb, flow, depth, ...).
        encoder: factory ``encoder(in_channels=C) -> Encoder`` used for every branch ...
        branch_encoders: ... unless overridden here by branch name, e.g.
            ``{"rgb": resnet18_factory, "flow_depth": small_cnn_factory}``.
        head: factory ``head(in_features=F)``; F = sum of the branch encoders' ``out_features``
            (1024 for two ResNet18s).
        grouping: "paper" (rgb | flow+depth) or "per_modality" (rgb | flow | depth).
        sequence_encoder: the encoder of every sequence branch (imu), a registered name such
            as ``"bilstm"``; None: each declaration's (``cnn1d`` for imu).
    """

    #: The encoders side by side in threads of their own (models/parallel.py); the pipeline
    #: sets it from the config's ``branch_threads``.
    branch_threads: bool = False

    def __init__(
        self,
        modalities: Sequence[str],
        encoder: EncoderFactory,
        head: HeadFactory,
        grouping: str = "paper",
        branch_encoders: Mapping[str, EncoderFactory] | None = None,
        sequence_encoder: SequenceEncoder = None,
    ) -> None:
        super().__init__(group_branches(modalities, grouping))
        self.grouping = grouping
        self.encoders = build_branch_encoders(
            self.branch_modalities, encoder, branch_encoders, sequence_encoder
        )
        self.in_features = sum(enc.out_features for enc in self.encoders.values())
        self.head = head(in_features=self.in_features)

    def features(self, batch: Mapping[str, Tensor]) -> Tensor:
        owner = type(self).__name__
        inputs = [gather_modalities(batch, self.branch_modalities[n], owner) for n in self.encoders]
        if self.branch_threads and len(inputs) > 1:
            # models/parallel.py: the encoders side by side, forward and backward
            features = branch_features(list(self.encoders.values()), inputs)
        else:
            features = [enc(x) for enc, x in zip(self.encoders.values(), inputs, strict=True)]
        return torch.cat(features, dim=1)  # (B, F), each (B, F_k)

    def forward(self, batch: Mapping[str, Tensor]) -> PoseOutput:
        fused = self.features(batch)
        return PoseOutput(pose=_check_pose(type(self).__name__, self.head(fused), fused.shape[0]))


class EarlyFusion(FusionStage):
    """Raw inputs concatenated on channels (rgb 3 + flow 2 + depth 1) -> one encoder -> head.

    Sequence modalities (imu) have no channels to stack onto an image: each gets a sequence
    encoder of its own, and its features join the image encoder's before the head
    (``[imu]`` alone: one sequence encoder and the head).

    Args:
        modalities: image modalities, stacked on channels in registry order (rgb, flow, depth),
            and any sequence modalities.
        encoder: factory ``encoder(in_channels=C)``, C = total image channels (6 for all three).
        head: factory ``head(in_features=F)``, F = the image encoder's ``out_features`` plus
            each sequence encoder's.
        sequence_encoder: the encoder of every sequence modality, a registered name such as
            ``"bilstm"``; None: each declaration's (``cnn1d`` for imu).

    Attributes: ``inputs`` (the stacked image batch keys, empty without images), ``encoder``
    (their encoder, None without images), ``sequence_encoders`` (modality -> encoder).
    """

    def __init__(
        self,
        modalities: Sequence[str],
        encoder: EncoderFactory,
        head: HeadFactory,
        sequence_encoder: SequenceEncoder = None,
    ) -> None:
        mods = input_members(normalize_modalities(modalities))
        images = tuple(m for m in mods if _declaration(m).kind == "image")
        sequences = tuple(m for m in mods if _declaration(m).kind == "sequence")
        branches = {"_".join(images): images} if images else {}
        branches.update({m: (m,) for m in sequences})
        super().__init__(branches)
        self.inputs = images
        self.encoder = encoder(in_channels=_channels(images)) if images else None
        if self.encoder is not None:
            _check_family(self.encoder, "image", f"EarlyFusion's image encoder ({list(images)})")
        self.sequence_encoders = nn.ModuleDict()
        for m in sequences:
            factory = sequence_encoder_factory((m,), sequence_encoder, f"EarlyFusion[{m}]")
            enc = factory(in_channels=_channels((m,)))
            _check_family(enc, "sequence", f"EarlyFusion's {m!r} encoder")
            self.sequence_encoders[m] = enc
        self.in_features = (0 if self.encoder is None else self.encoder.out_features) + sum(
            enc.out_features for enc in self.sequence_encoders.values()
        )
        self.head = head(in_features=self.in_features)

    def features(self, batch: Mapping[str, Tensor]) -> Tensor:
        owner = type(self).__name__
        feats = []
        if self.encoder is not None:
            x = gather_modalities(batch, self.inputs, owner)  # (B, C, H, W)
            feats.append(self.encoder(x))  # (B, F_image)
        for m, enc in self.sequence_encoders.items():
            feats.append(enc(gather_modalities(batch, (m,), owner)))  # (B, T, C) -> (B, F_m)
        return feats[0] if len(feats) == 1 else torch.cat(feats, dim=1)  # (B, F)

    def forward(self, batch: Mapping[str, Tensor]) -> PoseOutput:
        fused = self.features(batch)
        return PoseOutput(pose=_check_pose(type(self).__name__, self.head(fused), fused.shape[0]))


class LateFusion(FusionStage):
    """One estimator (encoder + head) per branch; branch poses combined per DoF.

    Each branch k gives a pose ``p_k (B, 3)`` and, with ``combine="learned"``, confidence logits
    ``c_k (B, 3)`` from a linear layer on its features. The fused pose is
    ``sum_k softmax_k(c)_k * p_k`` per DoF, so the weighting depends on the input (e.g. flow can
    take over from RGB in the dark). The confidence layers start at zero, i.e. at the plain mean.
    ``combine="mean"`` averages the branch poses with fixed weights 1/K. A sequence branch
    (imu) is an estimator like the others (its sequence encoder and a head), so it joins the
    weighting and the auxiliary loss. ``sequence_encoder`` as for :class:`IntermediateFusion`.

    ``forward`` returns ``branch_poses`` (for the auxiliary loss, ``loss.late_fusion_loss``) and
    ``branch_weights (B, K, 3)``.
    """

    def __init__(
        self,
        modalities: Sequence[str],
        encoder: EncoderFactory,
        head: HeadFactory,
        grouping: str = "paper",
        branch_encoders: Mapping[str, EncoderFactory] | None = None,
        combine: str = "learned",
        sequence_encoder: SequenceEncoder = None,
    ) -> None:
        super().__init__(group_branches(modalities, grouping))
        if combine not in ("learned", "mean"):
            raise ValueError(f"combine must be 'learned' or 'mean', got {combine!r}")
        self.grouping = grouping
        self.combine = combine
        self.encoders = build_branch_encoders(
            self.branch_modalities, encoder, branch_encoders, sequence_encoder
        )
        self.heads = nn.ModuleDict(
            {name: head(in_features=enc.out_features) for name, enc in self.encoders.items()}
        )
        self.confidences: nn.ModuleDict | None = None
        # With one branch a softmax weight is always 1: confidence layers would never learn.
        if combine == "learned" and len(self.encoders) > 1:
            self.confidences = nn.ModuleDict()
            for name, enc in self.encoders.items():
                layer = nn.Linear(enc.out_features, 3)
                nn.init.zeros_(layer.weight)
                nn.init.zeros_(layer.bias)
                self.confidences[name] = layer

    def forward(self, batch: Mapping[str, Tensor]) -> PoseOutput:
        owner = type(self).__name__
        poses: dict[str, Tensor] = {}
        logits = []
        for name, enc in self.encoders.items():
            feats = enc(gather_modalities(batch, self.branch_modalities[name], owner))  # (B, F_k)
            poses[name] = _check_pose(f"{owner}[{name}]", self.heads[name](feats), feats.shape[0])
            if self.confidences is not None:
                logits.append(self.confidences[name](feats))  # (B, 3)
        stacked = torch.stack(list(poses.values()), dim=1)  # (B, K, 3)
        if self.confidences is not None:
            weights = torch.softmax(torch.stack(logits, dim=1), dim=1)  # (B, K, 3)
        else:
            weights = torch.full_like(stacked, 1.0 / stacked.shape[1])
        pose = (weights * stacked).sum(dim=1)  # (B, 3)
        return PoseOutput(pose=pose, branch_poses=poses, branch_weights=weights)
