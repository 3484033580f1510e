"""Optuna storages for the sweeper, safe when several sweep processes share one study.

``hydra.sweeper.storage`` takes:

- ``sqlite:///outputs/optuna.db``: one file; a relative path is taken from the original working
  directory. Good for one machine.
- ``postgresql+psycopg://USER@HOST:PORT/DB`` (any SQLAlchemy URL Optuna's RDBStorage accepts):
  a database server shared by workers on many machines. The driver is the optional extra
  ``pip install egofusion[postgres]``.
- ``journal:///abs/path/optuna.log`` or ``journal://relative/optuna.log``: Optuna's
  JournalStorage on an append-only file, for clusters with a shared file system but no database
  server.
- null: in memory, lost when the sweep ends.

Two things go wrong when sweeps start together on one study, and :class:`StudyLock` and
:func:`open_storage` prevent both:

1. Creating the schema races: on a fresh PostgreSQL database one process dies with
   ``UniqueViolation`` on ``pg_type_typname_nsp_index``, on a fresh SQLite file with
   ``UNIQUE constraint failed: alembic_version.version_num``. Creation runs under the lock and is
   retried with backoff on integrity errors (for clients that don't take the lock).
2. Counting the budget races: each sweep sees room for one more trial and both ask one. The
   sweeper counts and asks under the study lock: a transaction-level advisory lock on
   PostgreSQL, an ``fcntl.flock`` on ``<file>.sweep-lock`` next to the SQLite or journal file
   (not ``<file>.lock``: Optuna's journal takes that name for its own lock). flock holds on
   NFSv4 and Lustre, not on every network file system. Other databases get no lock: their sweeps
   may overshoot ``n_trials`` by up to one batch per extra worker.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import logging
import random
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import optuna
from optuna.storages import BaseStorage

log = logging.getLogger(__name__)

SQLITE = "sqlite:///"
JOURNAL = "journal://"
_T = TypeVar("_T")

__all__ = ["StudyLock", "open_storage", "resolve_storage_url", "retry_integrity"]


def _journal_path(url: str) -> Path:
    return Path(url[len(JOURNAL) :])


def _sqlite_path(url: str) -> Path | None:
    path = url[len(SQLITE) :].partition("?")[0]
    return None if path in ("", ":memory:") else Path(path)


def _is_postgres(url: str) -> bool:
    return url.split(":", 1)[0].split("+", 1)[0] in ("postgresql", "postgres")


def resolve_storage_url(storage: str | None, base_dir: str | Path) -> str | None:
    """Relative SQLite and journal paths taken from ``base_dir`` (folder created); others as given."""
    if storage is None:
        return None
    if storage.startswith(JOURNAL):
        path = _journal_path(storage)
        if not str(path):
            raise ValueError(
                f"hydra.sweeper.storage={storage!r}: expected journal:///abs/path/optuna.log "
                "or journal://relative/path/optuna.log"
            )
        path = path if path.is_absolute() else Path(base_dir) / path
        path.parent.mkdir(parents=True, exist_ok=True)
        return f"{JOURNAL}{path}"
    if not storage.startswith(SQLITE):
        return storage
    path, sep, query = storage[len(SQLITE) :].partition("?")
    if path in ("", ":memory:"):
        return storage
    db = Path(path) if Path(path).is_absolute() else Path(base_dir) / path
    db.parent.mkdir(parents=True, exist_ok=True)
    return f"{SQLITE}{db}{sep}{query}"


def _integrity_errors() -> tuple[type[BaseException], ...]:
    import sqlalchemy.exc

    errors: list[type[BaseException]] = [
        sqlalchemy.exc.IntegrityError,
        optuna.exceptions.StorageInternalError,
    ]
    with contextlib.suppress(ImportError):
        import psycopg.errors

        errors.append(psycopg.errors.UniqueViolation)
    import sqlite3

    errors.append(sqlite3.IntegrityError)
    return tuple(errors)


def retry_integrity(make: Callable[[], _T], what: str, attempts: int = 6) -> _T:
    """``make()``, retried with jittered exponential backoff while another process creates the
    same rows (an integrity error); the last error is raised with ``what`` named."""
    errors = _integrity_errors()
    for attempt in range(attempts):
        try:
            return make()
        except errors as err:
            if attempt == attempts - 1:
                raise RuntimeError(
                    f"{what}: still failing after {attempts} attempts ({type(err).__name__}: {err})"
                ) from err
            delay = 0.1 * 2**attempt * (1 + random.random())
            log.info(
                f"{what}: {type(err).__name__} (another worker creating it?); retry in "
                f"{delay:.2f} s"
            )
            time.sleep(delay)
    raise AssertionError("unreachable")


class StudyLock:
    """A lock shared by every sweep process of one storage, re-entrant within a process.

    ``with lock:`` holds it. Keys separate independent critical sections (schema creation, one
    study's budget); file locks are per storage file, so all keys of a file share one lock.
    """

    def __init__(self, url: str | None, key: str) -> None:
        self.url = url
        self.key = key
        self._local = threading.RLock()
        self._depth = 0
        self._release: Callable[[], None] | None = None
        self._engine: Any = None
        if url is None:
            self.kind = "process"
        elif url.startswith(JOURNAL):
            self.kind, self._file = "file", Path(f"{_journal_path(url)}.sweep-lock")
        elif url.startswith(SQLITE) and _sqlite_path(url) is not None:
            self.kind, self._file = "file", Path(f"{_sqlite_path(url)}.sweep-lock")
        elif _is_postgres(url):
            self.kind = "postgres"
        else:
            self.kind = "process"
            log.warning(
                f"No cross-process lock for storage {url.split('://')[0]}://: sweeps sharing "
                "this study may run up to one batch more than n_trials each."
            )

    def __enter__(self) -> StudyLock:
        self._local.acquire()
        if self._depth == 0:
            try:
                self._release = self._acquire()
            except BaseException:
                self._local.release()
                raise
        self._depth += 1
        return self

    def __exit__(self, *exc: object) -> None:
        self._depth -= 1
        try:
            if self._depth == 0 and self._release is not None:
                release, self._release = self._release, None
                release()
        finally:
            self._local.release()

    def _acquire(self) -> Callable[[], None] | None:
        if self.kind == "file":
            self._file.parent.mkdir(parents=True, exist_ok=True)
            handle = open(self._file, "a+b")  # noqa: SIM115 - closed by the release below
            fcntl.flock(handle, fcntl.LOCK_EX)

            def release() -> None:
                fcntl.flock(handle, fcntl.LOCK_UN)
                handle.close()

            return release
        if self.kind == "postgres":
            import sqlalchemy

            if self._engine is None:
                self._engine = sqlalchemy.create_engine(
                    self.url, poolclass=sqlalchemy.pool.NullPool
                )
            # A transaction-level advisory lock: released at commit, and by the server if this
            # process dies holding it.
            digest = hashlib.sha256(f"egofusion-optuna:{self.key}".encode()).digest()
            lock_id = int.from_bytes(digest[:8], "big", signed=True)
            conn = self._engine.connect()
            txn = conn.begin()
            try:
                conn.execute(sqlalchemy.text("SELECT pg_advisory_xact_lock(:k)"), {"k": lock_id})
            except BaseException:
                txn.rollback()
                conn.close()
                raise

            def release() -> None:
                try:
                    txn.commit()
                finally:
                    conn.close()

            return release
        return None


def open_storage(url: str | None) -> BaseStorage:
    """The Optuna storage for a resolved ``hydra.sweeper.storage`` URL, created race-free."""
    if url is None:
        return optuna.storages.InMemoryStorage()
    if url.startswith(JOURNAL):
        return _journal_storage(_journal_path(url))
    kwargs: dict[str, Any] = {}
    if url.startswith(SQLITE):
        # Several writers on one file: wait for the write lock rather than fail at 5 s.
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 60}}
    try:
        with StudyLock(url, "schema"):
            return retry_integrity(
                lambda: optuna.storages.RDBStorage(url, **kwargs),
                f"creating the Optuna tables in {_redact(url)}",
            )
    except ModuleNotFoundError as err:
        extra = " (pip install 'egofusion[postgres]')" if _is_postgres(url) else ""
        raise ModuleNotFoundError(
            f"hydra.sweeper.storage={_redact(url)} needs the database driver {err.name!r}{extra}"
        ) from err


def _journal_storage(path: Path) -> BaseStorage:
    storages = optuna.storages
    journal = getattr(storages, "journal", None)
    if journal is not None and hasattr(journal, "JournalFileBackend"):  # optuna >= 4.0
        backend = journal.JournalFileBackend(str(path))
    else:  # optuna 3.x
        backend = storages.JournalFileStorage(str(path))
    return storages.JournalStorage(backend)


def _redact(url: str) -> str:
    """The URL without a password, for messages."""
    scheme, sep, rest = url.partition("://")
    creds, at, host = rest.rpartition("@")
    if not at or ":" not in creds:
        return url
    return f"{scheme}{sep}{creds.split(':', 1)[0]}:***@{host}"
