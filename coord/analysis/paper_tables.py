"""The paper's Tables I-V as package data (`coord/data/paper_tables.toml`, in an installed
wheel too): read and validated, one error naming file and field for a malformed entry."""

from __future__ import annotations

import importlib.resources
import math
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

from coord.errors import CoordError

PAPER_TABLES_PATH = Path(str(importlib.resources.files("coord") / "data" / "paper_tables.toml"))
RATES = ("scr", "rcr", "coll", "dead")  # a row's rates [%]
STATS = ("t_conv", "dist_ratio", "tpi")  # a row's [mean, std] pairs


def is_number(x: Any) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_row(row: Any, where: str, key: str | None, file: str) -> None:
    if not isinstance(row, dict):
        raise CoordError("must be a table", file=file, field=where)
    if not isinstance(row.get("method"), str) or not row["method"]:
        raise CoordError("missing or non-string method", file=file, field=f"{where}.method")
    for name in RATES:
        if name in row and not (is_number(row[name]) and 0 <= row[name] <= 100):
            raise CoordError("must be a percentage in [0, 100]", file=file,
                             field=f"{where}.{name}")
    for name in STATS:
        v = row.get(name)
        if name in row and not (isinstance(v, list) and len(v) == 2
                                and all(is_number(x) for x in v) and v[1] >= 0):
            raise CoordError("must be [mean, std] (two numbers, std >= 0)", file=file,
                             field=f"{where}.{name}")
    for name in (n for n in ("radius_m", "density_pct") if n in row and not is_number(row[n])):
        raise CoordError("must be a number", file=file, field=f"{where}.{name}")
    if key is not None and key not in row:
        raise CoordError(f"missing the table's key {key!r}", file=file, field=f"{where}.{key}")


def load_paper_tables(path: str | Path = PAPER_TABLES_PATH) -> dict[str, dict[str, Any]]:
    """Read and validate the paper's tables; the dict mirrors the TOML (``{id: {title, key?,
    row: [...]}}``, every table gets a ``row`` list)."""
    file = str(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except OSError as exc:
        raise CoordError(f"cannot read paper tables: {exc.strerror or exc}", file=file) from exc
    except tomllib.TOMLDecodeError as exc:
        raise CoordError(f"invalid TOML: {exc}", file=file) from exc
    for tid, table in data.items():
        if not isinstance(table, dict):
            raise CoordError("must be a table", file=file, field=tid)
        if not isinstance(table.get("title"), str):
            raise CoordError("missing or non-string title", file=file, field=f"{tid}.title")
        key = table.get("key")
        if key is not None and not isinstance(key, str):
            raise CoordError("must be a string", file=file, field=f"{tid}.key")
        rows = table.setdefault("row", [])
        if not isinstance(rows, list):
            raise CoordError("must be an array of tables [[...]]", file=file, field=f"{tid}.row")
        for i, row in enumerate(rows):
            _check_row(row, f"{tid}.row[{i}]", key, file)
    return data
