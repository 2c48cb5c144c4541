"""The two SQL databases a job store can live in: SQLite (one machine) and PostgreSQL.

``open_database(url_or_path)`` returns a ``Database``: short connections that run one
statement or one transaction, with ``?`` placeholders and ``{now}`` (the database's own
clock, UNIX seconds) in the SQL text, and the schema migrated to ``SCHEMA_VERSION``.

Connections are per thread and per process: the web server's threads, the heartbeat
thread and huey's forked job processes each open their own (a connection inherited
through ``fork()`` is never used). SQLite opens a fresh one a call, as before; PostgreSQL
keeps one a thread (a new one costs a few ms) and opens it again after an error.
"""

from __future__ import annotations

import os
import sqlite3
import threading
from collections.abc import Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any, Protocol

SCHEMA_VERSION = 2
# PostgreSQL connections a forked process inherited: never used, never closed (see _conn).
_INHERITED: list[Any] = []

# Version 1: jobs and worker heartbeats (issue 4). Version 2: a job split into segments.
# Each step runs once, in one transaction, in order; {real} is each engine's double.
MIGRATIONS: tuple[tuple[int, tuple[str, ...]], ...] = (
    (1, (
        """CREATE TABLE IF NOT EXISTS jobs (
            id            TEXT PRIMARY KEY,
            status        TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
            created_at    {real} NOT NULL,
            started_at    {real},
            finished_at   {real},
            heartbeat_at  {real},
            frames_done   INTEGER NOT NULL DEFAULT 0,
            frames_total  INTEGER,
            attempts      INTEGER NOT NULL DEFAULT 0,
            lease         TEXT,
            error         TEXT,
            input_json    TEXT NOT NULL,
            options_json  TEXT NOT NULL,
            summary_json  TEXT)""",
        "CREATE INDEX IF NOT EXISTS jobs_by_created ON jobs (created_at DESC)",
        "CREATE INDEX IF NOT EXISTS jobs_by_status ON jobs (status, heartbeat_at)",
        """CREATE TABLE IF NOT EXISTS workers (
            id          TEXT PRIMARY KEY,
            pid         INTEGER NOT NULL,
            host        TEXT NOT NULL,
            processes   INTEGER NOT NULL,
            started_at  {real} NOT NULL,
            seen_at     {real} NOT NULL)""",
    )),
    (2, (
        "ALTER TABLE jobs ADD COLUMN segments INTEGER NOT NULL DEFAULT 0",
        """CREATE TABLE segments (
            job_id        TEXT NOT NULL,
            idx           INTEGER NOT NULL,
            status        TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
            start_frame   INTEGER NOT NULL,
            end_frame     INTEGER,
            lease         TEXT,
            started_at    {real},
            heartbeat_at  {real},
            finished_at   {real},
            frames_done   INTEGER NOT NULL DEFAULT 0,
            attempts      INTEGER NOT NULL DEFAULT 0,
            error         TEXT,
            summary_json  TEXT,
            PRIMARY KEY (job_id, idx))""",
        "CREATE INDEX segments_by_status ON segments (status, heartbeat_at)",
    )),
)


class Database(Protocol):
    """What the job store needs from an engine."""

    engine: str

    def execute(self, sql: str, params: Sequence[Any] = ()) -> Cursor: ...

    def transaction(self) -> AbstractContextManager[None]: ...

    def close(self) -> None: ...


class Cursor(Protocol):
    rowcount: int

    def fetchone(self) -> Any: ...

    def fetchall(self) -> list[Any]: ...


class SqliteDatabase:
    """One SQLite file in WAL mode (the web process reads while a worker writes)."""

    engine = "sqlite"
    # the database's clock in UNIX seconds (ms precision)
    NOW = "((julianday('now') - 2440587.5) * 86400.0)"

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        with self._connect() as db:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("BEGIN IMMEDIATE")  # one migrator at a time
            try:
                version = db.execute("PRAGMA user_version").fetchone()[0]
                if version == 0 and _sqlite_has_jobs(db):
                    version = 1  # files of issue 4 that predate user_version
                for step, statements in MIGRATIONS:
                    if step > version:
                        for sql in statements:
                            db.execute(sql.format(real="REAL"))
                db.execute(f"PRAGMA user_version={max(version, SCHEMA_VERSION)}")
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise

    def schema_version(self) -> int:
        with self._connect() as db:
            return db.execute("PRAGMA user_version").fetchone()[0]

    def close(self) -> None:
        """Nothing is held between calls."""

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        # autocommit mode: each statement is its own transaction unless BEGIN is issued
        db = sqlite3.connect(self.path, timeout=15, isolation_level=None)
        db.row_factory = sqlite3.Row
        try:
            yield db
        finally:
            db.close()

    def execute(self, sql: str, params: Sequence[Any] = ()) -> _Result:
        held = getattr(self._local, "db", None)
        if held is not None:
            return _Result.of(held.execute(sql.replace("{now}", self.NOW), params))
        with self._connect() as db:
            return _Result.of(db.execute(sql.replace("{now}", self.NOW), params))

    @contextmanager
    def transaction(self) -> Iterator[None]:
        with self._connect() as db:
            db.execute("BEGIN IMMEDIATE")
            self._local.db = db
            try:
                yield
                db.execute("COMMIT")
            except BaseException:
                db.execute("ROLLBACK")
                raise
            finally:
                self._local.db = None


def _sqlite_has_jobs(db: sqlite3.Connection) -> bool:
    return db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'jobs'").fetchone() is not None


class _Result:
    """Rows and rowcount read at once, so no cursor outlives its connection."""

    def __init__(self, rows: list[Any], rowcount: int):
        self.rows, self.rowcount = rows, rowcount

    @classmethod
    def of(cls, cursor) -> _Result:
        rows = cursor.fetchall() if cursor.description else []
        return cls(rows, cursor.rowcount)

    def fetchone(self) -> Any:
        return self.rows[0] if self.rows else None

    def fetchall(self) -> list[Any]:
        return self.rows


class PostgresDatabase:
    """A PostgreSQL database reached by URL (psycopg 3, autocommit, one connection a thread)."""

    engine = "postgresql"
    NOW = "CAST(EXTRACT(EPOCH FROM clock_timestamp()) AS DOUBLE PRECISION)"
    # any constant: two processes migrating at once take turns on this advisory lock
    MIGRATION_LOCK = 7_411_001

    def __init__(self, url: str):
        import psycopg  # late: the SQLite default never needs it

        self._psycopg = psycopg
        self.url = url
        self._local = threading.local()
        with self.transaction():
            self.execute("SELECT pg_advisory_xact_lock(?)", (self.MIGRATION_LOCK,))
            self.execute("CREATE TABLE IF NOT EXISTS lane_schema (version INTEGER NOT NULL)")
            row = self.execute("SELECT version FROM lane_schema").fetchone()
            version = row["version"] if row else 0
            for step, statements in MIGRATIONS:
                if step > version:
                    for sql in statements:
                        self.execute(sql.format(real="DOUBLE PRECISION"))
            self.execute("DELETE FROM lane_schema")
            self.execute("INSERT INTO lane_schema (version) VALUES (?)", (max(version, SCHEMA_VERSION),))

    def schema_version(self) -> int:
        return self.execute("SELECT version FROM lane_schema").fetchone()["version"]

    def _conn(self):
        held = getattr(self._local, "conn", None)
        if held is not None and held[0] == os.getpid() and not held[1].closed:
            return held[1]
        if held is not None and held[0] != os.getpid():
            # inherited through fork(): the parent still talks on that socket, so the child
            # must never close it (libpq would say goodbye for the parent); keep it referenced
            _INHERITED.append(held[1])
        from psycopg.rows import dict_row

        conn = self._psycopg.connect(self.url, autocommit=True, row_factory=dict_row, connect_timeout=10)
        self._local.conn = (os.getpid(), conn)
        return conn

    def execute(self, sql: str, params: Sequence[Any] = ()) -> _Result:
        text = sql.replace("{now}", self.NOW).replace("?", "%s")
        conn = self._conn()
        try:
            return _Result.of(conn.execute(text, tuple(params)))
        except self._psycopg.OperationalError:
            # a dropped connection: the next call opens a new one
            if getattr(self._local, "tx", 0) == 0:
                conn.close()
            raise

    @contextmanager
    def transaction(self) -> Iterator[None]:
        conn = self._conn()
        self._local.tx = getattr(self._local, "tx", 0) + 1
        try:
            with conn.transaction():
                yield
        except self._psycopg.OperationalError:
            conn.close()
            raise
        finally:
            self._local.tx -= 1

    def close(self) -> None:
        """Close this thread's connection (a thread that ends calls it; the next call reopens)."""
        held = getattr(self._local, "conn", None)
        if held is not None and held[0] == os.getpid():
            held[1].close()
        self._local.conn = None


def open_database(where: str | os.PathLike) -> SqliteDatabase | PostgresDatabase:
    """Open (and migrate) a ``postgresql://`` URL, or an SQLite file at a path."""
    text = str(where)
    if text.startswith(("postgresql://", "postgres://")):
        return PostgresDatabase(text)
    if "://" in text:
        raise ValueError(f"DATABASE_URL must be empty (SQLite in the data dir) or postgresql://..., not {text!r}")
    return SqliteDatabase(text)
