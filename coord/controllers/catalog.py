"""`coord methods`: every registered method, its config keys and its presets.

A key's doc is the comment on its line in the config dataclass, continued by the comment lines
below it; a key without a comment of its own takes the comment lines right above it. Read
from the source of the class that defines the key; a key without any comment gets "".
`vpfm_qp` also lists its constraint blocks with their keys.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
import typing
from typing import Any

from coord import config, presets
from coord.controllers import base as controllers

_FIELD = re.compile(r"^\s+(\w+)\s*:[^#]*?(?:#\s?(.*))?$")
_COMMENT = re.compile(r"^\s+#\s?(.*)$")


def field_docs(cls: type) -> dict[str, str]:
    """Per field, the comment of its line in the class (or a base class) that defines it."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass) or klass is object:
            continue
        try:
            lines = inspect.getsource(klass).splitlines()
        except (OSError, TypeError):
            continue
        own = set(getattr(klass, "__annotations__", {}))
        previous, pending = None, []
        for line in lines:
            c = _COMMENT.match(line)
            if c:
                pending.append(c.group(1).strip())
                continue
            m = _FIELD.match(line)
            if not (m and m.group(1) in own):
                if pending and previous is not None:
                    docs[previous] = " ".join([docs[previous], *pending]).strip()
                previous, pending = None, []
                continue
            trailing = (m.group(2) or "").strip()
            if pending and not trailing:  # comment lines above a field without its own
                trailing = " ".join(pending)
            elif pending and previous is not None:  # ... else they continue the field above
                docs[previous] = " ".join([docs[previous], *pending]).strip()
            docs[m.group(1)] = trailing
            previous, pending = m.group(1), []
        if pending and previous is not None:
            docs[previous] = " ".join([docs[previous], *pending]).strip()
    return docs


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):  # inf, NaN: not JSON
        return None
    return value


def config_keys(cls: type) -> list[dict[str, Any]]:
    """Name, type (in words), default and doc of every field of a config dataclass."""
    hints = typing.get_type_hints(cls)
    docs = field_docs(cls)
    defaults = config.as_dict(cls())
    return [{"name": f.name, "type": config.describe(hints[f.name]),
             "default": _jsonable(defaults[f.name]), "doc": docs.get(f.name, "")}
            for f in dataclasses.fields(cls)]


def _first_line(obj: Any) -> str:
    doc = inspect.getdoc(obj) or ""
    return doc.split("\n\n")[0].replace("\n", " ").strip()


def describe_methods() -> list[dict[str, Any]]:
    """One entry per registered method: name, doc, keys, presets (and vpfm_qp's blocks)."""
    out = []
    for name in controllers.known():
        cfg_cls = controllers.config_class(name)
        entry: dict[str, Any] = {
            "name": name, "doc": _first_line(controllers.controller_class(name)),
            "keys": config_keys(cfg_cls),
            "presets": [{"name": p, "keys": presets.expand(name, {presets.PRESET_KEY: p})[0],
                         "scenario": presets.expand(name, {presets.PRESET_KEY: p})[1]}
                        for p in presets.for_method(name)],
        }
        if name == "vpfm_qp":
            from coord.controllers.qp import constraints

            entry["blocks"] = [{"name": b, "doc": _first_line(
                inspect.getmodule(constraints.block_class(b))),
                "keys": config_keys(constraints.config_class(b))} for b in constraints.known()]
        for p in entry["presets"]:
            p["keys"] = {k: _jsonable(v) for k, v in p["keys"].items()
                         if k != presets.PRESET_KEY}
        out.append(entry)
    return out


def format_methods(rows: list[dict[str, Any]]) -> str:
    lines = []
    for m in rows:
        lines.append(f"{m['name']}: {m['doc']}")
        for k in m["keys"]:
            lines.append(f"  {k['name']} = {k['default']!r}  ({k['type']})  {k['doc']}".rstrip())
        for p in m["presets"]:
            keys = ", ".join(f"{k}={v!r}" for k, v in {**p["keys"], **p["scenario"]}.items())
            lines.append(f"  preset {p['name']}: {keys}")
        for b in m.get("blocks", []):
            keys = ", ".join(f"{k['name']}={k['default']!r}" for k in b["keys"]) or "no keys"
            lines.append(f"  block {b['name']}: {b['doc']} [{keys}]")
    return "\n".join(lines)
