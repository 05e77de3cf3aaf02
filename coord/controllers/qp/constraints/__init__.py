"""Constraint blocks of VPFM-QP: one kind of QP rows (and its slack) per module, by name.

A block is a class registered with `@block(name, Config)`; `vpfm_qp`'s `constraints` list names
the blocks it stacks, each entry a name or a table ``{name = "...", key = value, ...}`` of that
block's config keys. Every step the assembly (`coord.controllers.qp.assembly`) hands each block
a `Context` and the block returns its rows over the decision variables, addressed by name
(`Context.layout`: "vx", "vy", "omega", then the slacks the blocks declare):

* `Fixed`: the same number of rows for every robot, ``lo <= A x <= hi``, and second-order
  cones (speed, omega, accel, wheels);
* `Barrier`: a varying number of rows ``A x >= lo`` per robot, nearest first, which the
  assembly prunes (rows implied by the speed and omega boxes) and pads to one count per step
  (robots, walls, user, workspace).

Every module of this package is imported on first use, so a new block is a new file here with
`@block(...)` on its class, plus its name in a TOML file. Names are unique.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from coord import config
from coord.errors import CoordError
from coord.sim.proximity import Proximity
from coord.sim.world import World

if TYPE_CHECKING:
    from solvers.stack import SharedCones

BASE_VARIABLES = ("vx", "vy", "omega")


@dataclass
class Context:
    """What a block may read at one step: the world (poses, current velocities, limits, dt),
    the proximity rows, the variable layout and whether the back-end takes cones."""

    world: World
    prox: Proximity
    layout: dict[str, int]  # variable name -> column
    n_vars: int
    cone: bool              # the back-end takes second-order cones
    kgon_sides: int = 16    # K of a K-gon standing in for a disc


@dataclass
class Fixed:
    """Rows ``lo <= a x <= hi``, (N, m, n_vars), (N, m), (N, m), and per robot its cones (a
    list of tuples of `solvers.SOC`, or a `solvers.stack.SharedCones`)."""

    a: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    cones: list[tuple] | SharedCones | None = None


@dataclass
class Barrier:
    """Rows ``a x >= lo`` of all robots, grouped by robot in `owner` order, nearest first:
    a (R, n_vars), lo (R,), owner (R,)."""

    a: np.ndarray
    lo: np.ndarray
    owner: np.ndarray


class Block(Protocol):
    """One kind of rows. `slack` names the slack variable its rows use (shared by name; None:
    no slack); `bounds` (optional) returns the (N,) boxes |(vx, vy)| <= v, |omega| <= w it
    imposes (None where it imposes none), which the assembly uses to prune barrier rows."""

    name: str
    slack: str | None

    def __init__(self, cfg: Any) -> None: ...

    def start(self, world: World) -> None: ...

    def rows(self, ctx: Context) -> Fixed | Barrier: ...


_REGISTRY: dict[str, tuple[type, type]] = {}


def block(name: str, config_cls: type) -> Callable[[type], type]:
    """Class decorator: make a constraint block available by `name`; duplicates are refused."""
    def deco(cls: type) -> type:
        if name in _REGISTRY:
            raise ValueError(f"constraint block {name!r} is already registered")
        _REGISTRY[name] = (cls, config_cls)
        cls.name = name
        return cls
    return deco


def known() -> list[str]:
    _load_all()
    return sorted(_REGISTRY)


def config_class(name: str) -> type:
    _load_all()
    return _REGISTRY[name][1]


def block_class(name: str) -> type:
    _load_all()
    return _REGISTRY[name][0]


def parse_entry(entry: str | dict[str, Any], *, file: str | None = None) -> tuple[str, Any]:
    """A `constraints` entry (a name or a table with `name`) as (name, its block config)."""
    _load_all()
    if isinstance(entry, str):
        name, keys = entry, {}
    else:
        keys = dict(entry)
        name = keys.pop("name", None)
        if not isinstance(name, str):
            raise CoordError("a block table needs name = \"...\"", file=file, field="constraints")
    if name not in _REGISTRY:
        raise CoordError(f"unknown block {name!r} (known: {', '.join(sorted(_REGISTRY))})",
                         file=file, field="constraints")
    try:
        cfg = config.build(_REGISTRY[name][1], keys, file=file)
    except CoordError as err:
        raise CoordError(err.problem, file=file, field=f"constraints.{name}.{err.field}") from None
    return name, cfg


def make_blocks(entries, *, file: str | None = None) -> list:
    """The blocks of a `constraints` list, in its order; a name listed twice is an error."""
    out, seen = [], set()
    for entry in entries:
        name, cfg = parse_entry(entry, file=file)
        if name in seen:
            raise CoordError(f"block {name!r} listed twice", file=file, field="constraints")
        seen.add(name)
        out.append(_REGISTRY[name][0](cfg))
    return out


def block_keys(name: str) -> dict[str, Any]:
    """A block's config keys and their defaults."""
    return config.as_dict(config_class(name)())


_loaded = False


def _load_all() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for module in pkgutil.iter_modules(__path__):
            importlib.import_module(f"{__name__}.{module.name}")
