"""How an episode row is laid out and written: the episode table's schema (and the legacy
one, which `coord migrate` reads), canonical JSON of parameters and records, the package
versions and git revision stamped on a row, and `Row`, one row as the store inserts it."""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.metadata
import json
import platform
import sqlite3
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from coord.errors import CoordError

TABLE = "episodes"
SCHEMA = f"""CREATE TABLE IF NOT EXISTS {TABLE} (
    experiment TEXT NOT NULL,
    key TEXT NOT NULL,
    table_id TEXT NOT NULL,
    method TEXT NOT NULL,
    params TEXT NOT NULL,
    settings TEXT NOT NULL,
    run INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    outcome TEXT NOT NULL,
    robot_convergence REAL,
    t_conv_s REAL,
    dist_ratio REAL,
    tpi_s REAL,
    steps INTEGER,
    min_clearance_m REAL,
    error TEXT,
    record TEXT NOT NULL,
    versions TEXT,
    git_rev TEXT,
    created_at TEXT,
    PRIMARY KEY (experiment, key)
)"""
CLAIMS = """CREATE TABLE IF NOT EXISTS claims (
    key TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    host TEXT NOT NULL,
    pid INTEGER NOT NULL,
    claimed_at REAL NOT NULL
)"""
SETTINGS = """CREATE TABLE IF NOT EXISTS settings (
    id TEXT PRIMARY KEY,
    json TEXT NOT NULL
)"""
INDEX = f"CREATE INDEX IF NOT EXISTS {TABLE}_by_key ON {TABLE} (key)"
LEGACY_SCHEMA = f"""CREATE TABLE {TABLE} (
    experiment TEXT NOT NULL, method TEXT NOT NULL, params TEXT NOT NULL, run INTEGER NOT NULL,
    seed INTEGER, outcome TEXT, robot_convergence REAL, t_conv_s REAL, dist_ratio REAL,
    tpi_s REAL, steps INTEGER, min_clearance_m REAL, record TEXT, versions TEXT, git_rev TEXT,
    created_at TEXT, PRIMARY KEY (experiment, method, params, run))"""
COPIED = ("outcome", "robot_convergence", "t_conv_s", "dist_ratio", "tpi_s", "steps",
          "min_clearance_m", "error")
COLUMNS = ("experiment", "key", "table_id", "method", "params", "settings", "run", "seed",
           *COPIED, "record", "versions", "git_rev", "created_at")
JSON_COLS = ("params", "settings", "record", "versions")  # settings: via the settings table
_PACKAGES = ("numpy", "scipy", "shapely", "python-fcl", "coord")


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


def record_json(record: dict[str, Any]) -> str:
    try:
        return json.dumps(record, sort_keys=True, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise CoordError(f"record is not JSON serializable: {exc}", field="record") from exc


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


@dataclass(frozen=True)
class Row:
    """One episode row as the store writes it (`insert` within the caller's transaction)."""

    experiment: str
    table_id: str
    key: str
    method: str
    params: dict[str, Any]
    settings: dict[str, Any]
    run: int
    seed: int
    record: dict[str, Any]
    created_at: str | None
    versions_json: str | None
    git_rev: str | None

    def insert(self, conn: sqlite3.Connection) -> int:
        """INSERT OR IGNORE this row and its settings; 1 if inserted, 0 if the row exists."""
        if self.record.get("outcome") is None:
            raise CoordError("a record needs an outcome", field="record.outcome")
        settings_json = canonical_params(self.settings)
        settings_id = hashlib.sha256(settings_json.encode()).hexdigest()[:32]
        created = self.created_at or _dt.datetime.now(_dt.timezone.utc).isoformat(
            timespec="seconds")
        values = [self.experiment, self.key, self.table_id, self.method,
                  canonical_params(self.params), settings_id, int(self.run), int(self.seed),
                  *(_scalar(self.record.get(c)) for c in COPIED), record_json(self.record),
                  self.versions_json, self.git_rev, created]
        conn.execute("INSERT OR IGNORE INTO settings VALUES (?, ?)", (settings_id, settings_json))
        return conn.execute(f"INSERT OR IGNORE INTO {TABLE} ({', '.join(COLUMNS)}) "
                            f"VALUES ({', '.join('?' * len(COLUMNS))})", values).rowcount


def table_info(conn: sqlite3.Connection, table: str) -> list[tuple[Any, ...]]:
    return [tuple(r) for r in conn.execute(f"PRAGMA table_info({table})").fetchall()]


def expected_tables(*ddl: str) -> list[list[tuple[Any, ...]]]:
    mem = sqlite3.connect(":memory:")
    try:
        for d in ddl:
            mem.execute(d)
        return [table_info(mem, name) for name in (TABLE, "claims", "settings")][:len(ddl)]
    finally:
        mem.close()


def is_legacy(conn: sqlite3.Connection) -> bool:
    """Whether the database holds the legacy episode table."""
    return table_info(conn, TABLE) == expected_tables(LEGACY_SCHEMA)[0]
