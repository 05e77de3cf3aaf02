"""VPFM-QP's keys from before its QP was built of constraint blocks, translated to `constraints`.

`speed_limit`, `omega_limit` and `safety` (booleans, default true) keep or drop the `speed`,
`omega` and barrier (`robots`, `walls`, `user`) blocks of the default list; `alpha`, `d_safe`
and `max_rows` become keys of every barrier block, `reciprocal` of the `robots` block. The
translation gives the same resolved config as the block list written out, so old experiment
files, `--set` lines and stored parameters keep their meaning (and their episodes' keys).
"""

from __future__ import annotations

from typing import Any

from coord.errors import CoordError

SWITCHES = {"speed_limit": ("speed",), "omega_limit": ("omega",),
            "safety": ("robots", "walls", "user")}
BARRIER_KEYS = ("alpha", "d_safe", "max_rows")
ROBOTS_KEYS = ("reciprocal",)
KEYS = (*SWITCHES, *BARRIER_KEYS, *ROBOTS_KEYS)


def translate(params: dict[str, Any], default: tuple[str, ...], *,
              file: str | None = None) -> dict[str, Any]:
    """`params` with the legacy keys replaced by the `constraints` list they mean."""
    legacy = [k for k in KEYS if k in params]
    if not legacy:
        return params
    if "constraints" in params:
        raise CoordError(f"give either constraints or the older keys {', '.join(legacy)}, "
                         "not both", file=file, field=legacy[0])
    for key in SWITCHES:
        if key in params and not isinstance(params[key], bool):
            raise CoordError(f"expected true or false, got {params[key]!r}", file=file,
                             field=key)
    dropped = {name for key, names in SWITCHES.items() if not params.get(key, True)
               for name in names}
    barrier = {k: params[k] for k in BARRIER_KEYS if k in params}
    robots = {**barrier, **{k: params[k] for k in ROBOTS_KEYS if k in params}}
    if (barrier or robots) and "robots" in dropped:
        raise CoordError(f"{', '.join(robots)} set with safety = false", file=file,
                         field=next(iter(robots)))
    keys = {"robots": robots, "walls": barrier, "user": barrier}
    out = {k: v for k, v in params.items() if k not in legacy}
    out["constraints"] = [{"name": name, **keys[name]} if keys.get(name) else name
                          for name in default if name not in dropped]
    return out
