"""How a table or figure names a method and a configuration: the paper's method names and a
row's label (its preset, and its settings apart from the key and the defaults)."""

from __future__ import annotations

import math
from typing import Any

from coord.analysis.paper_tables import is_number

METHOD_NAMES = {"polytopic_vo": "Polytopic-VO", "cbf_mpc": "CBF-MPC", "dsm": "DSM", "vpf": "VPF",
                "safe_hdsm": "Safe-HDSM", "vpfm": "VPFM", "vpfm_qp": "VPFM-QP"}
KEY_PARAMS = {"radius_m": "radius", "density_pct": "density"}


def method_display(method: str) -> str:
    """The paper's name of a method (unknown methods keep their name)."""
    return METHOD_NAMES.get(method, method)


def same_value(a: Any, b: Any) -> bool:
    if is_number(a) and is_number(b):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def preset_of(group: dict[str, Any], method: str) -> tuple[str | None, set[str], dict]:
    """The preset a group ran under, named in its params or recognised in its resolved
    settings (more than half of the preset's values held): (name, the stored keys it covers,
    the preset's keys the group departs from -> the group's value)."""
    from coord import presets

    params, settings = group["params"], group.get("settings") or {}
    named = params.get(f"{method}.{presets.PRESET_KEY}")
    candidates = [named] if named in presets.for_method(method) else (
        [] if named is not None else presets.for_method(method))
    for name in candidates:
        ctrl, scen = presets.expand(method, {presets.PRESET_KEY: name})
        ctrl = presets.strip(ctrl)
        have_c, have_s = settings.get("config", {}), settings.get("scenario", {})
        want = {**{f"{method}.{k}": (v, have_c.get(k, params.get(f"{method}.{k}")))
                   for k, v in ctrl.items()},
                **{k: (v, have_s.get(k, params.get(k))) for k, v in scen.items()}}
        held = {k for k, (v, got) in want.items() if same_value(got, v)}
        if name == named or 2 * len(held) > len(want):
            return name, held, {k: got for k, (v, got) in want.items() if k not in held}
    return None, set(), {}


def row_label(group: dict[str, Any] | None, method: str, key: str | None, dup: bool) -> str:
    """A table row's method cell: the paper's name, and where several rows share it (`dup`)
    the settings that tell them apart (a preset by its name, not its keys)."""
    from coord import presets

    name = method_display(method)
    if not dup or group is None:
        return name
    skip = {key, KEY_PARAMS.get(key or "", ""), f"{method}.{presets.PRESET_KEY}"}
    prefix = f"{method}."  # controller keys: the method is already named
    preset, held, departs = preset_of(group, method)  # a preset is named, not its keys
    skip |= held
    shown = {**{k: v for k, v in group["params"].items() if k not in skip}, **departs}

    def item(k: str, v: Any) -> str:
        short = k.removeprefix(prefix)
        change = list_change(v, config_default(method, short)) if k.startswith(prefix) else None
        k = short if short not in group["params"] else k  # a scenario key of the same name
        if change is not None:
            return f"{k} {change}"
        return k if v is True else f"{k}=off" if v is None else f"{k}={v}"

    extras = ", ".join(([f"preset={preset}"] if preset else [])
                       + [item(k, v) for k, v in sorted(shown.items())])
    return f"{name} ({extras})" if extras else name


def config_default(method: str, key: str) -> Any:
    """The default of `method`'s config field `key` (None where it has no such field)."""
    import dataclasses

    from coord.controllers.base import config_class

    try:
        fields = {f.name: f for f in dataclasses.fields(config_class(method))}
    except (KeyError, TypeError, ValueError):
        return None
    f = fields.get(key)
    if f is None or f.default is dataclasses.MISSING:
        return None
    return f.default


def list_change(value: Any, default: Any) -> str | None:
    """A list-valued setting as its change from a list default, e.g. `+user_lane(look_ahead=2)
    -speed` (None where either is not a list, or only the order differs)."""
    if not isinstance(value, (list, tuple)) or not isinstance(default, (list, tuple)):
        return None

    def text(entry: Any) -> str:
        if isinstance(entry, dict) and "name" in entry:
            rest = ", ".join(f"{k}={v}" for k, v in sorted(entry.items()) if k != "name")
            return f"{entry['name']}({rest})" if rest else str(entry["name"])
        return str(entry)

    now, was = [text(e) for e in value], [text(e) for e in default]
    added = [f"+{e}" for e in now if e not in was]
    removed = [f"-{e}" for e in was if e not in now]
    return " ".join(added + removed) or None


def key_param(key: str | None) -> str | None:
    """The params name of a paper table's key (``radius_m`` -> ``radius``)."""
    return KEY_PARAMS.get(key, key) if key else None


def config_tag(params: dict[str, Any], key: str | None) -> str:
    """A short name of a configuration: what differs from the paper's equations."""
    skip = {key, key_param(key)}
    extras = {k: v for k, v in params.items() if k not in skip}
    opts = {k.split(".", 1)[1] for k in extras if "." in k}
    scen = {k: v for k, v in extras.items() if "." not in k}
    parts = []
    if {"code_output_filter", "stop_when_converged"} <= opts:
        parts.append("public code")
        scen = {k: v for k, v in scen.items() if k not in ("accel_max", "alpha_max")}
    elif opts & {"radial_basis", "combine", "repulsion_from", "no_tail_effect"}:
        parts.append("code field")
    elif opts:
        parts += [_setting(k.split(".", 1)[1], v) for k, v in sorted(extras.items()) if "." in k]
    if "accel_max" in scen:
        parts.append(f"accel {scen.pop('accel_max'):g}")
        scen.pop("alpha_max", None)
    if "start_assignment" in scen:
        parts.append(f"{scen.pop('start_assignment')} swaps")
    parts += [_setting(k, v) for k, v in sorted(scen.items())]
    return ", ".join(parts) if parts else "paper eqs"


def _setting(key: str, value: Any) -> str:
    if value is True:
        return key
    if value is False:
        return f"-{key}"
    return f"{key}={value:g}" if isinstance(value, float) else f"{key}={value}"


def short_label(group: dict[str, Any], key: str | None) -> str:
    """A figure's name of a configuration: ``VPFM`` or ``VPFM (accel 10)``."""
    tag = config_tag(group["params"], key)
    name = method_display(group["method"])
    return name if tag == "paper eqs" else f"{name} ({tag})"
