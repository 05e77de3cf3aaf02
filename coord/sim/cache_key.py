"""A cache key over the sources a numba kernel inlines.

numba's on-disk cache (``cache=True``) keys a compiled function on its own file's time stamp
and size and on its bytecode and closure, not on the files of the functions it calls: after
an edit of an inlined equation the old machine code would load. A kernel whose closure holds
``sources_stamp(inlined_sources(module))`` recompiles whenever any of those files changes.
"""

from __future__ import annotations

import hashlib
import inspect
import sys

from numba.core.dispatcher import Dispatcher


def inlined_sources(module_name: str) -> list[str]:
    """Source files of every module whose numba functions `module_name` calls, transitively
    (itself included), sorted."""
    seen, todo = set(), [module_name]
    while todo:
        mod = sys.modules[todo.pop()]
        if mod.__name__ in seen:
            continue
        seen.add(mod.__name__)
        todo += [v.py_func.__module__ for v in vars(mod).values() if isinstance(v, Dispatcher)]
    return sorted(inspect.getfile(sys.modules[m]) for m in seen)


def sources_stamp(paths: list[str]) -> str:
    """sha256 over the contents of `paths`."""
    h = hashlib.sha256()
    for path in paths:
        with open(path, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()
