"""Plugins: a user's own modules that register controllers, QP blocks or scenario families
through coord's public API (`coord.register_controller`, `register_block`, `register_family`).

An experiment file names them (``plugins = ["my_blocks"]``), `coord run` takes ``--plugin
MODULE``, the Python API takes ``Experiment(plugins=[...])``. A plugin is imported by name from
the experiment file's folder (the working directory for the CLI and the API) or `sys.path`;
one that fails to import, or registers a name twice, is one error line. Every worker imports
the experiment's plugins before its first episode of it: forked workers inherit the driver's,
Ray workers import them by name (`unpack`), refusing a plugin whose source differs from the
driver's. A plugin's source is part of the key of every episode whose method, config, blocks
or scenario family it defines (`Plugin.digest`), so editing it runs those episodes again and
reuses all others.
"""

from __future__ import annotations

import hashlib
import importlib
import pickle
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coord.errors import CoordError


@dataclass(frozen=True)
class Plugin:
    """An imported plugin: its module name, the folder it was found from, its source hash."""

    module: str
    folder: str
    digest: str


@dataclass(frozen=True)
class Packed:
    """A task pickled by the driver, unpickled by a worker only after its plugins are imported
    (its scenario or config may be a plugin's class)."""

    plugins: tuple[Plugin, ...]
    blob: bytes


_LOADED: dict[str, Plugin] = {}  # this process's plugins, by module name


def source_digest(module: Any) -> str:
    """SHA-256 of a module's source (every .py file of a package)."""
    path = Path(module.__file__)
    files = sorted(path.parent.rglob("*.py")) if path.name == "__init__.py" else [path]
    digest = hashlib.sha256()
    for f in files:
        digest.update(f.name.encode() + b"\0" + f.read_bytes())
    return digest.hexdigest()[:16]


def _import(name: str, folder: Path, file: str | None) -> Plugin:
    if not (isinstance(name, str) and all(p.isidentifier() for p in name.split("."))):
        raise CoordError(f"{name!r} is not a module name", file=file, field="plugins")
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    try:
        module = importlib.import_module(name)
    except CoordError as err:
        raise CoordError(f"plugin {name!r}: {err.problem}", file=file, field="plugins") from None
    except Exception as exc:  # noqa: BLE001 - any error of the user's module is one line
        text = str(exc).splitlines()[0] if str(exc) else ""
        raise CoordError(f"plugin {name!r} failed to import: {type(exc).__name__}: {text}",
                         file=file, field="plugins") from None
    if getattr(module, "__file__", None) is None:
        raise CoordError(f"plugin {name!r} has no source file", file=file, field="plugins")
    return Plugin(name, str(folder), source_digest(module))


def load(names: list[str] | tuple[str, ...], folder: Path, *, file: str | None = None
         ) -> tuple[Plugin, ...]:
    """Import the plugins `names` (from `folder` or sys.path), once per process."""
    if not isinstance(names, (list, tuple)):
        raise CoordError("must be a list of module names", file=file, field="plugins")
    out = []
    for name in names:
        if name not in _LOADED:
            _LOADED[name] = _import(name, folder, file)
        out.append(_LOADED[name])
    return tuple(out)


def loaded(names: tuple[str, ...]) -> tuple[Plugin, ...]:
    """The plugins `names`, already imported by `load`."""
    return tuple(_LOADED[n] for n in names)


def owner(obj: Any, plugins: tuple[Plugin, ...]) -> Plugin | None:
    """The plugin whose module defines `obj`'s class (or class `obj`), if any."""
    module = getattr(obj if isinstance(obj, type) else type(obj), "__module__", "")
    for p in plugins:
        if module == p.module or module.startswith(p.module + "."):
            return p
    return None


def pack(task: Any) -> Any:
    """A task as a worker in another process receives it (`unpack`)."""
    plugins = getattr(task, "plugins", ())
    return Packed(plugins, pickle.dumps(task)) if plugins else task


def unpack(item: Any) -> Any:
    """The task of `pack`, its plugins imported first (refused if a plugin's source here
    differs from the driver's)."""
    if not isinstance(item, Packed):
        return item
    for p in item.plugins:
        here = _LOADED.get(p.module) or load([p.module], Path(p.folder))[0]
        if here.digest != p.digest:
            raise CoordError(f"plugin {p.module!r} on this worker differs from the driver's "
                             f"(source {here.digest} != {p.digest})")
    return pickle.loads(item.blob)
