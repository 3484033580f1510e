"""The threads of one cache build: flow thread count, a flow object per thread, OpenCV's pool."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from concurrent.futures import Future

import numpy as np

from egofusion.data.frames import PrepConfig, make_flow
from egofusion.hardware import available_cores

__all__ = [
    "OPENCV_FLOW_WORKERS",
    "default_flow_workers",
    "PerThreadFlow",
    "InlineExecutor",
    "opencv_threads",
]

# OpenCV flow (DIS, Farneback) runs this many pairs at once, each on one OpenCV thread with its
# own flow object, instead of one pair on every OpenCV thread: the reader threads then share the
# cores with single-threaded flows rather than oversubscribing a spinning OpenCV pool
# (benchmarks/bench_prep_stages.py). RAFT keeps one worker (torch threads itself).
OPENCV_FLOW_WORKERS = 2


def default_flow_workers(config: PrepConfig) -> int:
    """Flow threads of one build: OpenCV methods one per core (up to
    :data:`OPENCV_FLOW_WORKERS`), RAFT one."""
    if config.flow_method not in ("dis", "farneback"):
        return 1
    return max(1, min(OPENCV_FLOW_WORKERS, available_cores()))


class PerThreadFlow:
    """A flow callable that keeps one flow object per thread (OpenCV's DIS object is not
    safe to share between threads that run at once)."""

    def __init__(self, config: PrepConfig) -> None:
        self.config = config
        self._local = threading.local()

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        fn = getattr(self._local, "fn", None)
        if fn is None:
            fn = self._local.fn = make_flow(self.config)
        return fn(a, b)


class InlineExecutor:
    """An executor that runs each task in the submitting thread (``flow_workers=0``)."""

    def __enter__(self) -> InlineExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def submit(self, fn, *args) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args))
        except BaseException as err:
            future.set_exception(err)
        return future


@contextlib.contextmanager
def opencv_threads(n: int | None) -> Iterator[None]:
    """``cv2.setNumThreads(n)`` for the block (process-wide), restored after; None: unchanged."""
    if n is None:
        yield
        return
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)
