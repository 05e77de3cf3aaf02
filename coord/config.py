"""Typed, strict construction of frozen config dataclasses from TOML tables and `--set` strings.

Every key must be a field of the dataclass, every value must have the field's type, and the
dataclass's `check()` (if any) rejects impossible values; errors name the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from coord.errors import CoordError

T = TypeVar("T")
PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")  # what may become a file name


def file_name_problem(value: str) -> str | None:
    """Why `value` cannot name an output file as it is (None when it can): a plain name of
    letters, digits, '.', '_' and '-', starting with a letter or digit, at most 100 long."""
    if PLAIN_NAME.fullmatch(value) and ".." not in value:
        return None
    return (f"{value!r} is not a plain file name (letters, digits, '.', '_', '-'; starting "
            "with a letter or digit; at most 100 characters)")


def output_file(directory: str | Path, name: str, suffix: str, *, field: str = "name") -> Path:
    """``directory/name+suffix``, refused unless `name` is a plain file name, so a writer
    never leaves `directory`."""
    problem = file_name_problem(name)
    if problem:
        raise CoordError(problem, file=str(directory), field=field)
    return Path(directory) / f"{name}{suffix}"


def read_toml(path: str | Path) -> dict:
    """Read a TOML file; a missing or malformed file is a CoordError naming it."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise CoordError("no such file", file=str(path)) from None
    except IsADirectoryError:
        raise CoordError("is a directory, not a TOML file", file=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise CoordError(f"malformed TOML ({exc})", file=str(path)) from None
    except UnicodeDecodeError as exc:
        raise CoordError(f"not UTF-8 text (byte {exc.start}); TOML files are UTF-8",
                         file=str(path)) from None
    except OSError as exc:
        raise CoordError(f"cannot read: {exc.strerror or exc}", file=str(path)) from None


def parse_value(text: str) -> Any:
    """Parse a `--set` value as a TOML literal (number, bool, string, list); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_assignments(items: list[str] | None) -> dict[str, Any]:
    """`["key=value", ...]` to a dict; a malformed item is a CoordError."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise CoordError(f"expected KEY=VALUE, got {item!r}", field="--set")
        out[key.strip()] = parse_value(value.strip())
    return out


def _coerce(value: Any, hint: Any, *, file: str | None, field: str) -> Any:
    """Check `value` against the type hint and convert ints to floats where floats are wanted."""
    def fail() -> typing.NoReturn:
        raise CoordError(f"expected {_describe(hint)}, got {value!r}", file=file, field=field)

    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for arm in typing.get_args(hint):
            try:
                return _coerce(value, arm, file=file, field=field)
            except CoordError:
                continue
        fail()
    if hint is type(None):
        if value is None:
            return None
        fail()
    if origin is typing.Literal:
        if value in typing.get_args(hint):
            return value
        fail()
    if origin is dict:
        if not isinstance(value, dict):
            fail()
        k_hint, v_hint = typing.get_args(hint)
        return {_coerce(k, k_hint, file=file, field=field):
                _coerce(v, v_hint, file=file, field=f"{field}.{k}") for k, v in value.items()}
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            fail()
        args = typing.get_args(hint)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], file=file, field=field) for v in value)
        if origin is tuple:
            if len(value) != len(args):
                fail()
            return tuple(_coerce(v, a, file=file, field=field) for v, a in zip(value, args))
        return [_coerce(v, args[0], file=file, field=field) for v in value]
    if hint is bool:
        if isinstance(value, bool):
            return value
        fail()
    if hint is float:  # a finite number: no config value here means infinity or NaN
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value):
            return float(value)
        fail()
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        fail()
    if hint is str:
        if isinstance(value, str):
            return value
        fail()
    if hint is Any:
        return value
    raise TypeError(f"unsupported config type {hint!r} for {field}")  # a programming error


def _describe(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(hint))
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(hint))
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0])}"
        return f"a list of {len(args)} values ({', '.join(_describe(a) for a in args)})"
    if origin is list:
        return f"a list of {_describe(typing.get_args(hint)[0])}"
    if origin is dict:
        return "a table"
    return {float: "a finite number", Any: "values", int: "an integer", bool: "true or false", str: "a string"}.get(
        hint, "nothing" if hint is type(None) else str(hint))


def describe(hint: Any) -> str:
    """A type hint in words, as the error messages say it ("a finite number", ...)."""
    return _describe(hint)


NEUTRAL = "coord.neutral"  # field metadata: the value at which a field changes nothing


def option(default: Any, *, neutral: Any = dataclasses.MISSING, kw_only: bool = False) -> Any:
    """A config or scenario field added after episodes were stored: at its `neutral` value
    (by default its default) it keeps the behaviour from before it existed, so an episode at
    that value keeps its key (`coord.experiments.episodes`). To change the default later,
    keep `neutral` at the old value: episodes at the new default are then keyed apart.
    `kw_only`: for a base class whose subclasses add fields without defaults."""
    keep = default if neutral is dataclasses.MISSING else neutral
    if isinstance(default, (list, dict, set)):
        raise TypeError("option() takes immutable defaults (a tuple, not a list)")
    return dataclasses.field(default=default, metadata={NEUTRAL: keep}, kw_only=kw_only)


def neutral_values(cls: type) -> dict[str, Any]:
    """The fields of dataclass `cls` declared with `option`, and their neutral values."""
    return {f.name: f.metadata[NEUTRAL] for f in dataclasses.fields(cls) if NEUTRAL in f.metadata}


def field_names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def build(cls: type[T], data: dict[str, Any], *, file: str | None = None,
          base: T | None = None) -> T:
    """Build `cls` from `data` (on top of `base` if given); unknown or missing keys are errors."""
    hints = typing.get_type_hints(cls)
    known = field_names(cls)
    for key in data:
        if key not in hints or key not in known:
            raise CoordError(f"unknown key (known: {', '.join(known)})", file=file, field=key)
    values = {k: _coerce(v, hints[k], file=file, field=k) for k, v in data.items()}
    if base is not None:
        obj = dataclasses.replace(base, **values)
    else:
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in values
                   and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        if missing:
            raise CoordError("missing key", file=file, field=", ".join(missing))
        obj = cls(**values)
    check = getattr(obj, "check", None)
    if check is not None:
        try:
            for name, problem in check():
                raise CoordError(problem, file=file, field=name)
        except CoordError as err:  # raised inside a check (e.g. a polygon): name the file
            if err.file is None and file is not None:
                raise CoordError(err.problem, file=file, field=err.field) from None
            raise
    return obj


def as_dict(obj: Any) -> dict[str, Any]:
    """A config dataclass as a plain JSON-friendly dict."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(obj).items()}
