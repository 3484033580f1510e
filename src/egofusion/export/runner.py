"""The deployment runner: raw KITTI frames -> exported model -> KITTI-format poses.

Where it sits: after export (export.py). It reads a sequence in the KITTI layout, computes each
frame pair's inputs with the preprocessing cache's own per-frame steps (data/frames.py: optical
flow on the full frame then cropped, LiDAR projected straight into the Eigen crop, flow and
depth rounded to float16 as the cache stores them), runs the exported graph, which normalises and
rescales internally (export.py), and chains the relative poses into a trajectory
(geometry.integrate_targets) written with kitti.write_poses.

Engines (:func:`load_engine`): ``onnxruntime`` and ``openvino`` run ``.onnx`` files,
``torchscript`` runs ``.pt`` files. OpenVINO's ``precision="bf16"`` uses the AMX/AVX-512 bf16
units where the CPU has them; an INT8 model is an ``.onnx`` file with QDQ nodes
(quantize.py), run by either ONNX engine. ``backend="auto"`` takes OpenVINO for ``.onnx``
(faster here, see benchmarks/bench_engine.py) and TorchScript for ``.pt``.

Stages overlap across frames in :func:`predict_sequence` (``overlap=True``): a worker thread
reads frame t+2 and computes flow and depth of pair t+1 while the engine runs pair t.
OpenCV, ONNX Runtime and OpenVINO release the GIL, so both stages progress at once.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from egofusion.export.meta import EngineMeta
from egofusion.hardware import available_cores

__all__ = [
    "BACKENDS",
    "Engine",
    "load_engine",
    "FramePreprocessor",
    "SequenceResult",
    "predict_sequence",
    "overlapped",
    "relative_error",
]

BACKENDS = ("onnxruntime", "openvino", "torchscript")
PRECISIONS = ("fp32", "bf16")

PathLike = str | os.PathLike
Feeds = dict[str, np.ndarray]


# --------------------------------------------------------------------------- engines


class Engine:
    """An exported model ready to run: ``engine(feeds) -> (B, 3)`` float32 poses.

    ``feeds`` maps each of ``meta.feed_names`` to its ``(B, C, h, w)`` array (rgb uint8, flow
    and depth float32). Attributes: ``meta`` (the input contract), ``backend``, ``precision``.
    """

    backend: str = ""

    def __init__(self, meta: EngineMeta, precision: str, path: Path) -> None:
        self.meta = meta
        self.precision = precision
        self.path = path

    def __call__(self, feeds: Mapping[str, np.ndarray]) -> np.ndarray:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.path)!r}, precision={self.precision!r})"


class OnnxRuntimeEngine(Engine):
    backend = "onnxruntime"

    def __init__(
        self, path: Path, meta: EngineMeta, threads: int, precision: str, spin: bool = True
    ) -> None:
        """``spin=False``: the pool threads sleep between runs and parallel regions instead of
        spin-waiting (``session.intra_op.allow_spinning``), leaving the cycles to other work."""
        import onnxruntime as ort

        if precision != "fp32":
            raise ValueError(
                "onnxruntime's CPU provider runs fp32 and QDQ int8 graphs only; use "
                "backend=openvino for precision=bf16"
            )
        super().__init__(meta, precision, path)
        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.add_session_config_entry("session.intra_op.allow_spinning", "1" if spin else "0")
        self._session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        self._names = [i.name for i in self._session.get_inputs()]

    def __call__(self, feeds: Mapping[str, np.ndarray]) -> np.ndarray:
        return self._session.run(None, {n: feeds[n] for n in self._names})[0]


class OpenVinoEngine(Engine):
    backend = "openvino"

    def __init__(self, path: Path, meta: EngineMeta, threads: int, precision: str) -> None:
        import openvino as ov

        super().__init__(meta, precision, path)
        core = ov.Core()
        model = core.read_model(str(path))
        # Static shapes let the CPU plugin pick its fastest kernels; batch stays 1 here.
        h, w = meta.crop_hw
        model.reshape(
            {
                inp.get_any_name(): [1, int(inp.get_partial_shape()[1].get_length()), h, w]
                for inp in model.inputs
            }
        )
        # f32 is asked for explicitly: on AMX CPUs OpenVINO otherwise defaults to bf16.
        config = {
            "INFERENCE_NUM_THREADS": int(threads),
            "INFERENCE_PRECISION_HINT": "bf16" if precision == "bf16" else "f32",
            "PERFORMANCE_HINT": "LATENCY",
        }
        self._compiled = core.compile_model(model, "CPU", config)
        self._request = self._compiled.create_infer_request()
        self._out = self._compiled.output(0)
        self._names = [i.get_any_name() for i in self._compiled.inputs]

    def __call__(self, feeds: Mapping[str, np.ndarray]) -> np.ndarray:
        batch = next(iter(feeds.values())).shape[0]
        if batch == 1:
            return np.array(self._request.infer({n: feeds[n] for n in self._names})[self._out])
        # Compiled for batch 1: run a larger batch frame by frame.
        return np.concatenate(
            [self({n: feeds[n][b : b + 1] for n in self._names}) for b in range(batch)]
        )


class TorchScriptEngine(Engine):
    backend = "torchscript"

    def __init__(self, path: Path, meta: EngineMeta, threads: int, precision: str) -> None:
        import torch

        if precision != "fp32":
            raise ValueError("the TorchScript engine runs fp32; use backend=openvino for bf16")
        super().__init__(meta, precision, path)
        self._torch = torch
        self._module = torch.jit.load(str(path), map_location="cpu").eval()

    def __call__(self, feeds: Mapping[str, np.ndarray]) -> np.ndarray:
        torch = self._torch
        inputs = [torch.from_numpy(np.ascontiguousarray(feeds[m])) for m in self.meta.feed_names]
        with torch.inference_mode():
            return self._module(*inputs).numpy()


def load_engine(
    path: PathLike, backend: str = "auto", threads: int | None = None, precision: str = "fp32"
) -> Engine:
    """Open an exported model (``.onnx`` or TorchScript ``.pt``) with the given engine.

    ``threads`` defaults to the cores this process may use. ``precision`` is "fp32" or
    "bf16" (OpenVINO only); INT8 is a property of the file (quantize.py).
    """
    from egofusion.export.export import read_onnx_meta, read_torchscript_meta

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"model={path} does not exist; write it with egofusion-export")
    if precision not in PRECISIONS:
        raise ValueError(f"precision={precision!r}: expected one of {PRECISIONS}")
    is_onnx = path.suffix == ".onnx"
    if backend == "auto":
        backend = "openvino" if is_onnx else "torchscript"
    if backend not in BACKENDS:
        raise ValueError(f"backend={backend!r}: expected 'auto' or one of {BACKENDS}")
    if (backend == "torchscript") == is_onnx:
        raise ValueError(
            f"backend={backend} cannot run {path.name}: onnxruntime/openvino run .onnx files, "
            "torchscript runs .pt files"
        )
    threads = int(threads or available_cores())
    if backend == "torchscript":
        return TorchScriptEngine(path, read_torchscript_meta(path), threads, precision)
    meta = read_onnx_meta(path)
    if backend == "onnxruntime":
        return OnnxRuntimeEngine(path, meta, threads, precision)
    return OpenVinoEngine(path, meta, threads, precision)


def relative_error(pred: np.ndarray, ref: np.ndarray) -> float:
    """Parity measure: max over DoFs of ``max|pred - ref| / max|ref|`` over the frames."""
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 3)
    ref = np.asarray(ref, dtype=np.float64).reshape(-1, 3)
    scale = np.maximum(np.abs(ref).max(axis=0), 1e-12)
    return float((np.abs(pred - ref).max(axis=0) / scale).max())


# --------------------------------------------------------------------------- preprocessing


class FramePreprocessor:
    """Per-frame inputs of one sequence, computed by the one per-frame pipeline.

    The steps of :mod:`egofusion.data.frames` (decode and resample, depth projection into the
    crop, flow on the full resampled frame then cropped, the float16 cast) are the ones the
    preprocessing cache calls; here they run one frame at a time, so the inputs are
    bit-identical to the cached ones the network was trained and tested on. Frames of another
    resolution are resampled so that the crop has the model's size (``PrepConfig.target_size``).

    Args:
        sequence: an open :class:`~egofusion.data.kitti.KittiSequence`.
        meta: the model's input contract (modalities, flow method and preset, min depth).
    """

    def __init__(self, sequence: Any, meta: EngineMeta) -> None:
        from dataclasses import replace

        from egofusion.data import frames

        self.sequence = sequence
        self.meta = meta
        self.modalities = tuple(meta.modalities)
        self.pair_rgb = bool(meta.pair_rgb)  # the RGB-only arm: frame t+1's crop as rgb_next
        h, w = meta.crop_hw
        config = replace(
            meta.prep_config(), flow="flow" in self.modalities, depth="depth" in self.modalities
        )
        plan = frames.resample_plan_for(sequence, config)
        if tuple(plan.crop_box[2:]) != (h, w):
            config = replace(config, target_size=(w, h))
            plan = frames.resample_plan_for(sequence, config)
        if "depth" in self.modalities and not sequence.has_velodyne:
            raise ValueError(
                f"sequence {sequence.seq_id} ({sequence.path}) has no velodyne/ scans but the "
                "model reads depth"
            )
        self.config, self.plan = config, plan
        self.frames = frames.SequenceFrames(sequence, config, plan)
        self.flow_fn = frames.make_flow(config) if config.flow else None

    def __len__(self) -> int:
        return len(self.sequence)

    def image(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``i`` decoded and resampled: rgb crop ``(1, 3, h, w)`` uint8 and the flow
        input (the full resampled frame, grey for the OpenCV methods)."""
        rgb, flow_in = self.frames.image(i)
        return rgb[None], flow_in

    def depth(self, i: int) -> np.ndarray:
        """Scan ``i`` projected into the crop: ``(1, 1, h, w)`` float32 metres, 0 = no return
        (float16-rounded, as cached)."""
        di, _ = self.frames.depth(i)
        return di.astype(np.float32)[None, None]

    def read(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Frame ``i``: ``(rgb, flow input, depth or None)`` (see :meth:`image`, :meth:`depth`)."""
        rgb, flow_in = self.image(i)
        return rgb, flow_in, self.depth(i) if self.config.depth else None

    def flow(self, flow_in: np.ndarray, flow_in_next: np.ndarray) -> np.ndarray:
        """Flow t -> t+1 ``(1, 2, h, w)`` float32 pixels (stored as float16, as cached)."""
        fi, _ = self.frames.flow(self.flow_fn, flow_in, flow_in_next)
        return fi.astype(np.float32)[None]

    def inputs(self, frame: tuple, next_frame: tuple) -> Feeds:
        """The model's feeds for the pair t -> t+1 from ``read(t)`` and ``read(t + 1)``."""
        rgb, flow_in, depth = frame
        feeds: Feeds = {}
        if "rgb" in self.modalities:
            feeds["rgb"] = rgb
        if "flow" in self.modalities:
            feeds["flow"] = self.flow(flow_in, next_frame[1])
        if "depth" in self.modalities:
            feeds["depth"] = depth
        if self.pair_rgb:
            feeds["rgb_next"] = next_frame[0]
        return feeds

    def pair(self, t: int, pool: Any | None = None) -> Feeds:
        """The feeds of pair t -> t+1 from the files alone (2 images and 1 scan read).

        With a thread pool (``concurrent.futures.Executor``) both images are decoded and the
        scan projected concurrently, and the depth projection overlaps the flow; this is the
        lowest latency for one frame pair. Without, the steps run one after another.
        """
        if pool is None:
            return self.inputs(self.read(t), self.read(t + 1))
        first, second = pool.submit(self.image, t), pool.submit(self.image, t + 1)
        depth = pool.submit(self.depth, t) if self.config.depth else None
        (rgb, a), (rgb_next, b) = first.result(), second.result()
        feeds: Feeds = {}
        if "rgb" in self.modalities:
            feeds["rgb"] = rgb
        if self.pair_rgb:
            feeds["rgb_next"] = rgb_next
        if "flow" in self.modalities:
            feeds["flow"] = self.flow(a, b)
        if depth is not None:
            feeds["depth"] = depth.result()
        return feeds

    def pairs(self, stop: int | None = None) -> Iterator[tuple[int, Feeds]]:
        """``(t, feeds)`` for t = 0 .. N-2 (or ``stop - 1``), reading every frame once."""
        n = len(self) if stop is None else min(len(self), int(stop))
        frame = self.read(0)
        for t in range(n - 1):
            nxt = self.read(t + 1)
            yield t, self.inputs(frame, nxt)
            frame = nxt


# --------------------------------------------------------------------------- sequences


@dataclass
class SequenceResult:
    """Relative predictions ``(N-1, 3)``, the trajectory ``(N, 4, 4)`` and the timings."""

    sequence: str
    relative: np.ndarray
    poses: np.ndarray
    seconds: float
    model_ms: list[float] = field(default_factory=list)
    path: Path | None = None

    @property
    def fps(self) -> float:
        return len(self.relative) / self.seconds if self.seconds > 0 else float("nan")


_DONE = object()


def overlapped(pairs: Iterator[tuple[int, Feeds]], depth: int = 2) -> Iterator[Any]:
    """Run ``pairs`` in a worker thread, ``depth`` items ahead of the consumer."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for item in pairs:
                if stop.is_set():
                    return
                q.put(item)
            q.put(_DONE)
        except BaseException as err:  # surfaced in the consumer
            q.put(err)

    worker = threading.Thread(target=work, name="egofusion-prep", daemon=True)
    worker.start()
    try:
        while True:
            item = q.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while worker.is_alive():  # unblock a worker waiting on a full queue
            try:
                q.get_nowait()
            except queue.Empty:
                worker.join(timeout=0.05)


def predict_sequence(
    engine: Engine,
    root: PathLike,
    seq_id: str,
    out_dir: PathLike | None = None,
    overlap: bool = True,
    max_frames: int | None = None,
) -> SequenceResult:
    """Predict a sequence with ``engine``; writes ``<out_dir>/<seq>.txt`` (KITTI) if given.

    The first pose is the identity, as in KITTI's pose files. ``overlap`` runs the
    preprocessing of the next pair during the model call of the current one.
    """
    from egofusion.data.kitti import open_sequence, write_poses
    from egofusion.geometry import integrate_targets

    seq = open_sequence(root, seq_id, require_poses=False)
    prep = FramePreprocessor(seq, engine.meta)
    pairs = prep.pairs(max_frames)
    stream = overlapped(pairs) if overlap else pairs
    rel, model_ms = [], []
    t0 = time.perf_counter()
    for _, feeds in stream:
        t = time.perf_counter()
        rel.append(np.asarray(engine(feeds), dtype=np.float64).reshape(3))
        model_ms.append(1e3 * (time.perf_counter() - t))
    seconds = time.perf_counter() - t0
    relative = np.stack(rel)  # (N-1, 3)
    poses = integrate_targets(relative)
    path = None
    if out_dir is not None:
        path = write_poses(Path(out_dir) / f"{seq.seq_id}.txt", poses)
    return SequenceResult(seq.seq_id, relative, poses, seconds, model_ms, path)
