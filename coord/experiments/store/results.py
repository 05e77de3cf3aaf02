"""SQLite results store: one row per (experiment, episode key), committed at once.

An episode's `key` is its content key (`episodes.episode_key`: resolved settings, seed, record
format). A row also holds the experiment's name, the paper table it belongs to (`table_id`),
the experiment's overrides (`params`), the resolved settings (JSON, stored once per distinct
value in `settings` and referenced by its hash), the run index and seed,
the record (outcome "failed" or "timeout" with an `error` when the episode gave no result),
package versions and the git revision. The same episode in two experiments is two rows with
one key (run once, stored for both). Only the driver of a sweep writes; writes wait for a busy
database (`BUSY_TIMEOUT_S` per attempt, retried up to `BUSY_GIVE_UP_S`). Before running an
episode a sweep claims its key (`claims`), so two sweeps on one database share the work.

A database of the legacy format (rows keyed by experiment name and params) is refused with the
command that migrates it (`coord migrate`).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import sqlite3
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, TypeVar

from coord.errors import CoordError
from coord.experiments.store.locking import (
    BUSY_GIVE_UP_S,
    BUSY_TIMEOUT_S,
    busy,
    cannot_write,
    immediate,
    stale_claim,
)
from coord.experiments.store.rows import (
    CLAIMS,
    COLUMNS,
    INDEX,
    JSON_COLS,
    SCHEMA,
    SETTINGS,
    TABLE,
    Row,
    canonical_params,
    expected_tables,
    git_revision,
    is_legacy,
    package_versions,
    table_info,
)

if TYPE_CHECKING:
    from typing_extensions import Self

T = TypeVar("T")


class ResultStore:
    """Episode results in an SQLite file (WAL mode); usable as a context manager.

    `create=False` refuses a missing file (for readers); `writable=True` checks at once that
    rows can be written (a sweep then fails before running any episode)."""

    def __init__(self, path: str | Path, *, create: bool = True, writable: bool = False) -> None:
        self.path = Path(path)
        if not create and not self.path.is_file():
            raise CoordError("no such results database (run coord sweep first)",
                             file=str(self.path))
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CoordError(f"cannot create directory: {exc}", file=str(self.path)) from exc
        self._versions_json = json.dumps(package_versions(), sort_keys=True)
        self._git_rev = git_revision()
        self.owner = f"{socket.gethostname()}:{os.getpid()}:{time.time():.6f}"
        try:
            self._conn = sqlite3.connect(str(self.path), timeout=BUSY_TIMEOUT_S)
        except sqlite3.Error as exc:
            raise CoordError(f"cannot open results database: {exc}", file=str(self.path)) from exc
        try:
            try:
                self._init_schema()
            except sqlite3.OperationalError as exc:
                if create or writable or not cannot_write(exc):
                    raise
                self._open_read_only()  # a reader of a store in a read-only place
            if writable:
                self.check_writable()
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise CoordError(f"not a usable SQLite results database: {exc}",
                             file=str(self.path)) from exc
        except CoordError:
            self._conn.close()
            raise

    def _open_read_only(self) -> None:
        """Reopen the file read-only: as it is if SQLite can (``mode=ro``), else as an
        immutable file (a read-only folder holds no ``-shm``; no one can write there)."""
        self._conn.close()
        for query in ("mode=ro", "mode=ro&immutable=1"):
            self._conn = sqlite3.connect(f"file:{self.path}?{query}", uri=True,
                                         timeout=BUSY_TIMEOUT_S)
            try:
                self._check_schema()
                return
            except sqlite3.OperationalError as exc:
                self._conn.close()
                if not cannot_write(exc) or query.endswith("immutable=1"):
                    raise

    def _init_schema(self) -> None:
        conn = self._conn
        if not table_info(conn, TABLE):
            def create() -> None:
                # one write transaction: sqlite3 commits each DDL statement on its own
                # otherwise, and a concurrent opener would see part of the schema
                with immediate(conn):
                    for ddl in (SCHEMA, CLAIMS, SETTINGS, INDEX):
                        conn.execute(ddl)
                    conn.commit()
            self._retry(create)
        self._check_schema()
        # WAL only once the file is known to be ours: a foreign file is left as it was
        self._retry(lambda: conn.execute("PRAGMA journal_mode=WAL"))

    def _check_schema(self) -> None:
        conn = self._conn
        if is_legacy(conn):
            raise CoordError("holds episodes in the legacy format (keyed by experiment name); "
                             f"migrate it first: coord migrate {self.path} EXPERIMENT.toml ...",
                             file=str(self.path))
        if ([table_info(conn, t) for t in (TABLE, "claims", "settings")]
                != expected_tables(SCHEMA, CLAIMS, SETTINGS)):
            raise CoordError(f"table {TABLE!r} has a different schema than this version of "
                             "coord expects; use a new database file", file=str(self.path))

    def _retry(self, fn: Callable[[], T]) -> T:
        """Run a write, waiting out a busy database (never a lost result)."""
        start = time.monotonic()
        while True:
            try:
                return fn()
            except sqlite3.OperationalError as exc:
                if not busy(exc):
                    raise CoordError(f"cannot write the results database: {exc}",
                                     file=str(self.path)) from exc
                if time.monotonic() - start > BUSY_GIVE_UP_S:
                    raise CoordError(f"the results database stayed locked for "
                                     f"{BUSY_GIVE_UP_S:g} s", file=str(self.path)) from exc
                time.sleep(0.1)

    def check_writable(self) -> None:
        """Write (and roll back) a claim: a read-only database fails here, before any episode."""
        def probe() -> None:
            with immediate(self._conn):  # never committed
                self._conn.execute("INSERT OR REPLACE INTO claims VALUES ('?', '?', '?', 0, 0)")
        try:
            self._retry(probe)
        except CoordError as err:
            raise CoordError(f"results database is not writable ({err.problem})",
                             file=str(self.path)) from None

    @property
    def git_rev(self) -> str | None:
        """The code revision recorded with every row (None outside a git checkout)."""
        return self._git_rev

    def index(self) -> dict[str, set[str]]:
        """Every stored key and the experiments it is stored for."""
        out: dict[str, set[str]] = {}
        for key, exp in self._conn.execute(f"SELECT key, experiment FROM {TABLE}"):
            out.setdefault(key, set()).add(exp)
        return out

    def put(self, experiment: str, table_id: str, key: str, method: str,
            params: dict[str, Any], settings: dict[str, Any], run: int, seed: int,
            record: dict[str, Any], *, created_at: str | None = None,
            versions: dict[str, Any] | None = None, git_rev: str | None = None) -> bool:
        """Insert one episode, drop its claim, commit; False (row unchanged) if it exists."""
        vjson = self._versions_json if versions is None else json.dumps(versions, sort_keys=True)
        row = Row(experiment, table_id, key, method, params, settings, run, seed, record,
                  created_at, vjson, git_rev or self._git_rev)

        def write() -> int:
            with self._conn:
                inserted = row.insert(self._conn)
                self._conn.execute("DELETE FROM claims WHERE key = ?", (key,))
            return inserted
        return self._retry(write) == 1

    def link(self, experiment: str, table_id: str, key: str, params: dict[str, Any],
             run: int) -> bool:
        """Store an episode already stored for another experiment for `experiment` too."""
        cols = [c for c in COLUMNS if c not in ("experiment", "table_id", "params", "run")]
        sql = (f"INSERT OR IGNORE INTO {TABLE} (experiment, table_id, params, run, "
               f"{', '.join(cols)}) SELECT ?, ?, ?, ?, {', '.join(cols)} FROM {TABLE} "
               "WHERE key = ? LIMIT 1")

        def write() -> int:
            with self._conn:
                return self._conn.execute(
                    sql, (experiment, table_id, canonical_params(params), int(run), key)).rowcount
        return self._retry(write) == 1

    def claim(self, key: str, stale_after_s: float) -> str:
        """Claim `key` for this store's owner: "claimed"; "stored" if a row with this key
        exists by now; "elsewhere" if a live sweep holds it. A claim is stale when its process
        is gone (same host) or older than `stale_after_s`."""
        host, pid = socket.gethostname(), os.getpid()

        def write() -> str:
            conn = self._conn
            with immediate(conn):  # check and claim in one write transaction
                if conn.execute(f"SELECT 1 FROM {TABLE} WHERE key = ? LIMIT 1",
                                (key,)).fetchone():
                    return "stored"
                row = conn.execute("SELECT owner, host, pid, claimed_at FROM claims "
                                   "WHERE key = ?", (key,)).fetchone()
                if row is not None and row[0] != self.owner and not stale_claim(row,
                                                                              stale_after_s):
                    return "elsewhere"
                conn.execute("INSERT OR REPLACE INTO claims VALUES (?, ?, ?, ?, ?)",
                             (key, self.owner, host, pid, time.time()))
                conn.commit()
                return "claimed"
        return self._retry(write)

    def release_claims(self) -> None:
        """Drop this owner's claims (episodes it did not finish)."""
        def write() -> None:
            with self._conn:
                self._conn.execute("DELETE FROM claims WHERE owner = ?", (self.owner,))
        with contextlib.suppress(CoordError):  # stale claims: taken over by the next sweep
            self._retry(write)

    def delete(self, experiment: str, keys: Iterable[str]) -> int:
        """Delete the rows of these keys for `experiment` (to run them again)."""
        keys = list(keys)

        def write() -> int:
            with self._conn:
                return sum(self._conn.execute(f"DELETE FROM {TABLE} WHERE experiment = ? AND "
                                              "key = ?", (experiment, k)).rowcount for k in keys)
        return self._retry(write)

    def records(self, experiment: str | None = None, method: str | None = None, *,
                table: str | None = None) -> list[dict[str, Any]]:
        """Rows as dicts (JSON columns decoded), ordered by experiment, method, params, run."""
        where, args = [], []
        for col, val in (("experiment", experiment), ("method", method), ("table_id", table)):
            if val is not None:
                where.append(f"{col} = ?")
                args.append(val)
        cols = ", ".join(f"e.{c}" if c != "settings" else "s.json AS settings" for c in COLUMNS)
        sql = f"SELECT {cols} FROM {TABLE} e JOIN settings s ON s.id = e.settings"
        if where:
            sql += " WHERE " + " AND ".join(f"e.{w}" for w in where)
        sql += " ORDER BY e.experiment, e.method, e.params, e.run, e.key"
        cur = self._conn.execute(sql, args)
        names = [d[0] for d in cur.description]
        out = []
        for row in cur.fetchall():
            item = dict(zip(names, row))
            for col in JSON_COLS:
                if item[col] is not None:
                    item[col] = json.loads(item[col])
            out.append(item)
        return out

    def experiments(self) -> list[str]:
        """Names of the experiments with at least one stored episode, sorted."""
        rows = self._conn.execute(f"SELECT DISTINCT experiment FROM {TABLE} ORDER BY experiment")
        return [r[0] for r in rows]

    def tables(self) -> list[str]:
        """The paper tables with at least one stored episode, sorted."""
        rows = self._conn.execute(f"SELECT DISTINCT table_id FROM {TABLE} ORDER BY table_id")
        return [r[0] for r in rows]

    def checkpoint(self) -> None:
        """Fold the write-ahead log into the database file (before copying or renaming it)."""
        self._retry(lambda: self._conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall())

    def close(self) -> None:
        """Close the connection (idempotent)."""
        self._conn.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
