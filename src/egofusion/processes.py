"""Worker processes that die with their parent, even when it is killed with ``kill -9``.

``PR_SET_PDEATHSIG`` (Linux) has the kernel SIGKILL the worker when its parent dies; a daemon
thread polling ``os.getppid()`` covers other systems and the race where the parent died before
the call. Call :func:`die_with_parent` first thing in a pool's initializer.
"""

from __future__ import annotations

import os
import sys
import threading
import time

__all__ = ["die_with_parent"]


def die_with_parent(parent_pid: int, poll_s: float = 0.5) -> None:
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watchdog").start()
