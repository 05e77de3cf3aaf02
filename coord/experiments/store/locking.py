"""SQLite locking for the results store: write transactions taken at once, the errors that
mean a busy or unwritable database, and whether another process's claim is stale."""

from __future__ import annotations

import os
import socket
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

BUSY_TIMEOUT_S = 60.0     # one attempt's wait for a lock held by another process
BUSY_GIVE_UP_S = 3600.0   # then the write is retried until this much time has passed


@contextmanager
def immediate(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """A write transaction taken at once (BEGIN IMMEDIATE); what the block does not commit is
    rolled back."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield conn
    finally:
        if conn.in_transaction:
            conn.rollback()


def cannot_write(exc: sqlite3.OperationalError) -> bool:
    text = str(exc).lower()
    return "unable to open" in text or "readonly" in text or "read-only" in text


def busy(exc: sqlite3.OperationalError) -> bool:
    text = str(exc).lower()
    return "locked" in text or "busy" in text


def stale_claim(row: tuple[Any, ...], stale_after_s: float) -> bool:
    """Whether a claim (owner, host, pid, claimed_at) is stale: its process is gone (same
    host) or it is older than `stale_after_s`."""
    _, host, pid, at = row
    if time.time() - at > stale_after_s:
        return True
    if host != socket.gethostname():
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False
