"""SQLite results store: one row per episode, committed immediately (crash-safe resume).

A row's key is ``(experiment, method, params, run)`` where ``params`` is the canonical JSON
of the parameter dict (``canonical_params``).  ``put`` uses ``INSERT OR IGNORE``: putting an
existing key again leaves the first row untouched and returns False.
"""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import platform
import sqlite3
import subprocess
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np

from coord.errors import CoordError

if TYPE_CHECKING:
    from typing_extensions import Self

TABLE = "episodes"
SCHEMA = f"""CREATE TABLE IF NOT EXISTS {TABLE} (
    experiment TEXT NOT NULL,
    method TEXT NOT NULL,
    params TEXT NOT NULL,
    run INTEGER NOT NULL,
    seed INTEGER,
    outcome TEXT,
    robot_convergence REAL,
    t_conv_s REAL,
    dist_ratio REAL,
    tpi_s REAL,
    steps INTEGER,
    min_clearance_m REAL,
    record TEXT,
    versions TEXT,
    git_rev TEXT,
    created_at TEXT,
    PRIMARY KEY (experiment, method, params, run)
)"""
_COPIED = ("outcome", "robot_convergence", "t_conv_s", "dist_ratio", "tpi_s", "steps",
           "min_clearance_m")
_JSON_COLS = ("params", "record", "versions")
_PACKAGES = ("numpy", "scipy", "shapely", "python-fcl", "coord")
Key = tuple[str, str, str, int]


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serializable")


def _scalar(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


def canonical_params(params: dict[str, Any]) -> str:
    """Canonical JSON of a parameter dict: sorted keys, compact separators."""
    if not isinstance(params, dict):
        raise CoordError(f"params must be a table/dict, got {type(params).__name__}",
                         field="params")
    try:
        return json.dumps(params, sort_keys=True, separators=(",", ":"), default=_json_default)
    except (TypeError, ValueError) as exc:
        raise CoordError(f"params are not JSON serializable: {exc}", field="params") from exc


def package_versions() -> dict[str, str | None]:
    """Python and package versions (None for a package that is not installed)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    if out["coord"] is None:
        import coord

        out["coord"] = getattr(coord, "__version__", None)
    return out


def git_revision(directory: Path | None = None) -> str | None:
    """``git rev-parse HEAD`` in ``directory`` (default: this package's), with ``+dirty``
    appended when tracked code (``coord/``, ``solvers/``) differs from it; None on any failure."""
    cwd = directory or Path(__file__).resolve().parent
    try:
        res = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True,
                             text=True, timeout=10, check=False)
        rev = res.stdout.strip()
        if res.returncode != 0 or not rev:
            return None
        diff = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", ":/coord", ":/solvers"],
                              cwd=cwd, capture_output=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + "+dirty" if diff.returncode == 1 else rev


def _table_info(conn: sqlite3.Connection) -> list[tuple[Any, ...]]:
    return [tuple(r) for r in conn.execute(f"PRAGMA table_info({TABLE})").fetchall()]


def _expected_table_info() -> list[tuple[Any, ...]]:
    mem = sqlite3.connect(":memory:")
    try:
        mem.execute(SCHEMA)
        return _table_info(mem)
    finally:
        mem.close()


class ResultStore:
    """Episode results in an SQLite file (WAL mode); usable as a context manager."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CoordError(f"cannot create directory: {exc}", file=str(self.path)) from exc
        self._versions_json = json.dumps(package_versions(), sort_keys=True)
        self._git_rev = git_revision()
        try:
            self._conn = sqlite3.connect(str(self.path), timeout=60.0)
        except sqlite3.Error as exc:
            raise CoordError(f"cannot open results database: {exc}", file=str(self.path)) from exc
        try:
            self._init_schema()
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise CoordError(f"not a usable SQLite results database: {exc}",
                             file=str(self.path)) from exc
        except CoordError:
            self._conn.close()
            raise

    def _init_schema(self) -> None:
        conn = self._conn
        conn.execute("PRAGMA journal_mode=WAL")
        existing = _table_info(conn)
        if not existing:
            with conn:
                conn.execute(SCHEMA)
            existing = _table_info(conn)
        if existing != _expected_table_info():
            raise CoordError(f"table {TABLE!r} has a different schema than this version of "
                             "coord expects; use a new database file", file=str(self.path))

    @property
    def git_rev(self) -> str | None:
        """The code revision recorded with every row (None outside a git checkout)."""
        return self._git_rev

    def done_keys(self, experiment: str) -> set[Key]:
        """Keys ``(method, params_json, run)`` already stored for ``experiment``."""
        rows = self._conn.execute(
            f"SELECT method, params, run FROM {TABLE} WHERE experiment = ?", (experiment,))
        return {(m, p, int(r)) for m, p, r in rows}

    def put(self, experiment: str, method: str, params: dict[str, Any], run: int, seed: int,
            record: dict[str, Any]) -> bool:
        """Insert one episode and commit; returns False (row unchanged) if the key exists."""
        try:
            record_json = json.dumps(record, sort_keys=True, default=_json_default)
        except (TypeError, ValueError) as exc:
            raise CoordError(f"record is not JSON serializable: {exc}", field="record") from exc
        values = [experiment, method, canonical_params(params), int(run), int(seed)]
        values += [_scalar(record.get(c)) for c in _COPIED]
        created = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        values += [record_json, self._versions_json, self._git_rev, created]
        cols = ("experiment", "method", "params", "run", "seed", *_COPIED, "record", "versions",
                "git_rev", "created_at")
        sql = (f"INSERT OR IGNORE INTO {TABLE} ({', '.join(cols)}) "
               f"VALUES ({', '.join('?' * len(cols))})")
        with self._conn:
            cur = self._conn.execute(sql, values)
        return cur.rowcount == 1

    def records(self, experiment: str | None = None, method: str | None = None
                ) -> list[dict[str, Any]]:
        """Rows as dicts (``params``, ``record``, ``versions`` decoded), in key order."""
        where, args = [], []
        for col, val in (("experiment", experiment), ("method", method)):
            if val is not None:
                where.append(f"{col} = ?")
                args.append(val)
        sql = f"SELECT * FROM {TABLE}"
        if where:
            sql += " WHERE " + " AND ".join(where)
        sql += " ORDER BY experiment, method, params, run"
        cur = self._conn.execute(sql, args)
        names = [d[0] for d in cur.description]
        out = []
        for row in cur.fetchall():
            item = dict(zip(names, row))
            for col in _JSON_COLS:
                if item[col] is not None:
                    item[col] = json.loads(item[col])
            out.append(item)
        return out

    def experiments(self) -> list[str]:
        """Names of the experiments with at least one stored episode, sorted."""
        rows = self._conn.execute(f"SELECT DISTINCT experiment FROM {TABLE} ORDER BY experiment")
        return [r[0] for r in rows]

    def close(self) -> None:
        """Close the connection (idempotent)."""
        self._conn.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
